"""Depth-to-colour registration: the depth image re-projected into the colour camera.

The mapping node back-projects colour-image masks through the depth under them, so the depth
must be *registered* to colour: pixel (u, v) of both images must see the same point (the
RealSense driver's ``aligned_depth_to_color``). Raw Kinect recordings such as Microsoft's
7-Scenes are not: the colour camera has its own intrinsics and sits a few centimetres beside
the depth camera. :func:`register_depth` re-projects every valid depth pixel into the colour
camera (back-project with the depth intrinsics, move by ``T_color_depth``, project with the
colour intrinsics) and keeps the nearest reading per colour pixel (z-buffer), so a foreground
edge occludes what lies behind it as the colour camera sees it. Colour pixels no depth pixel
lands on stay 0 (missing).

Contract: depth (H, W) uint16 millimetres, 0 = missing; intrinsics in pixels; transforms
(4, 4) float64 in metres; vectorized (no per-pixel Python loop).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from semantic_mapping.geometry import CameraIntrinsics


def register_depth(depth: np.ndarray, depth_intrinsics: CameraIntrinsics,
                   color_intrinsics: CameraIntrinsics,
                   T_color_depth: Optional[np.ndarray] = None) -> np.ndarray:
    """The depth image as the colour camera would see it.

    Args:
        depth: (H, W) uint16 millimetres, 0 = missing, on the depth camera's pixel grid
            (``depth_intrinsics`` size).
        depth_intrinsics: the depth camera's pinhole intrinsics.
        color_intrinsics: the colour camera's; the result has its size.
        T_color_depth: (4, 4) pose of the depth camera's optical frame in the colour camera's
            optical frame (None = identity: same centre, only the intrinsics differ).

    Returns:
        (color_intrinsics.height, color_intrinsics.width) uint16 millimetres, 0 = missing;
        the depth is the Z of each point in the colour camera.

    Raises:
        ValueError: depth not (H, W) uint16 of the depth intrinsics' size.
    """
    di, ci = depth_intrinsics, color_intrinsics
    if depth.dtype != np.uint16 or depth.shape != (di.height, di.width):
        raise ValueError('depth must be (%d, %d) uint16 millimetres, got %s %s'
                         % (di.height, di.width, depth.shape, depth.dtype))
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float64) * 1e-3
    pts = np.stack([(u - di.cx) * z / di.fx, (v - di.cy) * z / di.fy, z], axis=1)
    if T_color_depth is not None:
        T = np.asarray(T_color_depth, dtype=np.float64)
        pts = pts @ T[:3, :3].T + T[:3, 3]
    out = np.zeros((ci.height, ci.width), dtype=np.uint16)
    zc = pts[:, 2]
    ok = zc > 1e-6
    pts, zc = pts[ok], zc[ok]
    uc = np.floor(pts[:, 0] * ci.fx / zc + ci.cx + 0.5).astype(np.int64)
    vc = np.floor(pts[:, 1] * ci.fy / zc + ci.cy + 0.5).astype(np.int64)
    inside = (uc >= 0) & (uc < ci.width) & (vc >= 0) & (vc < ci.height)
    uc, vc = uc[inside], vc[inside]
    mm = np.clip(np.round(zc[inside] * 1000.0), 1, 65535).astype(np.uint16)
    # z-buffer: write the farthest first so that the nearest reading of a pixel is written last
    order = np.argsort(-mm.astype(np.int64), kind='stable')
    out[vc[order], uc[order]] = mm[order]
    return out


def up_rotation(up: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) float64 that turns the unit vector ``up`` into +z.

    Used to give a recording whose world frame is not gravity-aligned (7-Scenes) a z-up map
    frame (REP 103): world' = R @ world.

    Raises:
        ValueError: ``up`` is not a finite, non-zero 3-vector.
    """
    a = np.asarray(up, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if not (np.isfinite(n) and n > 1e-9):
        raise ValueError('up must be a finite, non-zero 3-vector, got %r' % (up,))
    a = a / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c < -1.0 + 1e-12:                      # pointing down: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(a, z)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)
