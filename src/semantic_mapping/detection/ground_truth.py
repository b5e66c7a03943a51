"""Ground-truth detector backend: instances from the simulator's instance image instead of a
network, with configurable detector-like imperfections (ROS-free).

The instance image (32SC1) holds ``(COCO class id + 1) * 1000 + instance index`` per pixel,
0 = background (:mod:`semantic_mapping.sim.coco`). With every imperfection at 0 (the default)
the backend returns exactly the simulator's masks and classes with score 1.0.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional

import numpy as np
from scipy import ndimage

from semantic_mapping.detection.base import Backend
from semantic_mapping.detection.config import GroundTruthConfig  # noqa: F401 (re-exported)
from semantic_mapping.sim.coco import COCO_IDS, COCO_NAMES, INSTANCE_FACTOR
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance

#: look-alike classes a confused detector swaps (both directions)
LOOK_ALIKES: Dict[str, List[str]] = {
    'chair': ['couch', 'bench'], 'couch': ['chair', 'bed'], 'bench': ['chair', 'dining table'],
    'dining table': ['bench'], 'bed': ['couch'], 'cup': ['bottle', 'vase', 'bowl'],
    'bottle': ['cup', 'vase'], 'tv': ['laptop'], 'laptop': ['tv', 'keyboard'],
    'keyboard': ['laptop', 'remote'], 'book': ['laptop'], 'potted plant': ['vase'],
}


#: largest valid instance value: the last COCO class, instance index 999
MAX_INSTANCE_VALUE = len(COCO_NAMES) * INSTANCE_FACTOR + INSTANCE_FACTOR - 1


def instances_from_mask(instance_mask: np.ndarray, min_pixels: int = 1) -> List[Instance]:
    """Exact instances of a 32SC1 instance image, ordered by instance value.

    One pass of ``scipy.ndimage.find_objects`` over the image gives every instance's bounding
    box (the values themselves are the labels); each mask is the box crop compared with its
    value, so the cost is one image pass plus the boxes' areas. Values that are not valid
    instance ids (negative, below 1000 or above :data:`MAX_INSTANCE_VALUE`) are background.

    Args:
        instance_mask: (H, W) integer, (class_id + 1) * 1000 + index, 0 = background.
        min_pixels: instances with fewer pixels are dropped.
    Returns:
        Instances with label = COCO name, score 1.0, box (x, y, w, h), mask (h, w) bool
        cropped to the box.
    """
    m = np.asarray(instance_mask)
    if m.ndim != 2:
        raise ValueError('instance mask must be (H, W), got shape %s' % (m.shape,))
    if m.size == 0:
        return []
    if m.dtype != np.int32:
        if not np.issubdtype(m.dtype, np.integer):
            raise ValueError('instance mask must hold integers, got %s' % m.dtype)
        m = np.clip(m, -1, MAX_INSTANCE_VALUE + 1).astype(np.int32)
    if int(m.min()) < 0:
        m = np.where(m < 0, 0, m)
    vmax = int(m.max())
    if vmax > MAX_INSTANCE_VALUE:
        m = np.where(m > MAX_INSTANCE_VALUE, 0, m)
        vmax = int(m.max())
    if vmax < INSTANCE_FACTOR:
        return []
    present = np.zeros(vmax + 1, dtype=bool)
    present[m] = True  # which values occur (a scatter: cheaper than np.unique's sort)
    boxes = ndimage.find_objects(m, max_label=vmax)
    out = []
    for v in np.flatnonzero(present[INSTANCE_FACTOR:]) + INSTANCE_FACTOR:
        v = int(v)
        sl = boxes[v - 1]
        mask = m[sl] == v
        if min_pixels > 1 and int(np.count_nonzero(mask)) < min_pixels:
            continue
        cid = v // INSTANCE_FACTOR - 1
        ys, xs = sl
        out.append(Instance(class_id=cid, label=COCO_NAMES[cid], score=1.0,
                            box=(int(xs.start), int(ys.start), int(xs.stop - xs.start),
                                 int(ys.stop - ys.start)), mask=mask))
    return out


def _crop(full: np.ndarray, cid: int, score: float) -> Optional[Instance]:
    ys, xs = np.nonzero(full)
    if ys.size == 0:
        return None
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    return Instance(class_id=cid, label=COCO_NAMES[cid], score=float(score),
                    box=(x0, y0, x1 - x0, y1 - y0), mask=full[y0:y1, x0:x1].copy())


class GroundTruthBackend(Backend):
    """The ``ground_truth`` backend: the simulator's instances, optionally made detector-like.

    ``needs_instance_mask = True``: the node subscribes ``~instance_mask`` and passes it to
    :meth:`infer`. With every imperfection of ``cfg`` at 0, the output is exactly
    :func:`instances_from_mask`'s (score 1.0); otherwise the same ``cfg.seed`` gives the same
    imperfections for the same frames.

    Attributes (besides :class:`~semantic_mapping.detection.base.Backend`'s):
        cfg: the :class:`GroundTruthConfig` (imperfection probabilities, pixels, score model).
        names: the COCO class names (index = COCO class id).
        rng: ``numpy.random.Generator`` seeded from ``cfg.seed``; every random choice draws
            from it, in frame order.
    """

    needs_instance_mask = True

    def __init__(self, cfg: Optional[GroundTruthConfig] = None, stats: Optional[StageStats] = None):
        super().__init__(stats)
        self.cfg = cfg or GroundTruthConfig()
        self.names = list(COCO_NAMES)
        self.rng = np.random.default_rng([int(self.cfg.seed), 0x6D7])
        self._fps: List[list] = []  # [class_id, x, y, w, h, frames_left]
        self._seen: List[int] = []

    def describe(self) -> str:
        """One line for the start-up log: the imperfections (pixels, probabilities, score
        mean +- std)."""
        c = self.cfg
        return ('ground_truth backend: instances from ~instance_mask; dilation %d px, jitter %.2f, '
                'miss %.2f, false positives %.2f/frame, confusion %.2f, score %.2f+-%.2f'
                % (c.mask_dilation_px, c.boundary_jitter, c.miss_prob, c.false_positive_rate,
                   c.confusion_prob, c.score_mean, c.score_std))

    def _score(self) -> float:
        c = self.cfg
        if c.score_std == 0.0:
            return c.score_mean
        return float(np.clip(self.rng.normal(c.score_mean, c.score_std), c.score_min, 1.0))

    def _perturb(self, inst: Instance, h: int, w: int) -> Optional[Instance]:
        c = self.cfg
        if c.mask_dilation_px == 0 and c.boundary_jitter == 0.0:
            return inst
        full = inst.full_mask(h, w)
        n = abs(int(c.mask_dilation_px))
        if c.mask_dilation_px > 0:
            full = ndimage.binary_dilation(full, iterations=n)
        elif c.mask_dilation_px < 0:
            full = ndimage.binary_erosion(full, iterations=n)
        if c.boundary_jitter > 0.0:
            edge = full ^ ndimage.binary_erosion(full)
            edge |= ndimage.binary_dilation(full) & ~full
            full = full ^ (edge & (self.rng.random(full.shape) < c.boundary_jitter))
        return _crop(full, inst.class_id, inst.score)

    def infer(self, rgb: np.ndarray, instance_mask: Optional[np.ndarray]) -> List[Instance]:
        """Instances of one frame from its instance image.

        Args:
            rgb: (H, W, 3) uint8 RGB image or None; only its size is checked.
            instance_mask: (H, W) integer instance image, (class_id + 1) * 1000 + index.

        Returns:
            Untracked instances in instance-value order (misses left out, classes confused,
            masks grown / shrunk / jittered as ``cfg`` says), then this frame's false
            positives (elliptic masks, scores ~N(0.45, 0.1) clipped to [score_min, 0.9]);
            boxes (x, y, w, h) int pixels, masks (h, w) bool cropped to their boxes; true
            instances score ``score_mean``, or with ``score_std`` > 0 ~N(score_mean,
            score_std) clipped to [score_min, 1].

        Raises:
            ValueError: no instance mask, or its size differs from ``rgb``'s.
        """
        if instance_mask is None:
            raise ValueError('the ground_truth backend needs the instance mask '
                             '(/camera/ground_truth/instance_mask, 32SC1) of every colour image')
        h, w = instance_mask.shape[:2]
        if rgb is not None and rgb.shape[:2] != (h, w):
            raise ValueError('instance mask is %dx%d but the colour image is %dx%d'
                             % (w, h, rgb.shape[1], rgb.shape[0]))
        c = self.cfg
        out = []
        for inst in instances_from_mask(instance_mask, c.min_pixels):
            if inst.class_id not in self._seen:
                self._seen.append(inst.class_id)
            if c.miss_prob > 0.0 and self.rng.random() < c.miss_prob:
                continue
            if c.confusion_prob > 0.0 and self.rng.random() < c.confusion_prob:
                alts = [COCO_IDS[n] for n in LOOK_ALIKES.get(inst.label, [])]
                if alts:
                    cid = alts[int(self.rng.integers(0, len(alts)))]
                    inst = dataclasses.replace(inst, class_id=cid, label=COCO_NAMES[cid])
            inst = self._perturb(inst, h, w)
            if inst is None:
                continue
            inst.score = self._score()
            out.append(inst)
        out += self._false_positives(h, w)
        return out

    def _false_positives(self, h: int, w: int) -> List[Instance]:
        c = self.cfg
        if c.false_positive_rate <= 0.0:
            return []
        for _ in range(int(self.rng.poisson(c.false_positive_rate))):
            bw, bh = int(self.rng.integers(w // 20, w // 5)), int(self.rng.integers(h // 20, h // 5))
            cid = self._seen[int(self.rng.integers(0, len(self._seen)))] if self._seen else 0
            self._fps.append([cid, int(self.rng.integers(0, w - bw)), int(self.rng.integers(0, h - bh)),
                              bw, bh, int(c.false_positive_frames)])
        out = []
        yy, xx = None, None
        for fp in self._fps:
            cid, x, y, bw, bh, _ = fp
            yy, xx = np.mgrid[0:bh, 0:bw]
            mask = ((xx - bw / 2.0) / (bw / 2.0)) ** 2 + ((yy - bh / 2.0) / (bh / 2.0)) ** 2 <= 1.0
            score = float(np.clip(self.rng.normal(0.45, 0.1), c.score_min, 0.9))
            out.append(Instance(class_id=cid, label=COCO_NAMES[cid], score=score, box=(x, y, bw, bh),
                                mask=mask))
            fp[1] = int(np.clip(x + self.rng.integers(-3, 4), 0, w - bw))
            fp[2] = int(np.clip(y + self.rng.integers(-3, 4), 0, h - bh))
            fp[5] -= 1
        self._fps = [fp for fp in self._fps if fp[5] > 0]
        return out
