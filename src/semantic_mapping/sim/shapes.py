"""Meshes of COCO-class objects built from a few primitives (numpy only).

Each builder returns a :class:`Mesh` in the object's local frame: origin at the centre of the
footprint on the supporting surface, z up, x the object's front. Sizes are metres and are
jittered by the caller's ``rng`` so that two objects of a class differ.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np


@dataclasses.dataclass
class Mesh:
    """A triangle mesh with one colour per triangle.

    Attributes:
        vertices: (N, 3) float64 metres.
        triangles: (M, 3) int32 vertex indices.
        colours: (M, 3) float32 RGB in 0..1.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    colours: np.ndarray

    @staticmethod
    def concat(parts: Sequence['Mesh']) -> 'Mesh':
        """One mesh of all ``parts`` (at least one), triangle indices shifted to the joined
        vertices; vertices float64, triangles int32, colours float32."""
        verts, tris, cols, n = [], [], [], 0
        for p in parts:
            verts.append(p.vertices)
            tris.append(p.triangles + n)
            cols.append(p.colours)
            n += p.vertices.shape[0]
        return Mesh(np.concatenate(verts).astype(np.float64),
                    np.concatenate(tris).astype(np.int32),
                    np.concatenate(cols).astype(np.float32))

    def transformed(self, T: np.ndarray) -> 'Mesh':
        """A copy with the vertices moved by ``T`` (4, 4) float64 (rigid, metres)."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return Mesh(v, self.triangles.copy(), self.colours.copy())


_BOX_TRIS = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]],
                     dtype=np.int32)


def box(size: Sequence[float], center: Sequence[float], colour: Sequence[float]) -> Mesh:
    """An axis-aligned box of full ``size`` (sx, sy, sz) centred at ``center``."""
    sx, sy, sz = (0.5 * float(s) for s in size)
    c = np.asarray(center, dtype=np.float64)
    v = np.array([[-sx, -sy, -sz], [sx, -sy, -sz], [sx, sy, -sz], [-sx, sy, -sz],
                  [-sx, -sy, sz], [sx, -sy, sz], [sx, sy, sz], [-sx, sy, sz]]) + c
    return Mesh(v, _BOX_TRIS.copy(), np.tile(np.asarray(colour, np.float32), (12, 1)))


def cylinder(radius: float, height: float, base: Sequence[float], colour: Sequence[float],
             segments: int = 16, top_radius: float = -1.0) -> Mesh:
    """A closed vertical cylinder (or frustum when ``top_radius`` >= 0) standing on ``base``."""
    r1 = radius if top_radius < 0 else top_radius
    a = np.arange(segments) * (2.0 * math.pi / segments)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    b = np.asarray(base, dtype=np.float64)
    bottom = np.column_stack([ring * radius, np.zeros(segments)]) + b
    top = np.column_stack([ring * r1, np.full(segments, height)]) + b
    v = np.concatenate([bottom, top, [b, b + (0.0, 0.0, height)]])
    i = np.arange(segments)
    j = (i + 1) % segments
    cb, ct = 2 * segments, 2 * segments + 1
    tris = np.concatenate([np.stack([i, j, segments + j], 1), np.stack([i, segments + j, segments + i], 1),
                           np.stack([np.full(segments, cb), j, i], 1),
                           np.stack([np.full(segments, ct), segments + i, segments + j], 1)])
    return Mesh(v, tris.astype(np.int32), np.tile(np.asarray(colour, np.float32), (len(tris), 1)))


def sphere(radius: float, center: Sequence[float], colour: Sequence[float], rings: int = 8,
           segments: int = 12) -> Mesh:
    """A UV sphere."""
    th = np.linspace(0.0, math.pi, rings + 1)[1:-1]
    ph = np.arange(segments) * (2.0 * math.pi / segments)
    T, P = np.meshgrid(th, ph, indexing='ij')
    pts = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    v = np.concatenate([[[0.0, 0.0, 1.0]], pts, [[0.0, 0.0, -1.0]]]) * radius + np.asarray(center)
    tris = []
    s = segments
    for k in range(s):
        tris.append([0, 1 + k, 1 + (k + 1) % s])
    for r in range(rings - 2):
        for k in range(s):
            a, b2 = 1 + r * s + k, 1 + r * s + (k + 1) % s
            tris += [[a, a + s, b2 + s], [a, b2 + s, b2]]
    last = len(v) - 1
    base = 1 + (rings - 2) * s
    for k in range(s):
        tris.append([last, base + (k + 1) % s, base + k])
    tris = np.asarray(tris, dtype=np.int32)
    return Mesh(v, tris, np.tile(np.asarray(colour, np.float32), (len(tris), 1)))


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _jit(rng: np.random.Generator, value: float, rel: float = 0.1) -> float:
    return float(value * (1.0 + rel * (2.0 * rng.random() - 1.0)))


def _colour(rng: np.random.Generator, base: Sequence[float], spread: float = 0.08) -> np.ndarray:
    return np.clip(np.asarray(base) + spread * (2.0 * rng.random(3) - 1.0), 0.0, 1.0)


def _legs(w: float, d: float, h: float, t: float, colour) -> List[Mesh]:
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            out.append(box((t, t, h), (sx * (w - t) / 2, sy * (d - t) / 2, h / 2), colour))
    return out


def chair(rng):
    """Chair, nominal sizes: four legs, a seat 0.46 x 0.46 m at 0.46 m and a 0.45 m backrest on the
    -x side."""
    w, d, h = _jit(rng, 0.46), _jit(rng, 0.46), _jit(rng, 0.46, 0.05)
    back = _jit(rng, 0.45)
    seat_c, leg_c = _colour(rng, (0.55, 0.25, 0.12)), _colour(rng, (0.2, 0.2, 0.22))
    parts = _legs(w, d, h, 0.035, leg_c)
    parts.append(box((w, d, 0.05), (0, 0, h + 0.025), seat_c))
    parts.append(box((0.04, d, back), (-w / 2 + 0.02, 0, h + 0.05 + back / 2), seat_c))
    return Mesh.concat(parts)


def couch(rng):
    """Couch, nominal sizes: a 0.88 m deep (x), 1.9 m wide (y) block 0.42 m high, a backrest on the
    -x side (top 0.87 m) and an armrest at each end."""
    w, d = _jit(rng, 1.9), _jit(rng, 0.88, 0.05)
    c = _colour(rng, (0.25, 0.35, 0.55))
    arm = 0.18
    parts = [box((d, w, 0.42), (0, 0, 0.21), c),
             box((0.22, w, 0.45), (-d / 2 + 0.11, 0, 0.42 + 0.225), _colour(rng, c, 0.04)),
             box((d, arm, 0.25), (0, w / 2 - arm / 2, 0.42 + 0.125), _colour(rng, c, 0.04)),
             box((d, arm, 0.25), (0, -w / 2 + arm / 2, 0.42 + 0.125), _colour(rng, c, 0.04))]
    return Mesh.concat(parts)


def dining_table(rng, size: Tuple[float, float] = (1.4, 0.8)):
    """Table, nominal sizes: four legs and a 0.04 m thick top whose surface is at 0.75 m; ``size``
    (x, y) metres."""
    w, d, h = _jit(rng, size[0], 0.05), _jit(rng, size[1], 0.05), _jit(rng, 0.75, 0.03)
    top_c, leg_c = _colour(rng, (0.72, 0.58, 0.4)), _colour(rng, (0.3, 0.22, 0.15))
    parts = _legs(w - 0.08, d - 0.08, h - 0.04, 0.06, leg_c)
    parts.append(box((w, d, 0.04), (0, 0, h - 0.02), top_c))
    return Mesh.concat(parts)


def tv(rng):
    """TV, nominal sizes: a screen 1.0 m wide (y) and 0.58 x as high, facing +x, on a pole and base
    plate; its bottom edge at 0.78 m."""
    w = _jit(rng, 1.0)
    hs = w * 0.58
    frame_c = _colour(rng, (0.08, 0.08, 0.09), 0.03)
    parts = [cylinder(0.03, 0.75, (0, 0, 0.03), frame_c, 8),
             box((0.3, 0.45, 0.03), (0, 0, 0.015), frame_c),
             box((0.06, w, hs), (0, 0, 0.78 + hs / 2), frame_c),
             box((0.01, w - 0.04, hs - 0.04), (0.035, 0, 0.78 + hs / 2), _colour(rng, (0.15, 0.2, 0.35)))]
    return Mesh.concat(parts)


def laptop(rng):
    """Open laptop, nominal sizes: a 0.24 (x) x 0.34 (y) x 0.02 m base, the screen hinged at the -x
    edge and tilted back 15 degrees."""
    w, d = _jit(rng, 0.34), _jit(rng, 0.24)
    c = _colour(rng, (0.65, 0.66, 0.7))
    screen = box((0.012, w, d), (0, 0, d / 2), _colour(rng, (0.1, 0.1, 0.12), 0.03))
    T = np.eye(4)
    T[:3, :3] = _rot_y(-math.radians(15.0))
    T[:3, 3] = (-d / 2 + 0.006, 0, 0.02)
    parts = [box((d, w, 0.02), (0, 0, 0.01), c), screen.transformed(T)]
    return Mesh.concat(parts)


def keyboard(rng):
    """Keyboard, nominal sizes: a 0.14 (x) x 0.44 (y) m plate 0.025 m thick, a key layer on top."""
    w, d = _jit(rng, 0.44, 0.05), _jit(rng, 0.14, 0.05)
    return Mesh.concat([box((d, w, 0.025), (0, 0, 0.0125), _colour(rng, (0.12, 0.12, 0.13), 0.04)),
                        box((d - 0.02, w - 0.02, 0.006), (0, 0, 0.028), _colour(rng, (0.3, 0.3, 0.32)))])


def cup(rng):
    """Cup, nominal sizes: tapered, radius 0.042 m at the rim, 0.1 m high, handle on the +x side."""
    r, h = _jit(rng, 0.042), _jit(rng, 0.1)
    c = _colour(rng, (0.85, 0.85, 0.8), 0.15)
    return Mesh.concat([cylinder(r * 0.85, h, (0, 0, 0), c, 16, top_radius=r),
                        box((0.012, 0.012, h * 0.6), (r + 0.012, 0, h * 0.5), c),
                        box((0.025, 0.012, 0.012), (r + 0.004, 0, h * 0.78), c),
                        box((0.025, 0.012, 0.012), (r + 0.004, 0, h * 0.22), c)])


def bottle(rng):
    """Bottle, nominal sizes: radius 0.036 m, 0.2 m high: body, tapering shoulder, light cap."""
    r, h = _jit(rng, 0.036), _jit(rng, 0.2)
    c = _colour(rng, (0.2, 0.55, 0.3), 0.15)
    return Mesh.concat([cylinder(r, h * 0.65, (0, 0, 0), c, 16),
                        cylinder(r, h * 0.17, (0, 0, h * 0.65), c, 16, top_radius=r * 0.4),
                        cylinder(r * 0.4, h * 0.18, (0, 0, h * 0.82), _colour(rng, (0.9, 0.9, 0.9)), 12)])


def book(rng):
    """Book lying flat, nominal sizes: 0.17 (x) x 0.24 (y) x 0.035 m: cover and pages."""
    w, d, t = _jit(rng, 0.24), _jit(rng, 0.17), _jit(rng, 0.035, 0.4)
    return Mesh.concat([box((d, w, t), (0, 0, t / 2), _colour(rng, (0.6, 0.15, 0.15), 0.3)),
                        box((d - 0.01, w + 0.002, t - 0.008), (0.006, 0, t / 2), (0.95, 0.93, 0.85))])


def potted_plant(rng):
    """Potted plant, nominal sizes: a tapered pot (radius 0.17 m at the rim, 0.32 m high) with
    foliage of four spheres."""
    r, h = _jit(rng, 0.17), _jit(rng, 0.32)
    pot = cylinder(r * 0.75, h, (0, 0, 0), _colour(rng, (0.65, 0.35, 0.2)), 16, top_radius=r)
    green = _colour(rng, (0.2, 0.5, 0.18))
    parts = [pot, sphere(r * 1.5, (0, 0, h + r * 1.2), green)]
    for k in range(3):
        a = 2.0 * math.pi * (k / 3.0 + 0.2 * rng.random())
        parts.append(sphere(r * 0.8, (r * 0.9 * math.cos(a), r * 0.9 * math.sin(a), h + r * 2.2),
                            _colour(rng, green, 0.05)))
    return Mesh.concat(parts)


def bench(rng):
    """Bench, nominal sizes: a seat 1.4 m long (y) and 0.4 m deep (x) at 0.45 m on two slab legs."""
    w, d, h = _jit(rng, 1.4), _jit(rng, 0.4, 0.05), _jit(rng, 0.45, 0.05)
    c, leg_c = _colour(rng, (0.5, 0.4, 0.3)), _colour(rng, (0.15, 0.15, 0.15))
    parts = [box((0.06, d, h - 0.04), (sx * (w / 2 - 0.1), 0, (h - 0.04) / 2), leg_c) for sx in (-1, 1)]
    parts.append(box((w, d, 0.04), (0, 0, h - 0.02), c))
    # the bench's long side is its local x here; rotate so that x is the front (depth)
    m = Mesh.concat(parts)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return Mesh(m.vertices @ R.T, m.triangles, m.colours)


def bed(rng):
    """Bed, nominal sizes: a 2.0 m long (x), 1.4 m wide (y) frame with a mattress (top at 0.5 m), a
    0.9 m headboard at the -x end and a pillow."""
    w, l = _jit(rng, 1.4, 0.05), _jit(rng, 2.0, 0.03)
    frame_c = _colour(rng, (0.45, 0.3, 0.2))
    parts = [box((l, w, 0.3), (0, 0, 0.15), frame_c),
             box((l - 0.05, w - 0.05, 0.2), (0.02, 0, 0.4), _colour(rng, (0.9, 0.9, 0.95), 0.05)),
             box((0.06, w, 0.9), (-l / 2 + 0.03, 0, 0.45), frame_c),
             box((0.3, w * 0.8, 0.1), (-l / 2 + 0.25, 0, 0.55), (0.95, 0.95, 0.95))]
    return Mesh.concat(parts)


#: class name -> builder(rng) -> Mesh
BUILDERS: Dict[str, Callable[[np.random.Generator], Mesh]] = {
    'chair': chair, 'couch': couch, 'dining table': dining_table, 'tv': tv, 'laptop': laptop,
    'keyboard': keyboard, 'cup': cup, 'bottle': bottle, 'book': book, 'potted plant': potted_plant,
    'bench': bench, 'bed': bed,
}
