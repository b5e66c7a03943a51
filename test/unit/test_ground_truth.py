"""Ground-truth detector backend: exact masks and classes at zero noise, and each imperfection."""

import numpy as np
import pytest

from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.ground_truth import (LOOK_ALIKES, GroundTruthBackend,
                                                     GroundTruthConfig, instances_from_mask)
from semantic_mapping.sim.coco import COCO_NAMES
from semantic_mapping.sim.simulator import SimConfig, Simulator

SMALL = dict(width=160, height=120, fx=154.0, fy=154.0, cx=79.5, cy=59.5, noise='none')


@pytest.fixture(scope='module')
def frame():
    sim = Simulator(SimConfig(**SMALL))
    return sim, sim.frame(600)


def test_zero_noise_returns_exactly_the_simulator_masks_and_classes(frame):
    sim, f = frame
    h, w = f.instance.shape
    insts = GroundTruthBackend(GroundTruthConfig()).infer(f.rgb, f.instance)
    by_value = {o.instance_value: o for o in sim.scene.objects}
    visible = sorted(set(np.unique(f.instance).tolist()) - {0})
    assert len(insts) == len(visible) >= 3
    for inst, value in zip(insts, visible):
        obj = by_value[value]
        assert inst.class_id == obj.class_id and inst.label == obj.label
        assert inst.score == 1.0 and inst.track_id == -1
        np.testing.assert_array_equal(inst.full_mask(h, w), f.instance == value)
        x, y, bw, bh = inst.box
        assert inst.mask.shape == (bh, bw)
        ys, xs = np.nonzero(f.instance == value)
        assert (x, y, x + bw - 1, y + bh - 1) == (xs.min(), ys.min(), xs.max(), ys.max())


def test_instances_from_mask_small_example():
    m = np.zeros((5, 6), np.int32)
    m[1:3, 2:5] = (56 + 1) * 1000 + 4   # chair, index 4
    m[4, 0] = (41 + 1) * 1000 + 9       # cup, index 9
    insts = instances_from_mask(m)
    assert [(i.label, i.box) for i in insts] == [('cup', (0, 4, 1, 1)), ('chair', (2, 1, 3, 2))]
    assert instances_from_mask(m, min_pixels=2)[0].label == 'chair'


def test_make_backend_selects_ground_truth():
    from semantic_mapping.detection.backend import make_backend
    b = make_backend(DetectionConfig(backend='ground_truth'))
    assert b.needs_instance_mask and isinstance(b, GroundTruthBackend)
    assert b.names == COCO_NAMES


def test_imperfections(frame):
    _, f = frame
    exact = GroundTruthBackend().infer(f.rgb, f.instance)
    assert GroundTruthBackend(GroundTruthConfig(miss_prob=1.0)).infer(f.rgb, f.instance) == []
    grown = GroundTruthBackend(GroundTruthConfig(mask_dilation_px=2)).infer(f.rgb, f.instance)
    assert all(g.mask.sum() > e.mask.sum() for g, e in zip(grown, exact))
    confused = GroundTruthBackend(GroundTruthConfig(confusion_prob=1.0)).infer(f.rgb, f.instance)
    for c, e in zip(confused, exact):
        if LOOK_ALIKES.get(e.label):
            assert c.label in LOOK_ALIKES[e.label]
    scored = GroundTruthBackend(GroundTruthConfig(score_mean=0.7, score_std=0.1)).infer(f.rgb, f.instance)
    s = np.array([i.score for i in scored])
    assert (s >= 0.3).all() and (s <= 1.0).all() and s.std() > 0
    fp_cfg = GroundTruthConfig(false_positive_rate=2.0, false_positive_frames=3, seed=1)
    b = GroundTruthBackend(fp_cfg)
    counts = [len(b.infer(f.rgb, f.instance)) - len(exact) for _ in range(10)]
    assert max(counts) > 0
    # same seed, same sequence
    b2 = GroundTruthBackend(fp_cfg)
    assert counts == [len(b2.infer(f.rgb, f.instance)) - len(exact) for _ in range(10)]
    jit = GroundTruthBackend(GroundTruthConfig(boundary_jitter=0.5)).infer(f.rgb, f.instance)
    assert any(j.mask.shape != e.mask.shape or (j.mask != e.mask).any() for j, e in zip(jit, exact))


def test_bad_input(frame):
    _, f = frame
    b = GroundTruthBackend()
    with pytest.raises(ValueError, match='instance mask'):
        b.infer(f.rgb, None)
    with pytest.raises(ValueError, match='colour image'):
        b.infer(f.rgb[:50], f.instance)
    with pytest.raises(ValueError):
        GroundTruthConfig(miss_prob=1.5)
