"""Configuration of the detection node (defaults identical to ``config/detection.yaml``)."""

from __future__ import annotations

import dataclasses
import os
from typing import List


@dataclasses.dataclass
class TrackerConfig:
    """ByteTrack thresholds (defaults from the ByteTrack paper and its reference code, except
    ``new_track_thresh``).

    Attributes:
        track_high_thresh: detections scoring at least this are "high" (first association).
        track_low_thresh: detections below this are discarded; between low and high they are
            "low" (second association only).
        new_track_thresh: an unmatched high detection scoring at least this starts a track
            (unconfirmed: published from the next frame that matches it; see
            :mod:`~semantic_mapping.detection.bytetrack`). 0.5 = ``track_high_thresh``: every
            detection the tracker calls confident can start a track, so a chair the model
            scores 0.50-0.59 in every frame reaches the map. The reference code's 0.6
            (high + 0.1) kept such objects out for good; the unconfirmed stage already keeps
            out one-frame false positives. Values below ``track_high_thresh`` act as it
            (only high detections start tracks).
        match_thresh: first association: maximum IoU distance (1 - IoU) for a match.
        second_match_thresh: second association (low detections): maximum IoU distance.
        unconfirmed_match_thresh: unconfirmed tracks vs remaining high detections.
        fuse_score: first association cost uses IoU x score (the reference code's option).
        class_aware: a track only matches detections of its own class (the paper tracks one
            class; with many classes this keeps a chair's ID from passing to a table).
        track_buffer: frames a lost track is kept at ``frame_rate`` (scaled by frame_rate / 30).
        frame_rate: camera frame rate, Hz, used to scale ``track_buffer``.
    """

    track_high_thresh: float = 0.5
    track_low_thresh: float = 0.1
    new_track_thresh: float = 0.5
    match_thresh: float = 0.8
    second_match_thresh: float = 0.5
    unconfirmed_match_thresh: float = 0.7
    fuse_score: bool = True
    class_aware: bool = True
    track_buffer: int = 30
    frame_rate: float = 30.0

    def __post_init__(self) -> None:
        for name in ('track_high_thresh', 'track_low_thresh', 'new_track_thresh', 'match_thresh',
                     'second_match_thresh', 'unconfirmed_match_thresh'):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError('%s must be in [0, 1], got %r' % (name, v))
        if self.track_low_thresh > self.track_high_thresh:
            raise ValueError('track_low_thresh (%r) must not exceed track_high_thresh (%r)'
                             % (self.track_low_thresh, self.track_high_thresh))
        if self.track_buffer < 0:
            raise ValueError('track_buffer must be >= 0 frames, got %r' % self.track_buffer)
        if self.frame_rate <= 0:
            raise ValueError('frame_rate must be > 0 Hz, got %r' % self.frame_rate)


#: ``ground_truth.preset`` names: ``exact`` (every imperfection at its own value, by default 0)
#: and ``realistic`` (:data:`REALISTIC_PRESET`)
GROUND_TRUTH_PRESETS = ('exact', 'realistic')

#: The ``realistic`` preset: the ground-truth backend made to fail as the shared YOLOv8n-seg
#: model (int8, 320 px input) fails on real frames. The values and why:
#:
#: - ``mask_stride`` 8: YOLOv8-seg's prototypes are 1/4 of the network input, the input is 320
#:   px for a 640 px image, so one prototype pixel spans 8 x 8 image pixels; the mask is the
#:   area share per cell, bilinearly upsampled and thresholded at 0.5 (Ultralytics'
#:   ``retina_masks`` path), cropped to the box.
#: - ``mask_close_cells`` 1, ``mask_close_rel`` 0.1, ``mask_fill_holes``: a mask head built from
#:   32 prototypes at that resolution draws no gap of a cell or two and no hole, and resolves a
#:   shape only to a fraction of the object's size; it covers them (between slats, through a
#:   backrest, between legs close together). Closing by max(1 cell, 0.1 x the box's shorter
#:   side) and filling enclosed holes at the cell grid, over background only. 0.1 was chosen
#:   from 0 / 1 cell / 2 cells / 0.1 by the background share of the chair and table masks on
#:   the real frames (below).
#: - ``misregistration_px`` 1.5: colour and depth 1-2 px apart (a calibrated RealSense; the
#:   direction is drawn from the seed, constant for the run).
#: - the score model (``score_mean`` x L / (L + ``score_half_size_px``) + ``score_view_std``
#:   x a smooth per-object function of the view + ``score_std`` x per-frame noise, missed below
#:   ``score_floor``, the decoder's ``conf_threshold``): the maximum-likelihood fit to the shared
#:   model on the real clip, the misses included (1438 visible object-frames, 638 missed: s_max
#:   0.83, L_half 141 px, sigma 0.297); the flicker 0.061 is the measured frame-to-frame change
#:   of one object's score, the rest of sigma the drift with the view (``score_object_std``
#:   0: a per-object constant cannot be told from the drift on a clip that sees each object
#:   from one view).
#:
#: Calibration: ``tools/mask_realism --real rk_reg.bag --annotations
#: data/redkitchen/annotations.json --sim lab.bag --fit`` (redkitchen frames 0-299, depth
#: registered to colour; the simulator's lab bag, 1200 frames, noise ``realsense``). Share of
#: mask pixels more than 0.3 m behind the mask's median depth, chair / dining table / cup: real
#: with the shared model 13.0 / 10.1 / 1.9 %; the presets on the real frames (a ground-truth
#: instance image from the annotated boxes) exact 0.1 / 7.8 / 0.0 %, realistic 9.9 / 11.5 /
#: 0.1 %; the lab exact 7.5 / 18.8 / 1.5 %, realistic 12.8 / 22.5 / 2.8 %. Scores (median):
#: real 0.50 / 0.55 / 0.50, lab realistic 0.47 / 0.50 / 0.39. Visible objects found: real 56 %
#: (chairs 54, tables 76, cups 86), lab realistic 56 % (56, 54, 54). Score flicker / spread
#: within / between chains: real 0.061 / 0.110 / 0.134, lab realistic 0.059 / 0.108 / 0.126.
#: Not modelled: how much of an object is visible (whole small objects are missed more often
#: than real, slivers of large ones less often), table masks hanging over the chairs under the
#: table, label confusion and false positives.
REALISTIC_PRESET = {
    'mask_stride': 8,
    'mask_close_cells': 1,
    'mask_close_rel': 0.1,
    'mask_fill_holes': True,
    'misregistration_px': 1.5,
    'score_mean': 0.83,
    'score_half_size_px': 141.0,
    'score_std': 0.061,
    'score_view_std': 0.29,
    'score_min': 0.0,
    'score_floor': 0.25,
}


@dataclasses.dataclass
class GroundTruthConfig:
    """Imperfections of the ground-truth backend (``preset: exact`` with every imperfection at
    0, the default, is exact ground truth).

    Attributes:
        preset: ``exact`` (the parameters below as they are) or ``realistic``: every parameter
            named in :data:`REALISTIC_PRESET` that is still at its default here takes the
            preset's value (one set to something else keeps it); :meth:`resolved` gives the
            parameters in force.
        seed: seed of the backend's random generators (one sequence per node run).
        mask_dilation_px: grow (> 0) or shrink (< 0) every mask by this many pixels.
        boundary_jitter: probability that a pixel on the mask boundary flips (0..1).
        miss_prob: probability that an instance is not detected in a frame (0..1).
        false_positive_rate: expected new false positives per frame.
        false_positive_frames: frames a false positive lives (it drifts a little each frame).
        confusion_prob: probability that an instance gets a look-alike class (0..1).
        score_mean, score_std: scores ~ N(mean, std) clipped to [score_min, 1]; std 0 and mean
            1 give 1.0. With the score model (below) ``score_mean`` is the score of a large
            object and ``score_std`` the frame-to-frame spread.
        score_min: lowest score produced.
        min_pixels: instances with fewer visible pixels are dropped (partial views at the edge).
        mask_stride: masks computed on a grid of cells this many pixels wide (the area share
            per cell, bilinearly upsampled, thresholded at 0.5, cropped to the box); 1 = exact.
        mask_close_cells: grey closing of the cell grid by this many cells (gaps of up to
            2 x cells cells are covered); 0 = none. Only with ``mask_stride`` > 1.
        mask_close_rel: closing radius as a share of the box's shorter side (the larger of
            the two radii applies); 0 = none. Only with ``mask_stride`` > 1.
        mask_fill_holes: fill background enclosed by the mask at the cell grid. Only with
            ``mask_stride`` > 1.
        misregistration_px: the masks are shifted by a constant offset of this length (px,
            rounded to whole pixels; direction from ``seed``) against the depth; 0 = none.
        score_half_size_px: score model: the mean score is ``score_mean`` x L / (L + this),
            L = sqrt(visible pixels) px; 0 = no size effect.
        score_object_std: score model: each object's score is offset by N(0, this), the same
            in every frame (seeded by the seed and the instance); 0 = none.
        score_view_std: score model: each object's score drifts with the view by this much
            (a smooth random function of the box's place in the image and its size, seeded per
            object); 0 = none.
        score_floor: instances scoring below this are missed (the detector's confidence
            threshold); 0 = none.
    """

    preset: str = 'exact'
    seed: int = 0
    mask_dilation_px: int = 0
    boundary_jitter: float = 0.0
    miss_prob: float = 0.0
    false_positive_rate: float = 0.0
    false_positive_frames: int = 5
    confusion_prob: float = 0.0
    score_mean: float = 1.0
    score_std: float = 0.0
    score_min: float = 0.3
    min_pixels: int = 1
    mask_stride: int = 1
    mask_close_cells: int = 0
    mask_close_rel: float = 0.0
    mask_fill_holes: bool = False
    misregistration_px: float = 0.0
    score_half_size_px: float = 0.0
    score_object_std: float = 0.0
    score_view_std: float = 0.0
    score_floor: float = 0.0

    def __post_init__(self) -> None:
        if self.preset not in GROUND_TRUTH_PRESETS:
            raise ValueError('ground_truth.preset must be one of %s, got %r'
                             % (', '.join(GROUND_TRUTH_PRESETS), self.preset))
        for name in ('boundary_jitter', 'miss_prob', 'confusion_prob', 'score_mean', 'score_min',
                     'score_floor'):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError('ground_truth.%s must be in [0, 1], got %r' % (name, v))
        if self.false_positive_rate < 0 or self.score_std < 0 or self.false_positive_frames < 1:
            raise ValueError('ground_truth: false_positive_rate and score_std must be >= 0, '
                             'false_positive_frames >= 1')
        if self.mask_stride < 1 or self.mask_close_cells < 0:
            raise ValueError('ground_truth: mask_stride must be >= 1 and mask_close_cells >= 0')
        if not (self.misregistration_px >= 0 and self.score_half_size_px >= 0
                and self.score_object_std >= 0 and self.score_view_std >= 0
                and self.mask_close_rel >= 0):
            raise ValueError('ground_truth: misregistration_px, score_half_size_px, '
                             'score_object_std, score_view_std and mask_close_rel must be >= 0')

    def resolved(self) -> 'GroundTruthConfig':
        """The parameters in force: for ``preset: realistic`` each parameter of
        :data:`REALISTIC_PRESET` still at its default takes the preset's value; ``exact``
        returns the parameters unchanged. The result's ``preset`` is kept (resolving twice
        changes nothing)."""
        if self.preset == 'exact':
            return self
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return dataclasses.replace(self, **{k: v for k, v in REALISTIC_PRESET.items()
                                            if getattr(self, k) == defaults[k]})


@dataclasses.dataclass
class DetectionConfig:
    """Detection node parameters (private ``~`` parameters of the ``detection`` node).

    Attributes:
        backend: where instances come from: ``onnx`` (YOLOv8-seg on onnxruntime) or
            ``ground_truth`` (simulator instance masks).
        model_path: YOLOv8-seg ONNX file (``onnx`` backend); empty = the default model, the
            float32 export of the shared int8 model from the model cache
            (:mod:`semantic_mapping.detection.models`).
        providers: onnxruntime execution providers in order of preference, e.g.
            ``[CUDAExecutionProvider, CPUExecutionProvider]``; unavailable ones are skipped
            (logged), CPU is always the last resort.
        intra_op_threads: onnxruntime intra-op threads; 0 = half the machine's logical
            cores, at least 1 (:func:`onnx_threads`): the mapping and world nodes (or the
            offline mapper's processes) need the others, and a network whose threads wait for
            each other on a contended core stalls (on the 2-core dev VM, interleaved runs of
            the live graph on the real clip at 30 Hz mapped 26.0-26.1 frames/s with 1 thread,
            24.0-25.0 with onnxruntime's own default of one per core).
        thread_spinning: let onnxruntime's threads busy-wait after each run (its default);
            off, they sleep and leave the cores to the decoder, tracker and other nodes.
        conf_threshold: minimum class score kept by the decoder, 0..1.
        iou_threshold: NMS IoU threshold (class-aware), 0..1.
        max_detections: at most this many instances per frame (after NMS).
        classes: allow-list of class names (empty = all classes).
        class_names: override the model's class names (empty = use the model's ``names``).
        mask_threshold: mask probability threshold, 0..1 (0.5 as Ultralytics).
        min_mask_pixels: instances whose mask has fewer pixels are dropped.
        sync_slop: ApproximateTimeSynchronizer slop, seconds.
        sync_queue_size: ApproximateTimeSynchronizer queue size, messages per topic.
        worker_queue: frames that may wait for the detection worker; beyond it the oldest
            waiting one is skipped (``dropped_frames``). 1: always the newest frame, for a
            detector slower than the camera (the network on a CPU).
        log_every: log the per-stage timing summary every this many frames (0 = never).
        tracker: ByteTrack parameters.
        ground_truth: imperfections of the ``ground_truth`` backend (``preset: exact`` with all
            0 = exact; ``preset: realistic`` = the shared model's failures, calibrated).
    """

    backend: str = 'onnx'
    model_path: str = ''
    providers: List[str] = dataclasses.field(default_factory=lambda: ['CPUExecutionProvider'])
    intra_op_threads: int = 0
    thread_spinning: bool = False
    conf_threshold: float = 0.25
    iou_threshold: float = 0.7
    max_detections: int = 100
    classes: List[str] = dataclasses.field(default_factory=list)
    class_names: List[str] = dataclasses.field(default_factory=list)
    mask_threshold: float = 0.5
    min_mask_pixels: int = 1
    sync_slop: float = 0.05
    sync_queue_size: int = 10
    worker_queue: int = 1
    log_every: int = 300
    tracker: TrackerConfig = dataclasses.field(default_factory=TrackerConfig)
    ground_truth: GroundTruthConfig = dataclasses.field(default_factory=GroundTruthConfig)

    def __post_init__(self) -> None:
        if self.backend not in ('onnx', 'ground_truth'):
            raise ValueError("backend must be 'onnx' or 'ground_truth', got %r" % self.backend)
        for name in ('conf_threshold', 'iou_threshold', 'mask_threshold'):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError('%s must be in [0, 1], got %r' % (name, v))
        if self.max_detections < 1:
            raise ValueError('max_detections must be >= 1, got %r' % self.max_detections)
        if self.intra_op_threads < 0:
            raise ValueError('intra_op_threads must be >= 0, got %r' % self.intra_op_threads)
        if self.sync_slop <= 0 or self.sync_queue_size < 1:
            raise ValueError('sync_slop must be > 0 s and sync_queue_size >= 1')
        if self.worker_queue < 1:
            raise ValueError('worker_queue must be >= 1 frame, got %r' % self.worker_queue)


def onnx_threads(cfg: DetectionConfig) -> int:
    """The onnxruntime intra-op threads ``cfg`` asks for: ``cfg.intra_op_threads``, or half the
    logical cores (``os.cpu_count()``, at least 1) when it is 0."""
    if cfg.intra_op_threads > 0:
        return int(cfg.intra_op_threads)
    return max(1, (os.cpu_count() or 2) // 2)
