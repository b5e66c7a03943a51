"""ByteTrack on synthetic tracks whose right answer is known."""

import numpy as np
import pytest

from semantic_mapping.detection.bytetrack import (ByteTracker, KalmanFilterXYAH, iou_matrix,
                                                  linear_assignment, solve_spd, tlwh_to_xyah,
                                                  tlwh_to_xyah_batch)
from semantic_mapping.detection.config import TrackerConfig
from semantic_mapping.types import Instance


def inst(x, y, w, h, score, class_id=0, tag=0):
    """An instance whose mask carries ``tag`` in its first pixel count (identity check)."""
    mask = np.zeros((int(h), int(w)), dtype=bool)
    mask.flat[:tag + 1] = True
    return Instance(class_id=class_id, label=str(class_id), score=score,
                    box=(int(x), int(y), int(w), int(h)), mask=mask)


def tag_of(i):
    return int(i.mask.sum()) - 1


def test_iou_and_assignment():
    a = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float)
    b = np.array([[0, 0, 10, 5], [100, 100, 110, 110]], float)
    iou = iou_matrix(a, b)
    assert iou[0, 0] == pytest.approx(0.5)
    assert iou[1, 1] == 0.0
    matches, ur, uc = linear_assignment(1 - iou, 0.8)
    assert matches == [(0, 0)] and ur == [1] and uc == [1]


def test_kalman_follows_constant_velocity():
    kf = KalmanFilterXYAH()
    mean, cov = kf.initiate(tlwh_to_xyah(np.array([0, 0, 20, 40.0])))
    for k in range(1, 15):
        m, c = kf.predict(mean[None], cov[None])
        mean, cov = kf.update(m, c, tlwh_to_xyah(np.array([5.0 * k, 0, 20, 40]))[None])
        mean, cov = mean[0], cov[0]
    m, _ = kf.predict(mean[None], cov[None])
    assert m[0, 0] == pytest.approx(10 + 5.0 * 15, abs=1.0)  # centre x after one more step
    assert m[0, 4] == pytest.approx(5.0, abs=0.3)


def test_batched_measurements_equal_the_single_ones():
    rng = np.random.default_rng(3)
    boxes = np.concatenate([rng.integers(-50, 700, (40, 2)), rng.integers(0, 500, (40, 2))], 1)
    boxes[:3, 3] = 0                                # no height: clamped, aspect stays finite
    boxes[3] = (0, 0, 1, 1)
    got = tlwh_to_xyah_batch(boxes)
    want = np.array([tlwh_to_xyah(b) for b in boxes])
    assert got.dtype == np.float64 and got.shape == (40, 4)
    np.testing.assert_array_equal(got, want)
    assert tlwh_to_xyah_batch(np.zeros((0, 4))).shape == (0, 4)


def test_solve_spd_matches_lapack():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(6, 4, 4))
    A = M @ np.swapaxes(M, 1, 2) + 4 * np.eye(4)
    B = rng.normal(size=(6, 4, 8))
    assert np.allclose(solve_spd(A, B), np.linalg.solve(A, B))


def test_crossing_targets_keep_their_ids():
    cfg = TrackerConfig(class_aware=False)
    tr = ByteTracker(cfg)
    rng = np.random.default_rng(0)
    ids = {0: set(), 1: set()}
    for k in range(40):
        a = inst(20 + 12 * k, 100, 60, 120, 0.9, tag=0)     # moves right
        b = inst(500 - 12 * k, 130, 60, 120, 0.85, tag=1)   # moves left, crosses a at k ~ 20
        dets = [a, b]
        rng.shuffle(dets)
        for o in tr.update(dets):
            ids[tag_of(o)].add(o.track_id)
    assert len(ids[0]) == 1 and len(ids[1]) == 1, ids
    assert ids[0] != ids[1]


def test_occluded_target_recovered_through_low_score_detection():
    tr = ByteTracker(TrackerConfig())
    seen = []
    for k in range(20):
        score = 0.9 if (k < 8 or k >= 14) else 0.3  # partly occluded: low score for 6 frames
        out = tr.update([inst(100 + 4 * k, 50, 50, 100, score)])
        assert len(out) == 1, 'frame %d: the low-score detection must keep the track' % k
        seen.append((out[0].track_id, out[0].score))
    assert len({t for t, _ in seen}) == 1
    assert seen[10][1] == pytest.approx(0.3)  # the output is the detection itself


def test_low_score_detection_alone_does_not_keep_a_track_without_second_stage():
    # Control: with the low band empty, the same occlusion loses the track for those frames.
    tr = ByteTracker(TrackerConfig(track_low_thresh=0.5, track_high_thresh=0.5))
    outs = [tr.update([inst(100 + 4 * k, 50, 50, 100, 0.9 if k < 8 else 0.3)]) for k in range(12)]
    assert outs[9] == []


def test_lost_track_refound_within_buffer_and_dropped_after():
    cfg = TrackerConfig(track_buffer=5, frame_rate=30.0)
    tr = ByteTracker(cfg)
    first = [tr.update([inst(100, 100, 50, 80, 0.9)]) for _ in range(3)][-1][0].track_id
    for _ in range(4):  # gone for 4 frames (< buffer)
        assert tr.update([]) == []
    tr.update([inst(100, 100, 50, 80, 0.9)])
    again = tr.update([inst(100, 100, 50, 80, 0.9)])
    assert again[0].track_id == first
    for _ in range(7):  # gone longer than the buffer: removed
        tr.update([])
    assert tr.lost == [] and tr.tracked == []
    tr.update([inst(100, 100, 50, 80, 0.9)])
    new = tr.update([inst(100, 100, 50, 80, 0.9)])
    assert new[0].track_id != first and new[0].track_id > first


@pytest.mark.parametrize('score', [0.5, 0.52, 0.59])
def test_confident_static_detection_published_with_a_stable_id_from_its_second_frame(score):
    tr = ByteTracker(TrackerConfig())
    tr.update([inst(300, 200, 40, 40, 0.9)])          # the tracker's first frame is past
    tr.update([inst(300, 200, 40, 40, 0.9)])
    ids = []
    for k in range(10):
        out = [o for o in tr.update([inst(300, 200, 40, 40, 0.9),
                                     inst(20, 30, 60, 90, score, class_id=56, tag=3)])
               if o.class_id == 56]
        if k == 0:
            assert out == [], 'a new track is unconfirmed on its first frame: not published'
            continue
        assert len(out) == 1, 'frame %d: a detection scored %g must be published' % (k + 1, score)
        assert out[0].score == score and out[0].box == (20, 30, 60, 90) and tag_of(out[0]) == 3
        ids.append(out[0].track_id)
    assert len(set(ids)) == 1 and ids[0] >= 1


def test_confident_detection_on_the_trackers_first_frame_is_published_at_once():
    tr = ByteTracker(TrackerConfig())
    outs = [tr.update([inst(20, 30, 60, 90, 0.52)]) for _ in range(4)]
    assert [len(o) for o in outs] == [1, 1, 1, 1]
    assert len({o[0].track_id for o in outs}) == 1


def test_detection_between_low_and_high_never_starts_a_track():
    tr = ByteTracker(TrackerConfig())
    for _ in range(10):  # 0.45: a "low" detection (0.1 < 0.45 < 0.5), alone and beside a high one
        assert tr.update([inst(0, 0, 40, 40, 0.45), inst(200, 0, 40, 40, 0.3)]) == []
    assert tr.tracks == []
    tr.update([inst(0, 0, 40, 40, 0.7)])  # a high one starts an unconfirmed track (not frame 1)
    out = tr.update([inst(0, 0, 40, 40, 0.7)])
    assert len(out) == 1 and out[0].track_id == 1


def test_one_frame_confident_false_positive_is_never_published():
    tr = ByteTracker(TrackerConfig())
    tr.update([])
    assert tr.update([inst(0, 0, 40, 40, 0.55)]) == []   # unconfirmed
    assert tr.update([]) == []                           # not seen again: removed
    assert tr.tracks == []


def test_start_threshold_changed_from_0_6_to_0_5_as_intended():
    def run(cfg, score):
        tr = ByteTracker(cfg)
        tr.update([])
        return [tr.update([inst(50, 50, 40, 80, score)]) for _ in range(6)]
    old = TrackerConfig(new_track_thresh=0.6)   # the earlier default
    assert TrackerConfig().new_track_thresh == 0.5
    # 0.55: never published before, published from its second frame now
    assert all(o == [] for o in run(old, 0.55))
    assert [len(o) for o in run(TrackerConfig(), 0.55)] == [0, 1, 1, 1, 1, 1]
    # 0.7: the same as before (ID and frames)
    before, now = run(old, 0.7), run(TrackerConfig(), 0.7)
    assert [[(i.track_id, i.score) for i in o] for o in before] == \
        [[(i.track_id, i.score) for i in o] for o in now]
    assert [len(o) for o in now] == [0, 1, 1, 1, 1, 1]


def test_unconfirmed_track_removed_when_not_seen_again():
    tr = ByteTracker(TrackerConfig())
    tr.update([])
    assert tr.update([inst(0, 0, 40, 40, 0.9)]) == []  # unconfirmed, not output
    assert tr.update([]) == []
    assert tr.tracks == []


def test_each_output_keeps_its_own_mask_class_and_score():
    tr = ByteTracker(TrackerConfig())
    rng = np.random.default_rng(1)
    boxes = [(10, 10, 40, 60), (200, 50, 80, 40), (400, 300, 30, 30)]
    track_of = {}
    for k in range(10):
        dets = [inst(x + k, y, w, h, 0.9 - 0.1 * i, class_id=i, tag=i)
                for i, (x, y, w, h) in enumerate(boxes)]
        order = rng.permutation(3)
        out = tr.update([dets[i] for i in order])
        assert len(out) == 3
        for o in out:
            t = tag_of(o)
            assert o.class_id == t and o.score == pytest.approx(0.9 - 0.1 * t)
            assert o.box == dets[t].box and o.mask is dets[t].mask
            assert track_of.setdefault(t, o.track_id) == o.track_id


def test_class_aware_does_not_pass_an_id_to_another_class():
    tr = ByteTracker(TrackerConfig(class_aware=True))
    tid = [tr.update([inst(0, 0, 50, 50, 0.9, class_id=56)]) for _ in range(3)][-1][0].track_id
    tr.update([inst(0, 0, 50, 50, 0.9, class_id=60)])
    out = tr.update([inst(0, 0, 50, 50, 0.9, class_id=60)])
    assert out and out[0].track_id != tid


def test_config_rejects_bad_thresholds():
    with pytest.raises(ValueError):
        TrackerConfig(track_high_thresh=1.5)
    with pytest.raises(ValueError):
        TrackerConfig(track_low_thresh=0.6, track_high_thresh=0.5)
