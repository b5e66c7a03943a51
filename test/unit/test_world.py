"""World model: re-identification, merging, labels, confirmation, dynamic classes, concurrency."""

import os
import threading

import numpy as np
import pytest

from semantic_mapping import occupancy
from semantic_mapping.cloud import oriented_box
from semantic_mapping.config import ConfigError, config_from_dict, load_yaml
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import LabelVote, WorldConfig, WorldModel, majority_label
from support import testing

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def box_surface(center, size=(0.4, 0.4, 0.8), step=0.03, seed=0):
    """Points on the six faces of an axis-aligned box, about ``step`` apart (a voxelized scan)."""
    return testing.box_surface(center, size, step, noise=0.002, seed=seed)


def obs(points, label='chair', score=0.8, track_id=-1, class_id=56):
    pts = np.asarray(points, dtype=np.float32)
    # the world model computes centroids itself; the message's centroid is not used
    return ObjectRecord(label=label, class_id=class_id, score=score, points=pts,
                        centroid=np.zeros(3), box=OrientedBox.empty(), track_id=track_id)


def thesis_reid() -> WorldConfig:
    """Algorithm 3 as the thesis has it: plain Dice of the whole clouds, no track IDs, no
    fusion of fragments."""
    return WorldConfig(dice_mode='global', track_gap=0.0, fuse_fragments=False)


@pytest.fixture
def world():
    return WorldModel(WorldConfig())


# ------------------------------------------------------------------------------------ config

def test_defaults_match_yaml():
    from_yaml = config_from_dict(WorldConfig, load_yaml(os.path.join(ROOT, 'config', 'world.yaml')))
    assert from_yaml == WorldConfig()


@pytest.mark.parametrize('key,value', [('dice_threshold', 0.7), ('search_radius', 0.0),
                                       ('confirm_detections', 0), ('dice_cell', -1.0),
                                       ('autosave_period', -2.0)])
def test_bad_config_rejected(key, value):
    with pytest.raises(ConfigError, match=key):
        config_from_dict(WorldConfig, {key: value})


# ------------------------------------------------------------------------- re-identification

@pytest.mark.parametrize('mode', ['incremental', 'full'])
def test_two_partial_views_merge(mode):
    world = WorldModel(WorldConfig(merge_mode=mode))
    full = box_surface([2.0, 1.0, 0.4])
    left = full[full[:, 0] < 2.05]
    right = full[full[:, 0] > 1.95]
    assert occupancy.dice(left, right, 0.05) > 0.2
    r1 = world.update([obs(left)], stamp=1.0)
    r2 = world.update([obs(right)], stamp=2.0)
    assert r2.merged == r1.inserted and len(world) == 1
    o = world.get_all()[0]
    assert o.n_detections == 2
    # the merged cloud covers both halves and the box spans the whole object
    assert o.points[:, 0].min() < 1.83 and o.points[:, 0].max() > 2.17
    assert np.sort(o.box.extent) == pytest.approx(np.sort([0.4, 0.4, 0.8]), abs=0.06)
    np.testing.assert_allclose(o.centroid, [2.0, 1.0, 0.4], atol=0.05)


@pytest.mark.parametrize('mode', ['incremental', 'full'])
def test_merge_cleans_outliers_of_the_new_view(mode):
    world = WorldModel(WorldConfig(merge_mode=mode))
    full = box_surface([0.0, 0.0, 0.4])
    left, right = full[full[:, 0] < 0.05], full[full[:, 0] > -0.05]
    stray = np.array([[0.5, 0.0, 0.4], [0.0, 0.45, 1.1], [0.0, 0.0, 1.2]], dtype=np.float32)
    world.update([obs(left)], stamp=0.0)
    world.update([obs(np.vstack([right, stray]))], stamp=1.0)
    pts = world.get(1).points
    d = np.linalg.norm(pts[:, None, :] - stray[None], axis=2).min(axis=0)
    assert (d > 0.02).all()                          # isolated points do not enter the map
    assert pts[:, 0].max() > 0.17                    # the rest of the view does


def test_incremental_merge_matches_full_merge():
    full = box_surface([0.0, 0.0, 0.4], size=(0.6, 0.5, 0.8))
    views = [full[full[:, 0] < 0.0], full[full[:, 1] > -0.1], full[full[:, 0] > -0.1]]
    boxes = {}
    for mode in ('incremental', 'full'):
        w = WorldModel(WorldConfig(merge_mode=mode))
        for t, v in enumerate(views):
            w.update([obs(v)], stamp=float(t))
        assert len(w) == 1
        boxes[mode] = w.get(1)
    a, b = boxes['incremental'], boxes['full']
    assert occupancy.dice(a.points, b.points, 0.05) > 0.9
    # the incrementally kept box is the minimal box of all the points, and encloses them
    ref = oriented_box(a.points)
    assert np.prod(a.box.extent) == pytest.approx(np.prod(ref.extent), rel=0.03)
    local = (a.points - a.box.center) @ a.box.R
    assert (np.abs(local) <= a.box.extent / 2 + 1e-5).all()
    np.testing.assert_allclose(np.sort(a.box.extent), np.sort(b.box.extent), atol=0.05)
    np.testing.assert_allclose(a.centroid, b.centroid, atol=0.03)


def test_same_view_again_leaves_cloud_unchanged(world):
    a = box_surface([0.0, 0.0, 0.4])
    world.update([obs(a)], stamp=0.0)
    before = world.get(1).points
    world.update([obs(a[::-1].copy())], stamp=1.0)     # the same points again
    after = world.get(1)
    assert after.points is before and after.n_detections == 2


def test_same_label_neighbours_stay_apart(world):
    a = box_surface([0.0, 0.0, 0.4])
    b = box_surface([0.7, 0.0, 0.4], seed=1)       # 0.3 m gap between 0.4 m wide chairs
    world.update([obs(a)], stamp=1.0)
    world.update([obs(b)], stamp=1.1)
    world.update([obs(a, score=0.7), obs(b, score=0.9)], stamp=1.2)
    objs = world.get_all()
    assert len(objs) == 2
    assert [o.n_detections for o in objs] == [2, 2]
    xs = sorted(o.centroid[0] for o in objs)
    assert xs == pytest.approx([0.0, 0.7], abs=0.03)


def _partial(full, fraction):
    """The part of ``full`` with the lowest x covering about ``fraction`` of its cells."""
    return full[full[:, 0] <= np.quantile(full[:, 0], fraction)]


def test_misclassified_view_needs_double_threshold():
    full = box_surface([0.0, 0.0, 0.4])
    weak = _partial(full, 0.15)      # Dice with the stored object between thr and 2 thr
    strong = _partial(full, 0.8)     # Dice above 2 thr
    d_weak = occupancy.dice(full, weak, 0.05)
    d_strong = occupancy.dice(full, strong, 0.05)
    assert 0.2 < d_weak < 0.4 < d_strong

    w = WorldModel(thesis_reid())
    w.update([obs(full)], stamp=0.0)
    r = w.update([obs(weak, label='couch', class_id=57)], stamp=1.0)
    assert r.inserted and len(w) == 2               # different label: 0.2 < Dice <= 0.4 is not enough

    w = WorldModel(thesis_reid())
    w.update([obs(full)], stamp=0.0)
    r = w.update([obs(weak)], stamp=1.0)
    assert r.merged and len(w) == 1                 # the same view with the right label merges

    w = WorldModel(thesis_reid())
    w.update([obs(full)], stamp=0.0)
    w.update([obs(full, score=0.6)], stamp=0.5)
    r = w.update([obs(strong, label='couch', class_id=57, score=0.95)], stamp=1.0)
    assert r.merged and len(w) == 1
    o = w.get_all()[0]
    assert o.label == 'chair' and o.class_id == 56  # 2 chair votes beat 1 couch vote


def test_best_candidate_wins_not_first(world):
    a = box_surface([0.0, 0.0, 0.4])
    b = box_surface([0.5, 0.0, 0.4], seed=2)
    world.update([obs(a)], stamp=0.0)
    world.update([obs(b)], stamp=0.0)
    assert len(world) == 2
    both = np.vstack([a, b])
    new = both[(both[:, 0] > 0.12)]                 # a sliver of a, all of b
    da, db = occupancy.dice(new, a, 0.05), occupancy.dice(new, b, 0.05)
    assert 0.2 < da < db
    r = world.update([obs(new)], stamp=1.0)
    assert r.merged == [2]


def test_one_frame_never_merges_into_its_own_new_objects():
    world = WorldModel(thesis_reid())       # (fuse_fragments would fuse the two duplicates)
    a = box_surface([0.0, 0.0, 0.4])
    r = world.update([obs(a), obs(a + 0.01, score=0.7)], stamp=0.0)
    assert len(r.inserted) == 2 and len(world) == 2
    # two observations of one frame matching one existing object both merge into it
    r = world.update([obs(a[a[:, 0] < 0.05]), obs(a[a[:, 0] > -0.05])], stamp=1.0)
    assert r.merged == [1] and r.assigned == [1, 1] and len(world) == 2
    o = world.get(1)
    assert o.n_detections == 2                      # one frame counts once


def test_kdtree_follows_merges_and_removals(world):
    a = box_surface([3.0, 0.0, 0.4])
    world.update([obs(a[a[:, 0] < 2.9])], stamp=0.0)
    c0 = world.get(1).centroid
    world.update([obs(a)], stamp=1.0)
    c1 = world.get(1).centroid
    assert c1[0] > c0[0] + 0.03
    assert [o.id for o in world.query(c1, 0.02)] == [1]
    assert world.remove([1]) == ([1], [])
    assert world.query(c1, 10.0) == []
    a2 = world.update([obs(a)], stamp=2.0)
    assert a2.inserted == [2]                      # IDs are not reused


def test_kdtree_updated_in_place_finds_what_a_full_rebuild_finds():
    world = WorldModel(WorldConfig())
    rng = np.random.default_rng(3)
    probes = rng.uniform(-1.0, 10.0, (200, 3)) * [1, 0.2, 0.1]
    for k in range(40):     # inserts, merges (centroids move) and removals
        clouds = [box_surface([1.5 * i, 0.3 * (k % 3), 0.4], seed=k)
                  for i in rng.choice(7, 3, replace=False)]
        world.update([obs(c[rng.random(len(c)) < 0.8]) for c in clouds], stamp=float(k))
        if k in (12, 30):
            world.remove([world.ids()[0]])
        ids = np.array(world.ids())
        cent = np.stack([world.get(int(i)).centroid for i in ids])
        np.testing.assert_array_equal(world.index.ids, ids)
        np.testing.assert_array_equal(world.index.centroids, cent)
        for p in probes[k * 5:(k + 1) * 5]:
            for r in (0.5, 1.0, 3.0):
                got, d = world.candidates(p, r)
                dist = np.linalg.norm(cent - p, axis=1)
                np.testing.assert_array_equal(got, ids[dist <= r])
                np.testing.assert_allclose(d, dist[dist <= r])
    # the last frames were answered without a rebuild
    assert world.index.tree_size < len(world)


def test_rejected_observations(world):
    bad_nan = np.full((50, 3), np.nan, dtype=np.float32)
    r = world.update([obs(np.zeros((0, 3))), obs(bad_nan), obs(box_surface([0, 0, 0]), label=''),
                      obs(np.zeros((3, 3)))], stamp=0.0)
    assert r.assigned == [None] * 4 and len(r.rejected) == 4 and len(world) == 0
    assert 'min_points' in r.rejected[0]


# ----------------------------------------------------------------------------------- labels

def test_majority_label_and_tie_break():
    votes = {'chair': LabelVote(1, 0.6, 0.6), 'table': LabelVote(1, 0.9, 0.9)}
    assert majority_label(votes) == 'table'         # tie: highest confidence
    votes['chair'].add(0.5, 56)
    assert majority_label(votes) == 'chair'         # majority
    assert majority_label({}) == ''


def test_label_votes_through_merges(world):
    a = box_surface([0.0, 0.0, 0.4])
    world.update([obs(a, label='chair', score=0.6, class_id=56)], stamp=0.0)
    world.update([obs(a, label='couch', score=0.9, class_id=57)], stamp=1.0)
    o = world.get(1)
    assert (o.label, o.class_id, o.score) == ('couch', 57, pytest.approx(0.9))
    world.update([obs(a, label='chair', score=0.7, class_id=56)], stamp=2.0)
    o = world.get(1)
    assert (o.label, o.class_id, o.score) == ('chair', 56, pytest.approx(0.65))


# ------------------------------------------------------------------ confirmation, clean-up

def test_confirmation_and_cleanup_timing():
    w = WorldModel(WorldConfig(confirm_detections=3, confirm_window=10.0))
    a = box_surface([0.0, 0.0, 0.4])
    b = box_surface([5.0, 0.0, 0.4], seed=3)
    w.update([obs(a), obs(b)], stamp=100.0)
    w.update([obs(a)], stamp=101.0)
    assert not w.get(1).confirmed
    w.update([obs(a)], stamp=102.0)
    assert w.get(1).confirmed and not w.get(2).confirmed
    assert w.clean_up(now=109.9) == []              # b is 9.9 s old: kept
    assert w.clean_up(now=110.1) == [2]             # b is older than the window: gone
    assert w.ids() == [1]                           # confirmed objects stay
    assert w.clean_up(now=1e6) == []


def test_sparse_sightings_do_not_confirm():
    w = WorldModel(WorldConfig(confirm_detections=3, confirm_window=10.0))
    a = box_surface([0.0, 0.0, 0.4])
    for t in (0.0, 6.0, 12.0):
        w.update([obs(a)], stamp=t)
    assert w.get(1).n_detections == 3 and not w.get(1).confirmed
    assert w.clean_up() == [1]                      # data clock 12.0 > first_seen + 10


def test_dynamic_objects_replaced_and_timed_out():
    w = WorldModel(WorldConfig(dynamic_labels=['person'], dynamic_timeout=3.0,
                               confirm_detections=1))
    p0 = box_surface([0.0, 0.0, 0.9], size=(0.4, 0.3, 1.7))
    p1 = p0 + np.array([0.4, 0.0, 0.0], dtype=np.float32)     # walked 0.4 m
    chair = box_surface([3.0, 0.0, 0.4])
    w.update([obs(p0, label='person', class_id=0, track_id=7), obs(chair)], stamp=10.0)
    r = w.update([obs(p1, label='person', class_id=0, track_id=7)], stamp=11.0)
    assert r.replaced == [1] and len(w) == 2
    person = w.get(1)
    assert person.dynamic and person.n_detections == 2
    np.testing.assert_array_equal(person.points, p1)          # latest view, not accumulated
    # a person observation never merges into the static chair, even overlapping it
    r = w.update([obs(chair, label='person', class_id=0)], stamp=11.5)
    assert r.inserted == [3]
    assert w.clean_up(now=13.9) == []
    assert w.clean_up(now=14.1) == [1]                        # unseen > 3 s
    assert w.clean_up(now=14.6) == [3]
    assert w.ids() == [2]


# ------------------------------------------------------------------------ query and remove

def test_query_nearest_first_with_filters(world):
    cfg_objs = [([0.0, 0.0, 0.4], 'chair'), ([1.0, 0.0, 0.4], 'table'), ([2.0, 0.0, 0.4], 'chair'),
                ([9.0, 0.0, 0.4], 'chair')]
    for i, (c, label) in enumerate(cfg_objs):
        world.update([obs(box_surface(c, seed=i), label=label)], stamp=float(i))
    res = world.query([2.1, 0.0, 0.4], 2.5)
    assert [o.id for o in res] == [3, 2, 1]
    assert [o.id for o in world.query([2.1, 0.0, 0.4], 2.5, label='chair')] == [3, 1]
    assert world.query([2.1, 0.0, 0.4], 2.5, confirmed_only=True) == []
    assert [o.id for o in world.query([0, 0, 0], float('inf'))] == [1, 2, 3, 4]
    for bad in (float('nan'), -1.0, 0.0):
        with pytest.raises(ValueError, match='radius'):
            world.query([0, 0, 0], bad)
    with pytest.raises(ValueError, match='center'):
        world.query([0, float('nan'), 0], 1.0)
    assert len(world) == 4


def test_remove_reports_unknown_ids(world):
    world.update([obs(box_surface([0, 0, 0.4]))], stamp=0.0)
    assert world.remove([1, 1, 42]) == ([1], [42])
    assert world.remove([1]) == ([], [1])
    assert len(world) == 0


def test_snapshots_are_independent(world):
    world.update([obs(box_surface([0, 0, 0.4]))], stamp=0.0)
    rec = world.get(1)
    with pytest.raises(ValueError):
        rec.points[0, 0] = 5.0                       # stored arrays are read-only
    rec.centroid[0] = 99.0
    assert world.get(1).centroid[0] != 99.0


# ------------------------------------------------------------------------------ concurrency

def test_concurrent_readers_and_removers_while_frames_stream():
    w = WorldModel(WorldConfig(confirm_detections=1))
    rng = np.random.default_rng(5)
    base = box_surface([0, 0, 0.4], size=(0.3, 0.3, 0.3), step=0.04)
    errors, removed = [], []
    stop = threading.Event()

    def reader():
        try:
            while not stop.is_set():
                objs = w.get_all()
                ids = [o.id for o in objs]
                assert ids == sorted(set(ids))
                for o in w.query([2.0, 2.0, 0.4], 3.0):
                    assert o.points.shape[1] == 3
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def remover():
        try:
            while not stop.is_set():
                ids = w.ids()
                if ids:
                    r, _ = w.remove([ids[0]])
                    removed.extend(r)
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=reader), threading.Thread(target=reader),
               threading.Thread(target=remover)]
    for t in threads:
        t.start()
    inserted, fused = set(), set()
    try:
        for frame in range(40):
            centres = rng.uniform(0, 4, (3, 3)) * [1, 1, 0] + [0, 0, 0.4]
            r = w.update([obs(base + c.astype(np.float32)) for c in centres], stamp=float(frame))
            inserted.update(r.inserted)
            fused.update(r.fused)   # a view that bridges two objects fuses them (timing-dependent:
            #                         which objects exist depends on the remover)
    finally:
        stop.set()
        for t in threads:
            t.join(10)
    assert not errors, errors
    assert len(removed) == len(set(removed))
    assert not (fused & set(removed))
    assert set(w.ids()) == inserted - set(removed) - fused
    assert len(w) == len(inserted) - len(removed) - len(fused)


def test_cleaning_keeps_input_order():
    """The incremental merge finds the new points as a prefix of the cleaned cloud."""
    import dataclasses

    from semantic_mapping.cloud import CloudFilterConfig, clean_cloud
    rng = np.random.default_rng(7)
    pts = np.vstack([box_surface([0, 0, 0.4]), rng.uniform(-1, 1, (30, 3))]).astype(np.float32)
    pts = pts[rng.permutation(len(pts))]
    out, counts = clean_cloud(pts, dataclasses.replace(CloudFilterConfig(), voxel_size=0.0))
    assert 0 < counts['ror'] < len(pts)
    where = {tuple(p): i for i, p in enumerate(pts.tolist())}
    idx = np.array([where[tuple(p)] for p in out.tolist()])
    assert (np.diff(idx) > 0).all()
