"""The world model's parts on their own: centroid index, observation checks, merge strategy,
cell support."""

import math

import numpy as np
import pytest

from semantic_mapping import occupancy
from semantic_mapping.cloud import CloudFilterConfig
from semantic_mapping.types import OrientedBox
from semantic_mapping.world import MappedObject, WorldConfig, WorldModel, merge, support
from semantic_mapping.world.index import CentroidIndex
from semantic_mapping.world.observation import Rejected, prepare, prepare_frame
from test_world import box_surface, obs


# ------------------------------------------------------------------------------ centroid index

def brute_force(ids, cent, p, r):
    d = np.linalg.norm(cent - p, axis=1)
    return ids[d <= r], d[d <= r]


def random_edits(rng, rows, next_id, spread, moved, near_share=1.0):
    """One step of a random index workload: 0-3 centroids inserted uniformly within
    +-``spread`` m, ``moved`` of ``rows`` moved (by 0.1 m noise; a share 1 - ``near_share`` of
    them by 1 m). Returns (inserted, changed, next_id)."""
    inserted = {}
    for _ in range(rng.integers(0, 4)):
        inserted[next_id] = rng.uniform(-spread, spread, 3)
        next_id += 1
    changed = {}
    if rows:
        for oid in rng.choice(list(rows), min(len(rows), moved), replace=False):
            far = near_share < 1.0 and not rng.random() < near_share
            changed[int(oid)] = rows[int(oid)] + rng.normal(0, 1.0 if far else 0.1, 3)
    return inserted, changed, next_id


def test_index_kept_in_place_answers_like_brute_force():
    rng = np.random.default_rng(0)
    index = CentroidIndex(rebuild_shift=0.3, max_unindexed=8)
    rows = {}                                 # ID -> centroid, in insertion order
    next_id = 1
    rebuilt_at = []
    for step in range(60):
        inserted, changed, next_id = random_edits(rng, rows, next_id, 3, 2)
        before = index.tree_size
        index.update(changed, inserted)
        rows.update(changed)
        rows.update(inserted)
        if step % 17 == 16:
            gone = [int(i) for i in rng.choice(list(rows), 2, replace=False)]
            index.remove(gone + [10 ** 6])          # an unknown ID is ignored
            for oid in gone:
                del rows[oid]
        if index.tree_size != before:
            rebuilt_at.append(step)
        ids = np.array(list(rows), dtype=np.int64)
        cent = np.array(list(rows.values())).reshape(-1, 3)
        np.testing.assert_array_equal(index.ids, ids)
        np.testing.assert_array_equal(index.centroids, cent)
        for p in rng.uniform(-4, 4, (5, 3)):
            for r in (0.3, 1.0, 2.5, math.inf):
                got, d = index.near(p, r)
                want, wd = brute_force(ids, cent, p, r)
                np.testing.assert_array_equal(got, want)
                np.testing.assert_allclose(d, wd)
                qi, qd = index.query(p, r)
                assert (np.diff(qd) >= 0).all()
                assert sorted(qi.tolist()) == sorted(want.tolist())
    # the tree was neither rebuilt every step nor never
    assert 0 < len(rebuilt_at) < 40


def test_index_checks_a_row_that_moved_far_directly_and_rebuilds_only_past_the_limit():
    index = CentroidIndex(rebuild_shift=0.5, max_unindexed=2)
    index.build([1, 2], [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    index.update({1: [0.2, 0.0, 0.0]}, {})
    assert index.tree_size == 2
    index.update({}, {3: [9.0, 0.0, 0.0]})
    assert index.tree_size == 2 and len(index) == 3     # the new row is checked directly
    np.testing.assert_array_equal(index.direct_rows, [2])
    np.testing.assert_array_equal(index.near([9.0, 0.0, 0.0], 0.1)[0], [3])
    index.update({2: [4.0, 0.0, 0.0]}, {})               # moved 1 m > rebuild_shift
    np.testing.assert_array_equal(index.direct_rows, [1, 2])
    assert index.tree_size == 1
    np.testing.assert_array_equal(index.near([4.0, 0.0, 0.0], 0.1)[0], [2])
    assert index.near([5.0, 0.0, 0.0], 0.1)[0].size == 0  # not where the tree has it
    index.update({}, {4: [7.0, 0.0, 0.0]})               # 3 direct rows > max_unindexed
    assert index.tree_size == 4 and index.direct_rows.size == 0
    np.testing.assert_array_equal(index.near([4.0, 0.0, 0.0], 3.1)[0], [2, 4])


def _answers(index, probes, radii):
    return [(tuple(ids.tolist()), tuple(d.tolist())) for p in probes for r in radii
            for ids, d in [index.near(p, r)]]


def test_index_after_inserts_moves_and_removals_answers_as_one_built_from_scratch():
    """The index kept in place (rows appended, moved near and far, removed, without a full
    rebuild) holds the same rows in the same order and answers every query with the same IDs
    and distances, bit for bit, as an index built from scratch on the current rows."""
    rng = np.random.default_rng(7)
    index = CentroidIndex(rebuild_shift=0.25, max_unindexed=16)
    rows = {}
    next_id = 1
    probes = rng.uniform(-5, 5, (12, 3))
    rebuilds = 0
    for step in range(80):
        inserted, changed, next_id = random_edits(rng, rows, next_id, 4, 3, near_share=0.7)
        direct_before = index.direct_rows.size
        index.update(changed, inserted)
        rebuilds += index.direct_rows.size < direct_before
        rows.update(changed)
        rows.update(inserted)
        if step % 5 == 4 and len(rows) > 4:
            gone = [int(i) for i in rng.choice(list(rows), 3, replace=False)]
            index.remove(gone)
            for oid in gone:
                del rows[oid]
        fresh = CentroidIndex(rebuild_shift=0.25)
        fresh.build(list(rows), list(rows.values()))
        np.testing.assert_array_equal(index.ids, fresh.ids)
        np.testing.assert_array_equal(index.centroids, fresh.centroids)
        assert _answers(index, probes, (0.5, 1.5, 4.0, math.inf)) == \
            _answers(fresh, probes, (0.5, 1.5, 4.0, math.inf))
    assert 0 < rebuilds < 40         # neither rebuilt every step nor never


def test_index_removal_keeps_the_tree_until_half_its_points_are_gone():
    index = CentroidIndex(rebuild_shift=0.25)
    index.build([1, 2, 3, 4], np.arange(12, dtype=float).reshape(4, 3))
    index.remove([2])
    assert index.tree_size == 3 and index.ids.tolist() == [1, 3, 4]
    np.testing.assert_array_equal(index.near([3.0, 4.0, 5.0], 0.1)[0], [])
    np.testing.assert_array_equal(index.near([6.0, 7.0, 8.0], 0.1)[0], [3])
    index.remove([3, 99])
    np.testing.assert_array_equal(index.near([9.0, 10.0, 11.0], 0.1)[0], [4])
    index.remove([1, 4])
    assert len(index) == 0 and index.near([0.0, 0.0, 0.0], 100.0)[0].size == 0


def test_index_arrays_are_read_only_and_empty_index_finds_nothing():
    index = CentroidIndex(rebuild_shift=0.25)
    ids, d = index.near([0.0, 0.0, 0.0], 1.0)
    assert ids.size == 0 and d.size == 0
    assert index.query([0.0, 0.0, 0.0], math.inf)[0].size == 0
    index.build([4], [[1.0, 2.0, 3.0]])
    with pytest.raises(ValueError):
        index.ids[0] = 5
    with pytest.raises(ValueError):
        index.centroids[0, 0] = 0.0
    with pytest.raises(KeyError):
        index.update({7: [0.0, 0.0, 0.0]}, {})


# ------------------------------------------------------------------------------ observations

def test_prepare_keeps_finite_rows_and_computes_cells_once():
    cfg = WorldConfig()
    pts = box_surface([1.0, 0.0, 0.4]).astype(np.float64)
    pts[::7] = np.nan
    rec = obs(pts, label='person', track_id=4)
    rec.stamp = 3.5
    ob = prepare(rec, cfg, {'person'})
    finite = pts[np.isfinite(pts).all(axis=1)]
    assert ob.points.dtype == np.float32 and ob.points.flags.c_contiguous
    np.testing.assert_array_equal(ob.points, finite.astype(np.float32))
    np.testing.assert_allclose(ob.centroid, finite.astype(np.float32).mean(axis=0), atol=1e-6)
    assert ob.centroid.dtype == np.float64 and ob.point_keys.shape == (len(finite),)
    assert (np.diff(ob.keys) > 0).all() and set(ob.keys) == set(ob.point_keys)
    assert ob.stamp == 3.5 and ob.dynamic and ob.label == 'person' and ob.track_id == 4
    assert prepare(rec, cfg, {'person'}, stamp=9.0).stamp == 9.0   # the frame's stamp wins


@pytest.mark.parametrize('change,reason', [
    (dict(points=np.zeros((5, 3))), 'fewer than cleaning.min_points'),
    (dict(points=np.zeros((10, 2))), 'shape'),
    (dict(points=np.zeros((300, 3))), 'more than max_observation_points'),
    (dict(score=float('nan')), 'score'),
    (dict(label=''), 'without a label'),
    (dict(label='\udc80'), 'UTF-8'),
    (dict(stamp=float('inf')), 'stamp'),
])
def test_prepare_rejects_with_the_reason(change, reason):
    cfg = WorldConfig(max_observation_points=200)
    rec = obs(box_surface([0.0, 0.0, 0.4])[:100])
    for k, v in change.items():
        setattr(rec, k, v)
    with pytest.raises(Rejected, match=reason):
        prepare(rec, cfg, set())
    out, rejected = prepare_frame([obs(box_surface([0.0, 0.0, 0.4])[:100]), rec], cfg, set())
    assert out[0] is not None and out[1] is None and len(rejected) == 1 and reason in rejected[0]


# ------------------------------------------------------------------------------ merging

def test_one_place_picks_the_merge_strategy():
    assert merge.strategy(WorldConfig()) == merge.INCREMENTAL
    assert merge.strategy(WorldConfig(merge_mode='full')) == merge.FULL
    no_voxels = CloudFilterConfig(min_points=20, voxel_size=0.0)
    assert merge.strategy(WorldConfig(cleaning=no_voxels)) == merge.FULL


def test_grown_box_keeps_an_enclosing_box_and_grows_otherwise():
    pts = box_surface([0.0, 0.0, 0.4]).astype(np.float32)
    obj = MappedObject(id=1, points=pts, centroid=pts.mean(0).astype(float),
                       box=OrientedBox.empty(), votes={})
    obj.set_points(pts, None, 0.05)
    inside = (pts[:10] * 0.5).astype(np.float32)
    box, hull = merge.grown_box(obj.box, None, obj.points, inside)
    assert box is obj.box and hull is None
    outside = pts[:10] + np.float32(1.0)
    box, hull = merge.grown_box(obj.box, None, obj.points, outside)
    assert merge.encloses(box, np.vstack([pts, outside]), tol=1e-4)
    assert hull is not None and merge.encloses(box, hull, tol=1e-4)


def test_prefix_from_counts_the_leading_rows_of_the_head():
    """merge.prefix_from against a scan of the rows: an order-preserving subset of
    concat(head, tail) whose first m rows come from head (also rows sharing a coordinate)."""
    rng = np.random.default_rng(3)
    for trial in range(30):
        head = rng.integers(0, 4, (int(rng.integers(1, 40)), 3)).astype(np.float32)
        head = np.unique(head, axis=0)
        tail = rng.integers(5, 9, (int(rng.integers(0, 40)), 3)).astype(np.float32)
        keep = rng.random(head.shape[0] + tail.shape[0]) < 0.6
        sub = np.concatenate([head, tail])[keep]
        assert merge.prefix_from(sub, head) == int(np.count_nonzero(keep[:head.shape[0]]))


def test_valid_box_wants_a_rotation_and_positive_finite_sides():
    """merge.valid_box: the determinant test agrees with numpy's on rotations, reflections and
    scaled matrices either side of the 1e-3 tolerance; bad shapes, non-finite values and sides
    <= 0 are refused."""
    rng = np.random.default_rng(8)
    for trial in range(200):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        scale = 1.0 + rng.choice([0.0, 5e-4, -5e-4, 2e-3, -2e-3])
        R = q * scale ** (1.0 / 3.0)
        want = abs(np.linalg.det(R) - 1.0) < 1e-3
        assert merge.valid_box(OrientedBox(np.zeros(3), R, np.ones(3))) == want
    good = OrientedBox(np.ones(3), np.eye(3), np.ones(3))
    assert merge.valid_box(good) and not merge.valid_box(None)
    for bad in (OrientedBox(np.ones(2), np.eye(3), np.ones(3)),
                OrientedBox(np.ones(3), np.eye(2), np.ones(3)),
                OrientedBox(np.array([0, np.nan, 0]), np.eye(3), np.ones(3)),
                OrientedBox(np.ones(3), np.full((3, 3), np.inf), np.ones(3)),
                OrientedBox(np.ones(3), np.eye(3), np.array([1.0, 0.0, 1.0])),
                OrientedBox(np.ones(3), np.eye(3), np.array([1.0, 1.0, -1.0])),
                OrientedBox(np.ones(3), 'not a matrix', np.ones(3))):
        assert not merge.valid_box(bad)


def test_full_merge_refuses_too_few_points():
    few = np.zeros((3, 3), np.float32)
    assert merge.full_merge(few, [few], CloudFilterConfig(min_points=20)) is None


# ------------------------------------------------------------------------------ support

def test_support_counts_add_up_and_per_key_counts_fuse():
    k, c = support.add_counts(None, None, np.array([3, 5]))
    k, c = support.add_counts(k, c, np.array([5, 9]), 2)
    assert k.tolist() == [3, 5, 9] and c.tolist() == [1, 3, 2]
    k2, c2 = support.add_counts(k, c, np.array([1, 9]), np.array([4, 1]))
    assert k2.tolist() == [1, 3, 5, 9] and c2.tolist() == [4, 1, 3, 3]
    assert c.tolist() == [1, 3, 2]                  # inputs are not modified
    k3, c3 = support.add_counts(k2, c2, np.array([3, 9]), np.array([2, 5]))   # known cells
    assert k3.tolist() == [1, 3, 5, 9] and c3.tolist() == [4, 3, 3, 8]
    assert c2.tolist() == [4, 1, 3, 3] and c3 is not c2


def test_support_counts_of_known_cells_equal_the_union_from_scratch():
    """Adding cells that are all counted already (the steady state) gives what the union of
    the keys gives, after a sequence of new and known cells."""
    rng = np.random.default_rng(9)
    k, c = None, None
    total = {}
    for step in range(40):
        pool = k if (k is not None and step % 2) else np.arange(60)
        new = np.unique(rng.choice(pool, size=int(rng.integers(0, 12))).astype(np.int64))
        n = int(rng.integers(1, 4)) if step % 3 else rng.integers(1, 4, new.size)
        k, c = support.add_counts(k, c, new, n)
        for key, add in zip(new.tolist(), np.broadcast_to(n, new.shape).tolist()):
            total[key] = total.get(key, 0) + add
        assert k.tolist() == sorted(total) and c.tolist() == [total[x] for x in sorted(total)]


def test_reported_cloud_leaves_weak_cells_out():
    cell = 0.05
    surface = np.array([[x, y, 0.0] for x in np.arange(0, 0.5, 0.05)
                        for y in np.arange(0, 0.5, 0.05)], np.float32) + 0.01
    stray = np.array([[0.26, 0.26, 0.06]], np.float32)     # one cell above the surface
    pts = np.vstack([surface, stray])
    keys = occupancy.voxel_keys(surface, cell)
    k, c = support.add_counts(None, None, keys, 50)
    k, c = support.add_counts(k, c, occupancy.voxel_keys(stray, cell), 1)
    out = support.reported_cloud(pts, k, c, 0.1, cell, 20)
    np.testing.assert_array_equal(out, surface)
    assert support.reported_cloud(pts, k, c, 0.0, cell, 20) is pts       # off
    assert support.reported_cloud(pts, k, c, 0.1, cell, 1000) is pts     # too few would be left
    assert support.reported_cloud(pts, None, None, 0.1, cell, 20) is pts  # not counted


def test_world_candidates_are_the_index_answer():
    world = WorldModel(WorldConfig())
    world.update([obs(box_surface([0.0, 0.0, 0.4])), obs(box_surface([3.0, 0.0, 0.4]))],
                 stamp=0.0)
    ids, d = world.candidates([0.0, 0.0, 0.4], 1.0)
    assert ids.tolist() == [1] and d[0] < 0.05
    assert world.candidates([1.5, 0.0, 0.4], 10.0)[0].tolist() == [1, 2]


def test_world_index_after_fusions_and_removals_equals_one_built_from_scratch():
    """Fragments fused by a bridging view leave the index without a rebuild over the whole
    map; after every frame the index holds the map's objects in map order with their current
    centroids and answers like an index built from scratch."""
    from test_world_reid import ABOVE, BACK, FACE, obs as chair
    world = WorldModel(WorldConfig())
    rng = np.random.default_rng(11)
    probes = rng.uniform(-1, 12, (10, 3)) * [1, 0.3, 0.1]
    fused = 0
    for k in range(8):
        at = np.array([1.5 * k, 0.0, 0.0], np.float32)
        world.update([chair(FACE + at)], stamp=3.0 * k)
        world.update([chair(BACK + at)], stamp=3.0 * k + 1)          # no shared cell: new
        r = world.update([chair(ABOVE + at)], stamp=3.0 * k + 2)     # bridges the two
        fused += len(r.fused)
        if k % 3 == 2:
            world.remove([world.ids()[0]])
        ids = world.ids()
        fresh = CentroidIndex(rebuild_shift=0.25)
        fresh.build(ids, [world.get(i).centroid for i in ids])
        np.testing.assert_array_equal(world.index.ids, fresh.ids)
        np.testing.assert_array_equal(world.index.centroids, fresh.centroids)
        for p in probes:
            for radius in (0.5, 1.0, 3.0):
                got, d = world.candidates(p, radius)
                want, wd = fresh.near(p, radius)
                np.testing.assert_array_equal(got, want)
                np.testing.assert_array_equal(d, wd)
    assert fused == 8 and world.index.tree_size < len(world)    # fused every time, no rebuild


def test_view_cells_are_computed_once_per_observation_and_shared(monkeypatch):
    """reidentify and matches_by_dice share one dilation of the view's cells (the same as
    computed from scratch)."""
    from semantic_mapping.world import reid
    from test_world_reid import FACE, FULL, obs as chair
    cfg = WorldConfig()
    world = WorldModel(cfg)
    world.update([chair(FULL)], stamp=0.0)
    (ob,), _ = prepare_frame([chair(FACE)], cfg, set(cfg.dynamic_labels))
    grown = occupancy.dilate_keys(ob.keys, cfg.dice_tolerance)
    want_near = occupancy.dilate_keys(ob.keys, cfg.dice_neighbourhood)
    calls = []
    real = occupancy.dilate_keys

    def counting(keys, radius=1):
        calls.append(radius)
        return real(keys, radius)
    monkeypatch.setattr(occupancy, 'dilate_keys', counting)
    obj = world.objects()[0]
    oid, _ = reid.reidentify(ob, [(obj, 0.1)], cfg)
    first = len(calls)
    assert oid == obj.id and reid.matches_by_dice(ob, obj, cfg)
    near, ob_grown = ob.view_cells
    np.testing.assert_array_equal(near, want_near)
    np.testing.assert_array_equal(ob_grown, grown)
    # the second look grows only the object's part, not the view again
    assert len(calls) - first == 1 and first == 3


def test_symmetric_local_dice_counts_shared_cells_from_both_sides_like_brute_force():
    """reid.overlap (symmetric): (view cells within the tolerance of the object's part near
    the view + part cells within the tolerance of the view) / (view + part cells), checked
    against a brute-force count over cell indices."""
    from types import SimpleNamespace

    from semantic_mapping.world import reid
    rng = np.random.default_rng(5)
    for trial in range(20):
        view_idx = np.unique(rng.integers(0, 12, (60, 3)), axis=0)
        obj_idx = np.unique(rng.integers(3, 16, (90, 3)), axis=0)
        view = SimpleNamespace(keys=np.sort(occupancy.pack_indices(view_idx)))
        obj = SimpleNamespace(keys=np.sort(occupancy.pack_indices(obj_idx)))
        tol, nbhd = int(trial % 2) + 1, 2 + int(trial % 2)
        near = occupancy.dilate_keys(view.keys, nbhd)
        grown = occupancy.dilate_keys(view.keys, tol)
        got = reid.overlap(view, obj, near, tol, grown)

        def cheb(a, b):
            return np.abs(a[:, None, :] - b[None, :, :]).max(axis=2)
        vi, oi = occupancy.unpack_keys(view.keys), occupancy.unpack_keys(obj.keys)
        part = oi[cheb(oi, vi).min(axis=1) <= nbhd]
        if part.shape[0] == 0:
            assert got == 0.0
            continue
        d = cheb(vi, part)
        want = (np.count_nonzero(d.min(axis=1) <= tol) + np.count_nonzero(d.min(axis=0) <= tol)) \
            / float(vi.shape[0] + part.shape[0])
        assert got == want


def test_hull_vertices_are_scipys_convex_hull_vertices():
    """merge.hull_vertices (Open3D's qhull) gives the vertices scipy's ConvexHull gives, in
    the same (ascending) order, on scans of boxes and on random clouds; a flat cloud raises."""
    from scipy.spatial import ConvexHull
    rng = np.random.default_rng(2)
    clouds = [box_surface([0.3 * k, 0.0, 0.4], seed=k).astype(np.float64) for k in range(5)]
    clouds += [rng.normal(size=(n, 3)) for n in (4, 30, 500)]
    for pts in clouds:
        np.testing.assert_array_equal(merge.hull_vertices(pts), ConvexHull(pts).vertices)
    flat = np.column_stack([rng.uniform(size=(40, 2)), np.zeros(40)])
    with pytest.raises(RuntimeError):
        merge.hull_vertices(flat)
