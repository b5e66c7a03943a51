"""The class-size prior: no object of the map is longer than its class allows (ROS-free).

A cup is not a metre long. When a view of a cup also holds a patch of the table top (a mask
misplaced by misregistration, a few flying pixels), merging it as it is would make the cup as
long as the patch, and a long cup then matches every view of the table near it. The world
model therefore bounds every object by the largest plausible side of its class
(``WorldConfig.class_max_size``, :data:`~semantic_mapping.world.config.COCO_MAX_SIZE`):

- a merge or a new object whose box is longer keeps, along each box axis that is too long,
  only the window of the allowed length that holds the most evidence (:func:`window_mask`;
  evidence = points weighted by how many frames saw their cell): the part seen most often is
  the object, what sticks out of the window is not;
- a fusion or a track match whose union would be longer is refused
  (:func:`union_extent`), so two chairs are never made into one 2 m chair.

The resulting box never exceeds the limit (:func:`fitted_box`). A trimmed object remembers
its :class:`Window`: the next views add only what lies inside it while most of each view does
(the parts the prior refused are not added and trimmed again every frame); a view that lies
mostly outside is evidence that the window is wrong, and the window is chosen again from all
the evidence. Points are (N, 3) float32 metres in the world frame; boxes
:class:`~semantic_mapping.types.OrientedBox` (``R`` columns = box axes, ``extent`` full side
lengths, metres).
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.cloud import oriented_box
from semantic_mapping.types import OrientedBox
from semantic_mapping.world.merge import hull_vertices

#: Slack on the limit, metres (rounding of box fitting; not a tolerance on the prior).
EPS = 1e-6


def too_long(box: OrientedBox, limit: float) -> bool:
    """True when a side of ``box`` exceeds ``limit`` metres (``inf`` = never)."""
    return bool(np.max(np.asarray(box.extent, dtype=np.float64)) > limit + EPS)


def union_extent(box: OrientedBox, points: np.ndarray) -> np.ndarray:
    """(3,) float64 side lengths, metres, of the smallest box in the frame of ``box`` that
    encloses ``box`` and the (M, 3) ``points`` (an upper bound of what the minimal box of the
    union would be along its longest side, cheap: O(M))."""
    R = np.asarray(box.R, dtype=np.float64)
    half = 0.5 * np.asarray(box.extent, dtype=np.float64)
    local = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - box.center) @ R
    if local.shape[0] == 0:
        return 2.0 * half
    lo = np.minimum(local.min(axis=0), -half)
    hi = np.maximum(local.max(axis=0), half)
    return hi - lo


#: (8, 3) the signs of the corners of a box, in the order of :func:`box_corners`.
_CORNER_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)],
                         np.float64)
_CORNER_SIGNS.flags.writeable = False


def box_corners(box: OrientedBox) -> np.ndarray:
    """(8, 3) float64 corners of ``box``, metres."""
    return box.center + (_CORNER_SIGNS * 0.5 * np.asarray(box.extent)) @ np.asarray(box.R).T


@dataclasses.dataclass
class Window:
    """Where a trimmed object may lie: between ``lo`` and ``hi`` ((3,) float64 metres, -inf /
    inf on axes that were not windowed) along the axes ``R`` ((3, 3), columns) about
    ``center`` ((3,) metres)."""

    center: np.ndarray
    R: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which of the (N, 3) ``points`` lie in the window."""
        local = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - self.center) @ self.R
        return np.all((local >= self.lo - EPS) & (local <= self.hi + EPS), axis=1)

    def restrict(self, views: Sequence[np.ndarray], keys: Optional[Sequence[np.ndarray]]
                 ) -> Optional[Tuple[list, Optional[list]]]:
        """The parts of (M_i, 3) ``views`` (and of their (M_i,) point ``keys``, if given) inside
        the window, or None when most of their points lie outside (the window may be wrong)."""
        masks = [self.inside(v) for v in views]
        n_in = sum(int(np.count_nonzero(m)) for m in masks)
        if 2 * n_in < sum(m.size for m in masks):
            return None
        out = [v[m] for v, m in zip(views, masks)]
        return out, (None if keys is None else [k[m] for k, m in zip(keys, masks)])


def window_mask(points: np.ndarray, weights: np.ndarray, box: OrientedBox,
                limit: float) -> Tuple[Optional[np.ndarray], Optional[Window]]:
    """The points inside the heaviest window of ``limit`` metres along every axis of ``box``
    whose side is longer than ``limit``.

    Args:
        points: (N, 3) metres, N >= 1; ``weights``: (N,) >= 0 evidence per point.
        box: a box enclosing ``points`` (its axes are the windows' directions).
        limit: the allowed side, metres (finite, > 0).

    Returns:
        ((N,) bool, True for the points kept (at least one), and the :class:`Window`), or
        (None, None) when no side is too long. Axes are windowed one after the other, each on
        the points the previous ones kept; within one axis the window starts at a point and
        holds the most weight (ties: the lowest start).
    """
    R = np.asarray(box.R, dtype=np.float64)
    center = np.asarray(box.center, dtype=np.float64)
    local = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - center) @ R
    w = np.asarray(weights, dtype=np.float64)
    keep = None
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    for axis in range(3):
        sel = np.arange(local.shape[0]) if keep is None else np.flatnonzero(keep)
        p = local[sel, axis]
        if p.size == 0 or p.max() - p.min() <= limit + EPS:
            continue
        order = np.argsort(p, kind='stable')
        ps = p[order]
        cw = np.concatenate([[0.0], np.cumsum(w[sel][order])])
        end = np.searchsorted(ps, ps + limit, side='right')
        gain = cw[end] - cw[np.arange(ps.size)]
        start = ps[int(np.argmax(gain))]
        lo[axis], hi[axis] = start, start + limit
        inside = (local[:, axis] >= start) & (local[:, axis] <= start + limit)
        keep = inside if keep is None else keep & inside
    if keep is None:
        return None, None
    return keep, Window(center.copy(), R.copy(), lo, hi)


def fitted_box(points: np.ndarray, frame: OrientedBox,
               limit: float) -> Tuple[OrientedBox, Optional[np.ndarray]]:
    """The minimal oriented box of (N, 3) ``points``, or, when one of its sides would exceed
    ``limit`` metres, the smallest box in the frame of ``frame`` that encloses them (its sides
    are no longer than the points' spread along ``frame``'s axes, which :func:`window_mask`
    bounded by ``limit``).

    Returns:
        (box, hull): the box and the (H, 3) float32 convex-hull vertices of ``points`` (the
        minimal box is computed from them; None when qhull cannot build a hull, e.g. for a
        coplanar cloud, and the box is then computed from every point).
    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    hull = None
    try:
        hull = pts[hull_vertices(pts.astype(np.float64))]
    except (RuntimeError, ValueError):   # qhull: too few or degenerate (e.g. coplanar) points
        pass
    box = oriented_box(hull if hull is not None else pts)
    if not too_long(box, limit):
        return box, hull
    R = np.asarray(frame.R, dtype=np.float64)
    local = (pts.astype(np.float64) - frame.center) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    extent = np.maximum(hi - lo, 0.005)
    return OrientedBox(center=frame.center + R @ (0.5 * (lo + hi)), R=R.copy(),
                       extent=extent), hull
