"""Occupancy grids and the 3D Dice coefficient (thesis 4.3, 7.1; ROS-free).

A cloud occupies the cells ``(floor(x/s), floor(y/s), floor(z/s))`` of a grid with cell size
``s`` metres. Each cell is packed into one int64 key (21 bits per axis, offset so negative
indices work), so a cloud's occupancy is a sorted array of unique int64 keys and set
operations are numpy's sorted-array operations.

Dice between two clouds is ``2|A ∩ B| / (|A| + |B|)`` on their cell sets: symmetric, 1 for
identical occupancy, 0 for disjoint, and 0 when both are empty (nothing overlaps).

The packed range is ±2**20 cells per axis (±10.4 km at 1 cm cells); points outside it, and
non-finite points, are dropped.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np
import scipy.sparse

_BITS = 21
_OFFSET = 1 << (_BITS - 1)          # cell index -2**20 maps to 0
_MASK = (1 << _BITS) - 1


def _check_cell(cell: float) -> float:
    cell = float(cell)
    if not np.isfinite(cell) or cell <= 0.0:
        raise ValueError('cell size must be a positive number of metres, got %r' % (cell,))
    return cell


def voxel_indices(points: np.ndarray, cell: float) -> np.ndarray:
    """Integer cell indices of points.

    Args:
        points: (N, 3) float, metres.
        cell: cell size, metres, > 0.

    Returns:
        (M, 3) int64 cell indices (``floor(p / cell)``), one row per finite point inside the
        packable range (M <= N), in input order, not unique.
    """
    cell = _check_cell(cell)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.zeros((0, 3), dtype=np.int64)
    idx = np.floor(pts / cell)
    ok = np.all(np.isfinite(idx), axis=1) & np.all(np.abs(idx) < _OFFSET, axis=1)
    return idx[ok].astype(np.int64)


def pack_indices(idx: np.ndarray) -> np.ndarray:
    """(M, 3) int64 cell indices (each in [-2**20, 2**20)) -> (M,) int64 keys."""
    u = np.asarray(idx, dtype=np.int64).reshape(-1, 3) + _OFFSET
    return (u[:, 0] << (2 * _BITS)) | (u[:, 1] << _BITS) | u[:, 2]


def shifted_keys(idx: np.ndarray, offset: Sequence[int]) -> Tuple[np.ndarray, np.ndarray]:
    """The keys of the cells ``idx + offset``.

    Args:
        idx: (M, 3) int64 cell indices (e.g. from :func:`unpack_keys`).
        offset: (3,) int cell offset.

    Returns:
        (keys, ok): (M,) int64 keys, -1 where the shifted cell lies outside the packable range
        (``ok`` False there; valid keys are >= 0), and that (M,) bool mask.
    """
    nb = np.asarray(idx, dtype=np.int64).reshape(-1, 3) + np.asarray(offset, dtype=np.int64)
    ok = np.all(np.abs(nb) < _OFFSET, axis=1)
    keys = np.full(nb.shape[0], -1, dtype=np.int64)
    keys[ok] = pack_indices(nb[ok])
    return keys, ok


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """(M,) int64 keys -> (M, 3) int64 cell indices (inverse of :func:`pack_indices`)."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1)
    out = np.empty((k.size, 3), dtype=np.int64)
    out[:, 0] = (k >> (2 * _BITS)) & _MASK
    out[:, 1] = (k >> _BITS) & _MASK
    out[:, 2] = k & _MASK
    return out - _OFFSET


def point_keys(points: np.ndarray, cell: float) -> np.ndarray:
    """The cell key of every point.

    Args:
        points: (N, 3) float, metres.
        cell: cell size, metres, > 0.

    Returns:
        (N,) int64, one key per row in input order; -1 for a non-finite row or one outside the
        packable range (valid keys are >= 0).
    """
    cell = _check_cell(cell)
    pts = np.asarray(points).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    with np.errstate(invalid='ignore'):
        idx = np.floor(np.divide(pts, cell, dtype=np.float64))
        # the max of |idx| is NaN when any row is non-finite, and NaN < x is False
        if float(np.abs(idx).max()) < _OFFSET:      # every row finite and packable
            return pack_indices(idx)
        ok = np.all(np.isfinite(idx), axis=1) & np.all(np.abs(idx) < _OFFSET, axis=1)
    out = np.full(pts.shape[0], -1, dtype=np.int64)
    out[ok] = pack_indices(idx[ok].astype(np.int64))
    return out


def _dilate_slow(k: np.ndarray, radius: int) -> np.ndarray:
    """:func:`dilate_keys` by unpacking, adding every offset of the cube and packing again
    (handles cells at the edge of the packable range)."""
    r = np.arange(-radius, radius + 1)
    offsets = np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3)
    idx = unpack_keys(k)[:, None, :] + offsets[None, :, :]
    idx = idx.reshape(-1, 3)
    idx = idx[np.all(np.abs(idx) < _OFFSET, axis=1)]
    return np.unique(pack_indices(idx))


#: :func:`dilate_keys` dilates in a dense boolean grid over the keys' bounding box (grown by
#: the radius) when the box has at most ``_DENSE_PER_KEY`` cells per key plus
#: ``_DENSE_BASE / radius``, else by sorting shifted copies; both give the same keys. Measured
#: (numpy, one core): the sort costs ~0.12 us per key and cell of radius, the grid ~0.006 us
#: per grid cell and cell of radius and ~10 us more to set up, so small sets (below ~100 keys
#: at radius 1) sort.
_DENSE_PER_KEY = 20
_DENSE_BASE = -1700


def _dense_grid(out: np.ndarray, y: np.ndarray, z: np.ndarray,
                radius: int) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """The cells of sorted unique keys ``out`` (fields ``y``, ``z``; every neighbour within
    ``radius`` packable) in a boolean grid over their bounding box grown by ``radius``, and the
    key of every grid cell (int64, same shape); None when the box is too large for the number
    of keys and the radius (:data:`_DENSE_PER_KEY`)."""
    x = out >> (2 * _BITS)
    lo = (int(out[0] >> (2 * _BITS)) - radius, int(y.min()) - radius, int(z.min()) - radius)
    shape = (int(out[-1] >> (2 * _BITS)) + radius - lo[0] + 1, int(y.max()) + radius - lo[1] + 1,
             int(z.max()) + radius - lo[2] + 1)
    if shape[0] * shape[1] * shape[2] > _DENSE_PER_KEY * out.size + _DENSE_BASE / radius:
        return None
    grid = np.zeros(shape, dtype=bool)
    grid[x - lo[0], y - lo[1], z - lo[2]] = True
    kx = np.arange(lo[0], lo[0] + shape[0], dtype=np.int64) << (2 * _BITS)
    ky = np.arange(lo[1], lo[1] + shape[1], dtype=np.int64) << _BITS
    kz = np.arange(lo[2], lo[2] + shape[2], dtype=np.int64)
    return grid, (kx[:, None] | ky[None, :])[:, :, None] | kz[None, None, :]


def _grow_grid(grid: np.ndarray, radius: int) -> None:
    """Dilate the boolean grid in place by ``radius`` cells (Chebyshev), one axis at a time."""
    for axis in range(3):
        src = grid.copy()
        for d in range(1, radius + 1):
            a = [slice(None)] * 3
            b = [slice(None)] * 3
            a[axis], b[axis] = slice(d, None), slice(None, -d)
            grid[tuple(a)] |= src[tuple(b)]
            grid[tuple(b)] |= src[tuple(a)]


def _fields_fit(out: np.ndarray, y: np.ndarray, z: np.ndarray, radius: int) -> bool:
    """True when every cell within ``radius`` of the sorted keys ``out`` (fields ``y``, ``z``)
    packs (the x field is the top one: sorted keys have their smallest and largest x at the
    ends)."""
    lo, hi = radius + 1, _MASK - radius
    return not ((int(out[0]) >> (2 * _BITS)) < lo or (int(out[-1]) >> (2 * _BITS)) > hi
                or int(y.min()) < lo or int(y.max()) > hi or int(z.min()) < lo
                or int(z.max()) > hi)


def _sorted_unique(keys: np.ndarray) -> np.ndarray:
    """``keys`` as a flat int64 array, sorted unique (itself when it already is)."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1)
    return k if k.size < 2 or bool((k[1:] > k[:-1]).all()) else np.unique(k)


def dilate_keys(keys: np.ndarray, radius: int = 1) -> np.ndarray:
    """Sorted unique keys of every cell within ``radius`` cells (Chebyshev) of ``keys``.

    Cells of a compact set (a bounding box of few cells per key, :data:`_DENSE_PER_KEY`) are
    dilated in a dense boolean grid; others one axis at a time (3 x (2r+1) shifted copies
    instead of (2r+1)^3), adding the offsets to the packed keys directly; cells within
    ``radius`` of the edge of the packable range take the exact, slower path (cells beyond the
    range are left out). All three give the same keys.
    """
    k = np.asarray(keys, dtype=np.int64).reshape(-1)
    if k.size == 0 or radius <= 0:
        return np.unique(k)
    radius = int(radius)
    out = _sorted_unique(k)
    y, z = (out >> _BITS) & _MASK, out & _MASK
    if not _fields_fit(out, y, z, radius):
        return _dilate_slow(out, radius)
    dense = _dense_grid(out, y, z, radius)
    if dense is not None:
        grid, cell_keys = dense
        _grow_grid(grid, radius)
        # a boolean mask takes the keys in C order: ascending (x, y, z), ascending key order
        return cell_keys[grid]
    return _dilate_sorted(out, radius)


def _dilate_sorted(out: np.ndarray, radius: int) -> np.ndarray:
    """:func:`dilate_keys` of sorted unique keys ``out`` whose every cell within ``radius``
    packs, one axis at a time by sorted shifted copies."""
    for shift in (0, _BITS, 2 * _BITS):
        # 2r+1 sorted runs: the stable sort (timsort) merges them; then the repeats go
        a = np.concatenate([out + (d << shift) for d in range(-radius, radius + 1)])
        a.sort(kind='stable')
        first = np.empty(a.size, bool)
        first[0] = True
        np.not_equal(a[1:], a[:-1], out=first[1:])
        out = a[first]
    return out


def lookup(sorted_keys: np.ndarray, keys: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Where ``keys`` are in the sorted unique array ``sorted_keys``.

    Returns:
        (pos, found): (len(keys),) int64 positions in ``sorted_keys`` (meaningful where
        ``found``; clipped into range elsewhere) and (len(keys),) bool, which keys are in it.
    """
    s = np.asarray(sorted_keys, dtype=np.int64).reshape(-1)
    k = np.asarray(keys, dtype=np.int64).reshape(-1)
    if s.size == 0:
        return np.zeros(k.size, dtype=np.int64), np.zeros(k.size, dtype=bool)
    pos = np.minimum(np.searchsorted(s, k), s.size - 1)
    return pos, s[pos] == k


def contains(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(len(keys),) bool: which ``keys`` are in the sorted unique array ``sorted_keys``."""
    return lookup(sorted_keys, keys)[1]


def _smaller_in_larger(a: np.ndarray, b: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The smaller of the sorted unique int64 arrays ``a``, ``b`` and which of its keys the
    larger one holds."""
    a = np.asarray(a, dtype=np.int64).reshape(-1)
    b = np.asarray(b, dtype=np.int64).reshape(-1)
    if a.size > b.size:
        a, b = b, a
    return a, contains(b, a)


def common_keys(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The keys in both sorted unique int64 arrays ``a`` and ``b``, sorted unique: what
    ``a[contains(b, a)]`` gives, looking the smaller array up in the larger one."""
    small, found = _smaller_in_larger(a, b)
    return small[found]


def count_common(a: np.ndarray, b: np.ndarray) -> int:
    """How many keys the sorted unique int64 arrays ``a`` and ``b`` share (the size of
    :func:`common_keys`)."""
    return int(np.count_nonzero(_smaller_in_larger(a, b)[1]))


def voxel_keys(points: np.ndarray, cell: float) -> np.ndarray:
    """The occupied cells of a cloud.

    Args:
        points: (N, 3) float, metres (non-finite rows are ignored).
        cell: cell size, metres, > 0.

    Returns:
        (K,) int64, sorted unique cell keys (K <= N; empty for an empty cloud).
    """
    k = point_keys(points, cell)
    return np.unique(k[k >= 0])


def cell_centers(keys: np.ndarray, cell: float) -> np.ndarray:
    """(K,) keys -> (K, 3) float64 cell centres in metres."""
    return (unpack_keys(keys).astype(np.float64) + 0.5) * _check_cell(cell)


def dice_keys(keys_a: np.ndarray, keys_b: np.ndarray) -> float:
    """Dice of two sorted unique key arrays (as from :func:`voxel_keys`); 0.0 if both empty."""
    na, nb = int(np.size(keys_a)), int(np.size(keys_b))
    if na + nb == 0:
        return 0.0
    inter = np.intersect1d(keys_a, keys_b, assume_unique=True).size
    return 2.0 * inter / (na + nb)


def dice(points_a: np.ndarray, points_b: np.ndarray, cell: float) -> float:
    """3D Dice of two clouds on a grid of ``cell`` metres.

    Args:
        points_a, points_b: (N, 3), (M, 3) float, metres.
        cell: cell size, metres, > 0.

    Returns:
        ``2|A ∩ B| / (|A| + |B|)`` in [0, 1] over the occupied cell sets; 0.0 if both are empty.
    """
    return dice_keys(voxel_keys(points_a, cell), voxel_keys(points_b, cell))


def _incidence(key_sets: Sequence[np.ndarray], vocabulary: np.ndarray) -> scipy.sparse.csr_matrix:
    """(len(key_sets), len(vocabulary)) 0/1 sparse matrix; row i marks the cells of set i."""
    rows = [np.full(np.size(k), i, dtype=np.int64) for i, k in enumerate(key_sets)]
    cols = [np.searchsorted(vocabulary, np.asarray(k, dtype=np.int64)) for k in key_sets]
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    data = np.ones(r.size, dtype=np.float64)
    return scipy.sparse.csr_matrix((data, (r, c)), shape=(len(key_sets), max(vocabulary.size, 1)))


def dice_matrix_keys(keys_a: Sequence[np.ndarray], keys_b: Sequence[np.ndarray]) -> np.ndarray:
    """Dice between every pair of key sets.

    Args:
        keys_a: n sorted unique int64 key arrays (from :func:`voxel_keys`).
        keys_b: m sorted unique int64 key arrays.

    Returns:
        (n, m) float64, entry (i, j) = Dice(keys_a[i], keys_b[j]); 0.0 where both are empty.
    """
    n, m = len(keys_a), len(keys_b)
    if n == 0 or m == 0:
        return np.zeros((n, m), dtype=np.float64)
    arrays = [np.asarray(k, dtype=np.int64).reshape(-1) for k in list(keys_a) + list(keys_b)]
    vocabulary = np.unique(np.concatenate(arrays))
    A = _incidence(arrays[:n], vocabulary)
    B = _incidence(arrays[n:], vocabulary)
    inter = np.asarray((A @ B.T).todense(), dtype=np.float64)
    sizes_a = np.array([a.size for a in arrays[:n]], dtype=np.float64)
    sizes_b = np.array([b.size for b in arrays[n:]], dtype=np.float64)
    denom = sizes_a[:, None] + sizes_b[None, :]
    out = np.zeros((n, m), dtype=np.float64)
    np.divide(2.0 * inter, denom, out=out, where=denom > 0)
    return out


def dice_matrix(clouds_a: Sequence[np.ndarray], clouds_b: Sequence[np.ndarray],
                cell: float) -> np.ndarray:
    """Dice between every pair of clouds (e.g. ground truth x predictions, thesis 7.1).

    Args:
        clouds_a: n clouds, each (N_i, 3) float metres.
        clouds_b: m clouds, each (M_j, 3) float metres.
        cell: cell size, metres, > 0.

    Returns:
        (n, m) float64 Dice values in [0, 1].
    """
    cell = _check_cell(cell)
    return dice_matrix_keys([voxel_keys(c, cell) for c in clouds_a],
                            [voxel_keys(c, cell) for c in clouds_b])
