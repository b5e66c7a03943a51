"""The simulator: scene + trajectory + renderer + noise, one frame per index at ``rate`` Hz."""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional

import numpy as np

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.sim.noise import (NoiseParams, apply_colour_noise, apply_depth_noise,
                                        depth_to_mm, make_noise)
from semantic_mapping.sim.render import Renderer, RenderResult
from semantic_mapping.sim.scene import Scene, build_scene
from semantic_mapping.sim.trajectory import Trajectory, TrajectoryParams


@dataclasses.dataclass
class SimConfig:
    """Simulator settings (defaults = ``config/sim.yaml``).

    Attributes:
        scene: built-in scene name ('lab', 'warehouse').
        seed: scene and noise seed; same seed, same frames bit for bit.
        rate: frame rate (Hz).
        width, height, fx, fy, cx, cy: colour (= aligned depth) intrinsics, pixels; like a
            RealSense D435 colour stream at 640x480.
        noise: noise preset ('none', 'realsense', 'heavy').
        noise_overrides: per-parameter overrides of the preset (see ``NoiseParams``).
        speed: base speed (m/s).
        camera_height: camera above the floor (m).
        pan_amplitude_deg, tilt_deg: head motion (deg).
        drift_translation: odometry drift growth (m/s), 0 = none.
        drift_yaw_deg: odometry heading drift growth (deg/s), 0 = none.
        start_time: stamp of frame 0 (s since the epoch); fixed so that recordings are reproducible.
        threads: ray-casting threads (0 = all cores).
    """

    scene: str = 'lab'
    seed: int = 0
    rate: float = 30.0
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    noise: str = 'realsense'
    noise_overrides: Dict[str, float] = dataclasses.field(default_factory=dict)
    speed: float = 0.4
    camera_height: float = 1.1
    pan_amplitude_deg: float = 45.0
    tilt_deg: float = 22.0
    drift_translation: float = 0.0
    drift_yaw_deg: float = 0.0
    start_time: float = 1700000000.0
    threads: int = 0

    def __post_init__(self) -> None:
        if self.rate <= 0.0:
            raise ValueError('rate must be > 0 Hz, got %r' % self.rate)
        make_noise(self.noise, self.noise_overrides)  # raises on a bad preset or key

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The colour (= aligned depth) intrinsics of ``fx, fy, cx, cy, width, height`` (pixels)."""
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)


@dataclasses.dataclass
class SimFrame:
    """One simulated frame.

    Attributes:
        index: frame number from 0; stamp: seconds (``start_time + index / rate``).
        rgb: (H, W, 3) uint8; depth: (H, W) uint16 millimetres, 0 = missing (noisy);
        instance: (H, W) int32 exact instance image; exact: the noise-free render.
        T_map_camera: true optical frame pose (4, 4); T_map_odom, T_odom_base (published),
        T_base_link (pan/tilt head), T_link_optical (fixed).
    """

    index: int
    stamp: float
    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    exact: RenderResult
    T_map_camera: np.ndarray
    T_map_odom: np.ndarray
    T_odom_base: np.ndarray
    T_base_link: np.ndarray
    T_link_optical: np.ndarray


class Simulator:
    """Renders a scene along the robot trajectory; ``frame(i)`` depends only on the config and
    ``i``, so frames can be rendered in any order.

    Attributes:
        cfg: the :class:`SimConfig`.
        scene: the given scene, else the built-in ``cfg.scene`` built from ``cfg.seed``.
        noise: the noise parameters of ``cfg.noise`` with ``cfg.noise_overrides``.
        trajectory: the base's ellipse (the scene's ``path_axes``) and head motion; the drift
            direction is drawn from ``cfg.seed``.
        intrinsics: ``cfg.intrinsics``.
        renderer: the ray caster of ``scene`` (``cfg.threads`` threads).
    """

    def __init__(self, cfg: SimConfig, scene: Optional[Scene] = None):
        self.cfg = cfg
        self.scene = scene if scene is not None else build_scene(cfg.scene, cfg.seed)
        self.noise: NoiseParams = make_noise(cfg.noise, cfg.noise_overrides)
        self.trajectory = Trajectory(TrajectoryParams(
            axes=self.scene.path_axes, speed=cfg.speed, camera_height=cfg.camera_height,
            pan_amplitude_deg=cfg.pan_amplitude_deg, tilt_deg=cfg.tilt_deg,
            drift_translation=cfg.drift_translation, drift_yaw_deg=cfg.drift_yaw_deg,
            drift_direction=float(np.random.default_rng([cfg.seed, 11]).uniform(-np.pi, np.pi))))
        self.intrinsics = cfg.intrinsics
        self.renderer = Renderer(self.scene, self.intrinsics, cfg.threads)

    def time_of(self, index: int) -> float:
        """Seconds since the start of frame ``index``."""
        return index / self.cfg.rate

    def frame(self, index: int) -> SimFrame:
        """Render frame ``index`` (any order; each frame has its own seeded noise)."""
        t = self.time_of(index)
        tr = self.trajectory
        T_mc = tr.T_map_camera(t)
        exact = self.renderer.render(T_mc)
        rng = np.random.default_rng([self.cfg.seed, 7, int(index)])
        depth = depth_to_mm(apply_depth_noise(exact.depth, exact.cos_incidence, self.noise, rng))
        rgb = apply_colour_noise(exact.rgb, self.noise, rng)
        return SimFrame(index=index, stamp=self.cfg.start_time + t, rgb=rgb, depth=depth,
                        instance=exact.instance, exact=exact, T_map_camera=T_mc,
                        T_map_odom=np.eye(4), T_odom_base=tr.T_odom_base(t),
                        T_base_link=tr.T_base_link(t), T_link_optical=tr.T_link_optical())

    def n_frames(self, seconds: float) -> int:
        """Frames in ``seconds`` at ``cfg.rate`` Hz, rounded to the nearest."""
        return int(round(seconds * self.cfg.rate))
