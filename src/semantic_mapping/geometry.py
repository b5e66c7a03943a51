"""Small geometry helpers shared by the components (ROS-free, numpy only)."""

from __future__ import annotations

import dataclasses
import math
from typing import Tuple

import numpy as np


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a camera, in pixels.

    Attributes:
        fx, fy: focal lengths (pixels), > 0.
        cx, cy: principal point (pixels).
        width, height: image size (pixels).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def validate(self) -> None:
        """Raise ValueError when the intrinsics cannot be used for projection."""
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(math.isfinite(v) for v in values):
            raise ValueError('camera intrinsics are not finite: fx=%r fy=%r cx=%r cy=%r' % values)
        if self.fx <= 0.0 or self.fy <= 0.0:
            raise ValueError('camera_info has zero or negative focal length (fx=%g, fy=%g); '
                             'is the camera calibrated and camera_info filled in (K[0], K[4])?'
                             % (self.fx, self.fy))
        if self.width <= 0 or self.height <= 0:
            raise ValueError('camera_info has no image size (width=%d, height=%d)'
                             % (self.width, self.height))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix, float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def quaternion_to_rotation(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix (3, 3) float64 of a quaternion (normalized here; zero gives identity)."""
    q = np.array([x, y, z, w], dtype=np.float64)
    n = float(np.dot(q, q))
    if not math.isfinite(n) or n < 1e-12:
        return np.eye(3)
    q *= math.sqrt(2.0 / n)
    x, y, z, w = q
    return np.array([
        [1.0 - (y * y + z * z), x * y - z * w, x * z + y * w],
        [x * y + z * w, 1.0 - (x * x + z * z), y * z - x * w],
        [x * z - y * w, y * z + x * w, 1.0 - (x * x + y * y)],
    ])


def rotation_to_quaternion(R: np.ndarray) -> Tuple[float, float, float, float]:
    """Quaternion (x, y, z, w), w >= 0, of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        s = math.sqrt(t + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0.0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 4x4 homogeneous transform (float64) with rotation ``R`` (3, 3) and translation ``t`` (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points (N, 3); returns (N, 3) in the dtype of ``points``."""
    pts = np.asarray(points)
    R = T[:3, :3].astype(pts.dtype, copy=False)
    t = T[:3, 3].astype(pts.dtype, copy=False)
    return pts @ R.T + t
