"""The acceptance check of a second visit (issue #16; ROS-free).

Given the map after the first visit, the map after the second (``offline_mapper --load``), and
the simulator's ground truth of both visits (``<bag>_gt/objects.json``; the second visit's
``changes.json`` from ``make_sim_bag --second-visit``), :func:`check_revisit` says whether

- no removed object is left (no map object of its label on its old box);
- each moved object is in the map exactly once, at its new place, and not at the old one;
- every confirmed map object that stood on an untouched object after the first visit is still
  there under the same ID (the hidden one and those the second visit never saw included);
- no object of the second visit is in the map twice (more than the first map had).

A map object *stands on* a ground-truth object of its label when at least ``min_share`` of its
points lie in that object's box grown by ``margin`` metres (the object holding most of them).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Dict, List, Sequence, Tuple

import numpy as np

from semantic_mapping.types import OrientedBox
from semantic_mapping.world.persistence import load_map


@dataclasses.dataclass
class TruthObject:
    """One simulator object of a visit: instance ``index``, ``label``, its ``box`` and
    ``n_points`` (its visible points in that visit: 0 = never seen)."""

    index: int
    label: str
    box: OrientedBox
    n_points: int


def read_truth(gt_dir: str) -> Dict[int, TruthObject]:
    """The objects of ``<gt_dir>/objects.json`` (make_sim_bag), by instance index."""
    with open(os.path.join(gt_dir, 'objects.json'), encoding='utf-8') as f:
        doc = json.load(f)
    out = {}
    for o in doc['objects']:
        a = math.radians(float(o['yaw_deg']))
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                      [0.0, 0.0, 1.0]])
        out[int(o['index'])] = TruthObject(
            index=int(o['index']), label=str(o['label']),
            box=OrientedBox(np.asarray(o['center'], float), R, np.asarray(o['extent'], float)),
            n_points=int(o['n_points']))
    return out


def _inside(points: np.ndarray, box: OrientedBox, margin: float) -> np.ndarray:
    local = (np.asarray(points, np.float64) - box.center) @ box.R
    return (np.abs(local) <= 0.5 * box.extent + margin).all(axis=1)


def assign(objects: Sequence, truth: Dict[int, TruthObject], margin: float = 0.05,
           min_share: float = 0.3) -> Dict[int, int]:
    """Map object ID -> the instance index of the truth object of its label it stands on
    (see the module docstring); objects on none are left out."""
    out = {}
    for o in objects:
        best, best_share = 0, min_share
        for t in truth.values():
            if t.label != o.label or len(o.points) == 0:
                continue
            share = float(_inside(o.points, t.box, margin).mean())
            if share >= best_share:
                best, best_share = t.index, share
        if best:
            out[int(o.id)] = best
    return out


@dataclasses.dataclass
class RevisitReport:
    """What :func:`check_revisit` found; ``ok`` when every list of failures is empty.

    Attributes:
        removed_left: (instance, map IDs) of removed objects still in the map.
        moved_wrong: (instance, map IDs at the new place, map IDs at the old place) of moved
            objects not exactly once at the new place and none at the old.
        lost: (map ID, instance) of untouched objects' map IDs that are gone or renamed.
        duplicates: (instance, map IDs) of second-visit objects more often in the map than
            in the first map.
        kept_hidden, kept_unseen: the map IDs of the crate-hidden object and of objects
            outside the second path (``changes.json`` ``unseen``: their centre never in view)
            that are still there (``hidden_ids``, ``unseen_ids``: all of them in the first
            map).
    """

    removed_left: List[Tuple[int, List[int]]] = dataclasses.field(default_factory=list)
    moved_wrong: List[Tuple[int, List[int], List[int]]] = dataclasses.field(default_factory=list)
    lost: List[Tuple[int, int]] = dataclasses.field(default_factory=list)
    duplicates: List[Tuple[int, List[int]]] = dataclasses.field(default_factory=list)
    hidden_ids: List[int] = dataclasses.field(default_factory=list)
    kept_hidden: List[int] = dataclasses.field(default_factory=list)
    unseen_ids: List[int] = dataclasses.field(default_factory=list)
    kept_unseen: List[int] = dataclasses.field(default_factory=list)

    @property
    def ok(self) -> bool:
        """No failure, and the hidden and unseen objects kept."""
        return not (self.removed_left or self.moved_wrong or self.lost or self.duplicates) \
            and self.kept_hidden == self.hidden_ids and self.kept_unseen == self.unseen_ids

    def lines(self) -> List[str]:
        """A human-readable account, one finding per line."""
        out = ['removed objects left: %s' % (self.removed_left or 'none'),
               'moved objects not once at the new place: %s' % (self.moved_wrong or 'none'),
               'untouched objects lost or renamed: %s' % (self.lost or 'none'),
               'duplicates: %s' % (self.duplicates or 'none'),
               'hidden by the crate: kept %s of %s' % (self.kept_hidden, self.hidden_ids),
               'outside the second path: kept %s of %s' % (self.kept_unseen, self.unseen_ids),
               'ok' if self.ok else 'FAILED']
        return out


def truth_of_scene(scene) -> Dict[int, TruthObject]:
    """The objects of a :class:`~semantic_mapping.sim.scene.Scene` as truth (``n_points`` -1:
    not known)."""
    return {o.index: TruthObject(o.index, o.label, o.box, -1) for o in scene.objects}


def check_revisit(first_map: str, second_map: str, first_gt: str,
                  second_gt: str) -> RevisitReport:
    """The acceptance check (module docstring) of the maps after each visit against the
    ground-truth folders of both visits (``second_gt`` holds ``changes.json``)."""
    with open(os.path.join(second_gt, 'changes.json'), encoding='utf-8') as f:
        changes = json.load(f)
    return check_maps(load_map(first_map), load_map(second_map), read_truth(first_gt),
                      read_truth(second_gt), changes)


def check_maps(m1: Sequence, m2: Sequence, t1: Dict[int, TruthObject],
               t2: Dict[int, TruthObject], changes: Dict) -> RevisitReport:
    """:func:`check_revisit` on loaded maps (MappedObject lists), the truth of both visits and
    the changes (``Revisit.to_dict()``'s form)."""
    removed = set(int(i) for i in changes['removed'])
    moved = set(int(i) for i in changes['moved'])
    hidden = int(changes.get('hidden') or 0)
    # the first map's confirmed objects (unconfirmed ones follow the clean-up rule)
    a1 = assign([o for o in m1 if o.confirmed], t1)
    old_boxes = {i: t for i, t in t1.items() if i in removed | moved}
    a2_old = assign(m2, old_boxes)
    a2 = assign(m2, t2)
    ids2 = {int(o.id) for o in m2}
    rep = RevisitReport()
    for i in sorted(removed):
        left = sorted(oid for oid, k in a2_old.items() if k == i)
        if left:
            rep.removed_left.append((i, left))
    for i in sorted(moved):
        new = sorted(oid for oid, k in a2.items() if k == i)
        old = sorted(oid for oid, k in a2_old.items() if k == i)
        if len(new) != 1 or old:
            rep.moved_wrong.append((i, new, old))
    for oid, i in sorted(a1.items()):
        if i in removed or i in moved:
            continue
        if oid not in ids2 or a2.get(oid) != i:
            rep.lost.append((oid, i))
    count1: Dict[int, int] = {}
    for i in a1.values():
        count1[i] = count1.get(i, 0) + 1
    by2: Dict[int, List[int]] = {}
    for oid, i in a2.items():
        by2.setdefault(i, []).append(oid)
    for i, oids in sorted(by2.items()):
        if len(oids) > max(1, count1.get(i, 0) if i not in moved else 1):
            rep.duplicates.append((i, sorted(oids)))
    rep.hidden_ids = sorted(oid for oid, i in a1.items() if i == hidden)
    rep.kept_hidden = sorted(oid for oid in rep.hidden_ids if oid in ids2)
    # outside the second path: never in view on it (make_sim_bag's list), else no point seen
    unseen = set(int(i) for i in changes['unseen']) if 'unseen' in changes \
        else {i for i, t in t2.items() if t.n_points == 0 and i != hidden}
    rep.unseen_ids = sorted(oid for oid, i in a1.items() if i in unseen)
    rep.kept_unseen = sorted(oid for oid in rep.unseen_ids if oid in ids2)
    return rep
