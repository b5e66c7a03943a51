"""Configuration of the mapping component (defaults identical to ``config/mapping.yaml``)."""

from __future__ import annotations

import dataclasses
import math
from typing import List

from semantic_mapping.cloud import CloudFilterConfig

BOX_MODES = ('minimal', 'pca', 'none')

#: the mapping node's statistical outlier removal neighbours (``cloud.sor_nb_neighbors``): 10
#: rather than the world's 20 (:class:`~semantic_mapping.cloud.CloudFilterConfig`'s default)
#: halves the k-nearest query of every detection; the three evaluation maps (simulator exact and
#: realistic, the real clip) scored the same or better with it
MAPPING_SOR_NEIGHBOURS = 10


def default_cloud() -> CloudFilterConfig:
    """The mapping node's cleaning defaults: :class:`CloudFilterConfig`'s with
    :data:`MAPPING_SOR_NEIGHBOURS` SOR neighbours."""
    return CloudFilterConfig(sor_nb_neighbors=MAPPING_SOR_NEIGHBOURS)

#: COCO classes whose own shape has a large horizontal surface with more of the object above
#: it (a table's top with what stands on it, a seat with its back, a laptop's base with its
#: screen, a monitor's foot with the screen): a single horizontal layer in their observation
#: may be their own surface.
OWN_SURFACE_CLASSES = ['bench', 'chair', 'couch', 'bed', 'dining table', 'toilet', 'laptop', 'tv']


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
            later frames fill in the world model; frames ~1.6x faster there. The finest
            stride: see ``voxel_samples``.
        voxel_samples: each detection is back-projected at the coarsest stride (at least
            ``pixel_stride``) that still puts about this many pixels along a voxel edge
            (``cloud.voxel_size``) at the mask's median depth and leaves its mask ~256 samples
            or more: stride = max(pixel_stride, min(floor(voxel_size * min(fx, fy) /
            (voxel_samples * median depth)), floor(sqrt(mask pixels / 256)))), so near
            objects, whose voxels span many pixels, cost no more than far ones
            (:func:`~semantic_mapping.mapping.pipeline.object_stride`); 0 = always
            ``pixel_stride``.
        exclusive_masks: a pixel covered by the masks of several detections of one frame
            stays only in the smallest of them
            (:func:`~semantic_mapping.mapping.masks.exclusive_masks`: the cup's pixels leave
            the table's coarse mask), unless they overlap so much that they are one object
            with two labels.
        background_gap: an empty depth interval at least this wide (metres) behind the
            object's depth layer separates the object from background seen through or past it
            (the wall behind a chair's backrest), which is cut
            (:func:`~semantic_mapping.mapping.isolate.background_cut`); 0 turns it off.
        background_min_share: the object's depth layer is the nearest one holding at least
            this share (0..1) of the mask's pixels with depth.
        support_cut: cut the horizontal surface the object stands on (floor, table top) and
            what lies under it (:func:`~semantic_mapping.mapping.isolate.support_cut`).
        support_up: the world frame's up direction (3 values; z-up maps, REP 103); also the
            vertical of the background cut's footprint test.
        support_thickness: half-thickness of a horizontal layer, metres (depth noise).
        support_min_share: a horizontal layer holds at least this share (0..1) of the
            observation's surface (its pixels weighted by depth squared).
        support_min_remaining: the support is cut only when at least this share (0..1) of the
            surface lies above it.
        own_surface_classes: labels of objects with a horizontal surface of their own (see
            :data:`OWN_SURFACE_CLASSES`); in theirs only a layer with another layer above it
            is taken for the support, or (``support_surroundings``) a single layer that
            continues around the mask.
        support_surroundings: for ``own_surface_classes``, the pixels within this share of
            the box's shorter side (at least 8 px) around the mask are looked at: a single
            layer that continues there at least as much as the scene drops below it is the
            floor the object stands on, cut
            (:func:`~semantic_mapping.mapping.isolate.continues_around`); 0 = off.
        min_score: detections with a lower score are skipped (counted); NaN/inf scores always.
        max_detections: at most this many detections of one frame are mapped, the
            highest-scored (a runaway detector must not stall the node); 0 = no limit.
        box: oriented box of each detection's cloud in the published ObjectArray: ``none``
            (an empty box, the default: the world node fits the box of every object it holds,
            as its merge step does anyway, and the minimal box of a new object's first view;
            re-identification then checks the class size prior on the detection's points
            instead of its box's corners, which the points lie inside; the three evaluation
            maps came out the same as with ``minimal``), ``minimal`` (Open3D's minimal oriented
            box, thesis 4.4; for a consumer of the per-frame objects that wants boxes) or
            ``pca`` (principal axes, cheaper).
        cloud: voxel size, SOR, ROR and min_points (:class:`~semantic_mapping.cloud.CloudFilterConfig`).
        stamp_jump_reset: when the stamps on /tf (per child frame) or of the frames jump back
            by more than this many seconds (a bag loop without simulated time), the tf buffer
            is cleared (static transforms kept); ROS time jumping back always clears it.
        view_cell: each published ObjectArray carries the frame's depth summary (``view``:
            the nearest valid depth of each ``view_cell`` x ``view_cell`` block of pixels) and
            camera pose, for the world node's change detection; 0 = no view.
        worker_queue: frames that may wait for the mapping worker; beyond it the oldest
            waiting one is dropped (``frames_dropped_busy``). More than 1 lets a burst wait
            (up to that many frames of latency) instead of being dropped; on a 2-core machine
            shared by the whole graph it mapped fewer frames at 30 Hz than 1 (the default).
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
    voxel_samples: int = 3
    exclusive_masks: bool = True
    background_gap: float = 0.2
    background_min_share: float = 0.25
    support_cut: bool = True
    support_up: List[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 1.0])
    support_thickness: float = 0.01
    support_min_share: float = 0.03
    support_min_remaining: float = 0.2
    support_surroundings: float = 0.15
    own_surface_classes: List[str] = dataclasses.field(
        default_factory=lambda: list(OWN_SURFACE_CLASSES))
    min_score: float = 0.0
    max_detections: int = 100
    box: str = 'none'
    cloud: CloudFilterConfig = dataclasses.field(default_factory=default_cloud)
    stamp_jump_reset: float = 1.0
    view_cell: int = 8
    worker_queue: int = 1
    stats_period: float = 1.0
    stats_log_every: float = 30.0

    def __post_init__(self) -> None:
        if not self.world_frame:
            raise ValueError('world_frame must not be empty')
        if self.worker_queue < 1:
            raise ValueError('worker_queue must be >= 1 frame, got %r' % self.worker_queue)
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
        if self.view_cell < 0:
            raise ValueError('view_cell must be >= 0 pixels (0 = no view), got %r'
                             % self.view_cell)
        if self.pixel_stride < 1:
            raise ValueError('pixel_stride must be >= 1, got %r' % self.pixel_stride)
        if self.voxel_samples < 0:
            raise ValueError('voxel_samples must be >= 0 pixels per voxel edge (0 = always '
                             'pixel_stride), got %r' % self.voxel_samples)
        if not self.background_gap >= 0.0:
            raise ValueError('background_gap must be >= 0 metres (0 = off), got %r'
                             % self.background_gap)
        for name in ('background_min_share', 'support_min_share', 'support_min_remaining'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError('%s must be a share in [0, 1], got %r'
                                 % (name, getattr(self, name)))
        if len(self.support_up) != 3 or not all(math.isfinite(v) for v in self.support_up) \
                or not any(v != 0.0 for v in self.support_up):
            raise ValueError('support_up must be 3 finite values, not all 0, got %r'
                             % (self.support_up,))
        if not self.support_surroundings >= 0.0:
            raise ValueError('support_surroundings must be >= 0 (a share of the box; 0 = off), '
                             'got %r' % self.support_surroundings)
        if not self.support_thickness > 0.0:
            raise ValueError('support_thickness must be > 0 metres, got %r'
                             % self.support_thickness)
        if self.max_detections < 0:
            raise ValueError('max_detections must be >= 0 (0 = no limit), got %r'
                             % self.max_detections)
        if self.box not in BOX_MODES:
            raise ValueError('box must be one of %s, got %r' % (', '.join(BOX_MODES), self.box))
        if isinstance(self.cloud, dict):   # given in part: the other fields keep our defaults
            self.cloud = dataclasses.replace(default_cloud(), **self.cloud)
