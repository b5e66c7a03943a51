"""Merge geometry of the world model: the cloud and box of an object that takes in new views
(thesis 5.4.1; ROS-free).

Every cloud here is (N, 3) float32, metres, world frame; occupancy keys are int64 cell keys of
``dice_cell`` (:mod:`semantic_mapping.occupancy`). Nothing is modified in place.

Two strategies; :func:`strategy` is the one place that picks between them:

- ``full`` (the thesis): the stored cloud and the views concatenated, voxelized and cleaned
  again (:func:`full_merge`); the cost grows with the object's size.
- ``incremental``: only what the views add farther than one voxel from the stored cloud is
  voxelized and cleaned, with the stored points around it as context (:func:`added_points`),
  and appended; the box is grown from the convex hull (:func:`grown_box`). The cost depends on
  what a view adds, not on the object's size.

:meth:`semantic_mapping.world.objects.MappedObject.merge_views` applies the chosen one.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence, Tuple

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from semantic_mapping import occupancy
from semantic_mapping.cloud import CloudFilterConfig, clean_cloud, oriented_box, voxel_downsample
from semantic_mapping.types import OrientedBox
from semantic_mapping.world.config import WorldConfig

FULL = 'full'
INCREMENTAL = 'incremental'


def strategy(cfg: WorldConfig) -> str:
    """The merge strategy for ``cfg``: :data:`FULL` when ``merge_mode`` is ``full`` or the
    cleaning does not voxelize (``cleaning.voxel_size`` <= 0: the incremental merge needs a
    voxel to tell new points from stored ones), else :data:`INCREMENTAL`."""
    if cfg.merge_mode == FULL or cfg.cleaning.voxel_size <= 0.0:
        return FULL
    return INCREMENTAL


def valid_box(box: Optional[OrientedBox]) -> bool:
    """True for a usable box: center (3,), R (3, 3) a rotation (det 1 within 1e-3), extent (3,)
    > 0 metres, all finite."""
    if box is None:
        return False
    try:
        c, R, e = (np.asarray(box.center, float), np.asarray(box.R, float),
                   np.asarray(box.extent, float))
    except (TypeError, ValueError):
        return False
    if not (c.shape == (3,) and R.shape == (3, 3) and e.shape == (3,)
            and np.isfinite(c).all() and np.isfinite(R).all() and np.isfinite(e).all()
            and bool((e > 0).all())):
        return False
    # the determinant by cofactors on plain floats (np.linalg.det's LAPACK call costs more
    # than the rest of the check; the two agree far inside the 1e-3 tolerance)
    m = R.tolist()
    det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
           - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
           + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    return abs(det - 1.0) < 1e-3


def encloses(box: OrientedBox, points: np.ndarray, tol: float = 1e-6) -> bool:
    """True when every point of (N, 3) ``points`` lies inside ``box`` (within ``tol`` metres),
    so the minimal box of the old points plus these is ``box`` itself."""
    if not valid_box(box):
        return False
    local = (np.asarray(points, dtype=np.float64) - box.center) @ np.asarray(box.R)
    return bool((np.abs(local) <= np.asarray(box.extent) / 2.0 + tol).all())


def prefix_from(subseq: np.ndarray, head: np.ndarray) -> int:
    """How many leading rows of (K, 3) ``subseq`` (an order-preserving subset of
    ``concat(head, tail)``) come from (H, 3) ``head`` (binary search on row membership)."""
    first = head[:, 0]

    def in_head(j: int) -> bool:
        row = subseq[j]
        same = head[first == row[0]]          # the rows that share the first coordinate
        return bool(same.shape[0]) and bool(np.all(same == row, axis=1).any())
    lo, hi = 0, subseq.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if in_head(mid):
            lo = mid + 1
        else:
            hi = mid
    return lo


def full_merge(points: np.ndarray, views: Sequence[np.ndarray],
               cleaning: CloudFilterConfig) -> Optional[np.ndarray]:
    """``merge_mode: full`` (thesis 5.4.1): the stored ``points`` and the ``views``
    concatenated, voxelized and cleaned; None when fewer than ``cleaning.min_points`` are
    left (the object then keeps its cloud)."""
    merged, _ = clean_cloud(np.concatenate([points] + list(views)), cleaning)
    return merged if merged.shape[0] >= cleaning.min_points else None


def added_points(points: np.ndarray, keys: np.ndarray, views: Sequence[np.ndarray],
                 cleaning: CloudFilterConfig, cell: float,
                 view_keys: Optional[Sequence[np.ndarray]] = None) -> Optional[np.ndarray]:
    """``merge_mode: incremental``: the points the views add to a stored cloud, or None.

    The stored cloud is clean already, so only the new points farther than one voxel from it
    (looked for outside the occupancy cells it occupies) are voxelized and cleaned, together
    with the stored points around them (within ``max(ror_radius, 3 voxels)``) as context.

    Args:
        points: (N, 3) float32 stored cloud; ``keys`` its sorted unique ``cell`` keys.
        views: (M_i, 3) float32 new clouds.
        cleaning: the cleaning of merged clouds (``voxel_size`` > 0).
        cell: occupancy cell size of ``keys``, metres.
        view_keys: the ``cell`` key of every point of each view ((M_i,) int64), if known.

    Returns:
        (A, 3) float32 cleaned points to append (voxelized; none within one voxel of
        ``points``), or None when the views add nothing.
    """
    c = cleaning
    v = c.voxel_size
    margin = max(c.ror_radius, 3.0 * v)
    new = np.concatenate(views)
    new_keys = occupancy.point_keys(new, cell) if view_keys is None \
        else np.concatenate(view_keys)
    # candidates: new points in occupancy cells the object does not occupy yet
    cand = new[~occupancy.contains(keys, new_keys)]
    if cand.shape[0] == 0:
        return None
    # the stored points around them (cells of ``margin`` metres, one ring)
    around = occupancy.dilate_keys(occupancy.voxel_keys(cand, margin), 1)
    local = points[occupancy.contains(around, occupancy.point_keys(points, margin))]
    fresh = cand
    if local.shape[0]:
        d, _ = cKDTree(local, balanced_tree=False).query(cand, k=1, distance_upper_bound=v)
        fresh = cand[~np.isfinite(d)]       # farther than one voxel from the stored cloud
    if fresh.shape[0] == 0:
        return None
    fresh = voxel_downsample(fresh, v)
    context = local
    if local.shape[0]:
        d, _ = cKDTree(fresh, balanced_tree=False).query(local, k=1,
                                                         distance_upper_bound=margin)
        context = local[np.isfinite(d)]
    if fresh.shape[0] + context.shape[0] < c.min_points:
        return None
    cleaned, _ = clean_cloud(np.concatenate([fresh, context]),
                             dataclasses.replace(c, voxel_size=0.0))
    # the filters keep the inliers in input order: the fresh survivors come first
    m = prefix_from(cleaned, fresh)
    return cleaned[:m] if m > 0 else None


def grown_box(box: OrientedBox, hull: Optional[np.ndarray], points: np.ndarray,
              added: np.ndarray) -> Tuple[OrientedBox, Optional[np.ndarray]]:
    """The minimal oriented box (and convex-hull vertices) of ``points`` plus ``added``.

    The box stays when it encloses the added points (it is then still the minimal one);
    otherwise it is recomputed from the convex hull of the old hull (or of ``points`` when
    ``hull`` is None) and the added points, which has the same minimal box as the whole cloud.

    Args:
        box: the minimal box of ``points``; ``hull``: (H, 3) float32 hull vertices of
            ``points``, or None if not known.
        points: (N, 3) float32 stored cloud; ``added``: (M, 3) float32 new points, M >= 1.

    Returns:
        (box, hull): the new box and (H', 3) float32 hull vertices, or None as hull when
        qhull cannot build one (degenerate, e.g. coplanar, cloud: the box is then computed
        from every point).
    """
    if encloses(box, added):
        return box, hull
    base = hull if hull is not None else points
    cand = np.concatenate([base, added]).astype(np.float64)
    try:
        new_hull = cand[hull_vertices(cand)].astype(np.float32)
        return oriented_box(new_hull), new_hull
    except (RuntimeError, ValueError):   # qhull: degenerate (e.g. coplanar) cloud
        return oriented_box(np.concatenate([points, added])), None


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """(H,) int64 ascending indices of the convex-hull vertices of (N, 3) float64 ``points``:
    what ``scipy.spatial.ConvexHull(points).vertices`` gives (both run qhull with its
    triangulated output, ``Qt``), through Open3D, which needs no temporary file per call.

    Raises:
        RuntimeError: qhull cannot build a hull (fewer than 4 points, or all coplanar).
    """
    _, idx = _o3d_cloud(points).compute_convex_hull(joggle_inputs=False)
    return np.unique(np.asarray(idx, dtype=np.int64))


def _o3d_cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    """An Open3D point cloud of (N, 3) float64 ``points``."""
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
