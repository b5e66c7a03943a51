"""One frame through a backend and ByteTrack, with per-stage timing (ROS-free)."""

from __future__ import annotations

from typing import List, Optional

import numpy as np

from semantic_mapping.detection.backend import Backend
from semantic_mapping.detection.bytetrack import ByteTracker
from semantic_mapping.detection.config import TrackerConfig
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class DetectionPipeline:
    """Backend + tracker. Stages timed into ``stats``: ``backend`` (the whole backend call; the
    onnx backend adds ``preprocess``, ``inference``, ``postprocess``) and ``tracking``."""

    def __init__(self, backend: Backend, tracker_cfg: Optional[TrackerConfig] = None,
                 stats: Optional[StageStats] = None):
        self.backend = backend
        self.stats = stats if stats is not None else StageStats()
        if getattr(backend, 'stats', None) is None:
            backend.stats = self.stats
        self.tracker = ByteTracker(tracker_cfg)

    def process(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray] = None
                ) -> List[Instance]:
        """Tracked instances of one frame ((H, W, 3) uint8 RGB; (H, W) int32 or None)."""
        with self.stats.time('backend'):
            instances = self.backend.infer(rgb, instance_mask)
        with self.stats.time('tracking'):
            tracked = self.tracker.update(instances)
        self.stats.count('frames')
        self.stats.count('detections', len(instances))
        return tracked
