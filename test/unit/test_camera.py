"""Frame sources: 7-Scenes and TUM folders (shared data), the simulator source, RealSense absent."""

import os

import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.camera.config import SEVEN_SCENES_COLOR, CameraConfig
from semantic_mapping.camera.frames import FolderSource, RealSenseSource, SimSource, SourceError
from semantic_mapping.sim.simulator import SimConfig


def test_7scenes_folder():
    folder = os.path.dirname(require_shared('data', 'redkitchen', 'frame-000000.pose.txt'))
    src = FolderSource(CameraConfig(source='folder', folder=folder))
    assert src.format == '7scenes' and len(src) == 300
    f = src.frame(3)
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.uint16
    # 7-Scenes depth is registered to colour: camera_info carries the colour calibration
    assert src.registered
    assert [f.intrinsics.fx, f.intrinsics.fy, f.intrinsics.cx, f.intrinsics.cy] == SEVEN_SCENES_COLOR
    raw = FolderSource(CameraConfig(source='folder', folder=folder, register_depth='off')).frame(3)
    assert (raw.intrinsics.fx, raw.intrinsics.cx, raw.intrinsics.cy) == (585.0, 320.0, 240.0)
    assert not np.any(raw.depth == 65535)          # 7-Scenes' "no reading" is 0 here
    # the registered depth is the raw one shrunk about the colour centre: the colour camera sees
    # more, so its border has no depth, and a depth pixel's reading moves to its colour pixel
    assert not f.depth[:, :20].any() and not f.depth[:, -20:].any()
    v, u = 300, 400
    uc = int(np.floor(312.0 + 530.5 / 585.0 * (u - 320) + 0.5))
    vc = int(np.floor(239.5 + 530.5 / 585.0 * (v - 240) + 0.5))
    if raw.depth[v, u]:
        assert abs(int(f.depth[vc, uc]) - int(raw.depth[v, u])) <= 30
    assert abs(f.stamp - src.frame(2).stamp - 1.0 / 30.0) < 1e-6
    (tf,) = f.transforms
    assert (tf.parent, tf.child) == ('map', 'camera_color_optical_frame')
    np.testing.assert_allclose(tf.T, np.loadtxt(os.path.join(folder, 'frame-000003.pose.txt')))


def test_tum_folder(tmp_path):
    d = os.path.dirname(require_shared('data', 'tum_frame', 'TUM_color.png'))
    (tmp_path / 'rgb.txt').write_text('# rgb\n1305031102.175304 %s/TUM_color.png\n' % d)
    (tmp_path / 'depth.txt').write_text('1305031102.160407 %s/TUM_depth.png\n' % d)
    (tmp_path / 'groundtruth.txt').write_text('1305031102.1700 1.0 2.0 3.0 0 0 0 1\n')
    src = FolderSource(CameraConfig(source='folder', folder=str(tmp_path)))
    assert src.format == 'tum' and len(src) == 1
    f = src.frame(0)
    import cv2
    raw = cv2.imread(os.path.join(d, 'TUM_depth.png'), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(f.depth, np.round(raw * 0.2).astype(np.uint16))  # /5000 m -> mm
    assert f.intrinsics.fx == 525.0 and f.stamp == 1305031102.175304
    np.testing.assert_allclose(f.transforms[0].T[:3, 3], [1.0, 2.0, 3.0])


def test_folder_errors(tmp_path):
    with pytest.raises(SourceError, match='does not exist'):
        FolderSource(CameraConfig(source='folder', folder=str(tmp_path / 'nope')))
    with pytest.raises(SourceError, match='neither'):
        FolderSource(CameraConfig(source='folder', folder=str(tmp_path)))
    with pytest.raises(ValueError, match='folder'):
        CameraConfig(source='folder')


def test_sim_source_tf_chain():
    cfg = CameraConfig(sim=SimConfig(width=80, height=60, fx=77.0, fy=77.0, cx=39.5, cy=29.5))
    src = SimSource(cfg, seconds=2.0)
    assert len(src) == 60
    f = src.frame(10)
    chain = np.eye(4)
    names = [('map', 'odom'), ('odom', 'base_link'), ('base_link', 'camera_link')]
    assert [(t.parent, t.child) for t in f.transforms] == names
    for t in f.transforms:
        chain = chain @ t.T
    (st,) = src.static_transforms()
    assert (st.parent, st.child) == ('camera_link', 'camera_color_optical_frame')
    np.testing.assert_allclose(chain @ st.T, f.truth.T_map_camera, atol=1e-12)
    assert f.instance_mask.dtype == np.int32 and f.frame_id == 'camera_color_optical_frame'


def test_realsense_missing_gives_clear_error():
    try:
        import pyrealsense2  # noqa: F401
        pytest.skip('pyrealsense2 is installed')
    except ImportError:
        pass
    with pytest.raises(SourceError, match='pyrealsense2'):
        RealSenseSource(CameraConfig(source='realsense'))


def test_yaml_defaults_match_dataclasses():
    import dataclasses
    from semantic_mapping.config import config_from_dict, load_yaml
    root = os.path.join(os.path.dirname(__file__), '..', '..', 'config')
    cam = config_from_dict(CameraConfig, load_yaml(os.path.join(root, 'camera.yaml')))
    assert dataclasses.asdict(cam) == dataclasses.asdict(CameraConfig())
    sim = config_from_dict(SimConfig, load_yaml(os.path.join(root, 'sim.yaml')))
    assert dataclasses.asdict(sim) == dataclasses.asdict(SimConfig())


def _write_7scenes(folder, n=2):
    import cv2
    folder.mkdir(exist_ok=True)
    depth = np.full((48, 64), 1000, np.uint16)
    depth[0, 0] = 65535
    for i in range(n):
        stem = str(folder / ('frame-%06d' % i))
        cv2.imwrite(stem + '.color.png', np.zeros((48, 64, 3), np.uint8))
        cv2.imwrite(stem + '.depth.png', depth)
        T = np.eye(4)
        T[:3, 3] = [i, 0.0, 0.0]
        np.savetxt(stem + '.pose.txt', T)
    np.savetxt(str(folder / 'camera-intrinsics.txt'), [[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    return str(folder)


def test_7scenes_registration_and_world_up(tmp_path):
    folder = _write_7scenes(tmp_path / 'f')
    cfg = CameraConfig(source='folder', folder=folder, color_intrinsics=[30.0, 30.0, 32.0, 24.0],
                       world_up=[0.0, -1.0, 0.0])
    f = FolderSource(cfg).frame(1)
    assert (f.intrinsics.fx, f.intrinsics.cx) == (30.0, 32.0)
    # half the focal length: the 64 x 48 depth covers the middle 32 x 24 colour pixels
    assert f.depth[24, 32] == 1000 and f.depth[2, 2] == 0 and f.depth[24, 17] == 1000
    assert not f.depth[:, :15].any()
    # up = -y of the folder's world becomes +z of the map: the pose is rotated, not moved along
    R = f.transforms[0].T[:3, :3]
    np.testing.assert_allclose(R @ np.array([0.0, -1.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(f.transforms[0].T[:3, 3], [1.0, 0.0, 0.0], atol=1e-12)


def test_register_on_needs_a_calibration(tmp_path):
    import cv2
    from semantic_mapping.camera.frames import SourceError as Err
    d = os.path.dirname(require_shared('data', 'tum_frame', 'TUM_color.png'))
    (tmp_path / 'rgb.txt').write_text('1.0 %s/TUM_color.png\n' % d)
    (tmp_path / 'depth.txt').write_text('1.0 %s/TUM_depth.png\n' % d)
    assert not FolderSource(CameraConfig(source='folder', folder=str(tmp_path))).registered
    with pytest.raises(Err, match='color_intrinsics'):
        FolderSource(CameraConfig(source='folder', folder=str(tmp_path), register_depth='on'))
    with pytest.raises(ValueError, match='register_depth'):
        CameraConfig(source='folder', folder=str(tmp_path), register_depth='yes')
    with pytest.raises(ValueError, match='color_intrinsics'):
        CameraConfig(source='folder', folder=str(tmp_path), color_intrinsics=[1.0, 2.0])
