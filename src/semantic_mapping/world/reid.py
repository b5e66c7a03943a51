"""Re-identification: which stored object an observation is of (thesis Algorithm 3; ROS-free).

The rules that decide a match live here and only here:

- :func:`reidentify` for static classes: among the candidates (objects with a centroid within
  ``search_radius``, from :class:`~semantic_mapping.world.index.CentroidIndex`), the one the
  tracker followed (``track_gap``), else the one with the highest Dice (:func:`overlap`) above
  ``dice_threshold`` (same label) or twice it (another label).
- :func:`match_dynamic` for dynamic classes: the object of that label with the same track ID,
  else the nearest candidate of that label.

Candidates are ``(object, distance)`` pairs, distance in metres between the centroids, in map
order. The functions only read; the world model applies what they decide.
"""

from __future__ import annotations

import math
from typing import AbstractSet, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.objects import MappedObject
from semantic_mapping.world.observation import Observation

#: An object near an observation and the distance between their centroids, metres.
Candidate = Tuple[MappedObject, float]


def overlap(ob: Observation, obj: MappedObject, near: Optional[np.ndarray],
            tolerance: int) -> float:
    """The Dice of Algorithm 3 between an observation and an object, 0..1.

    Args:
        ob, obj: their ``keys`` (sorted unique ``dice_cell`` keys) are compared.
        near: ``dice_mode: local``: the observation's cells dilated by ``dice_neighbourhood``
            (sorted unique keys); None = ``dice_mode: global``.
        tolerance: ``dice_tolerance`` cells (``local`` only).

    ``global``: the plain Dice of the two occupancy grids (thesis). ``local``: the Dice between
    the observation and the part of the object within ``near``, an observation cell counting
    as shared when an object cell lies within ``tolerance`` cells (at most 1.0). A partial
    view of a large, reconstructed object then scores by how well it fits where it was seen,
    not by how much of the object it covers; separate objects still share no cells.
    """
    if near is None:
        return occupancy.dice_keys(ob.keys, obj.keys)
    part = obj.keys[occupancy.contains(near, obj.keys)]
    if part.size == 0:
        return 0.0
    grown = occupancy.dilate_keys(part, tolerance) if tolerance > 0 else part
    shared = int(np.count_nonzero(occupancy.contains(grown, ob.keys)))
    return min(1.0, 2.0 * shared / (ob.keys.size + part.size))


def reidentify(ob: Observation, candidates: Sequence[Candidate],
               cfg: WorldConfig) -> Tuple[Optional[int], List[int]]:
    """Algorithm 3 with the best candidate, for a static observation.

    Args:
        ob: a static observation.
        candidates: the objects within ``search_radius`` of its centroid (map order); dynamic
            ones are skipped.
        cfg: ``dice_threshold``, ``dice_mode``, ``dice_neighbourhood``, ``dice_tolerance``,
            ``track_gap`` and ``fuse_fragments`` are used.

    Returns:
        (the ID of the static object the observation belongs to, or None for a new object;
        the IDs of the other static objects of the observation's label that it matches too:
        fragments of one object that this view connects, to be fused; empty unless
        ``fuse_fragments`` and the match has the observation's label).

    With ``track_gap`` > 0, the object whose latest track ID is the observation's (same label,
    seen at most ``track_gap`` seconds before; the nearest such) is the match: the tracker
    followed it in the image, also where the new view shares no cells with the old ones (the
    other side of a chair). Otherwise the static object with the highest Dice above the
    label-dependent threshold (ties: the nearest).
    """
    if not candidates:
        return None, []
    thr = cfg.dice_threshold
    near = occupancy.dilate_keys(ob.keys, cfg.dice_neighbourhood) \
        if cfg.dice_mode == 'local' else None
    best, best_key, best_label = None, None, ''
    tracked, tracked_d, tracked_label = None, math.inf, ''
    same: List[int] = []
    tid = ob.track_id
    for obj, d in candidates:
        if obj.dynamic:
            continue
        if cfg.track_gap > 0 and tid >= 0 and obj.track_id == tid \
                and obj.label == ob.label and ob.stamp - obj.last_seen <= cfg.track_gap \
                and d < tracked_d:
            tracked, tracked_d, tracked_label = obj.id, d, obj.label
        dice = overlap(ob, obj, near, cfg.dice_tolerance)
        need = thr if obj.label == ob.label else 2.0 * thr
        if dice > need:
            if obj.label == ob.label:
                same.append(obj.id)
            key = (dice, -d)
            if best_key is None or key > best_key:
                best, best_key, best_label = obj.id, key, obj.label
    if tracked is not None:
        best, best_label = tracked, tracked_label
    if best is None or not cfg.fuse_fragments or best_label != ob.label:
        return best, []
    return best, [oid for oid in same if oid != best]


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
