"""A second visit of a simulated room (issue #16): some objects removed, some moved, one hidden.

:func:`second_visit` takes a :class:`~semantic_mapping.sim.scene.Scene` and returns the scene of
a later visit, chosen by a seed (same scene and settings, same visit):

- ``remove`` objects taken away;
- ``move`` objects carried elsewhere in the room (same yaw; the new place is free, off the
  robot's path, and shares no space with the old one: the old and new boxes do not overlap);
- with ``hide``, one more object closed in by a new crate (four walls, open top, taller than the
  camera: no detector class, part of the room's structure): hidden for the whole visit.

Only floor objects that nothing stands on are chosen (a table with cups stays), and, given
the second visit's camera path (:class:`ViewTimes`), only objects (and new places) in view for
at least ``min_seen`` seconds (a change the robot cannot see is no test). Objects keep
their instance index (ground truth and masks name them as before). The choices are returned as
a :class:`Revisit` (written beside the ground truth as ``changes.json`` by ``make_sim_bag``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from semantic_mapping.sim import shapes
from semantic_mapping.sim.scene import Scene, SceneObject, _Builder, obb_overlap
from semantic_mapping.types import OrientedBox

#: labels that may be removed, moved or hidden (floor objects)
MOVABLE = ('chair', 'potted plant', 'bench', 'couch', 'tv')


@dataclasses.dataclass
class RevisitConfig:
    """What changes between the visits.

    Attributes:
        remove: objects taken away.
        move: objects carried elsewhere.
        hide: one more object closed in by a new crate.
        seed: the choices' seed.
        min_move: a moved object's centre moves at least this far, metres.
        min_seen: with the view times given, only objects whose box centre is in view (in the
            image, 0.3 to 5 m ahead) for at least this many seconds of the visit change.
    """

    remove: int = 2
    move: int = 2
    hide: bool = True
    seed: int = 1
    min_move: float = 1.0
    min_seen: float = 3.0

    def __post_init__(self) -> None:
        if self.remove < 0 or self.move < 0:
            raise ValueError('remove and move must be >= 0, got %r and %r'
                             % (self.remove, self.move))
        if not self.min_move >= 0.0:
            raise ValueError('min_move must be >= 0 metres, got %r' % (self.min_move,))


@dataclasses.dataclass
class Revisit:
    """The changes of one second visit (instance indices of the first visit's scene).

    Attributes:
        removed: objects taken away.
        moved: index -> (dx, dy) metres it was carried by.
        hidden: the object closed in by the crate (0 = none); ``crate``: the crate's box.
        unseen: objects whose box centre is never in view on the visit's path (given the
            path: :class:`ViewTimes`), ascending.
    """

    removed: List[int] = dataclasses.field(default_factory=list)
    moved: Dict[int, Tuple[float, float]] = dataclasses.field(default_factory=dict)
    hidden: int = 0
    crate: Optional[OrientedBox] = None
    unseen: List[int] = dataclasses.field(default_factory=list)

    def to_dict(self) -> Dict[str, object]:
        """The JSON form (``changes.json``)."""
        return {'removed': list(self.removed),
                'moved': {str(k): [float(v[0]), float(v[1])] for k, v in self.moved.items()},
                'hidden': int(self.hidden), 'unseen': list(self.unseen),
                'crate': None if self.crate is None else {
                    'center': [float(v) for v in self.crate.center],
                    'extent': [float(v) for v in self.crate.extent]}}


class ViewTimes:
    """How long points are in view of a simulator's camera over a visit's frames (in the image,
    0.3 to 5 m in front; occlusion not tested): only the trajectory is used.

    Args:
        sim: a :class:`~semantic_mapping.sim.simulator.Simulator`.
        n_frames: the visit's frames 0 .. n_frames - 1.
    """

    def __init__(self, sim, n_frames: int):
        self.K = sim.intrinsics
        self.rate = float(sim.cfg.rate)
        self.poses = [sim.trajectory.T_map_camera(sim.time_of(i)) for i in range(int(n_frames))]

    def seconds(self, points: np.ndarray) -> np.ndarray:
        """(N,) float64 seconds each of (N, 3) ``points`` (metres, map frame) is in view."""
        K = self.K
        c = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        frames = np.zeros(c.shape[0], dtype=np.int64)
        for T in self.poses:
            p = (c - T[:3, 3]) @ T[:3, :3]
            z = p[:, 2]
            zs = np.where(z > 0, z, 1.0)
            u = K.fx * p[:, 0] / zs + K.cx
            v = K.fy * p[:, 1] / zs + K.cy
            frames += (z > 0.3) & (z < 5.0) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
        return frames / self.rate


def _candidates(scene: Scene, views: Optional[ViewTimes],
                min_seen: float) -> List[SceneObject]:
    """Floor objects of :data:`MOVABLE` labels that nothing stands on (and, with ``views``, in
    view for ``min_seen`` seconds), by index."""
    carrying = {o.support for o in scene.objects}
    out = [o for o in scene.objects
           if o.support == 0 and o.index not in carrying and o.label in MOVABLE]
    if views is not None and out:
        t = views.seconds(np.array([o.box.center for o in out]))
        out = [o for o, s in zip(out, t.tolist()) if s >= min_seen]
    return out


def _shifted(o: SceneObject, dx: float, dy: float) -> SceneObject:
    T = np.eye(4)
    T[:2, 3] = (dx, dy)
    box = OrientedBox(center=o.box.center + np.array([dx, dy, 0.0]), R=o.box.R.copy(),
                      extent=o.box.extent.copy())
    return dataclasses.replace(o, mesh=o.mesh.transformed(T), box=box)


def _crate(o: SceneObject, gap: float = 0.12, wall: float = 0.04,
           height: float = 1.9) -> Tuple[shapes.Mesh, OrientedBox]:
    """Four walls around ``o``'s axis-aligned footprint (``gap`` metres from it), ``height``
    tall: the mesh and its box."""
    v = o.mesh.vertices
    lo, hi = v[:, :2].min(axis=0) - gap, v[:, :2].max(axis=0) + gap
    cx, cy = 0.5 * (lo + hi)
    sx, sy = hi - lo
    grey = (0.55, 0.5, 0.42)
    parts = [shapes.box((sx + 2 * wall, wall, height), (cx, lo[1] - wall / 2, height / 2), grey),
             shapes.box((sx + 2 * wall, wall, height), (cx, hi[1] + wall / 2, height / 2), grey),
             shapes.box((wall, sy, height), (lo[0] - wall / 2, cy, height / 2), grey),
             shapes.box((wall, sy, height), (hi[0] + wall / 2, cy, height / 2), grey)]
    box = OrientedBox(center=np.array([cx, cy, height / 2]), R=np.eye(3),
                      extent=np.array([sx + 2 * wall, sy + 2 * wall, height]))
    return shapes.Mesh.concat(parts), box


def second_visit(scene: Scene, cfg: RevisitConfig,
                 views: Optional[ViewTimes] = None) -> Tuple[Scene, Revisit]:
    """The scene of a later visit and what changed (see the module docstring); ``views``: the
    visit's camera path (:class:`ViewTimes`): objects that change, and the new places of moved
    ones, are in view for ``min_seen`` seconds of it; None = anywhere.

    Raises:
        ValueError: the scene has too few candidate objects, or no free place for a move.
    """
    rng = np.random.default_rng([int(cfg.seed), 0x2E515])
    cands = _candidates(scene, views, cfg.min_seen)
    need = cfg.remove + cfg.move + (1 if cfg.hide else 0)
    if len(cands) < need:
        raise ValueError('scene %r has %d objects that can change (%s on the floor, nothing on '
                         'them, in view long enough); %d asked for'
                         % (scene.name, len(cands), ', '.join(MOVABLE),
                                                  need))
    order = [cands[int(i)] for i in rng.permutation(len(cands))]
    rev = Revisit()
    half = scene.half_size
    if cfg.hide:
        path = _Builder(rng, half, scene.path_axes)
        for o in list(order):
            mesh, box = _crate(o)
            if (np.abs(mesh.vertices[:, 0]) < half[0]).all() \
                    and (np.abs(mesh.vertices[:, 1]) < half[1]).all() \
                    and path._path_ok(dataclasses.replace(o, box=box)) \
                    and not any(obb_overlap(box, p.box) for p in scene.objects
                                if p.index != o.index):
                rev.hidden, rev.crate = o.index, box
                order.remove(o)
                break
        if not rev.hidden:
            raise ValueError('no object of scene %r can be closed in by a crate' % scene.name)
    rev.removed = sorted(o.index for o in order[:cfg.remove])
    kept = {o.index: o for o in scene.objects if o.index not in rev.removed}
    for o in order[cfg.remove:cfg.remove + cfg.move]:
        b = _Builder(rng, half, scene.path_axes)
        b.objects = [p for i, p in kept.items() if i != o.index]
        if rev.crate is not None:
            b.objects.append(dataclasses.replace(o, index=-1, box=rev.crate))
        for _ in range(400):
            x = float(rng.uniform(-half[0], half[0]))
            y = float(rng.uniform(-half[1], half[1]))
            dx, dy = x - o.box.center[0], y - o.box.center[1]
            if math.hypot(dx, dy) < cfg.min_move:
                continue
            moved = _shifted(o, dx, dy)
            if b.fits(moved) and not obb_overlap(moved.box, o.box) and (
                    views is None or views.seconds(moved.box.center)[0] >= cfg.min_seen):
                kept[o.index] = moved
                rev.moved[o.index] = (dx, dy)
                break
        else:
            raise ValueError('no free place to move %s #%d to' % (o.label, o.index))
    structure = scene.structure
    if rev.crate is not None:
        structure = shapes.Mesh.concat([structure, _crate(scene.by_index()[rev.hidden])[0]])
    out = dataclasses.replace(scene, objects=[kept[i] for i in sorted(kept)], structure=structure)
    if views is not None:
        t = views.seconds(np.array([o.box.center for o in out.objects]))
        rev.unseen = [o.index for o, sec in zip(out.objects, t.tolist()) if sec == 0.0]
    return out, rev
