"""Mask erosion against depth bleeding (thesis 4.2.3)."""

from __future__ import annotations

import cv2
import numpy as np


def erode_mask(mask: np.ndarray, kernel_size: int, iterations: int = 1) -> np.ndarray:
    """Erode a binary mask with a ``kernel_size`` x ``kernel_size`` square.

    Pixels outside the array count as background, so a mask cropped to its box loses its
    border pixels at the box's edges too (the instance's pixels are all inside its box).
    ``kernel_size`` <= 1 or ``iterations`` <= 0 returns the mask unchanged.

    Args:
        mask: (h, w) bool (or 0/non-zero).
        kernel_size: kernel side, pixels. With an odd size a pixel survives when its whole
            ``kernel_size // 2``-neighbourhood is in the mask; an even size is anchored (as in
            OpenCV) at ``kernel_size // 2``, so it reaches one pixel further up and left than
            down and right (use odd sizes; the default, 5, is).
        iterations: repetitions.

    Returns:
        (h, w) bool.
    """
    m = np.asarray(mask).astype(bool, copy=False)
    if kernel_size <= 1 or iterations <= 0 or m.size == 0:
        return m
    kernel = np.ones((int(kernel_size), int(kernel_size)), dtype=np.uint8)
    out = cv2.erode(m.view(np.uint8) if m.flags.c_contiguous else m.astype(np.uint8), kernel,
                    iterations=int(iterations), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)
