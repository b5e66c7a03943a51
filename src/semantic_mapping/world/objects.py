"""The objects of the world map and what happens to one object (thesis 5.4.1; ROS-free).

:class:`MappedObject` is one entry of the map: its cloud and box, label votes, tracks, stamps
and confirmation. Its methods are the per-object steps of the world model's update:
:meth:`~MappedObject.from_observation` (a new object), :meth:`~MappedObject.merge_views` (a
static object takes in views, by the strategy :func:`semantic_mapping.world.merge.strategy`
picks), :meth:`~MappedObject.replace_points` (a dynamic object takes its latest view),
:meth:`~MappedObject.observe` (votes, tracks, stamps, support and confirmation of one frame) and
:meth:`~MappedObject.absorb` (a fragment fused into it).

Arrays stored in an object are never modified in place (they are read-only); a change replaces
them, so snapshots may share them.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional, Sequence, Union

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.cloud import oriented_box
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import merge, support
from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.observation import Observation

#: Detection stamps kept per object (enough for any confirmation rule with N <= this).
STAMP_HISTORY = 64


@dataclasses.dataclass
class LabelVote:
    """Observations that voted for one label.

    Attributes:
        count: how many observations carried the label.
        max_score, total_score: their best and summed confidence (each 0..1).
        class_id: the model class index of the label (-1 unknown).
    """

    count: int = 0
    max_score: float = 0.0
    total_score: float = 0.0
    class_id: int = -1

    def add(self, score: float, class_id: int) -> None:
        """Count one more observation with confidence ``score`` (0..1) of class ``class_id``
        (a negative one keeps the known class)."""
        self.count += 1
        self.max_score = max(self.max_score, float(score))
        self.total_score += float(score)
        if class_id >= 0:
            self.class_id = int(class_id)

    def absorb(self, other: 'LabelVote') -> None:
        """Add the votes ``other`` counted (fusing two objects)."""
        self.count += other.count
        self.total_score += other.total_score
        self.max_score = max(self.max_score, other.max_score)
        if other.class_id >= 0:
            self.class_id = other.class_id


def majority_label(votes: Dict[str, LabelVote]) -> str:
    """The label with the most votes; ties go to the highest single confidence, then the name
    ('' for no votes)."""
    if not votes:
        return ''
    return min(votes.items(), key=lambda kv: (-kv[1].count, -kv[1].max_score, kv[0]))[0]


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` itself, made read-only (arrays stored in the map are shared by snapshots)."""
    a.flags.writeable = False
    return a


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
            seen ``n_detections`` times). See :mod:`semantic_mapping.world.support`.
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

    # ------------------------------------------------------------------------------ creation
    @classmethod
    def from_observation(cls, oid: int, ob: Observation, cfg: WorldConfig) -> 'MappedObject':
        """A new object of ID ``oid`` made of one observation (Algorithm 2, line 2), its frame
        observed (:meth:`observe`).

        It takes the observation's cloud, centroid and cells as they are (what
        :meth:`set_points` would compute from them), and its box when valid (the mapping
        node's minimal box of the same points), else the minimal box of the points.
        """
        obj = cls(id=oid, points=readonly(ob.points), centroid=ob.centroid,
                  box=ob.record.box if merge.valid_box(ob.record.box) else oriented_box(ob.points),
                  votes={}, first_seen=ob.stamp, last_seen=ob.stamp, dynamic=ob.dynamic,
                  frame_id=cfg.frame_id, keys=readonly(ob.keys))
        obj.observe([ob], cfg)
        return obj

    # ------------------------------------------------------------------------------ cloud
    def set_points(self, points: np.ndarray, box: Optional[OrientedBox], cell: float) -> None:
        """Replace the cloud ((N, 3), stored as float32); recompute centroid and ``cell`` keys,
        and the box unless a valid ``box`` is given."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        self.points = readonly(pts)
        self.centroid = pts.astype(np.float64).mean(axis=0) if pts.shape[0] else np.zeros(3)
        self.keys = readonly(occupancy.voxel_keys(pts, cell))
        self.box = box if merge.valid_box(box) else oriented_box(pts)
        self.hull = None
        self.reported = None

    def append_points(self, added: np.ndarray, cell: float) -> None:
        """Add (M, 3) points to the cloud; update centroid, ``cell`` keys and box
        incrementally (:func:`semantic_mapping.world.merge.grown_box`)."""
        added = np.ascontiguousarray(added, dtype=np.float32).reshape(-1, 3)
        if added.shape[0] == 0:
            return
        n = self.points.shape[0]
        box, hull = merge.grown_box(self.box, self.hull, self.points, added)
        merged = np.concatenate([self.points, added])
        self.centroid = (self.centroid * n + added.astype(np.float64).sum(axis=0)) / merged.shape[0]
        self.points = readonly(merged)
        self.keys = readonly(np.union1d(self.keys, occupancy.voxel_keys(added, cell)))
        self.box, self.hull = box, hull
        self.reported = None

    def merge_views(self, views: Sequence[np.ndarray], cfg: WorldConfig,
                    view_keys: Optional[Sequence[np.ndarray]] = None) -> None:
        """Merge (M_i, 3) float32 ``views`` into the cloud (Algorithm 2, line 5), by the
        strategy :func:`semantic_mapping.world.merge.strategy` picks for ``cfg``: the one place
        the merge mode is chosen. The cloud stays as it is when the merge leaves too few points
        (``full``) or the views add nothing (``incremental``).

        Args:
            view_keys: the ``dice_cell`` key of every point of each view, if known
                (:attr:`Observation.point_keys`).
        """
        if merge.strategy(cfg) == merge.FULL:
            merged = merge.full_merge(self.points, views, cfg.cleaning)
            if merged is not None:
                self.set_points(merged, None, cfg.dice_cell)
        else:
            added = merge.added_points(self.points, self.keys, views, cfg.cleaning,
                                       cfg.dice_cell, view_keys)
            if added is not None:
                self.append_points(added, cfg.dice_cell)

    def replace_points(self, ob: Observation, cell: float) -> None:
        """A dynamic object's update: its cloud becomes the observation's (with its box when
        valid), and the cell support starts again."""
        self.set_points(ob.points, ob.record.box, cell)
        self.support_keys = self.support = None

    # ------------------------------------------------------------------------------ evidence
    def add_support(self, keys: np.ndarray, count: Union[int, np.ndarray] = 1) -> None:
        """Count the sorted unique cell ``keys`` as seen ``count`` more times (an int, or one
        int64 per key)."""
        self.support_keys, self.support = support.add_counts(self.support_keys, self.support,
                                                             keys, count)
        self.reported = None

    def refresh_label(self) -> None:
        """Recompute ``label``, ``class_id`` and ``score`` from ``votes``."""
        self.label = majority_label(self.votes)
        if self.label:
            v = self.votes[self.label]
            self.class_id = v.class_id
            self.score = v.total_score / v.count if v.count else 0.0

    def observe(self, obs: Sequence[Observation], cfg: WorldConfig) -> None:
        """Count one frame's observations of this object (one or more, after their points were
        merged in): label votes, track IDs, stamps, cell support, confirmation
        (``confirm_detections`` frames within ``confirm_window`` seconds) and the label.

        A frame counts once (``n_detections``, ``stamps``, support) however many of its
        observations went to the object, and not at all again when its stamp is the latest
        already counted.
        """
        for ob in obs:
            self.votes.setdefault(ob.label, LabelVote()).add(ob.record.score, ob.record.class_id)
            if ob.record.track_id >= 0:
                self.track_id = int(ob.record.track_id)
                if self.track_id not in self.track_ids:
                    self.track_ids = sorted(self.track_ids + [self.track_id])
        t = max(ob.stamp for ob in obs)
        if not self.stamps or t != self.stamps[-1]:
            self.n_detections += 1
            self.stamps = (self.stamps + [t])[-STAMP_HISTORY:]
            self.add_support(obs[0].keys if len(obs) == 1
                             else np.unique(np.concatenate([ob.keys for ob in obs])))
        self.last_seen = max(self.last_seen, t)
        self.first_seen = min(self.first_seen, t)
        n = cfg.confirm_detections
        if not self.confirmed and len(self.stamps) >= n \
                and self.stamps[-1] - self.stamps[-n] <= cfg.confirm_window:
            self.confirmed = True
        self.refresh_label()

    def absorb(self, gone: 'MappedObject', cfg: WorldConfig) -> None:
        """Fuse the object ``gone`` into this one (a view matched both: fragments of one
        object): its points merged in as a view, its votes, cell support, tracks and stamps
        added; confirmed when either was."""
        self.merge_views([gone.points], cfg)
        for label, v in gone.votes.items():
            self.votes.setdefault(label, LabelVote()).absorb(v)
        if gone.support_keys is not None:
            self.add_support(gone.support_keys, gone.support)
        self.track_ids = sorted(set(self.track_ids) | set(gone.track_ids))
        union = sorted(set(self.stamps) | set(gone.stamps))
        complete = self.n_detections <= len(self.stamps) and gone.n_detections <= len(gone.stamps)
        self.n_detections = len(union) if complete else self.n_detections + gone.n_detections
        self.stamps = union[-STAMP_HISTORY:]
        self.first_seen = min(self.first_seen, gone.first_seen)
        self.last_seen = max(self.last_seen, gone.last_seen)
        self.confirmed = self.confirmed or gone.confirmed
        self.refresh_label()

    # ------------------------------------------------------------------------------ reading
    def reported_points(self, cfg: WorldConfig) -> np.ndarray:
        """The cloud the map reports (:func:`semantic_mapping.world.support.reported_cloud`
        with ``support_ratio``), (N', 3) float32 read-only; cached until the object changes."""
        if self.reported is None:
            pts = support.reported_cloud(self.points, self.support_keys, self.support,
                                         cfg.support_ratio, cfg.dice_cell,
                                         cfg.cleaning.min_points)
            self.reported = pts if pts is self.points else readonly(pts)
        return self.reported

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
