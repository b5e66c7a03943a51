"""The ``onnx`` detection backend: YOLOv8-seg on onnxruntime (ROS-free)."""

from __future__ import annotations

import os
from typing import List, Optional

import numpy as np

from semantic_mapping.detection.base import Backend
from semantic_mapping.detection.config import DetectionConfig, onnx_threads
from semantic_mapping.detection.models import resolve_model
from semantic_mapping.detection.yolo import YoloSegmenter
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class OnnxBackend(Backend):
    """YOLOv8-seg on onnxruntime (:class:`~semantic_mapping.detection.yolo.YoloSegmenter`).

    Attributes (besides :class:`~semantic_mapping.detection.base.Backend`'s):
        cfg: the :class:`DetectionConfig` it was made with (thresholds, class allow-list).
        resolved: the :class:`~semantic_mapping.detection.models.ResolvedModel` it loaded:
            ``cfg.model_path`` when set, else the default model (the cached float32 export of
            the shared int8 model, made or checked here).
        model: the :class:`YoloSegmenter`; ``names`` is the model's class-name list.
        allowed: class ids of ``cfg.classes`` (list of int), None = every class.
        threads: onnxruntime intra-op threads the session was made with
            (:func:`~semantic_mapping.detection.config.onnx_threads`).

    Raises:
        ModelError: the model cannot be used (or, with ``cfg.model_path`` empty, the default
            model cannot be had).
        ValueError: ``cfg.classes`` names a class the model does not know.
    """

    needs_instance_mask = False

    def __init__(self, cfg: DetectionConfig, stats: Optional[StageStats] = None):
        super().__init__(stats)
        self.cfg = cfg
        self.resolved = resolve_model(cfg.model_path)
        self.threads = onnx_threads(cfg)
        self.model = YoloSegmenter(self.resolved.path, cfg.providers, self.threads,
                                   cfg.class_names, cfg.thread_spinning)
        self.names = self.model.names
        self.notes = list(self.resolved.notes) + list(self.model.notes)
        self.allowed = self.model.class_ids(cfg.classes) if cfg.classes else None

    def infer(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray] = None) -> List[Instance]:
        """Instances of one (H, W, 3) uint8 RGB frame (``instance_mask`` is ignored).

        Detections pass ``cfg``'s confidence, IoU (NMS), class allow-list, mask threshold and
        minimum mask pixels; at most ``cfg.max_detections``, highest score first. Boxes
        (x, y, w, h) int pixels of ``rgb``, masks (h, w) bool cropped to the box, scores
        float 0..1, ``track_id`` -1. Sets :attr:`frame_warnings` (NaN outputs, a capped
        frame) and counts ``nonfinite_outputs``, ``degenerate_boxes``, ``capped_frames`` in
        :attr:`stats`.
        """
        cfg = self.cfg
        decoded = self.model.segment(rgb, cfg.conf_threshold, cfg.iou_threshold,
                                     cfg.max_detections, self.allowed, cfg.mask_threshold,
                                     cfg.min_mask_pixels, stats=self.stats)
        warnings = []
        if decoded.nonfinite:
            warnings.append('the network output %d NaN or infinite values (anchors or mask '
                            'prototypes) this frame; they were dropped. A healthy YOLOv8-seg '
                            'export never does this: re-export the model (tools/export_model) '
                            'or check an fp16/TensorRT conversion' % decoded.nonfinite)
        if decoded.capped:
            warnings.append('this frame reached ~max_detections (%d) with more candidates left; '
                            'kept the %d highest-scoring (raise ~max_detections, or '
                            '~conf_threshold to drop weak ones)'
                            % (cfg.max_detections, cfg.max_detections))
        self.frame_warnings = warnings
        if self.stats is not None:
            if decoded.nonfinite:
                self.stats.count('nonfinite_outputs', decoded.nonfinite)
            if decoded.degenerate:
                self.stats.count('degenerate_boxes', decoded.degenerate)
            if decoded.capped:
                self.stats.count('capped_frames')
        return decoded.to_instances(self.names)

    def describe(self) -> str:
        """One line for the start-up log: model path (and, for the default model, its source
        and hashes), input size (pixels), stride, class count, execution providers, intra-op
        threads and the class allow-list."""
        m = self.model
        return ('onnx backend: %s, input %dx%d, stride %d, %d classes, providers %s, %d '
                'intra-op thread%s%s'
                % (self.resolved.describe() if self.resolved.source
                   else os.path.realpath(self.resolved.path), m.input_size[1], m.input_size[0],
                   m.stride, m.num_classes, ', '.join(m.providers), self.threads,
                   '' if self.threads == 1 else 's',
                   ', classes %s' % self.cfg.classes if self.cfg.classes else ''))
