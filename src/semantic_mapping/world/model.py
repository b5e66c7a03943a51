"""The object map: re-identification, merging, confirmation and clean-up (thesis 5.4; ROS-free).

:class:`WorldModel` keeps :class:`MappedObject` entries under one lock with a scipy KD-tree
over their centroids. :meth:`WorldModel.update` takes all observations of one frame
(``types.ObjectRecord``, world frame, already cleaned by the mapping node) and, for each:

- static class: re-identifies it per Algorithm 3 among the objects that existed *before* the
  frame (candidates with a centroid within ``search_radius``; same label needs
  Dice > ``dice_threshold``, a different label Dice > 2 x ``dice_threshold``; the candidate with
  the highest Dice wins), then merges it into the match (concatenate, voxelize and clean with
  :func:`semantic_mapping.cloud.clean_cloud`, new minimal oriented box, majority label with ties
  broken by the highest confidence) or inserts a new object (Algorithm 2). Observations of one
  frame are never matched to each other's new objects; several observations matching one object
  are merged into it together.
- dynamic class (``dynamic_labels``): replaces the points of the object of that label with the
  same track ID, else the nearest one within ``search_radius``, else inserts a new one.

Arrays stored in the map are never modified in place (they are read-only); readers get
:class:`~semantic_mapping.types.ObjectRecord` snapshots that share them.

Times are the observations' stamps in seconds. Clean-up compares against the latest stamp seen
(the data clock) unless given ``now``, so a replayed bag behaves as it did live.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from semantic_mapping import occupancy
from semantic_mapping.cloud import as_points, clean_cloud, oriented_box, voxel_downsample
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world.config import WorldConfig

#: Detection stamps kept per object (enough for any confirmation rule with N <= this).
STAMP_HISTORY = 64


@dataclasses.dataclass
class LabelVote:
    """Observations that voted for one label: how many, their best and summed confidence."""

    count: int = 0
    max_score: float = 0.0
    total_score: float = 0.0
    class_id: int = -1

    def add(self, score: float, class_id: int) -> None:
        self.count += 1
        self.max_score = max(self.max_score, float(score))
        self.total_score += float(score)
        if class_id >= 0:
            self.class_id = int(class_id)


def majority_label(votes: Dict[str, LabelVote]) -> str:
    """The label with the most votes; ties go to the highest single confidence, then the name."""
    if not votes:
        return ''
    return min(votes.items(), key=lambda kv: (-kv[1].count, -kv[1].max_score, kv[0]))[0]


def _utf8(label) -> bool:
    """True for a str that encodes to UTF-8 (messages, JSON and markers need that)."""
    if not isinstance(label, str):
        return False
    try:
        label.encode('utf-8')
    except UnicodeEncodeError:
        return False
    return True


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _valid_box(box: Optional[OrientedBox]) -> bool:
    if box is None:
        return False
    try:
        c, R, e = (np.asarray(box.center, float), np.asarray(box.R, float),
                   np.asarray(box.extent, float))
    except (TypeError, ValueError):
        return False
    return (c.shape == (3,) and R.shape == (3, 3) and e.shape == (3,) and np.isfinite(c).all()
            and np.isfinite(R).all() and np.isfinite(e).all() and bool((e > 0).all())
            and abs(np.linalg.det(R) - 1.0) < 1e-3)


def _encloses(box: OrientedBox, points: np.ndarray, tol: float = 1e-6) -> bool:
    """True when every point of (N, 3) ``points`` lies inside ``box`` (so the minimal box of
    the old points plus these is ``box`` itself)."""
    if not _valid_box(box):
        return False
    local = (np.asarray(points, dtype=np.float64) - box.center) @ np.asarray(box.R)
    return bool((np.abs(local) <= np.asarray(box.extent) / 2.0 + tol).all())


def _prefix_from(subseq: np.ndarray, head: np.ndarray) -> int:
    """How many leading rows of ``subseq`` (an order-preserving subset of
    ``concat(head, tail)``) come from ``head`` (binary search on row membership)."""
    def in_head(j: int) -> bool:
        return bool(np.all(head == subseq[j], axis=1).any())
    lo, hi = 0, subseq.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if in_head(mid):
            lo = mid + 1
        else:
            hi = mid
    return lo


@dataclasses.dataclass
class MappedObject:
    """One object of the map.

    Attributes:
        id: map ID, unique for the map's life (also across save/load).
        points: (N, 3) float32, metres, world frame, cleaned; read-only.
        centroid: (3,) float64, mean of ``points``, metres.
        box: minimal oriented bounding box of ``points`` (a PCA box for degenerate clouds).
        votes: label -> :class:`LabelVote` of every observation merged in.
        label: majority label of ``votes``; ``class_id`` its class index (-1 unknown).
        score: mean confidence of the observations that voted for ``label``, 0..1.
        track_ids: tracker IDs that observed it (sorted, unique); ``track_id`` the latest.
        first_seen, last_seen: stamps of the first and latest observation, seconds.
        n_detections: frames that observed it.
        stamps: the latest observation stamps (at most :data:`STAMP_HISTORY`), seconds.
        confirmed: seen in >= ``confirm_detections`` frames within ``confirm_window``.
        dynamic: its class is dynamic (replaced, not accumulated).
        frame_id: world frame.
        keys: occupancy-grid keys of ``points`` for the Dice (derived, not saved).
        hull: convex-hull vertices of ``points`` when known (derived, not saved), so a merge
            recomputes the box from the hull and the added points only.
        support_keys, support: occupancy cells (``dice_cell``) the observations covered and in
            how many frames each (derived, not saved; a loaded object starts with every cell
            seen ``n_detections`` times). See :meth:`WorldModel.reported_points`.
        reported: the cloud the map reports (cached; None = to be computed).
    """

    id: int
    points: np.ndarray
    centroid: np.ndarray
    box: OrientedBox
    votes: Dict[str, LabelVote]
    label: str = ''
    class_id: int = -1
    score: float = 0.0
    track_ids: List[int] = dataclasses.field(default_factory=list)
    track_id: int = -1
    first_seen: float = 0.0
    last_seen: float = 0.0
    n_detections: int = 0
    stamps: List[float] = dataclasses.field(default_factory=list)
    confirmed: bool = False
    dynamic: bool = False
    frame_id: str = 'map'
    keys: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)  # type: ignore
    hull: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)
    support_keys: Optional[np.ndarray] = dataclasses.field(default=None, repr=False,
                                                           compare=False)
    support: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)
    reported: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)

    def add_support(self, keys: np.ndarray, count: int = 1) -> None:
        """Count the sorted unique cell ``keys`` as seen ``count`` more times."""
        keys = np.asarray(keys, dtype=np.int64)
        if self.support_keys is None or self.support_keys.size == 0:
            self.support_keys, self.support = keys.copy(), np.full(keys.size, count, np.int64)
        else:
            u = np.union1d(self.support_keys, keys)
            c = np.zeros(u.size, np.int64)
            c[np.searchsorted(u, self.support_keys)] += self.support
            c[np.searchsorted(u, keys)] += count
            self.support_keys, self.support = u, c
        self.reported = None

    def refresh_label(self) -> None:
        """Recompute ``label``, ``class_id`` and ``score`` from ``votes``."""
        self.label = majority_label(self.votes)
        if self.label:
            v = self.votes[self.label]
            self.class_id = v.class_id
            self.score = v.total_score / v.count if v.count else 0.0

    def set_points(self, points: np.ndarray, box: Optional[OrientedBox], cell: float) -> None:
        """Replace the cloud (float32 (N, 3)); recompute centroid, keys and (if not given) box."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        self.points = _readonly(pts)
        self.centroid = pts.astype(np.float64).mean(axis=0) if pts.shape[0] else np.zeros(3)
        self.keys = _readonly(occupancy.voxel_keys(pts, cell))
        self.box = box if _valid_box(box) else oriented_box(pts)
        self.hull = None
        self.reported = None

    def append_points(self, added: np.ndarray, cell: float) -> None:
        """Add (M, 3) points to the cloud; update centroid, keys and box incrementally.

        The box stays when it encloses the added points (it is then still the minimal one);
        otherwise it is recomputed from the convex hull of the old hull and the added points,
        which has the same minimal box as the whole cloud.
        """
        added = np.ascontiguousarray(added, dtype=np.float32).reshape(-1, 3)
        if added.shape[0] == 0:
            return
        n = self.points.shape[0]
        merged = np.concatenate([self.points, added])
        box, hull = self.box, self.hull
        if not _encloses(self.box, added):
            base = self.hull if self.hull is not None else self.points
            cand = np.concatenate([base, added]).astype(np.float64)
            try:
                hull = cand[ConvexHull(cand).vertices].astype(np.float32)
                box = oriented_box(hull)
            except (RuntimeError, ValueError):   # qhull: degenerate (e.g. coplanar) cloud
                hull, box = None, oriented_box(merged)
        self.centroid = (self.centroid * n + added.astype(np.float64).sum(axis=0)) / merged.shape[0]
        self.points = _readonly(merged)
        self.keys = _readonly(np.union1d(self.keys, occupancy.voxel_keys(added, cell)))
        self.box, self.hull = box, hull
        self.reported = None

    def nbytes(self) -> int:
        """Bytes held by the arrays of this object (points and keys)."""
        return int(self.points.nbytes + (self.keys.nbytes if self.keys is not None else 0))

    def to_record(self) -> ObjectRecord:
        """A snapshot as a ``types.ObjectRecord`` (shares the read-only points)."""
        return ObjectRecord(
            label=self.label, class_id=self.class_id, score=float(self.score), points=self.points,
            centroid=self.centroid.copy(),
            box=OrientedBox(self.box.center.copy(), self.box.R.copy(), self.box.extent.copy()),
            frame_id=self.frame_id, stamp=self.last_seen, track_id=self.track_id, id=self.id,
            first_seen=self.first_seen, last_seen=self.last_seen, n_detections=self.n_detections,
            confirmed=self.confirmed, dynamic=self.dynamic)

    def copy(self) -> 'MappedObject':
        """A copy whose mutable fields are independent (arrays are read-only and shared)."""
        return dataclasses.replace(
            self, centroid=self.centroid.copy(),
            box=OrientedBox(self.box.center.copy(), self.box.R.copy(), self.box.extent.copy()),
            votes={k: dataclasses.replace(v) for k, v in self.votes.items()},
            track_ids=list(self.track_ids), stamps=list(self.stamps),
            support_keys=None if self.support_keys is None else self.support_keys.copy(),
            support=None if self.support is None else self.support.copy())


@dataclasses.dataclass
class UpdateResult:
    """What one :meth:`WorldModel.update` did.

    Attributes:
        assigned: per observation, the ID it went to (None if rejected).
        inserted, merged, replaced: IDs of new objects, of static objects that merged
            observations, of dynamic objects replaced by their latest observation.
        rejected: per rejected observation, why.
        fused: IDs of objects merged into another one because a view matched both
            (``fuse_fragments``); ``assigned`` names the object they went to.
    """

    assigned: List[Optional[int]] = dataclasses.field(default_factory=list)
    inserted: List[int] = dataclasses.field(default_factory=list)
    merged: List[int] = dataclasses.field(default_factory=list)
    replaced: List[int] = dataclasses.field(default_factory=list)
    rejected: List[str] = dataclasses.field(default_factory=list)
    fused: List[int] = dataclasses.field(default_factory=list)


class _Obs:
    """An observation prepared outside the lock: finite points, centroid, the cell key of
    every point (``point_keys``, -1 outside the packable range) and the sorted unique ``keys``
    (what :func:`occupancy.voxel_keys` gives)."""

    __slots__ = ('rec', 'points', 'centroid', 'point_keys', 'keys', 'stamp', 'dynamic')

    def __init__(self, rec: ObjectRecord, points: np.ndarray, cell: float, stamp: float,
                 dynamic: bool):
        self.rec = rec
        self.points = points
        self.centroid = points.astype(np.float64).mean(axis=0)
        self.point_keys = occupancy.point_keys(points, cell)
        self.keys = np.unique(self.point_keys[self.point_keys >= 0])
        self.stamp = stamp
        self.dynamic = dynamic


class WorldModel:
    """The object map, thread-safe under one lock (every public method takes it)."""

    def __init__(self, cfg: Optional[WorldConfig] = None):
        self.cfg = cfg or WorldConfig()
        self._lock = threading.RLock()
        self._objects: Dict[int, MappedObject] = collections.OrderedDict()
        self._next_id = 1
        self._clock = 0.0
        self._dynamic = set(self.cfg.dynamic_labels)
        # centroid rows in map order, their IDs, and a KD-tree over the first _tree_n rows as
        # they were when it was built (see _refresh_tree)
        self._tree: Optional[cKDTree] = None
        self._tree_ids = np.zeros(0, dtype=np.int64)
        self._tree_rows: Dict[int, int] = {}
        self._cent = np.zeros((0, 3))
        self._tree_n, self._tree_shift = 0, 0.0

    # ------------------------------------------------------------------------------ basics
    def __len__(self) -> int:
        with self._lock:
            return len(self._objects)

    @property
    def clock(self) -> float:
        """Latest observation stamp seen, seconds (0 before the first)."""
        with self._lock:
            return self._clock

    @property
    def next_id(self) -> int:
        with self._lock:
            return self._next_id

    def ids(self) -> List[int]:
        with self._lock:
            return list(self._objects)

    def is_dynamic(self, label: str) -> bool:
        return label in self._dynamic

    def _rebuild_tree(self) -> None:
        """KD-tree over every centroid, in map order (``_tree_ids[i]`` is row i)."""
        n = len(self._objects)
        self._tree_ids = np.fromiter(self._objects.keys(), dtype=np.int64, count=n)
        self._tree_rows = {oid: i for i, oid in enumerate(self._objects)}
        self._cent = np.fromiter((x for o in self._objects.values() for x in o.centroid),
                                 dtype=np.float64, count=3 * n).reshape(n, 3)
        self._tree = cKDTree(self._cent.copy()) if n else None
        self._tree_n, self._tree_shift = n, 0.0

    def _refresh_tree(self, changed: Iterable[int], inserted: Sequence[int]) -> None:
        """Objects ``changed`` moved and ``inserted`` (appended to the map, in that order)
        arrived, nothing removed. The rows (``_cent``, ``_tree_ids``) follow at once; the
        KD-tree keeps the centroids it was built on and is rebuilt only when many rows are
        new or one moved far: :meth:`_near` widens its query by the largest move
        (``_tree_shift``), checks the rows added since the build directly and filters on the
        current centroids, so it finds exactly what a tree of the current centroids would."""
        if len(self._tree_rows) + len(inserted) != len(self._objects):
            self._rebuild_tree()
            return
        if inserted:
            base = len(self._tree_rows)
            for k, oid in enumerate(inserted):
                self._tree_rows[oid] = base + k
            self._tree_ids = np.concatenate([self._tree_ids, np.asarray(inserted, np.int64)])
            self._cent = np.concatenate(
                [self._cent, np.stack([self._objects[i].centroid for i in inserted])])
        rows = [self._tree_rows[oid] for oid in changed]
        if rows:
            rows_a = np.asarray(rows, dtype=np.int64)
            self._cent[rows_a] = np.stack([self._objects[oid].centroid for oid in changed])
            old = rows_a[rows_a < self._tree_n]
            if old.size:
                moved = np.linalg.norm(self._cent[old] - self._tree.data[old], axis=1)
                self._tree_shift = max(self._tree_shift, float(moved.max()))
        if self._tree is None or len(self._tree_ids) - self._tree_n > 64 \
                or self._tree_shift > 0.25 * self.cfg.search_radius:
            self._tree = cKDTree(self._cent.copy()) if len(self._tree_ids) else None
            self._tree_n, self._tree_shift = len(self._tree_ids), 0.0

    def _near(self, centroid: np.ndarray, radius: float) -> Tuple[np.ndarray, np.ndarray]:
        """IDs and distances of objects with a centroid within ``radius`` (map order)."""
        if self._tree is None and not len(self._tree_ids):
            return np.zeros(0, np.int64), np.zeros(0)
        idx = np.zeros(0, np.int64)
        if self._tree is not None:
            idx = np.asarray(self._tree.query_ball_point(centroid, radius + self._tree_shift),
                             dtype=np.int64)
        if len(self._tree_ids) > self._tree_n:
            idx = np.concatenate([idx, np.arange(self._tree_n, len(self._tree_ids))])
        idx.sort()    # map order, whatever the tree's traversal order
        if idx.size == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        d = np.linalg.norm(self._cent[idx] - centroid, axis=1)
        keep = d <= radius
        return self._tree_ids[idx[keep]], d[keep]

    # ------------------------------------------------------------------------------ update
    def _prepare(self, observations: Sequence[ObjectRecord], stamp: Optional[float],
                 result: UpdateResult) -> List[Optional[_Obs]]:
        cfg = self.cfg
        out: List[Optional[_Obs]] = []
        for rec in observations:
            try:
                t = float(stamp) if stamp is not None else float(rec.stamp)
            except (TypeError, ValueError):
                t = math.nan
            raw = np.asarray(rec.points)
            if raw.ndim == 2 and raw.shape[0] > cfg.max_observation_points:
                result.rejected.append(
                    '%r: %d points, more than max_observation_points=%d (the mapping node sends '
                    'voxelized objects; check its cleaning.voxel_size)'
                    % (rec.label, raw.shape[0], cfg.max_observation_points))
                out.append(None)
                continue
            try:
                score = float(rec.score)
            except (TypeError, ValueError):
                score = math.nan
            if not math.isfinite(score):
                result.rejected.append('%r: score %r is not a finite number (0..1)'
                                       % (rec.label, rec.score))
                out.append(None)
                continue
            try:
                pts = as_points(raw)
            except (TypeError, ValueError) as exc:
                result.rejected.append('%r: %s' % (rec.label, exc))
                out.append(None)
                continue
            if not math.isfinite(t):
                result.rejected.append('%r: stamp is not finite' % rec.label)
                out.append(None)
            elif not rec.label:
                result.rejected.append('observation without a label')
                out.append(None)
            elif not _utf8(rec.label):
                result.rejected.append('%r: the label is not a UTF-8 encodable string'
                                       % (rec.label,))
                out.append(None)
            elif pts.shape[0] < cfg.cleaning.min_points:
                result.rejected.append('%r: %d points, fewer than cleaning.min_points=%d'
                                       % (rec.label, pts.shape[0], cfg.cleaning.min_points))
                out.append(None)
            else:
                out.append(_Obs(rec, pts, cfg.dice_cell, t, rec.label in self._dynamic))
        return out

    def _overlap(self, ob: _Obs, obj: MappedObject, near: Optional[np.ndarray]) -> float:
        """The Dice of Algorithm 3 between an observation and an object.

        ``dice_mode: global``: the plain Dice of the two occupancy grids (thesis). ``local``:
        the Dice between the observation and the part of the object within
        ``dice_neighbourhood`` cells of it (``near``: the observation's cells dilated by that),
        an observation cell counting as shared when an object cell lies within
        ``dice_tolerance`` cells (at most 1.0). A partial view of a large, reconstructed object
        then scores by how well it fits where it was seen, not by how much of the object it
        covers; separate objects still share no cells.
        """
        if near is None:
            return occupancy.dice_keys(ob.keys, obj.keys)
        part = obj.keys[occupancy.contains(near, obj.keys)]
        if part.size == 0:
            return 0.0
        tol = self.cfg.dice_tolerance
        grown = occupancy.dilate_keys(part, tol) if tol > 0 else part
        shared = int(np.count_nonzero(occupancy.contains(grown, ob.keys)))
        return min(1.0, 2.0 * shared / (ob.keys.size + part.size))

    def _reidentify(self, ob: _Obs) -> Tuple[Optional[int], List[int]]:
        """Algorithm 3 with the best candidate.

        Returns:
            (the static object the observation belongs to, or None; the other static objects
            of the observation's label that it matches too: fragments of one object that this
            view connects, fused when ``fuse_fragments`` is on).

        With ``track_gap`` > 0, the object whose latest track ID is the observation's (same
        label, centroid within ``search_radius``, seen at most ``track_gap`` seconds before)
        is the match: the tracker followed it in the image, also where the new view shares no
        cells with the old ones (the other side of a chair). Otherwise the static object with
        the highest Dice (:meth:`_overlap`) above the label-dependent threshold.
        """
        cfg = self.cfg
        thr = cfg.dice_threshold
        ids, dist = self._near(ob.centroid, cfg.search_radius)
        if ids.size == 0:
            return None, []
        near = occupancy.dilate_keys(ob.keys, cfg.dice_neighbourhood) \
            if cfg.dice_mode == 'local' else None
        best, best_key = None, None
        tracked, tracked_d = None, math.inf
        same: List[int] = []
        tid = int(ob.rec.track_id)
        for oid, d in zip(ids.tolist(), dist.tolist()):
            obj = self._objects[oid]
            if obj.dynamic:
                continue
            if cfg.track_gap > 0 and tid >= 0 and obj.track_id == tid \
                    and obj.label == ob.rec.label and ob.stamp - obj.last_seen <= cfg.track_gap \
                    and d < tracked_d:
                tracked, tracked_d = oid, d
            dice = self._overlap(ob, obj, near)
            need = thr if obj.label == ob.rec.label else 2.0 * thr
            if dice > need:
                if obj.label == ob.rec.label:
                    same.append(oid)
                key = (dice, -d)
                if best_key is None or key > best_key:
                    best, best_key = oid, key
        if tracked is not None:
            best = tracked
        if best is None or not cfg.fuse_fragments or self._objects[best].label != ob.rec.label:
            return best, []
        return best, [oid for oid in same if oid != best]

    def _fuse(self, keep: MappedObject, gone: MappedObject) -> None:
        """Merge the object ``gone`` into ``keep`` (points, votes, tracks, stamps)."""
        if self.cfg.merge_mode == 'full' or self.cfg.cleaning.voxel_size <= 0.0:
            merged = self._merged_points(keep, [gone.points])
            if merged is not None:
                keep.set_points(merged, None, self.cfg.dice_cell)
        else:
            added = self._added_points(keep, [gone.points])
            if added is not None:
                keep.append_points(added, self.cfg.dice_cell)
        for label, v in gone.votes.items():
            w = keep.votes.setdefault(label, LabelVote())
            w.count += v.count
            w.total_score += v.total_score
            w.max_score = max(w.max_score, v.max_score)
            if v.class_id >= 0:
                w.class_id = v.class_id
        if gone.support_keys is not None:
            keep.add_support(gone.support_keys, 0)
            keep.support[np.searchsorted(keep.support_keys, gone.support_keys)] += gone.support
        keep.track_ids = sorted(set(keep.track_ids) | set(gone.track_ids))
        union = sorted(set(keep.stamps) | set(gone.stamps))
        complete = keep.n_detections <= len(keep.stamps) and gone.n_detections <= len(gone.stamps)
        keep.n_detections = len(union) if complete else keep.n_detections + gone.n_detections
        keep.stamps = union[-STAMP_HISTORY:]
        keep.first_seen = min(keep.first_seen, gone.first_seen)
        keep.last_seen = max(keep.last_seen, gone.last_seen)
        keep.confirmed = keep.confirmed or gone.confirmed
        keep.refresh_label()

    def _match_dynamic(self, ob: _Obs, taken: set) -> Optional[int]:
        ids, dist = self._near(ob.centroid, self.cfg.search_radius)
        same = [(d, oid) for oid, d in zip(ids.tolist(), dist.tolist())
                if oid not in taken and self._objects[oid].dynamic
                and self._objects[oid].label == ob.rec.label]
        tid = int(ob.rec.track_id)
        if tid >= 0:
            for oid, obj in self._objects.items():
                if obj.dynamic and oid not in taken and obj.track_id == tid \
                        and obj.label == ob.rec.label:
                    return oid
        return min(same)[1] if same else None

    def _observe(self, obj: MappedObject, obs: Sequence[_Obs]) -> None:
        """Votes, tracks, stamps and confirmation of ``obj`` for one frame's observations."""
        for ob in obs:
            obj.votes.setdefault(ob.rec.label, LabelVote()).add(ob.rec.score, ob.rec.class_id)
            if ob.rec.track_id >= 0:
                obj.track_id = int(ob.rec.track_id)
                if obj.track_id not in obj.track_ids:
                    obj.track_ids = sorted(obj.track_ids + [obj.track_id])
        t = max(ob.stamp for ob in obs)
        if not obj.stamps or t != obj.stamps[-1]:
            obj.n_detections += 1
            obj.stamps = (obj.stamps + [t])[-STAMP_HISTORY:]
            obj.add_support(obs[0].keys if len(obs) == 1
                            else np.unique(np.concatenate([ob.keys for ob in obs])))
        obj.last_seen = max(obj.last_seen, t)
        obj.first_seen = min(obj.first_seen, t)
        n = self.cfg.confirm_detections
        if not obj.confirmed and len(obj.stamps) >= n \
                and obj.stamps[-1] - obj.stamps[-n] <= self.cfg.confirm_window:
            obj.confirmed = True
        obj.refresh_label()

    def _merged_points(self, obj: MappedObject, views: List[np.ndarray]) -> Optional[np.ndarray]:
        """``merge_mode: full`` (thesis 5.4.1): the stored cloud and the views concatenated,
        voxelized and cleaned; None when fewer than ``min_points`` are left."""
        c = self.cfg.cleaning
        merged, _ = clean_cloud(np.concatenate([obj.points] + views), c)
        return merged if merged.shape[0] >= c.min_points else None

    def _added_points(self, obj: MappedObject, views: List[np.ndarray],
                      view_keys: Optional[List[np.ndarray]] = None) -> Optional[np.ndarray]:
        """``merge_mode: incremental``: the points the views add to ``obj``, or None.

        The stored cloud is clean already, so only the new points farther than one voxel from
        it (looked for outside the occupancy cells it occupies) are voxelized and cleaned,
        together with the stored points around them (within ``max(ror_radius, 3 voxels)``) as
        context. The cost depends on what a view adds, not on the object's size.
        ``view_keys``: the ``dice_cell`` key of every point of each view, if known.
        """
        c = self.cfg.cleaning
        v, cell = c.voxel_size, self.cfg.dice_cell
        margin = max(c.ror_radius, 3.0 * v)
        new = np.concatenate(views)
        keys = occupancy.point_keys(new, cell) if view_keys is None \
            else np.concatenate(view_keys)
        # candidates: new points in occupancy cells the object does not occupy yet
        cand = new[~occupancy.contains(obj.keys, keys)]
        if cand.shape[0] == 0:
            return None
        # the stored points around them (cells of ``margin`` metres, one ring)
        around = occupancy.dilate_keys(occupancy.voxel_keys(cand, margin), 1)
        local = obj.points[occupancy.contains(around, occupancy.point_keys(obj.points, margin))]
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
        m = _prefix_from(cleaned, fresh)
        return cleaned[:m] if m > 0 else None

    def _new_object(self, ob: _Obs) -> MappedObject:
        obj = MappedObject(id=self._next_id, points=ob.points, centroid=ob.centroid,
                           box=OrientedBox.empty(), votes={}, first_seen=ob.stamp,
                           last_seen=ob.stamp, dynamic=ob.dynamic, frame_id=self.cfg.frame_id)
        self._next_id += 1
        # what set_points(ob.points, ob.rec.box) computes, from the prepared observation:
        # ob.points is C-contiguous float32, ob.centroid its float64 mean, ob.keys its cells
        obj.points, obj.keys = _readonly(ob.points), _readonly(ob.keys)
        obj.box = ob.rec.box if _valid_box(ob.rec.box) else oriented_box(ob.points)
        self._observe(obj, [ob])
        return obj

    def update(self, observations: Sequence[ObjectRecord],
               stamp: Optional[float] = None) -> UpdateResult:
        """Add one frame's observations to the map (Algorithm 2 for each, as one batch).

        Args:
            observations: the frame's objects, points (N, 3) metres in ``cfg.frame_id``.
            stamp: the frame's time, seconds; None uses each observation's ``stamp``.

        Returns:
            :class:`UpdateResult`. Observations with fewer than ``cleaning.min_points`` finite
            points (NaN/inf rows are dropped first) or more than ``max_observation_points``,
            no label, a non-finite score or stamp are rejected (listed with the reason); the
            map is not touched by them.
        """
        result = UpdateResult()
        prepared = self._prepare(observations, stamp, result)
        with self._lock:
            if stamp is not None and math.isfinite(float(stamp)):
                self._clock = max(self._clock, float(stamp))
            # 1. match everything against the map as it was before this frame
            targets: List[Optional[int]] = []
            taken: set = set()
            bridges: List[Tuple[int, List[int]]] = []
            for ob in prepared:
                if ob is None:
                    targets.append(None)
                    continue
                self._clock = max(self._clock, ob.stamp)
                if ob.dynamic:
                    oid = self._match_dynamic(ob, taken)
                    if oid is not None:
                        taken.add(oid)
                else:
                    oid, others = self._reidentify(ob)
                    if others:
                        bridges.append((oid, others))
                targets.append(oid)
            # 2. apply: merges grouped per object, replacements, then inserts
            groups: Dict[int, List[_Obs]] = collections.OrderedDict()
            for ob, oid in zip(prepared, targets):
                if ob is not None and oid is not None:
                    groups.setdefault(oid, []).append(ob)
            for oid, obs in groups.items():
                obj = self._objects[oid]
                if obj.dynamic:
                    ob = obs[-1]
                    obj.set_points(ob.points, ob.rec.box, self.cfg.dice_cell)
                    obj.support_keys = obj.support = None
                    result.replaced.append(oid)
                else:
                    if self.cfg.merge_mode == 'full' or self.cfg.cleaning.voxel_size <= 0.0:
                        merged = self._merged_points(obj, [o.points for o in obs])
                        if merged is not None:
                            obj.set_points(merged, None, self.cfg.dice_cell)
                    else:
                        added = self._added_points(obj, [o.points for o in obs],
                                                   [o.point_keys for o in obs])
                        if added is not None:
                            obj.append_points(added, self.cfg.dice_cell)
                    result.merged.append(oid)
                self._observe(obj, obs)
            # 3. fragments that one view connects become one object (the one seen most)
            alias: Dict[int, int] = {}
            for oid, others in bridges:
                for other in others:
                    a, b = alias.get(oid, oid), alias.get(other, other)
                    if a == b or a not in self._objects or b not in self._objects:
                        continue
                    keep, gone = self._objects[a], self._objects[b]
                    if (gone.n_detections, -gone.id) > (keep.n_detections, -keep.id):
                        keep, gone = gone, keep
                    self._fuse(keep, gone)
                    del self._objects[gone.id]
                    result.fused.append(gone.id)
                    for k, v in list(alias.items()):
                        if v == gone.id:
                            alias[k] = keep.id
                    alias[gone.id] = keep.id
            for i, (ob, oid) in enumerate(zip(prepared, targets)):
                if ob is None:
                    result.assigned.append(None)
                elif oid is not None:
                    result.assigned.append(alias.get(oid, oid))
                else:
                    obj = self._new_object(ob)
                    self._objects[obj.id] = obj
                    result.inserted.append(obj.id)
                    result.assigned.append(obj.id)
            if result.fused:
                self._rebuild_tree()
            elif groups or result.inserted:
                self._refresh_tree(groups, result.inserted)
        return result

    # ------------------------------------------------------------------------------ reading
    def reported_points(self, obj: MappedObject) -> np.ndarray:
        """The cloud the map reports for ``obj`` (services, saved maps): with
        ``support_ratio`` > 0, the points in occupancy cells that were seen in fewer frames than
        ``support_ratio`` x the most-seen cell among their 26 neighbours are left out. Depth
        noise and flying pixels put a few points beside the surface in some frames; over
        hundreds of frames they would thicken it, while the surface's own cells are seen in
        most frames. The stored cloud (re-identification, merging) keeps every point; cells
        not in the count are kept. Cached until the object changes."""
        if obj.reported is not None:
            return obj.reported
        ratio = self.cfg.support_ratio
        pts = obj.points
        if ratio <= 0.0 or obj.support_keys is None or obj.support_keys.size == 0 \
                or pts.shape[0] == 0:
            obj.reported = pts
            return pts
        u, c = obj.support_keys, obj.support
        idx = occupancy.unpack_keys(u)
        best = c.copy()
        r = np.arange(-1, 2)
        for off in np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3):
            k = occupancy.pack_indices(idx + off)
            pos = np.minimum(np.searchsorted(u, k), u.size - 1)
            best = np.maximum(best, np.where(u[pos] == k, c[pos], 0))
        weak = u[c < ratio * best]
        keep = ~occupancy.contains(weak, occupancy.point_keys(pts, self.cfg.dice_cell))
        if keep.all() or np.count_nonzero(keep) < self.cfg.cleaning.min_points:
            obj.reported = pts
        else:
            obj.reported = _readonly(np.ascontiguousarray(pts[keep]))
        return obj.reported

    def _snapshot(self, obj: MappedObject) -> ObjectRecord:
        rec = obj.to_record()
        rec.points = self.reported_points(obj)
        return rec

    def query(self, center: Sequence[float], radius: float, label: str = '',
              confirmed_only: bool = False) -> List[ObjectRecord]:
        """Objects whose centroid lies within ``radius`` of ``center``, nearest first.

        Args:
            center: (3,) metres, world frame, finite.
            radius: metres, > 0 (may be infinite: every object).
            label: only this label; '' = any.

        Raises:
            ValueError: non-finite center, NaN or non-positive radius (the map is unchanged).
        """
        c = np.asarray(center, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError('query center must be 3 finite numbers (metres), got %s'
                             % (c.tolist(),))
        r = float(radius)
        if math.isnan(r) or r <= 0.0:
            raise ValueError('query radius must be a positive number of metres, got %r' % radius)
        with self._lock:
            if not len(self._tree_ids):
                return []
            if math.isinf(r):
                ids = self._tree_ids
                d = np.linalg.norm(self._cent - c, axis=1)
            else:
                ids, d = self._near(c, r)
            order = np.argsort(d, kind='stable')
            out = []
            for k in order.tolist():
                obj = self._objects[int(ids[k])]
                if label and obj.label != label:
                    continue
                if confirmed_only and not obj.confirmed:
                    continue
                out.append(self._snapshot(obj))
            return out

    def get_all(self, confirmed_only: bool = False) -> List[ObjectRecord]:
        """Every object (ordered by ID) as a snapshot."""
        with self._lock:
            return [self._snapshot(o) for _, o in sorted(self._objects.items())
                    if o.confirmed or not confirmed_only]

    def get(self, oid: int) -> Optional[ObjectRecord]:
        with self._lock:
            o = self._objects.get(int(oid))
            return self._snapshot(o) if o is not None else None

    def objects(self) -> List[MappedObject]:
        """Independent copies of every object, ordered by ID (for saving or inspection), with
        the reported cloud (:meth:`reported_points`)."""
        with self._lock:
            out = []
            for _, o in sorted(self._objects.items()):
                c = o.copy()
                pts = self.reported_points(o)
                if pts is not o.points:
                    c.set_points(pts, c.box, self.cfg.dice_cell)
                out.append(c)
            return out

    def memory_bytes(self) -> int:
        """Bytes held by the stored arrays (points and occupancy keys)."""
        with self._lock:
            return sum(o.nbytes() for o in self._objects.values())

    # ------------------------------------------------------------------------------ changes
    def remove(self, ids: Iterable[int]) -> Tuple[List[int], List[int]]:
        """Remove objects by ID (duplicates ignored). Returns (removed, not_found)."""
        removed, not_found = [], []
        with self._lock:
            for oid in dict.fromkeys(int(i) for i in ids):
                if self._objects.pop(oid, None) is not None:
                    removed.append(oid)
                else:
                    not_found.append(oid)
            if removed:
                self._rebuild_tree()
        return removed, not_found

    def clean_up(self, now: Optional[float] = None) -> List[int]:
        """Remove unconfirmed objects first seen more than ``confirm_window`` ago and dynamic
        objects not seen for ``dynamic_timeout``; returns their IDs (sorted).

        Args:
            now: seconds; None = the latest observation stamp (data clock).
        """
        cfg = self.cfg
        with self._lock:
            t = self._clock if now is None else float(now)
            stale = [oid for oid, o in self._objects.items()
                     if (not o.confirmed and t - o.first_seen > cfg.confirm_window)
                     or (o.dynamic and t - o.last_seen > cfg.dynamic_timeout)]
            for oid in stale:
                del self._objects[oid]
            if stale:
                self._rebuild_tree()
            return sorted(stale)

    def clear(self) -> None:
        with self._lock:
            self._objects.clear()
            self._rebuild_tree()

    def load(self, objects: Sequence[MappedObject], replace: bool = True,
             next_id: int = 0) -> List[int]:
        """Put loaded objects into the map (all or nothing).

        Args:
            objects: e.g. from :func:`semantic_mapping.world.persistence.load_map`.
            replace: True: they replace the map and keep their IDs; False: they are added, and
                any whose ID is already taken gets a new one.
            next_id: the saved map's next free ID (IDs never repeat after a load).

        Returns:
            The IDs the objects have in the map, in input order.
        """
        prepared = []
        for o in objects:
            o = o.copy()
            o.dynamic = o.label in self._dynamic if o.label else o.dynamic
            o.frame_id = self.cfg.frame_id
            o.set_points(o.points, o.box, self.cfg.dice_cell)
            o.support_keys = o.support = None
            o.add_support(o.keys, max(int(o.n_detections), 1))
            prepared.append(o)
        with self._lock:
            if replace:
                self._objects.clear()
                self._next_id = max(self._next_id, 1)
            ids = []
            used = set(self._objects)
            top = max([self._next_id - 1, int(next_id) - 1] + [o.id for o in prepared] + list(used))
            for o in prepared:
                if o.id <= 0 or o.id in used:
                    top += 1
                    o.id = top
                used.add(o.id)
                ids.append(o.id)
            for o in prepared:
                self._objects[o.id] = o
            self._objects = collections.OrderedDict(sorted(self._objects.items()))
            self._next_id = top + 1
            self._rebuild_tree()
            return ids
