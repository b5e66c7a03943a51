"""Evaluate a saved object map against labelCloud annotations of the scene (thesis chapter 7).

Ground truth (7.1): for every annotated oriented box, the points of the scene's reference cloud
inside it. Predictions: the objects of a saved map directory (the world node's format, read by
:func:`semantic_mapping.world.persistence.load_map`). Their Dice matrix on occupancy grids
(:func:`semantic_mapping.occupancy.dice_matrix`) feeds :mod:`semantic_mapping.eval.metrics` at
each threshold. :func:`write_report` writes ``report.json``, ``report.md`` and the PNG plots.

ROS-free; matplotlib (Agg backend) is imported only when plots are written.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.eval import metrics
from semantic_mapping.eval.labelcloud import LabelBox, points_in_box, read_labels
from semantic_mapping.types import OrientedBox


@dataclasses.dataclass
class EvalConfig:
    """Evaluation settings.

    Attributes:
        cell: occupancy-grid cell size for the Dice, metres (the world node's ``dice_cell``).
        thresholds: Dice thresholds tau (chapter 7: 0.1 ... 0.9).
        one_to_one: Hungarian matching (a prediction matches one ground truth at most) instead
            of Algorithm 4.
        focus_tau: the threshold the per-class plot, the top-down picture and the markdown
            detail table show (thesis 7.3.4: 0.4); must be one of ``thresholds``.
        confirmed_only: evaluate only the map's confirmed objects.
        gt_classes_only: evaluate only classes that occur in the annotations (otherwise a class
            that exists only in the map counts with AP 0, Algorithm 5).
        box_margin: metres added to each half size of the annotated boxes when cutting the
            ground truth out of the reference cloud.
        min_gt_points: annotations enclosing fewer reference points are left out (listed as
            skipped): an object the reference cloud never saw cannot be matched by any map.
    """

    cell: float = 0.05
    thresholds: List[float] = dataclasses.field(default_factory=lambda: list(metrics.THRESHOLDS))
    one_to_one: bool = False
    focus_tau: float = 0.4
    confirmed_only: bool = False
    gt_classes_only: bool = False
    box_margin: float = 0.0
    min_gt_points: int = 1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.cell) and self.cell > 0.0):
            raise ValueError('cell must be a positive number of metres, got %r' % (self.cell,))
        if not self.thresholds or not all(0.0 <= t < 1.0 for t in self.thresholds):
            raise ValueError('thresholds must be a non-empty list in [0, 1), got %r'
                             % (self.thresholds,))
        if not any(abs(t - self.focus_tau) < 1e-9 for t in self.thresholds):
            raise ValueError('focus_tau %r is not one of the thresholds %r'
                             % (self.focus_tau, self.thresholds))


@dataclasses.dataclass
class Prediction:
    """One map object as the evaluation sees it.

    Attributes:
        id: map ID.
        label: class name.
        score: confidence, 0..1 (sort key for AP).
        points: (N, 3) float, metres, world frame.
        box: its oriented box (or None; only drawn).
        confirmed: the map's confirmation flag.
    """

    id: int
    label: str
    score: float
    points: np.ndarray
    box: Optional[OrientedBox] = None
    confirmed: bool = True


@dataclasses.dataclass
class GroundTruth:
    """One annotated object: its box and the reference points inside it ((N, 3) float64)."""

    box: LabelBox
    points: np.ndarray

    @property
    def label(self) -> str:
        return self.box.label


@dataclasses.dataclass
class EvalResult:
    """Everything the evaluation computed (see :func:`report_dict` for the JSON form)."""

    config: EvalConfig
    ground_truth: List[GroundTruth]
    predictions: List[Prediction]
    dice: np.ndarray                                  # (N, M) float64
    per_threshold: List[metrics.ThresholdResult]
    classes: List[str]
    inputs: Dict[str, str] = dataclasses.field(default_factory=dict)
    reference: Optional[np.ndarray] = None            # (K, 3) scene cloud, for the picture
    skipped_gt: List[GroundTruth] = dataclasses.field(default_factory=list)

    def at(self, tau: float) -> metrics.ThresholdResult:
        """The result at threshold ``tau`` (one of the configured thresholds)."""
        for r in self.per_threshold:
            if abs(r.tau - tau) < 1e-9:
                return r
        raise KeyError('threshold %r was not evaluated (have %r)'
                       % (tau, [r.tau for r in self.per_threshold]))


# ----------------------------------------------------------------------------- inputs

def load_reference(path: str) -> np.ndarray:
    """The reference scene cloud as (N, 3) float64 metres (any format Open3D reads: PLY, PCD).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file holds no points.
    """
    import open3d as o3d
    if not os.path.isfile(path):
        raise FileNotFoundError('reference cloud not found: %s' % path)
    pcd = o3d.io.read_point_cloud(path)
    pts = np.asarray(pcd.points, dtype=np.float64)
    if pts.shape[0] == 0:
        raise ValueError('reference cloud %s has no points (is it a point cloud PLY/PCD?)' % path)
    return pts


def extract_ground_truth(reference: np.ndarray, boxes: Sequence[LabelBox],
                         margin: float = 0.0) -> List[GroundTruth]:
    """Cut each annotated box's points out of the reference cloud (thesis 7.1).

    Args:
        reference: (N, 3) float, metres, the scene cloud in the annotations' frame.
        boxes: the annotated boxes.
        margin: metres added to each half size.

    Returns:
        One :class:`GroundTruth` per box, in the same order (a box may hold no points).
    """
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    order = np.argsort(ref[:, 0], kind='stable')
    xs = ref[order, 0]
    out = []
    for b in boxes:
        v = b.vertices()
        lo = np.searchsorted(xs, v[:, 0].min() - margin - 1e-9, side='left')
        hi = np.searchsorted(xs, v[:, 0].max() + margin + 1e-9, side='right')
        cand = ref[order[lo:hi]]
        out.append(GroundTruth(b, cand[points_in_box(cand, b, margin=margin)]))
    return out


def predictions_from_objects(objects: Sequence[Any]) -> List[Prediction]:
    """:class:`Prediction` list from map objects (anything with ``id``, ``label``, ``score``,
    ``points`` and optionally ``box`` and ``confirmed``, e.g. ``world.model.MappedObject``)."""
    out = []
    for o in objects:
        out.append(Prediction(id=int(o.id), label=str(o.label), score=float(o.score),
                              points=np.asarray(o.points, dtype=np.float64).reshape(-1, 3),
                              box=getattr(o, 'box', None),
                              confirmed=bool(getattr(o, 'confirmed', True))))
    return out


def load_predictions(map_dir: str) -> List[Prediction]:
    """The objects of a saved map directory (``objects.json`` + ``object_<id>.ply``)."""
    from semantic_mapping.world.persistence import load_map
    return predictions_from_objects(load_map(map_dir))


# ----------------------------------------------------------------------------- evaluation

def evaluate(ground_truth: Sequence[GroundTruth], predictions: Sequence[Prediction],
             config: Optional[EvalConfig] = None,
             inputs: Optional[Dict[str, str]] = None) -> EvalResult:
    """Dice matrix, matching and all metrics at every threshold.

    Args:
        ground_truth: annotated objects with their reference points.
        predictions: the map's objects (filtered by ``config.confirmed_only``).
        config: settings (defaults: :class:`EvalConfig`).
        inputs: file names to record in the report.
    """
    cfg = config or EvalConfig()
    preds = [p for p in predictions if p.confirmed or not cfg.confirmed_only]
    gts = [g for g in ground_truth if g.points.shape[0] >= cfg.min_gt_points]
    skipped = [g for g in ground_truth if g.points.shape[0] < cfg.min_gt_points]
    D = occupancy.dice_matrix([g.points for g in gts], [p.points for p in preds], cfg.cell)
    gt_labels = [g.label for g in gts]
    pred_labels = [p.label for p in preds]
    classes = sorted(set(gt_labels)) if cfg.gt_classes_only else \
        sorted(set(gt_labels) | set(pred_labels))
    per = metrics.evaluate_thresholds(D, gt_labels, pred_labels, [p.score for p in preds],
                                      cfg.thresholds, cfg.one_to_one, classes)
    return EvalResult(cfg, gts, preds, D, per, classes, dict(inputs or {}), skipped_gt=skipped)


def evaluate_files(map_dir: str, annotations: str, reference: str,
                   config: Optional[EvalConfig] = None) -> EvalResult:
    """:func:`evaluate` on files: a saved map directory, a labelCloud JSON, a reference cloud."""
    cfg = config or EvalConfig()
    boxes = read_labels(annotations).boxes
    ref = load_reference(reference)
    gts = extract_ground_truth(ref, boxes, cfg.box_margin)
    res = evaluate(gts, load_predictions(map_dir), cfg,
                   {'map': map_dir, 'annotations': annotations, 'reference': reference})
    res.reference = ref
    return res


# ----------------------------------------------------------------------------- report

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
        from semantic_mapping.eval import plots as plotting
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
