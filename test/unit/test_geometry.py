"""Quaternions, transforms and the interface definitions as ROS tools print them."""

import subprocess

import numpy as np
import pytest

from semantic_mapping.geometry import (CameraIntrinsics, make_transform, quaternion_to_rotation,
                                       rotation_to_quaternion, transform_points)


@pytest.mark.parametrize('q', [(0, 0, 0, 1), (1, 0, 0, 0), (0, 0.7071068, 0, 0.7071068),
                               (0.1, -0.3, 0.5, 0.8), (-0.5, -0.5, -0.5, 0.5), (0.9, 0.1, 0.1, 0.01)])
def test_quaternion_roundtrip(q):
    R = quaternion_to_rotation(*q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(quaternion_to_rotation(*rotation_to_quaternion(R)), R, atol=1e-9)


def test_rotation_about_z():
    R = quaternion_to_rotation(0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4))  # 90 degrees
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_transform_points():
    T = make_transform(quaternion_to_rotation(0, 0, 1, 0), [1.0, 2.0, 3.0])  # 180 deg about z
    pts = np.array([[1, 0, 0], [0, 1, 1]], dtype=np.float32)
    out = transform_points(T, pts)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0, 2, 3], [1, 1, 4]], atol=1e-6)


def test_intrinsics_validation():
    CameraIntrinsics(585, 585, 320, 240, 640, 480).validate()
    with pytest.raises(ValueError, match='focal length'):
        CameraIntrinsics(0, 585, 320, 240, 640, 480).validate()
    with pytest.raises(ValueError, match='not finite'):
        CameraIntrinsics(float('nan'), 585, 320, 240, 640, 480).validate()


def test_rosmsg_and_rossrv_show_the_definitions():
    out = subprocess.run(['rosmsg', 'show', 'semantic_mapping/DetectionArray'], check=True,
                         stdout=subprocess.PIPE).stdout.decode()
    for line in ('std_msgs/Header header', 'semantic_mapping/Detection[] detections',
                 'sensor_msgs/Image depth', 'sensor_msgs/CameraInfo camera_info',
                 'sensor_msgs/RegionOfInterest box'):
        assert line in out, out
    out = subprocess.run(['rossrv', 'show', 'semantic_mapping/QueryObjects'], check=True,
                         stdout=subprocess.PIPE).stdout.decode()
    request, response = out.split('---')
    for line in ('geometry_msgs/Point center', 'float64 radius', 'string label',
                 'bool confirmed_only', 'bool include_clouds'):
        assert line in request, out
    assert 'semantic_mapping/Object[] objects' in response
