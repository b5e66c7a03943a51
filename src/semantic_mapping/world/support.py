"""Cell support: in how many frames each occupancy cell of an object was observed, and the
cloud the map reports from it (ROS-free).

Keys are sorted unique int64 ``dice_cell`` keys (:mod:`semantic_mapping.occupancy`), counts
int64 frames, one per key. Depth noise and flying pixels put a few points beside the surface in
some frames; over hundreds of frames they would thicken it, while the surface's own cells are
seen in most frames. :func:`reported_cloud` leaves out of what the map reports (services,
saved maps) the weakly supported cells (:func:`weak_cells`) and the stray pieces
(:func:`stray_cells`: a few points that some frames put away from the object, not connected to
it, seen rarely, which would otherwise decide the box); the stored cloud (re-identification,
merging) keeps every point.
"""

from __future__ import annotations

from typing import Optional, Tuple, Union

import numpy as np
import scipy.sparse
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from semantic_mapping import occupancy

#: The 13 cell offsets of half the 26-neighbourhood (the other half are their negatives).
_HALF_26 = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                     if (i, j, k) > (0, 0, 0)], dtype=np.int64)
#: Cells of the dense grid over an object's cells up to which the grid is used (scipy.ndimage,
#: fast); objects spread wider take the sparse path (same result, memory O(cells)).
DENSE_CELLS = 2_000_000


def _dense(idx: np.ndarray) -> Optional[Tuple[Tuple[np.ndarray, ...], Tuple[int, ...]]]:
    """The (K, 3) cell indices ``idx`` as subscripts into a dense grid one cell larger on
    every side than their bounding box, and its shape; None when that grid would hold more
    than :data:`DENSE_CELLS` cells."""
    lo = idx.min(axis=0) - 1
    shape = tuple(int(v) for v in idx.max(axis=0) - lo + 2)
    if shape[0] * shape[1] * shape[2] > DENSE_CELLS:
        return None
    return tuple((idx - lo).T), shape


def add_counts(keys: Optional[np.ndarray], counts: Optional[np.ndarray], new_keys: np.ndarray,
               count: Union[int, np.ndarray] = 1) -> Tuple[np.ndarray, np.ndarray]:
    """Count the cells ``new_keys`` as seen ``count`` more times.

    Args:
        keys, counts: the current (K,) keys and counts, or None / empty for none yet.
        new_keys: (M,) sorted unique int64 keys.
        count: frames to add per new key: one int, or (M,) int64 (e.g. another object's
            counts when two objects are fused).

    Returns:
        (keys, counts): the (K',) union of the keys (``keys`` itself when it holds every new
        key) and their (K',) int64 counts (a new array).
    """
    new_keys = np.asarray(new_keys, dtype=np.int64)
    if keys is None or keys.size == 0:
        return new_keys.copy(), np.full(new_keys.size, count, np.int64)
    pos, found = occupancy.lookup(keys, new_keys)
    if bool(found.all()):
        # every cell counted already (a re-observed object): the keys stay
        c = np.array(counts, dtype=np.int64)
        c[pos] += count
        return keys, c
    u = np.union1d(keys, new_keys)
    c = np.zeros(u.size, np.int64)
    c[np.searchsorted(u, keys)] += counts
    c[np.searchsorted(u, new_keys)] += count
    return u, c


def counts_at(keys: Optional[np.ndarray], counts: Optional[np.ndarray],
              query: np.ndarray, missing: int = 1) -> np.ndarray:
    """(Q,) int64 support of each (Q,) key in ``query``; ``missing`` for keys not counted (and
    for every key when ``keys`` is None or empty)."""
    query = np.asarray(query, dtype=np.int64)
    if keys is None or keys.size == 0:
        return np.full(query.shape, missing, np.int64)
    pos = np.minimum(np.searchsorted(keys, query), keys.size - 1)
    return np.where(keys[pos] == query, counts[pos], missing).astype(np.int64)


def components(keys: np.ndarray) -> np.ndarray:
    """(K,) int component label of each of the (K,) sorted unique cell ``keys``: cells are
    connected when they touch (26-neighbourhood), so pieces with at least one empty cell
    between them are separate."""
    n = keys.size
    if n == 0:
        return np.zeros(0, np.int64)
    idx = occupancy.unpack_keys(keys)
    dense = _dense(idx)
    if dense is not None:
        sub, shape = dense
        grid = np.zeros(shape, bool)
        grid[sub] = True
        lab, _ = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))
        return lab[sub].astype(np.int64) - 1
    rows, cols = [], []
    for off in _HALF_26:
        k, _ = occupancy.shifted_keys(idx, off)        # -1 (never a key) where none packs
        pos = np.minimum(np.searchsorted(keys, k), n - 1)
        hit = keys[pos] == k
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = scipy.sparse.coo_matrix((np.ones(r.size, np.int8), (r, c)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def stray_cells(keys: np.ndarray, weights: np.ndarray, share: float) -> np.ndarray:
    """(K,) bool, True for the cells of the pieces (:func:`components`) that hold less than
    ``share`` of the total weight (``weights`` (K,) >= 0 per cell, e.g. frames that saw it).
    The heaviest piece is never stray."""
    if keys.size == 0 or share <= 0.0:
        return np.zeros(keys.size, bool)
    lab = components(keys)
    w = np.bincount(lab, weights=np.asarray(weights, np.float64))
    total = w.sum()
    small = w < share * total
    small[int(np.argmax(w))] = False
    return small[lab]


def weak_cells(keys: np.ndarray, counts: np.ndarray, ratio: float) -> np.ndarray:
    """The (W,) sorted keys of cells seen in fewer frames than ``ratio`` x the most-seen cell
    among themselves and their 26 neighbours (cells not in ``keys`` count 0)."""
    if keys.size == 0:
        return keys
    idx = occupancy.unpack_keys(keys)
    dense = _dense(idx)
    if dense is not None:
        sub, shape = dense
        grid = np.zeros(shape, np.int64)
        grid[sub] = counts
        best = ndimage.maximum_filter(grid, size=3, mode='constant', cval=0)[sub]
        return keys[counts < ratio * best]
    best = counts.copy()
    r = np.arange(-1, 2)
    for off in np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3):
        k, ok = occupancy.shifted_keys(idx, off)
        pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
        best = np.maximum(best, np.where((keys[pos] == k) & ok, counts[pos], 0))
    return keys[counts < ratio * best]


def reported_cloud(points: np.ndarray, keys: Optional[np.ndarray], counts: Optional[np.ndarray],
                   ratio: float, cell: float, min_points: int,
                   stray_share: float = 0.0) -> np.ndarray:
    """The cloud the map reports for an object: ``points`` without those in :func:`weak_cells`
    and without the stray pieces of the cloud (:func:`stray_cells` of the points' cells,
    weighted by their support).

    Args:
        points: (N, 3) float32 stored cloud, metres.
        keys, counts: its cell support (None = not counted: no cell is weak, every cell
            weighs 1).
        ratio: ``support_ratio`` (0 = no weak cells left out).
        cell: ``dice_cell`` of ``keys``, metres.
        min_points: when fewer points would be left, every point is reported.
        stray_share: ``stray_share`` (0 = no stray pieces left out).

    Returns:
        ``points`` itself when nothing is left out, else a new (N', 3) float32 C-contiguous
        array (writable; the caller may freeze it). Points in cells not counted are kept by
        the weak-cell rule.
    """
    counted = keys is not None and keys.size > 0
    if points.shape[0] == 0 or ((ratio <= 0.0 or not counted) and stray_share <= 0.0):
        return points
    pk = occupancy.point_keys(points, cell)
    keep = np.ones(points.shape[0], bool)
    if ratio > 0.0 and counted:
        keep &= ~occupancy.contains(weak_cells(keys, counts, ratio), pk)
    if stray_share > 0.0:
        cells, inverse = np.unique(pk, return_inverse=True)
        stray = stray_cells(cells, counts_at(keys, counts, cells), stray_share)
        keep &= ~stray[inverse.reshape(-1)]
    if keep.all() or np.count_nonzero(keep) < min_points:
        return points
    return np.ascontiguousarray(points[keep])
