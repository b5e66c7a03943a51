"""The object map: re-identification, merging, confirmation and clean-up (thesis 5.4; ROS-free).

:class:`WorldModel` keeps :class:`~semantic_mapping.world.objects.MappedObject` entries under one
lock with a :class:`~semantic_mapping.world.index.CentroidIndex` (a KD-tree) over their
centroids. :meth:`WorldModel.update` takes all observations of one frame
(``types.ObjectRecord``, world frame, already cleaned by the mapping node) and runs Algorithm 2
for each:

- static class: re-identifies it per Algorithm 3 among the objects that existed *before* the
  frame (:func:`~semantic_mapping.world.reid.reidentify`: candidates with a centroid within
  ``search_radius``; same label needs Dice > ``dice_threshold``, a different label
  Dice > 2 x ``dice_threshold``; the candidate with the highest Dice wins; the safeguards of
  :mod:`.reid` keep objects from eating each other), then merges it into the match
  (:meth:`~semantic_mapping.world.objects.MappedObject.merge_views`: concatenate, voxelize and
  clean with :func:`semantic_mapping.cloud.clean_cloud`, new minimal oriented box; majority
  label with ties broken by the highest confidence; held to the class-size prior,
  :meth:`~semantic_mapping.world.objects.MappedObject.fit_prior`) or inserts a new object.
  Observations of one frame are never matched to each other's new objects; several
  observations matching one object are merged into it together; objects that one frame matched
  as separate detections are remembered as apart (never fused).
- dynamic class (``dynamic_labels``): replaces the points of the object of that label with the
  same track ID, else the nearest one within ``search_radius``, else inserts a new one
  (:func:`~semantic_mapping.world.reid.match_dynamic`).

The parts: :mod:`.observation` (checking the input), :mod:`.reid` (the match and fusion
rules), :mod:`.objects` (what happens to one object), :mod:`.merge` (merge geometry),
:mod:`.prior` (the class-size prior), :mod:`.support` (the reported cloud), :mod:`.index` (the
centroid index).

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

from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import duplicates, reid
from semantic_mapping.world.change import Change, ChangeDetector, DepthView
from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.index import CentroidIndex
from semantic_mapping.world.objects import STAMP_HISTORY, LabelVote, MappedObject, majority_label
from semantic_mapping.world.observation import Observation, prepare_frame

# LabelVote, MappedObject, STAMP_HISTORY and majority_label live in .objects; importing them from
# here keeps working
__all__ = ['STAMP_HISTORY', 'LabelVote', 'MappedObject', 'UpdateResult', 'WorldModel',
           'majority_label']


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
        kept_apart: (ID, ID) pairs that a view matched both of but that were not fused
            (:func:`~semantic_mapping.world.reid.fusion_refusal` says why).
        change: what change detection did with the frame's view (None: no view, or
            ``change_detection`` off); its ``removed`` objects have left the map.
    """

    assigned: List[Optional[int]] = dataclasses.field(default_factory=list)
    inserted: List[int] = dataclasses.field(default_factory=list)
    merged: List[int] = dataclasses.field(default_factory=list)
    replaced: List[int] = dataclasses.field(default_factory=list)
    rejected: List[str] = dataclasses.field(default_factory=list)
    fused: List[int] = dataclasses.field(default_factory=list)
    kept_apart: List[Tuple[int, int]] = dataclasses.field(default_factory=list)
    change: Optional[Change] = None


class WorldModel:
    """The object map, thread-safe under one lock (every public method takes it).

    Args:
        cfg: its parameters (default :class:`WorldConfig`); not to be changed afterwards.
    """

    def __init__(self, cfg: Optional[WorldConfig] = None):
        self.cfg = cfg or WorldConfig()
        self._lock = threading.RLock()
        self._objects: Dict[int, MappedObject] = collections.OrderedDict()
        self._next_id = 1
        self._clock = 0.0
        self._dynamic = set(self.cfg.dynamic_labels)
        # a moved centroid makes the tree's queries wider by the move: a quarter of the search
        # radius keeps them cheap
        self._index = CentroidIndex(rebuild_shift=0.25 * self.cfg.search_radius)
        # the data clock when clean-up last looked for duplicates (fuse_duplicates)
        self._duplicates_since = -math.inf
        # change detection (world.change): evidence of absence; None = off (thesis)
        self._change = ChangeDetector(self.cfg) if self.cfg.change_detection else None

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
        """The ID the next new object gets (IDs are never reused)."""
        with self._lock:
            return self._next_id

    @property
    def index(self) -> CentroidIndex:
        """The centroid index (for inspection: read it while no other thread updates the map;
        never modify it)."""
        return self._index

    def ids(self) -> List[int]:
        """The objects' IDs in map order (insertion order; ascending after a load)."""
        with self._lock:
            return list(self._objects)

    def is_dynamic(self, label: str) -> bool:
        """True when ``label`` is one of ``dynamic_labels``."""
        return label in self._dynamic

    def candidates(self, centroid: Sequence[float],
                   radius: float) -> Tuple[np.ndarray, np.ndarray]:
        """The re-identification candidates of Algorithm 3, line 2: objects whose centroid lies
        within ``radius`` metres of (3,) ``centroid`` (metres, world frame).

        Returns:
            (ids (K,) int64, distances (K,) float64 metres), in map order.
        """
        with self._lock:
            return self._index.near(np.asarray(centroid, dtype=np.float64), radius)

    # ------------------------------------------------------------------------------ update
    def update(self, observations: Sequence[ObjectRecord],
               stamp: Optional[float] = None, view: Optional[DepthView] = None) -> UpdateResult:
        """Add one frame's observations to the map (Algorithm 2 for each, as one batch).

        Args:
            observations: the frame's objects, points (N, 3) metres in ``cfg.frame_id``.
            stamp: the frame's time, seconds; None uses each observation's ``stamp``.
            view: what the camera saw in the frame; with ``change_detection`` on, the
                confirmed static objects it did not detect gather evidence of absence and
                those that reach the rule leave the map (:mod:`~semantic_mapping.world.change`,
                ``result.change``).

        Returns:
            :class:`UpdateResult`. Observations with fewer than ``cleaning.min_points`` finite
            points (NaN/inf rows are dropped first) or more than ``max_observation_points``,
            no label, a non-finite score or stamp are rejected (listed with the reason); the
            map is not touched by them.
        """
        result = UpdateResult()
        # lines 1-2: each observation checked and prepared (outside the lock)
        prepared, result.rejected = prepare_frame(observations, self.cfg, self._dynamic, stamp)
        with self._lock:
            self._advance_clock(stamp, prepared)
            # line 3: re-identification (Algorithm 3) against the map as it was before the frame
            targets, bridges = self._match_frame(prepared)
            # lines 4-5: the matched objects take in their observations
            changed = self._update_matched(prepared, targets, result)
            self._mark_apart(prepared, targets)
            alias = self._fuse_fragments(bridges, result)
            # lines 7-8: the others become new objects
            self._insert_new(prepared, targets, alias, result)
            # line 9: the KD-tree follows (the objects that absorbed a fragment moved too)
            self._refresh_index(list(changed) + list(alias.values()), result)
            # change detection (world.change): after the frame's matches are known
            if self._change is not None and view is not None:
                self._observe_view(view, result)
        return result

    def _observe_view(self, view: DepthView, result: UpdateResult) -> None:
        """Change detection's hook: the frame's view is evidence for the objects it detected
        and against the others it looks through; the removed ones leave the map."""
        detected = {oid for oid in result.assigned if oid is not None}
        # candidates: centroids within range of the camera, grown by the default largest
        # object size (an object missed here only gathers no evidence: never a wrong removal)
        near, _ = self._index.near(view.position,
                                   self.cfg.change_max_range + self.cfg.default_max_size)
        change = self._change.observe(self._objects, view, detected, sorted(near.tolist()))
        if change.removed:
            change.records = [self._snapshot(self._objects[oid]) for oid in change.removed]
            for oid in change.removed:
                del self._objects[oid]
            self._index.remove(change.removed)
            self._change.forget(change.removed)
        result.change = change

    def _advance_clock(self, stamp: Optional[float],
                       prepared: Sequence[Optional[Observation]]) -> None:
        """The data clock becomes the latest of itself, the frame's finite ``stamp`` and the
        accepted observations' stamps (seconds)."""
        if stamp is not None and math.isfinite(float(stamp)):
            self._clock = max(self._clock, float(stamp))
        for ob in prepared:
            if ob is not None:
                self._clock = max(self._clock, ob.stamp)

    def _candidates(self, ob: Observation, radius: float) -> List[reid.Candidate]:
        """The objects within ``radius`` metres of the observation's centroid and their
        distances, metres (map order)."""
        ids, dist = self._index.near(ob.centroid, radius)
        return [(self._objects[oid], d) for oid, d in zip(ids.tolist(), dist.tolist())]

    def _match_frame(self, prepared: Sequence[Optional[Observation]]
                     ) -> Tuple[List[Optional[int]], List[Tuple[int, List[int]]]]:
        """Algorithm 3 for every observation of the frame, before any of them is applied.

        Returns:
            (per observation, the ID of the object it goes to, None for rejected and new ones;
            (match, other matches) of the observations that connect several fragments).
            Each dynamic object takes at most one observation of the frame.
        """
        targets: List[Optional[int]] = []
        taken: set = set()
        fragments: List[List[int]] = []
        for ob in prepared:
            others: List[int] = []
            if ob is None:
                oid = None
            elif ob.dynamic:
                oid = reid.match_dynamic(ob, self._candidates(ob, self.cfg.search_radius),
                                       self._objects.values(), taken)
                if oid is not None:
                    taken.add(oid)
            else:
                # the track's object may lie beyond search_radius (reid.track_radius)
                oid, others = reid.reidentify(
                    ob, self._candidates(ob, reid.track_radius(ob, self.cfg)), self.cfg)
            targets.append(oid)
            fragments.append(others)
        self._split_switched_tracks(prepared, targets)
        bridges = [(oid, others) for oid, others in zip(targets, fragments)
                   if oid is not None and others]
        return targets, bridges

    def _split_switched_tracks(self, prepared: Sequence[Optional[Observation]],
                               targets: List[Optional[int]]) -> None:
        """Two detections of one label in one frame that went to the same static object are
        two objects when only one of them lies on it: the tracker moved the object's track ID
        to a neighbour of its class (two chairs side by side: the ID jumps to the one that
        came into view). Of the frame's observations of one object, those that do not match
        it by the Dice (:func:`~semantic_mapping.world.reid.matches_by_dice`; they came by
        the track ID alone) become new objects (``targets`` set to None), as long as one of
        them does match it; when all of them do (one object split into several masks), all
        merge."""
        shared: Dict[int, List[int]] = {}
        for j, (ob, oid) in enumerate(zip(prepared, targets)):
            if ob is not None and oid is not None and not ob.dynamic:
                shared.setdefault(oid, []).append(j)
        for oid, js in shared.items():
            if len(js) < 2:
                continue
            obj = self._objects[oid]
            on = [reid.matches_by_dice(prepared[j], obj, self.cfg) for j in js]
            if any(on):
                for j, lies_on in zip(js, on):
                    if not lies_on:
                        targets[j] = None

    def _update_matched(self, prepared: Sequence[Optional[Observation]],
                        targets: Sequence[Optional[int]],
                        result: UpdateResult) -> Dict[int, List[Observation]]:
        """Algorithm 2, line 5: each matched object takes in the frame's observations of it,
        together: a static one merges them, a dynamic one is replaced by the last; then the
        frame is observed (votes, stamps, confirmation).

        Returns:
            ID -> its observations, for the objects changed (in order of first match).
        """
        groups: Dict[int, List[Observation]] = collections.OrderedDict()
        for ob, oid in zip(prepared, targets):
            if ob is not None and oid is not None:
                groups.setdefault(oid, []).append(ob)
        for oid, obs in groups.items():
            obj = self._objects[oid]
            if obj.dynamic:
                obj.replace_points(obs[-1], self.cfg.dice_cell)
                result.replaced.append(oid)
            else:
                obj.merge_views([o.points for o in obs], self.cfg, [o.point_keys for o in obs])
                result.merged.append(oid)
            obj.observe(obs, self.cfg)
            obj.fit_prior(self.cfg)
        return groups

    def _mark_apart(self, prepared: Sequence[Optional[Observation]],
                    targets: Sequence[Optional[int]]) -> None:
        """``keep_apart_coobserved``: static objects of one label that observations of this
        frame matched separately are remembered as apart (:attr:`MappedObject.apart`): the
        detector told them apart in one image, so no later view fuses them. Only objects
        that existed before the frame count (new ones are not marked): one object that a
        detector splits into two masks the first time it sees it (a table behind a chair)
        can still be fused when a later view shows it whole."""
        if not self.cfg.keep_apart_coobserved:
            return
        by_label: Dict[str, set] = {}
        for ob, oid in zip(prepared, targets):
            if ob is not None and oid is not None and not ob.dynamic and oid in self._objects:
                by_label.setdefault(ob.label, set()).add(oid)
        for ids in by_label.values():
            if len(ids) > 1:
                for oid in ids:
                    self._objects[oid].apart |= ids - {oid}

    def _fuse_fragments(self, bridges: Sequence[Tuple[int, List[int]]],
                        result: UpdateResult) -> Dict[int, int]:
        """Fragments that one view connects become one object: the one seen in more frames
        (then the lower ID) absorbs the other, which leaves the map (``result.fused``), unless
        :func:`~semantic_mapping.world.reid.fusion_refusal` refuses (``result.kept_apart``).

        Returns:
            fused-away ID -> the ID of the object it is now part of.
        """
        alias: Dict[int, int] = {}
        for oid, others in bridges:
            for other in others:
                a, b = alias.get(oid, oid), alias.get(other, other)
                if a == b or a not in self._objects or b not in self._objects:
                    continue
                keep, gone = self._objects[a], self._objects[b]
                if (gone.n_detections, -gone.id) > (keep.n_detections, -keep.id):
                    keep, gone = gone, keep
                if reid.fusion_refusal(keep, gone, self.cfg) is not None:
                    result.kept_apart.append((keep.id, gone.id))
                    continue
                keep.absorb(gone, self.cfg)
                del self._objects[gone.id]
                result.fused.append(gone.id)
                for k, v in list(alias.items()):
                    if v == gone.id:
                        alias[k] = keep.id
                alias[gone.id] = keep.id
                for o in self._objects.values():
                    if gone.id in o.apart:
                        o.apart = (o.apart - {gone.id}) | ({keep.id} - {o.id})
        return alias

    def _insert_new(self, prepared: Sequence[Optional[Observation]],
                    targets: Sequence[Optional[int]], alias: Dict[int, int],
                    result: UpdateResult) -> None:
        """Algorithm 2, line 8: every accepted observation without a match becomes a new object
        (:meth:`_new_object`); fills ``result.assigned`` (a fused match's ID followed through
        ``alias``)."""
        for ob, oid in zip(prepared, targets):
            if ob is None:
                result.assigned.append(None)
            elif oid is not None:
                result.assigned.append(alias.get(oid, oid))
            else:
                obj = self._new_object(ob)
                self._objects[obj.id] = obj
                result.inserted.append(obj.id)
                result.assigned.append(obj.id)

    def _new_object(self, ob: Observation) -> MappedObject:
        """A new object of the next free ID from one observation (not yet in the map)."""
        obj = MappedObject.from_observation(self._next_id, ob, self.cfg)
        self._next_id += 1
        return obj

    def _refresh_index(self, changed: Iterable[int], result: UpdateResult) -> None:
        """Algorithm 2, line 9: the centroid index follows the frame's changes (the objects
        fused away removed, the moved ``changed`` ones still in the map moved,
        ``result.inserted`` appended)."""
        inserted = result.inserted
        if result.fused:
            self._index.remove(result.fused)
        changed = [oid for oid in dict.fromkeys(changed) if oid in self._objects]
        if changed or inserted:
            if len(self._index) + len(inserted) != len(self._objects):
                self._rebuild_index()       # out of step (cannot happen): start again
                return
            self._index.update({oid: self._objects[oid].centroid for oid in changed},
                               {oid: self._objects[oid].centroid for oid in inserted})

    def _rebuild_index(self) -> None:
        """The centroid index rebuilt over every object, in map order."""
        self._index.build(list(self._objects), [o.centroid for o in self._objects.values()])

    # ------------------------------------------------------------------------------ reading
    def reported_points(self, obj: MappedObject) -> np.ndarray:
        """The cloud the map reports for ``obj`` (services, saved maps), (N', 3) float32
        read-only: with ``support_ratio`` > 0, the points in occupancy cells that were seen in
        fewer frames than ``support_ratio`` x the most-seen cell among their 26 neighbours are
        left out, with ``stray_share`` > 0 the unconnected pieces holding less than that share
        of the evidence (:mod:`semantic_mapping.world.support`), and no side of its box is
        longer than the class allows (``size_prior``). The stored cloud (re-identification,
        merging) keeps every point; cells not in the count are kept. Cached until the object
        changes."""
        return obj.reported_points(self.cfg)

    def reported_box(self, obj: MappedObject) -> OrientedBox:
        """The box the map reports for ``obj``: the minimal oriented box of
        :meth:`reported_points` (services, markers, saved maps). Cached with it."""
        return obj.reported_box_of(self.cfg)

    def _snapshot(self, obj: MappedObject) -> ObjectRecord:
        """``obj`` as an ObjectRecord with its reported cloud and box."""
        return obj.to_record(self.reported_points(obj), self.reported_box(obj))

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
            ids, _ = self._index.query(c, r)
            out = []
            for oid in ids.tolist():
                obj = self._objects[oid]
                if label and obj.label != label:
                    continue
                if confirmed_only and not obj.confirmed:
                    continue
                out.append(self._snapshot(obj))
            return out

    def get_all(self, confirmed_only: bool = False) -> List[ObjectRecord]:
        """Every object (ordered by ID) as a snapshot."""
        with self._lock:
            # sorted IDs (ints), not (ID, object) pairs: a whole-map read makes no temporary
            # objects the garbage collector tracks besides the snapshots themselves
            objects = self._objects
            return [self._snapshot(o) for o in map(objects.__getitem__, sorted(objects))
                    if o.confirmed or not confirmed_only]

    def get(self, oid: int) -> Optional[ObjectRecord]:
        """The object of ID ``oid`` as a snapshot, or None."""
        with self._lock:
            o = self._objects.get(int(oid))
            return self._snapshot(o) if o is not None else None

    def objects(self) -> List[MappedObject]:
        """Independent copies of every object, ordered by ID (for saving or inspection), with
        the reported cloud and box (:meth:`reported_points`, :meth:`reported_box`) and
        ``apart`` naming only objects still in the map."""
        with self._lock:
            out = []
            for _, o in sorted(self._objects.items()):
                c = o.copy()
                c.apart = {i for i in c.apart if i in self._objects}
                pts = self.reported_points(o)
                b = self.reported_box(o)
                box = OrientedBox(b.center.copy(), b.R.copy(), b.extent.copy())
                if pts is not o.points:
                    c.set_points(pts, box, self.cfg.dice_cell)
                else:
                    c.box = box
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
                self._index.remove(removed)
        return removed, not_found

    def clean_up(self, now: Optional[float] = None) -> List[int]:
        """Remove unconfirmed objects first seen more than ``confirm_window`` ago and dynamic
        objects not seen for ``dynamic_timeout``; with ``fuse_duplicates``, fuse the same-label
        duplicates among the objects seen since the last clean-up
        (:func:`~semantic_mapping.world.duplicates.duplicate_pairs`; the one seen in more frames
        absorbs the other). Returns the IDs that left the map (sorted).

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
                self._index.remove(stale)
            if cfg.fuse_duplicates:
                stale += self._fuse_duplicates()
            return sorted(stale)

    def _fuse_duplicates(self) -> List[int]:
        """``fuse_duplicates``: the pairs that
        :func:`~semantic_mapping.world.duplicates.duplicate_pairs` finds fused (each checked
        again by :func:`~semantic_mapping.world.duplicates.refusal` after the fusions before
        it), the index following; returns the IDs fused away."""
        pairs = duplicates.duplicate_pairs(self._objects, self._index, self.cfg,
                                           self._duplicates_since)
        self._duplicates_since = self._clock
        into: Dict[int, int] = {}
        gone_ids: List[int] = []
        for a, b in pairs:
            while a in into:
                a = into[a]
            while b in into:
                b = into[b]
            if a == b:
                continue
            keep, gone = duplicates.keeper(self._objects[a], self._objects[b])
            if duplicates.refusal(keep, gone, self.cfg) is not None:
                continue
            keep.absorb(gone, self.cfg)
            del self._objects[gone.id]
            into[gone.id] = keep.id
            gone_ids.append(gone.id)
            for o in self._objects.values():
                if gone.id in o.apart:
                    o.apart = (o.apart - {gone.id}) | ({keep.id} - {o.id})
        if gone_ids:
            self._index.remove(gone_ids)
            kept = {oid for oid in into.values() if oid in self._objects}
            self._index.update({oid: self._objects[oid].centroid for oid in sorted(kept)}, {})
        return gone_ids

    def clear(self) -> None:
        """Remove every object (IDs still never repeat)."""
        with self._lock:
            self._objects.clear()
            self._rebuild_index()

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
            renamed = {}
            for o in prepared:
                if o.id <= 0 or o.id in used:
                    top += 1
                    renamed[o.id] = top
                    o.id = top
                used.add(o.id)
                ids.append(o.id)
            loaded = set(ids)
            for o in prepared:
                # ``apart`` names objects of the loaded map: follow their new IDs, drop others
                o.apart = {renamed.get(i, i) for i in o.apart} & loaded - {o.id}
                self._objects[o.id] = o
            self._objects = collections.OrderedDict(sorted(self._objects.items()))
            self._next_id = top + 1
            self._duplicates_since = -math.inf
            self._rebuild_index()
            if self._change is not None:       # change detection: loaded objects are not new
                self._change.known(o.id for o in prepared if o.confirmed)
            return ids
