"""Keep only the object in an observation: what its mask covers behind or under it is cut away.

A segmentation mask from a real model covers more than the object (measured on the shared
real redkitchen clip 0-299 with the shared YOLOv8n-seg model, see the README's mapping
section): the wall or counter seen through a chair's backrest and between its legs (11 % of a
chair mask's pixels lie more than 0.3 m behind its median depth, 19 % of its cleaned points),
the floor under and around a chair (11 % of its points), the table top around a cup (32 % of
its points). Such a patch is a coherent second surface, not an outlier, so SOR and ROR keep
it. Two rules take it out, each a pure function returning a keep mask (point order is kept):

- :func:`background_cut` (camera depth, per pixel): the object is the nearest surface that
  holds a substantial share of the mask; a surface separated from it by an empty depth gap
  and lying behind it is background seen through or past it, unless it lies under the
  object's own footprint (:func:`under_footprint`: a table's rear legs seen under its top).
- :func:`support_cut` (world heights, per pixel): a horizontal layer at the bottom of the
  observation with the object standing above it is the floor or table top the object rests
  on; it and what lies below it are cut.
"""

from __future__ import annotations

import functools
from typing import Callable, Optional, Sequence, Tuple

import numpy as np

__all__ = ['background_cut', 'under_footprint', 'support_cut', 'continues_around',
           'SPARSE_SHARE', 'PEAK_RATIO', 'MIN_LAYER_POINTS', 'FOOTPRINT_RATIO',
           'SURROUNDINGS_SHARE']

#: A depth bin (a quarter of the gap wide) holding at most this share of the mask's pixels (and
#: at least one pixel's worth) counts as empty: flying pixels at depth edges, which bridge any
#: gap between object and background in the sorted depths, do not close a gap. On the real clip
#: they are 1-8 pixels per 0.1 m of depth in masks of 2-10 k pixels.
SPARSE_SHARE = 0.002

#: A horizontal surface concentrates its points at one height; a vertical one (a wall, a cup's
#: side) spreads them evenly, so its slab holds about as many points as the slabs of the same
#: thickness just above and below it. A layer is a slab holding at least this many times the
#: denser of those two.
PEAK_RATIO = 1.5

#: A support holds at least this many points (pixels): fewer give no evidence of a plane.
MIN_LAYER_POINTS = 40

#: A bottom slab spreading (standard deviation along its wider horizontal axis) at least this
#: many times as wide as everything above it reaches beyond the footprint of what stands on it.
FOOTPRINT_RATIO = 2.0


def _vector_key(v: Sequence[float]) -> Tuple[float, ...]:
    """A direction as a hashable tuple of its (3,) float64 values (the key of the cached frames
    below: the up direction is one per map, the view one per image)."""
    return tuple(np.asarray(v, dtype=np.float64).reshape(3).tolist())


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=16)
def _up_frame(up: Tuple[float, float, float]
              ) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(u, u in float32, e1, e2) of a direction ``up``, read-only, float64 but the second: the
    unit up vector and two horizontal unit axes perpendicular to it and to each other; None
    when ``up`` has no length. Cached: computing them (``np.cross``) cost more than many a
    small observation's support cut."""
    u = np.asarray(up, dtype=np.float64)
    norm = float(np.linalg.norm(u))
    if not norm > 0.0:
        return None
    u = u / norm
    e1 = np.cross(u, (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0))
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    return _frozen(u), _frozen(u.astype(np.float32)), _frozen(e1), _frozen(e2)


@functools.lru_cache(maxsize=64)
def _footprint_axes(up: Tuple[float, float, float], view: Tuple[float, float, float]
                    ) -> Tuple[np.ndarray, np.ndarray]:
    """The (3, 3) axes of :func:`under_footprint` (columns: up, the view's horizontal
    direction, across it), float64 and float32, read-only; cached per (up, view) pair (the
    objects of one image share the view)."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    f = np.asarray(view, dtype=np.float64)
    f = f - float(f @ u) * u
    if float(np.linalg.norm(f)) < 0.1:                # looking down: any horizontal axes
        f = np.cross(u, (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0))
    f = f / np.linalg.norm(f)
    axes = np.stack([u, f, np.cross(u, f)], axis=1)
    return _frozen(axes), _frozen(axes.astype(np.float32))


def background_cut(z: np.ndarray, gap: float, min_share: float) -> np.ndarray:
    """Which pixels belong to the object's depth layer or lie in front of it.

    The depths are binned (bins a quarter of ``gap`` wide, starting at the nearest depth); a
    bin holding at most :data:`SPARSE_SHARE` of the pixels (at least one pixel) is empty, and
    a run of empty bins at least ``gap`` wide separates two depth layers. The object's layer
    is the nearest one holding at least ``min_share`` of the pixels (the largest when none
    does): the object is the nearest dominant surface of its mask, and whatever lies beyond
    an empty gap behind it cannot be the object's own surface, which is continuous in depth
    (a table seen obliquely spans a metre of depth without a gap). Layers in front of it are
    kept (an object's own parts can be smaller than ``min_share``). When a layer lies behind
    the object's, every pixel from half a gap behind the object's layer on is cut (the
    background and the flying pixels before it); so are pixels beyond a gap without a single
    pixel (stray pixels far behind, too few for a layer). The sparse far end of the object's
    own surface, which no empty gap separates, stays.

    Args:
        z: (N,) float depths, metres, finite, in the camera's optical frame (z forward).
        gap: the least empty depth interval between object and background, metres; <= 0
            keeps everything.
        min_share: share of the pixels (0..1) the object's layer holds at least.

    Returns:
        (N,) bool, True for pixels kept; all True when there is no gap or no layer.
    """
    z = np.asarray(z)
    n = z.shape[0]
    keep = np.ones(n, dtype=bool)
    if n == 0 or not gap > 0.0:
        return keep
    width = 0.25 * float(gap)
    zf = z.astype(np.float64)
    idx = np.floor((zf - float(zf.min())) / width).astype(np.int64)
    counts = np.bincount(idx)
    occupied = np.flatnonzero(counts > max(1.0, SPARSE_SHARE * n))
    if occupied.size == 0:
        return keep
    # a layer ends where at least 4 empty bins (the gap) follow its last occupied bin
    breaks = np.flatnonzero(np.diff(occupied) > 4)
    cut = []
    if breaks.size == 0:                               # one layer: the object's
        end = int(occupied[-1])
    else:
        first = np.concatenate(([0], breaks + 1))
        last = np.concatenate((breaks, [occupied.size - 1]))
        cum = np.concatenate(([0], np.cumsum(counts)))
        share = (cum[occupied[last] + 1] - cum[occupied[first]]) / float(n)
        big = np.flatnonzero(share >= float(min_share))
        layer = int(big[0]) if big.size else int(np.argmax(share))
        end = int(occupied[last[layer]])              # the object layer's last occupied bin
        if layer + 1 < first.size:                     # a layer behind: from half a gap on
            cut.append(end + 3)
    empty = counts[end + 1:] == 0
    if empty.size >= 4:                                # isolated pixels beyond an empty gap
        run = empty[:-3] & empty[1:-2] & empty[2:-1] & empty[3:]
        if run.any():
            cut.append(end + 1 + int(np.argmax(run)))
    if cut:
        keep = idx < min(cut)
    return keep


def under_footprint(points: np.ndarray, kept: np.ndarray, up: Sequence[float],
                    view: Sequence[float], margin: float = 0.0) -> np.ndarray:
    """Which of the points not ``kept`` lie under the kept ones: within their horizontal
    extent (grown by ``margin``) and not above their top.

    A table's rear legs, seen under its top past the front legs, lie behind an empty depth gap
    as background does, but under the table's own footprint; what is seen through or past an
    object lies beyond it. The extent is the kept points' range along the view's horizontal
    direction and across it (along two horizontal axes when the view is nearly vertical),
    grown by ``margin`` (the mask's erosion and edges trim the visible top: a leg stands at its
    edge).

    Args:
        points: (N, 3) float, metres, world frame.
        kept: (N,) bool, the points kept so far.
        up: (3,) the world's up direction.
        view: (3,) the camera's viewing direction (optical z axis) in the world frame.
        margin: metres added to the extent on every side.

    Returns:
        (N,) bool, True for points not kept that lie under the kept ones.
    """
    pts = np.asarray(points)
    kept = np.asarray(kept, dtype=bool)
    out = np.zeros(kept.shape[0], dtype=bool)
    if kept.all() or not kept.any():
        return out
    axes64, axes32 = _footprint_axes(_vector_key(up), _vector_key(view))
    c = (pts @ axes32 if pts.dtype == np.float32 else pts @ axes64).T    # (3, N) view
    # per axis: a (N, 3) array reduces slowly along its first axis
    ck = [c[j][kept] for j in range(3)]
    lo = np.array([x.min() for x in ck[1:]], dtype=c.dtype) - margin
    hi = np.array([x.max() for x in ck[1:]], dtype=c.dtype) + margin
    cut = np.flatnonzero(~kept)
    cc = [c[j][cut] for j in range(3)]
    # not above the top (no margin up), any depth below it
    out[cut] = (cc[0] <= ck[0].max()) & (cc[1] >= lo[0]) & (cc[1] <= hi[0]) \
        & (cc[2] >= lo[1]) & (cc[2] <= hi[1])
    return out


#: Of the surroundings of an object's mask (:func:`continues_around`), at least this share of
#: the surface lies in its lowest layer when that layer is what the object stands on. Measured
#: on the simulator's lab (realistic preset) and the real redkitchen clip: around chairs and
#: tables, the floor that their masks hold covers 0.34-0.85 (lab, 10th-90th percentile) and
#: 0-0.43 (real; its ring often shows little floor) of the surroundings with none of it
#: lower; their own seat or top covers 0.01-0.16 of the surroundings while 0.24-0.93 of them
#: lie lower (the floor around them).
SURROUNDINGS_SHARE = 0.1


def continues_around(heights: np.ndarray, weights: Optional[np.ndarray], level: float,
                     thickness: float) -> bool:
    """Whether a horizontal surface at ``level`` continues around the object at that height
    more than the scene around it drops below it: then it is the floor or table top the object
    stands on, not a surface of the object's own.

    The object's own seat or top ends at its edge, and around it the scene drops (the floor
    beside a chair, under a table's edge); the floor a chair's or table's mask holds between
    and around its legs goes on outside the mask at the same height, and nothing around lies
    under it.

    Args:
        heights: (M,) float, metres along the up direction, of the pixels around the mask
            (world frame; see :func:`semantic_mapping.mapping.pipeline.surroundings`).
        weights: (M,) float >= 0, the surface each stands for (depth squared); None = 1 each.
        level: the surface's height, metres.
        thickness: half-thickness of a layer, metres; the surface is ``level`` +- 2 x this.

    Returns:
        True when at least :data:`SURROUNDINGS_SHARE` of the surroundings' weight lies within
        2 ``thickness`` of ``level`` and at least as much as lies lower; False without
        surroundings.
    """
    hs = np.asarray(heights, dtype=np.float64).reshape(-1)
    if hs.size == 0:
        return False
    w = np.ones(hs.size) if weights is None else np.asarray(weights, dtype=np.float64)
    total = float(w.sum())
    if not total > 0.0:
        return False
    band = 2.0 * float(thickness)
    at = float(w[np.abs(hs - level) <= band].sum()) / total
    below = float(w[hs < level - band].sum()) / total
    return at >= SURROUNDINGS_SHARE and at >= below


def _spreads(m: np.ndarray, sa: np.ndarray, sb: np.ndarray, saa: np.ndarray, sbb: np.ndarray,
             sab: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(narrow, wide): the eigenvalues (m^2) of the weighted 2x2 covariance of point sets given
    by their weight ``m`` and weighted sums of a, b, a^2, b^2, ab; NaN where ``m`` is 0."""
    with np.errstate(invalid='ignore', divide='ignore'):
        ma, mb = sa / m, sb / m
        caa, cbb, cab = saa / m - ma * ma, sbb / m - mb * mb, sab / m - ma * mb
        mid, rad = 0.5 * (caa + cbb), np.sqrt(0.25 * (caa - cbb) ** 2 + cab * cab)
    return mid - rad, mid + rad


def support_cut(points: np.ndarray, weights: Optional[np.ndarray], up: Sequence[float],
                thickness: float, min_share: float, min_remaining: float,
                own_surface: bool,
                surroundings: Optional[Callable[[], Tuple[np.ndarray, np.ndarray]]] = None
                ) -> np.ndarray:
    """Which points lie above the horizontal surface the object stands on.

    Heights ``h = points @ up`` are binned (bins half ``thickness`` wide, from the lowest
    point); a *slab* is 4 consecutive bins (``2 * thickness`` thick). A slab is a surface when
    it holds at least ``min_share`` of the weight and :data:`MIN_LAYER_POINTS` points, and
    its points spread horizontally in both directions (standard deviation across their
    narrower horizontal axis at least ``thickness``: a surface, not a line; depth
    quantization, ~1 cm steps at 2 m for a Kinect v1, slices a vertical surface seen from
    above into horizontal lines a few centimetres apart). A surface is a support candidate
    when

    - it is a *layer*: it holds at least :data:`PEAK_RATIO` times the weight of each of the
      slabs just above and just below it (a horizontal surface concentrates its points at one
      height; a vertical one spreads them evenly), or
    - (objects without a horizontal surface of their own only) it is the bottom slab of the
      observation and spreads at least :data:`FOOTPRINT_RATIO` times as wide (standard
      deviation along its wider horizontal axis) as everything above it: a surface reaching
      beyond the footprint of what stands on it (the strip of table top that a cup's mask
      covers behind the cup), even where the object's own base makes it no peak.

    The lowest candidate (the heaviest slab starting within one slab of it; the surface's
    height is that slab's heaviest bin) is cut, from one ``thickness`` above the surface down,
    with everything below it (the object rests on it, so nothing of the object lies under it:
    what does is seen past its edge), when

    - at least ``min_remaining`` of the weight lies above it (an observation that is mostly
      one horizontal surface, such as a book or a table top seen from above, is the object
      itself), and
    - for an object with a horizontal surface of its own (``own_surface``: a table's top, a
      chair's seat, a laptop's base, a monitor's foot; the caller's class rule), another
      layer lies above it: a single layer may be the object's own surface, the lowest of two
      is what the object stands on (the floor under a table or chair); or, given
      ``surroundings``, the single layer continues around the object
      (:func:`continues_around`): the floor a chair's mask holds between its legs while its
      seat is hidden (pushed under a table) or not a layer of its own.

    Args:
        points: (N, 3) float, metres, world frame (the back-projected pixels: continuous
            heights; voxel centroids would put a vertical surface's heights on a comb).
        weights: (N,) float >= 0, the surface each point stands for (e.g. depth squared for
            pixels, so that shares are area shares); None = 1 each.
        up: (3,) the world's up direction (normalized here), e.g. (0, 0, 1) for a z-up map.
        thickness: half-thickness of a layer, metres (depth noise); <= 0 keeps everything.
        min_share: share of the weight (0..1) a support holds at least.
        min_remaining: share of the weight (0..1) that must remain above the cut.
        own_surface: the object has a horizontal surface of its own.
        surroundings: for ``own_surface`` objects, a callable giving the (M,) heights (metres
            along ``up``) and (M,) weights of the pixels around the object's mask; called
            only when a single layer is found (the projection costs time); None = the single
            layer is always the object's own.

    Returns:
        (N,) bool, True for points kept; all True when no support is found.
    """
    pts = np.asarray(points)
    n = pts.shape[0] if pts.ndim == 2 else 0
    keep = np.ones(n, dtype=bool)
    frame = _up_frame(_vector_key(up))
    if n < 3 or not thickness > 0.0 or frame is None:
        return keep
    u, u32, e1, e2 = frame
    h = pts @ u32 if pts.dtype == np.float32 else pts.astype(np.float64) @ u
    t = float(thickness)
    idx = np.floor((h - h.min()) / np.float32(0.5 * t)).astype(np.int64)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    total = float(w.sum())
    if not total > 0.0:
        return keep
    nb = int(idx.max()) + 1
    k = np.arange(nb)
    end = np.minimum(k + 4, nb)

    def prefix(values: Optional[np.ndarray], at: np.ndarray = idx) -> np.ndarray:
        """Prefix sums over the bins of ``values`` (counts when None) of the points ``at``."""
        out = np.zeros(nb + 1)
        np.cumsum(np.bincount(at, weights=values, minlength=nb), out=out[1:])
        return out

    cum_w, cum_n = prefix(w), prefix(None)
    mass, count = cum_w[end] - cum_w[k], cum_n[end] - cum_n[k]         # slab = bins k .. k+3
    above_slab = np.concatenate((mass[4:], np.zeros(min(4, nb))))    # bins k+4 .. k+7
    below_slab = np.concatenate((np.zeros(min(4, nb)), mass[:-4] if nb > 4 else mass[:0]))
    heavy = (mass >= float(min_share) * total) & (count >= MIN_LAYER_POINTS)
    peak = heavy & (mass >= PEAK_RATIO * np.maximum(above_slab, below_slab))
    bottom = np.zeros(nb, dtype=bool)
    if not own_surface:
        bottom[:4] = heavy[:4] & ~peak[:4]
    if not (peak.any() or bottom.any()):
        return keep
    # horizontal spreads, from the weighted moments of the points in the slabs that need them
    if bottom.any():
        ps, ws, at = np.ascontiguousarray(pts, dtype=np.float64), w, idx
    else:
        slabs = np.flatnonzero(peak)
        bins = np.zeros(nb + 4, dtype=bool)
        for d in range(4):
            bins[slabs + d] = True
        sel = np.flatnonzero(bins[idx])
        ps, ws, at = pts[sel].astype(np.float64), w[sel], idx[sel]
    a, b = ps @ e1, ps @ e2
    wa, wb = ws * a, ws * b
    moments = [prefix(v, at) for v in (ws, wa, wb, wa * a, wb * b, wa * b)]
    narrow, wide = _spreads(*[c[end] - c[k] for c in moments])
    with np.errstate(invalid='ignore'):
        flat = narrow >= t * t
        layer = peak & flat
        candidate = layer.copy()
        if bottom.any():
            _, wide_rest = _spreads(*[c[-1] - c[end] for c in moments])
            candidate[:4] |= bottom[:4] & flat[:4] \
                & (wide[:4] >= FOOTPRINT_RATIO ** 2 * wide_rest[:4])
    if not candidate.any():
        return keep
    lo = int(np.argmax(candidate))                                   # the lowest candidate
    near = np.flatnonzero(candidate[lo:lo + 4]) + lo
    best = int(near[int(np.argmax(mass[near]))])
    # the surface lies in the slab's heaviest bin; the cut is one thickness above it
    per_bin = np.diff(cum_w)
    top = best + int(np.argmax(per_bin[best:best + 4])) + 3          # first bin kept
    if top >= nb or float(cum_w[-1] - cum_w[top]) < float(min_remaining) * total:
        return keep
    if own_surface and not layer[top:].any():
        if surroundings is None:
            return keep
        level = float(h.min()) + (top - 3 + 0.5) * 0.5 * t        # the surface bin's centre
        around_h, around_w = surroundings()
        if not continues_around(around_h, around_w, level, t):
            return keep
    return idx >= top
