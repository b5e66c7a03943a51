"""Ground-truth detector backend: exact masks and classes at zero noise, each imperfection, and
the realistic preset's rules on crafted instance images."""

import dataclasses

import numpy as np
import pytest
from scipy import ndimage

from semantic_mapping.detection.config import REALISTIC_PRESET, DetectionConfig
from semantic_mapping.detection.ground_truth import (LOOK_ALIKES, MAX_INSTANCE_VALUE,
                                                     GroundTruthBackend, GroundTruthConfig,
                                                     coarse_mask, instance_runs,
                                                     instances_from_mask, instances_with_values,
                                                     misregistration_offset, shift_image)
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


def _find_objects_reference(m, min_pixels=1):
    """The earlier implementation: values cleaned to 0 outside the valid range, one
    ``ndimage.find_objects`` pass for the boxes, each mask the box crop == value."""
    m = np.asarray(m)
    if m.dtype != np.int32:
        m = np.clip(m, -1, MAX_INSTANCE_VALUE + 1).astype(np.int32)
    m = np.where((m < 0) | (m > MAX_INSTANCE_VALUE), 0, m)
    vmax = int(m.max())
    if vmax < 1000:
        return []
    boxes = ndimage.find_objects(m, max_label=vmax)
    out = []
    for v in sorted(set(np.unique(m).tolist()) - set(range(1000))):
        ys, xs = boxes[v - 1]
        mask = m[ys, xs] == v
        if np.count_nonzero(mask) >= min_pixels:
            out.append((v, (xs.start, ys.start, xs.stop - xs.start, ys.stop - ys.start), mask))
    return out


def _crafted_instance_images():
    """Instance images with touching instances, one-pixel ones, instances split in parts,
    values out of range (negative, below 1000, above the last class), instances on the image
    edges, one-row and one-column images, and non-int32 dtypes."""
    rng = np.random.default_rng(5)
    chair, cup = (56 + 1) * 1000, (41 + 1) * 1000
    m = np.zeros((30, 40), np.int32)
    m[2:10, 3:12] = chair + 1
    m[2:10, 12:20] = chair + 2                  # touches chair 1 on its right
    m[10:14, 3:20] = cup + 1                    # touches both from below
    m[0, 0] = cup + 7                           # one pixel in the corner
    m[29, 39] = cup + 8                         # one pixel in the other corner
    m[20:22, 0:5] = chair + 3
    m[25:27, 30:40] = chair + 3                 # the same instance in two parts
    m[15:18, 25:28] = -5                        # negative
    m[18:20, 25:28] = 999                       # below the first class
    m[5, 30:35] = MAX_INSTANCE_VALUE + 1        # above the last
    m[6, 30:35] = MAX_INSTANCE_VALUE            # the last valid value
    yield m
    yield m.astype(np.int64)
    yield np.where(m < 0, 0, m).astype(np.uint32)
    yield m[:1]
    yield m[:, :1]
    yield np.full((4, 4), cup + 3, np.int32)    # one instance filling the image
    yield np.zeros((6, 7), np.int32)
    big = m.astype(np.int64)
    big[0:3, 35:40] = 2 ** 40                   # far beyond int32
    yield big
    for _ in range(30):                         # random overlapping rectangles and noise
        r = np.zeros((int(rng.integers(1, 50)), int(rng.integers(1, 60))), np.int32)
        for _ in range(int(rng.integers(0, 12))):
            v = int(rng.integers(-2, 82)) * 1000 + int(rng.integers(0, 1000))
            y, x = int(rng.integers(0, r.shape[0])), int(rng.integers(0, r.shape[1]))
            r[y:y + int(rng.integers(1, 20)), x:x + int(rng.integers(1, 20))] = v
        noise = rng.random(r.shape) < 0.02
        r[noise] = rng.integers(1000, 3000, int(noise.sum()))
        yield r


@pytest.mark.parametrize('min_pixels', [1, 2, 5, 40])
def test_instances_from_runs_equal_the_find_objects_reference(min_pixels):
    for m in _crafted_instance_images():
        want = _find_objects_reference(m, min_pixels)
        got = instances_with_values(m, min_pixels)
        assert [(v, i.box) for v, i in got] == [(v, b) for v, b, _ in want]
        for (v, inst), (_, _, mask) in zip(got, want):
            assert inst.class_id == v // 1000 - 1 and inst.score == 1.0
            assert inst.mask.dtype == bool
            np.testing.assert_array_equal(inst.mask, mask)


def test_instance_runs_count_pixels_and_boxes():
    m = np.zeros((4, 5), np.int32)
    m[1, 1:4] = 2001
    m[3, 0] = 2001
    m[0, 4] = 5000
    m[2, 2] = -3
    values, pixels, r0, r1, c0, c1 = instance_runs(m)
    assert values.tolist() == [2001, 5000]
    assert pixels.tolist() == [4, 1]
    assert (r0.tolist(), r1.tolist(), c0.tolist(), c1.tolist()) == ([1, 0], [4, 1], [0, 4],
                                                                     [4, 5])
    assert [a.size for a in instance_runs(np.full((3, 3), 999, np.int32))] == [0] * 6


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


# ---------------------------------------------------------------- the realistic preset

CHAIR = (56 + 1) * 1000   # COCO 'chair' instance values start here
CUP = (41 + 1) * 1000


def _coarse(full, stride=8, close=0, holes=False):
    """coarse_mask on a full-image bool mask, back as a full-image mask."""
    ys, xs = np.nonzero(full)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    out = np.zeros_like(full)
    out[y0:y1, x0:x1] = coarse_mask(full[y0:y1, x0:x1], (x0, y0, x1 - x0, y1 - y0), full.shape,
                                    stride, close, holes)
    return out


def test_coarse_mask_drops_thin_structures_and_keeps_thick_ones():
    img = np.zeros((96, 128), bool)
    img[8:88, 20:23] = True            # a 3 px leg: under half of every 8 px cell
    thin = _coarse(img)
    assert not thin.any()
    img[:] = False
    img[8:88, 40:56] = True            # a 16 px post on the cell grid
    thick = _coarse(img)
    assert thick[12:84, 40:56].all()   # kept along its length
    assert thick.sum() <= img.sum()    # corners round off, nothing grows past the box
    assert not thick[8, 40] and not thick[87, 55]
    img[:] = False
    img[8:88, 43:59] = True            # off the grid: the edges move by less than a cell
    shifted = _coarse(img)
    assert shifted[12:84, 47:55].all()
    assert abs(int(shifted.sum()) - int(img.sum())) < 0.25 * img.sum()
    assert coarse_mask(img[8:88, 43:59], (43, 8, 16, 80), img.shape, 1) is not None
    np.testing.assert_array_equal(coarse_mask(img[8:88, 43:59], (43, 8, 16, 80), img.shape, 1),
                                  img[8:88, 43:59])


def test_coarse_mask_closes_the_gap_between_two_legs_and_fills_a_backrest():
    img = np.zeros((96, 128), bool)
    img[16:24, 16:56] = True           # seat
    img[24:80, 16:24] = True           # left leg
    img[24:80, 32:40] = True           # right leg, a one-cell (8 px) gap between
    img[24:80, 48:56] = True           # a third leg, another 8 px gap
    gap = np.zeros_like(img)
    gap[28:76, 24:32] = True
    assert not _coarse(img)[gap].any()            # at 1/8 resolution alone the gap stays open
    assert _coarse(img, close=1)[gap].all()       # closing one cell covers it
    # a backrest frame with a 4 x 4 cell hole: closing leaves it, filling covers it
    back = np.zeros((96, 128), bool)
    back[8:56, 64:112] = True
    back[16:48, 72:104] = False
    hole = np.zeros_like(back)
    hole[20:44, 76:100] = True
    assert not _coarse(back, close=1)[hole].any()
    assert _coarse(back, close=1, holes=True)[hole].all()


def test_realistic_masks_cover_background_but_not_the_cup_on_the_table():
    m = np.zeros((96, 128), np.int32)
    m[16:80, 16:112] = (60 + 1) * 1000 + 1    # a table top (COCO 60 = dining table)
    m[32:64, 40:72] = 0                        # background seen through it
    m[32:64, 80:100] = CUP + 1                 # a cup standing on it, 20 x 32 px
    cfg = GroundTruthConfig(mask_stride=8, mask_close_cells=1, mask_fill_holes=True)
    insts = {i.label: i for i in GroundTruthBackend(cfg).infer(None, m)}
    table = insts['dining table'].full_mask(96, 128)
    assert table[36:60, 44:68].all()           # the see-through part is covered
    assert not table[40:56, 88:92].any()       # the cup's middle stays the cup's
    assert table[32:64, 80:100].mean() < 0.75  # only the edge cells spill onto it
    assert insts['cup'].full_mask(96, 128)[36:60, 84:96].all()


def test_misregistration_shifts_every_mask_by_the_configured_pixels():
    m = np.zeros((60, 80), np.int32)
    m[20:40, 30:50] = CHAIR + 1
    exact = GroundTruthBackend().infer(None, m)[0]
    for seed in range(6):
        b = GroundTruthBackend(GroundTruthConfig(misregistration_px=2.0, seed=seed))
        dx, dy = b.offset
        assert b.offset == misregistration_offset(seed, 2.0)
        assert 1.4 <= np.hypot(dx, dy) <= 2.9 and (dx, dy) != (0, 0)
        inst = b.infer(None, m)[0]
        assert inst.box == (exact.box[0] + dx, exact.box[1] + dy, 20, 20)
        np.testing.assert_array_equal(inst.full_mask(60, 80), shift_image(m == CHAIR + 1, dx, dy))
    assert len({misregistration_offset(s, 2.0) for s in range(12)}) > 1   # the seed picks it
    assert misregistration_offset(3, 0.0) == (0, 0)
    s = shift_image(np.arange(12).reshape(3, 4), 1, -1)
    np.testing.assert_array_equal(s, [[0, 4, 5, 6], [0, 8, 9, 10], [0, 0, 0, 0]])


def test_score_model_gives_far_small_objects_lower_scores_and_misses_them():
    m = np.zeros((240, 320), np.int32)
    m[20:220, 20:180] = CHAIR + 1     # near: L = sqrt(32000) ~ 179 px
    m[100:106, 250:256] = CUP + 2     # far and small: L = 6 px
    cfg = GroundTruthConfig(score_mean=0.9, score_half_size_px=20.0, score_min=0.0)
    far, near = GroundTruthBackend(cfg).infer(None, m)     # in instance-value order
    assert (near.label, far.label) == ('chair', 'cup')
    assert near.score == pytest.approx(0.9 * 178.9 / (178.9 + 20), abs=1e-3)
    assert far.score == pytest.approx(0.9 * 6 / 26, abs=1e-3) and far.score < 0.5 * near.score
    # below the floor: missed
    floored = GroundTruthBackend(dataclasses.replace(cfg, score_floor=0.25)).infer(None, m)
    assert [i.label for i in floored] == ['chair']
    # with spread, over many seeds the small object is missed far more often
    spread = dataclasses.replace(cfg, score_floor=0.25, score_std=0.06, score_object_std=0.1,
                                 score_mean=0.8, score_half_size_px=40.0)
    kept = np.zeros(2)
    for seed in range(60):
        b = GroundTruthBackend(dataclasses.replace(spread, seed=seed))
        labels = [i.label for i in b.infer(None, m)]
        kept += ['chair' in labels, 'cup' in labels]
    assert kept[0] >= 55 and kept[1] <= 20


def test_score_model_offset_persists_per_object_and_flicker_is_per_frame():
    m = np.zeros((120, 160), np.int32)
    m[10:90, 10:70] = CHAIR + 1
    m[10:90, 90:150] = CHAIR + 2
    b = GroundTruthBackend(GroundTruthConfig(score_mean=0.6, score_object_std=0.2, score_min=0.0))
    s1 = [i.score for i in b.infer(None, m)]
    shifted = np.roll(m, 3, axis=0)
    s2 = [i.score for i in b.infer(None, shifted)]
    assert s1 == s2 and s1[0] != s1[1]       # no flicker: each object keeps its offset
    f = GroundTruthBackend(GroundTruthConfig(score_mean=0.6, score_std=0.1, score_floor=0.01,
                                             score_min=0.0))
    a, c = f.infer(None, m)[0].score, f.infer(None, shifted)[0].score
    assert a != c                            # another view, another draw
    assert f.infer(None, m)[0].score == a    # the same image, the same score


def test_realistic_preset_resolves_and_is_deterministic(frame):
    _, f = frame
    cfg = GroundTruthConfig(preset='realistic')
    r = cfg.resolved()
    for k, v in REALISTIC_PRESET.items():
        assert getattr(r, k) == v
    assert r.resolved() == r and GroundTruthConfig().resolved() == GroundTruthConfig()
    mine = GroundTruthConfig(preset='realistic', mask_stride=4).resolved()
    assert mine.mask_stride == 4 and mine.mask_close_cells == REALISTIC_PRESET['mask_close_cells']
    with pytest.raises(ValueError, match='preset'):
        GroundTruthConfig(preset='kind')
    b1, b2 = GroundTruthBackend(cfg), GroundTruthBackend(cfg)
    assert b1.cfg == r and 'preset realistic' in b1.describe() and '1/8' in b1.describe()
    out1 = b1.infer(f.rgb, f.instance)
    out2 = b2.infer(f.rgb, f.instance)
    assert out1 and len(out1) == len(out2)
    for a, c in zip(out1, out2):
        assert (a.label, a.box, a.score) == (c.label, c.box, c.score)
        np.testing.assert_array_equal(a.mask, c.mask)
    # the same frame after others: the same output (seeded by the frame, not the order)
    b2.infer(f.rgb, np.roll(f.instance, 5, axis=1))
    again = b2.infer(f.rgb, f.instance)
    assert [(i.label, i.box, i.score) for i in again] == [(i.label, i.box, i.score) for i in out1]
    exact = GroundTruthBackend().infer(f.rgb, f.instance)
    assert all(0.0 <= i.score < 1.0 for i in out1) and len(out1) <= len(exact)
    other = GroundTruthBackend(GroundTruthConfig(preset='realistic', seed=5)).infer(f.rgb,
                                                                               f.instance)
    assert [i.score for i in other] != [i.score for i in out1]
