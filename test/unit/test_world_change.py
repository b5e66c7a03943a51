"""Change detection (issue #16): the visibility test on crafted frames, the evidence rule, and
the evidence kept through save and load."""

import numpy as np
import pytest

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.world import WorldConfig, WorldModel, load_map, save_map
from semantic_mapping.world import change
from semantic_mapping.world.change import (NO_DEPTH, OCCLUDED, OUT_OF_RANGE, OUTSIDE, SURFACE,
                                           THROUGH, DepthView, classify_points, summarize_depth)
from test_world import box_surface, obs

#: a small camera: 64 x 48 pixels, 50 px focal length
INTR = CameraIntrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)


def _view(depth, T=None, cell=4, stamp=1.0):
    return DepthView.from_depth(stamp, np.asarray(depth, dtype=np.float32), INTR,
                                np.eye(4) if T is None else T, cell)


def _flat(value):
    return np.full((INTR.height, INTR.width), value, dtype=np.float32)


def _point_at_pixel(u, v, z):
    """The camera-frame point that projects to full-resolution pixel (u, v) at depth z."""
    return [(u - INTR.cx) * z / INTR.fx, (v - INTR.cy) * z / INTR.fy, z]


# --------------------------------------------------------------------------- summary

def test_summary_is_the_nearest_valid_depth_of_each_block():
    rng = np.random.default_rng(3)
    d = rng.uniform(0.5, 5.0, size=(10, 13)).astype(np.float32)
    d[rng.random(d.shape) < 0.3] = np.nan
    d[0:3, 0:3] = np.nan                          # a block without valid depth
    s = summarize_depth(d, 3)
    assert s.shape == (4, 5)                       # partial blocks at the border are blocks
    for i in range(4):
        for j in range(5):
            block = d[3 * i:3 * i + 3, 3 * j:3 * j + 3]
            want = np.nanmin(block) if np.isfinite(block).any() else 0.0
            assert s[i, j] == np.float32(want)
    assert s[0, 0] == 0.0


def test_summary_intrinsics_put_each_pixel_in_its_block():
    """A point projecting to full-resolution pixel (u, v) falls in summary cell
    (v // cell, u // cell): marked cell gives SURFACE, its neighbours do not."""
    cell = 4
    for u, v in ((0, 0), (3, 5), (4, 4), (63, 47), (37, 22)):
        d = _flat(4.0)
        d[(v // cell) * cell:(v // cell + 1) * cell, (u // cell) * cell:(u // cell + 1) * cell] = 2.0
        codes = classify_points(np.array([_point_at_pixel(u, v, 2.0)]), _view(d, cell=cell),
                                max_range=5.0, margin=0.1)
        assert codes.tolist() == [SURFACE], (u, v)


# --------------------------------------------------------------------------- visibility

def test_seen_through_surface_and_occluded():
    p = np.array([_point_at_pixel(30, 20, 2.0)])
    assert classify_points(p, _view(_flat(4.0)), 5.0, 0.15).tolist() == [THROUGH]
    assert classify_points(p, _view(_flat(2.1)), 5.0, 0.15).tolist() == [SURFACE]
    assert classify_points(p, _view(_flat(1.9)), 5.0, 0.15).tolist() == [SURFACE]
    assert classify_points(p, _view(_flat(1.0)), 5.0, 0.15).tolist() == [OCCLUDED]


def test_out_of_range_behind_camera_and_no_depth():
    far = _point_at_pixel(30, 20, 6.0)
    near = _point_at_pixel(30, 20, 0.05)
    behind = [0.1, 0.0, -2.0]
    codes = classify_points(np.array([far, near, behind]), _view(_flat(8.0)), 5.0, 0.15)
    assert codes.tolist() == [OUT_OF_RANGE, OUT_OF_RANGE, OUTSIDE]
    d = _flat(4.0)
    d[16:24, 28:32] = np.nan                       # no valid depth in that block
    assert classify_points(np.array([_point_at_pixel(30, 20, 2.0)]), _view(d), 5.0,
                           0.15).tolist() == [NO_DEPTH]


def test_image_border():
    """Inside up to the last pixel's edge (pixel centres at 0 .. W-1, each 1 px wide), outside
    beyond it, on all four sides."""
    view = _view(_flat(4.0))
    inside = [_point_at_pixel(u, v, 2.0) for u, v in ((-0.45, 10), (63.45, 10), (10, -0.45),
                                                      (10, 47.45))]
    outside = [_point_at_pixel(u, v, 2.0) for u, v in ((-0.55, 10), (63.55, 10), (10, -0.55),
                                                       (10, 47.55), (-40, 10))]
    assert classify_points(np.array(inside), view, 5.0, 0.15).tolist() == [THROUGH] * 4
    assert classify_points(np.array(outside), view, 5.0, 0.15).tolist() == [OUTSIDE] * 5


def test_one_pixel_of_surface_keeps_the_point():
    """Min-pooling: a block counts as seen through only when all of its valid depth is behind."""
    d = _flat(4.0)
    d[21, 29] = 2.02                              # one pixel of the object in the block
    p = np.array([_point_at_pixel(30, 22, 2.0)])
    assert classify_points(p, _view(d), 5.0, 0.15).tolist() == [SURFACE]


def test_camera_pose_is_applied():
    """The same camera-frame points give the same classes with the camera anywhere."""
    rng = np.random.default_rng(5)
    pc = np.array([_point_at_pixel(u, v, z) for u, v, z in
                   rng.uniform((-5, -5, 0.0), (70, 55, 7.0), size=(200, 3))])
    d = rng.uniform(0.5, 6.0, size=(INTR.height, INTR.width)).astype(np.float32)
    a = np.deg2rad(40.0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = [1.0, -2.0, 0.5]
    pw = pc @ T[:3, :3].T + T[:3, 3]
    want = classify_points(pc, _view(d), 5.0, 0.15)
    np.testing.assert_array_equal(classify_points(pw, _view(d, T), 5.0, 0.15), want)
    assert len(set(want.tolist())) >= 4          # the check covers several classes


def test_empty_points():
    assert classify_points(np.zeros((0, 3), np.float32), _view(_flat(1.0)), 5.0, 0.1).shape == (0,)


# --------------------------------------------------------------------------- the rule

def _box_depth(z_front=1.6, half=(0.2, 0.2), wall=4.0):
    """Depth of a camera looking along z at a box whose front face is at ``z_front`` (half
    sizes ``half`` in x and y, centred on the axis) in front of a wall."""
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    x = (u - INTR.cx) / INTR.fx * z_front
    y = (v - INTR.cy) / INTR.fy * z_front
    hit = (np.abs(x) <= half[0]) & (np.abs(y) <= half[1])
    return np.where(hit, z_front, wall).astype(np.float32)


def _rule_cfg(**kw):
    base = dict(confirm_detections=1, change_min_frames=5, change_min_seconds=0.35)
    base.update(kw)
    return WorldConfig(**base)


def _map_with_chair(cfg):
    w = WorldModel(cfg)
    res = w.update([obs(box_surface([0.0, 0.0, 2.0]))], stamp=1.0)
    assert res.inserted == [1] and w.get(1).confirmed
    return w


def _frames(w, depth, n, t0, dt=0.1, with_chair=False):
    """``n`` frames of ``depth`` (camera = world frame); returns the last UpdateResult."""
    res = None
    for k in range(n):
        t = t0 + k * dt
        o = [obs(box_surface([0.0, 0.0, 2.0], seed=k + 1))] if with_chair else []
        res = w.update(o, stamp=t, view=_view(depth, stamp=t))
    return res


def test_seen_through_long_enough_is_removed():
    w = _map_with_chair(_rule_cfg())
    res = _frames(w, _flat(4.0), 4, 1.1)
    assert 1 in w.ids() and res.change.through == 1
    assert w.objects()[0].change_evidence.through == 4
    res = _frames(w, _flat(4.0), 1, 1.5)
    assert res.change.removed == [1] and w.ids() == []


def test_rule_needs_the_time_span_too():
    w = _map_with_chair(_rule_cfg(change_min_seconds=1.0))
    _frames(w, _flat(4.0), 8, 1.1)               # 8 frames over 0.7 s
    assert w.ids() == [1]
    res = _frames(w, _flat(4.0), 3, 1.9)
    assert res.change.removed == [1]


def test_detection_or_visible_surface_ends_the_run():
    w = _map_with_chair(_rule_cfg())
    _frames(w, _flat(4.0), 4, 1.1)
    _frames(w, _box_depth(), 1, 1.5, with_chair=True)       # detected again
    ev = w.objects()[0].change_evidence
    assert (ev.through, ev.reseen) == (0, 1)
    _frames(w, _flat(4.0), 4, 1.6)
    _frames(w, _box_depth(), 1, 2.0)                        # not detected, but its surface is there
    assert w.objects()[0].change_evidence.through == 0
    _frames(w, _flat(4.0), 4, 2.1)
    assert w.ids() == [1]


def test_occlusion_range_and_view_are_never_evidence():
    w = _map_with_chair(_rule_cfg())
    _frames(w, _flat(1.0), 20, 1.1)                         # a new box in front of it
    far = np.eye(4)
    far[2, 3] = -5.0                                        # camera 7 m away: out of range
    turned = np.eye(4)
    turned[:3, :3] = [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]   # looking away
    for k, T in enumerate([far] * 10 + [turned] * 10):
        w.update([], stamp=3.2 + 0.1 * k, view=_view(_flat(4.0), T, stamp=3.2 + 0.1 * k))
    assert w.ids() == [1]
    ev = w.objects()[0].change_evidence
    assert ev is None or ev.through == 0


def test_present_but_undetected_object_stays():
    w = _map_with_chair(_rule_cfg())
    _frames(w, _box_depth(), 40, 1.1)
    assert w.ids() == [1]


def test_thesis_mode_and_dynamic_classes_keep_their_rules():
    w = _map_with_chair(_rule_cfg(change_detection=False))
    res = _frames(w, _flat(4.0), 20, 1.1)
    assert w.ids() == [1] and res.change is None
    w = WorldModel(_rule_cfg())
    w.update([obs(box_surface([0.0, 0.0, 2.0]), label='person', class_id=0)], stamp=1.0)
    _frames(w, _flat(4.0), 20, 1.01, dt=0.01)               # within dynamic_timeout
    assert w.ids() == [1]


def test_unconfirmed_objects_are_left_to_clean_up():
    w = WorldModel(_rule_cfg(confirm_detections=3))
    w.update([obs(box_surface([0.0, 0.0, 2.0]))], stamp=1.0)
    _frames(w, _flat(4.0), 20, 1.1)
    assert w.ids() == [1]


def test_untouched_objects_keep_their_ids():
    w = WorldModel(_rule_cfg())
    w.update([obs(box_surface([0.0, 0.0, 2.0])),
              obs(box_surface([0.9, 0.0, 3.0], seed=4), label='couch', class_id=57)], stamp=1.0)
    depth = _flat(4.0)
    depth[:, 48:] = _box_depth(z_front=2.8, half=(1.2, 0.5))[:, 48:]   # the couch is there
    for k in range(10):
        t = 1.1 + 0.1 * k
        w.update([obs(box_surface([0.9, 0.0, 3.0], seed=10 + k), label='couch', class_id=57)],
                 stamp=t, view=_view(depth, stamp=t))
    assert w.ids() == [2]


# --------------------------------------------------------------------------- persistence

def test_evidence_survives_save_and_load(tmp_path):
    w = _map_with_chair(_rule_cfg())
    _frames(w, _flat(4.0), 3, 1.1)
    before = w.objects()[0].change_evidence
    save_map(str(tmp_path / 'm'), w.objects(), next_id=w.next_id)
    loaded = load_map(str(tmp_path / 'm'))
    assert loaded[0].change_evidence == before and before.through == 3
    w2 = WorldModel(_rule_cfg())
    w2.load(loaded)
    res = _frames(w2, _flat(4.0), 2, 1.4)                  # 3 + 2 = the rule's 5 frames
    assert res.change.removed == [1]


def test_maps_without_evidence_have_no_evidence_field(tmp_path):
    import json
    w = _map_with_chair(_rule_cfg())
    save_map(str(tmp_path / 'm'), w.objects())
    with open(str(tmp_path / 'm' / 'objects.json')) as f:
        assert 'evidence' not in json.load(f)['objects'][0]


@pytest.mark.parametrize('bad', [{'through': -1, 'since': 0, 'last': 0, 'reseen': 0},
                                 {'through': 1, 'since': 'x', 'last': 0, 'reseen': 0},
                                 {'through': 1}])
def test_bad_evidence_is_refused(bad):
    with pytest.raises((ValueError, KeyError)):
        change.Evidence.from_dict(bad)


@pytest.mark.parametrize('shape,cell', [((48, 64), 8), ((50, 61), 4), ((7, 9), 3)])
def test_raw_depth_summary_equals_the_decoded_one(shape, cell):
    """16UC1 summarized in raw units = min-pooling decode_depth's metres (same range rules)."""
    from semantic_mapping.mapping.depth import decode_depth
    rng = np.random.default_rng(shape[0])
    raw = rng.integers(0, 9000, size=shape).astype(np.uint16)
    raw[rng.random(shape) < 0.2] = 0
    for scale, lo, hi in ((0.001, 0.1, 6.0), (0.0002, 0.3, 1.5), (0.001, 0.0, np.inf)):
        want = summarize_depth(decode_depth(raw, scale, lo, hi), cell)
        got = summarize_depth(raw, cell, scale, lo, hi)
        np.testing.assert_array_equal(got, want)


def test_raw_depth_at_the_largest_value_is_kept():
    """65535 (65.5 m at millimetres) is valid depth without a max_depth: not the pad value."""
    raw = np.zeros((8, 8), np.uint16)
    raw[0, 0] = 65535
    raw[4:, 4:] = 1000
    got = summarize_depth(raw, 4, 0.001, 0.1)
    np.testing.assert_array_equal(got, [[np.float32(65.535), 0.0], [0.0, np.float32(1.0)]])
