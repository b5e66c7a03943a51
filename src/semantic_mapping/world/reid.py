"""Re-identification: which stored object an observation is of (thesis Algorithm 3; ROS-free).

The rules that decide a match live here and only here:

- :func:`reidentify` for static classes: among the candidates (objects with a centroid within
  ``search_radius``, from :class:`~semantic_mapping.world.index.CentroidIndex`), the one the
  tracker followed (``track_gap``), else the one with the highest Dice (:func:`overlap`) above
  ``dice_threshold`` (same label) or twice it (another label).
- :func:`match_dynamic` for dynamic classes: the object of that label with the same track ID,
  else the nearest candidate of that label.
- :func:`fusion_refusal`: why two objects that one view matched must not be fused.

The local Dice, the track IDs and fragment fusion let partial views of one object merge (on
the simulated lab they raised mAP from 0.33 to 0.86); on real data, without safeguards, they
let objects eat each other: a chair seen beside a table fits the table where it was seen,
a cup's view with a patch of table top swallows the table, and a grown object matches
everything near it. The safeguards, each with its switch in :class:`WorldConfig`:

- ``cross_label_dice: global``: a view of another label must overlap the *whole* object
  (the thesis's Dice > 2 x ``dice_threshold``): a flickering label on a view of the same
  thing passes, a neighbouring object of another class that fits locally does not;
- ``symmetric_dice``: the local Dice counts shared cells from both sides, so a view that only
  surrounds a small object does not score as if it covered it;
- ``max_size_ratio``: a view with far more cells than the object does not match it by the
  Dice (the object would be a small part of what the view saw); an object of the view's own
  label lying inside the view is a fragment of it, fused with the view's match under the
  fusion checks (a table first seen as a corner, then whole);
- ``size_prior``: a track match whose union with the object would be longer than the class
  allows is not trusted (a switched track ID), and such fusions are refused;
- ``fuse_requires_contact``, ``keep_apart_coobserved``: fragments are fused only when they
  touch through the view and were never seen as two detections in one frame.

Candidates are ``(object, distance)`` pairs, distance in metres between the centroids, in map
order. The functions only read; the world model applies what they decide.
"""

from __future__ import annotations

import math
from typing import AbstractSet, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.world import merge, prior, support
from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.objects import MappedObject
from semantic_mapping.world.observation import Observation

#: An object near an observation and the distance between their centroids, metres.
Candidate = Tuple[MappedObject, float]


def overlap(ob: Observation, obj: MappedObject, near: Optional[np.ndarray],
            tolerance: int, ob_grown: Optional[np.ndarray] = None) -> float:
    """The Dice of Algorithm 3 between an observation and an object, 0..1.

    Args:
        ob, obj: their ``keys`` (sorted unique ``dice_cell`` keys) are compared.
        near: ``dice_mode: local``: the observation's cells dilated by ``dice_neighbourhood``
            (sorted unique keys); None = ``dice_mode: global``.
        tolerance: ``dice_tolerance`` cells (``local`` only).
        ob_grown: ``symmetric_dice``: the observation's cells dilated by ``tolerance``
            (sorted unique keys); None = the one-sided count.

    ``global``: the plain Dice of the two occupancy grids (thesis). ``local``: the Dice between
    the observation and the part of the object within ``near``, a cell counting as shared
    when a cell of the other lies within ``tolerance`` cells. A partial view of a large,
    reconstructed object then scores by how well it fits where it was seen, not by how much
    of the object it covers; separate objects still share no cells. Symmetric
    (``ob_grown`` given): (view cells near the part + part cells near the view) / (view cells
    + part cells), a true Dice with tolerance. One-sided: 2 x view cells near the part /
    (view + part cells), capped at 1; it scores a view that merely surrounds a small object
    (a table patch around a cup) as high as one that is that object.
    """
    if near is None:
        return occupancy.dice_keys(ob.keys, obj.keys)
    part = occupancy.common_keys(obj.keys, near)
    if part.size == 0:
        return 0.0
    if ob_grown is None:
        grown = occupancy.dilate_keys(part, tolerance) if tolerance > 0 else part
        shared = occupancy.count_common(grown, ob.keys)
        return min(1.0, 2.0 * shared / (ob.keys.size + part.size))
    # a part cell within the tolerance of a view cell lies in ob_grown, so the view cells
    # near the part are those near the part's cells in ob_grown (a smaller set to grow)
    touching = occupancy.common_keys(part, ob_grown)
    grown = occupancy.dilate_keys(touching, tolerance) if tolerance > 0 else touching
    shared = occupancy.count_common(grown, ob.keys)
    return (shared + touching.size) / float(ob.keys.size + part.size)


#: A same-label object with at least this share of its cells inside a view (grown by
#: ``dice_tolerance``) is a fragment of what the view saw, even when the view is too large
#: to match it by the Dice (``max_size_ratio``).
CONTAINED_SHARE = 0.5


def track_radius(ob: Observation, cfg: WorldConfig) -> float:
    """How far (metres, between centroids) the candidates of an observation are looked for:
    ``search_radius``, or for a tracked observation (``track_gap`` on, track ID >= 0) at
    least the largest size of its class (``class_max_size``, with ``size_prior``): two views
    of one object have their centroids within the object's extent, and the tracker's object
    may lie beyond ``search_radius`` (a table seen first at one end, then at the other)."""
    r = cfg.search_radius
    if cfg.track_gap > 0 and ob.track_id >= 0:
        limit = cfg.max_size(ob.label)
        if math.isfinite(limit):
            r = max(r, limit)
    return r


def contained_share(obj: MappedObject, ob_grown: np.ndarray) -> float:
    """Share (0..1) of the object's cells inside ``ob_grown`` (a view's sorted unique cells,
    grown by the Dice tolerance)."""
    if obj.keys.size == 0:
        return 0.0
    return float(occupancy.count_common(ob_grown, obj.keys)) / obj.keys.size


def track_plausible(ob: Observation, obj: MappedObject, cfg: WorldConfig) -> bool:
    """``size_prior``: True when the object with the observation added would still fit its
    class (:func:`semantic_mapping.world.prior.union_extent` of the object's box and the
    view's points, no side longer than ``cfg.max_size(obj.label)``). A track ID that jumped
    to a neighbouring object of the same class (two chairs side by side) makes an implausibly
    long union; a view of the other side of the same chair does not."""
    limit = cfg.max_size(obj.label)
    if math.isinf(limit):
        return True
    # the mapping node's box of the view (8 corners) when it sent one, else its points
    view = prior.box_corners(ob.record.box) if merge.valid_box(ob.record.box) else ob.points
    return bool(prior.union_extent(obj.box, view).max() <= limit + prior.EPS)


def reidentify(ob: Observation, candidates: Sequence[Candidate],
               cfg: WorldConfig) -> Tuple[Optional[int], List[int]]:
    """Algorithm 3 with the best candidate, for a static observation.

    Args:
        ob: a static observation.
        candidates: the objects within ``search_radius`` of its centroid (map order); dynamic
            ones are skipped.
        cfg: ``dice_threshold``, ``dice_mode``, ``dice_neighbourhood``, ``dice_tolerance``,
            ``symmetric_dice``, ``cross_label_dice``, ``max_size_ratio``, ``track_gap``,
            ``size_prior`` and ``fuse_fragments`` are used.

    Returns:
        (the ID of the static object the observation belongs to, or None for a new object;
        the IDs of the other static objects of the observation's label that it matches too:
        fragments of one object that this view connects, to be fused; empty unless
        ``fuse_fragments`` and the match has the observation's label).

    With ``track_gap`` > 0, the object whose latest track ID is the observation's (same label,
    seen at most ``track_gap`` seconds before, the union plausible for the class
    (:func:`track_plausible`); the nearest such) is the match: the tracker followed it in the
    image, also where the new view shares no cells with the old ones (the other side of a
    chair). Otherwise the static object with the highest Dice above the label-dependent
    threshold (ties: the nearest); another label is compared by the global Dice with
    ``cross_label_dice: global``, and an object with fewer than 1 / ``max_size_ratio`` of the
    view's cells is not matched by the Dice; such an object of the view's label with at
    least :data:`CONTAINED_SHARE` of its cells inside the view (grown by ``dice_tolerance``)
    is a fragment of what the view saw and is returned among the fragments to fuse. Only the
    tracked object may lie farther than ``search_radius`` (candidates come from
    :func:`track_radius`).
    """
    if not candidates:
        return None, []
    thr = cfg.dice_threshold
    near, ob_grown = view_cells(ob, cfg)
    grown: Optional[np.ndarray] = None
    best, best_key, best_label = None, None, ''
    tracked, tracked_d, tracked_label = None, math.inf, ''
    same: List[int] = []
    tid = ob.track_id
    for obj, d in candidates:
        if obj.dynamic:
            continue
        same_label = obj.label == ob.label
        if cfg.track_gap > 0 and tid >= 0 and obj.track_id == tid and same_label \
                and ob.stamp - obj.last_seen <= cfg.track_gap and d < tracked_d \
                and track_plausible(ob, obj, cfg):
            tracked, tracked_d, tracked_label = obj.id, d, obj.label
        if d > cfg.search_radius:
            continue                    # looked up for the track only (track_radius)
        if cfg.max_size_ratio > 0 and ob.keys.size > cfg.max_size_ratio * obj.keys.size:
            # too small a part of the view to match it; of the view's label and inside it,
            # a fragment of what the view saw (fused with the match, fusion_refusal checks)
            if same_label and cfg.fuse_fragments:
                if grown is None:           # the view grown by the tolerance, once
                    grown = ob_grown if ob_grown is not None \
                        else occupancy.dilate_keys(ob.keys, cfg.dice_tolerance)
                if contained_share(obj, grown) >= CONTAINED_SHARE:
                    same.append(obj.id)
            continue
        if same_label or cfg.cross_label_dice == 'local':
            dice = overlap(ob, obj, near, cfg.dice_tolerance, ob_grown)
        else:
            dice = occupancy.dice_keys(ob.keys, obj.keys)
        need = thr if same_label else 2.0 * thr
        if dice > need:
            if same_label:
                same.append(obj.id)
            key = (dice, -d)
            if best_key is None or key > best_key:
                best, best_key, best_label = obj.id, key, obj.label
    if tracked is not None:
        best, best_label = tracked, tracked_label
    if best is None or not cfg.fuse_fragments or best_label != ob.label:
        return best, []
    return best, [oid for oid in same if oid != best]


def view_cells(ob: Observation, cfg: WorldConfig
               ) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(``near``, ``ob_grown``) of :func:`overlap` for the observation under ``cfg``: its cells
    dilated by ``dice_neighbourhood`` (None with ``dice_mode: global``) and by
    ``dice_tolerance`` (None unless ``symmetric_dice`` with ``dice_mode: local``), sorted
    unique keys. Computed once per observation (kept in :attr:`Observation.view_cells`; an
    observation is prepared for one world, so for one ``cfg``): :func:`reidentify` and
    :func:`matches_by_dice` share them."""
    if ob.view_cells is None:
        if cfg.dice_mode != 'local':
            ob.view_cells = (None, None)
        else:
            nbhd, tol = cfg.dice_neighbourhood, cfg.dice_tolerance
            ob_grown = occupancy.dilate_keys(ob.keys, tol) if cfg.symmetric_dice else None
            # Chebyshev dilations compose: the neighbourhood grows on from the tolerance's
            near = occupancy.dilate_keys(ob_grown, nbhd - tol) \
                if ob_grown is not None and nbhd >= tol else occupancy.dilate_keys(ob.keys, nbhd)
            ob.view_cells = (near, ob_grown)
    return ob.view_cells


def matches_by_dice(ob: Observation, obj: MappedObject, cfg: WorldConfig) -> bool:
    """True when the static observation matches the object of its own label by the Dice of
    :func:`reidentify` (above ``dice_threshold``, within ``max_size_ratio``), whatever the
    track IDs say: the view lies on the object."""
    if obj.label != ob.label or obj.dynamic:
        return False
    if cfg.max_size_ratio > 0 and ob.keys.size > cfg.max_size_ratio * obj.keys.size:
        return False
    near, ob_grown = view_cells(ob, cfg)
    return overlap(ob, obj, near, cfg.dice_tolerance, ob_grown) > cfg.dice_threshold


def fusion_refusal(keep: MappedObject, gone: MappedObject, cfg: WorldConfig) -> Optional[str]:
    """Why the fragment ``gone`` must not be fused into ``keep`` (which already holds the view
    that matched both), or None to fuse.

    - ``keep_apart_coobserved``: the two were seen as separate detections in one frame
      (:attr:`MappedObject.apart`): the detector told them apart, so they are two objects;
    - ``size_prior``: their union would be longer than the class allows (measured along
      ``keep``'s box axes over ``gone``'s box corners): one chair is not 2 m long;
    - ``fuse_requires_contact``: ``gone``'s cells and ``keep``'s (with the view) are not one
      connected piece of ``dice_cell`` cells (:func:`semantic_mapping.world.support.components`):
      fragments of one object touch, two chairs with a gap between them do not, even when one
      view reached both (its two parts are separate there too).
    """
    if cfg.keep_apart_coobserved and (gone.id in keep.apart or keep.id in gone.apart):
        return 'seen apart in one frame'
    limit = cfg.max_size(keep.label)
    if not math.isinf(limit) and \
            prior.union_extent(keep.box, prior.box_corners(gone.box)).max() > limit + prior.EPS:
        return 'the union would be longer than %g m' % limit
    if cfg.fuse_requires_contact:
        cells = np.union1d(keep.keys, gone.keys)
        lab = support.components(cells)
        a = lab[np.searchsorted(cells, keep.keys)]
        b = lab[np.searchsorted(cells, gone.keys)]
        if np.bincount(a).argmax() != np.bincount(b).argmax():
            return 'they do not touch'
    return None


def match_dynamic(ob: Observation, candidates: Sequence[Candidate],
                  objects: Iterable[MappedObject], taken: AbstractSet[int]) -> Optional[int]:
    """The dynamic object a dynamic observation replaces, or None for a new object.

    Args:
        ob: a dynamic observation.
        candidates: the objects within ``search_radius`` of its centroid.
        objects: every object of the map, in map order (the track ID is followed anywhere:
            a person may have walked farther than ``search_radius``).
        taken: IDs already replaced by another observation of this frame (skipped).

    Returns:
        The ID of the first dynamic object (map order) of the observation's label whose latest
        track ID is the observation's (when it is tracked), else of the nearest dynamic
        candidate of that label (ties: the lowest ID).
    """
    tid = ob.track_id
    if tid >= 0:
        for obj in objects:
            if obj.dynamic and obj.id not in taken and obj.track_id == tid \
                    and obj.label == ob.label:
                return obj.id
    same = [(d, obj.id) for obj, d in candidates
            if obj.id not in taken and obj.dynamic and obj.label == ob.label]
    return min(same)[1] if same else None
