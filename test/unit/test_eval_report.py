"""End to end evaluation: a saved map, labelCloud annotations and a reference cloud on disk,
run through tools/evaluate; the numbers are computed by hand in the comments."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from semantic_mapping.eval.evaluate import (EvalConfig, GroundTruth, Prediction, evaluate,
                                            evaluate_files, extract_ground_truth)
from semantic_mapping.eval.labelcloud import LabelBox, points_in_box, write_labels
from semantic_mapping.eval.report import format_table
from semantic_mapping.types import OrientedBox

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOOL = os.path.join(REPO, 'tools', 'evaluate')
CELL = 0.1


def cells(i0, i1, j0, j1, k0, k1):
    """Points at the centres of the grid cells [i0, i1) x [j0, j1) x [k0, k1) (cell 0.1 m)."""
    i, j, k = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), np.arange(k0, k1), indexing='ij')
    return (np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) + 0.5) * CELL


# Scene: chair A (160 cells), chair B (160 cells), table (200 cells), a floor below them.
CHAIR_A = cells(0, 10, 0, 4, 0, 4)
CHAIR_B = cells(20, 30, 0, 4, 0, 4)
TABLE = cells(40, 50, 0, 10, 0, 2)
FLOOR = cells(-5, 70, -5, 15, -1, 0)
BOXES = [LabelBox.from_euler('chair', (0.5, 0.2, 0.2), (1.0, 0.4, 0.4), (0, 0, 0)),
         LabelBox.from_euler('chair', (2.5, 0.2, 0.2), (0.4, 1.0, 0.4), (0, 0, 90)),
         LabelBox.from_euler('table', (4.5, 0.5, 0.1), (1.0, 1.0, 0.2), (0, 0, 90))]
# Map: A exact (Dice 1), B shifted by half its length (Dice 80*2/320 = 0.5), the table exact
# but called a couch (Dice 1), and a spurious chair far away.
PREDS = [('chair', 0.9, CHAIR_A), ('chair', 0.6, cells(25, 35, 0, 4, 0, 4)),
         ('couch', 0.8, TABLE), ('chair', 0.3, cells(60, 62, 0, 2, 0, 2))]


def reference():
    return np.concatenate([CHAIR_A, CHAIR_B, TABLE, FLOOR])


def predictions():
    out = []
    for n, (label, score, pts) in enumerate(PREDS):
        box = OrientedBox(pts.mean(axis=0), np.eye(3), np.ptp(pts, axis=0) + CELL)
        out.append(Prediction(id=n + 1, label=label, score=score, points=pts, box=box))
    return out


def test_ground_truth_is_the_reference_inside_each_box():
    gts = extract_ground_truth(reference(), BOXES)
    assert [g.points.shape[0] for g in gts] == [160, 160, 200]
    np.testing.assert_allclose(np.sort(gts[1].points, axis=0), np.sort(CHAIR_B, axis=0))


def test_ground_truth_prefilter_matches_brute_force():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (20000, 3))
    boxes = [LabelBox.from_euler('x', rng.uniform(-2, 2, 3), rng.uniform(0.2, 2.0, 3),
                                 rng.uniform(0, 360, 3)) for _ in range(8)]
    gts = extract_ground_truth(pts, boxes, margin=0.05)
    for g, b in zip(gts, boxes):
        assert g.points.shape[0] == int(points_in_box(pts, b, margin=0.05).sum()) > 0


def test_hand_computed_scene():
    gts = extract_ground_truth(reference(), BOXES)
    res = evaluate(gts, predictions(), EvalConfig(cell=CELL))
    np.testing.assert_allclose(res.dice, [[1.0, 0.0, 0.0, 0.0],
                                          [0.0, 0.5, 0.0, 0.0],
                                          [0.0, 0.0, 1.0, 0.0]])
    assert res.classes == ['chair', 'couch', 'table']
    r = res.at(0.4)
    # chair: by score TP(.9) TP(.6) FP(.3), 2 GT -> AP 1, P 2/3, R 1, F1 0.8
    # couch: 1 FP, no GT -> 0; table: no prediction -> 0, FN 1
    assert r.classes['chair'].ap == pytest.approx(1.0)
    assert r.classes['chair'].f1 == pytest.approx(0.8)
    assert r.classes['table'].fn == 1 and r.classes['couch'].fp == 1
    assert r.mAP == pytest.approx(1.0 / 3.0)
    assert r.precision == pytest.approx(2.0 / 9.0) and r.recall == pytest.approx(1.0 / 3.0)
    assert r.mLP == pytest.approx(2.5 / 3.0)
    # tau 0.5: chair B no longer matches (0.5 is not > 0.5): chair TP, FP, FP -> AP 1/2
    r = res.at(0.5)
    assert r.classes['chair'].ap == pytest.approx(0.5)
    assert r.mAP == pytest.approx(1.0 / 6.0) and r.mLP == pytest.approx(1.0)
    # annotated classes only: the couch no longer counts
    res = evaluate(gts, predictions(), EvalConfig(cell=CELL, gt_classes_only=True))
    assert res.at(0.4).mAP == pytest.approx(0.5)
    table = format_table(res)
    assert '0.40' in table and '0.500' in table


def test_confirmed_only_drops_unconfirmed_objects():
    gts = extract_ground_truth(reference(), BOXES)
    preds = predictions()
    preds[3].confirmed = False     # the spurious chair
    res = evaluate(gts, preds, EvalConfig(cell=CELL, confirmed_only=True))
    assert len(res.predictions) == 3
    assert res.at(0.4).classes['chair'].precision == pytest.approx(1.0)


def write_scene(tmp_path):
    import open3d as o3d
    from semantic_mapping.world.model import MappedObject
    from semantic_mapping.world.persistence import save_map
    objs = []
    for p in predictions():
        objs.append(MappedObject(id=p.id, points=p.points.astype(np.float32),
                                 centroid=p.points.mean(axis=0), box=p.box, votes={},
                                 label=p.label, score=p.score, confirmed=True))
    save_map(str(tmp_path / 'map'), objs)
    write_labels(str(tmp_path / 'gt.json'), BOXES, pointcloud_path='pointclouds/ref.ply')
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(reference()))
    o3d.io.write_point_cloud(str(tmp_path / 'ref.ply'), pcd)


def test_files_round_trip(tmp_path):
    write_scene(tmp_path)
    res = evaluate_files(str(tmp_path / 'map'), str(tmp_path / 'gt.json'),
                         str(tmp_path / 'ref.ply'), EvalConfig(cell=CELL))
    assert [p.id for p in res.predictions] == [1, 2, 3, 4]
    assert res.at(0.4).mAP == pytest.approx(1.0 / 3.0)
    assert res.reference.shape[0] == reference().shape[0]


def test_tool_writes_report_and_plots(tmp_path):
    write_scene(tmp_path)
    out = tmp_path / 'report'
    cmd = [sys.executable, TOOL, '--map', str(tmp_path / 'map'), '--annotations',
           str(tmp_path / 'gt.json'), '--reference', str(tmp_path / 'ref.ply'), '--out', str(out),
           '--cell', str(CELL)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'mAP' in done.stdout and '0.333' in done.stdout
    with open(str(out / 'report.json')) as f:
        rep = json.load(f)
    n = len(rep['thresholds'])
    assert rep['thresholds'] == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    for key in ('mAP', 'precision', 'recall', 'f1', 'mLP', 'duplicates'):
        assert len(rep[key]) == n
    assert rep['mAP'][3] == pytest.approx(1.0 / 3.0, abs=1e-6)
    assert rep['per_class_AP']['chair'][3] == pytest.approx(1.0)
    assert rep['per_class_AP']['chair'][4] == pytest.approx(0.5)
    assert rep['matching'].startswith('best')
    for name in ('map_vs_tau.png', 'prf_vs_tau.png', 'ap_per_class.png', 'topdown.png',
                 'map_3d.png'):
        with open(str(out / name), 'rb') as f:
            head = f.read(8)
        assert head == b'\x89PNG\r\n\x1a\n' and os.path.getsize(str(out / name)) > 5000
    md = (out / 'report.md').read_text()
    assert '| 0.4 | 0.333 |' in md and '![topdown](topdown.png)' in md
    assert '![map_3d](map_3d.png)' in md

    # --one-to-one is recorded; a missing reference is a clear error, exit status 2
    done = subprocess.run(cmd + ['--one-to-one', '--no-plots'], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    with open(str(out / 'report.json')) as f:
        assert json.load(f)['matching'] == 'one_to_one'
    bad = list(cmd)
    bad[bad.index('--reference') + 1] = str(tmp_path / 'missing.ply')
    done = subprocess.run(bad, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and 'missing.ply' in done.stderr


def test_annotations_without_reference_points_are_skipped():
    boxes = BOXES + [LabelBox.from_euler('tv', (9.0, 9.0, 1.0), (0.5, 0.5, 0.5), (0, 0, 0))]
    gts = extract_ground_truth(reference(), boxes)
    assert gts[3].points.shape[0] == 0
    res = evaluate(gts, predictions(), EvalConfig(cell=CELL))
    assert len(res.ground_truth) == 3 and [g.label for g in res.skipped_gt] == ['tv']
    assert res.at(0.4).mAP == pytest.approx(1.0 / 3.0)       # tv is no class: nothing saw it
    assert '1 more skipped' in format_table(res)
    # with min_gt_points=0 the unobserved tv counts as a missed object (AP 0)
    res = evaluate(gts, predictions(), EvalConfig(cell=CELL, min_gt_points=0))
    assert res.at(0.4).classes['tv'].fn == 1 and res.at(0.4).mAP == pytest.approx(0.25)


def test_hull_of_a_rotated_box_footprint():
    from semantic_mapping.eval.plots import hull_2d
    b = LabelBox.from_euler('x', (1.0, 2.0, 0.5), (2.0, 1.0, 1.0), (0, 0, 30))
    h = hull_2d(b.vertices()[:, :2])
    assert h.shape == (4, 2)
    # shoelace area of the counter-clockwise hull = length x width
    x, y = h[:, 0], h[:, 1]
    assert 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) == pytest.approx(2.0)
    assert hull_2d(np.zeros((3, 2))).shape == (1, 2)


def test_topdown_basis_is_orthonormal_and_normal_to_up():
    from semantic_mapping.eval.plots import topdown_basis
    assert np.array_equal(topdown_basis(), [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    for up in ((0.0, -2.0, 0.0), (1.0, 0.0, 0.0), (0.3, -0.9, 0.2)):
        b = topdown_basis(up)
        assert b.shape == (3, 2)
        assert np.allclose(b.T @ b, np.eye(2))
        assert np.allclose(np.asarray(up) @ b, 0.0)
        # right-handed: picture x, picture y and up
        assert np.linalg.det(np.column_stack([b, np.asarray(up) / np.linalg.norm(up)])) \
            == pytest.approx(1.0)


def test_map_topdown_of_a_saved_map_along_any_up(tmp_path):
    from semantic_mapping.eval.plots import plot_map_topdown
    from semantic_mapping.world.persistence import load_map
    write_scene(tmp_path)
    objs = load_map(str(tmp_path / 'map'))
    for name, up in (('z.png', None), ('y.png', (0.0, -1.0, 0.0))):
        path = plot_map_topdown(objs, str(tmp_path / 'pics' / name), 'map', up=up)
        with open(path, 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'
        assert os.path.getsize(path) > 5000
