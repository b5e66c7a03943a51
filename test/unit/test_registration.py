"""Depth-to-colour registration and the z-up rotation (camera/registration.py)."""

import numpy as np
import pytest

from semantic_mapping.camera.registration import register_depth, up_rotation
from semantic_mapping.geometry import CameraIntrinsics

DI = CameraIntrinsics(100.0, 100.0, 40.0, 30.0, 80, 60)


def test_same_camera_is_identity():
    d = np.random.default_rng(0).integers(0, 4000, (60, 80)).astype(np.uint16)
    np.testing.assert_array_equal(register_depth(d, DI, DI), d)


def test_a_point_lands_where_the_colour_camera_sees_it():
    d = np.zeros((60, 80), np.uint16)
    d[10, 70] = 2000                                   # X = (70-40)*2/100 = 0.6, Y = -0.4
    ci = CameraIntrinsics(50.0, 50.0, 30.0, 20.0, 64, 48)
    T = np.eye(4)
    T[:3, 3] = [-0.1, 0.0, 0.5]                        # colour camera 0.1 m to +x, 0.5 m behind
    out = register_depth(d, DI, ci, T)
    (v,), (u,) = np.nonzero(out)
    assert out[v, u] == 2500                           # Z in the colour camera
    assert (u, v) == (int(np.floor(0.5 * 50 / 2.5 + 30 + 0.5)), int(np.floor(-0.4 * 50 / 2.5 + 20 + 0.5)))


def test_nearest_reading_wins_and_border_stays_missing():
    d = np.full((60, 80), 3000, np.uint16)
    d[20:40, 30:50] = 1000                             # a near square in front of a far wall
    ci = CameraIntrinsics(60.0, 60.0, 40.0, 30.0, 80, 60)   # wider view: the image shrinks
    out = register_depth(d, DI, ci)
    assert out[30, 40] == 1000                         # the near square covers its centre
    assert out[30, 20] == 3000 and out[2, 2] == 0      # wall beside it; nothing at the border
    assert set(np.unique(out)) <= {0, 1000, 3000}


def test_bad_depth():
    with pytest.raises(ValueError, match='uint16'):
        register_depth(np.zeros((60, 80), np.float32), DI, DI)
    with pytest.raises(ValueError, match='uint16'):
        register_depth(np.zeros((10, 10), np.uint16), DI, DI)


@pytest.mark.parametrize('up', [[0, 0, 1], [0, -1, 0], [0.02, -0.889, -0.458], [1, 1, 1], [0, 0, -1]])
def test_up_rotation(up):
    R = up_rotation(np.array(up, float))
    a = np.array(up, float) / np.linalg.norm(up)
    np.testing.assert_allclose(R @ a, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_up_rotation_rejects_zero():
    with pytest.raises(ValueError):
        up_rotation([0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        up_rotation([np.nan, 0.0, 1.0])
