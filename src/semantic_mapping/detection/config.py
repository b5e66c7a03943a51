"""Configuration of the detection node (defaults identical to ``config/detection.yaml``)."""

from __future__ import annotations

import dataclasses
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


@dataclasses.dataclass
class GroundTruthConfig:
    """Imperfections of the ground-truth backend (all 0 = exact ground truth).

    Attributes:
        seed: seed of the backend's random generator (one sequence per node run).
        mask_dilation_px: grow (> 0) or shrink (< 0) every mask by this many pixels.
        boundary_jitter: probability that a pixel on the mask boundary flips (0..1).
        miss_prob: probability that an instance is not detected in a frame (0..1).
        false_positive_rate: expected new false positives per frame.
        false_positive_frames: frames a false positive lives (it drifts a little each frame).
        confusion_prob: probability that an instance gets a look-alike class (0..1).
        score_mean, score_std: scores ~ N(mean, std) clipped to [score_min, 1]; std 0 and mean
            1 give 1.0.
        score_min: lowest score produced.
        min_pixels: instances with fewer visible pixels are dropped (partial views at the edge).
    """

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

    def __post_init__(self) -> None:
        for name in ('boundary_jitter', 'miss_prob', 'confusion_prob', 'score_mean', 'score_min'):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError('ground_truth.%s must be in [0, 1], got %r' % (name, v))
        if self.false_positive_rate < 0 or self.score_std < 0 or self.false_positive_frames < 1:
            raise ValueError('ground_truth: false_positive_rate and score_std must be >= 0, '
                             'false_positive_frames >= 1')


@dataclasses.dataclass
class DetectionConfig:
    """Detection node parameters (private ``~`` parameters of the ``detection`` node).

    Attributes:
        backend: where instances come from: ``onnx`` (YOLOv8-seg on onnxruntime) or
            ``ground_truth`` (simulator instance masks).
        model_path: YOLOv8-seg ONNX file (``onnx`` backend).
        providers: onnxruntime execution providers in order of preference, e.g.
            ``[CUDAExecutionProvider, CPUExecutionProvider]``; unavailable ones are skipped
            (logged), CPU is always the last resort.
        intra_op_threads: onnxruntime intra-op threads (0 = onnxruntime's default).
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
        log_every: log the per-stage timing summary every this many frames (0 = never).
        tracker: ByteTrack parameters.
        ground_truth: imperfections of the ``ground_truth`` backend (all 0 = exact).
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
