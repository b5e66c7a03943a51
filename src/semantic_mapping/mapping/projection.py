"""Back-projection of masked depth pixels (thesis 4.1.2): X = (u - cx) Z / fx, Y = (v - cy) Z / fy,
or, for a camera with lens distortion, through each pixel's undistorted ray
(:mod:`semantic_mapping.mapping.camera_model`)."""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.mapping.camera_model import backproject_distorted


def backproject_pixels(u: np.ndarray, v: np.ndarray, z: np.ndarray,
                       intr: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points of pixels ``(u, v)`` (columns, rows) at depths ``z``.

    Args:
        u, v: (N,) pixel coordinates (pixel centres at integers, as in CameraInfo.K).
        z: (N,) depth, metres, finite.
        intr: intrinsics, fx and fy > 0; with a non-zero ``D`` the pixels' undistorted rays
            are used (:func:`~semantic_mapping.mapping.camera_model.backproject_distorted`).

    Returns:
        (N, 3) float32 metres in the optical frame (x right, y down, z forward); with
        distortion, NaN rows for pixels that have no ray.
    """
    if intr.distorted:
        return backproject_distorted(u, v, z, intr)
    z = np.asarray(z, dtype=np.float32)
    out = np.empty((z.shape[0], 3), dtype=np.float32)
    out[:, 0] = (np.asarray(u, dtype=np.float32) - np.float32(intr.cx)) * z / np.float32(intr.fx)
    out[:, 1] = (np.asarray(v, dtype=np.float32) - np.float32(intr.cy)) * z / np.float32(intr.fy)
    out[:, 2] = z
    return out


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``points`` (N, 3) float32 metres mapped by the 4x4 rigid transform ``T`` (in float32, as
    the back-projection); (N, 3) float32, order kept."""
    pts = np.asarray(points, dtype=np.float32)
    if not pts.shape[0]:
        return pts
    T = np.asarray(T, dtype=np.float64)
    return (pts @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32)).astype(
        np.float32, copy=False)


def backproject(depth_m: np.ndarray, mask: Optional[np.ndarray], intr: CameraIntrinsics,
                offset: Tuple[int, int] = (0, 0), stride: int = 1,
                T_world_camera: Optional[np.ndarray] = None) -> np.ndarray:
    """Points of the masked pixels that have a valid (finite) depth.

    Args:
        depth_m: (h, w) float32 metres, NaN where invalid (see
            :func:`~semantic_mapping.mapping.depth.decode_depth`); a crop of the image whose
            top-left pixel is ``offset``.
        mask: (h, w) bool, or None for every pixel.
        intr: intrinsics of the full image.
        offset: (x, y) image coordinates of ``depth_m[0, 0]``, pixels.
        stride: use every ``stride``-th row and column of the crop (1 = all).
        T_world_camera: optional 4x4 transform applied to the camera-frame points.

    Returns:
        (N, 3) float32 metres, camera frame (or world frame when ``T_world_camera`` is given),
        in row-major pixel order.
    """
    z = np.asarray(depth_m)
    valid = np.isfinite(z)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    if stride > 1:
        valid = valid[::stride, ::stride]
        z = z[::stride, ::stride]
    rows, cols = np.nonzero(valid)
    pts = backproject_pixels(cols * stride + offset[0], rows * stride + offset[1],
                             z[rows, cols], intr)
    if intr.distorted:
        pts = pts[np.isfinite(pts[:, 0])]  # pixels without a ray make no point
    if T_world_camera is not None:
        pts = transform_points(pts, T_world_camera)
    return pts


def project_masked(depth: np.ndarray, mask: np.ndarray, intr: CameraIntrinsics,
                   offset: Tuple[int, int] = (0, 0), stride: int = 1, depth_scale: float = 0.001,
                   min_depth: float = 0.0, max_depth: float = float('inf'),
                   T_world_camera: Optional[np.ndarray] = None) -> np.ndarray:
    """Points of the masked pixels with a valid depth, decoding only those pixels.

    The same points, in the same order, as
    ``backproject(decode_depth(depth, depth_scale, min_depth, max_depth), mask, intr, offset,
    stride, T_world_camera)`` (see :func:`~semantic_mapping.mapping.depth.decode_depth` for
    what is invalid), without decoding the whole crop: the mask is sampled first, so the
    work grows with the number of (strided) mask pixels, not with the box.

    Args:
        depth: (h, w) uint16 raw units (times ``depth_scale``) or float metres; a crop of the
            image whose top-left pixel is ``offset``.
        mask: (h, w) bool.
        intr: intrinsics of the full image.
        offset: (x, y) image coordinates of ``depth[0, 0]``, pixels.
        stride: use every ``stride``-th row and column of the crop (1 = all).
        depth_scale, min_depth, max_depth: as for ``decode_depth`` (metres per unit, metres).
        T_world_camera: optional 4x4 transform applied to the camera-frame points.

    Returns:
        (N, 3) float32 metres, camera frame (or world frame when ``T_world_camera`` is given),
        in row-major pixel order.

    Raises:
        ValueError: a depth dtype that is neither uint16 nor floating point.
    """
    d = np.asarray(depth)
    m = np.asarray(mask, dtype=bool)
    if stride > 1:   # a contiguous mask: np.nonzero walks a strided view slowly
        d, m = d[::stride, ::stride], np.ascontiguousarray(m[::stride, ::stride])
    rows, cols = np.nonzero(m)
    raw = d[rows, cols]
    if raw.dtype == np.uint16:
        z = (raw * float(depth_scale)).astype(np.float32)
        valid = raw != 0
    elif np.issubdtype(raw.dtype, np.floating):
        z = raw.astype(np.float32)
        with np.errstate(invalid='ignore'):
            valid = np.isfinite(z) & (z > 0.0)
    else:
        raise ValueError('depth must be uint16 (16UC1, raw units) or float32 (32FC1, metres), '
                         'got %s' % raw.dtype)
    with np.errstate(invalid='ignore'):
        valid &= (z >= np.float32(min_depth)) & (z <= np.float32(max_depth))
    if not valid.all():
        rows, cols, z = rows[valid], cols[valid], z[valid]
    pts = backproject_pixels(cols * stride + offset[0], rows * stride + offset[1], z, intr)
    if intr.distorted:
        pts = pts[np.isfinite(pts[:, 0])]  # pixels without a ray make no point
    if T_world_camera is not None:
        pts = transform_points(pts, T_world_camera)
    return pts
