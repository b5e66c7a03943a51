"""Configuration of the mapping component (defaults identical to ``config/mapping.yaml``)."""

from __future__ import annotations

import dataclasses

from semantic_mapping.cloud import CloudFilterConfig

BOX_MODES = ('minimal', 'pca', 'none')


@dataclasses.dataclass
class MappingConfig:
    """Parameters of the mapping node and its core.

    Attributes:
        world_frame: fixed frame the objects are published in (tf2 target frame).
        tf_timeout: seconds to wait for ``T_world_camera`` at the image stamp before the frame
            is dropped; 0 = only what the buffer already holds.
        tf_cache_time: seconds of transforms the tf2 buffer keeps; frames older than this
            behind the newest transform are dropped ("too old").
        depth_scale: metres per unit of 16UC1 depth (0.001 = millimetres); 32FC1 is metres.
        min_depth, max_depth: valid depth range, metres; depth outside it (and 0, NaN, inf)
            makes no point.
        undistort: back-project through the lens distortion of camera_info (its D, for the
            ``plumb_bob``, ``rational_polynomial`` and ``equidistant`` models; see
            :mod:`~semantic_mapping.mapping.camera_model`) instead of K alone; read where
            camera_info is converted (the mapping node, the offline mapper). False ignores D
            (images already rectified but published with the raw camera's camera_info).
        erosion_kernel: side of the square erosion kernel in pixels (thesis 4.2.3, depth
            bleeding); 0 or 1 turns erosion off.
        erosion_iterations: times the erosion is applied; 0 turns it off.
        pixel_stride: back-project every n-th pixel in each direction (1 = every pixel, as
            the thesis). A 0.03 m voxel spans 6-17 pixels at 1-3 m (fx ~ 585), so 2 quarters
            projection and voxelization work and loses only voxels that few pixels reached
            (boundaries, thin parts): 6-18 % fewer per object in bench/bench_mapping.py, which
            later frames fill in the world model; frames ~1.6x faster there.
        min_score: detections with a lower score are skipped (counted); NaN/inf scores always.
        max_detections: at most this many detections of one frame are mapped, the
            highest-scored (a runaway detector must not stall the node); 0 = no limit.
        box: oriented box of each object: ``minimal`` (Open3D's minimal oriented box, thesis
            4.4), ``pca`` (principal axes, cheaper) or ``none`` (empty box; the world node
            computes boxes when it merges).
        cloud: voxel size, SOR, ROR and min_points (:class:`~semantic_mapping.cloud.CloudFilterConfig`).
        stamp_jump_reset: when the stamps on /tf (per child frame) or of the frames jump back
            by more than this many seconds (a bag loop without simulated time), the tf buffer
            is cleared (static transforms kept); ROS time jumping back always clears it.
        stats_period: seconds between /diagnostics messages; 0 = off.
        stats_log_every: seconds between timing log lines; 0 = never.
    """

    world_frame: str = 'map'
    tf_timeout: float = 0.1
    tf_cache_time: float = 10.0
    depth_scale: float = 0.001
    min_depth: float = 0.1
    max_depth: float = 6.0
    undistort: bool = True
    erosion_kernel: int = 5
    erosion_iterations: int = 1
    pixel_stride: int = 2
    min_score: float = 0.0
    max_detections: int = 100
    box: str = 'minimal'
    cloud: CloudFilterConfig = dataclasses.field(default_factory=CloudFilterConfig)
    stamp_jump_reset: float = 1.0
    stats_period: float = 1.0
    stats_log_every: float = 30.0

    def __post_init__(self) -> None:
        if not self.world_frame:
            raise ValueError('world_frame must not be empty')
        if not self.tf_timeout >= 0.0:
            raise ValueError('tf_timeout must be >= 0 seconds, got %r' % self.tf_timeout)
        if not self.tf_cache_time > 0.0:
            raise ValueError('tf_cache_time must be > 0 seconds, got %r' % self.tf_cache_time)
        if not self.depth_scale > 0.0:
            raise ValueError('depth_scale must be > 0 metres per unit, got %r' % self.depth_scale)
        if not 0.0 <= self.min_depth < self.max_depth:
            raise ValueError('need 0 <= min_depth < max_depth, got %r and %r'
                             % (self.min_depth, self.max_depth))
        if self.erosion_kernel < 0 or self.erosion_iterations < 0:
            raise ValueError('erosion_kernel and erosion_iterations must be >= 0 (0 = off), got '
                             '%r and %r' % (self.erosion_kernel, self.erosion_iterations))
        if self.pixel_stride < 1:
            raise ValueError('pixel_stride must be >= 1, got %r' % self.pixel_stride)
        if self.max_detections < 0:
            raise ValueError('max_detections must be >= 0 (0 = no limit), got %r'
                             % self.max_detections)
        if self.box not in BOX_MODES:
            raise ValueError('box must be one of %s, got %r' % (', '.join(BOX_MODES), self.box))
        if isinstance(self.cloud, dict):
            self.cloud = CloudFilterConfig(**self.cloud)
