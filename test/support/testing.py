"""Synthetic inputs for tests and benchmarks (ROS-free, deterministic)."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

ALL_SIDES: Tuple[Tuple[int, int], ...] = tuple((ax, sign) for ax in range(3) for sign in (-1, 1))


def box_surface(center: Sequence[float], size: Sequence[float], step: float = 0.03,
                sides: Optional[Sequence[Tuple[int, int]]] = None, noise: float = 0.0,
                seed: int = 0, rng: Optional[np.random.Generator] = None,
                unique: bool = True) -> np.ndarray:
    """Points on the faces of an axis-aligned box, about ``step`` apart (like a voxelized scan).

    Args:
        center: (3,) box centre, metres.
        size: (3,) full side lengths, metres.
        step: grid spacing on each face, metres.
        sides: faces to sample as (axis, sign) pairs, e.g. ``[(0, 1), (2, 1)]`` for the +x and
            +z faces (a partial view); None = all six.
        noise: standard deviation of Gaussian noise added to every coordinate, metres.
        seed, rng: the noise's generator (``rng`` wins over ``seed``).
        unique: drop the duplicate points where faces meet.

    Returns:
        (N, 3) float32, metres.
    """
    size = np.asarray(size, dtype=np.float64)
    lin = [np.linspace(-s / 2, s / 2, max(int(round(s / step)), 1) + 1) for s in size]
    faces = []
    for ax, sign in (ALL_SIDES if sides is None else sides):
        u, v = [i for i in range(3) if i != ax]
        gu, gv = np.meshgrid(lin[u], lin[v], indexing='ij')
        f = np.zeros((gu.size, 3))
        f[:, u], f[:, v], f[:, ax] = gu.ravel(), gv.ravel(), 0.5 * sign * size[ax]
        faces.append(f)
    pts = np.vstack(faces)
    if unique:
        pts = np.unique(np.round(pts, 6), axis=0)
    if noise > 0.0:
        gen = rng if rng is not None else np.random.default_rng(seed)
        pts = pts + gen.normal(0.0, noise, pts.shape)
    return (pts + np.asarray(center, dtype=np.float64)).astype(np.float32)
