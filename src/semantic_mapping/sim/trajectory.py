"""A robot-like camera trajectory: the base drives an ellipse, the camera pans and tilts.

Frames (REP 105 / REP 103): ``map`` -> ``odom`` -> ``base_link`` (x forward, z up) ->
``camera_link`` (pan/tilt head, moves) -> optical frame (z forward, x right, y down; fixed).
With drift enabled, the published ``odom -> base_link`` differs from the true pose by an
error that grows with time (map -> odom stays identity, as with no localisation).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from semantic_mapping.geometry import make_transform

#: rotation of the optical frame in camera_link: columns are optical x, y, z in link axes
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rot_z(a: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``a`` radians about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``a`` radians about y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclasses.dataclass
class TrajectoryParams:
    """Attributes:
        axes: (a, b) semi-axes of the base's ellipse (m).
        speed: mean base speed (m/s).
        camera_height: camera_link above the floor (m).
        camera_forward: camera_link ahead of base_link (m).
        pan_center_deg: mean pan, left of the heading (deg; 90 looks at the ellipse's centre).
        pan_amplitude_deg, pan_period: pan sweep (deg, s).
        tilt_deg, tilt_amplitude_deg, tilt_period: downward tilt (deg, positive = down) and sweep.
        drift_translation: odometry error growth (m/s); 0 = none.
        drift_yaw_deg: odometry heading error growth (deg/s); 0 = none.
        drift_direction: direction of the translation drift in the plane (rad).
    """

    axes: tuple = (3.0, 2.0)
    speed: float = 0.4
    camera_height: float = 1.1
    camera_forward: float = 0.1
    pan_center_deg: float = 80.0
    pan_amplitude_deg: float = 45.0
    pan_period: float = 14.0
    tilt_deg: float = 22.0
    tilt_amplitude_deg: float = 8.0
    tilt_period: float = 9.0
    drift_translation: float = 0.0
    drift_yaw_deg: float = 0.0
    drift_direction: float = 0.0


class Trajectory:
    """Poses at time ``t`` seconds from the start (4x4 float64 transforms)."""

    def __init__(self, p: TrajectoryParams):
        self.p = p
        a, b = p.axes
        # arc length along the ellipse, so that the base drives at constant speed
        th = np.linspace(0.0, 2.0 * math.pi, 4097)
        seg = np.hypot(np.diff(a * np.cos(th)), np.diff(b * np.sin(th)))
        self._theta = th
        self._arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.perimeter = float(self._arc[-1])
        self.loop_seconds = self.perimeter / max(p.speed, 1e-6)

    def T_map_base(self, t: float) -> np.ndarray:
        """True pose of base_link in map."""
        a, b = self.p.axes
        dist = (t * self.p.speed) % self.perimeter
        th = float(np.interp(dist, self._arc, self._theta))
        x, y = a * math.cos(th), b * math.sin(th)
        heading = math.atan2(b * math.cos(th), -a * math.sin(th))  # counter-clockwise tangent
        return make_transform(rot_z(heading), (x, y, 0.0))

    def T_base_link(self, t: float) -> np.ndarray:
        """camera_link in base_link: pan about z, then tilt about y (positive = looking down)."""
        p = self.p
        pan = math.radians(p.pan_center_deg + p.pan_amplitude_deg
                           * math.sin(2.0 * math.pi * t / p.pan_period))
        tilt = math.radians(p.tilt_deg + p.tilt_amplitude_deg
                            * math.sin(2.0 * math.pi * t / p.tilt_period + 1.0))
        return make_transform(rot_z(pan) @ rot_y(tilt), (p.camera_forward, 0.0, p.camera_height))

    @staticmethod
    def T_link_optical() -> np.ndarray:
        """(4, 4) float64 pose of the optical frame in camera_link: :data:`R_LINK_OPTICAL`, no
        translation (fixed)."""
        return make_transform(R_LINK_OPTICAL, (0.0, 0.0, 0.0))

    def T_map_camera(self, t: float) -> np.ndarray:
        """True pose of the optical frame in map (``T_world_camera``)."""
        return self.T_map_base(t) @ self.T_base_link(t) @ self.T_link_optical()

    def T_odom_base(self, t: float) -> np.ndarray:
        """Published (drifting) odometry pose of base_link; equals the truth without drift."""
        p = self.p
        T = self.T_map_base(t)
        if p.drift_translation == 0.0 and p.drift_yaw_deg == 0.0:
            return T
        d = p.drift_translation * t
        err = make_transform(rot_z(math.radians(p.drift_yaw_deg) * t),
                             (d * math.cos(p.drift_direction), d * math.sin(p.drift_direction), 0.0))
        return err @ T
