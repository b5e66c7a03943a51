"""Small geometry helpers shared by the components (ROS-free, numpy only)."""

from __future__ import annotations

import dataclasses
import math
from typing import Tuple

import numpy as np


#: Distortion models the back-projection supports (ROS ``sensor_msgs/CameraInfo``
#: ``distortion_model`` names) -> the numbers of coefficients ``D`` each accepts.
#: ``plumb_bob`` (k1, k2, p1, p2, k3; 4 values read as k3 = 0) and ``rational_polynomial``
#: (k1, k2, p1, p2, k3, k4, k5, k6) are OpenCV's pinhole distortion model, ``equidistant`` its
#: fisheye model (Kannala-Brandt, k1..k4).
DISTORTION_MODELS = {'plumb_bob': (4, 5), 'rational_polynomial': (8,), 'equidistant': (4,)}


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of a camera, in pixels: the pinhole matrix and an optional lens distortion.

    Without distortion (``D`` empty, the default) a pixel (u, v) at depth Z is the point
    ((u - cx) Z / fx, (v - cy) Z / fy, Z). With distortion, the image is the raw (unrectified)
    one and a pixel's ray is found by undistorting it
    (:mod:`semantic_mapping.mapping.camera_model`).
    A ``D`` of zeros is no distortion: build such intrinsics with ``D=()`` (as
    :func:`~semantic_mapping.ros.conversions.intrinsics_from_camera_info` does), so that two
    cameras that differ only there compare equal and take the pinhole code path.

    Attributes:
        fx, fy: focal lengths (pixels), > 0.
        cx, cy: principal point (pixels).
        width, height: image size (pixels).
        distortion_model: CameraInfo's model name (see :data:`DISTORTION_MODELS`); '' or any
            name with ``D`` empty means none.
        D: the distortion coefficients, in the model's order (a tuple of floats).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion_model: str = ''
    D: Tuple[float, ...] = ()

    def __post_init__(self) -> None:
        # a tuple of floats whatever sequence was given: hashable (cached ray tables are keyed
        # on the intrinsics) and equal for equal values
        object.__setattr__(self, 'D', tuple(float(d) for d in self.D))

    @property
    def distorted(self) -> bool:
        """True when ``D`` holds a non-zero coefficient (the pinhole formula does not apply)."""
        return any(d != 0.0 for d in self.D)

    def pinhole(self) -> 'CameraIntrinsics':
        """The same camera without distortion (K and the image size only)."""
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    def validate(self, distortion: bool = True) -> None:
        """Raise ValueError when the intrinsics cannot be used for projection.

        Args:
            distortion: also check the distortion: a non-zero ``D`` must be finite, of a
                supported model (:data:`DISTORTION_MODELS`) and of a length that model has.
                False checks K and the image size only (what a component that does not
                project needs).
        """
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
        if distortion and self.distorted:
            self.check_distortion()

    def check_distortion(self) -> None:
        """Raise ValueError naming the model and what is supported when a non-zero ``D``
        cannot be used (unknown model, wrong number of coefficients, NaN or inf)."""
        if not self.distorted:
            return
        model = self.distortion_model
        supported = ', '.join('%s (%s coefficients)' % (m, ' or '.join(str(n) for n in ns))
                              for m, ns in DISTORTION_MODELS.items())
        if model not in DISTORTION_MODELS:
            raise ValueError('camera_info distortion_model %r with non-zero D is not supported; '
                             'supported: %s, or any model with D all zero (no distortion). '
                             'Rectify the images (image_proc) and publish their camera_info, or '
                             'recalibrate with a supported model' % (model, supported))
        if len(self.D) not in DISTORTION_MODELS[model]:
            raise ValueError('camera_info distortion_model %r has %d coefficients in D; it takes '
                             '%s' % (model, len(self.D),
                                     ' or '.join(str(n) for n in DISTORTION_MODELS[model])))
        if not all(math.isfinite(d) for d in self.D):
            raise ValueError('camera_info D is not finite: %r' % (self.D,))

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
