"""A reference cloud of a real scene: depth frames fused with their camera poses.

The evaluation (thesis chapter 7) takes the ground-truth objects as the part of a reference
scene cloud inside each annotated box. For a real recording there is no exact scene, so the
reference is built from the recording itself: every depth frame is integrated into Open3D's
TSDF volume (a truncated signed distance field, KinectFusion's method) at its camera pose, and
the volume's zero crossing is extracted as points. Averaging many frames removes most of the
depth noise and flying pixels a single frame has; what no frame saw is not in the cloud.

Contract: depth is (H, W) uint16 millimetres (0 = missing) or float32 metres (0 / NaN =
missing), ``rgb`` (H, W, 3) uint8 or None, ``T_world_camera`` (4, 4) float64 (camera optical
frame -> world), metres throughout. Example::

    fusion = ReferenceFusion(ReferenceConfig(voxel=0.01))
    for depth, rgb, intr, T in frames:
        fusion.integrate(depth, intr, T, rgb)
    points, colours = fusion.extract()          # (N, 3) float64 m, (N, 3) float64 0..1
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

import numpy as np
import open3d as o3d

from semantic_mapping.geometry import CameraIntrinsics


@dataclasses.dataclass
class ReferenceConfig:
    """TSDF fusion settings.

    Attributes:
        voxel: TSDF voxel edge, metres (the cloud's resolution; 0.01 suits a room).
        truncation: signed-distance truncation, metres (3-5 voxels: thinner surfaces survive,
            more noise passes).
        max_depth: depth readings beyond this are ignored, metres (Kinect-class sensors are
            noisy past ~4 m).
        min_depth: depth readings nearer than this are ignored, metres.
        every: integrate every n-th frame (1 = all).
    """

    voxel: float = 0.01
    truncation: float = 0.04
    max_depth: float = 4.0
    min_depth: float = 0.2
    every: int = 1

    def validate(self) -> None:
        """Raise ValueError naming the first bad value."""
        if not self.voxel > 0.0:
            raise ValueError('voxel must be > 0 metres, got %r' % (self.voxel,))
        if not self.truncation >= self.voxel:
            raise ValueError('truncation (%r m) must be at least one voxel (%r m)'
                             % (self.truncation, self.voxel))
        if not self.max_depth > self.min_depth >= 0.0:
            raise ValueError('need 0 <= min_depth < max_depth, got %r, %r'
                             % (self.min_depth, self.max_depth))
        if int(self.every) < 1:
            raise ValueError('every must be >= 1, got %r' % (self.every,))


class ReferenceFusion:
    """Integrates depth frames into a TSDF volume; :meth:`extract` gives the fused points.

    Attributes:
        cfg: the settings.
        frames: frames integrated so far.
    """

    def __init__(self, cfg: Optional[ReferenceConfig] = None):
        self.cfg = cfg or ReferenceConfig()
        self.cfg.validate()
        self.frames = 0
        self._volume = o3d.pipelines.integration.ScalableTSDFVolume(
            voxel_length=float(self.cfg.voxel), sdf_trunc=float(self.cfg.truncation),
            color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8)

    def integrate(self, depth: np.ndarray, intrinsics: CameraIntrinsics,
                  T_world_camera: np.ndarray, rgb: Optional[np.ndarray] = None) -> None:
        """Fuse one frame.

        Args:
            depth: (H, W) uint16 millimetres or float32 metres; 0 and NaN are missing.
            intrinsics: the depth image's pinhole intrinsics (its size must be (W, H)).
            T_world_camera: (4, 4) pose of the depth image's optical frame in the world.
            rgb: (H, W, 3) uint8 colour registered to the depth, or None (grey points).

        Raises:
            ValueError: shapes or dtypes that do not match the contract.
        """
        metres = depth_in_metres(depth)
        h, w = metres.shape
        if (intrinsics.width, intrinsics.height) != (w, h):
            raise ValueError('depth is %dx%d but the intrinsics are for %dx%d'
                             % (w, h, intrinsics.width, intrinsics.height))
        T = np.asarray(T_world_camera, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError('T_world_camera must be a finite (4, 4) matrix, got shape %s'
                             % (T.shape,))
        if rgb is None:
            rgb = np.full((h, w, 3), 128, dtype=np.uint8)
        if rgb.shape != (h, w, 3) or rgb.dtype != np.uint8:
            raise ValueError('rgb must be (%d, %d, 3) uint8, got %s %s'
                             % (h, w, rgb.shape, rgb.dtype))
        metres = np.where((metres >= self.cfg.min_depth) & (metres <= self.cfg.max_depth),
                          metres, 0.0).astype(np.float32)
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)), o3d.geometry.Image(metres),
            depth_scale=1.0, depth_trunc=float(self.cfg.max_depth),
            convert_rgb_to_intensity=False)
        pinhole = o3d.camera.PinholeCameraIntrinsic(w, h, intrinsics.fx, intrinsics.fy,
                                                    intrinsics.cx, intrinsics.cy)
        self._volume.integrate(rgbd, pinhole, np.linalg.inv(T))
        self.frames += 1

    def extract(self) -> Tuple[np.ndarray, np.ndarray]:
        """The fused surface: ((N, 3) float64 points in metres, (N, 3) float64 colours 0..1)."""
        pc = self._volume.extract_point_cloud()
        return np.asarray(pc.points).copy(), np.clip(np.asarray(pc.colors), 0.0, 1.0).copy()


def depth_in_metres(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres or float32 metres -> (H, W) float32 metres, 0 where missing."""
    if depth.ndim != 2:
        raise ValueError('depth must be a 2-D image, got shape %s' % (depth.shape,))
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) * np.float32(0.001)
    if depth.dtype == np.float32:
        return np.where(np.isfinite(depth), depth, np.float32(0.0)).astype(np.float32)
    raise ValueError('depth must be uint16 millimetres or float32 metres, got %s' % depth.dtype)


def write_cloud(path: str, points: np.ndarray, colours: Optional[np.ndarray] = None) -> None:
    """Write (N, 3) points (and (N, 3) colours 0..1) as a binary PLY (or PCD by extension)."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if colours is not None and len(colours):
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colours, np.float64))
    if not o3d.io.write_point_cloud(path, pc, write_ascii=False):
        raise OSError('could not write the point cloud %s' % path)
