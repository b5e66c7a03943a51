"""Detection metrics of a map against ground truth over a Dice matrix (thesis 7.1-7.2; ROS-free).

Everything here works on plain arrays: a Dice matrix ``D`` (N ground truths x M predictions,
from :func:`semantic_mapping.occupancy.dice_matrix`), the N ground-truth labels, the M predicted
labels and the M prediction scores.

Matching (7.1.1, Algorithm 4): every ground truth ``i`` takes its best prediction
``j* = argmax_j D[i, j]`` and is matched to it when ``D[i, j*] > tau``. Labels play no part in
the matching. One prediction may so be matched by several ground truths (a map object that
swallowed two real ones). ``one_to_one=True`` instead solves the assignment problem on the
Dice values above ``tau`` (Hungarian method, scipy's ``linear_sum_assignment``, maximising the
summed Dice), so a prediction matches at most one ground truth.

Per class ``c`` (7.2.1):

- TP: predictions labelled ``c`` matched to at least one ground truth labelled ``c``;
- FP: the other predictions labelled ``c`` (unmatched, or matched only to other classes);
- FN: ground truths labelled ``c`` that are unmatched or matched to a prediction of another label.

Precision = TP / (TP + FP). Recall = TP / N_gt (the recall at the end of the AP curve of
Algorithm 5, so a prediction covering two ground truths counts once); it equals TP / (TP + FN)
whenever no prediction is matched twice, always so with ``one_to_one``. F1 = 2PR / (P + R).
Empty ratios are 0.

AP (Algorithm 5): the class's predictions sorted by descending score, cumulative TP and FP,
precision and recall at each confidence threshold (each distinct score: tied predictions enter
together, so their order does not matter), precision made non-increasing from the highest
recall down, ``AP = sum_i (R[i] - R[i-1]) * P[i]`` with ``R[-1] = 0``; a class without ground
truth has AP 0. With all scores equal, AP = precision x recall.
mAP (Algorithm 6) is the mean AP over the classes evaluated (by default every label that occurs
in the ground truth or the predictions, so a class that exists only in the map counts with
AP 0, as Algorithm 5's first line says). Macro precision, recall and F1 are means over the same
classes. mLP (7.2.5) is the mean Dice of the matched pairs (0 when nothing matched).

Duplicates: ground truths with more than one prediction above ``tau`` (the map holds the object
twice). Merged: predictions matched by more than one ground truth.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import scipy.optimize

#: The Dice thresholds of chapter 7: 0.1, 0.2, ..., 0.9.
THRESHOLDS: Tuple[float, ...] = tuple(round(0.1 * k, 1) for k in range(1, 10))


@dataclasses.dataclass
class Matching:
    """The result of matching ground truths to predictions at one threshold.

    Attributes:
        pairs: (gt index, prediction index) per match, sorted by gt index.
        dice: Dice of each pair (same order as ``pairs``).
        unmatched_gt: gt indices without a match (U_G).
        unmatched_pred: prediction indices in no pair (U_P).
    """

    pairs: List[Tuple[int, int]]
    dice: List[float]
    unmatched_gt: List[int]
    unmatched_pred: List[int]


def _check_matrix(D: np.ndarray) -> np.ndarray:
    D = np.asarray(D, dtype=np.float64)
    if D.ndim != 2:
        raise ValueError('the Dice matrix must be 2-D (ground truths x predictions), got shape %s'
                         % (D.shape,))
    return D


def _matching(D: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> Matching:
    n, m = D.shape
    order = np.argsort(rows, kind='stable')
    rows, cols = rows[order], cols[order]
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols)]
    return Matching(pairs=pairs, dice=[float(D[i, j]) for i, j in pairs],
                    unmatched_gt=sorted(set(range(n)) - set(int(i) for i in rows)),
                    unmatched_pred=sorted(set(range(m)) - set(int(j) for j in cols)))


def match_best(D: np.ndarray, tau: float) -> Matching:
    """Algorithm 4: each ground truth takes its best prediction if its Dice exceeds ``tau``.

    Args:
        D: (N, M) Dice matrix, ground truths x predictions.
        tau: threshold; a pair needs ``D > tau`` (strictly).

    Ties in the best Dice go to the lowest prediction index.
    """
    D = _check_matrix(D)
    n, m = D.shape
    if n == 0 or m == 0:
        return _matching(D, np.zeros(0, np.int64), np.zeros(0, np.int64))
    best = np.argmax(D, axis=1)
    ok = D[np.arange(n), best] > tau
    return _matching(D, np.nonzero(ok)[0], best[ok])


def match_one_to_one(D: np.ndarray, tau: float) -> Matching:
    """One-to-one matching: the assignment with the largest summed Dice among pairs above ``tau``.

    Args:
        D: (N, M) Dice matrix, ground truths x predictions.
        tau: threshold; pairs with ``D <= tau`` are never made.
    """
    D = _check_matrix(D)
    n, m = D.shape
    if n == 0 or m == 0:
        return _matching(D, np.zeros(0, np.int64), np.zeros(0, np.int64))
    W = np.where(D > tau, D, 0.0)
    rows, cols = scipy.optimize.linear_sum_assignment(W, maximize=True)
    ok = D[rows, cols] > tau
    return _matching(D, rows[ok].astype(np.int64), cols[ok].astype(np.int64))


def count_duplicates(D: np.ndarray, tau: float) -> int:
    """Ground truths covered by more than one prediction with Dice above ``tau``."""
    D = _check_matrix(D)
    if D.size == 0:
        return 0
    return int(np.count_nonzero(np.count_nonzero(D > tau, axis=1) > 1))


def precision_recall_curve(scores: Sequence[float], is_tp: Sequence[bool],
                           n_gt: int) -> Tuple[np.ndarray, np.ndarray]:
    """Algorithm 5's curve: precision (made non-increasing) and recall at each confidence
    threshold.

    The thresholds are the distinct scores: predictions with equal scores enter the curve
    together (one point after the last of them), so the result does not depend on the order
    of tied predictions.

    Args:
        scores: (K,) confidence of the class's predictions.
        is_tp: (K,) True for a true positive, False for a false positive.
        n_gt: number of ground truths of the class (> 0).

    Returns:
        (precision, recall), each (T,) float64, T = number of distinct scores, by descending
        score.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    t = np.asarray(is_tp, dtype=bool).reshape(-1)
    if s.shape != t.shape:
        raise ValueError('scores and is_tp differ in length (%d vs %d)' % (s.size, t.size))
    order = np.argsort(-s, kind='stable')
    s, t = s[order], t[order]
    cum_tp = np.cumsum(t).astype(np.float64)
    cum_fp = np.cumsum(~t).astype(np.float64)
    last_of_score = np.append(s[1:] != s[:-1], True)
    cum_tp, cum_fp = cum_tp[last_of_score], cum_fp[last_of_score]
    precision = cum_tp / np.maximum(cum_tp + cum_fp, 1.0)
    recall = cum_tp / float(max(n_gt, 1))
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    return precision, recall


def average_precision(scores: Sequence[float], is_tp: Sequence[bool], n_gt: int) -> float:
    """Algorithm 5: AP of one class (0 when the class has no ground truth or no prediction)."""
    if n_gt <= 0 or len(scores) == 0:
        return 0.0
    precision, recall = precision_recall_curve(scores, is_tp, n_gt)
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float(np.sum(steps * precision))


def _ratio(a: float, b: float) -> float:
    return float(a) / float(b) if b > 0 else 0.0


@dataclasses.dataclass
class ClassResult:
    """Counts and scores of one class at one threshold (see the module docstring)."""

    label: str
    n_gt: int
    n_pred: int
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f1: float
    ap: float


@dataclasses.dataclass
class ThresholdResult:
    """All metrics at one Dice threshold.

    Attributes:
        tau: the threshold.
        mAP, precision, recall, f1: means over ``classes`` (Algorithm 6, macro averages).
        mLP: mean Dice of the matched pairs (0 if none).
        n_matches, n_duplicates, n_merged: pair count, ground truths with more than one
            prediction above tau, predictions matched by more than one ground truth.
        classes: per-class results, in the order of the evaluated classes.
        matching: the matching itself.
        pred_is_tp: (M,) bool, which predictions are true positives.
    """

    tau: float
    mAP: float
    precision: float
    recall: float
    f1: float
    mLP: float
    n_matches: int
    n_duplicates: int
    n_merged: int
    classes: Dict[str, ClassResult]
    matching: Matching
    pred_is_tp: np.ndarray


def evaluate_threshold(D: np.ndarray, gt_labels: Sequence[str], pred_labels: Sequence[str],
                       pred_scores: Sequence[float], tau: float, one_to_one: bool = False,
                       classes: Optional[Sequence[str]] = None) -> ThresholdResult:
    """Match at ``tau`` and compute per-class TP/FP/FN, AP, macro P/R/F1, mAP and mLP.

    Args:
        D: (N, M) Dice matrix, ground truths x predictions.
        gt_labels: N ground-truth labels.
        pred_labels: M predicted labels.
        pred_scores: M confidences (sort order for AP).
        tau: Dice threshold.
        one_to_one: Hungarian matching instead of Algorithm 4.
        classes: classes to evaluate; default: sorted union of ground-truth and predicted labels.
    """
    D = _check_matrix(D)
    gt_labels = [str(g) for g in gt_labels]
    pred_labels = [str(p) for p in pred_labels]
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    n, m = D.shape
    if len(gt_labels) != n or len(pred_labels) != m or scores.size != m:
        raise ValueError('Dice matrix is %dx%d but got %d ground-truth labels, %d predicted labels '
                         'and %d scores' % (n, m, len(gt_labels), len(pred_labels), scores.size))
    if classes is None:
        classes = sorted(set(gt_labels) | set(pred_labels))
    matching = match_one_to_one(D, tau) if one_to_one else match_best(D, tau)

    pred_is_tp = np.zeros(m, dtype=bool)
    gt_found = np.zeros(n, dtype=bool)
    times_matched = np.zeros(m, dtype=np.int64)
    for i, j in matching.pairs:
        times_matched[j] += 1
        if gt_labels[i] == pred_labels[j]:
            pred_is_tp[j] = True
            gt_found[i] = True

    gt_arr = np.array(gt_labels, dtype=object)
    pred_arr = np.array(pred_labels, dtype=object)
    results = {}
    for c in classes:
        in_c = pred_arr == c if m else np.zeros(0, dtype=bool)
        gt_c = gt_arr == c if n else np.zeros(0, dtype=bool)
        n_gt = int(np.count_nonzero(gt_c))
        tp = int(np.count_nonzero(pred_is_tp & in_c))
        n_pred = int(np.count_nonzero(in_c))
        fn = int(np.count_nonzero(gt_c & ~gt_found))
        p = _ratio(tp, n_pred)
        r = _ratio(tp, n_gt)
        results[c] = ClassResult(label=c, n_gt=n_gt, n_pred=n_pred, tp=tp, fp=n_pred - tp, fn=fn,
                                 precision=p, recall=r, f1=_ratio(2.0 * p * r, p + r),
                                 ap=average_precision(scores[in_c], pred_is_tp[in_c], n_gt))

    def mean(values: List[float]) -> float:
        return float(np.mean(values)) if values else 0.0

    per = list(results.values())
    return ThresholdResult(
        tau=float(tau), mAP=mean([r.ap for r in per]), precision=mean([r.precision for r in per]),
        recall=mean([r.recall for r in per]), f1=mean([r.f1 for r in per]),
        mLP=mean(matching.dice), n_matches=len(matching.pairs),
        n_duplicates=count_duplicates(D, tau), n_merged=int(np.count_nonzero(times_matched > 1)),
        classes=results, matching=matching, pred_is_tp=pred_is_tp)


def evaluate_thresholds(D: np.ndarray, gt_labels: Sequence[str], pred_labels: Sequence[str],
                        pred_scores: Sequence[float], thresholds: Sequence[float] = THRESHOLDS,
                        one_to_one: bool = False,
                        classes: Optional[Sequence[str]] = None) -> List[ThresholdResult]:
    """:func:`evaluate_threshold` at every threshold (default 0.1 ... 0.9)."""
    if classes is None:
        classes = sorted(set(str(g) for g in gt_labels) | set(str(p) for p in pred_labels))
    return [evaluate_threshold(D, gt_labels, pred_labels, pred_scores, t, one_to_one, classes)
            for t in thresholds]
