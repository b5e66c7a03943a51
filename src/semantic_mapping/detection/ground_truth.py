"""Ground-truth detector backend: instances from the simulator's instance image instead of a
network, with configurable detector-like imperfections (ROS-free).

The instance image (32SC1) holds ``(COCO class id + 1) * 1000 + instance index`` per pixel,
0 = background (:mod:`semantic_mapping.sim.coco`). With ``preset: exact`` and every imperfection
at 0 (the default) the backend returns exactly the simulator's masks and classes with score 1.0.

``preset: realistic`` (:data:`~semantic_mapping.detection.config.REALISTIC_PRESET`) makes it
fail the way the shared YOLOv8n-seg model fails on the real clip, each effect a rule:

- masks at the mask head's resolution (:func:`coarse_mask`): the area share of every 8 x 8
  pixel cell, gaps closed (by max(1 cell, 0.1 x the box's shorter side)) and enclosed holes
  filled at that grid, over background only, bilinearly upsampled, thresholded at 0.5 and
  cropped to the box (thin parts vanish, slats and gaps are covered, edges round off);
- scores from the apparent size (``score_mean`` x L / (L + ``score_half_size_px``), L = sqrt of
  the visible pixels), a drift with the view (smooth in the box's place in the image and its
  size, drawn per object) and frame-to-frame flicker; an instance scoring below
  ``score_floor`` is missed (small and far objects most, and an object in the views where its
  drift is low);
- colour-depth misregistration: every mask shifted by a constant offset of
  ``misregistration_px`` against the depth.

Calibration (``tools/mask_realism``; the figures and how they were measured are in the
README's "realistic preset" paragraph and at :data:`~semantic_mapping.detection.config.
REALISTIC_PRESET`): the same measures of the shared model on the real clip and of the presets
on the simulator's lab bag and on the real frames themselves (a ground-truth instance image
from the clip's annotated boxes): the share of mask pixels more than 0.3 m behind the mask's
median depth per class, the scores, and the share of visible objects found.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, List, Optional, Tuple

import cv2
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


#: the score model's view function: random Fourier features and their length scale (in units
#: of the image size for the box centre and of ln L for the apparent size)
VIEW_FEATURES = 16
VIEW_SCALE = 0.5

#: largest valid instance value: the last COCO class, instance index 999
MAX_INSTANCE_VALUE = len(COCO_NAMES) * INSTANCE_FACTOR + INSTANCE_FACTOR - 1


def instances_from_mask(instance_mask: np.ndarray, min_pixels: int = 1) -> List[Instance]:
    """Exact instances of a 32SC1 instance image, ordered by instance value
    (:func:`instances_with_values` without the values).

    Args:
        instance_mask: (H, W) integer, (class_id + 1) * 1000 + index, 0 = background.
        min_pixels: instances with fewer pixels are dropped.
    Returns:
        Instances with label = COCO name, score 1.0, box (x, y, w, h), mask (h, w) bool
        cropped to the box.
    """
    return [inst for _, inst in instances_with_values(instance_mask, min_pixels)]


def instance_runs(m: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray, np.ndarray]:
    """Per valid instance value of an (H, W) int32 instance image: its pixel count and bounding
    box, from the image's horizontal runs (maximal stretches of one value along a row).

    One comparison of every pixel with its left neighbour finds where runs start; the runs of
    valid values (:data:`INSTANCE_FACTOR` .. :data:`MAX_INSTANCE_VALUE`; anything else is
    background) are grouped by value, so the cost is one image pass plus a sort of the runs
    (a few thousand in a 640 x 480 frame), whatever the values.

    Args:
        m: (H, W) int32 instance image, H, W >= 1.
    Returns:
        values (K,) int32 ascending, pixels (K,) int64, and the boxes' row start, row stop,
        column start, column stop (K,) int64 each (stops exclusive).
    """
    h, w = m.shape
    flat = m.reshape(-1)
    starts_here = np.empty(h * w, dtype=bool)
    starts_here[0] = True
    np.not_equal(flat[1:], flat[:-1], out=starts_here[1:])  # one contiguous pass
    starts_here[::w] = True  # every row starts a run, so a run never crosses a row
    starts = np.flatnonzero(starts_here)  # flat index of each run's first pixel, row-major
    lengths = np.diff(np.append(starts, h * w))
    values = flat[starts]
    valid = np.flatnonzero((values >= INSTANCE_FACTOR) & (values <= MAX_INSTANCE_VALUE))
    order = valid[np.argsort(values[valid], kind='stable')]
    values, starts, lengths = values[order], starts[order], lengths[order]
    if values.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return values, empty, empty, empty, empty, empty
    first = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
    rows = starts // w
    cols = starts - rows * w
    return (values[first], np.add.reduceat(lengths, first), np.minimum.reduceat(rows, first),
            np.maximum.reduceat(rows, first) + 1, np.minimum.reduceat(cols, first),
            np.maximum.reduceat(cols + lengths, first))


def instances_with_values(instance_mask: np.ndarray, min_pixels: int = 1
                          ) -> List[Tuple[int, Instance]]:
    """Exact instances of a 32SC1 instance image with their instance values, ordered by value.

    Every instance's pixel count and bounding box come from the image's horizontal runs
    (:func:`instance_runs`: one image pass); only the instances with at least ``min_pixels``
    pixels get a mask, the box crop compared with their value, so the cost is one image pass
    plus the kept boxes' areas. Values that are not valid instance ids (negative, below 1000
    or above :data:`MAX_INSTANCE_VALUE`) are background.

    Args:
        instance_mask: (H, W) integer, (class_id + 1) * 1000 + index, 0 = background.
        min_pixels: instances with fewer pixels are dropped.
    Returns:
        (instance value, Instance) pairs; instances with label = COCO name, score 1.0, box
        (x, y, w, h), mask (h, w) bool cropped to the box.
    """
    m = np.asarray(instance_mask)
    if m.ndim != 2:
        raise ValueError('instance mask must be (H, W), got shape %s' % (m.shape,))
    if m.size == 0:
        return []
    if m.dtype != np.int32:
        if not np.issubdtype(m.dtype, np.integer):
            raise ValueError('instance mask must hold integers, got %s' % m.dtype)
        # out-of-range values stay out of range (background), valid ones keep their value
        m = np.clip(m, -1, MAX_INSTANCE_VALUE + 1).astype(np.int32)
    values, pixels, r0, r1, c0, c1 = instance_runs(m)
    out = []
    for k in np.flatnonzero(pixels >= min_pixels):
        v = int(values[k])
        y0, y1, x0, x1 = int(r0[k]), int(r1[k]), int(c0[k]), int(c1[k])
        cid = v // INSTANCE_FACTOR - 1
        out.append((v, Instance(class_id=cid, label=COCO_NAMES[cid], score=1.0,
                                box=(x0, y0, x1 - x0, y1 - y0), mask=m[y0:y1, x0:x1] == v)))
    return out


def _crop(full: np.ndarray, cid: int, score: float) -> Optional[Instance]:
    ys, xs = np.nonzero(full)
    if ys.size == 0:
        return None
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    return Instance(class_id=cid, label=COCO_NAMES[cid], score=float(score),
                    box=(x0, y0, x1 - x0, y1 - y0), mask=full[y0:y1, x0:x1].copy())


def coarse_mask(mask: np.ndarray, box: Tuple[int, int, int, int], image_shape: Tuple[int, int],
                stride: int, close_cells: int = 0, fill_holes: bool = False,
                close_rel: float = 0.0, others: Optional[np.ndarray] = None) -> np.ndarray:
    """An exact instance mask as a mask head at ``1 / stride`` of the image resolution draws it.

    The rule (YOLOv8-seg, Ultralytics' ``retina_masks`` path): the mask exists on a grid of
    ``stride`` x ``stride`` pixel cells aligned with the image origin (the prototypes; 8 px
    for a 640 px image at 320 px input); each cell holds the share of its pixels that belong to
    the object (0..1, the mask probability of a perfect head at that resolution); gaps are
    closed by a grey closing with a (2 r + 1)^2 cell square, r = max(``close_cells``,
    round(``close_rel`` x the box's shorter side / stride)) cells (gaps up to 2 r cells: the
    cell size is the absolute limit of the head's detail, and a mask assembled from 32
    prototype coefficients resolves an object's shape only to a fraction of its size), and,
    with ``fill_holes``, background enclosed by the thresholded cells is filled (a head made
    of smooth prototypes draws neither); the grid is upsampled bilinearly to pixels
    (``align_corners=False``, as OpenCV / torch), thresholded at 0.5 and cropped to the box.
    So structures thinner than about half a cell vanish, corners round off, and slats, gaps
    between legs close together and holes through a backrest are covered. What the closing and
    filling add is background only: on pixels of ``others`` (other objects) the mask is the
    one before closing and filling (a head trained on instances separates a cup from the table
    it stands on; the coarse edge still spills onto it).

    Args:
        mask: (h, w) bool, the exact mask cropped to ``box``.
        box: (x, y, w, h) int pixels in the image.
        image_shape: (H, W) of the image, pixels.
        stride: cell size, pixels (>= 1; 1 returns ``mask`` unchanged).
        close_cells: closing radius, cells (0 = none).
        fill_holes: fill enclosed background at the cell grid.
        close_rel: closing radius as a share of the box's shorter side (0 = none).
        others: (h, w) bool, the pixels of other objects in the box (None = none).
    Returns:
        (h, w) bool, the coarse mask in the same box (may be empty).
    """
    s = int(stride)
    if s <= 1:
        return mask
    x, y, w, h = (int(v) for v in box)
    H, W = (int(v) for v in image_shape)
    r = max(int(close_cells), int(round(float(close_rel) * min(w, h) / s)))
    # the cells under the box plus a margin: the closing's reach and the bilinear taps
    margin = r + 1
    ncx, ncy = -(-W // s), -(-H // s)
    cx0, cy0 = max(x // s - margin, 0), max(y // s - margin, 0)
    cx1, cy1 = min(-(-(x + w) // s) + margin, ncx), min(-(-(y + h) // s) + margin, ncy)
    nx, ny = cx1 - cx0, cy1 - cy0
    region = np.zeros((ny * s, nx * s), dtype=np.float32)
    ox, oy = x - cx0 * s, y - cy0 * s
    region[oy:oy + h, ox:ox + w] = mask
    frac = region.reshape(ny, s, nx, s).mean(axis=(1, 3))
    plain = frac
    if r > 0:
        frac = ndimage.grey_closing(frac, size=(2 * r + 1,) * 2, mode='constant', cval=0.0)
    if fill_holes:
        solid = frac > 0.5
        frac = np.where(ndimage.binary_fill_holes(solid) & ~solid, np.float32(1.0), frac)
    def up(cells: np.ndarray) -> np.ndarray:
        full = cv2.resize(cells.astype(np.float32), (nx * s, ny * s),
                          interpolation=cv2.INTER_LINEAR)
        return full[oy:oy + h, ox:ox + w] > 0.5

    out = up(frac)
    if others is not None and plain is not frac and others.any():
        out &= up(plain) | ~others
    return out


def shift_image(image: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``image`` moved by (dx, dy) pixels (out[y + dy, x + dx] = image[y, x]); what moves in
    from outside is 0 (background)."""
    if dx == 0 and dy == 0:
        return image
    h, w = image.shape[:2]
    out = np.zeros_like(image)
    if abs(dx) >= w or abs(dy) >= h:
        return out
    out[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = \
        image[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
    return out


def misregistration_offset(seed: int, length_px: float) -> Tuple[int, int]:
    """The (dx, dy) whole-pixel offset of the masks against the depth: length ``length_px``,
    direction drawn from ``seed`` (constant for a run, as a calibration error is), rounded."""
    if length_px <= 0.0:
        return 0, 0
    a = float(np.random.default_rng([int(seed), 0x3E6]).uniform(0.0, 2.0 * math.pi))
    return int(round(length_px * math.cos(a))), int(round(length_px * math.sin(a)))


class GroundTruthBackend(Backend):
    """The ``ground_truth`` backend: the simulator's instances, optionally made detector-like.

    ``needs_instance_mask = True``: the node subscribes ``~instance_mask`` and passes it to
    :meth:`infer`. With ``preset: exact`` and every imperfection of ``cfg`` at 0, the output is
    exactly :func:`instances_from_mask`'s (score 1.0); otherwise the same ``cfg.seed`` gives
    the same imperfections for the same frames.

    Attributes (besides :class:`~semantic_mapping.detection.base.Backend`'s):
        cfg: the :class:`GroundTruthConfig` in force (``cfg.resolved()`` of the one given:
            the preset applied).
        names: the COCO class names (index = COCO class id).
        rng: ``numpy.random.Generator`` seeded from ``cfg.seed``; the probabilistic
            imperfections (miss_prob, confusion, jitter, false positives, the plain score
            spread) draw from it, in frame order.
        offset: (dx, dy) whole pixels the masks are shifted against the depth
            (:func:`misregistration_offset`).

    The score model (any of ``score_half_size_px``, ``score_object_std``, ``score_view_std``,
    ``score_floor`` > 0) draws from generators seeded by the seed and the instance instead: the
    per-object offset and view function by (seed, instance value), the frame's flicker by
    (seed, instance value, box, pixel count), so
    the same instance image gives the same scores and misses whatever frames came before (a
    network is a function of its image, and a dropped frame changes nothing after it).
    """

    needs_instance_mask = True

    def __init__(self, cfg: Optional[GroundTruthConfig] = None, stats: Optional[StageStats] = None):
        super().__init__(stats)
        self.cfg = (cfg or GroundTruthConfig()).resolved()
        self.names = list(COCO_NAMES)
        self.rng = np.random.default_rng([int(self.cfg.seed), 0x6D7])
        self.offset = misregistration_offset(self.cfg.seed, self.cfg.misregistration_px)
        self._fps: List[list] = []  # [class_id, x, y, w, h, frames_left]
        self._seen: List[int] = []
        # instance value -> (N(0, 1) offset draw, (K, 3) view frequencies, (K,) phases)
        self._object_draws: Dict[int, tuple] = {}

    @property
    def score_model(self) -> bool:
        """True when scores come from the size / object / floor model."""
        c = self.cfg
        return (c.score_half_size_px > 0.0 or c.score_object_std > 0.0 or c.score_view_std > 0.0
                or c.score_floor > 0.0)

    def describe(self) -> str:
        """One line for the start-up log: the preset and the imperfections in force (pixels,
        probabilities, score model)."""
        c = self.cfg
        line = ('ground_truth backend (preset %s): instances from ~instance_mask; dilation %d px, '
                'jitter %.2f, miss %.2f, false positives %.2f/frame, confusion %.2f, '
                'score %.2f+-%.2f' % (c.preset, c.mask_dilation_px, c.boundary_jitter, c.miss_prob,
                                      c.false_positive_rate, c.confusion_prob, c.score_mean,
                                      c.score_std))
        if self.score_model:
            line += (' x L/(L+%.0f px), object offset +-%.3f, view term +-%.3f, missed below %.2f'
                     % (c.score_half_size_px, c.score_object_std, c.score_view_std,
                        c.score_floor))
        if c.mask_stride > 1:
            line += ('; masks at 1/%d resolution, closing max(%d cells, %.2f x box), holes %s'
                     % (c.mask_stride, c.mask_close_cells, c.mask_close_rel,
                        'filled' if c.mask_fill_holes else 'kept'))
        if self.offset != (0, 0):
            line += '; masks shifted (%+d, %+d) px against the depth' % self.offset
        return line

    def _score(self) -> float:
        c = self.cfg
        if c.score_std == 0.0:
            return c.score_mean
        return float(np.clip(self.rng.normal(c.score_mean, c.score_std), c.score_min, 1.0))

    def model_score(self, value: int, inst: Instance, image_shape: Tuple[int, int]) -> float:
        """The score model's score of one exact instance, before clipping (below
        ``score_floor``: missed).

        ``score_mean`` x L / (L + ``score_half_size_px``) (L = sqrt(visible pixels) px; small
        and far objects score lower), + ``score_object_std`` x the object's own N(0, 1) draw
        (the same in every frame: some objects a detector sees well, some badly), +
        ``score_view_std`` x g(u), a smooth random function of the view, unit variance, drawn
        once per object (random Fourier features of a Gaussian process with squared-exponential
        kernel, length scale :data:`VIEW_SCALE`, over u = (box centre x / W, y / H, ln L): the
        score drifts as the object moves through the image and grows or shrinks, and comes back
        when the view does), + ``score_std`` x this frame's N(0, 1) draw (flicker).
        """
        c = self.cfg
        n = int(np.count_nonzero(inst.mask))
        size = math.sqrt(n)
        mu = c.score_mean
        if c.score_half_size_px > 0.0:
            mu *= size / (size + c.score_half_size_px)
        if c.score_object_std > 0.0 or c.score_view_std > 0.0:
            draw = self._object_draws.get(value)
            if draw is None:
                g = np.random.default_rng([int(c.seed), 0x0B7, value])
                draw = (float(g.standard_normal()),
                        g.standard_normal((VIEW_FEATURES, 3)) / VIEW_SCALE,
                        g.uniform(0.0, 2.0 * math.pi, VIEW_FEATURES))
                self._object_draws[value] = draw
            z, omega, phase = draw
            mu += c.score_object_std * z
            if c.score_view_std > 0.0:
                x, y, w, h = inst.box
                u = np.array([(x + 0.5 * w) / image_shape[1], (y + 0.5 * h) / image_shape[0],
                              math.log(max(size, 1.0))])
                mu += c.score_view_std * math.sqrt(2.0 / VIEW_FEATURES) * float(
                    np.cos(omega @ u + phase).sum())
        if c.score_std > 0.0:
            x, y, w, h = inst.box
            mu += c.score_std * float(np.random.default_rng(
                [int(c.seed), 0x5C0, value, x, y, w, h, n]).standard_normal())
        return float(mu)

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
            masks shifted by :attr:`offset`, grown / shrunk / jittered, coarsened as ``cfg``
            says), then this frame's false positives (elliptic masks, scores ~N(0.45, 0.1)
            clipped to [score_min, 0.9]); boxes (x, y, w, h) int pixels, masks (h, w) bool
            cropped to their boxes (a coarse mask keeps its instance's box, as a decoder
            crops to its box; an instance whose coarse mask is empty is missed); true
            instances score ``score_mean``, or with ``score_std`` > 0 ~N(score_mean,
            score_std) clipped to [score_min, 1], or the score model's
            (:meth:`model_score`) clipped to [score_min, 1].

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
        modelled = self.score_model
        m = shift_image(np.asarray(instance_mask), *self.offset)
        out = []
        for value, inst in instances_with_values(m, c.min_pixels):
            if inst.class_id not in self._seen:
                self._seen.append(inst.class_id)
            if c.miss_prob > 0.0 and self.rng.random() < c.miss_prob:
                continue
            score = 1.0
            if modelled:
                score = self.model_score(value, inst, (h, w))
                if score < c.score_floor:
                    continue
            if c.confusion_prob > 0.0 and self.rng.random() < c.confusion_prob:
                alts = [COCO_IDS[n] for n in LOOK_ALIKES.get(inst.label, [])]
                if alts:
                    cid = alts[int(self.rng.integers(0, len(alts)))]
                    inst = dataclasses.replace(inst, class_id=cid, label=COCO_NAMES[cid])
            inst = self._perturb(inst, h, w)
            if inst is None:
                continue
            if c.mask_stride > 1:
                x, y, bw, bh = inst.box
                crop = m[y:y + bh, x:x + bw]
                mask = coarse_mask(inst.mask, inst.box, (h, w), c.mask_stride,
                                   c.mask_close_cells, c.mask_fill_holes, c.mask_close_rel,
                                   (crop != 0) & (crop != value))
                if not mask.any():
                    continue
                inst = dataclasses.replace(inst, mask=mask)
            inst.score = float(np.clip(score, c.score_min, 1.0)) if modelled else self._score()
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
