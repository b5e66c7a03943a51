"""Mapping core: depth decoding, mask erosion, back-projection, per-object and per-frame mapping."""

import os

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import require_shared
from semantic_mapping.cloud import CloudFilterConfig
from semantic_mapping.config import ConfigError, config_from_dict, load_yaml
from semantic_mapping.geometry import CameraIntrinsics, make_transform
from semantic_mapping.mapping import (FrameError, MappingConfig, backproject, decode_depth,
                                      erode_mask, map_frame, map_instance, project_masked)
from semantic_mapping.mapping.pipeline import object_stride
from semantic_mapping.types import DetectionFrame, Instance

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
INTR = CameraIntrinsics(fx=500.0, fy=520.0, cx=319.5, cy=241.0, width=640, height=480)


def raw_cfg(**kw):
    """No erosion and no cleaning: the projection's points as they are."""
    off = CloudFilterConfig(voxel_size=0.0, sor_nb_neighbors=0, ror_nb_points=0, min_points=1)
    kw.setdefault('cloud', off)
    kw.setdefault('erosion_kernel', 0)
    kw.setdefault('pixel_stride', 1)
    return MappingConfig(**kw)


def box_instance(x, y, w, h, label='thing', mask=None, **kw):
    m = np.ones((h, w), bool) if mask is None else mask
    return Instance(class_id=kw.pop('class_id', 3), label=label, score=kw.pop('score', 0.9),
                    box=(x, y, w, h), mask=m, track_id=kw.pop('track_id', 7))


def expected_points(x, y, w, h, z, intr=INTR):
    """float64 reference of X = (u - cx) Z / fx, Y = (v - cy) Z / fy for a constant-depth box."""
    v, u = np.mgrid[y:y + h, x:x + w]
    u, v = u.ravel().astype(np.float64), v.ravel().astype(np.float64)
    return np.c_[(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, np.full(u.size, z)]


# ------------------------------------------------------------------------------------- config

def test_config_defaults_match_yaml():
    assert config_from_dict(MappingConfig, load_yaml(os.path.join(ROOT, 'config', 'mapping.yaml'))) \
        == MappingConfig()
    assert MappingConfig().cloud.voxel_size == 0.03


@pytest.mark.parametrize('bad', [{'depth_scale': 0.0}, {'min_depth': 3.0, 'max_depth': 2.0},
                                 {'pixel_stride': 0}, {'box': 'fancy'}, {'erosion_kernel': -1},
                                 {'cloud': {'voxel_size': -1.0}}, {'cloud': {'voxle_size': 0.1}}])
def test_config_rejects_bad_values(bad):
    with pytest.raises(ConfigError):
        config_from_dict(MappingConfig, bad)


# -------------------------------------------------------------------------------------- depth

def test_decode_depth_units_and_invalid_values():
    raw = np.array([[0, 1000, 2500], [65535, 50, 7000]], np.uint16)
    z = decode_depth(raw, 0.001, min_depth=0.1, max_depth=6.0)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z[0, 1:], [1.0, 2.5])
    assert np.isnan(z[0, 0]) and np.isnan(z[1]).all()  # 0, too far, too near
    f = np.array([[np.nan, np.inf, -np.inf, 0.0, -1.0, 1.25]], np.float32)
    zf = decode_depth(f, 0.001, 0.1, 6.0)
    assert np.isnan(zf[0, :5]).all() and zf[0, 5] == np.float32(1.25)
    # the scale applies to 16UC1 only (TUM: 1/5000 m)
    np.testing.assert_allclose(decode_depth(np.array([[5000]], np.uint16), 1 / 5000.0), [[1.0]])
    with pytest.raises(ValueError):
        decode_depth(np.zeros((2, 2), np.int32))


# ------------------------------------------------------------------------------------ erosion

def test_erosion_removes_boundary_pixels():
    m = np.ones((10, 12), bool)
    e = erode_mask(m, 3, 1)
    assert e.dtype == bool and e.shape == m.shape
    # the box edges are the mask's boundary: one pixel goes on every side
    assert e[1:-1, 1:-1].all() and e.sum() == 8 * 10
    assert erode_mask(m, 5, 1).sum() == 6 * 8
    assert erode_mask(m, 3, 2).sum() == 6 * 8
    # a hole grows too
    m[5, 6] = False
    assert not erode_mask(m, 3, 1)[4:7, 5:8].any()
    np.testing.assert_array_equal(erode_mask(m, 0, 1), m)
    np.testing.assert_array_equal(erode_mask(m, 5, 0), m)
    assert erode_mask(np.zeros((0, 0), bool), 3).shape == (0, 0)


def test_one_pixel_mask_gives_no_object_not_a_crash():
    depth = np.full((480, 640), 1500, np.uint16)
    inst = box_instance(100, 100, 1, 1)
    r = map_instance(inst, depth, INTR, np.eye(4), MappingConfig())
    assert r.obj is None and r.reason == 'too_few_points'
    assert r.counts['mask'] == 1 and r.counts['eroded'] == 0 and r.counts['projected'] == 0
    # without erosion it survives projection but is far below min_points
    r = map_instance(inst, depth, INTR, np.eye(4), MappingConfig(erosion_kernel=0))
    assert r.obj is None and r.counts['projected'] == 1


def test_empty_box_and_all_invalid_depth_give_no_object():
    depth = np.zeros((480, 640), np.uint16)
    frame = DetectionFrame(1.0, 'cam', [box_instance(10, 10, 30, 20), box_instance(0, 0, 0, 0)],
                           depth, INTR)
    res = map_frame(frame, np.eye(4), MappingConfig())
    assert res.objects == [] and res.dropped() == {'too_few_points': 2}


# --------------------------------------------------------------------------------- projection

def test_plane_at_known_depth_projects_to_exact_points():
    z = 2.0
    depth = np.full((480, 640), int(z * 1000), np.uint16)
    x, y, w, h = 100, 50, 40, 30
    pts = backproject(decode_depth(depth[y:y + h, x:x + w]), None, INTR, (x, y))
    assert pts.dtype == np.float32 and pts.shape == (w * h, 3)
    np.testing.assert_allclose(pts, expected_points(x, y, w, h, z), rtol=0, atol=1e-6)
    # and through the per-object pipeline (no erosion, no cleaning), label etc. carried over
    inst = box_instance(x, y, w, h, label='plane', class_id=11, score=0.75, track_id=42)
    r = map_instance(inst, depth, INTR, np.eye(4), raw_cfg(), stamp=12.5)
    np.testing.assert_allclose(r.obj.points, expected_points(x, y, w, h, z), atol=1e-6)
    o = r.obj
    assert (o.label, o.class_id, o.track_id, o.id, o.stamp, o.frame_id) == \
        ('plane', 11, 42, 0, 12.5, 'map')
    assert o.score == pytest.approx(0.75)
    np.testing.assert_allclose(o.centroid, expected_points(x, y, w, h, z).mean(axis=0), atol=1e-6)


def test_projection_follows_the_mask_and_stride():
    depth = np.full((480, 640), 1000, np.uint16)
    mask = np.zeros((20, 20), bool)
    mask[5, 7] = mask[12, 3] = True
    pts = backproject(decode_depth(depth[30:50, 200:220]), mask, INTR, (200, 30))
    ref = np.array([[(207 - INTR.cx) / INTR.fx, (35 - INTR.cy) / INTR.fy, 1.0],
                    [(203 - INTR.cx) / INTR.fx, (42 - INTR.cy) / INTR.fy, 1.0]])
    np.testing.assert_allclose(pts, ref, atol=1e-6)
    full = backproject(decode_depth(depth[30:50, 200:220]), None, INTR, (200, 30), stride=2)
    assert full.shape[0] == 100  # every other row and column
    np.testing.assert_allclose(full[1], [(202 - INTR.cx) / INTR.fx, (30 - INTR.cy) / INTR.fy, 1])


@pytest.mark.parametrize('z, expected', [(1.0, 5), (1.5, 3), (2.5, 2), (4.0, 2), (0.5, 10)])
def test_object_stride_keeps_voxel_samples_pixels_per_voxel_edge(z, expected):
    # floor(0.03 m * 500 px / (3 * z)), never finer than pixel_stride (2)
    cfg = MappingConfig()
    assert (cfg.voxel_samples, cfg.pixel_stride, cfg.cloud.voxel_size) == (3, 2, 0.03)
    depth = np.full((200, 300), int(round(z * 1000)), np.uint16)
    mask = np.ones((200, 300), bool)
    assert object_stride(depth, mask, INTR, cfg) == expected
    # metres (32FC1) give the same stride
    assert object_stride(depth.astype(np.float32) / 1000, mask, INTR, cfg) == expected


def test_object_stride_uses_the_median_depth_of_the_mask_and_falls_back():
    cfg = MappingConfig()
    depth = np.full((160, 160), 1000, np.uint16)
    depth[:, 100:] = 4000                    # background beside the object, outside its mask
    mask = np.zeros((160, 160), bool)
    mask[:, :100] = True
    assert object_stride(depth, mask, INTR, cfg) == 5
    mask[:, 100:120] = True                  # a minority of far pixels: the median holds
    assert object_stride(depth, mask, INTR, cfg) == 5
    # a small mask keeps STRIDE_MIN_SAMPLES samples: 40 x 40 px -> stride <= 2.5
    small = np.zeros((160, 160), bool)
    small[:40, :40] = True
    assert object_stride(depth, small, INTR, cfg) == 2
    small[:64, :64] = True                   # 4096 px: at most stride 4
    assert object_stride(depth, small, INTR, cfg) == 4
    # off, no voxel grid, no valid depth, a mask the probe grid misses: pixel_stride
    assert object_stride(depth, mask, INTR, MappingConfig(voxel_samples=0)) == 2
    assert object_stride(depth, mask, INTR, MappingConfig(cloud={'voxel_size': 0.0})) == 2
    assert object_stride(np.zeros_like(depth), mask, INTR, cfg) == 2
    off_grid = np.ones((160, 160), bool)
    off_grid[::8, ::8] = False               # no pixel on the every-8th-pixel probe grid
    assert object_stride(np.full_like(depth, 1000), off_grid, INTR, cfg) == 5
    assert object_stride(depth, np.zeros((160, 160), bool), INTR, cfg) == 2
    with pytest.raises(ConfigError):
        config_from_dict(MappingConfig, {'voxel_samples': -1})


def test_near_object_at_a_coarse_stride_keeps_its_voxels():
    # a 0.6 x 0.4 m plane 1 m away: stride 5 instead of 2 projects ~6x fewer pixels, and the
    # voxelized cloud covers the same surface as densely (>= 3 pixels reach each voxel edge)
    depth = np.full((480, 640), 1000, np.uint16)
    x, y, w, h = 170, 140, 300, 200
    inst = box_instance(x, y, w, h, label='plane')
    cloud = CloudFilterConfig(voxel_size=0.03, sor_nb_neighbors=0, ror_nb_points=0,
                              min_points=1)
    fine = map_instance(inst, depth, INTR, np.eye(4), MappingConfig(voxel_samples=0,
                                                                    cloud=cloud, box='none'))
    coarse = map_instance(inst, depth, INTR, np.eye(4), MappingConfig(cloud=cloud, box='none'))
    assert fine.counts['projected'] > 5.5 * coarse.counts['projected']
    a, b = fine.obj.points, coarse.obj.points
    assert 0.9 * a.shape[0] <= b.shape[0] <= 1.1 * a.shape[0]
    gap, _ = cKDTree(b).query(a)             # every fine voxel has a coarse one beside it
    assert gap.max() < 0.03


@pytest.mark.parametrize('dtype', [np.uint16, np.float32, np.float64])
@pytest.mark.parametrize('stride', [1, 2, 3])
def test_project_masked_equals_decode_then_backproject(dtype, stride):
    # decoding only the sampled mask pixels gives the very same points, in the same order
    rng = np.random.default_rng(stride)
    h, w = 61, 47
    if dtype == np.uint16:
        depth = rng.integers(0, 7000, (h, w)).astype(np.uint16)
        depth[rng.random((h, w)) < 0.1] = 0
    else:
        depth = rng.uniform(-1.0, 7.0, (h, w)).astype(dtype)
        bad = rng.random((h, w))
        depth[bad < 0.05] = np.nan
        depth[(bad >= 0.05) & (bad < 0.08)] = np.inf
        depth[(bad >= 0.08) & (bad < 0.1)] = 0.0
    mask = rng.random((h, w)) < 0.7
    T = make_transform(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [0.5, -1.0, 1.2])
    for T_wc in (None, T):
        ref = backproject(decode_depth(depth, 0.001, 0.3, 5.5), mask, INTR, (13, 200), stride,
                          T_wc)
        got = project_masked(depth, mask, INTR, (13, 200), stride, 0.001, 0.3, 5.5, T_wc)
        assert got.dtype == np.float32 and ref.shape[0] > 0
        np.testing.assert_array_equal(got, ref)
    with pytest.raises(ValueError):
        project_masked(np.zeros((h, w), np.int32), mask, INTR)


def test_world_transform_applied():
    a = 0.7
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    T = make_transform(R, [1.0, -2.0, 0.5])
    depth = np.full((480, 640), 1800, np.uint16)
    inst = box_instance(300, 200, 20, 10)
    r = map_instance(inst, depth, INTR, T, raw_cfg())
    ref = expected_points(300, 200, 20, 10, 1.8) @ R.T + [1.0, -2.0, 0.5]
    np.testing.assert_allclose(r.obj.points, ref, atol=2e-6)


def test_16uc1_and_32fc1_give_the_same_cloud_and_invalid_depth_makes_no_points():
    rng = np.random.default_rng(0)
    mm = rng.integers(400, 4000, (480, 640)).astype(np.uint16)
    mm[rng.random((480, 640)) < 0.2] = 0
    metres = mm.astype(np.float32) / 1000.0
    metres[mm == 0] = np.nan
    inst = box_instance(150, 100, 200, 150)
    cfg = MappingConfig()  # erosion and all filters on
    a = map_instance(inst, mm, INTR, np.eye(4), cfg)
    b = map_instance(inst, metres, INTR, np.eye(4), cfg)
    assert a.counts == b.counts
    np.testing.assert_allclose(a.obj.points, b.obj.points, atol=1e-5)
    # every special float value at once: none becomes a point
    bad = metres.copy()
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -2.0, 0.05, 9.0], np.float32)
    bad[100:250, 150:350] = specials[rng.integers(0, specials.size, (150, 200))]
    keep = rng.random((150, 200)) < 0.5
    bad[100:250, 150:350][keep] = 1.5
    r = map_instance(inst, bad, INTR, np.eye(4), raw_cfg())
    assert r.counts['projected'] == int(keep.sum())
    np.testing.assert_allclose(r.obj.points[:, 2], 1.5)


def test_outlier_removal_removes_flying_pixels_and_keeps_the_object():
    rng = np.random.default_rng(1)
    depth = np.zeros((480, 640), np.uint16)
    depth[150:300, 200:400] = 1500  # a box face 1.5 m away, 0.6 x 0.45 m
    depth[150:300, 200:400] += rng.integers(0, 5, (150, 200)).astype(np.uint16)
    mask = np.ones((150, 200), bool)
    # flying pixels inside the mask: far behind and in front of the object
    idx = rng.choice(150 * 200, 60, replace=False)
    depth[150:300, 200:400].reshape(-1)[idx[:30]] = 4500
    depth[150:300, 200:400].reshape(-1)[idx[30:]] = 400
    inst = box_instance(200, 150, 200, 150, mask=mask)
    r = map_instance(inst, depth, INTR, np.eye(4), MappingConfig(erosion_kernel=0, box='minimal'))
    z = r.obj.points[:, 2]
    assert np.all((z > 1.45) & (z < 1.56)), (z.min(), z.max())
    ref = map_instance(inst, np.where(depth > 4000, 1500, np.where(depth < 1000, 1500, depth))
                       .astype(np.uint16), INTR, np.eye(4), MappingConfig(erosion_kernel=0))
    assert r.counts['ror'] >= 0.9 * ref.counts['ror']
    assert r.counts['voxel'] > r.counts['ror']  # the filters did remove something
    ext = r.obj.box.extent
    assert sorted(ext)[-1] == pytest.approx(0.6, abs=0.05)


# ------------------------------------------------------------------------------ frame checks

def test_frame_errors():
    depth = np.full((480, 640), 1000, np.uint16)
    good = DetectionFrame(1.0, 'cam', [box_instance(10, 10, 30, 20)], depth, INTR)
    assert len(map_frame(good, np.eye(4), MappingConfig()).objects) == 1
    with pytest.raises(FrameError, match='camera_info says 640x480'):
        map_frame(DetectionFrame(1.0, 'cam', [], depth[:240, :320], INTR), np.eye(4),
                  MappingConfig())
    with pytest.raises(FrameError, match='outside the 640x480 depth image'):
        map_frame(DetectionFrame(1.0, 'cam', [box_instance(630, 10, 30, 20)], depth, INTR),
                  np.eye(4), MappingConfig())
    zero_f = CameraIntrinsics(0.0, 0.0, 320, 240, 640, 480)
    with pytest.raises(FrameError, match='focal length'):
        map_frame(DetectionFrame(1.0, 'cam', [], depth, zero_f), np.eye(4), MappingConfig())
    with pytest.raises(FrameError, match='finite 4x4'):
        map_frame(good, np.full((4, 4), np.nan), MappingConfig())
    with pytest.raises(FrameError, match='rigid'):
        map_frame(good, np.diag([2.0, 2.0, 2.0, 1.0]), MappingConfig())


def test_one_result_per_detection_in_order_and_low_score_skipped():
    depth = np.full((480, 640), 1200, np.uint16)
    insts = [box_instance(10 + 100 * i, 100, 60, 50, label='o%d' % i, score=s, track_id=i)
             for i, s in enumerate([0.9, 0.2, 0.8])]
    res = map_frame(DetectionFrame(3.0, 'cam', insts, depth, INTR), np.eye(4),
                    MappingConfig(min_score=0.5))
    assert [o.label for o in res.objects] == ['o0', 'o2']
    assert [o.track_id for o in res.objects] == [0, 2]
    assert res.dropped() == {'low_score': 1}
    assert [r.reason for r in res.instances] == ['', 'low_score', '']


@pytest.mark.parametrize('mode', ['minimal', 'pca', 'none'])
def test_box_modes(mode):
    depth = np.full((480, 640), 1500, np.uint16)
    depth[200:260, 300:360] = 1300  # a step: not coplanar
    r = map_instance(box_instance(280, 180, 100, 100), depth, INTR, np.eye(4),
                     MappingConfig(box=mode))
    if mode == 'none':
        np.testing.assert_array_equal(r.obj.box.extent, 0.0)
    else:
        local = (r.obj.points - r.obj.box.center) @ r.obj.box.R
        assert np.all(np.abs(local) <= r.obj.box.extent / 2 + 1e-4)


# -------------------------------------------------------------------------------- real data

REDKITCHEN_INTR = CameraIntrinsics(fx=585.0, fy=585.0, cx=320.0, cy=240.0, width=640, height=480)


def redkitchen(index, polygon, label):
    """Depth, pose (camera-to-world) and a hand-drawn polygon instance of a redkitchen frame."""
    base = require_shared('data', 'redkitchen')
    depth = cv2.imread(os.path.join(base, 'frame-%06d.depth.png' % index), cv2.IMREAD_UNCHANGED)
    assert depth is not None and depth.dtype == np.uint16 and depth.shape == (480, 640)
    T_world_camera = np.loadtxt(os.path.join(base, 'frame-%06d.pose.txt' % index))
    full = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(full, [np.array(polygon, np.int32)], 1)
    ys, xs = np.nonzero(full)
    x, y = int(xs.min()), int(ys.min())
    w, h = int(xs.max()) - x + 1, int(ys.max()) - y + 1
    inst = Instance(class_id=60, label=label, score=0.9, box=(x, y, w, h),
                    mask=full[y:y + h, x:x + w].astype(bool))
    return depth, T_world_camera, inst


def plane(points):
    """(unit normal, centroid, 90th percentile of the absolute residual) of a plane fit."""
    mu = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - mu, full_matrices=False)
    n = Vt[2]
    return n, mu, float(np.percentile(np.abs((points - mu) @ n), 90))


# table top of frame 0 (inside the wooden top, clear of the chairs; the mug and magazines on it
# are flat or small), a patch of carpet in the same frame, and the same table in frame 299
TABLE_0 = [(300, 200), (520, 215), (610, 300), (450, 355), (250, 275)]
FLOOR_0 = [(0, 400), (150, 400), (150, 479), (0, 479)]
TABLE_299 = [(130, 245), (340, 250), (340, 470), (20, 470), (30, 330)]


def test_redkitchen_table_top_is_horizontal_in_the_world_frame():
    cfg = MappingConfig()
    depth, T, table = redkitchen(0, TABLE_0, 'dining table')
    _, _, floor = redkitchen(0, FLOOR_0, 'floor')
    res = map_frame(DetectionFrame(0.0, 'kinect', [table, floor], depth, REDKITCHEN_INTR), T, cfg)
    assert [o.label for o in res.objects] == ['dining table', 'floor']
    t, f = res.objects
    assert t.points.shape[0] > 300  # ~0.8 x 0.6 m of table at 3 cm voxels
    n_t, c_t, flat_t = plane(t.points)
    n_f, c_f, _ = plane(f.points)
    assert flat_t < 0.02  # a flat top
    # the 7-Scenes world frame is not gravity-aligned: "horizontal" = parallel to the floor
    angle = np.degrees(np.arccos(min(1.0, abs(float(n_t @ n_f)))))
    assert angle < 5.0, angle
    height = abs(float((c_t - c_f) @ n_f))
    assert 0.6 < height < 0.9, height  # a dining table's height above the floor
    # the same table seen from elsewhere (frame 299) has the same world normal and height: the
    # pose is used as camera-to-world (inverted, the two views disagree by ~16 degrees)
    depth2, T2, table2 = redkitchen(299, TABLE_299, 'dining table')

    def table_plane(T_a, T_b):
        a = map_frame(DetectionFrame(0.0, 'kinect', [table], depth, REDKITCHEN_INTR), T_a, cfg)
        b = map_frame(DetectionFrame(10.0, 'kinect', [table2], depth2, REDKITCHEN_INTR), T_b, cfg)
        (na, ca, _), (nb, cb, _) = plane(a.objects[0].points), plane(b.objects[0].points)
        return np.degrees(np.arccos(min(1.0, abs(float(na @ nb))))), abs(float((cb - ca) @ na))

    angle, dh = table_plane(T, T2)
    assert angle < 3.0 and dh < 0.03, (angle, dh)
    angle_inv, _ = table_plane(np.linalg.inv(T), np.linalg.inv(T2))
    assert angle_inv > 10.0
