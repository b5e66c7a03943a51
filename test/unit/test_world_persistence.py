"""Saving and loading the world map: exact round trip, clear errors, atomic writes."""

import json
import os

import numpy as np
import pytest

from semantic_mapping.world import MapFormatError, WorldConfig, WorldModel, load_map, save_map
from semantic_mapping.world import persistence
from test_world import box_surface, obs


@pytest.fixture
def world():
    w = WorldModel(WorldConfig(confirm_detections=2))
    a = box_surface([0.0, 0.0, 0.4])
    w.update([obs(a, track_id=3), obs(box_surface([2.0, 1.0, 0.3], seed=1), label='table',
                                      class_id=60, score=0.55)], stamp=1.25)
    w.update([obs(a, label='couch', class_id=57, score=0.9, track_id=4)], stamp=2.5)
    w.update([obs(box_surface([0, 3.0, 0.9], size=(0.4, 0.3, 1.7), seed=2), label='person',
                  class_id=0)], stamp=3.0)
    return w


def _same(a, b):
    assert a.id == b.id and a.label == b.label and a.class_id == b.class_id
    assert a.score == b.score and a.confirmed == b.confirmed and a.dynamic == b.dynamic
    assert (a.first_seen, a.last_seen, a.n_detections) == (b.first_seen, b.last_seen,
                                                           b.n_detections)
    assert a.stamps == b.stamps and a.track_ids == b.track_ids and a.track_id == b.track_id
    assert a.votes == b.votes
    assert b.points.dtype == np.float32
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.centroid, b.centroid)
    np.testing.assert_array_equal(a.box.center, b.box.center)
    np.testing.assert_array_equal(a.box.R, b.box.R)
    np.testing.assert_array_equal(a.box.extent, b.box.extent)


def test_round_trip_is_exact(world, tmp_path):
    path = str(tmp_path / 'map')
    saved = world.objects()
    save_map(path, saved, frame_id='map', next_id=world.next_id)
    assert sorted(os.listdir(path)) == ['object_1.ply', 'object_2.ply', 'object_3.ply',
                                        'objects.json']
    doc = json.load(open(os.path.join(path, 'objects.json')))
    entry = doc['objects'][0]
    for key in ('id', 'label', 'score', 'centroid', 'box', 'n_detections', 'first_seen',
                'last_seen', 'confirmed', 'dynamic', 'label_votes', 'cloud'):
        assert key in entry
    assert set(entry['box']) == {'center', 'R', 'extent'}
    loaded = load_map(path)
    assert len(loaded) == len(saved)
    for a, b in zip(saved, loaded):
        _same(a, b)

    # into a new model: same objects, IDs unique afterwards
    w2 = WorldModel(WorldConfig(confirm_detections=2))
    assert w2.load(loaded, replace=True, next_id=doc['next_id']) == [1, 2, 3]
    for a, b in zip(saved, w2.objects()):
        _same(a, b)
    r = w2.update([obs(box_surface([9.0, 9.0, 0.4]))], stamp=4.0)
    assert r.inserted == [4]
    # adding the same map again gives the clashing objects new IDs
    assert w2.load(loaded, replace=False) == [5, 6, 7]
    assert len(w2) == 7 and len(set(w2.ids())) == 7
    # loaded objects are re-identified like any other
    r = w2.update([obs(box_surface([2.0, 1.0, 0.3], seed=4), label='table')], stamp=5.0)
    assert r.merged and r.merged[0] in (2, 6)


def test_ply_readable_by_open3d(world, tmp_path):
    import open3d as o3d
    path = str(tmp_path / 'map')
    save_map(path, world.objects())
    pc = o3d.io.read_point_cloud(os.path.join(path, 'object_1.ply'))
    np.testing.assert_allclose(np.asarray(pc.points), world.get(1).points, atol=1e-6)
    # and ours reads Open3D's (ascii too)
    o3d.io.write_point_cloud(str(tmp_path / 'o3d.ply'), pc, write_ascii=True)
    np.testing.assert_allclose(persistence.read_ply(str(tmp_path / 'o3d.ply')),
                               world.get(1).points, atol=1e-5)


def _saved(world, tmp_path):
    path = str(tmp_path / 'map')
    save_map(path, world.objects(), next_id=world.next_id)
    return path


def test_missing_map_is_a_clear_error(tmp_path):
    with pytest.raises(MapFormatError, match='no map at'):
        load_map(str(tmp_path / 'nothing'))


@pytest.mark.parametrize('damage,match', [
    (lambda p: open(os.path.join(p, 'objects.json'), 'w').write('{"format": '), 'not valid JSON'),
    (lambda p: os.remove(os.path.join(p, 'object_2.ply')), 'cannot read'),
    (lambda p: open(os.path.join(p, 'object_1.ply'), 'r+b').truncate(300), 'truncated'),
    (lambda p: open(os.path.join(p, 'object_1.ply'), 'wb').write(b'garbage'), 'not a PLY'),
    (lambda p: json.dump({'format': 'other'}, open(os.path.join(p, 'objects.json'), 'w')),
     'not a semantic_mapping map'),
])
def test_corrupted_map_gives_clear_error_and_keeps_model(world, tmp_path, damage, match):
    path = _saved(world, tmp_path)
    damage(path)
    before = world.objects()
    with pytest.raises(MapFormatError, match=match):
        world.load(load_map(path), replace=True)
    after = world.objects()
    assert len(after) == len(before)
    for a, b in zip(before, after):
        _same(a, b)


def test_bad_entries_are_named(world, tmp_path):
    path = _saved(world, tmp_path)
    index = os.path.join(path, 'objects.json')
    doc = json.load(open(index))
    doc['objects'][1]['score'] = 'high'
    json.dump(doc, open(index, 'w'))
    with pytest.raises(MapFormatError, match="object 2: 'score' must be a finite number"):
        load_map(path)
    doc['objects'][1]['score'] = 0.5
    doc['objects'][1]['cloud'] = '../../etc/passwd'
    json.dump(doc, open(index, 'w'))
    with pytest.raises(MapFormatError, match='cloud must be a file name'):
        load_map(path)


def test_failed_save_keeps_previous_map(world, tmp_path, monkeypatch):
    path = _saved(world, tmp_path)
    os.makedirs(os.path.join(path, 'kitchen'))               # another map inside: kept
    world.remove([1])
    calls = []

    def failing(p, pts):
        calls.append(p)
        if len(calls) == 2:
            raise OSError(28, 'No space left on device')
        real(p, pts)
    real = persistence.write_ply
    monkeypatch.setattr(persistence, 'write_ply', failing)
    with pytest.raises(OSError):
        save_map(path, world.objects())
    monkeypatch.undo()
    assert [o.id for o in load_map(path)] == [1, 2, 3]       # the old map, complete
    assert not os.path.exists(str(tmp_path / '.map.saving'))
    save_map(path, world.objects())
    assert [o.id for o in load_map(path)] == [2, 3]
    assert os.path.isdir(os.path.join(path, 'kitchen'))
    assert not os.path.exists(os.path.join(path, 'object_1.ply'))


def test_crash_between_renames_is_recovered(world, tmp_path):
    path = _saved(world, tmp_path)
    os.makedirs(os.path.join(path, 'kitchen'))
    tmp, old = persistence.staging_paths(path)
    # crash after "map -> .map.old", before ".map.saving -> map", new map complete
    save_map(str(tmp_path / 'staging'), world.objects()[:1])
    os.rename(path, old)
    os.rename(str(tmp_path / 'staging'), tmp)
    assert [o.id for o in load_map(path)] == [1]             # the new map is installed
    assert os.path.isdir(os.path.join(path, 'kitchen'))
    assert not os.path.exists(old) and not os.path.exists(tmp)
    # crash before the new map was complete: the old one comes back
    os.rename(path, old)
    os.makedirs(tmp)
    assert [o.id for o in load_map(path)] == [1]
    assert not os.path.exists(old) and not os.path.exists(tmp)


def test_objects_seen_apart_stay_apart_through_save_and_load(tmp_path):
    """``apart`` (seen as separate detections in one frame) is saved; maps saved before it
    existed load with none; loading a map beside another renumbers the IDs it names."""
    w = WorldModel(WorldConfig())
    for t in (1.0, 2.0):
        w.update([obs(box_surface([0.0, 0.0, 0.4])), obs(box_surface([0.7, 0.0, 0.4], seed=1))],
                 stamp=t)
    assert [o.apart for o in w.objects()] == [{2}, {1}]
    path = str(tmp_path / 'map')
    save_map(path, w.objects(), next_id=w.next_id)
    assert [o.apart for o in load_map(path)] == [{2}, {1}]
    w2 = WorldModel(WorldConfig())
    w2.load(load_map(path), replace=True)
    assert w2.load(load_map(path), replace=False) == [3, 4]
    assert [o.apart for o in w2.objects()] == [{2}, {1}, {4}, {3}]
    # a map without the field (saved before it existed) still loads
    doc = json.load(open(os.path.join(path, 'objects.json')))
    for entry in doc['objects']:
        del entry['apart']
    json.dump(doc, open(os.path.join(path, 'objects.json'), 'w'))
    assert [o.apart for o in load_map(path)] == [set(), set()]
    # and a garbled one is named
    doc['objects'][0]['apart'] = ['two']
    json.dump(doc, open(os.path.join(path, 'objects.json'), 'w'))
    with pytest.raises(MapFormatError, match='apart'):
        load_map(path)
