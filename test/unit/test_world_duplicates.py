"""fuse_duplicates: clean-up fuses same-label pieces of one object that no view matched both of
(semantic_mapping.world.duplicates), and keeps apart what the fusion checks keep apart."""

import math

import numpy as np
import pytest

from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel
from semantic_mapping.world import duplicates, reid
from support import testing


def surface(center, size, seed=0):
    """Points on the faces of an axis-aligned box (3 cm apart, 2 mm noise), (N, 3) float32."""
    return testing.box_surface(center, size, 0.03, noise=0.002, seed=seed).astype(np.float32)


def obs(points, label='chair', track_id=-1):
    return ObjectRecord(label=label, class_id=56, score=0.8, points=points,
                        centroid=np.zeros(3), box=OrientedBox.empty(), track_id=track_id)


#: a chair's seat (0.45 x 0.45 x 0.06 m) and its back rising from the seat's rear edge: they
#: touch along that edge but share too few cells for a view of one to match the other
SEAT = surface([0.0, 0.0, 0.45], (0.45, 0.45, 0.06))
BACK = surface([0.0, 0.25, 0.78], (0.45, 0.05, 0.54), seed=1)


def two_pieces(cfg, first=SEAT, second=BACK, labels=('chair', 'chair'), frames=3):
    """A world where ``first`` was seen (and confirmed) alone in 3 frames, then ``second``
    alone in ``frames`` frames, 20 s later (no track, no view of both): two objects."""
    w = WorldModel(cfg)
    for i in range(3):
        w.update([obs(first, labels[0], track_id=1)], stamp=1.0 + i)
    for i in range(frames):
        w.update([obs(second, labels[1], track_id=2)], stamp=20.0 + i)
    assert len(w) == 2, 'the second piece matched the first by a view: no duplicate to test'
    return w


def test_touching_pieces_fused_at_clean_up():
    w = two_pieces(WorldConfig())
    first, second = w.ids()
    assert w.clean_up() == [second]                 # the one seen in as many frames, higher ID
    assert w.ids() == [first]
    o = w.get(first)
    assert o.n_detections == 6 and o.confirmed and w.objects()[0].track_ids == [1, 2]
    assert o.points[:, 2].max() > 0.95 and o.points[:, 2].min() < 0.45
    ids, _ = w.candidates(o.centroid, 0.05)
    assert ids.tolist() == [first]                  # the index follows the moved centroid
    assert w.clean_up() == []                       # nothing new seen: nothing looked at again


def test_the_piece_seen_in_more_frames_absorbs():
    w = WorldModel(WorldConfig())
    for i in range(3):
        w.update([obs(SEAT, track_id=1)], stamp=1.0 + i)
    for i in range(5):
        w.update([obs(BACK, track_id=2)], stamp=20.0 + i)
    assert len(w) == 2
    assert w.clean_up() == [1]
    assert w.ids() == [2] and w.get(2).n_detections == 8


@pytest.mark.parametrize('case', ['gap', 'too long', 'other label', 'off', 'unconfirmed'])
def test_pieces_kept_apart(case):
    cfg = WorldConfig(fuse_duplicates=case != 'off')
    second, labels, frames = BACK, ('chair', 'chair'), 3
    if case == 'gap':                               # 15 cm behind the seat: another object
        second = surface([0.0, 0.4, 0.78], (0.45, 0.05, 0.54), seed=1)
    elif case == 'too long':                        # each fits 0.55 m, seat and back 0.63 m high
        cfg = WorldConfig(class_max_size={'chair': 0.55})
    elif case == 'other label':
        labels = ('chair', 'couch')
    elif case == 'unconfirmed':
        frames = 2                                  # the back: 2 < confirm_detections
    w = two_pieces(cfg, second=second, labels=labels, frames=frames)
    assert w.clean_up() == [] and len(w) == 2


def test_pieces_seen_apart_in_one_frame_stay_two():
    w = two_pieces(WorldConfig())                   # (no clean-up yet: two objects)
    w.update([obs(SEAT, track_id=1), obs(BACK, track_id=2)], stamp=24.0)
    assert len(w) == 2 and w.get(1).n_detections == 4   # each view went to its own piece
    assert w.clean_up() == [] and len(w) == 2


def test_duplicate_pairs_looks_only_at_objects_seen_since():
    w = two_pieces(WorldConfig(fuse_duplicates=False))
    objs = {o.id: o for o in w._objects.values()}
    assert duplicates.duplicate_pairs(objs, w.index, w.cfg, -math.inf) == [(1, 2)]
    assert duplicates.duplicate_pairs(objs, w.index, w.cfg, 22.0) == [(1, 2)]    # 2 seen at 22
    assert duplicates.duplicate_pairs(objs, w.index, w.cfg, 22.5) == []


def test_three_pieces_become_one():
    w = WorldModel(WorldConfig())
    legs = surface([0.0, 0.0, 0.2], (0.45, 0.45, 0.4), seed=2)
    for t0, piece, tid in ((1.0, SEAT, 1), (20.0, BACK, 2), (40.0, legs, 3)):
        for i in range(3):
            w.update([obs(piece, track_id=tid)], stamp=t0 + i)
    n = len(w)
    removed = w.clean_up()
    assert len(w) == 1 and len(removed) == n - 1


def test_touching_is_a_cell_or_a_neighbour_in_common():
    w = two_pieces(WorldConfig(fuse_duplicates=False))
    seat, back = w._objects[1], w._objects[2]
    assert duplicates.touching(seat, back) and duplicates.touching(back, seat)
    w2 = two_pieces(WorldConfig(fuse_duplicates=False),
                    second=surface([0.0, 0.36, 0.78], (0.45, 0.05, 0.54), seed=1))
    # 8.5 cm behind the seat: at least one empty 5 cm cell between them
    assert not duplicates.touching(w2._objects[1], w2._objects[2])


def test_a_piece_joined_to_a_small_piece_of_the_other_touches():
    """A table's top with a leg apart from it (a 10 cm gap); the second object is a large piece
    below the top's edge (apart from the top and the leg) and a small one just above the top:
    the largest pieces of the two are not one (the contact check of a fusion through a view
    refuses), but the two touch."""
    top = surface([0.0, 0.0, 0.72], (1.4, 0.8, 0.04))
    leg = surface([0.65, 0.35, 0.3], (0.05, 0.05, 0.6), seed=1)
    side = surface([0.72, -0.1, 0.25], (0.04, 0.6, 0.4), seed=2)
    edge = surface([0.2, 0.0, 0.78], (0.06, 0.06, 0.03), seed=3)
    pieces = dict(first=np.concatenate([top, leg]), second=np.concatenate([side, edge]),
                  labels=('dining table', 'dining table'))
    w = two_pieces(WorldConfig(fuse_duplicates=False), **pieces)
    a, b = w._objects[1], w._objects[2]
    assert reid.fusion_refusal(a, b, w.cfg) == 'they do not touch'
    assert duplicates.touching(a, b) and duplicates.refusal(a, b, w.cfg) is None
    w = two_pieces(WorldConfig(), **pieces)
    assert w.clean_up() == [2] and len(w) == 1
