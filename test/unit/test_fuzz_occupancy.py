"""Fuzz tests (hypothesis) of the occupancy grid and the 3D Dice (semantic_mapping.occupancy):
Dice in [0, 1], symmetric, 1 for identical clouds, 0 for disjoint far-apart clouds, invariant
to point order and duplicates, the pairwise matrix equal to the pairwise function, keys that
round-trip. Settings: ``fuzz_common``."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fuzz_common import clouds, fuzz
from semantic_mapping import occupancy as occ

cells = st.sampled_from([0.01, 0.03, 0.05, 0.1, 0.37, 1.0])


def permuted(points: np.ndarray, seed: int) -> np.ndarray:
    return points[np.random.default_rng(seed).permutation(points.shape[0])]


@fuzz(60)
@given(clouds(0, 50), clouds(0, 50), cells)
def test_dice_in_unit_interval_and_symmetric(a, b, cell):
    d = occ.dice(a, b, cell)
    assert isinstance(d, float)
    assert 0.0 <= d <= 1.0
    assert d == occ.dice(b, a, cell)


@fuzz(50)
@given(clouds(1, 50), cells, st.integers(0, 2**32 - 1))
def test_dice_is_one_for_identical_clouds_in_any_order(a, cell, seed):
    assert occ.dice(a, a.copy(), cell) == 1.0
    assert occ.dice(a, permuted(a, seed), cell) == 1.0
    # duplicated points and float32 storage do not change the occupancy at these scales
    assert occ.dice(a, np.concatenate([a, a[::-1]]), cell) == 1.0


@fuzz(50)
@given(clouds(0, 40), clouds(0, 40), cells, st.integers(0, 2**32 - 1),
       st.integers(0, 2**32 - 1))
def test_dice_invariant_to_point_order(a, b, cell, sa, sb):
    assert occ.dice(permuted(a, sa), permuted(b, sb), cell) == occ.dice(a, b, cell)


@fuzz(50)
@given(clouds(0, 40), clouds(0, 40), cells, st.sampled_from([0, 1, 2]),
       st.floats(0.0, 1.0))
def test_dice_zero_for_far_apart_clouds(a, b, cell, axis, extra):
    # clouds span at most 10 m; shift b by more than that plus a cell along one axis
    shift = np.zeros(3)
    shift[axis] = 10.0 + cell * (1.0 + extra) + 1.0
    assert occ.dice(a, b + shift, cell) == 0.0
    assert occ.dice(a, np.zeros((0, 3)), cell) == 0.0


@fuzz(60)
@given(clouds(0, 40), clouds(0, 40), cells)
def test_dice_equals_set_formula(a, b, cell):
    ka = {tuple(r) for r in np.floor(a / cell).astype(np.int64)}
    kb = {tuple(r) for r in np.floor(b / cell).astype(np.int64)}
    expected = 0.0 if not ka and not kb else 2.0 * len(ka & kb) / (len(ka) + len(kb))
    assert occ.dice(a, b, cell) == expected


@fuzz(40)
@given(st.lists(clouds(0, 25), min_size=0, max_size=4),
       st.lists(clouds(0, 25), min_size=0, max_size=4), cells)
def test_dice_matrix_matches_pairwise_dice(ca, cb, cell):
    m = occ.dice_matrix(ca, cb, cell)
    assert m.shape == (len(ca), len(cb)) and m.dtype == np.float64
    assert ((m >= 0.0) & (m <= 1.0)).all()
    for i, a in enumerate(ca):
        for j, b in enumerate(cb):
            assert abs(m[i, j] - occ.dice(a, b, cell)) < 1e-12
    np.testing.assert_array_equal(occ.dice_matrix(cb, ca, cell), m.T)


int_cells = arrays(np.int64, st.tuples(st.integers(0, 30), st.just(3)),
                   elements=st.integers(-(2**20), 2**20 - 1))


@fuzz(50)
@given(int_cells)
def test_keys_round_trip_and_are_non_negative(idx):
    keys = occ.pack_indices(idx)
    assert keys.dtype == np.int64 and (keys >= 0).all()
    np.testing.assert_array_equal(occ.unpack_keys(keys), idx)
    # different cells, different keys
    assert np.unique(keys).size == np.unique(idx, axis=0).shape[0]


@fuzz(60)
@given(arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)),
              elements=st.one_of(st.floats(-1e9, 1e9), st.sampled_from(
                  [float('nan'), float('inf'), -float('inf'), 1e300, -1e300]))), cells)
def test_keys_of_any_cloud(points, cell):
    """Non-finite and out-of-range points are dropped, the rest keyed consistently."""
    pk = occ.point_keys(points, cell)
    vk = occ.voxel_keys(points, cell)
    assert pk.shape == (points.shape[0],)
    assert np.all(np.diff(vk) > 0) and (vk >= 0).all()
    np.testing.assert_array_equal(np.unique(pk[pk >= 0]), vk)
    ok = pk >= 0
    assert not ok[~np.isfinite(points).all(axis=1)].any()
    if ok.any():
        idx = occ.unpack_keys(pk[ok])
        np.testing.assert_array_equal(idx, np.floor(points[ok] / cell).astype(np.int64))
    assert 0.0 <= occ.dice(points, points, cell) <= 1.0


@fuzz(50)
@given(int_cells.filter(lambda a: (np.abs(a) < 2**20 - 3).all()), st.integers(0, 2))
def test_dilate_contains_every_neighbour(idx, radius):
    keys = np.unique(occ.pack_indices(idx))
    grown = occ.dilate_keys(keys, radius)
    assert np.all(np.diff(grown) > 0)
    assert occ.contains(grown, keys).all()
    assert grown.size <= keys.size * (2 * radius + 1) ** 3
    if keys.size:
        r = np.arange(-radius, radius + 1)
        off = np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3)
        expected = np.unique(occ.pack_indices((idx[:, None, :] + off[None]).reshape(-1, 3)))
        np.testing.assert_array_equal(grown, expected)
