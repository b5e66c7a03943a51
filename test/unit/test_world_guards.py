"""Objects that cannot eat each other or swell (issue 13, item 3): the safeguards of
re-identification, fusion and merging, each on a crafted case that fails without it (the same
case is run with the rule switched off and must then go wrong), and what they must keep:
partial views of one object still merge."""

import math

import numpy as np
import pytest

from semantic_mapping import occupancy
from support import testing
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel, load_map, reid, save_map
from semantic_mapping.world.config import COCO_MAX_SIZE, max_size_of
from semantic_mapping.world.observation import prepare

STEP = 0.03
CHAIR = (0.45, 0.45, 0.9)
#: what a camera in front of a chair (-y), a little above it, sees
FRONT = [(1, -1), (2, 1), (0, -1), (0, 1)]


def surface(center, size, sides=None, step=STEP):
    return testing.box_surface(center, size, step, sides=sides)


def obs(points, label='chair', track_id=-1, score=0.9, class_id=56):
    return ObjectRecord(label=label, class_id=class_id, score=score,
                        points=np.asarray(points, np.float32), centroid=np.zeros(3),
                        box=OrientedBox.empty(), track_id=track_id)


def floor_patch(x0, x1, y0, y1, z=0.01, step=STEP):
    g = np.stack(np.meshgrid(np.arange(x0, x1 + 1e-6, step), np.arange(y0, y1 + 1e-6, step),
                             indexing='ij'), -1).reshape(-1, 2)
    return np.column_stack([g, np.full(len(g), z)]).astype(np.float32)


def longest(rec) -> float:
    return float(np.max(rec.box.extent))


def local_overlap(view, obj, cfg, symmetric=True):
    """The local Dice re-identification would compute between a view and a stored object."""
    ob = prepare(obs(view), cfg, set())
    near = occupancy.dilate_keys(ob.keys, cfg.dice_neighbourhood)
    grown = occupancy.dilate_keys(ob.keys, cfg.dice_tolerance) if symmetric else None
    return reid.overlap(ob, obj, near, cfg.dice_tolerance, grown)


# --------------------------------------------------------------------- another class, a big view

TABLE = surface([0.0, 0.0, 0.375], (1.4, 0.8, 0.75), sides=[(2, 1), (1, -1), (0, -1)])
#: a chair pushed under the table's -y edge, and the patch of table top its mask covers
PUSHED_IN = surface([0.2, -0.45, 0.45], CHAIR, sides=[(1, -1), (2, 1), (0, -1)])
TOP_PATCH = TABLE[(np.abs(TABLE[:, 0] - 0.2) < 0.3) & (TABLE[:, 1] < -0.1) & (TABLE[:, 2] > 0.7)]


def test_a_chair_beside_a_table_is_not_swallowed_by_it():
    """A chair view that holds table top fits the table locally (Dice > 2 x 0.2 there) but
    covers little of the whole table: with ``cross_label_dice: global`` it becomes a chair."""
    view = np.concatenate([PUSHED_IN, TOP_PATCH])
    cfg = WorldConfig()
    w = WorldModel(cfg)
    w.update([obs(TABLE, 'dining table', class_id=60)], stamp=0.0)
    table = w.objects()[0]
    assert local_overlap(view, table, cfg) > 2 * cfg.dice_threshold        # fits locally
    assert occupancy.dice(view, TABLE, cfg.dice_cell) < 2 * cfg.dice_threshold
    r = w.update([obs(view)], stamp=1.0)
    assert r.inserted and not r.merged and len(w) == 2
    assert set(w.objects()[0].votes) == {'dining table'}
    # the rule is what refuses it: the local Dice for another label swallows the chair
    loose = WorldModel(WorldConfig(cross_label_dice='local'))
    loose.update([obs(TABLE, 'dining table', class_id=60)], stamp=0.0)
    assert loose.update([obs(view)], stamp=1.0).merged == [1] and len(loose) == 1


def test_a_flickering_label_on_a_view_of_the_whole_object_still_merges():
    """Strong evidence: a view labelled chair that covers the table (global Dice > 0.4) is
    the table seen again; the table keeps its majority label."""
    w = WorldModel(WorldConfig())
    for t in range(2):
        w.update([obs(TABLE, 'dining table', class_id=60)], stamp=float(t))
    r = w.update([obs(TABLE[::2])], stamp=2.0)
    assert r.merged == [1] and len(w) == 1
    (o,) = w.get_all()
    assert o.label == 'dining table' and o.n_detections == 3


CUP = surface([0.0, 0.0, 0.80], (0.09, 0.09, 0.1), sides=[(2, 1), (0, -1), (1, -1)], step=0.02)


def test_a_view_much_larger_than_the_object_is_not_merged_into_it():
    """A 'cup' view that is a 0.3 m patch of table around the cup (7x the cup's cells) scores
    a Dice above the threshold, but the cup would be a small part of it: a new object."""
    top = floor_patch(-0.15, 0.15, -0.15, 0.15, z=0.75)
    top = top[(np.abs(top[:, 0]) > 0.05) | (np.abs(top[:, 1]) > 0.05)]
    view = np.concatenate([CUP, top])
    cfg = WorldConfig()
    w = WorldModel(cfg)
    w.update([obs(CUP, 'cup', class_id=41)], stamp=0.0)
    cup = w.objects()[0]
    assert local_overlap(view, cup, cfg) > cfg.dice_threshold
    assert occupancy.voxel_keys(view, 0.05).size > cfg.max_size_ratio * cup.keys.size
    r = w.update([obs(view, 'cup', class_id=41)], stamp=1.0)
    assert r.inserted and len(w) == 2
    assert longest(w.get(1)) < 0.12                      # the cup stays the cup
    off = WorldModel(WorldConfig(max_size_ratio=0.0))
    off.update([obs(CUP, 'cup', class_id=41)], stamp=0.0)
    assert off.update([obs(view, 'cup', class_id=41)], stamp=1.0).merged == [1]
    assert longest(off.get(1)) > 0.25


def test_the_symmetric_dice_does_not_score_a_surrounding_view_as_the_object():
    """One-sided, every view cell within a cell of the object counts as shared (capped at 1);
    symmetric, the object's cells count too, over both sizes."""
    cfg = WorldConfig()
    w = WorldModel(cfg)
    w.update([obs(CUP, 'cup', class_id=41)], stamp=0.0)
    cup = w.objects()[0]
    ring = floor_patch(-0.1, 0.1, -0.1, 0.1, z=0.78)
    view = np.concatenate([CUP, ring])
    one_sided = local_overlap(view, cup, cfg, symmetric=False)
    symmetric = local_overlap(view, cup, cfg)
    assert symmetric < one_sided
    assert local_overlap(CUP, cup, cfg) == pytest.approx(1.0)        # the object itself: 1


# ------------------------------------------------------------------------ partial views merge

def test_partial_views_of_one_chair_merge_into_one_chair_of_its_size():
    """Front, side, back and top views, untracked, each sharing a face with the previous
    ones: one chair, its box the chair's (the safeguards keep what made the simulator work)."""
    c = [0.0, 0.0, 0.45]
    views = [surface(c, CHAIR, [(1, -1), (2, 1)]), surface(c, CHAIR, [(0, 1), (2, 1)]),
             surface(c, CHAIR, [(1, 1), (2, 1)]), surface(c, CHAIR, [(0, -1), (1, -1)]),
             surface(c, CHAIR, [(2, 1)])]
    w = WorldModel(WorldConfig())
    for t, v in enumerate(views):
        w.update([obs(v)], stamp=float(t))
    (o,) = w.get_all()
    assert o.n_detections == len(views)
    assert sorted(o.box.extent) == pytest.approx(sorted(CHAIR), abs=0.04)


def test_the_other_side_of_a_chair_follows_its_track_when_the_union_fits():
    face = surface([0, 0, 0.45], CHAIR, [(0, -1)])
    back = surface([0, 0, 0.45], CHAIR, [(0, 1)])
    w = WorldModel(WorldConfig())
    w.update([obs(face, track_id=4)], stamp=0.0)
    assert w.update([obs(back, track_id=4)], stamp=0.5).merged == [1]
    # the cup's track ID on the cup beside it (a switched ID): the union would be 0.5 m long
    other = CUP + np.float32([0.4, 0.0, 0.0])
    for cfg, merged in ((WorldConfig(), False), (WorldConfig(size_prior=False), True)):
        w = WorldModel(cfg)
        w.update([obs(CUP, 'cup', track_id=4, class_id=41)], stamp=0.0)
        r = w.update([obs(other, 'cup', track_id=4, class_id=41)], stamp=0.5)
        assert (r.merged == [1]) == merged and len(w) == (1 if merged else 2)


# ------------------------------------------------------------------- two chairs side by side

GAP = 0.25
A = surface([0.0, 0.0, 0.45], CHAIR, FRONT)
B = surface([CHAIR[0] + GAP, 0.0, 0.45], CHAIR, FRONT)
XB = CHAIR[0] + GAP
#: a merged mask: the facing halves of both chairs (two pieces, the gap between them empty)
HALVES = np.concatenate([A[A[:, 0] > 0.05], B[B[:, 0] < XB - 0.05]])
#: ... and the floor between them that the mask also covers (one connected piece)
BRIDGE = np.concatenate([HALVES, floor_patch(CHAIR[0] / 2, XB - CHAIR[0] / 2, -0.2, 0.2)])


def two_chairs_then(view, cfg, together):
    """Chairs A and B mapped (seen together in two frames, or one at a time), then ``view``;
    the final map."""
    w = WorldModel(cfg)
    if together:
        w.update([obs(A, track_id=1), obs(B, track_id=2)], stamp=0.0)
        w.update([obs(A, track_id=1), obs(B, track_id=2)], stamp=1.0)
    else:
        w.update([obs(A, track_id=1)], stamp=0.0)
        w.update([obs(B, track_id=2)], stamp=1.0)
    r = w.update([obs(view, track_id=3)], stamp=2.0)
    return w, r


def test_two_chairs_seen_apart_in_one_frame_are_never_fused():
    """Once both are in the map, a frame that detects them separately marks them apart."""
    w, r = two_chairs_then(BRIDGE, WorldConfig(), together=True)
    assert len(w) == 2 and not r.fused and r.kept_apart == [(1, 2)]
    assert all(longest(o) < 1.0 for o in w.get_all())
    w, r = two_chairs_then(BRIDGE, WorldConfig(keep_apart_coobserved=False), together=True)
    assert len(w) == 1 and r.fused == [2]                 # the bridge alone would fuse them


def test_two_chairs_with_a_gap_are_not_fused_by_a_view_that_reaches_both():
    w, r = two_chairs_then(HALVES, WorldConfig(), together=False)
    assert len(w) == 2 and not r.fused and r.kept_apart
    w, r = two_chairs_then(HALVES, WorldConfig(fuse_requires_contact=False), together=False)
    assert len(w) == 1 and r.fused


def test_a_fusion_longer_than_the_class_allows_is_refused():
    """Two 0.6 m armchairs with the gap between them bridged by floor in one view, never
    seen together: the union (1.45 m) is longer than a chair may be (1.3 m)."""
    size = (0.6, 0.5, 0.9)
    a = surface([0.0, 0.0, 0.45], size, FRONT)
    b = surface([0.6 + GAP, 0.0, 0.45], size, FRONT)
    bridge = np.concatenate([a[a[:, 0] > 0.1], b[b[:, 0] < 0.75],
                             floor_patch(0.3, 0.55, -0.2, 0.2)])
    for cfg, fused in ((WorldConfig(), False), (WorldConfig(size_prior=False), True)):
        w = WorldModel(cfg)
        w.update([obs(a, track_id=1)], stamp=0.0)
        w.update([obs(b, track_id=2)], stamp=1.0)
        r = w.update([obs(bridge, track_id=3)], stamp=2.0)
        assert bool(r.fused) == fused and len(w) == (1 if fused else 2)
        assert all(longest(o) <= 1.3 + 1e-6 for o in w.get_all()) or fused


def test_fragments_of_one_chair_that_the_view_connects_still_fuse():
    c = [0.0, 0.0, 0.45]
    full = surface(c, CHAIR)
    face, back = full[full[:, 0] < -0.2], full[full[:, 0] > 0.2]
    above = full[(full[:, 0] < -0.2) | (full[:, 0] > 0.2) | (full[:, 2] > 0.88)]
    w = WorldModel(WorldConfig())
    w.update([obs(face, track_id=1)], stamp=0.0)
    w.update([obs(back, track_id=2)], stamp=1.0)
    r = w.update([obs(above, track_id=3)], stamp=2.0)
    assert len(w) == 1 and len(r.fused) == 1 and not r.kept_apart


# ------------------------------------------------------------------------ the class-size prior

def test_a_cup_never_grows_past_its_prior():
    """Views of one cup whose mask slides onto the table top, further every frame: the cup's
    box never exceeds 0.3 m and stays on the cup (the most-seen part)."""
    w = WorldModel(WorldConfig())
    loose = WorldModel(WorldConfig(size_prior=False))
    for t in range(12):
        spill = floor_patch(0.05, 0.05 + 0.1 * t, -0.03, 0.03, z=0.75)
        view = np.concatenate([CUP, spill]) if t else CUP
        for m in (w, loose):
            m.update([obs(view, 'cup', track_id=5, class_id=41)], stamp=0.1 * t)
        (o,) = w.get_all()
        assert longest(o) <= 0.3 + 1e-6
        assert np.all(np.asarray(w.reported_box(w.objects()[0]).extent) <= 0.3 + 1e-6)
        lo = (np.asarray(o.points) - o.box.center) @ o.box.R
        assert np.ptp(lo, axis=0).max() <= 0.3 + 1e-6           # the cloud too
    assert abs(o.centroid[0]) < 0.1                               # on the cup, not the table
    (big,) = loose.get_all()
    assert longest(big) > 0.6                                     # without the prior


def test_one_oversized_observation_keeps_the_part_with_the_most_evidence():
    """A single chair view with a strip of wall 1.8 m long behind it: the new object keeps a
    1.3 m window around the chair (most points), never an impossible box."""
    chair = surface([0.0, 0.0, 0.45], CHAIR)
    wall = floor_patch(-0.9, 0.9, 0.5, 0.5, z=0.0)
    wall[:, 2] = 0.9
    w = WorldModel(WorldConfig())
    w.update([obs(np.concatenate([chair, wall]))], stamp=0.0)
    (o,) = w.get_all()
    assert longest(o) <= 1.3 + 1e-6
    keys = occupancy.voxel_keys(o.points, 0.05)
    assert occupancy.contains(keys, occupancy.voxel_keys(chair, 0.05)).mean() == 1.0


def test_the_box_is_not_stretched_by_a_few_stray_points():
    """A chair seen in 20 frames, three of them with a small cluster of points 0.5 m beside
    it (a patch of something else the mask covered): the reported box and cloud leave the
    unconnected, rarely seen piece out; the stored cloud keeps it."""
    chair = surface([0.0, 0.0, 0.45], CHAIR, FRONT)
    stray = surface([0.75, 0.0, 0.3], (0.06, 0.06, 0.06), step=0.02)
    w = WorldModel(WorldConfig())
    off = WorldModel(WorldConfig(stray_share=0.0))
    for t in range(20):
        view = np.concatenate([chair, stray]) if t in (4, 9, 15) else chair
        for m in (w, off):
            m.update([obs(view, track_id=1)], stamp=0.1 * t)
    (o,) = w.get_all()
    assert sorted(o.box.extent) == pytest.approx(sorted(CHAIR), abs=0.03)
    assert o.points[:, 0].max() < 0.3
    assert w.objects()[0].points[:, 0].max() < 0.3                 # what a saved map holds
    assert w.index.centroids.shape == (1, 3)
    (o_off,) = off.get_all()
    assert longest(o_off) > 0.9 and o_off.points[:, 0].max() > 0.7  # stretched without it


def test_saved_maps_hold_the_reported_box(tmp_path):
    chair = surface([0.0, 0.0, 0.45], CHAIR, FRONT)
    stray = surface([0.75, 0.0, 0.3], (0.06, 0.06, 0.06), step=0.02)
    w = WorldModel(WorldConfig())
    for t in range(10):
        w.update([obs(np.concatenate([chair, stray]) if t == 3 else chair)], stamp=0.1 * t)
    save_map(str(tmp_path / 'm'), w.objects())
    (o,) = load_map(str(tmp_path / 'm'))
    assert np.max(o.box.extent) < 0.95 and o.points[:, 0].max() < 0.3


# ------------------------------------------------------------------------------------ parts

def test_class_max_size_table_and_lookup():
    from semantic_mapping.sim.coco import COCO_NAMES
    assert sorted(COCO_MAX_SIZE) == sorted(n.replace(' ', '_') for n in COCO_NAMES)
    cfg = WorldConfig()
    assert cfg.max_size('dining table') == 3.0 and cfg.max_size('cup') == 0.3
    assert cfg.max_size('a custom class') == cfg.default_max_size
    assert math.isinf(WorldConfig(size_prior=False).max_size('cup'))
    assert math.isinf(max_size_of('x', {}, 0.0))
    assert max_size_of('dining table', {'dining table': 2.0}, 0.0) == 2.0


def test_window_keeps_the_heaviest_stretch_and_the_box_fits():
    from semantic_mapping.cloud import oriented_box
    from semantic_mapping.world import prior
    rng = np.random.default_rng(0)
    body = rng.uniform([-0.05, -0.05, 0], [0.05, 0.05, 0.1], (200, 3))
    tail = rng.uniform([0.2, -0.02, 0], [1.2, 0.02, 0.02], (150, 3))
    pts = np.concatenate([body, tail]).astype(np.float32)
    box = oriented_box(pts)
    w = np.ones(len(pts))
    keep, window = prior.window_mask(pts, w, box, 0.3)
    assert keep[:200].all() and not keep[200:].all()
    assert window.inside(pts).tolist() == keep.tolist()
    # weight decides: the tail seen 10x as often wins
    keep2, _ = prior.window_mask(pts, np.r_[np.ones(200), np.full(150, 10.0)], box, 0.3)
    assert not keep2[:200].any()
    fitted, _ = prior.fitted_box(pts[keep], box, 0.3)
    assert np.max(fitted.extent) <= 0.3 + 1e-6
    assert prior.window_mask(body, np.ones(200), oriented_box(body), 0.3) == (None, None)
    # views mostly outside the window: the window is not trusted
    assert window.restrict([pts[200:]], None) is None
    inside, _ = window.restrict([pts], None)
    assert len(inside[0]) == int(keep.sum())


def test_union_extent_and_components():
    from semantic_mapping.world import prior, support
    box = OrientedBox(np.zeros(3), np.eye(3), np.array([0.4, 0.2, 0.2]))
    assert prior.union_extent(box, np.array([[1.0, 0.0, 0.0]])).tolist() == \
        pytest.approx([1.2, 0.2, 0.2])
    assert prior.box_corners(box).max(axis=0) == pytest.approx([0.2, 0.1, 0.1])
    cells = occupancy.pack_indices(np.array([[0, 0, 0], [1, 1, 1], [3, 0, 0], [4, 0, 0]]))
    order = np.argsort(cells)
    lab = support.components(cells[order])
    lab = lab[np.argsort(order)]
    assert lab[0] == lab[1] and lab[2] == lab[3] and lab[0] != lab[2]
    stray = support.stray_cells(np.sort(cells), np.array([50, 50, 1, 1]), 0.1)
    assert stray.sum() == 2


@pytest.mark.parametrize('key,value', [('cross_label_dice', 'both'), ('max_size_ratio', -1.0),
                                       ('default_max_size', -0.5), ('stray_share', 1.0),
                                       ('class_max_size', {'cup': 0.0})])
def test_bad_safeguard_config_rejected(key, value):
    from semantic_mapping.config import ConfigError, config_from_dict
    with pytest.raises(ConfigError, match=key):
        config_from_dict(WorldConfig, {key: value})


def test_an_object_first_seen_as_two_masks_can_still_be_fused():
    """Two new objects of one frame are not marked apart (a detector may split one object it
    sees for the first time, e.g. a table behind a chair); a later whole view fuses them."""
    c = [0.0, 0.0, 0.45]
    full = surface(c, CHAIR)
    face, back = full[full[:, 0] < -0.2], full[full[:, 0] > 0.2]
    above = full[(full[:, 0] < -0.2) | (full[:, 0] > 0.2) | (full[:, 2] > 0.88)]
    w = WorldModel(WorldConfig())
    w.update([obs(face, track_id=1), obs(back, track_id=2)], stamp=0.0)
    assert len(w) == 2 and not any(o.apart for o in w.objects())
    r = w.update([obs(above, track_id=3)], stamp=1.0)
    assert len(w) == 1 and r.fused


def test_pieces_and_weak_cells_are_the_same_on_the_dense_and_the_sparse_path(monkeypatch):
    """Objects spread wider than support.DENSE_CELLS cells take the sparse path."""
    from semantic_mapping.world import support
    rng = np.random.default_rng(1)
    for _ in range(10):
        pts = rng.uniform(0, rng.uniform(0.2, 3.0), (int(rng.integers(5, 2000)), 3))
        keys = occupancy.voxel_keys(pts + rng.uniform(-50, 50, 3), 0.05)
        counts = rng.integers(1, 50, keys.size)
        dense = support.components(keys), support.weak_cells(keys, counts, 0.1)
        monkeypatch.setattr(support, 'DENSE_CELLS', 0)
        sparse = support.components(keys), support.weak_cells(keys, counts, 0.1)
        monkeypatch.undo()
        pairs = set(zip(dense[0].tolist(), sparse[0].tolist()))   # the same partition
        assert len(pairs) == len(set(dense[0].tolist())) == len(set(sparse[0].tolist()))
        np.testing.assert_array_equal(dense[1], sparse[1])


# ------------------------------------------------------------- one table, seen end by end

LONG_TABLE = surface([0.0, 0.0, 0.375], (2.0, 0.8, 0.75), sides=[(2, 1), (1, -1), (0, -1)])
LEFT_END = LONG_TABLE[LONG_TABLE[:, 0] < -0.7]
RIGHT_END = LONG_TABLE[LONG_TABLE[:, 0] > 0.7]


def test_a_tracked_view_finds_its_object_beyond_the_search_radius():
    """The tracker follows a 2 m table while the view slides from one end to the other: the
    two views' centroids lie 1.7 m apart, beyond ``search_radius`` (1 m) but within the
    table's class size (3 m), so the second view still goes to the track's object."""
    ends = np.linalg.norm(LEFT_END.mean(axis=0) - RIGHT_END.mean(axis=0))
    assert ends > WorldConfig().search_radius
    w = WorldModel(WorldConfig())
    w.update([obs(LEFT_END, 'dining table', track_id=4, class_id=60)], stamp=0.0)
    r = w.update([obs(RIGHT_END, 'dining table', track_id=4, class_id=60)], stamp=0.1)
    assert r.merged == [1] and len(w) == 1
    assert longest(w.get(1)) > 1.9
    # not for another track, nor without the size prior (no class size to bound the search)
    for cfg, kw in ((WorldConfig(), {'track_id': 5}), (WorldConfig(size_prior=False), {})):
        w = WorldModel(cfg)
        w.update([obs(LEFT_END, 'dining table', track_id=4, class_id=60)], stamp=0.0)
        args = dict({'track_id': 4}, **kw)
        assert w.update([obs(RIGHT_END, 'dining table', class_id=60, **args)],
                        stamp=0.1).inserted and len(w) == 2
    # the track's object must still fit the class with the view: a cup's track is looked
    # for within 0.3 m only
    assert reid.track_radius(prepare(obs(CUP, 'cup', track_id=1, class_id=41),
                                     WorldConfig(), set()), WorldConfig()) == 1.0


def test_a_small_fragment_inside_a_view_of_its_label_is_fused_with_the_match():
    """A table first seen as a corner at the image border, then whole: the whole view has far
    more cells than the corner (``max_size_ratio``), so it starts an object of its own; the
    next whole view matches that one and holds the corner, which is fused into it."""
    corner = LONG_TABLE[(LONG_TABLE[:, 0] < -0.75) & (LONG_TABLE[:, 1] < -0.2)
                        & (LONG_TABLE[:, 2] > 0.6)]
    cfg = WorldConfig()
    w = WorldModel(cfg)
    w.update([obs(corner, 'dining table', track_id=1, class_id=60)], stamp=0.0)
    small = w.objects()[0]
    assert occupancy.voxel_keys(LONG_TABLE, 0.05).size > cfg.max_size_ratio * small.keys.size
    assert w.update([obs(LONG_TABLE, 'dining table', track_id=2, class_id=60)],
                    stamp=5.0).inserted and len(w) == 2
    r = w.update([obs(LONG_TABLE, 'dining table', track_id=2, class_id=60)], stamp=5.1)
    assert r.merged == [2] and r.fused == [1] and len(w) == 1
    off = WorldModel(WorldConfig(fuse_fragments=False))
    for t, tid in ((0.0, 1), (5.0, 2), (5.1, 2)):
        view = corner if tid == 1 else LONG_TABLE
        off.update([obs(view, 'dining table', track_id=tid, class_id=60)], stamp=t)
    assert len(off) == 2
    # another label's small object inside the view is never a fragment of it
    w = WorldModel(cfg)
    w.update([obs(CUP + [0.0, 0.0, 0.0], 'cup', class_id=41)], stamp=0.0)
    w.update([obs(LONG_TABLE, 'dining table', track_id=2, class_id=60)], stamp=5.0)
    assert not w.update([obs(LONG_TABLE, 'dining table', track_id=2, class_id=60)],
                        stamp=5.1).fused and len(w) == 2
