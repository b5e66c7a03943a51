"""The objects of the world map and what happens to one object (thesis 5.4.1; ROS-free).

:class:`MappedObject` is one entry of the map: its cloud and box, label votes, tracks, stamps
and confirmation. Its methods are the per-object steps of the world model's update:
:meth:`~MappedObject.from_observation` (a new object), :meth:`~MappedObject.merge_views` (a
static object takes in views, by the strategy :func:`semantic_mapping.world.merge.strategy`
picks), :meth:`~MappedObject.replace_points` (a dynamic object takes its latest view),
:meth:`~MappedObject.observe` (votes, tracks, stamps, support and confirmation of one frame),
:meth:`~MappedObject.fit_prior` (the class-size prior, :mod:`semantic_mapping.world.prior`) and
:meth:`~MappedObject.absorb` (a fragment fused into it).

Arrays stored in an object are never modified in place (they are read-only); a change replaces
them, so snapshots may share them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, List, Optional, Sequence, Set, Union

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.cloud import oriented_box
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import merge, prior, support
from semantic_mapping.world.change import Evidence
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
        apart: IDs of the objects it was seen beside as a separate detection in one frame
            (never fused with it: ``keep_apart_coobserved``); saved.
        change_evidence: change-detection evidence (:class:`~semantic_mapping.world.change.Evidence`,
            immutable; None = none yet); saved when it holds something.
        keys: occupancy-grid keys of ``points`` for the Dice (derived, not saved).
        hull: convex-hull vertices of ``points`` when known (derived, not saved), so a merge
            recomputes the box from the hull and the added points only.
        support_keys, support: occupancy cells (``dice_cell``) the observations covered and in
            how many frames each (derived, not saved; a loaded object starts with every cell
            seen ``n_detections`` times). See :mod:`semantic_mapping.world.support`.
        reported, reported_box: the cloud and box the map reports (cached; None = to be
            computed).
        window: where the size prior keeps the object since it last trimmed it
            (:class:`semantic_mapping.world.prior.Window`; derived, not saved; None = none).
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
    apart: Set[int] = dataclasses.field(default_factory=set)
    change_evidence: Optional[Evidence] = None
    keys: np.ndarray = dataclasses.field(default=None, repr=False, compare=False)  # type: ignore
    hull: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)
    support_keys: Optional[np.ndarray] = dataclasses.field(default=None, repr=False,
                                                           compare=False)
    support: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)
    reported: Optional[np.ndarray] = dataclasses.field(default=None, repr=False, compare=False)
    reported_box: Optional[OrientedBox] = dataclasses.field(default=None, repr=False,
                                                            compare=False)
    window: Optional[prior.Window] = dataclasses.field(default=None, repr=False, compare=False)

    # ------------------------------------------------------------------------------ creation
    @classmethod
    def from_observation(cls, oid: int, ob: Observation, cfg: WorldConfig) -> 'MappedObject':
        """A new object of ID ``oid`` made of one observation (Algorithm 2, line 2), its frame
        observed (:meth:`observe`) and held to its class's size (:meth:`fit_prior`).

        It takes the observation's cloud, centroid and cells as they are (what
        :meth:`set_points` would compute from them), and its box when valid (the mapping
        node's minimal box of the same points), else the minimal box of the points.
        """
        obj = cls(id=oid, points=readonly(ob.points), centroid=ob.centroid,
                  box=ob.record.box if merge.valid_box(ob.record.box) else oriented_box(ob.points),
                  votes={}, first_seen=ob.stamp, last_seen=ob.stamp, dynamic=ob.dynamic,
                  frame_id=cfg.frame_id, keys=readonly(ob.keys))
        obj.observe([ob], cfg)
        obj.fit_prior(cfg)
        return obj

    # ------------------------------------------------------------------------------ cloud
    def set_points(self, points: np.ndarray, box: Optional[OrientedBox], cell: float,
                   keys: Optional[np.ndarray] = None) -> None:
        """Replace the cloud ((N, 3), stored as float32); recompute centroid and ``cell`` keys
        (unless given: ``keys`` (K,) sorted unique int64), and the box unless a valid ``box``
        is given."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        self.points = readonly(pts)
        self.centroid = pts.astype(np.float64).mean(axis=0) if pts.shape[0] else np.zeros(3)
        self.keys = readonly(occupancy.voxel_keys(pts, cell) if keys is None else keys)
        self.box = box if merge.valid_box(box) else oriented_box(pts)
        self.hull = self.window = None
        self.reported = self.reported_box = None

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
        self.reported = self.reported_box = None

    def merge_views(self, views: Sequence[np.ndarray], cfg: WorldConfig,
                    view_keys: Optional[Sequence[np.ndarray]] = None) -> None:
        """Merge (M_i, 3) float32 ``views`` into the cloud (Algorithm 2, line 5), by the
        strategy :func:`semantic_mapping.world.merge.strategy` picks for ``cfg``: the one place
        the merge mode is chosen. The cloud stays as it is when the merge leaves too few points
        (``full``) or the views add nothing (``incremental``).

        Args:
            view_keys: the ``dice_cell`` key of every point of each view, if known
                (:attr:`Observation.point_keys`).

        An object the size prior trimmed takes only the parts of the views inside its
        :attr:`window` while most of the views lie there (:meth:`prior.Window.restrict`);
        otherwise the window is dropped and :meth:`fit_prior` chooses again from all the
        evidence.
        """
        if self.window is not None:
            kept = self.window.restrict(views, view_keys)
            if kept is None:
                self.window = None
            else:
                views, view_keys = kept
                if not any(v.shape[0] for v in views):
                    return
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
        self.reported = self.reported_box = None

    def evidence(self, point_keys: np.ndarray) -> np.ndarray:
        """(N,) int64: for each of N points, given by its ``dice_cell`` key ((N,) int64), in
        how many frames its cell was seen (1 for cells not counted)."""
        return support.counts_at(self.support_keys, self.support, point_keys)

    def fit_prior(self, cfg: WorldConfig) -> bool:
        """The class-size prior (``size_prior``, :mod:`semantic_mapping.world.prior`): when a
        side of the box is longer than ``cfg.max_size(label)``, the cloud keeps only the
        points in the window of that length with the most evidence (:meth:`evidence`) along
        each such box axis, and the box is refitted (never longer than the limit).

        Why: a view that holds more than the object (a patch of table in a cup's mask, the
        wall behind a chair) would otherwise make the object as long as the patch, and a long
        object matches every view near it. The part seen in the most frames is the object.

        Returns:
            True when the cloud was trimmed.
        """
        limit = cfg.max_size(self.label)
        if math.isinf(limit) or not prior.too_long(self.box, limit):
            return False
        pk = occupancy.point_keys(self.points, cfg.dice_cell)
        keep, window = prior.window_mask(self.points, self.evidence(pk), self.box, limit)
        if keep is None or keep.all():
            # the points fit along the box axes; only the fitted box was too long
            self.box, self.hull = prior.fitted_box(self.points, self.box, limit)
            self.reported = self.reported_box = None
            return False
        pts = self.points[keep]
        box, hull = prior.fitted_box(pts, self.box, limit)
        kept = pk[keep]
        self.set_points(pts, box, cfg.dice_cell, np.unique(kept[kept >= 0]))
        self.hull, self.window = hull, window
        return True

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
        object): its points merged in as a view, its votes, cell support, tracks, stamps and
        ``apart`` added; confirmed when either was; held to the size prior."""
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
        self.apart = (self.apart | gone.apart) - {self.id, gone.id}
        self.refresh_label()
        self.fit_prior(cfg)

    # ------------------------------------------------------------------------------ reading
    def reported_points(self, cfg: WorldConfig) -> np.ndarray:
        """The cloud the map reports (:func:`semantic_mapping.world.support.reported_cloud`
        with ``support_ratio`` and ``stray_share``, then held to the size prior like the
        stored cloud), (N', 3) float32 read-only; cached until the object changes."""
        if self.reported is None:
            self._report(cfg)
        return self.reported

    def reported_box_of(self, cfg: WorldConfig) -> OrientedBox:
        """The box the map reports: the minimal oriented box of :meth:`reported_points` (the
        stored box when nothing is left out), no side longer than ``cfg.max_size(label)``;
        cached until the object changes. Stray pieces of the cloud therefore do not decide
        it."""
        if self.reported is None or self.reported_box is None:
            self._report(cfg)
        return self.reported_box

    def _report(self, cfg: WorldConfig) -> None:
        """Compute :attr:`reported` and :attr:`reported_box`."""
        pts = support.reported_cloud(self.points, self.support_keys, self.support,
                                     cfg.support_ratio, cfg.dice_cell, cfg.cleaning.min_points,
                                     cfg.stray_share)
        box = self.box if pts is self.points else oriented_box(pts)
        limit = cfg.max_size(self.label)
        if prior.too_long(box, limit):
            keep, _ = prior.window_mask(
                pts, self.evidence(occupancy.point_keys(pts, cfg.dice_cell)), box, limit)
            if keep is not None and not keep.all():
                pts = np.ascontiguousarray(pts[keep])
            box, _ = prior.fitted_box(pts, box, limit)
        self.reported = pts if pts is self.points else readonly(pts)
        self.reported_box = box

    def nbytes(self) -> int:
        """Bytes held by the arrays of this object (points and keys)."""
        return int(self.points.nbytes + (self.keys.nbytes if self.keys is not None else 0))

    def to_record(self, points: Optional[np.ndarray] = None,
                  box: Optional[OrientedBox] = None) -> ObjectRecord:
        """A snapshot as a ``types.ObjectRecord`` with ``points`` (default: the stored cloud;
        read-only arrays are shared) and a copy of ``box`` (default: the stored box)."""
        b = self.box if box is None else box
        return ObjectRecord(
            label=self.label, class_id=self.class_id, score=float(self.score),
            points=self.points if points is None else points, centroid=self.centroid.copy(),
            box=OrientedBox(b.center.copy(), b.R.copy(), b.extent.copy()),
            frame_id=self.frame_id, stamp=self.last_seen, track_id=self.track_id, id=self.id,
            first_seen=self.first_seen, last_seen=self.last_seen, n_detections=self.n_detections,
            confirmed=self.confirmed, dynamic=self.dynamic)

    def copy(self) -> 'MappedObject':
        """A copy whose mutable fields are independent (arrays are read-only and shared)."""
        return dataclasses.replace(
            self, centroid=self.centroid.copy(),
            box=OrientedBox(self.box.center.copy(), self.box.R.copy(), self.box.extent.copy()),
            votes={k: dataclasses.replace(v) for k, v in self.votes.items()},
            track_ids=list(self.track_ids), stamps=list(self.stamps), apart=set(self.apart),
            support_keys=None if self.support_keys is None else self.support_keys.copy(),
            support=None if self.support is None else self.support.copy())
