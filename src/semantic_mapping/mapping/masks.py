"""Mask erosion against depth bleeding (thesis 4.2.3); overlapping masks of one frame made
exclusive."""

from __future__ import annotations

from typing import List, Sequence, Tuple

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


#: Two masks whose overlap covers at least this share of the larger one are one object with
#: two labels (the model's per-class NMS keeps both): neither gives its pixels to the other.
DUPLICATE_OVERLAP = 0.5


def exclusive_masks(boxes: Sequence[Tuple[int, int, int, int]],
                    masks: Sequence[np.ndarray]) -> List[np.ndarray]:
    """Masks of one frame with each pixel that several of them cover left only in the smallest.

    A mask head at low resolution gives a large object a coarse mask that covers what stands
    on it or in front of it (the cup on the table lies inside the table's mask; measured on the
    shared real clip: 18 % of a cup's mask pixels are in the table's), while that smaller
    object has its own, more specific mask. So a pixel in two masks stays in the smaller one
    (by pixel count, then by position in the list) and leaves the larger one, unless their
    overlap covers at least :data:`DUPLICATE_OVERLAP` of the larger mask (one object with two
    labels: both keep their pixels). Every pair is decided on the original masks, so the
    result does not depend on the order of the pairs.

    Args:
        boxes: per mask, (x, y, w, h) of its box in pixels (image coordinates).
        masks: per mask, (h, w) bool cropped to its box.

    Returns:
        Per mask, an (h, w) bool array (the input object itself where nothing was taken).
    """
    ms = [np.asarray(m).astype(bool, copy=False) for m in masks]
    areas = [int(np.count_nonzero(m)) for m in ms]
    out = list(ms)
    for i in range(len(ms)):
        xi, yi, wi, hi = (int(v) for v in boxes[i])
        for j in range(len(ms)):
            if i == j or (areas[i], i) >= (areas[j], j) or not areas[i]:
                continue
            xj, yj, wj, hj = (int(v) for v in boxes[j])
            x0, y0 = max(xi, xj), max(yi, yj)
            x1, y1 = min(xi + wi, xj + wj), min(yi + hi, yj + hj)
            if x1 <= x0 or y1 <= y0:
                continue
            both = ms[i][y0 - yi:y1 - yi, x0 - xi:x1 - xi] \
                & ms[j][y0 - yj:y1 - yj, x0 - xj:x1 - xj]
            n_both = int(np.count_nonzero(both))
            if not n_both or n_both >= DUPLICATE_OVERLAP * areas[j]:
                continue
            if out[j] is ms[j]:
                out[j] = ms[j].copy()
            out[j][y0 - yj:y1 - yj, x0 - xj:x1 - xj] &= ~both
    return out
