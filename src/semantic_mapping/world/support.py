"""Cell support: in how many frames each occupancy cell of an object was observed, and the
cloud the map reports from it (ROS-free).

Keys are sorted unique int64 ``dice_cell`` keys (:mod:`semantic_mapping.occupancy`), counts
int64 frames, one per key. Depth noise and flying pixels put a few points beside the surface in
some frames; over hundreds of frames they would thicken it, while the surface's own cells are
seen in most frames. :func:`reported_cloud` leaves the weakly supported cells out of what the
map reports (services, saved maps); the stored cloud (re-identification, merging) keeps every
point.
"""

from __future__ import annotations

from typing import Optional, Tuple, Union

import numpy as np

from semantic_mapping import occupancy


def add_counts(keys: Optional[np.ndarray], counts: Optional[np.ndarray], new_keys: np.ndarray,
               count: Union[int, np.ndarray] = 1) -> Tuple[np.ndarray, np.ndarray]:
    """Count the cells ``new_keys`` as seen ``count`` more times.

    Args:
        keys, counts: the current (K,) keys and counts, or None / empty for none yet.
        new_keys: (M,) sorted unique int64 keys.
        count: frames to add per new key: one int, or (M,) int64 (e.g. another object's
            counts when two objects are fused).

    Returns:
        (keys, counts): the (K',) union of the keys and their (K',) int64 counts (new arrays).
    """
    new_keys = np.asarray(new_keys, dtype=np.int64)
    if keys is None or keys.size == 0:
        return new_keys.copy(), np.full(new_keys.size, count, np.int64)
    u = np.union1d(keys, new_keys)
    c = np.zeros(u.size, np.int64)
    c[np.searchsorted(u, keys)] += counts
    c[np.searchsorted(u, new_keys)] += count
    return u, c


def weak_cells(keys: np.ndarray, counts: np.ndarray, ratio: float) -> np.ndarray:
    """The (W,) sorted keys of cells seen in fewer frames than ``ratio`` x the most-seen cell
    among themselves and their 26 neighbours (cells not in ``keys`` count 0)."""
    idx = occupancy.unpack_keys(keys)
    best = counts.copy()
    r = np.arange(-1, 2)
    for off in np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3):
        k = occupancy.pack_indices(idx + off)
        pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
        best = np.maximum(best, np.where(keys[pos] == k, counts[pos], 0))
    return keys[counts < ratio * best]


def reported_cloud(points: np.ndarray, keys: Optional[np.ndarray], counts: Optional[np.ndarray],
                   ratio: float, cell: float, min_points: int) -> np.ndarray:
    """The cloud the map reports for an object: ``points`` without those in :func:`weak_cells`.

    Args:
        points: (N, 3) float32 stored cloud, metres.
        keys, counts: its cell support (None = not counted: every point is reported).
        ratio: ``support_ratio`` (0 = every point).
        cell: ``dice_cell`` of ``keys``, metres.
        min_points: when fewer points would be left, every point is reported.

    Returns:
        ``points`` itself when nothing is left out, else a new (N', 3) float32 C-contiguous
        array (writable; the caller may freeze it). Points in cells not counted are kept.
    """
    if ratio <= 0.0 or keys is None or keys.size == 0 or points.shape[0] == 0:
        return points
    weak = weak_cells(keys, counts, ratio)
    keep = ~occupancy.contains(weak, occupancy.point_keys(points, cell))
    if keep.all() or np.count_nonzero(keep) < min_points:
        return points
    return np.ascontiguousarray(points[keep])
