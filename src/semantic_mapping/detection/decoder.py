"""YOLOv8-seg pre- and post-processing, as Ultralytics does it (ROS-free, numpy + OpenCV).

Pre-processing: letterbox (keep the aspect ratio, resize with bilinear interpolation, pad
centred with grey 114), RGB, scale to 0..1, NCHW float32.

Post-processing of the two outputs of a YOLOv8-seg export:

- ``output0`` (1, 4 + nc + nm, N): per anchor the box (cx, cy, w, h in model-input pixels), nc
  class scores (already sigmoid) and nm mask coefficients;
- ``output1`` (1, nm, mh, mw): mask prototypes (mh = H/4 for a H-pixel input).

Best class per anchor, confidence threshold, optional class allow-list, class-aware greedy NMS,
at most ``max_det`` detections; boxes are mapped back to the original image (undo the letterbox)
and clipped; masks are ``coefficients @ prototypes`` (logits), cropped to the letterbox content,
bilinearly resized to the original resolution (Ultralytics' ``retina_masks=True`` path,
``process_mask_native``), thresholded (logit > logit(mask_threshold)) and cropped to the box.
Masks are only evaluated inside their boxes, so the cost scales with box area, not image area.
"""

from __future__ import annotations

import dataclasses
import math
from typing import List, NamedTuple, Optional, Sequence, Tuple

import cv2
import numpy as np

from semantic_mapping.types import Instance

PAD_VALUE = 114
MAX_WH = 7680.0  # class offset for class-aware NMS, as Ultralytics
BOX_LIMIT = 1e5  # model-input pixels; box corners are clipped to +-this before NMS


@dataclasses.dataclass
class Letterbox:
    """The letterbox that maps an (height, width) image into the (in_h, in_w) model input.

    Attributes:
        height, width: original image size, pixels.
        in_h, in_w: model input size, pixels.
        new_h, new_w: size of the resized image content inside the input, pixels.
        top, bottom, left, right: padding, pixels.
    """

    height: int
    width: int
    in_h: int
    in_w: int
    new_h: int
    new_w: int
    top: int
    bottom: int
    left: int
    right: int

    @staticmethod
    def fit(height: int, width: int, in_h: int, in_w: int) -> 'Letterbox':
        """Ultralytics' LetterBox (centred, scale-up allowed, no stride rounding)."""
        if height <= 0 or width <= 0:
            raise ValueError('image has zero size (%dx%d)' % (width, height))
        r = min(in_h / height, in_w / width)
        new_w, new_h = max(int(round(width * r)), 1), max(int(round(height * r)), 1)
        dw, dh = (in_w - new_w) / 2.0, (in_h - new_h) / 2.0
        top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
        left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
        return Letterbox(height, width, in_h, in_w, new_h, new_w, top, bottom, left, right)

    def boxes_to_image(self, xyxy: np.ndarray) -> np.ndarray:
        """(N, 4) x1, y1, x2, y2 in model-input pixels -> original image pixels, clipped
        (Ultralytics' ``scale_boxes``)."""
        gain = min(self.in_h / self.height, self.in_w / self.width)
        new_h, new_w = max(round(self.height * gain), 1), max(round(self.width * gain), 1)
        gain_y, gain_x = new_h / self.height, new_w / self.width
        pad_x = round((self.in_w - new_w) / 2 - 0.1)
        pad_y = round((self.in_h - new_h) / 2 - 0.1)
        out = np.asarray(xyxy, dtype=np.float32).copy()
        out[:, [0, 2]] = ((out[:, [0, 2]] - pad_x) / gain_x).clip(0, self.width)
        out[:, [1, 3]] = ((out[:, [1, 3]] - pad_y) / gain_y).clip(0, self.height)
        return out


def preprocess(rgb: np.ndarray, lb: Letterbox, out: Optional[np.ndarray] = None) -> np.ndarray:
    """The (1, 3, in_h, in_w) float32 0..1 RGB model input of an (H, W, 3) uint8 RGB image.

    ``out`` (optional) is a buffer of that shape to fill (saves an allocation per frame).
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError('expected an (H, W, 3) uint8 RGB image, got %s %s' % (rgb.shape, rgb.dtype))
    if (rgb.shape[0], rgb.shape[1]) != (lb.height, lb.width):
        raise ValueError('image is %dx%d but the letterbox was made for %dx%d'
                         % (rgb.shape[1], rgb.shape[0], lb.width, lb.height))
    if (lb.new_h, lb.new_w) != (lb.height, lb.width):
        img = cv2.resize(rgb, (lb.new_w, lb.new_h), interpolation=cv2.INTER_LINEAR)
    else:
        img = rgb
    if out is None:
        out = np.empty((1, 3, lb.in_h, lb.in_w), dtype=np.float32)
    t, b, l, r = lb.top, lb.top + lb.new_h, lb.left, lb.left + lb.new_w
    pad = PAD_VALUE / 255.0
    out[0, :, :t] = pad  # the padding only: the content is written below
    out[0, :, b:] = pad
    out[0, :, t:b, :l] = pad
    out[0, :, t:b, r:] = pad
    if not img.flags.c_contiguous:
        img = np.ascontiguousarray(img)
    # one contiguous plane per channel (cv2.split) scales faster than a strided HWC -> CHW read
    for c, plane in enumerate(cv2.split(img)):
        np.multiply(plane, np.float32(1.0 / 255.0), out=out[0, c, t:b, l:r], casting='unsafe')
    return out


@dataclasses.dataclass
class Decoded:
    """Decoder result, ordered by score (highest first).

    Attributes:
        xyxy: (N, 4) float32 boxes x1, y1, x2, y2 in original image pixels (clipped).
        scores: (N,) float32, 0..1.
        class_ids: (N,) int64.
        boxes: (N, 4) int64 integer boxes x, y, w, h: the pixels (c, r) with x1 <= c < x2 and
            y1 <= r < y2, i.e. x = ceil(x1), w = ceil(x2) - ceil(x1).
        masks: N (h, w) bool masks, each cropped to its integer box.
        nonfinite: anchors dropped because the network gave NaN or infinite class scores or
            box values, plus non-finite mask prototype values (read as 0); a damaged model or
            an fp16 overflow, 0 for a healthy model.
        degenerate: detections dropped after NMS because their box has no area inside the image.
        capped: NMS stopped at ``max_det`` with candidates left unexamined.
    """

    xyxy: np.ndarray
    scores: np.ndarray
    class_ids: np.ndarray
    boxes: np.ndarray
    masks: List[np.ndarray]
    nonfinite: int = 0
    degenerate: int = 0
    capped: bool = False

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    @staticmethod
    def empty(nonfinite: int = 0) -> 'Decoded':
        """No detections (arrays of length 0 with the dtypes above), ``nonfinite`` dropped."""
        return Decoded(np.zeros((0, 4), np.float32), np.zeros(0, np.float32),
                       np.zeros(0, np.int64), np.zeros((0, 4), np.int64), [], nonfinite)

    def to_instances(self, names: Sequence[str]) -> List[Instance]:
        """Untracked instances (track_id -1), labels from ``names`` (index = class id)."""
        out = []
        for i in range(len(self)):
            c = int(self.class_ids[i])
            label = names[c] if 0 <= c < len(names) else str(c)
            out.append(Instance(class_id=c, label=label, score=float(self.scores[i]),
                                box=tuple(int(v) for v in self.boxes[i]), mask=self.masks[i]))
        return out


def nms(xyxy: np.ndarray, scores: np.ndarray, iou_threshold: float,
        max_keep: Optional[int] = None) -> np.ndarray:
    """Greedy non-maximum suppression; (K,) int64 indices kept, highest score first.

    Args:
        xyxy: (N, 4) finite boxes; scores: (N,) finite. A box is suppressed when its IoU with a
            kept, higher-scoring box exceeds ``iou_threshold``.
        max_keep: stop once this many are kept (the same first ``max_keep`` as a full run, in
            at most ``max_keep`` iterations however many candidates there are).
    """
    order = np.argsort(-scores, kind='stable')
    x1, y1, x2, y2 = (xyxy[:, k] for k in range(4))
    area = (x2 - x1) * (y2 - y1)
    keep = []
    limit = len(order) if max_keep is None else max(int(max_keep), 0)
    while order.size and len(keep) < limit:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        w = np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest])
        h = np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest])
        inter = np.clip(w, 0, None) * np.clip(h, 0, None)
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def _linear_taps(n_out: int, n_in: int, start: int, stop: int
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source indices and weights of a bilinear resize from n_in to n_out samples
    (``align_corners=False``, as torch/OpenCV), for output samples start..stop-1."""
    scale = np.float32(n_in / n_out)
    src = (np.arange(start, stop, dtype=np.float32) + np.float32(0.5)) * scale - np.float32(0.5)
    src = np.maximum(src, 0)
    i0 = np.minimum(src.astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, (src - i0).astype(np.float32)


class _RegionTaps(NamedTuple):
    """The bilinear taps of the output rows r0..r1-1 and columns c0..c1-1 of a resize,
    relative to the source window ``ylo:yhi, xlo:xhi`` they read: (R,) and (C,) int64 first
    and second source row / column, (R,) and (C,) float32 weights of the second."""

    y0: np.ndarray
    y1: np.ndarray
    wy: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    wx: np.ndarray
    ylo: int
    yhi: int
    xlo: int
    xhi: int


def _region_taps(out_h: int, out_w: int, in_h: int, in_w: int, r0: int, r1: int, c0: int,
                 c1: int) -> _RegionTaps:
    """The taps of rows r0..r1-1, columns c0..c1-1 of the bilinear resize of an (in_h, in_w)
    image to (out_h, out_w) (``align_corners=False``) and the source window they read."""
    y0, y1, wy = _linear_taps(out_h, in_h, r0, r1)
    x0, x1, wx = _linear_taps(out_w, in_w, c0, c1)
    # the taps are non-decreasing: the window runs from the first tap to the last
    ylo, xlo = int(y0[0]), int(x0[0])
    return _RegionTaps(y0 - ylo, y1 - ylo, wy, x0 - xlo, x1 - xlo, wx, ylo, int(y1[-1]) + 1,
                       xlo, int(x1[-1]) + 1)


def _blend(win: np.ndarray, taps: _RegionTaps) -> np.ndarray:
    """The (R, C) float32 resized region of the (yhi - ylo, xhi - xlo) float32 source window
    ``win``: each output row blends its two source rows, then each output column its two
    source columns (elementwise; rows first, as the separable resize)."""
    wy = taps.wy[:, None]
    rows = win[taps.y0] * (np.float32(1.0) - wy)
    rows += win[taps.y1] * wy
    out = rows[:, taps.x0] * (np.float32(1.0) - taps.wx)
    out += rows[:, taps.x1] * taps.wx
    return out


def masks_in_boxes(protos: np.ndarray, coeffs: np.ndarray, xyxy: np.ndarray, lb: Letterbox,
                   threshold: float = 0.5) -> Tuple[np.ndarray, List[np.ndarray]]:
    """Instance masks at the original resolution, each cropped to its box.

    A mask's logits (coefficients . prototypes) are made only on the prototype samples its
    box's bilinear taps read, and resized only inside the box (:func:`_blend`), so the
    cost scales with box area; the arithmetic is elementwise numpy (no BLAS call, whose
    threads would spin on the other cores). Equal to the whole-image path (logits of every
    prototype pixel, resized to the image, cropped) to float32 rounding.

    Args:
        protos: (nm, mh, mw) float32 prototypes.
        coeffs: (N, nm) float32 mask coefficients.
        xyxy: (N, 4) boxes in original image pixels (clipped).
        lb: the letterbox of the frame.
        threshold: mask probability threshold (sigmoid(logit) > threshold).

    Returns:
        (N, 4) int64 integer boxes x, y, w, h and N (h, w) bool masks (Ultralytics'
        ``process_mask_native`` restricted to each box).
    """
    _, mh, mw = protos.shape
    n = coeffs.shape[0]
    h, w = lb.height, lb.width
    boxes = np.zeros((n, 4), dtype=np.int64)
    masks: List[np.ndarray] = []
    if n == 0:
        return boxes, masks
    protos = protos.astype(np.float32, copy=False)
    coeffs = coeffs.astype(np.float32)
    # Upsample first when the letterbox padding is not a whole number of prototype pixels
    # (the factor 1, 2 or 4 that makes it whole), as Ultralytics.
    gain = min(4 * mh / h, 4 * mw / w)
    pad = (4 * mh - max(round(h * gain), 1)) | (4 * mw - max(round(w * gain), 1))
    f = 4 // math.gcd(4, pad | pad // 2)
    ph, pw = mh * f, mw * f
    g = min(ph / h, pw / w)
    pad_w, pad_h = (pw - max(round(w * g), 1)) / 2, (ph - max(round(h * g), 1)) / 2
    top, left = round(pad_h - 0.1), round(pad_w - 0.1)
    bottom, right = top + max(round(h * g), 1), left + max(round(w * g), 1)
    t = float(threshold)
    cut = np.float32(math.log(t / (1.0 - t))) if 0.0 < t < 1.0 else np.float32(
        -np.inf if t <= 0.0 else np.inf)
    # Pixels (c, r) with x1 <= c < x2 and y1 <= r < y2.
    starts = np.ceil(xyxy[:, :2]).astype(np.int64)
    stops = np.ceil(xyxy[:, 2:4]).astype(np.int64)
    starts[:, 0] = starts[:, 0].clip(0, w)
    starts[:, 1] = starts[:, 1].clip(0, h)
    stops[:, 0] = stops[:, 0].clip(starts[:, 0], w)
    stops[:, 1] = stops[:, 1].clip(starts[:, 1], h)
    for i in range(n):
        (c0, r0), (c1, r1) = starts[i], stops[i]
        boxes[i] = (c0, r0, c1 - c0, r1 - r0)
        if c1 <= c0 or r1 <= r0:
            masks.append(np.zeros((r1 - r0, c1 - c0), dtype=bool))
            continue
        taps = _region_taps(h, w, bottom - top, right - left, r0, r1, c0, c1)
        if f == 1:
            # the logits of the prototype samples the taps read (the content starts at
            # top, left of the prototypes)
            win = np.einsum('k,kyx->yx', coeffs[i],
                            protos[:, top + taps.ylo:top + taps.yhi,
                                   left + taps.xlo:left + taps.xhi])
        else:
            full = cv2.resize(np.einsum('k,kyx->yx', coeffs[i], protos), (pw, ph),
                              interpolation=cv2.INTER_LINEAR)
            win = full[top + taps.ylo:top + taps.yhi, left + taps.xlo:left + taps.xhi]
        masks.append(_blend(win, taps) > cut)
    return boxes, masks


def decode(output0: np.ndarray, output1: np.ndarray, lb: Letterbox, conf_threshold: float = 0.25,
           iou_threshold: float = 0.7, max_det: int = 300,
           allowed_classes: Optional[Sequence[int]] = None, mask_threshold: float = 0.5,
           min_mask_pixels: int = 1) -> Decoded:
    """Detections of one image from the raw YOLOv8-seg outputs.

    Args:
        output0: (1, 4 + nc + nm, N) or (4 + nc + nm, N) float32.
        output1: (1, nm, mh, mw) or (nm, mh, mw) float32 prototypes.
        lb: the frame's letterbox.
        conf_threshold: keep anchors whose best class score exceeds this.
        iou_threshold: class-aware NMS threshold.
        max_det: at most this many detections.
        allowed_classes: class ids to keep (None = all); applied to each anchor's best class.
        mask_threshold: mask probability threshold.
        min_mask_pixels: drop detections whose mask has fewer pixels (1 drops empty masks,
            as Ultralytics does).

    Returns:
        :class:`Decoded`, highest score first, in the original image's pixels.
    """
    pred = output0[0] if output0.ndim == 3 else output0
    protos = output1[0] if output1.ndim == 4 else output1
    nm = protos.shape[0]
    nc = pred.shape[0] - 4 - nm
    if nc < 1:
        raise ValueError('output0 has %d rows; expected 4 box + nc classes + %d mask coefficients'
                         % (pred.shape[0], nm))
    cls_scores = pred[4:4 + nc]
    conf = cls_scores.max(axis=0)  # a row-wise reduction: much faster than argmax over axis 0
    # NaN never passes the threshold; +inf would, so candidates must be finite in score and box
    idx = np.flatnonzero(conf > conf_threshold)
    finite = np.isfinite(conf)
    nonfinite = int(conf.size - np.count_nonzero(finite))
    if idx.size:
        ok = np.isfinite(conf[idx]) & np.isfinite(pred[:4, idx]).all(axis=0)
        if not ok.all():
            nonfinite += int(np.count_nonzero(finite[idx] & ~ok))
            idx = idx[ok]
    best = cls_scores[:, idx].argmax(axis=0).astype(np.int64)
    if allowed_classes is not None:
        ok = np.isin(best, np.asarray(list(allowed_classes), dtype=np.int64))
        idx, best = idx[ok], best[ok]
    if idx.size == 0:
        return Decoded.empty(nonfinite)
    conf = np.minimum(conf[idx].astype(np.float32), np.float32(1.0))
    cx, cy, bw, bh = (pred[k, idx].astype(np.float32) for k in range(4))
    xyxy = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)
    # absurd (finite) sizes would make areas infinite and IoUs NaN; no real box comes near this
    np.clip(xyxy, -BOX_LIMIT, BOX_LIMIT, out=xyxy)
    kept = nms(xyxy + (best.astype(np.float32) * np.float32(MAX_WH))[:, None], conf,
               iou_threshold, max_det)
    xyxy_img = lb.boxes_to_image(xyxy[kept])
    coeffs = pred[4 + nc:, idx[kept]].T
    if not np.isfinite(coeffs).all():
        coeffs = np.nan_to_num(coeffs, nan=0.0, posinf=0.0, neginf=0.0)
    if not np.isfinite(protos).all():  # one NaN would spread over every mask resized through it
        nonfinite += int(protos.size - np.count_nonzero(np.isfinite(protos)))
        protos = np.nan_to_num(protos, nan=0.0, posinf=0.0, neginf=0.0)
    boxes, masks = masks_in_boxes(protos, coeffs, xyxy_img, lb, mask_threshold)
    area = boxes[:, 2] * boxes[:, 3]
    pixels = np.array([np.count_nonzero(m) for m in masks], dtype=np.int64)
    good = (area > 0) & (pixels >= min_mask_pixels)
    sel = np.flatnonzero(good)
    degenerate = int(np.count_nonzero(area == 0))
    return Decoded(xyxy=xyxy_img[sel], scores=conf[kept][sel], class_ids=best[kept][sel],
                   boxes=boxes[sel], masks=[masks[i] for i in sel], nonfinite=nonfinite,
                   degenerate=degenerate, capped=bool(len(kept) >= max_det and idx.size > max_det))
