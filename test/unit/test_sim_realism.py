"""The realism yardstick (semantic_mapping.sim.realism) on crafted frames, and the two command
lines around the realistic preset on a small simulator bag: tools/mask_realism and
tools/offline_mapper --preset."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from semantic_mapping.eval.labelcloud import LabelBox
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.sim.realism import (ReachStats, RealismStats, RecallStats,
                                          box_instance_image, far_behind_counts, fit_size_score)
from semantic_mapping.types import Instance

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))


def _inst(label, box, mask=None, score=0.5, track_id=-1):
    x, y, w, h = box
    return Instance(class_id=0, label=label, score=score, box=box,
                    mask=np.ones((h, w), bool) if mask is None else mask, track_id=track_id)


def test_far_behind_share_counts_the_background_seen_through_a_mask():
    z = np.full((40, 40), 3.0, np.float32)          # wall at 3 m
    z[10:30, 10:30] = 2.0                             # a chair back at 2 m
    z[18:22, 18:22] = 3.0                             # seen through: 16 px of wall
    z[10, 10] = 0.0                                   # one pixel without depth
    chair = _inst('chair', (10, 10, 20, 20))
    assert far_behind_counts(z, chair) == (399, 16)
    assert far_behind_counts(z, chair, far_m=1.5) == (399, 0)
    st = RealismStats()
    st.add_frame((z * 1000).astype(np.uint16), [chair, _inst('cup', (0, 0, 5, 5), score=0.3)])
    s = st.summary()
    assert list(s) == ['chair', 'cup'] and s['chair']['n'] == 1
    assert s['chair']['far_share'] == pytest.approx(16 / 399)
    assert s['cup']['far_share'] == 0.0 and s['cup']['score_p50'] == pytest.approx(0.3)
    assert s['chair']['size_p50'] == pytest.approx(20.0)


def test_box_instance_image_labels_the_pixels_inside_each_box_but_not_its_support():
    intr = CameraIntrinsics(fx=400.0, fy=400.0, cx=40.0, cy=80.0, width=80, height=160)
    # camera looking along world +x: optical z = world x, optical x = -world y, y = -world z
    T = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)
    depth = np.full((160, 80), 2.0, np.float32)
    table = LabelBox(label='dining table', centroid=np.array([2.0, 0.0, -0.2]),
                     dimensions=np.array([0.4, 0.2, 0.2]), R=np.eye(3))
    cup = LabelBox(label='cup', centroid=np.array([2.0, 0.0, -0.05]),
                   dimensions=np.array([0.2, 0.1, 0.06]), R=np.eye(3))
    out = box_instance_image(depth, intr, T, [table, cup])
    # a pixel row v sees world z = -(v - 80) * 2 / 400, a column u world y = -(u - 40) * 2 / 400
    zw = -(np.arange(160) - 80) * 0.005
    col = out[:, 40]
    assert set(col[(zw > -0.08 + 0.015) & (zw < -0.02)].tolist()) == {2}        # the cup
    assert set(col[(zw > -0.3 + 0.015) & (zw < -0.1)].tolist()) == {1}          # the table
    support = (zw > -0.3) & (zw < -0.3 + 0.014)
    assert support.sum() >= 2 and (col[support] == 0).all()                     # its support
    assert (out[:, :19] == 0).all() and (out[:, 20] == 1).any()  # the boxes' y extent


def test_recall_counts_found_missed_and_other_class():
    truth = np.zeros((50, 50), np.int32)
    truth[0:20, 0:20] = 57001      # chair, 400 px
    truth[30:50, 30:50] = 61002    # table, 400 px
    truth[0:5, 40:45] = 42003      # cup, 25 px: too small to count
    labels = {57001: 'chair', 61002: 'dining table', 42003: 'cup'}
    r = RecallStats()
    r.add_frame(truth, labels, [_inst('chair', (0, 0, 20, 12), score=0.7),     # 60 % covered
                                _inst('bench', (30, 30, 20, 20))])
    r.add_frame(truth, labels, [_inst('chair', (0, 0, 20, 8))])                # 40 %: a miss
    s = r.summary()
    assert s['chair']['n'] == 2 and s['chair']['found'] == 0.5
    assert s['dining table']['found'] == 0.0 and s['dining table']['other'] == 0.5
    assert 'cup' not in s and s['all']['n'] == 4
    assert s['chair']['by_size']['0-40'] == [2, 0.5]
    sizes, scores = r.censored(['chair'])
    np.testing.assert_allclose(sizes, [20.0, 20.0])
    assert scores[0] == pytest.approx(0.7) and np.isnan(scores[1])


def test_reach_counts_only_published_detections_with_depth():
    truth = np.zeros((50, 50), np.int32)
    truth[0:20, 0:20] = 57001      # chair, 400 px
    truth[30:50, 30:50] = 57002    # chair, 400 px: its depth is beyond the range
    truth[0:20, 30:50] = 61003     # table, 400 px: detected, never published
    labels = {57001: 'chair', 57002: 'chair', 61003: 'dining table'}
    depth = np.full((50, 50), 2000, np.uint16)
    depth[30:50, 30:50] = 9000
    r = ReachStats(min_depth=0.1, max_depth=6.0)
    for _ in range(3):
        r.add_frame(truth, labels, depth, [
            _inst('chair', (0, 0, 20, 20), track_id=1),
            _inst('chair', (30, 30, 20, 20), track_id=2),
            _inst('dining table', (30, 0, 20, 20)),                 # track_id -1: held back
            _inst('cup', (0, 0, 20, 20), track_id=3)])              # another class: no
    assert r.published == {57001: 3, 57002: 3} and r.mapped == {57001: 3}
    s = r.summary(confirm=3)
    assert s['classes']['chair'] == {'objects': 2, 'visible': 2, 'published': 2,
                                     'reachable': 1, 'ceiling': 0.5}
    assert s['classes']['dining table']['published'] == 0
    assert s['ceiling_mAP'] == pytest.approx(0.25)
    assert r.summary(confirm=4)['classes']['chair']['reachable'] == 0
    # the annotation's objects count even when never seen
    s = r.summary(confirm=3, annotated={'chair': 2, 'dining table': 1, 'tv': 1})
    assert s['classes']['tv'] == {'objects': 1, 'visible': 0, 'published': 0, 'reachable': 0,
                                  'ceiling': 0.0}
    assert s['ceiling_mAP'] == pytest.approx(0.5 / 3)
    # a detection covering less than half of the object does not publish it
    r = ReachStats(min_depth=0.1, max_depth=6.0)
    r.add_frame(truth, labels, depth, [_inst('chair', (0, 0, 20, 8), track_id=1)])
    assert not r.published


def test_score_fit_recovers_the_model_from_detections_and_misses():
    rng = np.random.default_rng(0)
    L = rng.uniform(10, 300, 4000)
    s = 0.8 * L / (L + 40.0) + rng.normal(0, 0.15, L.size)
    obs = np.where(s >= 0.25, s, np.nan)
    fit = fit_size_score(L, obs, 0.25)
    assert fit['s_max'] == pytest.approx(0.8, abs=0.04)
    assert fit['l_half_px'] == pytest.approx(40.0, abs=10.0)
    assert fit['sigma'] == pytest.approx(0.15, abs=0.02)
    assert fit['missed'] == int(np.isnan(obs).sum()) > 100
    with pytest.raises(ValueError):
        fit_size_score(L[:2], obs[:2], 0.25)


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    from semantic_mapping.camera.config import CameraConfig
    from semantic_mapping.camera.frames import SimSource
    from semantic_mapping.ros.bag_writer import record_frames
    from semantic_mapping.sim.simulator import SimConfig
    path = str(tmp_path_factory.mktemp('realism') / 'lab.bag')
    src = SimSource(CameraConfig(sim=SimConfig(width=320, height=240, fx=307.5, fy=307.5,
                                               cx=159.5, cy=119.5, rate=10.0)), seconds=1.0)
    record_frames(src, path, len(src))
    return path


def test_mask_realism_cli_measures_both_presets(small_bag, tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'mask_realism'), '--sim',
                          small_bag, '--no-progress', '--out', str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=300)
    text = out.stdout.decode()
    assert out.returncode == 0, text
    res = json.load(open(str(tmp_path / 'mask_realism.json')))
    assert set(res) == {'sim exact', 'sim realistic'}
    ex, re_ = res['sim exact'], res['sim realistic']
    assert ex['frames'] == re_['frames'] == 10
    assert all(c['score_p50'] == 1.0 for c in ex['classes'].values())
    assert all(c['score_p50'] < 1.0 for c in re_['classes'].values())
    assert ex['recall']['all']['found'] == 1.0 and re_['recall']['all']['found'] < 1.0
    assert ex['reach']['ceiling_mAP'] >= re_['reach']['ceiling_mAP']
    assert 0.0 < ex['reach']['ceiling_mAP'] <= 1.0 and ex['reach']['confirm'] == 3
    assert 'behind the mask' in open(str(tmp_path / 'mask_realism.md')).read()
    bad = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'mask_realism')],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=60)
    assert bad.returncode == 2


def test_offline_mapper_preset_flag(small_bag, tmp_path):
    tool = os.path.join(ROOT, 'tools', 'offline_mapper')
    runs = {}
    for preset in ('exact', 'realistic'):
        out = subprocess.run([sys.executable, tool, '--bag', small_bag, '--out',
                              str(tmp_path / preset), '--detector', 'ground_truth', '--preset',
                              preset, '--no-progress'], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, timeout=300)
        runs[preset] = out.stdout.decode()
        assert out.returncode == 0, runs[preset]
        assert 'preset %s' % preset in runs[preset]
    assert 'masks at 1/8 resolution' in runs['realistic']
    assert 'masks at 1/8' not in runs['exact']
