"""Per-object and per-frame mapping: detection + depth + ``T_world_camera`` -> ObjectRecords."""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, List, Optional, Tuple

import cv2
import numpy as np

from semantic_mapping.cloud import STAGES, clean_cloud, oriented_box, pca_box
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.mapping.config import MappingConfig
from semantic_mapping.mapping.depth import decode_depth
from semantic_mapping.mapping.isolate import background_cut, support_cut, under_footprint
from semantic_mapping.mapping.masks import erode_mask, exclusive_masks
from semantic_mapping.mapping.projection import project_masked, transform_points
from semantic_mapping.timing import StageStats
from semantic_mapping.types import DetectionFrame, Instance, ObjectRecord, OrientedBox


class FrameError(ValueError):
    """A frame cannot be mapped at all (bad transform, sizes that do not fit); the text says
    what was wrong and what to do."""


@dataclasses.dataclass
class InstanceResult:
    """What became of one detection.

    Attributes:
        obj: the object, or None when it was dropped.
        counts: points after each stage: ``mask`` (mask pixels), ``exclusive`` (pixels not
            left to a smaller detection's mask; when ``exclusive_masks`` and the frame has
            several detections), ``eroded`` (after erosion), ``projected`` (with valid
            depth), ``background`` (after the background cut; when ``background_gap`` > 0),
            ``support`` (after the support cut and the second background cut; when
            ``support_cut``), then
            :data:`semantic_mapping.cloud.STAGES` after ``input`` (``finite``, ``voxel``,
            ``sor``, ``ror``).
        reason: why it was dropped, '' if kept: ``low_score`` (below ``min_score``),
            ``bad_score`` (NaN or infinite score), ``too_many`` (beyond ``max_detections``
            in the frame), ``too_few_points`` (fewer than ``cloud.min_points`` left).
    """

    obj: Optional[ObjectRecord]
    counts: Dict[str, int]
    reason: str = ''


@dataclasses.dataclass
class FrameResult:
    """All detections of one frame: ``objects`` (kept, in detection order), ``instances``
    (one :class:`InstanceResult` per detection, same order as the frame's instances) and
    ``warnings`` (``(kind, text)``: what was wrong with the frame's input although it was
    mapped, and what to do; kinds ``too_many`` (more detections than ``max_detections``),
    ``no_depth`` (no valid depth under any detection), ``bad_detection`` (added by the node:
    detections it could not decode))."""

    objects: List[ObjectRecord]
    instances: List[InstanceResult]
    warnings: List[Tuple[str, str]] = dataclasses.field(default_factory=list)

    def dropped(self) -> Dict[str, int]:
        """Number of dropped detections per reason."""
        out: Dict[str, int] = {}
        for r in self.instances:
            if r.obj is None:
                out[r.reason] = out.get(r.reason, 0) + 1
        return out


def check_transform(T_world_camera: np.ndarray) -> np.ndarray:
    """The transform as a (4, 4) float64 array; FrameError when it is not a finite rigid one."""
    T = np.asarray(T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FrameError('T_world_camera must be a finite 4x4 matrix, got shape %s' % (T.shape,))
    R = T[:3, :3]
    if float(np.abs(R @ R.T - np.eye(3)).max()) > 1e-2 \
            or float(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max()) > 1e-8:
        raise FrameError('T_world_camera is not a rigid transform (rotation not orthonormal or '
                         'last row not [0 0 0 1])')
    return T


def check_frame(frame: DetectionFrame) -> None:
    """FrameError when the intrinsics are unusable or the depth or a mask does not fit."""
    intr = frame.intrinsics
    try:
        intr.validate()
    except ValueError as exc:
        raise FrameError(str(exc))
    depth = np.asarray(frame.depth)
    if depth.ndim != 2 or depth.shape != (intr.height, intr.width):
        raise FrameError('depth image is %s but camera_info says %dx%d (width x height); depth '
                         'must be registered to the colour image (e.g. aligned_depth_to_color)'
                         % ('x'.join(str(s) for s in depth.shape[::-1]), intr.width, intr.height))
    h, w = depth.shape
    for inst in frame.instances:
        x, y, bw, bh = (int(v) for v in inst.box)
        if x < 0 or y < 0 or x + bw > w or y + bh > h:
            raise FrameError('detection %r box (x=%d, y=%d, w=%d, h=%d) lies outside the %dx%d '
                             'depth image; the colour and depth images must have the same size'
                             % (inst.label, x, y, bw, bh, w, h))
        if np.asarray(inst.mask).shape != (bh, bw):
            raise FrameError('detection %r mask is %s, its box is %dx%d (width x height)'
                             % (inst.label, np.asarray(inst.mask).shape[::-1], bw, bh))


def _box(points: np.ndarray, mode: str) -> OrientedBox:
    if mode == 'minimal':
        return oriented_box(points)
    if mode == 'pca':
        return pca_box(points)
    return OrientedBox.empty()


def _cut_background(pts: np.ndarray, z: np.ndarray, T_world_camera: np.ndarray,
                    cfg: MappingConfig) -> Tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) and their camera depths (N,) without the background behind the
    object's depth layer, except what lies under the object's footprint (grown by half a
    gap)."""
    keep = background_cut(z, cfg.background_gap, cfg.background_min_share)
    if keep.all():
        return pts, z
    keep |= under_footprint(pts, keep, cfg.support_up, np.asarray(T_world_camera)[:3, 2],
                            0.5 * cfg.background_gap)
    return pts[keep], z[keep]


def score_refusal(score: float, cfg: MappingConfig) -> str:
    """Why a detection's score keeps it out of the map: ``bad_score`` (NaN or infinite),
    ``low_score`` (below ``cfg.min_score``), '' when it is mapped."""
    if not math.isfinite(score):
        return 'bad_score'
    return 'low_score' if score < cfg.min_score else ''


#: The surroundings of a mask (:func:`surroundings`) are at least this many pixels wide.
SURROUNDINGS_MIN_PX = 8


#: :func:`object_stride` reads the depth of every this many-th mask pixel per direction
STRIDE_PROBE_PX = 8
#: :func:`object_stride` keeps mask pixels / stride^2 at least this large, about this many
#: samples (fewer where depth is missing): small objects, whose voxels are mostly boundary
#: voxels that the mask covers in part, keep ``pixel_stride``; it also keeps the background
#: cut's depth histogram (:func:`~semantic_mapping.mapping.isolate.background_cut`) from
#: becoming so sparse that a few stray pixels close a gap
STRIDE_MIN_SAMPLES = 256


def object_stride(depth: np.ndarray, mask: np.ndarray, intr: CameraIntrinsics,
                  cfg: MappingConfig) -> int:
    """The pixel stride one detection is back-projected at (``cfg.voxel_samples``).

    The coarsest stride, at least ``cfg.pixel_stride``, that still puts ``cfg.voxel_samples``
    pixels along a voxel edge at the mask's median depth and keeps mask pixels / stride^2 at
    least :data:`STRIDE_MIN_SAMPLES`: max(pixel_stride, min(floor(voxel_size * min(fx, fy)
    / (voxel_samples * median depth)), floor(sqrt(mask pixels / STRIDE_MIN_SAMPLES)))). The
    median is taken over every :data:`STRIDE_PROBE_PX`-th mask pixel per direction with valid
    depth (all of them when that grid misses the mask). ``cfg.pixel_stride`` when
    ``voxel_samples`` or the voxel size is 0 or no mask pixel has valid depth.

    Args:
        depth: (h, w) uint16 raw or float32 metres, the box's crop of the depth image.
        mask: (h, w) bool, the pixels to map.
        intr: colour intrinsics (fx, fy in pixels).
        cfg: mapping parameters.

    Returns:
        The stride, pixels (>= 1).
    """
    base = int(cfg.pixel_stride)
    voxel = float(cfg.cloud.voxel_size)
    if cfg.voxel_samples <= 0 or voxel <= 0.0:
        return base
    m = np.asarray(mask, dtype=bool)
    cap = int(math.floor(math.sqrt(np.count_nonzero(m) / STRIDE_MIN_SAMPLES)))
    if cap <= base:
        return base
    step = STRIDE_PROBE_PX
    raw = np.asarray(depth)[::step, ::step][m[::step, ::step]]
    if not raw.size:
        raw = np.asarray(depth)[m]
    z = decode_depth(raw, cfg.depth_scale, cfg.min_depth, cfg.max_depth)
    z = z[np.isfinite(z)]
    if not z.size:
        return base
    f = min(float(intr.fx), float(intr.fy))
    stride = int(math.floor(voxel * f / (cfg.voxel_samples * float(np.median(z)))))
    return max(base, min(stride, cap))


def surroundings(depth: np.ndarray, box: Tuple[int, int, int, int], mask: np.ndarray,
                 intr: CameraIntrinsics, T_world_camera: np.ndarray, cfg: MappingConfig,
                 stride: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """Heights and weights of the pixels around a mask: those within ``r`` pixels of it
    (square neighbourhood), outside it, ``r`` = max(:data:`SURROUNDINGS_MIN_PX`,
    ``cfg.support_surroundings`` x the box's shorter side), every ``stride``-th
    (``cfg.pixel_stride``-th when 0) per direction, with valid depth.

    Args:
        depth: (H, W) uint16 raw or float32 metres, registered to the colour image.
        box: (x, y, w, h) pixels, the mask's box (inside the image).
        mask: (h, w) bool, the object's pixels in the box.
        intr: colour intrinsics.
        T_world_camera: (4, 4) camera (optical frame) -> world.
        cfg: mapping parameters (``support_up``, ``support_surroundings``, depth range).
        stride: pixels per sample per direction (the object's :func:`object_stride`).

    Returns:
        ((M,) float64 heights along ``support_up``, metres; (M,) float64 weights, depth
        squared, m^2).
    """
    x, y, w, h = (int(v) for v in box)
    H, W = depth.shape[:2]
    r = max(SURROUNDINGS_MIN_PX, int(round(cfg.support_surroundings * min(w, h))))
    x0, y0, x1, y1 = max(x - r, 0), max(y - r, 0), min(x + w + r, W), min(y + h + r, H)
    inner = np.zeros((y1 - y0, x1 - x0), np.uint8)
    inner[y - y0:y - y0 + h, x - x0:x - x0 + w] = np.asarray(mask, dtype=bool)
    ring = cv2.dilate(inner, np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > inner
    pts = project_masked(depth[y0:y1, x0:x1], ring, intr, (x0, y0),
                         int(stride) or cfg.pixel_stride, cfg.depth_scale, cfg.min_depth,
                         cfg.max_depth)
    up = np.asarray(cfg.support_up, dtype=np.float64)
    up /= np.linalg.norm(up)
    z = pts[:, 2].astype(np.float64)
    return transform_points(pts, T_world_camera).astype(np.float64) @ up, z * z


def map_instance(inst: Instance, depth: np.ndarray, intr: CameraIntrinsics,
                 T_world_camera: np.ndarray, cfg: MappingConfig, stamp: float = 0.0,
                 stats: Optional[StageStats] = None,
                 mask: Optional[np.ndarray] = None) -> InstanceResult:
    """One detection -> one cleaned world-frame object (or the reason it was dropped).

    Erode the mask, back-project its strided pixels with valid depth, transform them to the
    world frame, cut the background behind the object's depth layer (``background_gap``;
    what lies under the object's footprint stays), cut the support the object stands on
    (``support_cut``; pixels weighted by depth squared: area shares) and, when that cut
    something, the background again (the support may have bridged the depth gap to it),
    voxel-downsample, remove statistical and radius outliers, fit the box. Every step keeps
    the points' order (row-major pixel order, then Open3D's voxel order), so the same input
    gives the same object. The box and mask are assumed to fit the depth image (see
    :func:`check_frame`).

    Args:
        inst: the detection (its mask is cropped to its box).
        depth: (H, W) uint16 raw or float32 metres, registered to the colour image.
        intr: colour intrinsics.
        T_world_camera: (4, 4) camera (optical frame) -> world.
        cfg: mapping parameters.
        stamp: image time, seconds (the object's stamp, first_seen and last_seen).
        stats: optional; stages ``project`` and ``filter`` are timed into it.
        mask: (h, w) bool, the pixels to map instead of ``inst.mask`` (:func:`map_frame`
            passes the frame's exclusive masks); counted as ``exclusive``.
    """
    stats = stats if stats is not None else StageStats()
    counts: Dict[str, int] = {}
    own = np.asarray(inst.mask, dtype=bool)
    counts['mask'] = int(np.count_nonzero(own))
    if mask is None:
        mask = own
    else:
        mask = np.asarray(mask, dtype=bool)
        counts['exclusive'] = int(np.count_nonzero(mask))
    refused = score_refusal(inst.score, cfg)
    if refused:
        return InstanceResult(None, counts, refused)
    with stats.time('project'):
        x, y, w, h = (int(v) for v in inst.box)
        silhouette = mask
        mask = erode_mask(mask, cfg.erosion_kernel, cfg.erosion_iterations)
        counts['eroded'] = int(np.count_nonzero(mask))
        crop = depth[y:y + h, x:x + w]
        stride = object_stride(crop, mask, intr, cfg)
        pts = project_masked(crop, mask, intr, (x, y), stride, cfg.depth_scale, cfg.min_depth,
                             cfg.max_depth)
        counts['projected'] = int(pts.shape[0])
        z = pts[:, 2]
        pts = transform_points(pts, T_world_camera)
        if cfg.background_gap > 0.0:
            pts, z = _cut_background(pts, z, T_world_camera, cfg)
            counts['background'] = int(pts.shape[0])
        if cfg.support_cut:
            around = None
            if cfg.support_surroundings > 0.0:
                def around():
                    return surroundings(depth, (x, y, w, h), silhouette, intr, T_world_camera,
                                        cfg, stride)
            keep = support_cut(pts, z * z, cfg.support_up, cfg.support_thickness,
                               cfg.support_min_share, cfg.support_min_remaining,
                               inst.label in cfg.own_surface_classes, around)
            if not keep.all():
                pts, z = pts[keep], z[keep]
                if cfg.background_gap > 0.0:
                    # the support may have joined the object to what stands behind it (the
                    # floor running from a chair's legs to the wall): the gap shows now
                    pts, z = _cut_background(pts, z, T_world_camera, cfg)
            counts['support'] = int(pts.shape[0])
    with stats.time('filter'):
        pts, stage_counts = clean_cloud(pts, cfg.cloud)
    counts.update((k, stage_counts[k]) for k in STAGES[1:])
    if pts.shape[0] < cfg.cloud.min_points:
        return InstanceResult(None, counts, 'too_few_points')
    with stats.time('box'):
        box = _box(pts, cfg.box)
    centroid = pts.sum(axis=0, dtype=np.float64) / pts.shape[0]
    obj = ObjectRecord(label=inst.label, class_id=int(inst.class_id), score=float(inst.score),
                       points=pts, centroid=centroid, box=box,
                       frame_id=cfg.world_frame, stamp=stamp, track_id=int(inst.track_id), id=0,
                       first_seen=stamp, last_seen=stamp, n_detections=1)
    return InstanceResult(obj, counts)


def _valid_depth_fraction(depth: np.ndarray, cfg: MappingConfig) -> float:
    z = decode_depth(depth, cfg.depth_scale, cfg.min_depth, cfg.max_depth)
    return float(np.count_nonzero(np.isfinite(z))) / max(z.size, 1)


def map_frame(frame: DetectionFrame, T_world_camera: np.ndarray, cfg: MappingConfig,
              stats: Optional[StageStats] = None) -> FrameResult:
    """Every detection of a frame -> world-frame objects (thesis 5.3: one result per frame).

    With more than ``cfg.max_detections`` detections only the highest-scored ones are mapped
    (the others get reason ``too_many``). With ``cfg.exclusive_masks`` a pixel in the masks of
    several mapped detections is mapped only with the smallest of them
    (:func:`~semantic_mapping.mapping.masks.exclusive_masks`). The result's ``warnings`` say
    when the frame was mapped but its input looks wrong: too many detections, or no valid
    depth under any detection (all 0/NaN/inf or outside [min_depth, max_depth]).

    Args:
        frame: detections, depth and intrinsics of one colour image.
        T_world_camera: (4, 4) float, the camera's optical frame in ``cfg.world_frame`` at
            ``frame.stamp``.
        cfg: mapping parameters.
        stats: optional StageStats for the ``project``, ``filter`` and ``box`` stages.

    Raises:
        FrameError: unusable intrinsics, depth/camera_info or box/depth size mismatch, or a
            transform that is not a finite rigid 4x4 matrix. Nothing is mapped then.
    """
    check_frame(frame)
    T = check_transform(T_world_camera)
    instances = frame.instances
    warnings: List[Tuple[str, str]] = []
    skip = set()
    if cfg.max_detections and len(instances) > cfg.max_detections:
        scores = np.array([i.score if math.isfinite(i.score) else -np.inf for i in instances])
        order = np.argsort(-scores, kind='stable')
        skip = set(int(j) for j in order[cfg.max_detections:])
        n, cap = len(instances), cfg.max_detections
        warnings.append(('too_many', '%d detections in one frame, more than max_detections = %d: '
                         'mapped the %d highest-scored, skipped %d (raise max_detections, or '
                         "check the detector's score threshold and NMS)" % (n, cap, cap, n - cap)))
    masks: List[Optional[np.ndarray]] = [None] * len(instances)
    if cfg.exclusive_masks:
        mapped = [j for j, inst in enumerate(instances)
                  if j not in skip and not score_refusal(inst.score, cfg)]
        if len(mapped) > 1:
            for j, m in zip(mapped, exclusive_masks([instances[j].box for j in mapped],
                                                    [instances[j].mask for j in mapped])):
                masks[j] = m
    results = []
    for j, inst in enumerate(instances):
        if j in skip:
            results.append(InstanceResult(None, {'mask': int(np.count_nonzero(inst.mask))},
                                          'too_many'))
        else:
            results.append(map_instance(inst, frame.depth, frame.intrinsics, T, cfg, frame.stamp,
                                        stats, masks[j]))
    tried = [r for r in results if 'projected' in r.counts]
    if tried and all(r.counts['projected'] == 0 for r in tried) \
            and any(r.counts.get('eroded', 0) > 0 for r in tried):
        valid = 100.0 * _valid_depth_fraction(frame.depth, cfg)
        warnings.append(('no_depth', 'no valid depth under any of the %d detections (%.1f %% of '
                         'the depth image is valid: not 0/NaN/inf and within %g-%g m): check the '
                         'depth encoding and depth_scale (16UC1: %g m per unit), min_depth and '
                         'max_depth, and that depth is registered to the colour image'
                         % (len(tried), valid, cfg.min_depth, cfg.max_depth, cfg.depth_scale)))
    return FrameResult(objects=[r.obj for r in results if r.obj is not None], instances=results,
                       warnings=warnings)
