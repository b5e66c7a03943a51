"""Evaluation metrics on hand-computed cases: Algorithm 4 matching, one-to-one matching, TP/FP/FN,
AP with the non-increasing precision (Algorithm 5), mAP (Algorithm 6), macro P/R/F1, mLP,
duplicates."""

import numpy as np
import pytest

from semantic_mapping.eval.metrics import (THRESHOLDS, average_precision, count_duplicates,
                                           evaluate_threshold, evaluate_thresholds, match_best,
                                           match_one_to_one, precision_recall_curve)


def test_thresholds_are_the_thesis_ones():
    assert THRESHOLDS == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def test_ap_uses_non_increasing_precision():
    # sorted: TP, FP, TP, TP with 3 ground truths
    # raw precision 1, 1/2, 2/3, 3/4; recall 1/3, 1/3, 2/3, 1
    # non-increasing precision 1, 3/4, 3/4, 3/4 -> AP = 1/3 + 1/3 * 3/4 + 1/3 * 3/4 = 5/6
    # (without the adjustment it would be (1 + 2/3 + 3/4) / 3 = 0.8056)
    scores = [0.9, 0.8, 0.7, 0.6]
    is_tp = [True, False, True, True]
    assert average_precision(scores, is_tp, 3) == pytest.approx(5.0 / 6.0)
    p, r = precision_recall_curve(scores, is_tp, 3)
    np.testing.assert_allclose(p, [1.0, 0.75, 0.75, 0.75])
    np.testing.assert_allclose(r, [1 / 3, 1 / 3, 2 / 3, 1.0])


def test_ap_sorts_by_score():
    # same predictions as above, given in a shuffled order
    assert average_precision([0.6, 0.8, 0.9, 0.7], [True, False, True, True], 3) == \
        pytest.approx(5.0 / 6.0)
    # the false positive ranked first instead: precision 0, 1/2, 2/3, 3/4 -> all 3/4 -> AP 0.75
    assert average_precision([0.6, 0.95, 0.9, 0.7], [True, False, True, True], 3) == \
        pytest.approx(0.75)


def test_tied_scores_enter_together():
    # four predictions, one score: one point (P 1/2, R 1) whatever their order -> AP 1/2
    # (one by one it would be 1 with the TPs first: P 1, 1, 2/3, 1/2 and R 1/2, 1, 1, 1)
    for is_tp in ([True, True, False, False], [False, False, True, True],
                  [True, False, True, False]):
        assert average_precision([1.0] * 4, is_tp, 2) == pytest.approx(0.5)
    # a tie below a distinct top score: TP(0.9), then {FP, TP} at 0.5 -> P 1, 2/3; R 1/3, 2/3
    p, r = precision_recall_curve([0.9, 0.5, 0.5], [True, False, True], 3)
    np.testing.assert_allclose(p, [1.0, 2.0 / 3.0])
    np.testing.assert_allclose(r, [1.0 / 3.0, 2.0 / 3.0])
    assert average_precision([0.5, 0.9, 0.5], [True, True, False], 3) == \
        pytest.approx(1.0 / 3.0 + 1.0 / 3.0 * 2.0 / 3.0)


def test_ap_edge_cases():
    assert average_precision([0.9], [True], 0) == 0.0            # Algorithm 5 line 1
    assert average_precision([], [], 2) == 0.0
    assert average_precision([0.9, 0.5], [True, True], 4) == pytest.approx(0.5)   # recall 1/2
    assert average_precision([0.9, 0.5], [False, False], 1) == 0.0


def test_algorithm4_matching_and_strict_threshold():
    D = np.array([[0.8, 0.1, 0.3],
                  [0.0, 0.0, 0.6],
                  [0.2, 0.5, 0.0]])
    m = match_best(D, 0.4)
    assert m.pairs == [(0, 0), (1, 2), (2, 1)]
    assert m.dice == [0.8, 0.6, 0.5]
    assert m.unmatched_gt == [] and m.unmatched_pred == []
    m = match_best(D, 0.5)   # 0.5 is not > 0.5
    assert m.pairs == [(0, 0), (1, 2)] and m.unmatched_gt == [2] and m.unmatched_pred == [1]
    m = match_best(D, 0.6)
    assert m.pairs == [(0, 0)] and m.unmatched_gt == [1, 2] and m.unmatched_pred == [1, 2]


def test_full_metrics_on_a_small_scene():
    D = np.array([[0.8, 0.1, 0.3],
                  [0.0, 0.0, 0.6],
                  [0.2, 0.5, 0.0]])
    gt = ['chair', 'chair', 'table']
    pred = ['chair', 'table', 'chair']
    scores = [0.9, 0.7, 0.8]
    r = evaluate_threshold(D, gt, pred, scores, 0.4)
    assert r.mAP == pytest.approx(1.0)
    assert r.precision == pytest.approx(1.0) and r.recall == pytest.approx(1.0)
    assert r.mLP == pytest.approx((0.8 + 0.6 + 0.5) / 3)
    # at 0.55 the table is lost: table AP 0 (its one prediction is a FP), chair AP 1
    r = evaluate_threshold(D, gt, pred, scores, 0.55)
    t = r.classes['table']
    assert (t.n_gt, t.n_pred, t.tp, t.fp, t.fn) == (1, 1, 0, 1, 1)
    assert r.classes['chair'].ap == pytest.approx(1.0)
    assert r.mAP == pytest.approx(0.5)
    assert r.precision == pytest.approx(0.5) and r.recall == pytest.approx(0.5)
    assert r.f1 == pytest.approx(0.5)
    assert r.mLP == pytest.approx(0.7)
    # at 0.6 one chair is lost too: chair TP 1 of 2 -> P 1/2 (FP the other), R 1/2
    # chair curve (by score): P0 TP (0.9), P2 FP (0.8) -> precision 1, 1/2; recall 1/2, 1/2 -> AP 1/2
    r = evaluate_threshold(D, gt, pred, scores, 0.6)
    c = r.classes['chair']
    assert (c.tp, c.fp, c.fn) == (1, 1, 1)
    assert c.ap == pytest.approx(0.5) and c.f1 == pytest.approx(0.5)
    assert r.mAP == pytest.approx(0.25)
    assert r.mLP == pytest.approx(0.8)


def test_misclassification_counts_fp_and_fn_but_still_localizes():
    D = np.array([[0.9]])
    r = evaluate_threshold(D, ['chair'], ['couch'], [0.8], 0.5)
    assert r.n_matches == 1 and r.mLP == pytest.approx(0.9)
    assert (r.classes['chair'].tp, r.classes['chair'].fn) == (0, 1)
    assert (r.classes['couch'].fp, r.classes['couch'].n_gt) == (1, 0)
    assert r.mAP == 0.0


def test_class_only_in_map_counts_unless_restricted():
    D = np.array([[0.9, 0.0]])
    r = evaluate_threshold(D, ['chair'], ['chair', 'tv'], [0.9, 0.3], 0.5)
    assert list(r.classes) == ['chair', 'tv']
    assert r.mAP == pytest.approx(0.5)
    r = evaluate_threshold(D, ['chair'], ['chair', 'tv'], [0.9, 0.3], 0.5, classes=['chair'])
    assert r.mAP == pytest.approx(1.0)


def test_one_prediction_covering_two_ground_truths():
    # Algorithm 4 lets both ground truths take prediction 0; prediction 1 stays unmatched.
    D = np.array([[0.7, 0.6],
                  [0.65, 0.0]])
    gt = ['chair', 'chair']
    pred = ['chair', 'chair']
    scores = [0.9, 0.8]
    r = evaluate_threshold(D, gt, pred, scores, 0.5)
    assert r.matching.pairs == [(0, 0), (1, 0)]
    assert r.n_merged == 1 and r.n_duplicates == 1
    c = r.classes['chair']
    assert (c.tp, c.fp, c.fn) == (1, 1, 0)
    assert c.precision == pytest.approx(0.5) and c.recall == pytest.approx(0.5)
    assert c.ap == pytest.approx(0.5)
    assert r.mLP == pytest.approx(0.675)
    # one-to-one: the assignment with the larger summed Dice is (0,1)+(1,0) = 1.25 > 0.7
    r = evaluate_threshold(D, gt, pred, scores, 0.5, one_to_one=True)
    assert r.matching.pairs == [(0, 1), (1, 0)]
    assert r.n_merged == 0 and r.n_duplicates == 1
    assert r.mAP == pytest.approx(1.0) and r.recall == pytest.approx(1.0)
    assert r.mLP == pytest.approx(0.625)


def test_one_to_one_never_makes_pairs_at_or_below_tau():
    D = np.array([[0.9, 0.3],
                  [0.8, 0.2]])
    m = match_one_to_one(D, 0.5)
    assert m.pairs == [(0, 0)] and m.unmatched_gt == [1] and m.unmatched_pred == [1]
    m = match_one_to_one(D, 0.25)
    # (1,1) = 0.2 is below tau and counts 0, so (0,0)+(1,1) = 0.9 < (0,1)+(1,0) = 1.1
    assert m.pairs == [(0, 1), (1, 0)]


def test_duplicates():
    D = np.array([[0.5, 0.45, 0.0],
                  [0.2, 0.0, 0.9]])
    assert count_duplicates(D, 0.4) == 1
    assert count_duplicates(D, 0.45) == 0
    assert count_duplicates(D, 0.1) == 2


def test_empty_inputs():
    r = evaluate_threshold(np.zeros((2, 0)), ['a', 'b'], [], [], 0.4)
    assert r.mAP == 0.0 and r.mLP == 0.0 and r.classes['a'].fn == 1
    r = evaluate_threshold(np.zeros((0, 1)), [], ['a'], [0.5], 0.4)
    assert r.mAP == 0.0 and r.classes['a'].fp == 1
    with pytest.raises(ValueError, match='2x1'):
        evaluate_threshold(np.zeros((2, 1)), ['a'], ['a'], [0.5], 0.4)


def test_sweep_is_monotone_in_matches():
    rng = np.random.default_rng(0)
    D = rng.uniform(0, 1, (6, 5))
    per = evaluate_thresholds(D, list('aabbcc'), list('abcab'), rng.uniform(0, 1, 5))
    assert [r.tau for r in per] == list(THRESHOLDS)
    n = [r.n_matches for r in per]
    assert n == sorted(n, reverse=True)
    assert all(0.0 <= r.mAP <= 1.0 and 0.0 <= r.mLP <= 1.0 for r in per)
    assert all(r.mLP > r.tau for r in per if r.n_matches)
