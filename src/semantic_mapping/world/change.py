"""Change detection: evidence of absence from what the camera saw (issue #16; ROS-free).

A confirmed static object that should be visible in a frame and is not detected there is
evidence against it; seen again, evidence for it. "Should be visible" is the visibility test of
:func:`classify_points`: each point of the object's cloud is projected into the frame's depth
summary (:class:`DepthView`, made by :func:`summarize_depth`) and sorted into

- :data:`OUTSIDE`: behind the camera or outside the image;
- :data:`OUT_OF_RANGE`: nearer than ``min_range`` or farther than ``max_range``;
- :data:`NO_DEPTH`: no valid depth in its cell of the summary;
- :data:`OCCLUDED`: the measured depth is in front of the point by more than ``margin``
  (something nearer hides it);
- :data:`SURFACE`: the measured depth is within ``margin`` of the point (a surface is there);
- :data:`THROUGH`: the measured depth is behind the point by more than ``margin``: the camera
  looks through where the point was.

The summary keeps the *nearest* valid depth of each cell (min-pooling), so a cell counts as
seen through only when every valid pixel in it lies behind the point: one pixel of the object
still there is enough to keep the point.

The rule (:class:`ChangeDetector`, parameters ``change_*`` of
:class:`~semantic_mapping.world.config.WorldConfig`): in a frame where a confirmed static object
was not detected, it is *seen through* when at least ``change_min_visible`` of its sampled
points are visible (SURFACE or THROUGH: in view, in range, with depth, not hidden by something
nearer) and at least ``change_through_fraction`` of those are THROUGH; its evidence
(:class:`Evidence`) counts such frames in a row. A frame where it is detected, or where it is
in view with at least as many SURFACE points as THROUGH ones (it is there, the detector missed
it), ends the run. It is removed when the run reaches ``change_min_frames`` frames spanning at least ``change_min_seconds``.
Occluded, out-of-range, outside and no-depth points are never evidence either way. Dynamic
classes keep their own rule (``dynamic_timeout``); unconfirmed objects the clean-up rule.

Arrays: points (N, 3) float32 metres in the world frame; depth (h, w) float32 metres, 0 = no
valid depth; transforms (4, 4) float64.

Usage::

    view = DepthView.from_depth(stamp, depth_m, intrinsics, T_world_camera, cell=8)
    codes = classify_points(points, view, max_range=5.0, margin=0.15)
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.types import ObjectRecord

#: point classes of :func:`classify_points` (int8)
OUTSIDE, OUT_OF_RANGE, NO_DEPTH, OCCLUDED, SURFACE, THROUGH = 0, 1, 2, 3, 4, 5
#: the names of the classes, by code
CLASS_NAMES = ('outside', 'out_of_range', 'no_depth', 'occluded', 'surface', 'through')


@functools.lru_cache(maxsize=16)
def _raw_range(depth_scale: float, min_depth: float, max_depth: float) -> Tuple[int, int]:
    """The 16UC1 values whose depth (float32 of value x ``depth_scale``, as
    :func:`semantic_mapping.mapping.depth.decode_depth` computes it) lies in
    [``min_depth``, ``max_depth``]: (lowest, highest), value 0 never valid."""
    z = (np.arange(65536, dtype=np.float64) * float(depth_scale)).astype(np.float32)
    lo = max(int(np.searchsorted(z, np.float32(min_depth), side='left')), 1)
    hi = int(np.searchsorted(z, np.float32(max_depth), side='right')) - 1
    return lo, hi


def _block_min(x: np.ndarray, cell: int, fill) -> np.ndarray:
    """Minimum of each ``cell`` x ``cell`` block of (H, W) ``x`` (padded with ``fill``)."""
    H, W = x.shape
    h, w = -(-H // cell), -(-W // cell)
    if (h * cell, w * cell) != (H, W):
        padded = np.full((h * cell, w * cell), fill, dtype=x.dtype)
        padded[:H, :W] = x
        x = padded
    # rows first: the inner reduction runs over contiguous rows (fast)
    return x.reshape(h, cell, w * cell).min(axis=1).reshape(h, w, cell).min(axis=2)


def summarize_depth(depth: np.ndarray, cell: int, depth_scale: float = 0.001,
                    min_depth: float = 0.0, max_depth: float = math.inf) -> np.ndarray:
    """The nearest valid depth of each ``cell`` x ``cell`` block of pixels (min-pooling).

    Args:
        depth: (H, W) uint16 raw depth (x ``depth_scale`` metres) or float32/float64 metres.
        cell: block side, pixels, >= 1; a partial block at the right or bottom border is a
            block of its own.
        depth_scale, min_depth, max_depth: as in
            :func:`semantic_mapping.mapping.depth.decode_depth`: 0, NaN, inf, negative depth
            and depth outside [min_depth, max_depth] metres is invalid.

    Returns:
        (ceil(H / cell), ceil(W / cell)) float32 metres, 0 where a block has no valid depth;
        the same values as min-pooling ``decode_depth``'s metres.
    """
    if cell < 1:
        raise ValueError('cell must be >= 1 pixel, got %r' % (cell,))
    d = np.asarray(depth)
    if d.dtype == np.uint16:
        lo, hi = _raw_range(depth_scale, min_depth, max_depth)
        # shifted by lo, values below lo wrap around above every valid one (lo >= 1) and values
        # above hi stay above hi - lo: a block's minimum is valid exactly when it is <= hi - lo
        m = _block_min(d - np.uint16(lo), cell, np.uint16(65535))
        out = ((m.astype(np.float64) + lo) * float(depth_scale)).astype(np.float32)
        out[m > hi - lo] = 0.0
        return out
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError('depth must be uint16 (raw units) or float (metres), got %s' % d.dtype)
    z = d.astype(np.float32, copy=False)
    with np.errstate(invalid='ignore'):
        valid = np.isfinite(z) & (z > 0) & (z >= np.float32(min_depth)) \
            & (z <= np.float32(max_depth))
    m = _block_min(np.where(valid, z, np.float32(np.inf)), cell, np.float32(np.inf))
    m[~np.isfinite(m)] = 0.0
    return m


def scale_intrinsics(fx: float, fy: float, cx: float, cy: float,
                     cell: int) -> Tuple[float, float, float, float]:
    """Pinhole intrinsics of the summary image of :func:`summarize_depth` (pixels of the summary):
    full-resolution pixel u (centre-based coordinates) lies in summary pixel
    ``round((u - (cell - 1) / 2) / cell)`` = ``floor((u + 0.5) / cell)``."""
    c = float(cell)
    off = (c - 1.0) / 2.0
    return fx / c, fy / c, (cx - off) / c, (cy - off) / c


@dataclasses.dataclass
class DepthView:
    """What the camera saw in one frame, for the visibility test.

    Attributes:
        stamp: the frame's time, seconds.
        depth: (h, w) float32 metres: nearest valid depth of each cell, 0 = none valid.
        fx, fy, cx, cy: pinhole intrinsics of ``depth``, in its pixels (lens distortion is
            not modelled: a summary cell is several pixels wide).
        T_world_camera: (4, 4) float64, the optical frame's pose in the world frame.
    """

    stamp: float
    depth: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    T_world_camera: np.ndarray

    @classmethod
    def from_depth(cls, stamp: float, depth: np.ndarray, intrinsics, T_world_camera: np.ndarray,
                   cell: int, depth_scale: float = 0.001, min_depth: float = 0.0,
                   max_depth: float = math.inf) -> 'DepthView':
        """The view of a full-resolution depth image (as :func:`summarize_depth` takes it) with
        its :class:`~semantic_mapping.geometry.CameraIntrinsics`, summarized by ``cell``."""
        fx, fy, cx, cy = scale_intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx,
                                          intrinsics.cy, cell)
        return cls(stamp=float(stamp),
                   depth=summarize_depth(depth, cell, depth_scale, min_depth, max_depth),
                   fx=fx, fy=fy, cx=cx, cy=cy,
                   T_world_camera=np.asarray(T_world_camera, dtype=np.float64))

    @property
    def position(self) -> np.ndarray:
        """(3,) float64, the camera's position in the world frame, metres."""
        return self.T_world_camera[:3, 3].copy()


def classify_points(points: np.ndarray, view: DepthView, max_range: float, margin: float,
                    min_range: float = 0.1) -> np.ndarray:
    """The visibility class of each point in ``view`` (see the module's list).

    Args:
        points: (N, 3) float32/float64 metres, world frame.
        view: the frame's depth summary and pose.
        max_range, min_range: points whose depth along the optical axis lies outside
            [min_range, max_range] metres are OUT_OF_RANGE.
        margin: metres; measured depth within this of the point's depth is SURFACE.

    Returns:
        (N,) int8 codes (OUTSIDE ... THROUGH).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.full(p.shape[0], OUTSIDE, dtype=np.int8)
    if p.shape[0] == 0:
        return out
    T = view.T_world_camera
    R, t = T[:3, :3], T[:3, 3]
    pc = (p - t) @ R                     # world -> camera: R^T (p - t), row-wise
    z = pc[:, 2]
    front = z > 1e-6
    zs = np.where(front, z, 1.0)
    u = np.floor(view.fx * pc[:, 0] / zs + view.cx + 0.5)
    v = np.floor(view.fy * pc[:, 1] / zs + view.cy + 0.5)
    h, w = view.depth.shape
    inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    in_range = inside & (z >= min_range) & (z <= max_range)
    out[inside] = OUT_OF_RANGE
    idx = np.nonzero(in_range)[0]
    d = view.depth[v[idx].astype(np.int64), u[idx].astype(np.int64)]
    zi = z[idx]
    codes = np.full(idx.shape[0], SURFACE, dtype=np.int8)
    codes[d <= 0] = NO_DEPTH
    has = d > 0
    codes[has & (d < zi - margin)] = OCCLUDED
    codes[has & (d > zi + margin)] = THROUGH
    out[idx] = codes
    return out


@dataclasses.dataclass(frozen=True)
class Evidence:
    """Change-detection evidence of one object (saved with the map; immutable: a frame replaces
    it, so copies of an object never share a changing one).

    Attributes:
        through: frames in a row (ended by a detection or a frame showing its surface) in
            which it was seen through and not detected.
        since: stamp of the first frame of that run, seconds (0 when ``through`` is 0).
        last: stamp of the latest frame of that run, seconds.
        reseen: frames that ended a run of ``through`` >= 1 (it was there after all).
    """

    through: int = 0
    since: float = 0.0
    last: float = 0.0
    reseen: int = 0

    def empty(self) -> bool:
        """True when it holds nothing worth saving."""
        return self.through == 0 and self.reseen == 0

    def to_dict(self) -> Dict[str, float]:
        """The JSON form (persistence)."""
        return {'through': int(self.through), 'since': float(self.since),
                'last': float(self.last), 'reseen': int(self.reseen)}

    @classmethod
    def from_dict(cls, d: Dict[str, float]) -> 'Evidence':
        """From :meth:`to_dict`'s form; ValueError on bad values."""
        through, reseen = d['through'], d['reseen']
        since, last = d['since'], d['last']
        for name, v in (('through', through), ('reseen', reseen)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError('evidence %s must be a non-negative integer, got %r' % (name, v))
        for name, v in (('since', since), ('last', last)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError('evidence %s must be a finite number, got %r' % (name, v))
        return cls(through=through, since=float(since), last=float(last), reseen=reseen)


@dataclasses.dataclass
class Change:
    """What change detection did in one frame.

    Attributes:
        stamp: the frame's time, seconds.
        removed: IDs removed (seen through long enough), ascending.
        moved: (removed ID, ID) pairs: a removed object and the object of its label, first seen
            after the removed one was last detected and not yet paired with another, nearest
            to it (likely where it went; a report only, the map is not changed by it).
        added: IDs of objects confirmed in this frame (new to the map since it was started or
            loaded), ascending.
        records: the removed objects as they were (snapshots with their reported cloud and
            box, for markers and logs), in the order of ``removed``.
        checked: objects the visibility test ran on; ``through``: of them, seen through.
    """

    stamp: float
    removed: List[int] = dataclasses.field(default_factory=list)
    moved: List[Tuple[int, int]] = dataclasses.field(default_factory=list)
    added: List[int] = dataclasses.field(default_factory=list)
    records: List[ObjectRecord] = dataclasses.field(default_factory=list)
    checked: int = 0
    through: int = 0


class ChangeDetector:
    """The evidence rule of the module for one map (used by
    :class:`~semantic_mapping.world.model.WorldModel` under its lock).

    Args:
        cfg: the world configuration (the ``change_*`` parameters).
    """

    def __init__(self, cfg):
        self.cfg = cfg
        self._samples: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}   # id -> (points, sample)
        self._confirmed: set = set()        # IDs known to be confirmed (for Change.added)
        self._paired: set = set()           # IDs already reported as where a removed one went

    def known(self, ids: Iterable[int]) -> None:
        """Objects already confirmed (a loaded map): not reported as added."""
        self._confirmed.update(int(i) for i in ids)

    def sample(self, oid: int, points: np.ndarray) -> np.ndarray:
        """At most ``change_sample_points`` rows of ``points`` (every k-th, deterministic),
        float64; cached while the object's cloud array is the same."""
        hit = self._samples.get(oid)
        if hit is not None and hit[0] is points:
            return hit[1]
        n = points.shape[0]
        step = max(1, -(-n // max(int(self.cfg.change_sample_points), 1)))
        s = np.asarray(points[::step], dtype=np.float64)
        self._samples[oid] = (points, s)
        return s

    def observe(self, objects: Dict[int, 'object'], view: DepthView, detected: Iterable[int],
                near: Optional[Iterable[int]] = None) -> Change:
        """One frame's evidence for every confirmed static object not in ``detected``; returns
        the :class:`Change` (``removed``: the objects whose run reached the rule; the caller
        takes them out of the map). ``objects``: ID -> MappedObject (their ``change_evidence`` is
        updated in place); ``near``: the IDs worth testing (e.g. from a centroid index around
        the camera), None = all."""
        cfg = self.cfg
        seen = set(detected)
        change = Change(stamp=view.stamp)
        for oid in sorted(seen):
            obj = objects.get(oid)
            if obj is not None and obj.confirmed and not obj.dynamic \
                    and oid not in self._confirmed:
                self._confirmed.add(oid)
                change.added.append(oid)
            ev = obj.change_evidence if obj is not None else None
            if ev is not None and ev.through > 0:
                obj.change_evidence = Evidence(reseen=ev.reseen + 1)
        ids, samples = [], []
        reach = cfg.change_max_range + 0.5 * cfg.default_max_size
        cam = view.position
        for oid in (objects if near is None else near):
            obj = objects.get(oid)
            if obj is None or oid in seen or obj.dynamic or not obj.confirmed:
                continue
            if float(np.linalg.norm(obj.centroid - cam)) > reach + 0.5 * float(
                    np.max(obj.box.extent)):
                continue
            ids.append(oid)
            samples.append(self.sample(oid, obj.points))
        for oid in [k for k in self._samples if k not in objects]:
            del self._samples[oid]
        if not ids:
            return change
        counts = np.array([s.shape[0] for s in samples])
        codes = classify_points(np.concatenate(samples), view, cfg.change_max_range,
                                cfg.change_depth_margin)
        owner = np.repeat(np.arange(len(ids)), counts)
        per = np.zeros((len(ids), len(CLASS_NAMES)), dtype=np.int64)
        np.add.at(per, (owner, codes.astype(np.int64)), 1)
        # visible: occluded points are hidden by something nearer, never evidence
        in_view = per[:, SURFACE] + per[:, THROUGH]
        for k, oid in enumerate(ids):
            if in_view[k] < cfg.change_min_visible:
                continue
            change.checked += 1
            obj = objects[oid]
            ev = obj.change_evidence if obj.change_evidence is not None else Evidence()
            if per[k, THROUGH] >= cfg.change_through_fraction * in_view[k]:
                change.through += 1
                ev = Evidence(through=ev.through + 1,
                              since=ev.since if ev.through > 0 else view.stamp,
                              last=view.stamp, reseen=ev.reseen)
                if ev.through >= cfg.change_min_frames \
                        and ev.last - ev.since >= cfg.change_min_seconds:
                    change.removed.append(oid)
            elif per[k, SURFACE] >= max(per[k, THROUGH], 1) and ev.through > 0:
                ev = Evidence(reseen=ev.reseen + 1)
            obj.change_evidence = ev
        change.removed.sort()
        change.moved = self._moved(objects, change.removed)
        return change

    def _moved(self, objects: Dict[int, 'object'],
               removed: Sequence[int]) -> List[Tuple[int, int]]:
        """For each removed object, the nearest other object of its label first seen after it was
        last detected (not itself removed, not paired before), if any."""
        gone = set(removed)
        out = []
        for oid in removed:
            old = objects[oid]
            best, best_d = None, math.inf
            for nid, o in objects.items():
                if nid in gone or nid in self._paired or o.label != old.label \
                        or o.first_seen <= old.last_seen:
                    continue
                d = float(np.linalg.norm(o.centroid - old.centroid))
                if d < best_d:
                    best, best_d = nid, d
            if best is not None:
                out.append((oid, best))
                self._paired.add(best)
        return out

    def forget(self, ids: Iterable[int]) -> None:
        """Drop the cached samples of ``ids`` (objects removed from the map)."""
        for oid in ids:
            self._samples.pop(oid, None)
            self._confirmed.discard(oid)
