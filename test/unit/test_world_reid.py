"""Re-identification of partial views (WorldConfig dice_mode local, track_gap, fuse_fragments):
the cases that fragmented chairs on the simulated lab scene."""

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel
from support import testing


def surface(center, size=(0.5, 0.5, 0.9), step=0.03):
    """Points on the faces of an axis-aligned box (a voxelized scan of a chair-sized object)."""
    return testing.box_surface(center, size, step)


def obs(points, label='chair', track_id=-1, score=0.9):
    return ObjectRecord(label=label, class_id=56, score=score, points=np.asarray(points, np.float32),
                        centroid=np.zeros(3), box=OrientedBox.empty(), track_id=track_id)


FULL = surface([0.0, 0.0, 0.45])
#: one face seen from the -x side: a small part of the reconstructed object
FACE = FULL[FULL[:, 0] < -0.24]
#: a quarter of that face (a view cut by the image border)
PART = FACE[(FACE[:, 1] < 0.0) & (FACE[:, 2] < 0.45)]
#: the +x face: shares no cell with the -x face
BACK = FULL[FULL[:, 0] > 0.24]
#: a view from above: both faces and the top that joins them
ABOVE = FULL[(FULL[:, 0] < -0.24) | (FULL[:, 0] > 0.24) | (FULL[:, 2] > 0.88)]


def test_partial_view_of_a_large_object_merges_with_the_local_dice():
    assert occupancy.dice(FULL, PART, 0.05) < 0.2     # the thesis' Dice refuses it
    thesis = WorldModel(WorldConfig(dice_mode='global', track_gap=0.0, fuse_fragments=False))
    thesis.update([obs(FULL)], stamp=0.0)
    assert thesis.update([obs(PART)], stamp=1.0).inserted and len(thesis) == 2
    w = WorldModel(WorldConfig())
    w.update([obs(FULL)], stamp=0.0)
    r = w.update([obs(PART)], stamp=1.0)
    assert r.merged == [1] and len(w) == 1


def test_neighbouring_object_of_the_same_label_stays_separate():
    w = WorldModel(WorldConfig())
    w.update([obs(FULL)], stamp=0.0)
    other = surface([0.62, 0.0, 0.45])                 # 12 cm gap between the two boxes
    r = w.update([obs(other[other[:, 0] < 0.40])], stamp=1.0)
    assert r.inserted and len(w) == 2


def test_the_track_id_carries_a_view_that_shares_no_cells():
    w = WorldModel(WorldConfig())
    w.update([obs(FACE, track_id=7)], stamp=0.0)
    r = w.update([obs(BACK, track_id=7)], stamp=0.5)   # the tracker followed it in the image
    assert r.merged == [1] and len(w) == 1
    # another track, or the same track seen too long ago, or another label: a new object
    for kw, t in (({'track_id': 8}, 1.0), ({'track_id': 7}, 10.0),
                  ({'track_id': 7, 'label': 'couch'}, 1.0)):
        w = WorldModel(WorldConfig())
        w.update([obs(FACE, track_id=7)], stamp=0.0)
        assert w.update([obs(BACK, **kw)], stamp=t).inserted and len(w) == 2
    off = WorldModel(WorldConfig(track_gap=0.0))
    off.update([obs(FACE, track_id=7)], stamp=0.0)
    assert off.update([obs(BACK, track_id=7)], stamp=0.5).inserted


def test_a_track_id_that_jumped_to_a_neighbour_in_view_makes_a_second_object():
    # chair A seen alone with track 7; then chair B comes into view beside it, the tracker
    # moves track 7 onto B and gives A a new track: both views claim A's object, only A's
    # lies on it, so B is a new object (and stays one)
    b_full = surface([0.62, 0.0, 0.45])
    w = WorldModel(WorldConfig())
    w.update([obs(FACE, track_id=7)], stamp=0.0)
    r = w.update([obs(b_full, track_id=7), obs(FACE, track_id=8)], stamp=0.1)
    assert r.assigned[1] == 1 and r.inserted == [r.assigned[0]] and len(w) == 2
    r = w.update([obs(b_full, track_id=7), obs(FACE, track_id=8)], stamp=0.2)
    assert r.assigned == [2, 1] and not r.inserted and len(w) == 2
    # two masks of one object in one frame that both lie on it still merge together
    w = WorldModel(WorldConfig())
    w.update([obs(FULL, track_id=7)], stamp=0.0)
    r = w.update([obs(FACE, track_id=7), obs(BACK, track_id=9)], stamp=0.1)
    assert r.assigned == [1, 1] and len(w) == 1


def test_a_view_matching_two_fragments_fuses_them():
    w = WorldModel(WorldConfig())
    w.update([obs(FACE, track_id=1)], stamp=0.0)
    w.update([obs(BACK, track_id=2)], stamp=1.0)
    assert len(w) == 2
    r = w.update([obs(ABOVE, track_id=3)], stamp=2.0)  # sees both sides at once
    assert len(w) == 1 and len(r.fused) == 1
    (o,) = w.get_all()
    assert r.assigned == [o.id] and o.n_detections == 3
    assert set(w.objects()[0].track_ids) == {1, 2, 3}
    keys = occupancy.voxel_keys(o.points, 0.05)
    assert occupancy.contains(keys, occupancy.voxel_keys(FACE, 0.05)).mean() > 0.9
    assert occupancy.contains(keys, occupancy.voxel_keys(BACK, 0.05)).mean() > 0.9
    thesis = WorldModel(WorldConfig(fuse_fragments=False))
    thesis.update([obs(FACE, track_id=1)], stamp=0.0)
    thesis.update([obs(BACK, track_id=2)], stamp=1.0)
    thesis.update([obs(ABOVE, track_id=3)], stamp=2.0)
    assert len(thesis) == 2


def test_reported_cloud_leaves_out_rarely_seen_cells_beside_the_surface():
    plane = np.stack(np.meshgrid(np.arange(0, 0.6, 0.02), np.arange(0, 0.6, 0.02),
                                 indexing='ij'), -1).reshape(-1, 2)
    surface = np.column_stack([plane, np.full(len(plane), 0.51)]).astype(np.float32)
    w = WorldModel(WorldConfig())
    off = WorldModel(WorldConfig(support_ratio=0.0))
    for i in range(20):
        view = surface.copy()
        if i == 7:      # one noisy frame: a patch a cell above the surface
            patch = surface[(surface[:, 0] < 0.2) & (surface[:, 1] < 0.2)]
            view = np.concatenate([view, patch + [0, 0, 0.06]])
        for m in (w, off):
            m.update([obs(view, track_id=1)], stamp=0.1 * i)
    (o,) = w.get_all()
    (o_all,) = off.get_all()
    assert o_all.points[:, 2].max() > 0.55                      # stored and, off, reported
    assert o.points[:, 2].max() < 0.55                          # the stray cell is left out
    assert len(o.points) >= len(surface) * 0.9
    saved = w.objects()[0]                                      # saved maps report the same
    assert saved.points.shape == o.points.shape
