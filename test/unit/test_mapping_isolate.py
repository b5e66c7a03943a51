"""Observations that hold only the object: background cut, support cut, exclusive masks.

The scenes are ray-cast boxes in a z-up world seen by a pinhole camera, so every depth is
exact and every pixel's surface is known: a detection's exact mask is the pixels of its boxes;
its coarse mask (what a mask head at low resolution gives) closes the gaps and grows by a few
pixels, covering the background through and around it.
"""

import dataclasses

import cv2
import numpy as np
import pytest

from semantic_mapping.config import ConfigError, config_from_dict
from semantic_mapping.geometry import CameraIntrinsics, make_transform
from semantic_mapping.mapping import MappingConfig, map_frame, map_instance
from semantic_mapping.mapping.isolate import (SURROUNDINGS_SHARE, background_cut,
                                              continues_around, support_cut, under_footprint)
from semantic_mapping.mapping.pipeline import surroundings
from semantic_mapping.mapping.masks import DUPLICATE_OVERLAP, exclusive_masks
from semantic_mapping.types import DetectionFrame, Instance

INTR = CameraIntrinsics(fx=290.0, fy=290.0, cx=159.5, cy=119.5, width=320, height=240)
UP = (0.0, 0.0, 1.0)


def camera(position, pitch_deg):
    """T_world_camera of a camera at ``position`` looking along +x, pitched down."""
    p = np.radians(pitch_deg)
    forward = np.array([np.cos(p), 0.0, -np.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)
    return make_transform(np.stack([right, down, forward], axis=1), position)


def render(boxes, T, intr=INTR):
    """Ray-cast axis-aligned boxes ``[(lo, hi), ...]`` (world, metres): (depth float32 metres,
    0 where nothing is hit; index of the box hit, -1 for none)."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    d = d_cam @ T[:3, :3].T                      # world direction per unit of optical depth
    o = T[:3, 3]
    best = np.full(u.shape, np.inf)
    label = np.full(u.shape, -1)
    with np.errstate(divide='ignore', invalid='ignore'):
        for i, (lo, hi) in enumerate(boxes):
            t0 = (np.asarray(lo, float) - o) / d
            t1 = (np.asarray(hi, float) - o) / d
            near = np.nanmax(np.minimum(t0, t1), axis=-1)
            far = np.nanmin(np.maximum(t0, t1), axis=-1)
            hit = (near <= far) & (near > 0.0) & (near < best)
            best[hit] = near[hit]
            label[hit] = i
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    return depth, label


def instance(label_img, ids, label, coarse=0, track_id=1, class_id=0):
    """A detection of the boxes ``ids``: the exact mask, or with ``coarse`` > 0 the mask closed
    and dilated by ``coarse`` pixels (a low-resolution mask head)."""
    m = np.isin(label_img, list(ids)).astype(np.uint8)
    if coarse:
        k = np.ones((2 * coarse + 1, 2 * coarse + 1), np.uint8)
        m = cv2.dilate(cv2.morphologyEx(m, cv2.MORPH_CLOSE, k), k)
    ys, xs = np.nonzero(m)
    x, y = int(xs.min()), int(ys.min())
    w, h = int(xs.max()) - x + 1, int(ys.max()) - y + 1
    return Instance(class_id=class_id, label=label, score=0.9, box=(x, y, w, h),
                    mask=m[y:y + h, x:x + w].astype(bool), track_id=track_id)


def cfg(**kw):
    kw.setdefault('tf_timeout', 0.0)
    kw.setdefault('box', 'minimal')  # the tests read the per-detection box
    return MappingConfig(**kw)


OFF = dict(background_gap=0.0, support_cut=False, exclusive_masks=False)

FLOOR = ((-1.0, -3.0, -0.05), (6.0, 3.0, 0.0))


def chair_boxes(x0=1.8, y0=-0.2):
    """Seat 0.4 x 0.4 at 0.42-0.46 m, four legs, a backrest of two posts and two rails (the
    wall shows between them)."""
    s = 0.4
    boxes = [((x0, y0, 0.42), (x0 + s, y0 + s, 0.46))]
    for dx in (0.0, s - 0.03):
        for dy in (0.0, s - 0.03):
            boxes.append(((x0 + dx, y0 + dy, 0.0), (x0 + dx + 0.03, y0 + dy + 0.03, 0.42)))
    xb = x0 + s - 0.04
    boxes += [((xb, y0, 0.46), (xb + 0.04, y0 + 0.04, 0.95)),
              ((xb, y0 + s - 0.04, 0.46), (xb + 0.04, y0 + s, 0.95)),
              ((xb, y0, 0.62), (xb + 0.04, y0 + s, 0.66)),
              ((xb, y0, 0.88), (xb + 0.04, y0 + s, 0.95))]
    return boxes


# --------------------------------------------------------------------------- crafted scenes

def test_chair_in_front_of_a_wall_loses_the_wall_and_the_floor():
    wall = ((3.0, -3.0, 0.0), (3.1, 3.0, 2.5))
    chair = chair_boxes()
    boxes = [FLOOR, wall] + chair
    T = camera((0.0, 0.0, 1.2), 22.0)
    depth, label = render(boxes, T)
    ids = range(2, len(boxes))
    inst = instance(label, ids, 'chair', coarse=5)
    assert np.isin(label[inst.box[1]:inst.box[1] + inst.box[3],
                         inst.box[0]:inst.box[0] + inst.box[2]][inst.mask], [0, 1]).mean() > 0.15
    raw = map_instance(inst, depth, INTR, T, cfg(**OFF)).obj.points
    assert (raw[:, 0] > 2.9).sum() > 20 and (raw[:, 2] < 0.01).sum() > 20  # wall and floor in
    r = map_instance(inst, depth, INTR, T, cfg())
    pts = r.obj.points
    # the floor runs from the legs to the wall without a depth gap: the support cut takes the
    # floor, then the wall stands behind a gap and goes
    assert r.counts['support'] < r.counts['background'] <= r.counts['projected']
    assert not (pts[:, 0] > 2.9).any()                                # no wall
    assert pts[:, 2].min() > 0.005                                    # no floor
    exact = map_instance(instance(label, ids, 'chair'), depth, INTR, T, cfg(**OFF)).obj.points
    chair_lo, chair_hi = np.array([1.8, -0.2, 0.0]), np.array([2.2, 0.2, 0.95])
    inside = np.all((pts >= chair_lo - 0.03) & (pts <= chair_hi + 0.03), axis=1)
    assert inside.all()
    # the chair itself is kept: its seat, its backrest, most of its legs
    assert pts.shape[0] >= 0.8 * exact.shape[0]
    assert pts[:, 2].max() > 0.9 and ((pts[:, 2] > 0.40) & (pts[:, 2] < 0.48)).sum() > 10
    assert ((pts[:, 2] > 0.05) & (pts[:, 2] < 0.4)).sum() >= 4


def test_cup_on_a_table_loses_the_table_top_and_keeps_the_cup():
    top = ((1.0, -0.5, 0.72), (2.0, 0.5, 0.75))
    legs = [((x, y, 0.0), (x + 0.05, y + 0.05, 0.72)) for x in (1.0, 1.95) for y in (-0.5, 0.45)]
    cup = ((1.30, -0.04, 0.75), (1.38, 0.04, 0.85))
    boxes = [FLOOR, top] + legs + [cup]
    T = camera((0.55, 0.0, 1.25), 40.0)
    depth, label = render(boxes, T)
    inst = instance(label, [len(boxes) - 1], 'cup', coarse=6)
    raw = map_instance(inst, depth, INTR, T, cfg(**OFF)).obj
    assert (raw.points[:, 2] < 0.751).sum() > 10 and max(raw.box.extent) > 0.2  # table top in
    r = map_instance(inst, depth, INTR, T, cfg())
    pts = r.obj.points
    assert pts[:, 2].min() > 0.755                                    # no table top
    assert np.sort(r.obj.box.extent)[-1] < 0.14                       # the cup's size
    exact = map_instance(instance(label, [len(boxes) - 1], 'cup'), depth, INTR, T,
                         cfg(**OFF)).obj.points
    assert pts.shape[0] >= 0.6 * exact.shape[0]                       # the cup is kept
    assert pts[:, 2].max() > 0.84


def test_table_keeps_its_top_and_loses_the_floor():
    """A dining table IS a horizontal layer: its own top stays, the floor under it goes."""
    top = ((1.6, -0.6, 0.72), (2.8, 0.6, 0.75))
    legs = [((x, y, 0.0), (x + 0.05, y + 0.05, 0.72)) for x in (1.6, 2.75) for y in (-0.6, 0.55)]
    boxes = [FLOOR, top] + legs
    T = camera((0.0, 0.0, 1.5), 30.0)
    depth, label = render(boxes, T)
    ids = range(1, len(boxes))
    inst = instance(label, ids, 'dining table', coarse=5)
    raw = map_instance(inst, depth, INTR, T, cfg(**OFF)).obj.points
    assert (raw[:, 2] < 0.01).sum() > 20
    pts = map_instance(inst, depth, INTR, T, cfg()).obj.points
    assert pts[:, 2].min() > 0.005
    def on_top(p):
        return int((np.abs(p[:, 2] - 0.75) < 0.005).sum())

    assert on_top(pts) >= 0.9 * on_top(raw) > 90
    # the same table seen alone (exact mask, no floor): one layer, which is its own top
    exact = instance(label, ids, 'dining table')
    kept = map_instance(exact, depth, INTR, T, cfg())
    assert kept.counts['support'] == kept.counts['background'] == kept.counts['projected']


def test_chair_seen_from_behind_loses_the_floor_its_mask_holds():
    """A chair seen from behind: its solid backrest hides its seat, so the only horizontal
    layer in its coarse mask is the floor between and around its legs. That floor goes on
    around the mask at the same height (its surroundings), so it is the support, not the
    chair's own seat, and goes; the legs and the backrest stay."""
    x0, y0, s = 1.8, -0.2, 0.4
    boxes = [FLOOR, ((x0, y0, 0.42), (x0 + s, y0 + s, 0.46)),
             ((x0, y0, 0.46), (x0 + 0.04, y0 + s, 0.95))]           # seat, backrest panel
    boxes += [((x0 + dx, y0 + dy, 0.0), (x0 + dx + 0.03, y0 + dy + 0.03, 0.42))
              for dx in (0.0, s - 0.03) for dy in (0.0, s - 0.03)]
    T = camera((0.0, 0.0, 0.9), 12.0)
    depth, label = render(boxes, T)
    inst = instance(label, range(1, len(boxes)), 'chair', coarse=5)
    raw = map_instance(inst, depth, INTR, T, cfg(**OFF)).obj.points
    assert (raw[:, 2] < 0.01).sum() > 20                                # floor in the mask
    old = map_instance(inst, depth, INTR, T, cfg(support_surroundings=0.0)).obj.points
    assert (old[:, 2] < 0.01).sum() > 20                    # one layer: taken for the seat
    r = map_instance(inst, depth, INTR, T, cfg())
    pts = r.obj.points
    assert pts[:, 2].min() > 0.005                                      # no floor
    assert ((pts[:, 2] > 0.05) & (pts[:, 2] < 0.4)).sum() >= 4          # legs kept
    assert (pts[:, 2] > 0.9).sum() > 5 and pts[:, 0].max() < x0 + s + 0.03


def test_a_seat_seen_from_above_stays_when_the_floor_shows_around_it():
    """A stool (a seat on legs hidden under it) seen from above: its seat is its own surface
    and stays; the floor around it lies lower (what its surroundings show), so the seat is
    never taken for a support, while the floor its mask holds at its edge goes."""
    seat = ((1.4, -0.25, 0.40), (1.9, 0.25, 0.45))
    legs = [((x, y, 0.0), (x + 0.03, y + 0.03, 0.40)) for x in (1.45, 1.82)
            for y in (-0.2, 0.17)]
    boxes = [FLOOR, seat] + legs
    T = camera((0.6, 0.0, 1.6), 55.0)
    depth, label = render(boxes, T)
    inst = instance(label, range(1, len(boxes)), 'chair', coarse=3)
    raw = map_instance(inst, depth, INTR, T, cfg(**OFF)).obj.points
    pts = map_instance(inst, depth, INTR, T, cfg()).obj.points

    def on_seat(p):
        return int((np.abs(p[:, 2] - 0.45) < 0.005).sum())

    assert on_seat(pts) >= 0.95 * on_seat(raw) > 50                    # the seat stays
    assert pts[:, 2].min() > 0.005                                      # the floor goes
    h, w = surroundings(depth, inst.box, inst.mask, INTR, T, cfg())
    assert h.size > 50 and w.shape == h.shape and (w > 0).all()
    assert not continues_around(h, w, 0.45, 0.01)
    assert continues_around(h, w, 0.0, 0.01)       # the floor there is all around it


def test_continues_around_rule():
    flat = np.zeros(100)
    assert continues_around(flat, None, 0.0, 0.01)
    assert not continues_around(flat, None, 0.5, 0.01)                  # all of it lower
    # the share at the level and what lies below decide
    n_at = int(np.ceil(SURROUNDINGS_SHARE * 100))
    h = np.r_[np.full(n_at, 0.5), np.full(100 - n_at, 1.5)]
    assert continues_around(h, None, 0.5, 0.01)
    h = np.r_[np.full(n_at - 2, 0.5), np.full(102 - n_at, 1.5)]
    assert not continues_around(h, None, 0.5, 0.01)                     # too little at it
    h = np.r_[np.full(30, 0.5), np.full(31, 0.0), np.full(39, 1.0)]
    assert not continues_around(h, None, 0.5, 0.01)                     # more lies below
    w = np.r_[np.full(30, 2.0), np.full(31, 1.0), np.full(39, 1.0)]
    assert continues_around(h, w, 0.5, 0.01)                            # weights count
    assert continues_around(np.full(10, 0.515), None, 0.5, 0.01)        # within 2 thickness
    assert not continues_around(np.full(10, 0.525), None, 0.5, 0.01)
    assert not continues_around(np.zeros(0), None, 0.0, 0.01)
    assert not continues_around(flat, np.zeros(100), 0.0, 0.01)


def test_support_cut_asks_the_surroundings_only_for_a_single_own_layer():
    floor = grid(0.25, 0.75, 0.25, 0.75, 0.0)
    pts = np.r_[floor, block()]
    calls = []

    def around(h):
        def f():
            calls.append(h)
            return np.full(50, h), np.ones(50)
        return f

    keep = support_cut(pts, None, UP, 0.01, 0.1, 0.2, True, around(0.0))
    assert calls == [0.0] and not keep[:len(floor)].any() and keep[len(floor):].mean() > 0.9
    assert support_cut(pts, None, UP, 0.01, 0.1, 0.2, True, around(-1.0)).all()
    calls.clear()
    # not an own-surface object, or two layers: the surroundings are not needed
    support_cut(pts, None, UP, 0.01, 0.1, 0.2, False, around(0.0))
    top = grid(0.0, 1.0, 0.0, 0.6, 0.75)
    support_cut(np.r_[floor, top], None, UP, 0.01, 0.05, 0.2, True, around(0.0))
    assert calls == []


@pytest.mark.parametrize('label,boxes,T', [
    # a thin pole and a large couch-sized block seen obliquely (1.5 m of depth), nothing behind
    ('bottle', [((1.5, -0.025, 0.0), (1.55, 0.025, 1.0))], camera((0.0, 0.0, 1.0), 15.0)),
    ('couch', [((1.2, -1.0, 0.0), (3.0, 1.0, 0.8))], camera((0.0, 1.2, 1.6), 30.0)),
    ('dining table', [((1.2, -0.8, 0.7), (3.5, 0.8, 0.75))], camera((0.0, 0.0, 1.6), 30.0)),
])
def test_objects_with_nothing_behind_them_are_kept_whole(label, boxes, T):
    depth, lab = render(boxes, T)
    inst = instance(lab, [0], label)
    r = map_instance(inst, depth, INTR, T, cfg())
    off = map_instance(inst, depth, INTR, T, cfg(**OFF))
    assert r.counts['projected'] > 100
    assert r.counts['background'] == r.counts['support'] == r.counts['projected']
    np.testing.assert_array_equal(r.obj.points, off.obj.points)


def test_a_box_on_the_floor_with_an_exact_mask_keeps_all_its_points():
    boxes = [FLOOR, ((1.8, -0.3, 0.0), (2.2, 0.3, 0.5))]
    T = camera((0.0, 0.3, 1.3), 25.0)
    depth, label = render(boxes, T)
    for name in ('suitcase', 'chair'):
        inst = instance(label, [1], name)
        r = map_instance(inst, depth, INTR, T, cfg())
        assert r.counts['support'] == r.counts['background'] == r.counts['projected'] > 100


def test_backrest_in_front_of_a_wall_background_cut_alone():
    """No floor in view: the wall seen through and around the backrest lies behind a gap."""
    wall = ((3.0, -3.0, -1.0), (3.1, 3.0, 2.5))
    back = chair_boxes()[-4:]
    boxes = [wall] + back
    T = camera((0.0, 0.0, 0.75), 0.0)
    depth, label = render(boxes, T)
    inst = instance(label, range(1, len(boxes)), 'chair', coarse=5)
    r = map_instance(inst, depth, INTR, T, cfg(support_cut=False))
    assert 'support' not in r.counts
    assert r.counts['background'] < 0.9 * r.counts['projected']
    assert not (r.obj.points[:, 0] > 2.9).any()
    off = map_instance(inst, depth, INTR, T, cfg(**OFF))
    assert (off.obj.points[:, 0] > 2.9).sum() > 20


def test_the_steps_are_deterministic_and_switch_off():
    wall = ((3.0, -3.0, 0.0), (3.1, 3.0, 2.5))
    boxes = [FLOOR, wall] + chair_boxes()
    T = camera((0.0, 0.0, 1.2), 22.0)
    depth, label = render(boxes, T)
    inst = instance(label, range(2, len(boxes)), 'chair', coarse=5)
    a = map_instance(inst, depth, INTR, T, cfg())
    b = map_instance(inst, depth, INTR, T, cfg())
    np.testing.assert_array_equal(a.obj.points, b.obj.points)
    off = map_instance(inst, depth, INTR, T, cfg(**OFF))
    assert 'background' not in off.counts and 'support' not in off.counts
    assert 'exclusive' not in off.counts
    only_support = map_instance(inst, depth, INTR, T, cfg(background_gap=0.0))
    assert 'background' not in only_support.counts
    assert only_support.counts['support'] < only_support.counts['projected']


# ------------------------------------------------------------------------------ background

def test_background_cut_drops_the_layer_behind_the_gap_only():
    z = np.r_[np.linspace(1.0, 1.6, 600), np.linspace(2.5, 2.8, 200)].astype(np.float32)
    keep = background_cut(z, 0.2, 0.25)
    assert keep[:600].all() and not keep[600:].any()
    # the same with the order mixed: a mask, not a sort
    perm = np.random.default_rng(0).permutation(z.size)
    np.testing.assert_array_equal(background_cut(z[perm], 0.2, 0.25), keep[perm])


def test_background_cut_flying_pixels_do_not_bridge_the_gap():
    near = np.linspace(1.0, 1.5, 3000)
    flying = np.linspace(1.55, 2.45, 6)                  # 6 mixed pixels across the gap
    far = np.linspace(2.5, 2.7, 1000)
    keep = background_cut(np.r_[near, flying, far], 0.2, 0.25)
    assert keep[:3000].all() and not keep[3006:].any()


def test_background_cut_keeps_continuous_depth_and_what_is_in_front():
    ramp = np.linspace(0.8, 2.3, 5000)                   # a table top seen obliquely
    assert background_cut(ramp, 0.2, 0.25).all()
    # a small layer in front (10 %) is kept; the object is the next, dominant layer
    z = np.r_[np.full(100, 0.9), np.linspace(1.5, 1.7, 900), np.full(300, 2.6)]
    keep = background_cut(z, 0.2, 0.25)
    assert keep[:1000].all() and not keep[1000:].any()
    # the object's layer is the nearest that holds min_share; a larger one behind is cut
    z = np.r_[np.linspace(1.5, 1.7, 400), np.full(600, 2.6)]
    assert background_cut(z, 0.2, 0.25).sum() == 400


def test_background_cut_edge_cases():
    assert background_cut(np.zeros(0, np.float32), 0.2, 0.25).shape == (0,)
    z = np.r_[np.full(10, 1.0), np.full(10, 3.0)]
    assert background_cut(z, 0.0, 0.25).all()            # off
    assert background_cut(np.full(50, 2.0), 0.2, 0.25).all()
    few = np.array([1.0, 1.1, 2.5, 2.6])                 # every bin sparse: no layer
    assert background_cut(few, 0.2, 0.25).all()


# ------------------------------------------------------------------------------- footprint

def footprint_reference(points, kept, up, view, margin):
    """under_footprint spelled out: the extent of the kept points along up (top only), along
    the view's horizontal direction and across it, tested point by point."""
    u = np.asarray(up, float) / np.linalg.norm(up)
    f = np.asarray(view, float) - np.dot(view, u) * u
    if np.linalg.norm(f) < 0.1:
        f = np.cross(u, (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0))
    f /= np.linalg.norm(f)
    axes = np.stack([u, f, np.cross(u, f)], axis=1)
    c = points.astype(np.float64) @ axes
    top = c[kept, 0].max()
    lo, hi = c[kept, 1:].min(axis=0) - margin, c[kept, 1:].max(axis=0) + margin
    out = np.zeros(len(points), bool)
    for j in np.flatnonzero(~kept):
        out[j] = c[j, 0] <= top and bool(np.all((c[j, 1:] >= lo) & (c[j, 1:] <= hi)))
    return out


def test_under_footprint_takes_the_legs_under_the_top_not_what_lies_beyond():
    top = grid(1.0, 1.6, -0.4, 0.4, 0.75)
    rear_legs = np.r_[wall(1.55, -0.4, -0.35, 0.0, 0.7), wall(1.55, 0.35, 0.4, 0.0, 0.7)]
    wall_behind = wall(2.5, -1.0, 1.0, 0.0, 1.5)
    above = np.array([[1.3, 0.0, 0.9]])
    pts = np.r_[top, rear_legs, wall_behind, above].astype(np.float32)
    kept = np.r_[np.ones(len(top), bool), np.zeros(len(pts) - len(top), bool)]
    view = (0.9, 0.0, -0.44)                             # looking along +x, pitched down
    out = under_footprint(pts, kept, UP, view, 0.05)
    n0, n1 = len(top), len(top) + len(rear_legs)
    assert not out[:n0].any()                            # only points not kept
    assert out[n0:n1].all() and not out[n1:].any()
    # the same for any spelling of the directions, before and after other views
    for up, v in (([0, 0, 2], list(view)), (np.array(UP), np.array(view) * 3.0)):
        under_footprint(pts, kept, UP, (0.0, 1.0, -0.1), 0.05)
        np.testing.assert_array_equal(under_footprint(pts, kept, up, v, 0.05), out)
    assert not under_footprint(pts, np.ones(len(pts), bool), UP, view).any()
    assert not under_footprint(pts, np.zeros(len(pts), bool), UP, view).any()


@pytest.mark.parametrize('view', [(1.0, 0.2, -0.3), (0.0, -1.0, 0.0), (0.02, 0.01, -1.0),
                                  (-0.5, 0.5, 0.5)])
def test_under_footprint_equals_the_rule_point_by_point(view):
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1.0, 1.0, (600, 3)).astype(np.float32)
    kept = (np.abs(pts[:, 0]) < 0.4) & (np.abs(pts[:, 1]) < 0.5) & (pts[:, 2] > 0.0)
    for up in (UP, (0.0, 1.0, 0.0), (0.3, -0.2, 0.9)):
        np.testing.assert_array_equal(under_footprint(pts, kept, up, view, 0.1),
                                      footprint_reference(pts, kept, up, view, 0.1))


# --------------------------------------------------------------------------------- support

def grid(x0, x1, y0, y1, z, step=0.01):
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def wall(x, y0, y1, z0, z1, step=0.01):
    ys, zs = np.meshgrid(np.arange(y0, y1, step), np.arange(z0, z1, step))
    return np.c_[np.full(ys.size, x), ys.ravel(), zs.ravel()]


def block(x0=0.4, x1=0.6, height=0.5):
    """A block's four sides and top (1 cm grid)."""
    sides = [wall(x, x0, x1, 0.0, height) for x in (x0, x1)]
    sides += [s[:, [1, 0, 2]] for s in sides]
    return np.concatenate(sides + [grid(x0, x1, x0, x1, height)])


def test_support_cut_floor_under_a_block():
    floor = grid(0.25, 0.75, 0.25, 0.75, 0.0)
    box = block()
    pts = np.r_[floor, box]
    keep = support_cut(pts, None, UP, 0.01, 0.1, 0.2, False)
    assert not keep[:len(floor)].any()
    assert keep[len(floor):].mean() > 0.9 and (pts[keep, 2] > 0.01).all()
    assert support_cut(pts, None, UP, 0.01, 0.1, 0.2, True).all()    # own surface: one layer


def test_support_cut_keeps_a_single_layer_and_flat_objects():
    book = grid(0.0, 0.3, 0.0, 0.2, 0.8)
    assert support_cut(book, None, UP, 0.01, 0.1, 0.2, False).all()
    # a table top with legs (own surface): one layer, which is its own
    top = grid(0.0, 1.0, 0.0, 0.6, 0.75)
    legs = np.r_[wall(0.0, 0.0, 0.05, 0.0, 0.75), wall(0.95, 0.0, 0.05, 0.0, 0.75)]
    table = np.r_[legs, top]
    assert support_cut(table, None, UP, 0.01, 0.1, 0.2, True).all()
    # the same table over its floor: the floor (the lower of two layers) goes, the top stays
    floor = grid(-0.2, 1.2, -0.2, 0.8, 0.0)
    keep = support_cut(np.r_[floor, table], None, UP, 0.01, 0.05, 0.2, True)
    assert not keep[:len(floor)].any() and keep[-len(top):].all()


def test_support_cut_vertical_surfaces_and_lines_are_no_layer():
    plane = wall(1.0, -0.3, 0.3, 0.0, 0.8)
    assert support_cut(plane, None, UP, 0.01, 0.1, 0.2, False).all()
    # depth quantization: the same wall as horizontal lines 4 cm apart (dense rows)
    lines = np.concatenate([wall(1.0, -0.3, 0.3, z, z + 0.001, step=0.002)
                            for z in np.arange(0, 0.8, 0.04)])
    assert support_cut(lines, None, UP, 0.01, 0.02, 0.2, False).all()


def test_support_cut_footprint_rule():
    """A strip of table top behind a cup's base is no peak (the cup's own base is as dense) but
    reaches far beyond the cup's footprint: cut for a cup, not for an own-surface class."""
    zs = np.arange(0.0, 0.1, 0.002)
    cup = np.concatenate([np.c_[np.full(zs.size, 0.04 * np.cos(a)),
                                np.full(zs.size, 0.04 * np.sin(a)), zs]
                          for a in np.linspace(-np.pi / 2, np.pi / 2, 40)])
    strip = grid(0.05, 0.09, -0.25, 0.25, 0.0, step=0.004)
    pts = np.r_[strip, cup]
    keep = support_cut(pts, None, UP, 0.01, 0.1, 0.2, False)
    assert not keep[:len(strip)].any() and keep[len(strip):].mean() > 0.8
    assert support_cut(pts, None, UP, 0.01, 0.1, 0.2, True).all()


def test_support_cut_follows_the_up_vector_and_weights():
    floor = grid(0.25, 0.75, 0.25, 0.75, 0.0)
    box = block()
    pts = np.r_[floor, box]
    y_up = pts[:, [0, 2, 1]]                             # the same scene in a y-up frame
    np.testing.assert_array_equal(support_cut(y_up, None, (0, 1, 0), 0.01, 0.1, 0.2, False),
                                  support_cut(pts, None, UP, 0.01, 0.1, 0.2, False))
    # weights are shares: a floor that weighs almost nothing is no support
    w = np.r_[np.full(len(floor), 1e-4), np.ones(len(box))]
    assert support_cut(pts, w, UP, 0.01, 0.1, 0.2, False).all()


def test_support_cut_edge_cases():
    assert support_cut(np.zeros((0, 3)), None, UP, 0.01, 0.1, 0.2, False).shape == (0,)
    assert support_cut(np.ones((2, 3)), None, UP, 0.01, 0.1, 0.2, False).all()
    pts = np.r_[grid(0.0, 1.0, 0.0, 1.0, 0.0), wall(0.5, 0.4, 0.6, 0.0, 0.5)]
    assert support_cut(pts, None, UP, 0.0, 0.1, 0.2, False).all()     # thickness 0: off
    assert support_cut(pts, np.zeros(len(pts)), UP, 0.01, 0.1, 0.2, False).all()


# ------------------------------------------------------------------------- exclusive masks

def test_exclusive_masks_give_the_overlap_to_the_smaller_mask():
    table = np.ones((100, 200), bool)                    # box (0, 0, 200, 100)
    cup = np.ones((20, 10), bool)                        # box (50, 30, 10, 20), inside it
    out = exclusive_masks([(0, 0, 200, 100), (50, 30, 10, 20)], [table, cup])
    assert out[1] is cup
    assert not out[0][30:50, 50:60].any() and out[0].sum() == table.sum() - cup.sum()
    assert table.all()                                   # the input is not changed
    # the order of the detections does not matter
    rev = exclusive_masks([(50, 30, 10, 20), (0, 0, 200, 100)], [cup, table])
    np.testing.assert_array_equal(rev[1], out[0])


def test_exclusive_masks_leave_duplicates_and_disjoint_masks_alone():
    a = np.ones((50, 50), bool)
    b = np.ones((50, 40), bool)                          # overlaps most of a: one object
    out = exclusive_masks([(0, 0, 50, 50), (5, 0, 40, 50)], [a, b])
    assert b.sum() >= DUPLICATE_OVERLAP * a.sum()
    assert out[0] is a and out[1] is b
    out = exclusive_masks([(0, 0, 50, 50), (100, 0, 40, 50)], [a, b])
    assert out[0] is a and out[1] is b


def test_map_frame_maps_the_cup_without_the_table_and_the_table_without_the_cup():
    top = ((1.0, -0.5, 0.72), (2.0, 0.5, 0.75))
    cup = ((1.30, -0.04, 0.75), (1.38, 0.04, 0.85))
    boxes = [FLOOR, top, cup]
    T = camera((0.55, 0.0, 1.25), 40.0)
    depth, label = render(boxes, T)
    # the table's coarse mask covers the cup
    table = instance(label, [1, 2], 'dining table', coarse=2, track_id=1)
    mug = instance(label, [2], 'cup', track_id=2)
    frame = DetectionFrame(1.0, 'cam', [table, mug], depth, INTR)
    res = map_frame(frame, T, cfg())
    t_pts = res.objects[0].points
    assert not (t_pts[:, 2] > 0.77).any()                # no cup in the table
    assert res.instances[0].counts['exclusive'] < res.instances[0].counts['mask']
    assert res.instances[1].counts['exclusive'] == res.instances[1].counts['mask']
    both = map_frame(frame, T, cfg(exclusive_masks=False)).objects[0].points
    assert (both[:, 2] > 0.77).sum() > 10


# ---------------------------------------------------------------------------------- config

@pytest.mark.parametrize('bad', [{'background_gap': -0.1}, {'background_min_share': 1.5},
                                 {'support_min_share': -0.1}, {'support_min_remaining': 2.0},
                                 {'support_up': [0.0, 0.0, 0.0]}, {'support_up': [0.0, 1.0]},
                                 {'support_thickness': 0.0},
                                 {'support_up': [0.0, float('nan'), 1.0]}])
def test_config_rejects_bad_isolation_values(bad):
    with pytest.raises(ConfigError):
        config_from_dict(MappingConfig, bad)


def test_config_own_surface_classes_are_a_list_of_labels():
    c = config_from_dict(MappingConfig, {'own_surface_classes': ['desk']})
    assert c.own_surface_classes == ['desk'] and 'chair' in MappingConfig().own_surface_classes
    assert dataclasses.replace(MappingConfig(), support_cut=False).support_cut is False
