"""Occupancy-grid keys and 3D Dice (semantic_mapping.occupancy)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from semantic_mapping import occupancy as occ


def grid(cells, s=0.1):
    """Points at the centres of integer cells (list of (i, j, k)) for cell size s."""
    return (np.asarray(cells, dtype=np.float64) + 0.5) * s


def test_keys_unique_sorted_and_roundtrip():
    pts = np.array([[0.01, 0.02, 0.03], [0.09, 0.0, 0.0], [-0.01, 0.0, 0.0],
                    [1.0, -2.0, 3.0], [0.05, 0.05, 0.05]])
    keys = occ.voxel_keys(pts, 0.1)
    assert keys.dtype == np.int64
    assert np.all(np.diff(keys) > 0)
    assert keys.size == 3          # cells (0,0,0), (-1,0,0), (10,-20,30)
    idx = {tuple(r) for r in occ.unpack_keys(keys)}
    assert idx == {(0, 0, 0), (-1, 0, 0), (10, -20, 30)}
    np.testing.assert_allclose(np.sort(occ.cell_centers(keys, 0.1)[:, 0]), [-0.05, 0.05, 1.05])


def test_keys_ignore_nonfinite_and_empty():
    pts = np.array([[np.nan, 0, 0], [np.inf, 1, 1], [0.0, 0.0, 0.0]])
    assert occ.voxel_keys(pts, 0.05).size == 1
    assert occ.voxel_keys(np.zeros((0, 3)), 0.05).size == 0


@pytest.mark.parametrize('cell', [0.0, -1.0, float('nan')])
def test_bad_cell_size(cell):
    with pytest.raises(ValueError, match='cell size'):
        occ.voxel_keys(np.zeros((2, 3)), cell)


def test_dice_hand_built():
    a = grid([(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)])
    b = grid([(2, 0, 0), (3, 0, 0), (4, 0, 0), (5, 0, 0)])
    c = grid([(0, 0, 0), (1, 0, 0)])
    assert occ.dice(a, b, 0.1) == pytest.approx(2 * 2 / 8)
    assert occ.dice(a, c, 0.1) == pytest.approx(2 * 2 / 6)
    # duplicate points inside a cell do not count twice
    a_dup = np.vstack([a, a + 0.001])
    assert occ.dice(a_dup, c, 0.1) == pytest.approx(2 * 2 / 6)


def test_dice_identical_disjoint_empty():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (500, 3))
    assert occ.dice(a, a, 0.05) == 1.0
    assert occ.dice(a, a + 10.0, 0.05) == 0.0
    assert occ.dice(a, np.zeros((0, 3)), 0.05) == 0.0
    assert occ.dice(np.zeros((0, 3)), np.zeros((0, 3)), 0.05) == 0.0


def test_dice_depends_on_cell_size():
    a = grid([(0, 0, 0), (1, 0, 0)], 0.1)
    b = a + np.array([0.1, 0.0, 0.0])    # shifted by one small cell
    assert occ.dice(a, b, 0.1) == pytest.approx(0.5)
    assert occ.dice(a, b, 1.0) == 1.0


points = arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)),
                elements=st.floats(-2.0, 2.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(points, points, st.sampled_from([0.05, 0.1, 0.3]))
def test_dice_properties(a, b, cell):
    d_ab = occ.dice(a, b, cell)
    assert d_ab == pytest.approx(occ.dice(b, a, cell))
    assert 0.0 <= d_ab <= 1.0
    if a.shape[0]:
        assert occ.dice(a, a, cell) == 1.0


def test_dice_matrix_matches_pairwise():
    rng = np.random.default_rng(1)
    gts = [rng.uniform(0, 1, (200, 3)) + i for i in range(3)] + [np.zeros((0, 3))]
    preds = [gts[0][:100], gts[2], rng.uniform(5, 6, (50, 3)), np.zeros((0, 3)),
             gts[1] + 0.02]
    M = occ.dice_matrix(gts, preds, 0.1)
    assert M.shape == (4, 5)
    for i, g in enumerate(gts):
        for j, p in enumerate(preds):
            assert M[i, j] == pytest.approx(occ.dice(g, p, 0.1))
    assert M[2, 1] == 1.0
    assert M[3, 3] == 0.0
    assert occ.dice_matrix([], preds, 0.1).shape == (0, 5)
    assert occ.dice_matrix(gts, [], 0.1).shape == (4, 0)


def test_point_keys_dilate_contains():
    pts = np.array([[0.05, 0.05, 0.05], [np.nan, 0, 0], [0.15, 0.05, 0.05], [0.01, 0.02, 0.03]])
    k = occ.point_keys(pts, 0.1)
    assert k.shape == (4,) and k[1] == -1 and k[0] == k[3] != k[2]
    assert set(occ.voxel_keys(pts, 0.1)) == {k[0], k[2]}
    d = occ.dilate_keys(occ.voxel_keys(pts[:1], 0.1), 1)
    assert d.size == 27
    assert {tuple(r) for r in occ.unpack_keys(d)} == {(i, j, l) for i in (-1, 0, 1)
                                                      for j in (-1, 0, 1) for l in (-1, 0, 1)}
    assert occ.contains(d, k).tolist() == [True, False, True, True]
    assert occ.contains(np.zeros(0, np.int64), k).tolist() == [False] * 4


def _dilate_brute(keys, radius):
    """Every cell within ``radius`` (Chebyshev) of a cell of ``keys``, by enumeration."""
    out = set()
    lim = (1 << 20) - 1
    for i, j, k in occ.unpack_keys(keys).tolist():
        for a in range(i - radius, i + radius + 1):
            for b in range(j - radius, j + radius + 1):
                for c in range(k - radius, k + radius + 1):
                    if max(abs(a), abs(b), abs(c)) <= lim:
                        out.add((a, b, c))
    return sorted(out)


@pytest.mark.parametrize('radius', [1, 2, 3])
def test_dilate_keys_is_the_cube_neighbourhood_also_at_the_range_edge(radius):
    rng = np.random.default_rng(radius)
    edge = (1 << 20) - 1
    for near_edge in (False, True):
        idx = rng.integers(-6, 6, (40, 3))
        if near_edge:      # cells at +-(2**20 - 1): neighbours beyond the range are left out
            idx[:10] = rng.choice([-edge, -edge + 1, edge - 1, edge, 0], (10, 3))
        keys = np.unique(occ.pack_indices(idx))
        d = occ.dilate_keys(keys, radius)
        assert d.dtype == np.int64 and np.all(np.diff(d) > 0)
        got = sorted(tuple(r) for r in occ.unpack_keys(d).tolist())
        assert got == _dilate_brute(keys, radius)


@pytest.mark.parametrize('radius', [1, 2, 3])
def test_dilate_keys_dense_grid_and_sorted_copies_agree(radius, monkeypatch):
    """Compact sets take the dense grid, sparse ones the sorted shifted copies: both paths give
    the same keys on sets of every spread (one forced off at a time)."""
    rng = np.random.default_rng(10 + radius)
    for spread in (1, 3, 10, 40):
        idx = rng.integers(-spread, spread, (int(rng.integers(1, 300)), 3)) + [500, -70, 3]
        keys = np.unique(occ.pack_indices(idx))
        monkeypatch.setattr(occ, '_DENSE_BASE', 1 << 40)       # always the grid
        dense = occ.dilate_keys(keys, radius)
        monkeypatch.setattr(occ, '_DENSE_BASE', -(1 << 40))    # never the grid
        sort = occ.dilate_keys(keys, radius)
        assert dense.dtype == sort.dtype == np.int64
        np.testing.assert_array_equal(dense, sort)
        if spread <= 3:
            got = sorted(tuple(r) for r in occ.unpack_keys(dense).tolist())
            assert got == _dilate_brute(keys, radius)


def test_common_keys_and_count_are_the_intersection_either_way_round():
    rng = np.random.default_rng(6)
    for na, nb in ((0, 5), (5, 0), (1, 200), (200, 1), (50, 60), (300, 20)):
        a = np.unique(rng.integers(0, 400, na)).astype(np.int64)
        b = np.unique(rng.integers(0, 400, nb)).astype(np.int64)
        want = np.intersect1d(a, b)
        for x, y in ((a, b), (b, a)):
            got = occ.common_keys(x, y)
            assert got.dtype == np.int64
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(got, x[occ.contains(y, x)])
            assert occ.count_common(x, y) == want.size


def test_point_and_voxel_keys_mark_non_finite_and_far_rows():
    """The fast path (every row finite and packable) and the row-by-row one give the same
    keys: a NaN, an infinite or an unpackable row gets -1 and leaves voxel_keys."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(-3, 3, (50, 3)).astype(np.float32)
    clean = occ.point_keys(pts, 0.05)
    np.testing.assert_array_equal(clean, occ.pack_indices(np.floor(pts.astype(np.float64)
                                                                   / 0.05).astype(np.int64)))
    for bad in (np.nan, np.inf, -np.inf, 0.05 * (1 << 20)):
        p = pts.copy()
        p[7, 1] = bad
        k = occ.point_keys(p, 0.05)
        assert k[7] == -1
        np.testing.assert_array_equal(np.delete(k, 7), np.delete(clean, 7))
        np.testing.assert_array_equal(occ.voxel_keys(p, 0.05), np.unique(np.delete(clean, 7)))


def test_shifted_keys_pack_the_neighbours_and_mark_those_beyond_the_range():
    edge = (1 << 20) - 1                       # the largest packable index
    idx = np.array([[0, 0, 0], [5, -3, 2], [edge, 0, 0], [0, -edge, 7]], np.int64)
    keys, ok = occ.shifted_keys(idx, (1, -1, 0))
    assert ok.tolist() == [True, True, False, False]
    assert keys[2] == -1 and keys[3] == -1
    np.testing.assert_array_equal(occ.unpack_keys(keys[ok]), idx[ok] + [1, -1, 0])
