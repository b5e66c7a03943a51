"""Fuzz tests (hypothesis) of cloud cleaning and the oriented bounding box (semantic_mapping.cloud).

- voxel / SOR / ROR never add points, never raise (empty, 1 point, duplicates, NaN rows, huge
  and tiny coordinates); the voxel centroids lie in the input's region; SOR and ROR keep a
  subsequence of their input; ``clean_cloud`` is the three stages in turn (with its early stop)
  and its counts add up.
- the oriented box contains every point, has a right-handed rotation and sides >= min_extent,
  also for degenerate clouds (1 point, collinear, coplanar, duplicates, huge/tiny coordinates).
- on random clouds the filters and the box agree with Open3D's (the reference the module
  follows).
Settings: ``fuzz_common``.
"""

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fuzz_common import fuzz, rotations
from semantic_mapping import cloud
from semantic_mapping.cloud import CloudFilterConfig

voxels = st.sampled_from([0.0, 0.001, 0.01, 0.03, 0.05, 0.2, 1.0])


@st.composite
def nasty_clouds(draw, max_points=60):
    """Clouds that exercise edge cases: grids, duplicates, NaN/inf rows, huge/tiny scales."""
    kind = draw(st.sampled_from(['random', 'duplicates', 'grid', 'nonfinite', 'scaled']))
    n = draw(st.integers(0, max_points))
    if kind == 'random':
        return draw(arrays(np.float64, (n, 3), elements=st.floats(-3.0, 3.0)))
    if kind == 'duplicates':
        base = draw(arrays(np.float64, (draw(st.integers(1, 4)), 3), elements=st.floats(-2, 2)))
        return base[draw(arrays(np.int64, n, elements=st.integers(0, base.shape[0] - 1)))]
    if kind == 'grid':
        step = draw(st.sampled_from([0.01, 0.03, 0.05, 0.1]))
        return draw(arrays(np.int64, (n, 3), elements=st.integers(-20, 20))) * step
    if kind == 'nonfinite':
        pts = draw(arrays(np.float64, (n, 3), elements=st.one_of(
            st.floats(-2, 2), st.sampled_from([np.nan, np.inf, -np.inf]))))
        return pts
    scale = draw(st.sampled_from([1e-6, 1e-3, 1e3, 1e5, 1e7]))
    offset = draw(st.sampled_from([0.0, 1e4, -1e6]))
    return draw(arrays(np.float64, (n, 3), elements=st.floats(-1.0, 1.0))) * scale + offset


def finite_f32(points):
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return p[np.isfinite(p).all(axis=1)]


def is_subsequence(sub: np.ndarray, seq: np.ndarray) -> bool:
    """True when the rows of ``sub`` appear in ``seq`` in the same order (rows compared exactly)."""
    j = 0
    for row in sub:
        while j < seq.shape[0] and not np.array_equal(seq[j], row):
            j += 1
        if j == seq.shape[0]:
            return False
        j += 1
    return True


# ---------------------------------------------------------------------------------- the filters

WIDE = np.array([[1e7, 0.0, 0.0], [0.0, 0.0, 0.0]])    # wider than Open3D's int voxel grid


@fuzz(60)
@example(points=WIDE, voxel=0.001)
@example(points=np.array([[7e7, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]), voxel=0.03)
@given(nasty_clouds(), voxels)
def test_voxel_downsample_never_adds_points_and_stays_in_the_region(points, voxel):
    src = finite_f32(points)
    out = cloud.voxel_downsample(points, voxel)
    assert out.dtype == np.float32 and out.ndim == 2 and out.shape[1] == 3
    assert out.shape[0] <= src.shape[0]
    assert (out.shape[0] == 0) == (src.shape[0] == 0)
    assert np.isfinite(out).all()
    if voxel <= 0.0 or src.shape[0] <= 1:
        np.testing.assert_array_equal(out, src)
        return
    # every centroid is a mean of input points: inside their bounding box (float32 rounding)
    s = src.astype(np.float64)
    tol = 1e-6 * (1.0 + np.abs(s).max())
    assert (out >= s.min(axis=0) - tol).all() and (out <= s.max(axis=0) + tol).all()
    # ... and within one voxel diagonal of an input point (the points of its voxel)
    d = np.sqrt(((out[:, None, :].astype(np.float64) - s[None]) ** 2).sum(axis=2)).min(axis=1)
    assert (d <= voxel * np.sqrt(3.0) + tol).all()
    # at most one point per voxel of any grid of that size: fewer points than 2^3 x the cells
    # a grid anchored at the minimum occupies
    cells = np.unique(np.floor((s - s.min(axis=0)) / voxel), axis=0).shape[0]
    assert out.shape[0] <= 8 * cells


@fuzz(60)
@given(nasty_clouds(), st.integers(-1, 30), st.sampled_from([0.01, 0.5, 1.0, 2.0, 100.0]))
def test_sor_keeps_a_subsequence(points, k, ratio):
    src = finite_f32(points)
    out = cloud.statistical_outlier_removal(points, k, ratio)
    assert out.dtype == np.float32 and out.shape[1:] == (3,)
    assert out.shape[0] <= src.shape[0]
    assert is_subsequence(out, src)
    if k <= 0 or src.shape[0] < 3:
        np.testing.assert_array_equal(out, src)


@fuzz(60)
@given(nasty_clouds(), st.integers(-1, 10), st.sampled_from([0.0, 1e-6, 0.01, 0.1, 1.0, 1e9]))
def test_ror_keeps_a_subsequence_with_enough_neighbours(points, nb, radius):
    src = finite_f32(points)
    out = cloud.radius_outlier_removal(points, nb, radius)
    assert out.dtype == np.float32 and out.shape[1:] == (3,)
    assert is_subsequence(out, src)
    if nb <= 0 or radius <= 0.0:
        np.testing.assert_array_equal(out, src)
        return
    # brute force: a kept point has >= nb other points within radius (clear cases only)
    s = src.astype(np.float64)
    if s.shape[0]:
        d = np.sqrt(((s[:, None] - s[None]) ** 2).sum(axis=2))
        others = (d <= radius).sum(axis=1) - 1
        clear_keep = (d <= radius * (1 - 1e-9)).sum(axis=1) - 1 >= nb
        clear_drop = others < nb
        kept = {r.tobytes() for r in out}
        for i in range(s.shape[0]):
            if clear_keep[i]:
                assert src[i].tobytes() in kept
            elif clear_drop[i]:
                # a duplicate of it may be kept (same coordinates); only check unique rows
                if (np.all(src == src[i], axis=1).sum() == 1):
                    assert src[i].tobytes() not in kept


@st.composite
def filter_configs(draw):
    return CloudFilterConfig(voxel_size=draw(voxels), sor_nb_neighbors=draw(st.integers(0, 25)),
                             sor_std_ratio=draw(st.sampled_from([0.5, 1.0, 2.0, 10.0])),
                             ror_nb_points=draw(st.integers(0, 8)),
                             ror_radius=draw(st.sampled_from([0.01, 0.08, 0.3, 5.0])),
                             min_points=draw(st.integers(1, 20)))


@fuzz(60)
@example(points=WIDE, cfg=CloudFilterConfig(voxel_size=0.001, sor_nb_neighbors=0, ror_nb_points=0,
                                            min_points=1))
@given(nasty_clouds(80), filter_configs())
def test_clean_cloud_is_the_three_stages_in_turn(points, cfg):
    out, counts = cloud.clean_cloud(points, cfg)
    assert tuple(counts) == cloud.STAGES
    assert counts['input'] == np.asarray(points).shape[0]
    assert counts['input'] >= counts['finite'] >= counts['voxel'] >= counts['sor'] \
        >= counts['ror'] == out.shape[0]
    assert out.dtype == np.float32 and np.isfinite(out).all()
    # the composition of the single-stage functions, with the early stop below min_points
    p = finite_f32(points)
    if p.shape[0] >= cfg.min_points:
        p = cloud.voxel_downsample(p, cfg.voxel_size)
    voxelized = p
    if p.shape[0] >= cfg.min_points:
        p = cloud.statistical_outlier_removal(p, cfg.sor_nb_neighbors, cfg.sor_std_ratio)
    if p.shape[0] >= cfg.min_points:
        p = cloud.radius_outlier_removal(p, cfg.ror_nb_points, cfg.ror_radius)
    assert counts['voxel'] == voxelized.shape[0]
    assert is_subsequence(out, voxelized)       # the output is a subset of the voxel centroids
    np.testing.assert_array_equal(out, p)


@fuzz(20)
@given(st.just(np.zeros((0, 3))) | st.just(np.zeros(0)) | st.just(np.full((4, 3), np.nan)),
       filter_configs())
def test_empty_input_is_fine(points, cfg):
    out, counts = cloud.clean_cloud(points, cfg)
    assert out.shape == (0, 3) and counts['ror'] == 0
    for f in (lambda p: cloud.voxel_downsample(p, 0.05),
              lambda p: cloud.statistical_outlier_removal(p, 10, 1.0),
              lambda p: cloud.radius_outlier_removal(p, 2, 0.1)):
        assert f(points).shape == (0, 3)
    assert np.array_equal(cloud.oriented_box(points).extent, np.zeros(3))


# ------------------------------------------------------------------------------ oriented boxes

@st.composite
def degenerate_clouds(draw):
    """1 point, duplicates, collinear, coplanar and nearly coplanar clouds at any scale."""
    kind = draw(st.sampled_from(['one', 'duplicates', 'collinear', 'coplanar', 'thin']))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = draw(st.sampled_from([1e-4, 1e-2, 1.0, 1e2, 1e4]))
    origin = draw(st.sampled_from([0.0, 1.0, -1e3, 1e5])) + rng.normal(size=3)
    n = draw(st.integers(2, 40))
    R = draw(rotations())
    flat = kind != 'thin'
    if kind == 'one':
        local = np.zeros((1, 3))
    elif kind == 'duplicates':
        local = np.repeat(rng.normal(size=(1, 3)), n, axis=0)
    elif kind == 'collinear':
        local = np.zeros((n, 3))
        local[:, 0] = rng.uniform(-1, 1, n)
    elif kind == 'coplanar':
        local = np.zeros((n, 3))
        local[:, :2] = rng.uniform(-1, 1, (n, 2))
    else:
        local = rng.uniform(-1, 1, (n, 3)) * np.array([1.0, 1.0, draw(st.sampled_from(
            [1e-9, 1e-7, 1e-6, 1e-5, 1e-3]))])
    return (local * scale) @ R.T + origin, flat


def check_box(points, box, min_extent):
    p = finite_f32(points).astype(np.float64)
    c, R, e = box.center, box.R, box.extent
    assert c.shape == (3,) and R.shape == (3, 3) and e.shape == (3,)
    assert np.isfinite(c).all() and np.isfinite(R).all() and np.isfinite(e).all()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
    p_empty = p.shape[0] == 0
    assert (e >= min_extent).all() or (p_empty and (e == 0).all())   # empty: OrientedBox.empty()
    volume = float(np.prod(e))
    assert volume >= 0.0 and np.isfinite(volume)
    if p.shape[0]:
        local = (p - c) @ R
        scale = 1.0 + np.abs(p).max() + e.max()
        slack = e / 2.0 + 1e-6 * scale
        assert (np.abs(local) <= slack).all(), 'points outside the box by %g' % (
            (np.abs(local) - e / 2.0).max())


@fuzz(60)
@given(nasty_clouds(), st.sampled_from([0.0, 0.001, 0.005, 0.1]))
def test_oriented_box_contains_every_point(points, min_extent):
    check_box(points, cloud.oriented_box(points, min_extent), min_extent)
    check_box(points, cloud.pca_box(points, min_extent), min_extent)


@fuzz(60)
@given(degenerate_clouds(), st.sampled_from([0.0, 0.005]))
def test_oriented_box_of_degenerate_clouds(case, min_extent):
    points, flat = case
    box = cloud.oriented_box(points, min_extent)
    check_box(points, box, min_extent)
    if flat:      # a flat cloud gets a flat box: its thin side is min_extent (float32 rounding)
        p = finite_f32(points).astype(np.float64)
        assert box.extent.min() <= min_extent + 1e-6 * (1.0 + np.abs(p).max())


# -------------------------------------------------------------------- agreement with Open3D

try:
    import open3d as o3d
except ImportError:       # the module does not need it; only the reference comparison does
    o3d = None
needs_open3d = pytest.mark.skipif(o3d is None, reason='open3d not installed')


def _o3d_cloud(p):
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p, dtype=np.float64)))


@st.composite
def scans(draw):
    """Continuous random clouds (no ties at voxel or radius borders): blobs plus outliers."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(5, 300))
    spread = draw(st.sampled_from([0.02, 0.1, 0.5]))
    pts = rng.normal(0.0, spread, (n, 3)) + rng.uniform(-5, 5, 3)
    m = min(draw(st.integers(0, 10)), n)
    pts[:m] += rng.uniform(-2, 2, (m, 3))
    return pts.astype(np.float32)


def rows(a):
    return sorted(map(tuple, np.asarray(a, dtype=np.float32).round(5).tolist()))


@needs_open3d
@fuzz(40)
@given(scans(), st.sampled_from([0.01, 0.03, 0.1]))
def test_voxel_downsample_matches_open3d(points, voxel):
    ours = cloud.voxel_downsample(points, voxel)
    ref = np.asarray(_o3d_cloud(points).voxel_down_sample(voxel).points)
    assert ours.shape[0] == ref.shape[0]
    assert rows(ours) == rows(ref)


@needs_open3d
@fuzz(40)
@given(scans(), st.integers(1, 30), st.sampled_from([0.5, 1.0, 2.0]))
def test_sor_matches_open3d(points, k, ratio):
    assume(points.shape[0] >= 3)
    kk = min(k, points.shape[0] - 1)
    ours = cloud.statistical_outlier_removal(points, k, ratio)
    _, idx = _o3d_cloud(points).remove_statistical_outlier(nb_neighbors=kk, std_ratio=ratio)
    np.testing.assert_array_equal(ours, points[np.asarray(idx, dtype=np.int64)])


@needs_open3d
@fuzz(40)
@given(scans(), st.integers(1, 10), st.sampled_from([0.02, 0.08, 0.3]))
def test_ror_matches_open3d(points, nb, radius):
    ours = cloud.radius_outlier_removal(points, nb, radius)
    _, idx = _o3d_cloud(points).remove_radius_outlier(nb_points=nb, radius=radius)
    np.testing.assert_array_equal(ours, points[np.asarray(idx, dtype=np.int64)])


@needs_open3d
@fuzz(40)
@given(scans())
def test_oriented_box_volume_matches_open3d(points):
    assume(not cloud._is_degenerate(points))
    box = cloud.oriented_box(points, 0.0)
    check_box(points, box, 0.0)
    try:
        ref = _o3d_cloud(points).get_minimal_oriented_bounding_box(robust=False)
    except RuntimeError:
        return
    v_ref = float(np.prod(ref.extent))
    assert float(np.prod(box.extent)) == pytest.approx(v_ref, rel=1e-4, abs=1e-12)
