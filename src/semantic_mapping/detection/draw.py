"""The detection node's annotated debug image (ROS-free, OpenCV)."""

from __future__ import annotations

from typing import Sequence, Tuple

import cv2
import numpy as np

from semantic_mapping.types import Instance


def track_colour(track_id: int) -> Tuple[int, int, int]:
    """A fixed, well-separated RGB colour per track ID (golden-ratio hue steps)."""
    hue = int((track_id * 0.618033988749895 % 1.0) * 179)
    hsv = np.uint8([[[hue, 200, 255]]])
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(r), int(g), int(b)


def annotate(rgb: np.ndarray, instances: Sequence[Instance], alpha: float = 0.45) -> np.ndarray:
    """(H, W, 3) uint8 RGB copy of ``rgb`` with each instance's mask tinted, its box drawn and
    ``#track label score`` written above it."""
    out = np.array(rgb, dtype=np.uint8, copy=True)
    h, w = out.shape[:2]
    for inst in instances:
        colour = track_colour(inst.track_id if inst.track_id >= 0 else inst.class_id)
        x, y, bw, bh = (int(v) for v in inst.box)
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + bw, w), min(y + bh, h)
        if x1 <= x0 or y1 <= y0:
            continue
        m = np.asarray(inst.mask, dtype=bool)[y0 - y:y1 - y, x0 - x:x1 - x]
        region = out[y0:y1, x0:x1]
        tint = (region[m] * (1 - alpha) + np.array(colour) * alpha).astype(np.uint8)
        region[m] = tint
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        text = '#%d %s %.2f' % (inst.track_id, inst.label, inst.score)
        cv2.putText(out, text, (x0 + 2, max(y0 - 4, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    colour, 1, cv2.LINE_AA)
    return out
