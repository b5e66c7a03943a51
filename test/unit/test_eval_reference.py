"""The reference cloud: TSDF fusion of posed depth frames (eval/reference.py)."""

import numpy as np
import pytest

from semantic_mapping.eval.reference import (ReferenceConfig, ReferenceFusion, depth_in_metres,
                                             write_cloud)
from semantic_mapping.geometry import CameraIntrinsics

INTR = CameraIntrinsics(60.0, 60.0, 40.0, 30.0, 80, 60)


def _pose(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_a_wall_seen_from_two_places_is_one_flat_surface(tmp_path):
    fusion = ReferenceFusion(ReferenceConfig(voxel=0.02, truncation=0.08))
    wall = np.full((60, 80), 1500, np.uint16)           # a wall 1.5 m ahead, along z
    rng = np.random.default_rng(0)
    for x in (0.0, 0.3):
        noisy = (wall + rng.normal(0, 8, wall.shape)).astype(np.uint16)
        fusion.integrate(noisy, INTR, _pose(x))
    pts, col = fusion.extract()
    assert fusion.frames == 2 and len(pts) > 500 and col.shape == pts.shape
    assert np.abs(pts[:, 2] - 1.5).max() < 0.03        # the fused surface is the wall
    assert pts[:, 0].max() - pts[:, 0].min() > 1.3 + 0.25   # both views' extents together
    write_cloud(str(tmp_path / 'ref.ply'), pts, col)
    import open3d as o3d
    assert len(o3d.io.read_point_cloud(str(tmp_path / 'ref.ply')).points) == len(pts)


def test_out_of_range_readings_are_ignored():
    fusion = ReferenceFusion(ReferenceConfig(voxel=0.02, truncation=0.08, max_depth=2.0))
    far = np.full((60, 80), 3000, np.uint16)
    fusion.integrate(far, INTR, _pose(0.0))
    assert len(fusion.extract()[0]) == 0


def test_bad_input():
    fusion = ReferenceFusion()
    with pytest.raises(ValueError, match='intrinsics'):
        fusion.integrate(np.zeros((10, 10), np.uint16), INTR, np.eye(4))
    with pytest.raises(ValueError, match='T_world_camera'):
        fusion.integrate(np.zeros((60, 80), np.uint16), INTR, np.eye(3))
    with pytest.raises(ValueError, match='rgb'):
        fusion.integrate(np.zeros((60, 80), np.uint16), INTR, np.eye(4), np.zeros((60, 80), np.uint8))
    with pytest.raises(ValueError, match='truncation'):
        ReferenceFusion(ReferenceConfig(voxel=0.05, truncation=0.01))
    with pytest.raises(ValueError, match='uint16'):
        depth_in_metres(np.zeros((4, 4), np.int32))
    m = depth_in_metres(np.array([[np.nan, 1.0]], np.float32))
    assert m.tolist() == [[0.0, 1.0]]
