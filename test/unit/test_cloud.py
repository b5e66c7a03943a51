"""semantic_mapping.cloud: voxel downsampling, SOR/ROR, clean_cloud and oriented boxes."""

import numpy as np
import open3d as o3d
import pytest

from semantic_mapping.cloud import (STAGES, CloudFilterConfig, clean_cloud, oriented_box, pca_box,
                                    radius_outlier_removal, statistical_outlier_removal,
                                    voxel_downsample)
from semantic_mapping.config import ConfigError, config_from_dict


def box_surface(rng, size=(0.4, 0.3, 0.2), n=20000, center=(1.0, 2.0, 0.5)):
    """Points on the surface of an axis-aligned box, (n, 3) float32."""
    size = np.asarray(size)
    face = rng.integers(0, 6, n)
    u = rng.uniform(-0.5, 0.5, (n, 3)) * size
    axis = face % 3
    sign = np.where(face < 3, 0.5, -0.5)
    u[np.arange(n), axis] = sign * size[axis]
    return (u + np.asarray(center)).astype(np.float32)


def corners(box):
    s = np.array([[i, j, k] for i in (-.5, .5) for j in (-.5, .5) for k in (-.5, .5)])
    return box.center + (s * box.extent) @ box.R.T


def inside(box, pts, tol=1e-4):
    local = (np.asarray(pts, np.float64) - box.center) @ box.R
    return np.all(np.abs(local) <= box.extent / 2 + tol, axis=1)


# ------------------------------------------------------------------------------------- voxel

def test_voxel_downsample_one_centroid_per_voxel():
    # two tight clusters inside two distinct 0.1 m voxels -> their two centroids
    rng = np.random.default_rng(1)
    a = rng.uniform(0.01, 0.04, (50, 3))
    b = rng.uniform(0.21, 0.24, (70, 3))
    out = voxel_downsample(np.vstack([a, b]).astype(np.float32), 0.1)
    assert out.dtype == np.float32 and out.shape == (2, 3)
    out = out[np.argsort(out[:, 0])]
    np.testing.assert_allclose(out[0], a.mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(out[1], b.mean(axis=0), atol=1e-6)


def test_voxel_downsample_bounds_density_and_off_switch():
    rng = np.random.default_rng(2)
    pts = box_surface(rng)
    out = voxel_downsample(pts, 0.03)
    assert 100 < out.shape[0] < 2000
    # every output point is a centroid of input points: inside the input's bounds
    assert np.all(out.min(axis=0) >= pts.min(axis=0) - 1e-6)
    assert np.all(out.max(axis=0) <= pts.max(axis=0) + 1e-6)
    # one point per voxel: no duplicates
    assert np.unique(np.round(out, 5), axis=0).shape[0] == out.shape[0]
    np.testing.assert_array_equal(voxel_downsample(pts, 0.0), pts)


def test_functions_accept_empty_tiny_and_nonfinite_input():
    empty = np.zeros((0, 3), np.float32)
    for fn in (lambda p: voxel_downsample(p, 0.03),
               lambda p: statistical_outlier_removal(p, 20, 2.0),
               lambda p: radius_outlier_removal(p, 3, 0.05)):
        assert fn(empty).shape == (0, 3)
        assert fn(np.zeros((0,))).shape == (0, 3)
        one = fn(np.array([[1.0, 2.0, 3.0]]))
        assert one.dtype == np.float32 and one.shape[1] == 3
        bad = np.array([[np.nan, 0, 0], [np.inf, 1, 1], [0, 0, -np.inf]], np.float32)
        assert fn(bad).shape == (0, 3)
    with pytest.raises(ValueError):
        voxel_downsample(np.zeros((4, 2)), 0.03)


# ------------------------------------------------------------------------------ outlier removal

def test_statistical_outlier_removal_removes_far_points_keeps_object():
    rng = np.random.default_rng(3)
    obj = voxel_downsample(box_surface(rng), 0.03)
    far = np.array([[5.0, 5.0, 5.0], [-3.0, 1.0, 0.0], [1.0, 2.0, 4.0]], np.float32)
    out = statistical_outlier_removal(np.vstack([obj, far]), 20, 2.0)
    for p in far:
        assert not np.any(np.all(np.isclose(out, p), axis=1)), p
    assert out.shape[0] >= 0.95 * obj.shape[0]


def test_radius_outlier_removal_counts_other_points():
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [5, 5, 5]], np.float32)
    np.testing.assert_array_equal(radius_outlier_removal(pts, 1, 0.05), pts[:2])
    assert radius_outlier_removal(pts, 2, 0.05).shape == (0, 3)
    np.testing.assert_array_equal(radius_outlier_removal(pts, 0, 0.05), pts)


def test_radius_outlier_removal_removes_isolated_noise_keeps_object():
    rng = np.random.default_rng(4)
    obj = voxel_downsample(box_surface(rng), 0.03)
    noise = rng.uniform(-2, 4, (30, 3)).astype(np.float32)
    noise = noise[np.min(np.linalg.norm(noise[:, None] - obj[None], axis=2), axis=1) > 0.3]
    out = radius_outlier_removal(np.vstack([obj, noise]), 4, 0.08)
    assert out.shape[0] == obj.shape[0]
    np.testing.assert_array_equal(out, obj)


def test_clean_cloud_keeps_the_object_and_reports_each_stage():
    rng = np.random.default_rng(5)
    obj = box_surface(rng, n=30000)
    # sparse flying pixels around the object and a few far-away ones
    halo = (obj[:40] + rng.normal(0, 0.3, (40, 3))).astype(np.float32)
    far = rng.uniform(3, 6, (20, 3)).astype(np.float32)
    nan = np.full((10, 3), np.nan, np.float32)
    raw = np.vstack([obj, halo, far, nan])
    cfg = CloudFilterConfig()
    out, counts = clean_cloud(raw, cfg)
    assert tuple(counts) == STAGES
    assert counts['input'] == raw.shape[0] and counts['finite'] == raw.shape[0] - 10
    assert counts['finite'] >= counts['voxel'] >= counts['sor'] >= counts['ror'] == out.shape[0]
    assert out.dtype == np.float32
    assert not np.any(out > 2.5)  # far points gone
    # the object survives: it still spans the ground-truth box, and next to no
    # point is left away from its surface
    assert np.all(out.min(axis=0) <= obj.min(axis=0) + 0.03)  # not shrunk
    assert np.all(out.max(axis=0) >= obj.max(axis=0) - 0.03)
    lo, hi = obj.min(axis=0) - 0.05, obj.max(axis=0) + 0.05
    assert np.mean(np.any((out < lo) | (out > hi), axis=1)) < 0.01
    ref = voxel_downsample(obj, cfg.voxel_size).shape[0]
    assert out.shape[0] >= 0.9 * ref


def test_clean_cloud_stops_below_min_points():
    cfg = CloudFilterConfig(min_points=5)
    out, counts = clean_cloud(np.array([[0, 0, 0], [1, 1, 1]], np.float32), cfg)
    assert out.shape == (2, 3) and counts == {'input': 2, 'finite': 2, 'voxel': 2, 'sor': 2,
                                              'ror': 2}
    out, counts = clean_cloud(np.zeros((0, 3), np.float32), cfg)
    assert out.shape == (0, 3) and set(counts.values()) == {0}


def test_config_validation_and_defaults():
    cfg = CloudFilterConfig()
    assert cfg.voxel_size == 0.03  # thesis 4.1.3
    with pytest.raises(ValueError):
        CloudFilterConfig(voxel_size=-0.1)
    with pytest.raises(ValueError):
        CloudFilterConfig(ror_nb_points=3, ror_radius=0.0)
    with pytest.raises(ConfigError):
        config_from_dict(CloudFilterConfig, {'min_points': 0})
    assert config_from_dict(CloudFilterConfig, {'voxel_size': 0}).voxel_size == 0.0


# --------------------------------------------------------------------------------------- boxes

def test_oriented_box_of_a_rotated_box_matches_open3d_and_encloses():
    rng = np.random.default_rng(6)
    pts = box_surface(rng, size=(0.6, 0.3, 0.1), n=5000, center=(0, 0, 0))
    a = 0.5
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pts = (pts @ Rz.T + [1.0, -2.0, 0.7]).astype(np.float32)
    box = oriented_box(pts)
    assert np.isclose(np.linalg.det(box.R), 1.0)
    np.testing.assert_allclose(np.sort(box.extent), [0.1, 0.3, 0.6], atol=0.01)
    np.testing.assert_allclose(box.center, [1.0, -2.0, 0.7], atol=0.01)
    assert inside(box, pts).all()
    ref = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64))) \
        .get_minimal_oriented_bounding_box()
    np.testing.assert_allclose(np.prod(box.extent), np.prod(ref.extent), rtol=1e-6)
    np.testing.assert_allclose(box.center, ref.center, atol=1e-6)


@pytest.mark.parametrize('name', ['empty', 'one', 'two', 'three', 'repeated', 'collinear',
                                  'coplanar', 'nan_only'])
def test_oriented_box_degenerate_never_raises(name):
    rng = np.random.default_rng(7)
    clouds = {
        'empty': np.zeros((0, 3)),
        'one': np.array([[1.0, 2.0, 3.0]]),
        'two': np.array([[0.0, 0, 0], [1.0, 0, 0]]),
        'three': np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]),
        'repeated': np.tile([[0.5, 0.5, 0.5]], (10, 1)),
        'collinear': np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 0.5]),
        'coplanar': np.c_[rng.uniform(0, 1, (200, 2)), np.full(200, 0.8)],
        'nan_only': np.full((5, 3), np.nan),
    }
    pts = clouds[name].astype(np.float32)
    box = oriented_box(pts, min_extent=0.005)
    finite = pts[np.isfinite(pts).all(axis=1)]
    for v in (box.center, box.R, box.extent):
        assert np.isfinite(v).all()
    assert np.isclose(np.linalg.det(box.R), 1.0)
    if finite.shape[0] == 0:
        np.testing.assert_array_equal(box.extent, 0.0)
        return
    assert np.all(box.extent >= 0.005 - 1e-12)
    assert inside(box, finite).all()


def test_coplanar_box_is_thin_and_aligned_with_the_plane():
    rng = np.random.default_rng(8)
    pts = np.c_[rng.uniform(0, 1, (300, 1)), rng.uniform(0, 0.5, (300, 1)), np.full((300, 1), 0.8)]
    box = oriented_box(pts.astype(np.float32), min_extent=0.01)
    np.testing.assert_allclose(box.extent[2], 0.01)  # smallest axis = plane normal
    assert abs(abs(box.R[2, 2]) - 1.0) < 1e-6
    np.testing.assert_allclose(box.center[2], 0.8, atol=1e-6)


def test_pca_box_axes_follow_the_spread():
    rng = np.random.default_rng(9)
    pts = rng.normal(0, [1.0, 0.3, 0.1], (2000, 3))
    box = pca_box(pts)
    assert abs(abs(box.R[0, 0]) - 1) < 0.05 and abs(abs(box.R[2, 2]) - 1) < 0.05
    assert box.extent[0] > box.extent[1] > box.extent[2]
    assert inside(box, pts).all()
    assert len(corners(box)) == 8


# ------------------------------------------------------------------ equivalence with Open3D

def _o3d(pts):
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(pts, np.float64)))


def _noisy_object(seed, n=6000):
    rng = np.random.default_rng(seed)
    obj = box_surface(rng, size=(0.5, 0.4, 0.3), n=n)
    halo = (obj[:60] + rng.normal(0, 0.15, (60, 3))).astype(np.float32)
    far = rng.uniform(-3, 3, (15, 3)).astype(np.float32)
    return np.vstack([obj, halo, far])


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_outlier_filters_match_open3d(seed):
    # SOR and ROR run on one scipy cKDTree query; they must keep exactly Open3D's points
    pts = voxel_downsample(_noisy_object(seed), 0.03)
    for k, ratio in ((20, 2.0), (8, 1.0), (50, 0.5)):
        _, idx = _o3d(pts).remove_statistical_outlier(nb_neighbors=min(k, len(pts) - 1),
                                                      std_ratio=ratio)
        np.testing.assert_array_equal(statistical_outlier_removal(pts, k, ratio),
                                      pts[np.asarray(idx)])
    for nb, r in ((4, 0.08), (1, 0.03), (12, 0.06)):
        _, idx = _o3d(pts).remove_radius_outlier(nb_points=nb, radius=r)
        np.testing.assert_array_equal(radius_outlier_removal(pts, nb, r), pts[np.asarray(idx)])


@pytest.mark.parametrize('cfg', [CloudFilterConfig(),
                                 CloudFilterConfig(sor_nb_neighbors=6, ror_nb_points=10,
                                                   ror_radius=0.1),
                                 CloudFilterConfig(sor_nb_neighbors=0),
                                 CloudFilterConfig(ror_nb_points=0),
                                 CloudFilterConfig(voxel_size=0.0, sor_nb_neighbors=10)])
def test_clean_cloud_matches_the_open3d_chain(cfg):
    raw = _noisy_object(3, n=3000)
    out, counts = clean_cloud(raw, cfg)
    pcd = _o3d(raw)
    if cfg.voxel_size > 0:
        pcd = pcd.voxel_down_sample(cfg.voxel_size)
    assert counts['voxel'] == len(pcd.points)
    if cfg.sor_nb_neighbors > 0:
        pcd, _ = pcd.remove_statistical_outlier(
            nb_neighbors=min(cfg.sor_nb_neighbors, len(pcd.points) - 1),
            std_ratio=cfg.sor_std_ratio)
    assert counts['sor'] == len(pcd.points)
    if cfg.ror_nb_points > 0:
        pcd, _ = pcd.remove_radius_outlier(nb_points=cfg.ror_nb_points, radius=cfg.ror_radius)
    ref = np.asarray(pcd.points, np.float32)
    assert counts['ror'] == out.shape[0] == ref.shape[0]
    np.testing.assert_array_equal(out, ref)  # same points, same order


def test_radius_counts_beyond_the_neighbour_lists():
    # dense patch: every point has far more than ror_nb_points + 1 neighbours within the
    # radius, so the k-nearest lists cannot hold them all; where SOR removed some of a kept
    # point's nearest, the exact ball query must decide, as Open3D counts
    rng = np.random.default_rng(11)
    patch = np.c_[rng.uniform(0, 0.2, (2000, 2)), rng.normal(0, 0.002, 2000)].astype(np.float32)
    cfg = CloudFilterConfig(voxel_size=0.0, sor_nb_neighbors=3, sor_std_ratio=0.3,
                            ror_nb_points=30, ror_radius=0.02)
    out, counts = clean_cloud(patch, cfg)
    pcd, _ = _o3d(patch).remove_statistical_outlier(nb_neighbors=3, std_ratio=0.3)
    pcd, _ = pcd.remove_radius_outlier(nb_points=30, radius=0.02)
    np.testing.assert_array_equal(out, np.asarray(pcd.points, np.float32))
    assert 0 < counts['ror'] < counts['sor'] < counts['voxel']
