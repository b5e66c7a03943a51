"""Same-label duplicates found at clean-up (``fuse_duplicates``; ROS-free).

A view fuses the fragments it matches (:func:`~semantic_mapping.world.reid.reidentify`,
``fuse_fragments``), but two pieces of one object that no single view matched both of stay
two: the first view of a chair shows its seat, the camera turns away for longer than
``track_gap``, and the next view shows its back, which shares too few cells with the seat to
match it, so it starts a second object beside the first, and later views each match one of
the two. :func:`duplicate_pairs` finds such pairs among the confirmed static objects of one
label (:func:`refusal`): their clouds touch, their union still fits the class's size prior and
they were never seen as separate detections in one frame. The world model fuses each pair as
it fuses fragments (:meth:`~semantic_mapping.world.objects.MappedObject.absorb`).

Touching is any cell of one within a cell (26-neighbourhood of ``dice_cell`` cells) of the
other's, not the contact check of a fusion through a view (``fuse_requires_contact``: the
largest connected pieces of the two are one). A table's cloud comes in pieces (its top and
legs apart at 5 cm cells): on the simulator's building (36 lab rooms) every one of the 14
same-label duplicates was a dining table's second object touching the first by 11 to 95 cells,
even sharing 2 to 32 cells with it, whose largest piece was joined to a small piece of the
first (a leg) and not to its top, so views that matched both were refused the fusion.
"""

from __future__ import annotations

import dataclasses
import math
from typing import List, Mapping, Optional, Tuple

from semantic_mapping import occupancy
from semantic_mapping.world import reid
from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.index import CentroidIndex
from semantic_mapping.world.objects import MappedObject


def eligible(obj: MappedObject) -> bool:
    """True for a confirmed static object with a label (only those are fused at clean-up)."""
    return bool(obj.confirmed and not obj.dynamic and obj.label)


def keeper(a: MappedObject, b: MappedObject) -> Tuple[MappedObject, MappedObject]:
    """(the one that absorbs, the one fused away) of two objects: the one seen in more frames
    absorbs, ties go to the lower ID (the rule of the fusions through a view)."""
    if (b.n_detections, -b.id) > (a.n_detections, -a.id):
        return b, a
    return a, b


def touching(a: MappedObject, b: MappedObject) -> bool:
    """True when a cell of ``b`` is one of ``a``'s or one of their 26 neighbours (cells of
    ``dice_cell``, the objects' occupancy keys)."""
    if a.keys.size == 0 or b.keys.size == 0:
        return False
    ia, ib = occupancy.unpack_keys(a.keys), occupancy.unpack_keys(b.keys)
    if (ib.min(axis=0) > ia.max(axis=0) + 1).any() or (ia.min(axis=0) > ib.max(axis=0) + 1).any():
        return False                        # their cell ranges are apart: no need to dilate
    small, large = (a, b) if a.keys.size <= b.keys.size else (b, a)
    return bool(occupancy.contains(occupancy.dilate_keys(small.keys, 1), large.keys).any())


def refusal(keep: MappedObject, gone: MappedObject, cfg: WorldConfig,
            loose: Optional[WorldConfig] = None) -> Optional[str]:
    """Why ``gone`` must not be fused into ``keep`` at clean-up, or None to fuse: the checks of
    :func:`~semantic_mapping.world.reid.fusion_refusal` but contact (seen apart in one frame,
    the union longer than the class allows), then not :func:`touching`. ``loose`` is ``cfg``
    with ``fuse_requires_contact`` off (made when not given)."""
    if loose is None:
        loose = dataclasses.replace(cfg, fuse_requires_contact=False)
    why = reid.fusion_refusal(keep, gone, loose)
    if why is None and not touching(keep, gone):
        why = 'they do not touch'
    return why


def duplicate_pairs(objects: Mapping[int, MappedObject], index: CentroidIndex,
                    cfg: WorldConfig, since: float) -> List[Tuple[int, int]]:
    """Pairs of objects that are one object, to be fused.

    Args:
        objects: the map, ID -> object (every ID in ``index``).
        index: the centroid index over ``objects``.
        cfg: ``search_radius``, the size prior (``size_prior``, ``class_max_size``,
            ``default_max_size``) and ``keep_apart_coobserved`` are used.
        since: seconds; only pairs with an object seen at or after this stamp are looked at
            (the others were looked at before and have not changed since).

    Returns:
        (keep ID, gone ID) pairs, :func:`keeper` order, sorted by (keep, gone); an ID may be
        in several pairs (three pieces of one table). Both objects are :func:`eligible`, of
        one label, and :func:`refusal` has no objection: not seen apart in one frame, their
        union no longer than the class allows, :func:`touching`.
    """
    loose = dataclasses.replace(cfg, fuse_requires_contact=False)
    pairs = set()
    for obj in objects.values():
        if obj.last_seen < since or not eligible(obj):
            continue
        # two objects whose union fits the class have their centroids closer than its limit
        limit = cfg.max_size(obj.label)
        radius = limit if math.isfinite(limit) else cfg.search_radius
        ids, _ = index.near(obj.centroid, radius)
        for oid in ids.tolist():
            other = objects[oid]
            if oid == obj.id or other.label != obj.label or not eligible(other):
                continue
            keep, gone = keeper(obj, other)
            if (keep.id, gone.id) in pairs:
                continue
            if refusal(keep, gone, cfg, loose) is None:
                pairs.add((keep.id, gone.id))
    return sorted(pairs)
