"""The report of an evaluation (:class:`~semantic_mapping.eval.evaluate.EvalResult`):
``report.json`` (:func:`report_dict`), ``report.md`` (:func:`format_markdown`), the terminal
table (:func:`format_table`) and the PNG plots (:mod:`semantic_mapping.eval.plots`), all
written by :func:`write_report`.

Layers: ``report`` -> ``plots`` -> ``evaluate`` (-> ``metrics``, ``labelcloud``); nothing
below imports a module above it. ROS-free; matplotlib (Agg canvas) is imported only when plots
are written.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Sequence

import numpy as np

from semantic_mapping.eval.evaluate import EvalResult


def _r(x: float) -> float:
    return float(round(float(x), 6))


def report_dict(res: EvalResult) -> Dict[str, Any]:
    """The JSON report: lists aligned with ``thresholds``, per-class AP and counts, objects."""
    per = res.per_threshold
    focus = res.at(res.config.focus_tau)
    D = res.dice
    gt_rows = []
    for i, g in enumerate(res.ground_truth):
        j = int(np.argmax(D[i])) if D.shape[1] else -1
        gt_rows.append({'index': i, 'label': g.label, 'n_points': int(g.points.shape[0]),
                        'centroid': [_r(v) for v in g.box.centroid],
                        'best_prediction': res.predictions[j].id if j >= 0 else None,
                        'best_dice': _r(D[i, j]) if j >= 0 else 0.0})
    pred_rows = []
    matched_to: Dict[int, List[int]] = {}
    for i, j in focus.matching.pairs:
        matched_to.setdefault(j, []).append(i)
    for j, p in enumerate(res.predictions):
        i = int(np.argmax(D[:, j])) if D.shape[0] else -1
        pred_rows.append({'id': p.id, 'label': p.label, 'score': _r(p.score),
                          'n_points': int(p.points.shape[0]), 'confirmed': p.confirmed,
                          'best_gt': i if i >= 0 else None,
                          'best_dice': _r(D[i, j]) if i >= 0 else 0.0,
                          'matched_gt_at_focus_tau': matched_to.get(j, []),
                          'true_positive_at_focus_tau': bool(focus.pred_is_tp[j])})
    per_class = {}
    for c in res.classes:
        rows = [r.classes[c] for r in per]
        per_class[c] = {
            'n_gt': rows[0].n_gt, 'n_pred': rows[0].n_pred,
            'tp': [r.tp for r in rows], 'fp': [r.fp for r in rows], 'fn': [r.fn for r in rows],
            'precision': [_r(r.precision) for r in rows], 'recall': [_r(r.recall) for r in rows],
            'f1': [_r(r.f1) for r in rows], 'AP': [_r(r.ap) for r in rows]}
    return {
        'thresholds': [_r(r.tau) for r in per],
        'mAP': [_r(r.mAP) for r in per],
        'precision': [_r(r.precision) for r in per],
        'recall': [_r(r.recall) for r in per],
        'f1': [_r(r.f1) for r in per],
        'mLP': [_r(r.mLP) for r in per],
        'matches': [r.n_matches for r in per],
        'duplicates': [r.n_duplicates for r in per],
        'merged': [r.n_merged for r in per],
        'per_class_AP': {c: per_class[c]['AP'] for c in res.classes},
        'per_class': per_class,
        'classes': list(res.classes),
        'matching': 'one_to_one' if res.config.one_to_one else 'best (Algorithm 4)',
        'cell': res.config.cell,
        'focus_tau': res.config.focus_tau,
        'n_ground_truth': len(res.ground_truth),
        'skipped_ground_truth': [{'label': g.label, 'n_points': int(g.points.shape[0]),
                                  'centroid': [_r(v) for v in g.box.centroid]}
                                 for g in res.skipped_gt],
        'n_predictions': len(res.predictions),
        'inputs': res.inputs,
        'ground_truth': gt_rows,
        'predictions': pred_rows,
    }


def format_table(res: EvalResult) -> str:
    """The per-threshold summary table (plain text, for the terminal)."""
    head = '%5s %7s %9s %7s %7s %7s %7s %6s %6s' % ('tau', 'mAP', 'precision', 'recall', 'F1',
                                                    'mLP', 'matches', 'dupl', 'merged')
    lines = [head, '-' * len(head)]
    for r in res.per_threshold:
        lines.append('%5.2f %7.3f %9.3f %7.3f %7.3f %7.3f %7d %6d %6d' % (
            r.tau, r.mAP, r.precision, r.recall, r.f1, r.mLP, r.n_matches, r.n_duplicates,
            r.n_merged))
    skipped = (' (%d more skipped: < %d reference points)'
               % (len(res.skipped_gt), res.config.min_gt_points)) if res.skipped_gt else ''
    matching = 'one-to-one' if res.config.one_to_one else 'best (Algorithm 4)'
    lines.append('%d ground-truth objects%s, %d map objects, %d classes, matching: %s, '
                 'cell %.3f m' % (len(res.ground_truth), skipped, len(res.predictions),
                                  len(res.classes), matching, res.config.cell))
    return '\n'.join(lines)


def format_markdown(res: EvalResult, plots: Sequence[str] = ()) -> str:
    """report.md: the summary table, per-class results at ``focus_tau`` and the plots."""
    tau = res.config.focus_tau
    focus = res.at(tau)
    out = ['# Evaluation report', '']
    for k in ('map', 'annotations', 'reference'):
        if k in res.inputs:
            out.append('- %s: `%s`' % (k, res.inputs[k]))
    if res.skipped_gt:
        out.append('- %d annotations skipped (fewer than %d reference points inside): %s'
                   % (len(res.skipped_gt), res.config.min_gt_points,
                      ', '.join(g.label for g in res.skipped_gt)))
    out += ['- %d ground-truth objects, %d map objects; matching: %s; Dice cell %.3f m'
            % (len(res.ground_truth), len(res.predictions),
               'one-to-one (Hungarian)' if res.config.one_to_one else 'best prediction per '
               'ground truth (Algorithm 4)', res.config.cell), '',
            '| tau | mAP | precision | recall | F1 | mLP | matches | duplicates | merged |',
            '|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for r in res.per_threshold:
        out.append('| %.1f | %.3f | %.3f | %.3f | %.3f | %.3f | %d | %d | %d |' % (
            r.tau, r.mAP, r.precision, r.recall, r.f1, r.mLP, r.n_matches, r.n_duplicates,
            r.n_merged))
    out += ['', '## Per class at tau = %.1f' % tau, '',
            '| class | GT | map | TP | FP | FN | precision | recall | F1 | AP |',
            '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    for c in res.classes:
        k = focus.classes[c]
        out.append('| %s | %d | %d | %d | %d | %d | %.3f | %.3f | %.3f | %.3f |' % (
            c, k.n_gt, k.n_pred, k.tp, k.fp, k.fn, k.precision, k.recall, k.f1, k.ap))
    if plots:
        out += ['', '## Plots', '']
        out += ['![%s](%s)' % (os.path.splitext(p)[0], p) for p in plots]
    return '\n'.join(out) + '\n'


def write_report(res: EvalResult, out_dir: str, plots: bool = True) -> Dict[str, str]:
    """Write ``report.json``, ``report.md`` and (``plots``) the PNGs into ``out_dir``.

    Returns:
        name -> path of every file written.
    """
    os.makedirs(out_dir, exist_ok=True)
    written = {}
    pngs: List[str] = []
    if plots:
        from semantic_mapping.eval import plots as plotting     # matplotlib only when drawing
        for name, path in plotting.write_plots(res, out_dir).items():
            written[name] = path
            pngs.append(os.path.basename(path))
    path = os.path.join(out_dir, 'report.json')
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(report_dict(res), f, indent=2)
        f.write('\n')
    written['json'] = path
    path = os.path.join(out_dir, 'report.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(format_markdown(res, pngs))
    written['markdown'] = path
    return written
