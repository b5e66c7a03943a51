"""Plain-sense checks of a map against its annotation, beside the thesis's scores.

mAP and mLP say how well map clouds overlap annotated clouds; they do not say that a cup's box
is a metre long or that a chair sits on the wall behind it. These checks do, in the terms a
user would state them:

- **size**: no confirmed object's box is longer (its longest side) than its class allows;
- **count**: a class that the room holds once (``one_object_classes``) appears once;
- **place**: each annotated object of a placed class has exactly one confirmed map object of
  its class whose box centre lies within ``tolerance`` metres (horizontally) of the annotated
  centre, and no two annotations claim the same map object.

Contract: centres and sizes in metres in the map frame, z up; only confirmed objects count.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Mapping, Sequence

import numpy as np

from semantic_mapping.eval.evaluate import Prediction
from semantic_mapping.eval.labelcloud import LabelBox


@dataclasses.dataclass
class SanityRules:
    """What the checks demand.

    Attributes:
        max_box_length: class -> the longest box side it may have, metres.
        one_object_classes: classes the scene holds exactly once.
        placed_classes: class -> horizontal tolerance, metres, between each annotated object's
            centre and its map object's box centre.
    """

    max_box_length: Dict[str, float] = dataclasses.field(default_factory=dict)
    one_object_classes: List[str] = dataclasses.field(default_factory=list)
    placed_classes: Dict[str, float] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Mapping) -> 'SanityRules':
        """From a clip description (``data/<clip>/clip.json``'s keys of the same names)."""
        return cls({str(k): float(v) for k, v in d.get('max_box_length', {}).items()},
                   [str(c) for c in d.get('one_object_classes', [])],
                   {str(k): float(v) for k, v in d.get('placed_classes', {}).items()})


@dataclasses.dataclass
class Check:
    """One check's outcome: ``name`` (e.g. ``size cup``), ``ok`` and a ``detail`` line."""

    name: str
    ok: bool
    detail: str


def _centre(p: Prediction) -> np.ndarray:
    """(3,) float64: the box centre when there is a box, else the cloud's mean."""
    if p.box is not None:
        return np.asarray(p.box.center, dtype=np.float64).reshape(3)
    return np.asarray(p.points, dtype=np.float64).reshape(-1, 3).mean(axis=0)


def _length(p: Prediction) -> float:
    """The longest side of the box (or of the cloud's axis-aligned extent), metres."""
    if p.box is not None:
        return float(np.max(p.box.extent))
    pts = np.asarray(p.points, dtype=np.float64).reshape(-1, 3)
    return float(np.max(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0


def sanity_checks(predictions: Sequence[Prediction], annotations: Sequence[LabelBox],
                  rules: SanityRules) -> List[Check]:
    """The size, count and place checks of ``rules`` on the confirmed ``predictions``."""
    confirmed = [p for p in predictions if p.confirmed]
    out: List[Check] = []
    for label in sorted(rules.max_box_length):
        limit = rules.max_box_length[label]
        objs = [p for p in confirmed if p.label == label]
        too_long = ['#%d %.2f m' % (p.id, _length(p)) for p in objs if _length(p) > limit]
        out.append(Check('size %s' % label, not too_long,
                         '%d objects, longest %s (limit %.2f m)%s'
                         % (len(objs), '%.2f m' % max(_length(p) for p in objs) if objs else '-',
                            limit, ': too long ' + ', '.join(too_long) if too_long else '')))
    for label in rules.one_object_classes:
        objs = [p for p in confirmed if p.label == label]
        sizes = ', '.join('#%d %s m' % (p.id, ' x '.join('%.2f' % s for s in
                                                          sorted(p.box.extent, reverse=True)))
                          for p in objs if p.box is not None)
        out.append(Check('count %s' % label, len(objs) == 1,
                         '%d confirmed (want 1)%s' % (len(objs), ': ' + sizes if sizes else '')))
    for label, tol in sorted(rules.placed_classes.items()):
        gts = [b for b in annotations if b.label == label]
        objs = [p for p in confirmed if p.label == label]
        claimed: Dict[int, int] = {}
        lines, ok = [], True
        for i, b in enumerate(gts):
            d = [float(np.linalg.norm(_centre(p)[:2] - b.centroid[:2])) for p in objs]
            near = [p.id for p, di in zip(objs, d) if di <= tol]
            best = min(d) if d else float('inf')
            if len(near) != 1:
                ok = False
            for pid in near:
                claimed[pid] = claimed.get(pid, 0) + 1
            lines.append('(%.2f, %.2f): %d within %.2f m, nearest %.2f m'
                         % (b.centroid[0], b.centroid[1], len(near), tol, best))
        shared = [pid for pid, n in claimed.items() if n > 1]
        if shared:
            ok = False
            lines.append('map objects claimed by several annotations: %s'
                         % ', '.join('#%d' % s for s in shared))
        out.append(Check('place %s' % label, ok and bool(gts), '; '.join(lines) or 'none annotated'))
    return out
