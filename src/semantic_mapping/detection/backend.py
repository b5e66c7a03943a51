"""Where the detection node's instances come from (ROS-free).

A backend turns one colour frame (and, for backends that need it, a simulator instance mask)
into UNTRACKED instances in the original image's pixels, each mask cropped to its box. The node
runs every backend's output through the same ByteTrack and publisher.

:func:`make_backend` picks the backend named by ``DetectionConfig.backend``.
"""

from __future__ import annotations

import os
from typing import List, Optional

import numpy as np

from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.yolo import YoloSegmenter
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class Backend:
    """Interface of a detection backend.

    Attributes:
        needs_instance_mask: the node must also subscribe ``~instance_mask`` (32SC1) and pass it
            to :meth:`infer`.
        names: class names (index = class id).
        notes: start-up remarks for the node's log.
        stats: optional stage timing; a backend may time its own stages into it.
        frame_warnings: problems with the last frame's output that did not stop it (the node
            logs them, throttled); reset by every :meth:`infer`.
    """

    needs_instance_mask: bool = False
    names: List[str] = []
    notes: List[str] = []
    stats: Optional[StageStats] = None
    frame_warnings: List[str] = []

    def infer(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray]) -> List[Instance]:
        """Instances of one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB image.
            instance_mask: (H, W) int32 instance ids (only for backends with
                ``needs_instance_mask``), else None.

        Returns:
            Untracked instances (``track_id`` -1), boxes (x, y, w, h) in pixels of ``rgb``,
            masks (h, w) bool cropped to their boxes.
        """
        raise NotImplementedError

    def describe(self) -> str:
        """One line for the start-up log."""
        return type(self).__name__


class OnnxBackend(Backend):
    """YOLOv8-seg on onnxruntime (:class:`~semantic_mapping.detection.yolo.YoloSegmenter`).

    Raises:
        ModelError: the model cannot be used.
        ValueError: ``cfg.classes`` names a class the model does not know.
    """

    needs_instance_mask = False

    def __init__(self, cfg: DetectionConfig, stats: Optional[StageStats] = None):
        self.cfg = cfg
        self.stats = stats
        self.model = YoloSegmenter(cfg.model_path, cfg.providers, cfg.intra_op_threads,
                                   cfg.class_names, cfg.thread_spinning)
        self.names = self.model.names
        self.notes = list(self.model.notes)
        self.allowed = self.model.class_ids(cfg.classes) if cfg.classes else None

    def infer(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray] = None) -> List[Instance]:
        cfg = self.cfg
        decoded = self.model.segment(rgb, cfg.conf_threshold, cfg.iou_threshold,
                                     cfg.max_detections, self.allowed, cfg.mask_threshold,
                                     cfg.min_mask_pixels, stats=self.stats)
        warnings = []
        if decoded.nonfinite:
            warnings.append('the network output %d NaN or infinite values (anchors or mask '
                            'prototypes) this frame; they were dropped. A healthy YOLOv8-seg export never does this: '
                            're-export the model (tools/export_model) or check an fp16/TensorRT '
                            'conversion' % decoded.nonfinite)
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
        m = self.model
        return ('onnx backend: %s, input %dx%d, stride %d, %d classes, providers %s%s'
                % (os.path.realpath(self.cfg.model_path), m.input_size[1], m.input_size[0], m.stride,
                   m.num_classes, ', '.join(m.providers),
                   ', classes %s' % self.cfg.classes if self.cfg.classes else ''))


def make_backend(cfg: DetectionConfig, stats: Optional[StageStats] = None) -> Backend:
    """The backend named by ``cfg.backend``.

    Raises:
        ValueError: unknown backend name (the message lists the known ones).
        ModelError: the ``onnx`` backend's model cannot be used.
    """
    if cfg.backend == 'onnx':
        return OnnxBackend(cfg, stats)
    if cfg.backend == 'ground_truth':
        from semantic_mapping.detection.ground_truth import GroundTruthBackend
        return GroundTruthBackend(cfg.ground_truth, stats)
    raise ValueError("unknown detection backend %r; known: 'onnx', 'ground_truth'" % cfg.backend)
