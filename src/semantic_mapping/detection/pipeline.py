"""One frame through a backend and ByteTrack, with per-stage timing (ROS-free)."""

from __future__ import annotations

from typing import List, Optional

import numpy as np

from semantic_mapping.detection.base import Backend
from semantic_mapping.detection.bytetrack import ByteTracker
from semantic_mapping.detection.config import TrackerConfig
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class DetectionPipeline:
    """Backend + tracker. Stages timed into ``stats``: ``backend`` (the whole backend call; the
    onnx backend adds ``preprocess``, ``inference``, ``postprocess``) and ``tracking``.

    ``max_detections`` (None = no limit) caps every backend's instances per frame, keeping the
    highest-scoring (the onnx backend already stops its NMS there); a capped frame is counted
    (``capped_frames``) and :attr:`warnings` says so.
    """

    def __init__(self, backend: Backend, tracker_cfg: Optional[TrackerConfig] = None,
                 stats: Optional[StageStats] = None, max_detections: Optional[int] = None):
        self.backend = backend
        self.stats = stats if stats is not None else StageStats()
        if getattr(backend, 'stats', None) is None:
            backend.stats = self.stats
        self.tracker = ByteTracker(tracker_cfg)
        self.max_detections = max_detections
        self.warnings: List[str] = []

    def process(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray] = None
                ) -> List[Instance]:
        """Tracked instances of one frame ((H, W, 3) uint8 RGB; (H, W) int32 or None)."""
        with self.stats.time('backend'):
            instances = self.backend.infer(rgb, instance_mask)
        self.warnings = list(getattr(self.backend, 'frame_warnings', None) or [])
        cap = self.max_detections
        if cap is not None and len(instances) > cap:
            scores = np.array([i.score for i in instances], dtype=np.float64)
            scores[~np.isfinite(scores)] = -np.inf  # NaN scores go last
            keep = np.sort(np.argsort(-scores, kind='stable')[:cap])
            self.warnings.append('%d instances in this frame, more than ~max_detections (%d); '
                                 'kept the %d highest-scoring' % (len(instances), cap, cap))
            self.stats.count('capped_frames')
            instances = [instances[i] for i in keep]
        with self.stats.time('tracking'):
            tracked = self.tracker.update(instances)
        self.stats.count('frames')
        self.stats.count('detections', len(instances))
        return tracked
