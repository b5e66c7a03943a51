"""Fuzz tests (hypothesis) of the world model (semantic_mapping.world): re-identification's
KD-tree candidate search, merging, IDs, label votes, clean-up and loading.

A state machine drives one :class:`WorldModel` through random frames (objects near a few
places, so they merge, fuse and get replaced; labels static and dynamic; rejected input mixed
in), removals, clean-ups, queries and loads, and checks after every step: no exception; a merge
never loses an object (every object that was there is still there unless fused into another,
removed or cleaned up); the object count adds up; IDs unique, increasing and never reused; every
accepted observation is one vote on exactly one object (votes are conserved); the label is the
majority of the votes and one that was observed; boxes contain the clouds and are never longer
than the class allows (``size_prior``); ``apart`` names only other objects. Settings:
``fuzz_common``.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, event, given, note, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from fuzz_common import fuzz
from support import testing
from semantic_mapping import occupancy
from semantic_mapping.cloud import CloudFilterConfig
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel
from semantic_mapping.world import MappedObject

LABELS = ('chair', 'cup', 'table', 'person')          # person is dynamic (default config)
PLACES = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [2.0, 1.0, 0.0], [-3.0, 2.0, 0.5]])


@st.composite
def observations(draw):
    """One observation: a (partial) box surface near one of PLACES, or bad input."""
    kind = draw(st.sampled_from(['good'] * 6 + ['few', 'nan', 'nolabel', 'empty', 'nanscore',
                                                 'oddscore', 'badshape']))
    label = draw(st.sampled_from(LABELS + ('chair', 'cup')))   # mostly two static labels
    place = PLACES[draw(st.integers(0, len(PLACES) - 1))]
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    jitter = rng.normal(0.0, draw(st.sampled_from([0.0, 0.0, 0.02, 0.1])), 3)
    size = draw(st.sampled_from([(0.3, 0.3, 0.3), (0.2, 0.4, 0.6), (0.5, 0.1, 0.1)]))
    sides = draw(st.sampled_from([None, None, [(0, 1), (2, 1)], [(1, -1)],
                                  [(0, -1), (1, 1), (2, -1)]]))
    pts = testing.box_surface(place + jitter, size, step=0.05, sides=sides, noise=0.003, rng=rng)
    if kind == 'few':
        pts = pts[:draw(st.integers(0, 5))]
    elif kind == 'nan':
        pts = pts.copy()
        pts[rng.random(pts.shape[0]) < 0.3] = np.nan
    elif kind == 'nolabel':
        label = ''
    elif kind == 'empty':
        pts = np.zeros((0, 3), np.float32)
    elif kind == 'badshape':
        pts = pts.reshape(-1)[:(pts.size // 2) * 2].reshape(-1, 2)
    score = draw(st.floats(0.0, 1.0))
    if kind == 'nanscore':
        score = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == 'oddscore':
        score = draw(st.sampled_from([-1.0, 7.5, 1e30]))
    return ObjectRecord(label=label, class_id=LABELS.index(label) if label else -1,
                        score=score, points=pts, centroid=np.zeros(3),
                        box=OrientedBox.empty(), track_id=draw(st.integers(-1, 3)))


def world_configs():
    return st.builds(
        WorldConfig,
        dice_mode=st.sampled_from(['local', 'global']),
        track_gap=st.sampled_from([0.0, 2.0]),
        fuse_fragments=st.booleans(),
        merge_mode=st.sampled_from(['incremental', 'full']),
        support_ratio=st.sampled_from([0.0, 0.1]),
        cross_label_dice=st.sampled_from(['global', 'local']),
        symmetric_dice=st.booleans(),
        max_size_ratio=st.sampled_from([0.0, 3.0]),
        size_prior=st.booleans(),
        stray_share=st.sampled_from([0.0, 0.1]),
        fuse_requires_contact=st.booleans(),
        keep_apart_coobserved=st.booleans(),
        confirm_detections=st.integers(1, 3),
        confirm_window=st.sampled_from([1.0, 10.0]),
        dynamic_timeout=st.sampled_from([0.5, 3.0]),
        cleaning=st.just(CloudFilterConfig(voxel_size=0.03, sor_nb_neighbors=10,
                                           ror_nb_points=2, ror_radius=0.1, min_points=8)))


def votes_total(model: WorldModel) -> int:
    return sum(v.count for o in model.objects() for v in o.votes.values())


def check_object(o: MappedObject) -> None:
    assert o.id > 0
    pts = o.points
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 3
    assert pts.shape[0] > 0 and np.isfinite(pts).all()
    assert o.votes and o.label in o.votes, 'label %r not among the votes %s' % (o.label, o.votes)
    best = max(v.count for v in o.votes.values())
    assert o.votes[o.label].count == best, 'label %r is not the majority of %s' % (o.label, o.votes)
    assert o.n_detections >= 1 and o.first_seen <= o.last_seen
    assert 0 < len(o.stamps) <= o.n_detections
    np.testing.assert_allclose(o.centroid, pts.astype(np.float64).mean(axis=0), atol=1e-4)
    local = (pts.astype(np.float64) - o.box.center) @ o.box.R
    assert (np.abs(local) <= o.box.extent / 2 + 1e-4).all(), 'cloud sticks out of the box'
    assert (o.box.extent > 0).all()


class WorldMachine(RuleBasedStateMachine):
    """Random frames, removals, clean-ups, queries and loads on one WorldModel."""

    @initialize(cfg=world_configs())
    def setup(self, cfg):
        self.model = WorldModel(cfg)
        self.issued = set()           # every ID the map ever gave out
        self.gone = set()             # removed, cleaned up or fused
        self.votes = 0                # accepted observations still in the map
        self.labels = set()           # labels ever accepted
        self.clock = 0.0

    def _step_ids(self):
        ids = self.model.ids()
        assert len(ids) == len(set(ids)) == len(self.model)
        return set(ids)

    @rule(frame=st.lists(observations(), min_size=0, max_size=4),
          dt=st.sampled_from([0.0, 0.1, 0.5, 2.0, 20.0, -5.0]), pass_stamp=st.booleans())
    def update(self, frame, dt, pass_stamp):
        self.clock = max(0.0, self.clock + dt)          # time may jump back (bag loop)
        for ob in frame:
            ob.stamp = self.clock
        before = self._step_ids()
        top = max(self.issued, default=0)
        result = self.model.update(frame, self.clock if pass_stamp else None)
        after = self._step_ids()
        note('update %s -> %s' % ([(o.label, o.points.shape[0]) for o in frame], result))
        assert len(result.assigned) == len(frame)
        for what in ('inserted', 'merged', 'replaced', 'fused', 'rejected'):
            if getattr(result, what):
                event('update: %s' % what)
        if any(len(o.votes) > 1 for o in self.model.objects()):
            event('an object with votes for several labels')
        accepted = [i for i in result.assigned if i is not None]
        assert len(accepted) + len(result.rejected) == len(frame)
        # new IDs are fresh and above every earlier one
        assert len(set(result.inserted)) == len(result.inserted)
        assert not set(result.inserted) & self.issued
        assert all(i > top for i in result.inserted)
        self.issued |= set(result.inserted)
        # nothing is lost: the old objects are all there except those fused into another
        assert set(result.fused) <= before
        assert before - set(result.fused) <= after
        assert len(after) == len(before) + len(result.inserted) - len(result.fused)
        assert set(accepted) <= after
        assert set(result.merged) | set(result.replaced) <= before
        self.gone |= set(result.fused)
        self.votes += len(accepted)
        self.labels |= {ob.label for ob, i in zip(frame, result.assigned) if i is not None}
        for ob, i in zip(frame, result.assigned):
            pts = np.asarray(ob.points)
            bad = (not ob.label or not np.isfinite(ob.score) or pts.ndim != 2
                   or (pts.size and pts.shape[1] != 3)
                   or np.isfinite(pts).all(axis=1).sum() < self.model.cfg.cleaning.min_points)
            assert (i is None) == bad, 'accepted or rejected wrongly: %s' % (result.rejected,)

    @precondition(lambda self: len(self.model) > 0)
    @rule(data=st.data())
    def remove(self, data):
        ids = self.model.ids()
        chosen = data.draw(st.lists(st.sampled_from(ids), max_size=3))
        unknown = data.draw(st.lists(st.integers(-2, 10**6), max_size=2))
        before = self._step_ids()
        per_id = {o.id: sum(v.count for v in o.votes.values()) for o in self.model.objects()}
        removed, not_found = self.model.remove(chosen + unknown)
        after = self._step_ids()
        assert set(removed) == set(chosen) | (set(unknown) & before)
        assert set(not_found) == set(unknown) - before - set(chosen)
        assert len(removed) == len(set(removed)) and after == before - set(removed)
        self.gone |= set(removed)
        self.votes -= sum(per_id[i] for i in removed)

    @rule(now=st.one_of(st.none(), st.floats(-10.0, 200.0)))
    def clean_up(self, now):
        before = self._step_ids()
        objs = self.model.objects()
        per_id = {o.id: sum(v.count for v in o.votes.values()) for o in objs}
        # a confirmed static object is never stale: if it left, it was fused into another one
        # (fuse_duplicates), which took its votes
        fusable = {o.id for o in objs if o.confirmed and not o.dynamic}
        removed = self.model.clean_up(now)
        after = self._step_ids()
        assert removed == sorted(removed) and set(removed) <= before
        assert after == before - set(removed)
        fused = set(removed) & fusable
        assert not fused or self.model.cfg.fuse_duplicates
        self.gone |= set(removed)
        self.votes -= sum(per_id[i] for i in removed if i not in fused)
        # what clean-up keeps is confirmed or still young, and a dynamic one seen recently
        t = self.model.clock if now is None else now
        cfg = self.model.cfg
        for o in self.model.objects():
            assert o.confirmed or t - o.first_seen <= cfg.confirm_window
            assert not o.dynamic or t - o.last_seen <= cfg.dynamic_timeout

    @precondition(lambda self: len(self.model) > 0)
    @rule(center=st.tuples(*[st.floats(-4.0, 4.0)] * 3),
          radius=st.sampled_from([0.05, 0.3, 1.0, 3.0, math.inf]), label=st.sampled_from(
              ('',) + LABELS))
    def query(self, center, radius, label):
        found = self.model.query(center, radius, label)
        objs = {o.id: o for o in self.model.objects()}
        c = np.asarray(center)
        d = {i: float(np.linalg.norm(o.centroid - c)) for i, o in objs.items()
             if not label or o.label == label}
        inside = {i for i, di in d.items() if di <= radius * (1 - 1e-9)}
        outside = {i for i, di in d.items() if di > radius * (1 + 1e-9)}
        ids = [r.id for r in found]
        assert len(ids) == len(set(ids))
        assert inside <= set(ids), 'query missed objects inside the radius'
        assert not set(ids) & outside, 'query returned objects outside the radius'
        dist = [d[i] for i in ids]
        assert all(a <= b + 1e-9 for a, b in zip(dist, dist[1:])), 'not nearest first'

    @precondition(lambda self: len(self.model) > 0)
    @rule(replace=st.booleans(), next_id=st.integers(0, 50))
    def reload(self, replace, next_id):
        """Load the map's own objects back (as after a save), replacing or adding."""
        objs = self.model.objects()
        before = self._step_ids()
        top = max(self.issued, default=0)
        ids = self.model.load(objs, replace=replace, next_id=next_id)
        after = self._step_ids()
        assert len(ids) == len(objs) == len(set(ids))
        if replace:
            assert ids == [o.id for o in objs] and after == before
        else:                            # every one clashed: all got fresh IDs
            assert not set(ids) & self.issued and all(i > top for i in ids)
            assert after == before | set(ids)
            self.votes += sum(v.count for o in objs for v in o.votes.values())
        self.issued |= set(ids)
        assert self.model.next_id > max(self.issued)

    @invariant()
    def consistent(self):
        if not hasattr(self, 'model'):
            return
        objs = self.model.objects()
        ids = [o.id for o in objs]
        assert ids == sorted(set(ids))
        assert set(ids) <= self.issued, 'an ID the map never gave out'
        assert not set(ids) & self.gone, 'a removed or fused ID came back'
        assert self.model.next_id > max(self.issued, default=0)
        assert votes_total(self.model) == self.votes, 'votes not conserved'
        cfg = self.model.cfg
        for o in objs:
            check_object(o)
            assert set(o.votes) <= self.labels
            assert np.max(o.box.extent) <= cfg.max_size(o.label) + 1e-6, \
                '%r box %s longer than its class allows' % (o.label, o.box.extent)
            assert o.id not in o.apart and o.apart <= set(ids)
        everything = self.model.query((0.0, 0.0, 0.0), math.inf)
        assert sorted(r.id for r in everything) == ids


TestWorldModelStateMachine = WorldMachine.TestCase
TestWorldModelStateMachine.settings = settings(fuzz(50), stateful_step_count=12)


# ----------------------------------------------------------- re-identification: KD-tree search

def loaded_map(centers, labels, cfg=None):
    """A map whose objects are small clusters (20 points) at ``centers``, loaded directly."""
    model = WorldModel(cfg or WorldConfig())
    objs = []
    for i, (c, label) in enumerate(zip(centers, labels)):
        rng = np.random.default_rng(i)
        pts = (np.asarray(c) + rng.normal(0.0, 0.01, (20, 3))).astype(np.float32)
        pts -= pts.mean(axis=0) - np.asarray(c, dtype=np.float32)     # centroid ~ c
        objs.append(MappedObject(id=i + 1, points=pts, centroid=pts.mean(axis=0),
                                 box=OrientedBox(np.asarray(c, float), np.eye(3), np.full(3, 0.2)),
                                 votes={}, label=label, n_detections=1, stamps=[0.0]))
    model.load(objs)
    return model


points3 = st.tuples(*[st.floats(-10.0, 10.0)] * 3)


@fuzz(60)
@given(st.lists(points3, min_size=1, max_size=40), points3,
       st.sampled_from([1e-3, 0.1, 0.5, 1.0, 2.5, 8.0, 30.0]))
def test_candidate_search_finds_every_object_within_the_radius_and_none_outside(
        centers, probe, radius):
    model = loaded_map(centers, ['chair'] * len(centers))
    cents = {o.id: o.centroid for o in model.objects()}
    p = np.asarray(probe)
    ids, dist = model.candidates(p, radius)        # the candidates of Algorithm 3, line 2
    ids = ids.tolist()
    assert len(ids) == len(set(ids))
    for i, o in cents.items():
        d = float(np.linalg.norm(o - p))
        if d < radius * (1 - 1e-9):
            assert i in ids, 'object %d at %g m not a candidate (radius %g)' % (i, d, radius)
        elif d > radius * (1 + 1e-9):
            assert i not in ids, 'object %d at %g m is a candidate (radius %g)' % (i, d, radius)
    for i, di in zip(ids, dist.tolist()):
        assert di == pytest.approx(float(np.linalg.norm(cents[i] - p)), abs=1e-9)
    # the public query agrees and is sorted by distance
    q = model.query(probe, radius)
    assert sorted(r.id for r in q) == sorted(ids)
    d = [float(np.linalg.norm(r.centroid - p)) for r in q]
    assert d == sorted(d)


@fuzz(40)
@given(st.integers(0, 2**16), st.sampled_from(LABELS[:3]), st.sampled_from(['local', 'global']),
       st.booleans())
def test_an_object_seen_again_is_reidentified(seed, label, mode, same_label):
    """The same cloud again (same label, Dice 1) merges into its object; a far-away one of any
    label is a new object; a different label with Dice 1 > 2 x threshold merges too."""
    cfg = WorldConfig(dice_mode=mode, track_gap=0.0)
    model = WorldModel(cfg)
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.2, 0.6, 3)
    if label == 'cup':
        size *= 0.45                    # within the cup's size prior (0.3 m)
    pts = testing.box_surface(rng.uniform(-3, 3, 3), size, step=0.04, noise=0.002, rng=rng)
    rec = ObjectRecord(label=label, class_id=1, score=0.9, points=pts, centroid=np.zeros(3),
                       box=OrientedBox.empty())
    first = model.update([rec], 1.0)
    assert len(first.inserted) == 1
    again = ObjectRecord(label=label if same_label else 'other', class_id=2, score=0.5,
                         points=pts.copy(), centroid=np.zeros(3), box=OrientedBox.empty())
    res = model.update([again], 2.0)
    assert res.inserted == [] and res.assigned == first.inserted
    obj = model.get(first.inserted[0])
    assert obj.n_detections == 2
    assert obj.label == label           # 1:1 votes, the first has the higher confidence
    far = ObjectRecord(label=label, class_id=1, score=0.9,
                       points=pts + np.float32(cfg.search_radius + 2.0), centroid=np.zeros(3),
                       box=OrientedBox.empty())
    res = model.update([far], 3.0)
    assert len(res.inserted) == 1 and res.inserted[0] > first.inserted[0]
    assert len(model) == 2


@st.composite
def odd_clouds(draw):
    """Clouds of any scale and shape: duplicates, lines, planes, huge and tiny coordinates."""
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    n = draw(st.integers(0, 60))
    kind = draw(st.sampled_from(['blob', 'duplicates', 'line', 'plane']))
    pts = rng.normal(0, 1, (n, 3))
    if kind == 'duplicates':
        pts[:] = pts[:1] if n else pts
    elif kind == 'line':
        pts[:, 1:] = 0.0
    elif kind == 'plane':
        pts[:, 2] = 0.0
    pts = pts * draw(st.sampled_from([1e-4, 0.05, 1.0, 1e3, 1e6])) + \
        draw(st.sampled_from([0.0, 1e4, -1e7, 3e8]))
    if n and draw(st.booleans()):
        pts[rng.random(n) < 0.2] = draw(st.sampled_from([np.nan, np.inf]))
    return pts.astype(np.float32)


@fuzz(60)
@given(st.lists(st.tuples(odd_clouds(), st.sampled_from(LABELS)), min_size=1, max_size=6),
       world_configs())
def test_update_accepts_any_cloud(frames, cfg):
    """Degenerate, huge or tiny clouds are inserted or merged or rejected; never an exception,
    and the map stays consistent."""
    model = WorldModel(cfg)
    accepted = 0
    for t, (pts, label) in enumerate(frames):
        rec = ObjectRecord(label=label, class_id=0, score=0.5, points=pts, centroid=np.zeros(3),
                           box=OrientedBox.empty(), track_id=0)
        res = model.update([rec, rec], float(t))           # the same view twice in one frame
        accepted += sum(i is not None for i in res.assigned)
    assert votes_total(model) == accepted
    for o in model.objects():
        check_object(o)
    model.query((0.0, 0.0, 0.0), 1e9)
    model.clean_up(1e9)


@fuzz(50)
@given(st.integers(0, 2**16), st.floats(0.0, 0.25), st.floats(0.05, 1.0), st.booleans(),
       st.sampled_from([0.1, 0.2, 0.3]))
def test_reidentification_follows_algorithm_3(seed, shift, keep, same_label, thr):
    """Plain Dice (thesis): a view matches the object when the Dice of their occupancy grids
    exceeds thr (same label) or 2 thr (another label) and the centroids are within
    search_radius; otherwise it is a new object."""
    cfg = WorldConfig(dice_mode='global', track_gap=0.0, fuse_fragments=False, dice_threshold=thr)
    rng = np.random.default_rng(seed)
    a = testing.box_surface(rng.uniform(-2, 2, 3), rng.uniform(0.2, 0.6, 3), step=0.03,
                            noise=0.002, rng=rng)
    b = a[rng.random(a.shape[0]) < keep] + (rng.normal(size=3) * shift).astype(np.float32)
    assume(b.shape[0] >= cfg.cleaning.min_points)
    model = WorldModel(cfg)
    first = model.update([ObjectRecord(label='chair', class_id=1, score=0.9, points=a,
                                       centroid=np.zeros(3), box=OrientedBox.empty())], 1.0)
    stored = model.objects()[0]
    d = occupancy.dice(stored.points, b, cfg.dice_cell)
    need = thr if same_label else 2 * thr
    assume(abs(d - need) > 1e-9)
    near = np.linalg.norm(b.astype(np.float64).mean(axis=0) - stored.centroid) <= cfg.search_radius
    res = model.update([ObjectRecord(label='chair' if same_label else 'cup', class_id=2, score=0.5,
                                     points=b, centroid=np.zeros(3), box=OrientedBox.empty())], 2.0)
    event('matched' if res.inserted == [] else 'new object')
    if d > need and near:
        assert res.assigned == first.inserted, 'Dice %.3f > %.3f but not matched' % (d, need)
    else:
        assert len(res.inserted) == 1, 'Dice %.3f <= %.3f but matched' % (d, need)
