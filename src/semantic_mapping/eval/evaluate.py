"""Evaluate a saved object map against labelCloud annotations of the scene (thesis chapter 7).

Ground truth (7.1): for every annotated oriented box, the points of the scene's reference cloud
inside it. Predictions: the objects of a saved map directory (the world node's format, read by
:func:`semantic_mapping.world.persistence.load_map`). Their Dice matrix on occupancy grids
(:func:`semantic_mapping.occupancy.dice_matrix`) feeds :mod:`semantic_mapping.eval.metrics` at
each threshold. The report (JSON, markdown, the terminal table, the plots) is
:mod:`semantic_mapping.eval.report`; this module imports neither it nor the plots.

ROS-free.
"""

from __future__ import annotations

import dataclasses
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
        """The class name (``box.label``)."""
        return self.box.label


@dataclasses.dataclass
class EvalResult:
    """Everything the evaluation computed (its JSON form:
    :func:`semantic_mapping.eval.report.report_dict`)."""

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
