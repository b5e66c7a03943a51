"""How real detections look, measured the same way on real and simulated frames (ROS-free).

The yardstick of the ground-truth backend's ``realistic`` preset
(:data:`semantic_mapping.detection.config.REALISTIC_PRESET`); ``tools/mask_realism`` runs it
over bags and writes the calibration table.

- Depth behind the mask: for one detection, the valid depth pixels under its mask, their median
  depth, and how many lie more than ``far_m`` (0.3 m) behind that median. A mask that holds only
  its object has few such pixels (only an object deeper than 0.3 m along the ray has any);
  background seen through a chair back, between legs or past a coarse mask edge is farther.
  Pooled per class: (sum of far pixels) / (sum of valid pixels), each pixel weighted once.
- Scores per class: count, percentiles, the share at or above the tracker's thresholds.
- Which visible objects are found (:class:`RecallStats`), per class and apparent size, against
  a ground-truth instance image: the simulator's, or on a real frame one made from annotated 3D
  boxes and the registered depth (:func:`box_instance_image`).
- The score model's fit: :func:`fit_size_score` fits ``score = s_max L / (L + L_half)`` plus
  Gaussian spread (``L`` = square root of the visible pixel count, px) by maximum likelihood to
  the scores of the found objects and the misses (below the detector's confidence floor).
"""

from __future__ import annotations

import collections
import math
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.types import Instance

#: a mask pixel this far (m) behind the mask's median depth counts as background
FAR_BEHIND_M = 0.3
#: detections with fewer valid depth pixels under the mask are not counted
MIN_VALID_PIXELS = 20


def depth_metres(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres or float metres -> float32 metres, 0 where missing
    (0, NaN, inf)."""
    d = np.asarray(depth)
    z = d.astype(np.float32) * np.float32(0.001) if d.dtype == np.uint16 else d.astype(np.float32)
    z[~np.isfinite(z)] = 0.0
    return z


def far_behind_counts(z: np.ndarray, inst: Instance, far_m: float = FAR_BEHIND_M
                      ) -> Tuple[int, int]:
    """Valid depth pixels under ``inst``'s mask and how many lie more than ``far_m`` behind
    their median.

    Args:
        z: (H, W) float32 depth, metres, 0 = missing (:func:`depth_metres`).
        inst: the detection; box (x, y, w, h) px, mask (h, w) bool cropped to the box.
        far_m: metres behind the median that count as far.
    Returns:
        (n_valid, n_far), ints.
    """
    x, y, w, h = inst.box
    H, W = z.shape
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x1 <= x0 or y1 <= y0:
        return 0, 0
    m = inst.mask[y0 - y:y1 - y, x0 - x:x1 - x]
    v = z[y0:y1, x0:x1][m]
    v = v[v > 0.0]
    if v.size == 0:
        return 0, 0
    return int(v.size), int(np.count_nonzero(v > np.median(v) + far_m))


class RealismStats:
    """Accumulates detections of many frames; :meth:`summary` gives the per-class figures.

    Attributes:
        frames: frames added.
        rows: per class, list of (score, mask pixels, valid depth pixels, far pixels).
    """

    def __init__(self, far_m: float = FAR_BEHIND_M, min_valid: int = MIN_VALID_PIXELS):
        self.far_m = float(far_m)
        self.min_valid = int(min_valid)
        self.frames = 0
        self.rows: Dict[str, List[Tuple[float, int, int, int]]] = collections.defaultdict(list)

    def add_frame(self, depth: np.ndarray, instances: Iterable[Instance]) -> None:
        """One frame: (H, W) depth (uint16 mm or float m) and its detections."""
        z = depth_metres(depth)
        self.frames += 1
        for inst in instances:
            n, far = far_behind_counts(z, inst, self.far_m)
            self.rows[inst.label].append((float(inst.score), int(np.count_nonzero(inst.mask)),
                                          n, far))

    def summary(self, thresholds: Sequence[float] = (0.5, 0.6)) -> Dict[str, dict]:
        """Per class (most detections first): ``n`` detections, ``per_frame``,
        ``far_share`` (pooled far / valid pixels over the detections with at least
        ``min_valid`` valid pixels), ``far_share_mean`` (mean of the per-mask shares),
        ``score_p10`` / ``p50`` / ``p90``, ``score_ge_<t>`` (share of detections scoring at
        least t), ``size_p50`` (median square root of the mask pixel count, px)."""
        out: Dict[str, dict] = collections.OrderedDict()
        for label, rows in sorted(self.rows.items(), key=lambda kv: (-len(kv[1]), kv[0])):
            a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
            ok = a[:, 2] >= self.min_valid
            s = a[:, 0]
            d = {'n': int(a.shape[0]), 'per_frame': a.shape[0] / max(self.frames, 1),
                 'far_share': float(a[ok, 3].sum() / a[ok, 2].sum()) if ok.any() else float('nan'),
                 'far_share_mean': (float(np.mean(a[ok, 3] / a[ok, 2])) if ok.any()
                                    else float('nan')),
                 'score_p10': float(np.percentile(s, 10)), 'score_p50': float(np.median(s)),
                 'score_p90': float(np.percentile(s, 90)),
                 'size_p50': float(np.median(np.sqrt(a[:, 1])))}
            for t in thresholds:
                d['score_ge_%g' % t] = float(np.mean(s >= t))
            out[label] = d
        return out

    def sizes_scores(self, labels: Optional[Sequence[str]] = None) -> Tuple[np.ndarray, np.ndarray]:
        """(N,) apparent sizes L = sqrt(mask pixels) px and (N,) scores of the detections of
        ``labels`` (None = every class)."""
        rows = [r for k, v in self.rows.items() if labels is None or k in labels for r in v]
        a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        return np.sqrt(a[:, 1]), a[:, 0]


def fit_size_score(sizes: np.ndarray, scores: np.ndarray, floor: float
                   ) -> Dict[str, float]:
    """Maximum-likelihood fit of ``score ~ N(s_max L / (L + L_half), sigma)`` with the
    detector's confidence floor.

    Two kinds of data: ``scores`` NaN marks a visible object the detector missed (its score
    fell below ``floor``: a censored observation, likelihood Phi((floor - mu) / sigma)); a
    finite score is a detection. When no score is NaN (detections only, the misses unknown)
    the detections are taken as truncated at ``floor`` (likelihood pdf / (1 - Phi)), which
    leaves the miss rate unidentified (a low mean with a wide spread fits as well as a high
    mean with a narrow one): measure the misses (``tools/mask_realism --annotations``).

    A grid search (s_max 0.3..1.2, L_half 0..200 px, sigma 0.03..0.3), then the best cell's
    neighbourhood on a finer grid; deterministic.

    Args:
        sizes: (N,) apparent sizes L, px (sqrt of the visible pixel count).
        scores: (N,) scores, NaN = missed.
        floor: the detector's confidence threshold.
    Returns:
        {'s_max', 'l_half_px', 'sigma', 'n', 'missed', 'loglik'}.
    """
    from scipy.special import log_ndtr
    L = np.asarray(sizes, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64)
    if L.size < 3:
        raise ValueError('need at least 3 objects to fit the score model, got %d' % L.size)
    miss = ~np.isfinite(s)
    censored = bool(miss.any())
    Lh, sh, Lm = L[~miss], s[~miss], L[miss]

    def loglik(smax: np.ndarray, lh: np.ndarray, sig: np.ndarray) -> np.ndarray:
        # broadcast: parameters (..., 1), objects (N,)
        smax, lh, sig = smax[..., None], lh[..., None], sig[..., None]
        mu = smax * Lh / (Lh + lh)
        ll = (-0.5 * ((sh - mu) / sig) ** 2 - np.log(sig) - 0.5 * math.log(2 * math.pi))
        if censored:
            total = ll.sum(axis=-1) + log_ndtr((floor - smax * Lm / (Lm + lh)) / sig).sum(axis=-1)
        else:
            total = (ll - log_ndtr((mu - floor) / sig)).sum(axis=-1)
        return total

    def search(g1: np.ndarray, g2: np.ndarray, g3: np.ndarray) -> Tuple[float, float, float, float]:
        A, B, C = np.meshgrid(g1, g2, g3, indexing='ij')
        ll = np.stack([loglik(A[i], B[i], C[i]) for i in range(A.shape[0])]).ravel()
        k = int(np.argmax(ll))
        i, j, m = np.unravel_index(k, A.shape)
        return float(A[i, j, m]), float(B[i, j, m]), float(C[i, j, m]), float(ll[k])

    a, b, c, _ = search(np.linspace(0.3, 1.2, 46), np.linspace(0.0, 200.0, 41),
                        np.linspace(0.03, 0.3, 28))
    a, b, c, ll = search(np.linspace(max(a - 0.04, 0.05), a + 0.04, 17),
                         np.linspace(max(b - 10.0, 0.0), b + 10.0, 21),
                         np.linspace(max(c - 0.02, 0.005), c + 0.02, 17))
    return {'s_max': a, 'l_half_px': b, 'sigma': c, 'n': int(L.size), 'missed': int(miss.sum()),
            'loglik': ll}

#: apparent-size bins of the recall table, px (L = sqrt of the visible pixel count)
SIZE_BINS = (0.0, 40.0, 80.0, 160.0, float('inf'))
#: objects with fewer visible pixels are not counted in the recall (not a fair target)
MIN_VISIBLE_PIXELS = 100
#: a detection finds an object when its mask covers this share of the object's visible pixels
COVER_SHARE = 0.5
#: metres above an annotation box's bottom face that belong to its support (floor, table top)
SUPPORT_M = 0.015


def box_instance_image(depth: np.ndarray, intrinsics, T_world_camera: np.ndarray,
                       boxes: Sequence, support_m: float = SUPPORT_M) -> np.ndarray:
    """A ground-truth instance image of a real frame from annotated 3D boxes: each valid depth
    pixel, back-projected to the world, belongs to the box that holds it (the smallest when
    several do), except within ``support_m`` of the box's bottom face: that is the floor or
    table top the object stands on (an annotation box rests on its support).

    Args:
        depth: (H, W) uint16 mm or float m, 0 = missing; registered to the colour image.
        intrinsics: pinhole ``fx, fy, cx, cy`` (px) of that image.
        T_world_camera: (4, 4) pose of the optical frame in the boxes' frame.
        boxes: annotated boxes (:class:`~semantic_mapping.eval.labelcloud.LabelBox`: centroid,
            dimensions (length, width, height) m, R with the box's axes as columns, z up).
        support_m: metres above the bottom face left out.
    Returns:
        (H, W) int32: k + 1 for box k, 0 elsewhere.
    """
    z = depth_metres(depth)
    H, W = z.shape
    v, u = np.nonzero(z > 0.0)
    zz = z[v, u].astype(np.float64)
    pc = np.stack([(u - intrinsics.cx) * zz / intrinsics.fx,
                   (v - intrinsics.cy) * zz / intrinsics.fy, zz], axis=1)
    T = np.asarray(T_world_camera, dtype=np.float64)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    out = np.zeros((H, W), dtype=np.int32)
    order = sorted(range(len(boxes)), key=lambda k: -float(np.prod(_dims(boxes[k]))))
    for k in order:  # largest first, so a smaller box inside it overwrites
        b = boxes[k]
        half = 0.5 * _dims(b)
        local = (pw - np.asarray(b.centroid, dtype=np.float64)) @ np.asarray(b.R, dtype=np.float64)
        inside = np.all(np.abs(local) <= half, axis=1) & (local[:, 2] > support_m - half[2])
        out[v[inside], u[inside]] = k + 1
    return out


def _dims(box) -> np.ndarray:
    d = getattr(box, 'dimensions', None)
    return np.asarray(d if d is not None else box.extent, dtype=np.float64).reshape(3)


def _value_index(values: np.ndarray) -> np.ndarray:
    """Lookup table truth value -> its index in the sorted positive ``values`` (K,), -1 for
    values not in it: (max + 1,) int64."""
    lut = np.full(int(values.max()) + 1, -1, dtype=np.int64)
    lut[values] = np.arange(values.size)
    return lut


def _covered(truth: np.ndarray, lut: np.ndarray, k: int, inst: Instance) -> np.ndarray:
    """(k,) int64: how many pixels of each of the k truth values (:func:`_value_index` order)
    the detection's mask covers ((H, W) integer truth image; the box is clipped to it)."""
    H, W = truth.shape
    x, y, w, h = inst.box
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if x1 <= x0 or y1 <= y0:
        return np.zeros(k, dtype=np.int64)
    t = truth[y0:y1, x0:x1][inst.mask[y0 - y:y1 - y, x0 - x:x1 - x]]
    idx = lut[t[(t > 0) & (t < lut.size)]]
    return np.bincount(idx[idx >= 0], minlength=k)


class RecallStats:
    """Which visible objects the detector finds, per class and apparent size.

    An object (one value of a ground-truth instance image) with at least ``min_visible``
    visible pixels is found by a detection of its class whose mask covers at least
    ``cover`` of those pixels; a detection of another class covering as much counts as
    ``other`` (a label swap).

    Attributes:
        rows: per class, list of (L px, found, found as another class, score of the best
            same-class detection that found it or NaN).
    """

    def __init__(self, min_visible: int = MIN_VISIBLE_PIXELS, cover: float = COVER_SHARE):
        self.min_visible = int(min_visible)
        self.cover = float(cover)
        self.rows: Dict[str, List[Tuple[float, bool, bool, float]]] = \
            collections.defaultdict(list)

    def add_frame(self, truth: np.ndarray, labels: Dict[int, str],
                  instances: Sequence[Instance]) -> None:
        """One frame: (H, W) integer truth image (0 = none), the label of each truth value,
        and the frame's detections."""
        values, counts = np.unique(truth, return_counts=True)
        keep = (values != 0) & (counts >= self.min_visible)
        if not keep.any():
            return
        values, counts = values[keep], counts[keep]
        lut = _value_index(values)
        score = np.full(values.size, -np.inf)
        other = np.zeros(values.size, dtype=bool)
        for inst in instances:
            covered = _covered(truth, lut, values.size, inst)
            if not covered.any():
                continue
            hit = covered >= self.cover * counts
            for i in np.flatnonzero(hit):
                if labels.get(int(values[i])) == inst.label:
                    score[i] = max(score[i], float(inst.score))
                else:
                    other[i] = True
        for i, v in enumerate(values.tolist()):
            lab = labels.get(int(v))
            if lab is not None:
                found = bool(np.isfinite(score[i]))
                self.rows[lab].append((math.sqrt(float(counts[i])), found,
                                       bool(other[i] and not found),
                                       float(score[i]) if found else float('nan')))

    def summary(self, bins: Sequence[float] = SIZE_BINS) -> Dict[str, dict]:
        """Per class and ``'all'``: ``n`` visible object-frames, ``found`` share, ``other``
        share (found only as another class), and per size bin ``[lo, hi)`` px the
        (n, found share) as ``by_size`` {'lo-hi': [n, share]}."""
        out: Dict[str, dict] = collections.OrderedDict()
        everything = [r for v in self.rows.values() for r in v]
        for label, rows in sorted(self.rows.items(), key=lambda kv: (-len(kv[1]), kv[0])) + [
                ('all', everything)]:
            a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
            if a.shape[0] == 0:
                continue
            by = collections.OrderedDict()
            for lo, hi in zip(bins[:-1], bins[1:]):
                sel = (a[:, 0] >= lo) & (a[:, 0] < hi)
                by['%g-%g' % (lo, hi)] = [int(sel.sum()),
                                          float(a[sel, 1].mean()) if sel.any() else float('nan')]
            out[label] = {'n': int(a.shape[0]), 'found': float(a[:, 1].mean()),
                          'other': float(a[:, 2].mean()), 'by_size': by}
        return out

    def censored(self, labels: Optional[Sequence[str]] = None) -> Tuple[np.ndarray, np.ndarray]:
        """(N,) apparent sizes L px and (N,) scores (NaN = missed) of the visible objects of
        ``labels`` (None = every class): the input of :func:`fit_size_score`."""
        rows = [r for k, v in self.rows.items() if labels is None or k in labels for r in v]
        a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        return a[:, 0], a[:, 3]


class ReachStats:
    """Which objects a detector can bring to the map at all: the ceiling of any mapping.

    An object (one value of a ground-truth instance image) is *published* in a frame when a
    tracked detection of its class (``track_id`` >= 0: what the detection node publishes)
    covers at least ``cover`` of its visible pixels, and *mapped* in that frame when at least
    ``min_valid`` of the covered pixels have depth within [``min_depth``, ``max_depth``] (the
    mapping node's range; without depth a detection gives no points). An object mapped in
    fewer than ``confirm`` frames (the world's ``confirm_detections``) can never be a confirmed
    map object, whatever re-identification does. With every reachable object mapped perfectly
    and nothing else, a class's AP is its reachable share: :meth:`summary` gives that ceiling
    per class and its class mean (the evaluation's mAP).

    Attributes:
        seen: value -> label of every object that appeared in a truth image.
        visible, published, mapped: value -> frames (visible: >= ``min_visible`` pixels).
    """

    def __init__(self, min_depth: float, max_depth: float, min_visible: int = MIN_VISIBLE_PIXELS,
                 cover: float = COVER_SHARE, min_valid: int = MIN_VALID_PIXELS):
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        self.min_visible, self.cover, self.min_valid = int(min_visible), float(cover), \
            int(min_valid)
        self.seen: Dict[int, str] = {}
        self.visible: Dict[int, int] = collections.Counter()
        self.published: Dict[int, int] = collections.Counter()
        self.mapped: Dict[int, int] = collections.Counter()

    def add_frame(self, truth: np.ndarray, labels: Dict[int, str], depth: np.ndarray,
                  tracked: Sequence[Instance]) -> None:
        """One frame: (H, W) integer truth image (0 = none), the label of each value, the
        (H, W) depth (uint16 mm or float m, registered to the truth) and the tracker's
        output (instances; ``track_id`` -1 = not published)."""
        values, counts = np.unique(truth, return_counts=True)
        nz = values != 0
        values, counts = values[nz], counts[nz]
        for v in values.tolist():
            if int(v) in labels:
                self.seen.setdefault(int(v), labels[int(v)])
        if values.size == 0:
            return
        for v in values[counts >= self.min_visible].tolist():
            self.visible[int(v)] += 1
        z = depth_metres(depth)
        # the truth where the depth is in the mapping range (0 elsewhere)
        truth_in_range = np.where((z >= self.min_depth) & (z <= self.max_depth), truth, 0)
        lut = _value_index(values)
        published = np.zeros(values.size, dtype=bool)
        mapped = np.zeros(values.size, dtype=bool)
        for inst in tracked:
            if inst.track_id < 0:
                continue
            covered = _covered(truth, lut, values.size, inst)
            if not covered.any():
                continue
            in_range = _covered(truth_in_range, lut, values.size, inst)
            same = np.array([labels.get(int(v)) == inst.label for v in values.tolist()])
            hit = same & (covered >= self.cover * counts) & (counts >= self.min_visible)
            published |= hit
            mapped |= hit & (in_range >= self.min_valid)
        for i in np.flatnonzero(published):
            self.published[int(values[i])] += 1
        for i in np.flatnonzero(mapped):
            self.mapped[int(values[i])] += 1

    def summary(self, confirm: int, annotated: Optional[Dict[str, int]] = None) -> dict:
        """Per class: ``objects`` (annotated, else seen), ``visible`` (ever >= min_visible px),
        ``published`` (in >= 1 frame), ``reachable`` (mapped in >= ``confirm`` frames) and
        ``ceiling`` (reachable / objects); ``ceiling_mAP``, the mean of the class ceilings.

        Args:
            confirm: frames an object needs to be confirmed (``confirm_detections``).
            annotated: label -> objects of the annotation (objects never in view count too);
                None = the objects seen in the truth images.
        """
        per: Dict[str, dict] = collections.OrderedDict()
        counts = collections.Counter(self.seen.values()) if annotated is None else annotated
        for label in sorted(counts):
            vals = [v for v, lab in self.seen.items() if lab == label]
            reach = sum(1 for v in vals if self.mapped.get(v, 0) >= confirm)
            n = int(counts[label])
            per[label] = {'objects': n,
                          'visible': sum(1 for v in vals if self.visible.get(v, 0) > 0),
                          'published': sum(1 for v in vals if self.published.get(v, 0) > 0),
                          'reachable': reach, 'ceiling': reach / n if n else float('nan')}
        ceil = [d['ceiling'] for d in per.values() if d['objects'] > 0]
        return {'classes': per, 'confirm': int(confirm),
                'ceiling_mAP': float(np.mean(ceil)) if ceil else float('nan')}
