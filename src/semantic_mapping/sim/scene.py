"""Indoor scenes of COCO-class objects on a floor with walls, generated from a seed.

The same ``(name, seed)`` gives the same scene bit for bit (one ``numpy`` Generator drives every
choice). Objects stand on the floor or on table tops, 2 mm above their support so that floor
and table points never fall inside an object's box; footprints keep a clearance, so no two
objects' oriented boxes overlap. The free path of the camera trajectory (an ellipse) is kept
clear of objects.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.sim import coco
from semantic_mapping.sim.shapes import BUILDERS, Mesh, box
from semantic_mapping.types import OrientedBox

#: gap between an object and its support surface (m)
LIFT = 0.002


@dataclasses.dataclass
class SceneObject:
    """One object of a scene.

    Attributes:
        index: instance index, 1..999, unique in the scene.
        class_id: COCO class id.
        label: COCO class name.
        mesh: the object's mesh in the world frame (metres).
        box: oriented box (world) enclosing the mesh exactly; yaw-only rotation.
        yaw: rotation about world z, radians.
        support: index of the object it stands on, 0 for the floor.
    """

    index: int
    class_id: int
    label: str
    mesh: Mesh
    box: OrientedBox
    yaw: float
    support: int = 0

    @property
    def instance_value(self) -> int:
        """Its value in the instance image: (class_id + 1) * 1000 + index."""
        return coco.encode_instance(self.class_id, self.index)


@dataclasses.dataclass
class Scene:
    """A room: ``structure`` (floor, walls, ceiling; instance 0) and ``objects``.

    Attributes:
        half_size: (hx, hy) half extents of the room (m), centred on the world origin.
        wall_height: m.
        path_axes: (a, b) semi-axes (m) of the elliptic path the camera base drives on.
    """

    name: str
    seed: int
    objects: List[SceneObject]
    structure: Mesh
    half_size: Tuple[float, float]
    wall_height: float
    path_axes: Tuple[float, float]

    def by_index(self) -> Dict[int, SceneObject]:
        """Instance index -> its object."""
        return {o.index: o for o in self.objects}

    def classes(self) -> List[str]:
        """The class names present, sorted, each once."""
        return sorted({o.label for o in self.objects})


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def obb_overlap(a: OrientedBox, b: OrientedBox, margin: float = 0.0) -> bool:
    """True when two oriented boxes overlap (separating axis test), each grown by ``margin`` m."""
    ea, eb = 0.5 * np.asarray(a.extent) + margin, 0.5 * np.asarray(b.extent) + margin
    Ra, Rb = np.asarray(a.R), np.asarray(b.R)
    d = np.asarray(b.center) - np.asarray(a.center)
    axes = [Ra[:, i] for i in range(3)] + [Rb[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(Ra[:, i], Rb[:, j])
            if np.linalg.norm(c) > 1e-9:
                axes.append(c / np.linalg.norm(c))
    for ax in axes:
        ra = np.sum(ea * np.abs(Ra.T @ ax))
        rb = np.sum(eb * np.abs(Rb.T @ ax))
        if abs(float(d @ ax)) > ra + rb:
            return False
    return True


class _Builder:
    """Places objects without overlap; holds the generator and the running index."""

    def __init__(self, rng: np.random.Generator, half_size: Tuple[float, float],
                 path_axes: Tuple[float, float], clearance: float = 0.04,
                 path_clearance: float = 0.45):
        self.rng = rng
        self.half = half_size
        self.path = path_axes
        self.clearance = clearance
        self.path_clearance = path_clearance
        self.objects: List[SceneObject] = []

    def _make(self, label: str, x: float, y: float, z: float, yaw: float,
              mesh: Optional[Mesh] = None, support: int = 0) -> SceneObject:
        local = mesh if mesh is not None else BUILDERS[label](self.rng)
        lo, hi = local.vertices.min(axis=0), local.vertices.max(axis=0)
        T = np.eye(4)
        T[:3, :3] = _rot_z(yaw)
        T[:3, 3] = (x, y, z + LIFT - lo[2])
        world = local.transformed(T)
        centre = T[:3, :3] @ (0.5 * (lo + hi)) + T[:3, 3]
        obb = OrientedBox(center=centre, R=T[:3, :3].copy(), extent=hi - lo)
        return SceneObject(index=len(self.objects) + 1, class_id=coco.class_id(label), label=label,
                           mesh=world, box=obb, yaw=yaw, support=support)

    def _path_ok(self, obj: SceneObject) -> bool:
        # sample the ellipse and keep the footprint's corners and centre away from it
        a, b = self.path
        t = np.linspace(0.0, 2.0 * math.pi, 180, endpoint=False)
        path = np.stack([a * np.cos(t), b * np.sin(t)], 1)
        e = 0.5 * obj.box.extent
        corners = np.array([[sx * e[0], sy * e[1]] for sx in (-1, 0, 1) for sy in (-1, 0, 1)])
        pts = corners @ obj.box.R[:2, :2].T + obj.box.center[:2]
        dist = np.linalg.norm(pts[:, None, :] - path[None], axis=2).min()
        # also reject footprints that straddle the path (corners on both sides)
        inside = (pts[:, 0] / a) ** 2 + (pts[:, 1] / b) ** 2 < 1.0
        return bool(dist > self.path_clearance and (inside.all() or not inside.any()))

    def _room_ok(self, obj: SceneObject) -> bool:
        v = obj.mesh.vertices
        return bool((np.abs(v[:, 0]) < self.half[0] - 0.02).all()
                    and (np.abs(v[:, 1]) < self.half[1] - 0.02).all())

    def fits(self, obj: SceneObject) -> bool:
        if obj.support == 0 and not (self._room_ok(obj) and self._path_ok(obj)):
            return False
        r = 0.5 * float(np.linalg.norm(obj.box.extent)) + self.clearance
        for o in self.objects:
            if o.index == obj.support:
                continue  # it stands on that one's top, LIFT above its box
            if float(np.linalg.norm(o.box.center - obj.box.center)) > r + 0.5 * float(
                    np.linalg.norm(o.box.extent)):
                continue
            if obb_overlap(obj.box, o.box, 0.5 * self.clearance):
                return False
        return True

    def add(self, obj: SceneObject) -> SceneObject:
        self.objects.append(obj)
        return obj

    def try_floor(self, label: str, x: float, y: float, yaw: float, jitter: float = 0.08,
                  yaw_jitter_deg: float = 8.0, tries: int = 12, mesh_fn=None) -> Optional[SceneObject]:
        """Place ``label`` near (x, y) facing ``yaw``; None when no try fits."""
        for k in range(tries):
            s = 1.0 if k < tries // 2 else 2.0
            dx, dy = s * jitter * (2.0 * self.rng.random(2) - 1.0)
            dyaw = math.radians(yaw_jitter_deg) * (2.0 * self.rng.random() - 1.0)
            mesh = mesh_fn(self.rng) if mesh_fn is not None else None
            obj = self._make(label, x + dx, y + dy, 0.0, yaw + dyaw, mesh)
            if self.fits(obj):
                return self.add(obj)
        return None

    def on_top(self, table: SceneObject, labels: Sequence[str], margin: float = 0.04,
               tries: int = 120) -> List[SceneObject]:
        """Place small objects at random on ``table``'s top surface (its box top), no overlap."""
        out = []
        top = float(table.mesh.vertices[:, 2].max())
        e = 0.5 * table.box.extent
        for label in labels:
            mesh = BUILDERS[label](self.rng)
            lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
            r = 0.5 * float(np.hypot(hi[0] - lo[0], hi[1] - lo[1]))
            for _ in range(tries):
                u = (2.0 * self.rng.random(2) - 1.0) * np.maximum(e[:2] - r - margin, 0.0)
                xy = table.box.R[:2, :2] @ u + table.box.center[:2]
                yaw = table.yaw + 2.0 * math.pi * self.rng.random()
                obj = self._make(label, float(xy[0]), float(xy[1]), top, yaw, mesh,
                                 support=table.index)
                # the rotated footprint must stay on the table top
                v = (obj.mesh.vertices[:, :2] - table.box.center[:2]) @ table.box.R[:2, :2]
                if (np.abs(v) < e[:2] - 0.01).all() and self.fits(obj):
                    out.append(self.add(obj))
                    break
        return out

    def table_with_chairs(self, x: float, y: float, yaw: float, size: Tuple[float, float],
                          chairs_per_side: int, items: Sequence[str]) -> List[SceneObject]:
        from semantic_mapping.sim.shapes import dining_table
        t = self.try_floor('dining table', x, y, yaw, mesh_fn=lambda rng: dining_table(rng, size))
        if t is None:
            return []
        out = [t]
        R = t.box.R[:2, :2]
        hw, hd = 0.5 * t.box.extent[0], 0.5 * t.box.extent[1]
        for side in (-1, 1):
            for k in range(chairs_per_side):
                along = (k - (chairs_per_side - 1) / 2.0) * min(0.62, 2 * hw / max(chairs_per_side, 1))
                p = R @ np.array([along, side * (hd + 0.3)]) + t.box.center[:2]
                # chairs face the table: their front (+x) points toward it, back rest away
                c = self.try_floor('chair', float(p[0]), float(p[1]),
                                   t.yaw + (-side) * math.pi / 2.0, jitter=0.04, yaw_jitter_deg=6.0)
                if c is not None:
                    out.append(c)
        out += self.on_top(t, items)
        return out


def _structure(half: Tuple[float, float], height: float, rng: np.random.Generator) -> Mesh:
    hx, hy = half
    t = 0.1
    floor_c = np.array([0.55, 0.55, 0.52])
    wall_c = np.clip(np.array([0.82, 0.8, 0.74]) + 0.05 * (rng.random(3) - 0.5), 0, 1)
    parts = [box((2 * hx + 2 * t, 2 * hy + 2 * t, t), (0, 0, -t / 2), floor_c),
             box((2 * hx + 2 * t, 2 * hy + 2 * t, t), (0, 0, height + t / 2), (0.9, 0.9, 0.9)),
             box((t, 2 * hy, height), (hx + t / 2, 0, height / 2), wall_c),
             box((t, 2 * hy, height), (-hx - t / 2, 0, height / 2), wall_c * 0.95),
             box((2 * hx, t, height), (0, hy + t / 2, height / 2), wall_c * 0.9),
             box((2 * hx, t, height), (0, -hy - t / 2, height / 2), wall_c * 0.97)]
    return Mesh.concat(parts)


def _lab(rng: np.random.Generator) -> Tuple[_Builder, Tuple[float, float], float]:
    half, path = (4.5, 3.5), (3.0, 2.05)
    b = _Builder(rng, half, path)
    b.table_with_chairs(-1.05, 0.0, 0.0, (1.4, 0.8), 2,
                        ['laptop', 'cup', 'cup', 'bottle', 'book', 'book'])
    b.table_with_chairs(1.25, 0.05, math.pi / 2, (1.2, 0.7), 1,
                        ['laptop', 'keyboard', 'cup', 'bottle', 'book'])
    small = b.try_floor('dining table', 3.85, -1.2, math.pi / 2,
                        mesh_fn=lambda r: __import__('semantic_mapping.sim.shapes', fromlist=['x'])
                        .dining_table(r, (0.9, 0.6)))
    if small is not None:
        b.on_top(small, ['keyboard', 'cup', 'bottle', 'book'])
    b.try_floor('couch', 0.2, 2.98, -math.pi / 2)
    b.try_floor('tv', -0.3, -3.2, math.pi / 2)
    b.try_floor('bench', -3.98, 0.2, 0.0)
    corners = [(-4.0, 3.0), (4.0, 3.0), (-4.0, -3.0), (4.0, -2.95)]
    for k in rng.permutation(4):
        x, y = corners[int(k)]
        b.try_floor('potted plant', x, y, 0.0, jitter=0.1)
    b.try_floor('chair', 1.75, 2.95, -math.pi / 2, jitter=0.1)
    return b, half, 2.6


def _warehouse(rng: np.random.Generator) -> Tuple[_Builder, Tuple[float, float], float]:
    half, path = (12.0, 8.0), (9.0, 5.6)
    b = _Builder(rng, half, path)
    items = ['laptop', 'keyboard', 'cup', 'bottle', 'book', 'cup', 'book']
    for x in (-5.0, -2.5, 0.0, 2.5, 5.0):
        for y in (-2.2, 0.0, 2.2):
            n = 5 + int(rng.integers(0, 3))
            chosen = [items[int(i)] for i in rng.choice(len(items), size=n, replace=False)]
            b.table_with_chairs(x, y, 0.0, (1.3, 0.75), 2, chosen)
    wall_kinds = ['couch', 'bench', 'tv', 'potted plant', 'bench', 'couch']
    for side in (-1, 1):
        for x in np.arange(-10.2, 10.3, 1.7):
            kind = wall_kinds[int(rng.integers(0, len(wall_kinds)))]
            depth = {'couch': 0.45, 'bench': 0.22, 'tv': 0.2, 'potted plant': 0.3}[kind]
            b.try_floor(kind, float(x), side * (half[1] - depth - 0.1), -side * math.pi / 2,
                        jitter=0.05)
    for side in (-1, 1):
        for y in np.arange(-5.0, 5.1, 2.0):
            kind = ['bench', 'potted plant', 'bed'][int(rng.integers(0, 3))]
            depth = {'bench': 0.22, 'potted plant': 0.3, 'bed': 1.05}[kind]
            b.try_floor(kind, side * (half[0] - depth - 0.1), float(y),
                        (math.pi if side > 0 else 0.0), jitter=0.05)
    return b, half, 4.0


SCENES: Dict[str, Callable[[np.random.Generator], Tuple[_Builder, Tuple[float, float], float]]] = {
    'lab': _lab, 'warehouse': _warehouse,
}


def build_scene(name: str, seed: int = 0) -> Scene:
    """The built-in scene ``name`` ('lab': ~30 objects, 'warehouse': >= 150) from ``seed``."""
    if name not in SCENES:
        raise ValueError('unknown scene %r; built-in scenes: %s' % (name, ', '.join(sorted(SCENES))))
    rng = np.random.default_rng([int(seed), 0x5CE7E])
    b, half, height = SCENES[name](rng)
    return Scene(name=name, seed=int(seed), objects=b.objects, structure=_structure(half, height, rng),
                 half_size=half, wall_height=height, path_axes=b.path)


@dataclasses.dataclass
class Building:
    """Rooms on a grid, each a seeded scene of its own (a building-sized map from scenes whose
    instance indices stay within 1..999 each).

    Attributes:
        rooms: the rooms, each a :class:`Scene` in its own frame (centred on its origin, its
            own walls and camera path).
        offsets: (R, 3) float64, metres: room ``k``'s frame is at ``offsets[k]`` in the
            building's (world) frame, same axes; rooms do not overlap (walls 0.1 m thick
            between neighbours are kept apart by ``gap``).
        seed: the building's seed.
    """

    rooms: List[Scene]
    offsets: np.ndarray
    seed: int

    @property
    def n_objects(self) -> int:
        """Objects in all rooms."""
        return sum(len(r.objects) for r in self.rooms)

    def T_world_room(self, k: int) -> np.ndarray:
        """(4, 4) float64 pose of room ``k``'s frame in the building frame (a translation)."""
        T = np.eye(4)
        T[:3, 3] = self.offsets[k]
        return T


def build_building(rooms: Tuple[int, int] = (6, 6), seed: int = 0, layout: str = 'lab',
                   gap: float = 0.4) -> Building:
    """A building of ``rooms[0]`` x ``rooms[1]`` rooms, each the built-in scene ``layout``
    built from its own seed (drawn from ``seed``: the same ``seed``, the same building bit for
    bit), placed on a grid with ``gap`` metres between neighbouring rooms' walls. The default,
    36 'lab' rooms, holds about 1000 objects (each room 26-30)."""
    if rooms[0] < 1 or rooms[1] < 1:
        raise ValueError('rooms must be at least 1 x 1, got %r' % (rooms,))
    seeds = np.random.default_rng([int(seed), 0xB1D6]).integers(0, 2 ** 31, rooms[0] * rooms[1])
    scenes = [build_scene(layout, int(s)) for s in seeds]
    hx, hy = scenes[0].half_size
    pitch = np.array([2.0 * hx + 0.2 + gap, 2.0 * hy + 0.2 + gap])
    offsets = np.array([[i * pitch[0], j * pitch[1], 0.0]
                        for i in range(rooms[0]) for j in range(rooms[1])], dtype=np.float64)
    return Building(rooms=scenes, offsets=offsets, seed=int(seed))
