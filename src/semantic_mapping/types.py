"""Plain data types exchanged between the components (ROS-free).

They mirror the package's messages in numpy terms; :mod:`semantic_mapping.ros.conversions`
turns them into messages and back.
"""

from __future__ import annotations

import dataclasses
from typing import List, Tuple

import numpy as np

from semantic_mapping.geometry import CameraIntrinsics


@dataclasses.dataclass
class Instance:
    """One segmented instance in a colour image (``semantic_mapping/Detection``).

    Attributes:
        class_id: model class index.
        label: class name.
        score: confidence, 0..1.
        box: (x, y, w, h) in pixels, integers, inside the image.
        mask: (h, w) bool, the instance's pixels inside ``box``; mask[0, 0] is pixel (x, y).
        track_id: tracker ID, -1 if untracked.
    """

    class_id: int
    label: str
    score: float
    box: Tuple[int, int, int, int]
    mask: np.ndarray
    track_id: int = -1

    def full_mask(self, height: int, width: int) -> np.ndarray:
        """The mask pasted into a (height, width) bool image."""
        out = np.zeros((height, width), dtype=bool)
        x, y, w, h = self.box
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + w, width), min(y + h, height)
        if x1 > x0 and y1 > y0:
            out[y0:y1, x0:x1] = self.mask[y0 - y:y1 - y, x0 - x:x1 - x]
        return out


@dataclasses.dataclass
class DetectionFrame:
    """All instances of one colour frame with its depth (``semantic_mapping/DetectionArray``).

    Attributes:
        stamp: colour image time, seconds.
        frame_id: optical frame of the colour camera.
        instances: the frame's instances.
        depth: (H, W) uint16 millimetres (16UC1) or float32 metres (32FC1), registered to colour.
        intrinsics: colour camera intrinsics.
    """

    stamp: float
    frame_id: str
    instances: List[Instance]
    depth: np.ndarray
    intrinsics: CameraIntrinsics


@dataclasses.dataclass
class OrientedBox:
    """An oriented bounding box: ``center`` (3,) metres, ``R`` (3, 3) rotation whose columns are
    the box axes, ``extent`` (3,) full side lengths in metres along those axes."""

    center: np.ndarray
    R: np.ndarray
    extent: np.ndarray

    @staticmethod
    def empty() -> 'OrientedBox':
        """A zero-size box at the origin with identity rotation (float64 arrays)."""
        return OrientedBox(np.zeros(3), np.eye(3), np.zeros(3))


@dataclasses.dataclass
class ObjectRecord:
    """One object, as mapping observes it or as the world map stores it (``semantic_mapping/Object``).

    Attributes:
        label, class_id, score, track_id: semantic attributes (class_id -1 if unknown).
        points: (N, 3) float32, metres, world frame (may be empty, shape (0, 3)).
        centroid: (3,) float64 metres, world frame.
        box: oriented bounding box, world frame.
        frame_id: world frame name.
        stamp: time of the last observation, seconds.
        id: map ID (0 until the world node assigns one).
        first_seen, last_seen: seconds.
        n_detections: frames that observed it.
        confirmed, dynamic: map flags.
    """

    label: str
    class_id: int
    score: float
    points: np.ndarray
    centroid: np.ndarray
    box: OrientedBox
    frame_id: str = 'map'
    stamp: float = 0.0
    track_id: int = -1
    id: int = 0
    first_seen: float = 0.0
    last_seen: float = 0.0
    n_detections: int = 1
    confirmed: bool = False
    dynamic: bool = False
