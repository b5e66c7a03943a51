"""tools/reference_cloud on a small simulator bag: the fused cloud lies on the scene's surfaces,
and the bag reader pairs each depth image with its colour, camera_info and T_world_camera."""

import os
import subprocess
import sys

import numpy as np
import open3d as o3d

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import SimSource
from semantic_mapping.ros.bag_rgbd import count_depth, rgbd_frames
from semantic_mapping.ros.bag_writer import record_frames
from semantic_mapping.sim.simulator import SimConfig

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMALL = dict(width=96, height=72, fx=92.0, fy=92.0, cx=47.5, cy=35.5, noise='none')


def _bag(tmp_path):
    src = SimSource(CameraConfig(sim=SimConfig(seed=1, **SMALL)), seconds=0.3)
    frames = []
    record_frames(src, str(tmp_path / 's.bag'), len(src), on_frame=frames.append)
    return str(tmp_path / 's.bag'), frames


def test_reader_gives_each_depth_its_pose(tmp_path):
    bag, frames = _bag(tmp_path)
    got = list(rgbd_frames(bag))
    assert count_depth(bag) == len(frames) == len(got) == 9
    for f, g in zip(frames, got):
        np.testing.assert_array_equal(g.depth, f.depth)
        np.testing.assert_array_equal(g.rgb, f.rgb)
        assert abs(g.stamp - f.stamp) < 1e-6 and g.intrinsics.fx == 92.0
        # the published tf chain (exact odometry) gives the simulator's true camera pose
        np.testing.assert_allclose(g.T_world_camera, f.truth.T_map_camera, atol=1e-6)
    assert len(list(rgbd_frames(bag, every=3))) == 3


def test_tool_fuses_the_scene(tmp_path):
    bag, frames = _bag(tmp_path)
    out = str(tmp_path / 'ref.ply')
    p = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'reference_cloud'), '--bag', bag,
                        '--out', out, '--voxel', '0.02', '--truncation', '0.08', '--no-progress'],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    pts = np.asarray(o3d.io.read_point_cloud(out).points)
    assert len(pts) > 500
    # every fused point lies near a surface one of the frames saw (its back-projected depth)
    seen = []
    for f in frames:
        v, u = np.nonzero(f.depth)
        z = f.depth[v, u] * 1e-3
        cam = np.stack([(u - 47.5) * z / 92.0, (v - 35.5) * z / 92.0, z, np.ones_like(z)], 1)
        seen.append((f.truth.T_map_camera @ cam.T).T[:, :3])
    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack(seen))))
    d = np.array([np.sqrt(tree.search_knn_vector_3d(q, 1)[2][0]) for q in pts[::20]])
    assert np.median(d) < 0.02 and np.percentile(d, 95) < 0.06


def test_tool_refuses_a_bag_without_depth(tmp_path):
    empty = str(tmp_path / 'e.bag')
    import rosbag
    rosbag.Bag(empty, 'w').close()
    p = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'reference_cloud'), '--bag', empty,
                        '--out', str(tmp_path / 'r.ply')], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and 'has no' in p.stderr
