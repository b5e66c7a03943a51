"""Same-label duplicates found at clean-up (``fuse_duplicates``; ROS-free).

A view fuses the fragments it matches (:func:`~semantic_mapping.world.reid.reidentify`,
``fuse_fragments``), but two pieces of one object that no single view matched both of stay
two: the first view of a chair shows its seat, the camera turns away for longer than
``track_gap``, and the next view shows its back, which shares too few cells with the seat to
match it, so it starts a second object beside the first, and later views each match one of
the two. :func:`duplicate_pairs` finds such pairs among the confirmed static objects of one
label: their clouds touch, their union still fits the class's size prior and they were never
seen as separate detections in one frame -- the checks of
:func:`~semantic_mapping.world.reid.fusion_refusal`, which a fusion through a view must pass
too. The world model fuses each pair as it fuses fragments
(:meth:`~semantic_mapping.world.objects.MappedObject.absorb`).
"""

from __future__ import annotations

import math
from typing import List, Mapping, Tuple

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


def duplicate_pairs(objects: Mapping[int, MappedObject], index: CentroidIndex,
                    cfg: WorldConfig, since: float) -> List[Tuple[int, int]]:
    """Pairs of objects that are one object, to be fused.

    Args:
        objects: the map, ID -> object (every ID in ``index``).
        index: the centroid index over ``objects``.
        cfg: ``search_radius``, the size prior (``size_prior``, ``class_max_size``,
            ``default_max_size``), ``keep_apart_coobserved`` and ``fuse_requires_contact``
            are used.
        since: seconds; only pairs with an object seen at or after this stamp are looked at
            (the others were looked at before and have not changed since).

    Returns:
        (keep ID, gone ID) pairs, :func:`keeper` order, sorted by (keep, gone); an ID may be
        in several pairs (three pieces of one table). Both objects are :func:`eligible`, of
        one label, and :func:`~semantic_mapping.world.reid.fusion_refusal` has no objection:
        not seen apart in one frame, their union no longer than the class allows, their cells
        one 26-connected piece (with ``fuse_requires_contact``).
    """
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
            if reid.fusion_refusal(keep, gone, cfg) is None:
                pairs.add((keep.id, gone.id))
    return sorted(pairs)
