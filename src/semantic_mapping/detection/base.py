"""The interface every detection backend implements (ROS-free).

A backend turns one colour frame (and, for backends that need it, a simulator instance mask)
into UNTRACKED instances in the original image's pixels, each mask cropped to its box. The node
runs every backend's output through the same ByteTrack and publisher.

This module holds only the interface, so that each backend module imports it and nothing
imports a backend module back except :mod:`.backend` (which picks one).
"""

from __future__ import annotations

from typing import List, Optional

import numpy as np

from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class Backend:
    """Interface of a detection backend.

    Attributes (per instance; set by :meth:`__init__`, so no two backends share a list):
        needs_instance_mask: bool, a class constant: the node must also subscribe
            ``~instance_mask`` (32SC1) and pass it to :meth:`infer`.
        names: list of str, class names (index = class id).
        notes: list of str, start-up remarks for the node's log.
        stats: optional stage timing; a backend may time its own stages into it.
        frame_warnings: list of str, problems with the last frame's output that did not stop it
            (the node logs them, throttled); reset by every :meth:`infer`.
    """

    needs_instance_mask: bool = False

    def __init__(self, stats: Optional[StageStats] = None):
        self.names: List[str] = []
        self.notes: List[str] = []
        self.stats: Optional[StageStats] = stats
        self.frame_warnings: List[str] = []

    def infer(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray]) -> List[Instance]:
        """Instances of one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB image.
            instance_mask: (H, W) int32 instance ids (only for backends with
                ``needs_instance_mask``), else None.

        Returns:
            Untracked instances (``track_id`` -1), boxes (x, y, w, h) int pixels of ``rgb``,
            masks (h, w) bool cropped to their boxes, scores float in 0..1.
        """
        raise NotImplementedError

    def describe(self) -> str:
        """One line for the start-up log."""
        return type(self).__name__
