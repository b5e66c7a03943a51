"""Do two models give the same detections? Per-frame matching of two decoder results (ROS-free).

Used to check that the default model (the float32 export of the shared int8 model) detects
what the int8 model detects (``bench/bench_model.py`` on the whole real clip, and a unit test
on a few of its frames).

The matching rule, per frame: detections pair only within one class; every same-class pair
with box IoU of at least ``pair_iou`` is a candidate; candidates are taken greedily by box IoU,
highest first (ties: lower index of ``a``, then of ``b``), each detection in at most one pair.
A pair *agrees* when its box IoU and its mask IoU are both at least ``agree_iou``. A detection
left without a partner is *unmatched*. Boxes are the decoder's float ``xyxy`` (pixels); masks
are compared in full-image coordinates (each is cropped to its integer box by the decoder).

    >>> fm = match_frame(decoded_int8, decoded_fp32)
    >>> fm.agreeing == len(decoded_int8) == len(decoded_fp32)     # the same detections
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Sequence, Tuple

import numpy as np

from semantic_mapping.detection.bytetrack import iou_matrix
from semantic_mapping.detection.decoder import Decoded


def mask_iou(box_a: Sequence[int], mask_a: np.ndarray, box_b: Sequence[int],
             mask_b: np.ndarray) -> float:
    """IoU of two masks, each (h, w) bool cropped to its integer box (x, y, w, h) pixels, in
    image coordinates; 1.0 when both are empty, 0.0 when one is."""
    xa, ya = int(box_a[0]), int(box_a[1])
    xb, yb = int(box_b[0]), int(box_b[1])
    x0, y0 = min(xa, xb), min(ya, yb)
    x1 = max(xa + mask_a.shape[1], xb + mask_b.shape[1])
    y1 = max(ya + mask_a.shape[0], yb + mask_b.shape[0])
    ga = np.zeros((y1 - y0, x1 - x0), bool)
    gb = np.zeros_like(ga)
    ga[ya - y0:ya - y0 + mask_a.shape[0], xa - x0:xa - x0 + mask_a.shape[1]] = mask_a
    gb[yb - y0:yb - y0 + mask_b.shape[0], xb - x0:xb - x0 + mask_b.shape[1]] = mask_b
    union = int(np.count_nonzero(ga | gb))
    if union == 0:
        return 1.0
    return float(np.count_nonzero(ga & gb)) / union


@dataclasses.dataclass
class Pair:
    """One matched pair: indices ``i`` (in ``a``) and ``j`` (in ``b``), ``box_iou`` and
    ``mask_iou`` (0..1), the class id and both scores (0..1)."""

    i: int
    j: int
    class_id: int
    box_iou: float
    mask_iou: float
    score_a: float
    score_b: float


@dataclasses.dataclass
class FrameMatch:
    """The matching of one frame's two detection sets (see the module's rule).

    Attributes:
        n_a, n_b: detections of each side.
        pairs: the matched pairs, in the order they were taken.
        unmatched_a, unmatched_b: (index, class id, score) of the detections without a partner.
        agree_iou: the IoU both box and mask need for a pair to agree.
    """

    n_a: int
    n_b: int
    pairs: List[Pair]
    unmatched_a: List[Tuple[int, int, float]]
    unmatched_b: List[Tuple[int, int, float]]
    agree_iou: float

    @property
    def agreeing(self) -> int:
        """Pairs whose box and mask IoU are both at least ``agree_iou``."""
        return sum(1 for p in self.pairs
                   if p.box_iou >= self.agree_iou and p.mask_iou >= self.agree_iou)

    @property
    def same(self) -> bool:
        """Both sides have the same detections: every detection is in an agreeing pair."""
        return self.agreeing == self.n_a == self.n_b


def match_frame(a: Decoded, b: Decoded, pair_iou: float = 0.5,
                agree_iou: float = 0.9) -> FrameMatch:
    """Match the detections of ``a`` and ``b`` (one frame, two models) by the module's rule."""
    iou = iou_matrix(np.asarray(a.xyxy, np.float64).reshape(-1, 4),
                     np.asarray(b.xyxy, np.float64).reshape(-1, 4))
    same_class = a.class_ids[:, None] == b.class_ids[None, :]
    cand = np.argwhere(same_class & (iou >= pair_iou))
    order = sorted(((-iou[i, j], int(i), int(j)) for i, j in cand))
    used_a, used_b, pairs = set(), set(), []
    for neg, i, j in order:
        if i in used_a or j in used_b:
            continue
        used_a.add(i)
        used_b.add(j)
        pairs.append(Pair(i, j, int(a.class_ids[i]), -neg,
                          mask_iou(a.boxes[i], a.masks[i], b.boxes[j], b.masks[j]),
                          float(a.scores[i]), float(b.scores[j])))
    return FrameMatch(len(a), len(b), pairs,
                      [(i, int(a.class_ids[i]), float(a.scores[i])) for i in range(len(a))
                       if i not in used_a],
                      [(j, int(b.class_ids[j]), float(b.scores[j])) for j in range(len(b))
                       if j not in used_b], agree_iou)


def summarize(frames: Sequence[FrameMatch], confident: float = 0.5) -> Dict[str, float]:
    """Totals over frames: ``frames``, ``frames_same`` (every detection agreeing),
    ``detections_a`` / ``_b``, ``pairs``, ``agreeing``, ``unmatched_a`` / ``_b``, the highest
    score of an unmatched detection (``max_unmatched_score``, 0 if none), box and mask IoU of
    the pairs (``*_iou_min``, ``*_iou_median``, 1 without pairs), the largest score
    difference of a pair (``max_score_diff``), and for the detections scoring at least
    ``confident`` on either side (those that can start a track: the tracker's
    ``new_track_thresh``): ``confident`` (how many objects, a pair counted once) and
    ``confident_agreeing`` (of them, in an agreeing pair)."""
    n_conf = n_conf_agree = 0
    for f in frames:
        for p in f.pairs:
            if max(p.score_a, p.score_b) >= confident:
                n_conf += 1
                n_conf_agree += int(p.box_iou >= f.agree_iou and p.mask_iou >= f.agree_iou)
        n_conf += sum(1 for _, _, sc in f.unmatched_a + f.unmatched_b if sc >= confident)
    pairs = [p for f in frames for p in f.pairs]
    unmatched = [s for f in frames for _, _, s in f.unmatched_a + f.unmatched_b]
    box = np.asarray([p.box_iou for p in pairs]) if pairs else np.ones(1)
    mask = np.asarray([p.mask_iou for p in pairs]) if pairs else np.ones(1)
    return {
        'frames': len(frames),
        'frames_same': sum(1 for f in frames if f.same),
        'detections_a': sum(f.n_a for f in frames),
        'detections_b': sum(f.n_b for f in frames),
        'pairs': len(pairs),
        'agreeing': sum(f.agreeing for f in frames),
        'unmatched_a': sum(len(f.unmatched_a) for f in frames),
        'unmatched_b': sum(len(f.unmatched_b) for f in frames),
        'max_unmatched_score': float(max(unmatched)) if unmatched else 0.0,
        'box_iou_min': float(box.min()), 'box_iou_median': float(np.median(box)),
        'mask_iou_min': float(mask.min()), 'mask_iou_median': float(np.median(mask)),
        'max_score_diff': float(max((abs(p.score_a - p.score_b) for p in pairs), default=0.0)),
        'confident': n_conf, 'confident_agreeing': n_conf_agree,
    }
