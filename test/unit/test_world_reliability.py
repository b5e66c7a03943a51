"""World model and map files under bad input (issue 8): bad observations and service
arguments leave the map unchanged, save/load paths are confined to the map directory, loading
executes nothing from the files, and a save killed at any moment leaves the old or the new map,
complete."""

import io
import json
import math
import os
import pickle
import signal
import time

import numpy as np
import pytest

from semantic_mapping.types import OrientedBox
from semantic_mapping.world import (MapFormatError, MapPathError, WorldConfig, WorldModel,
                                    load_map, read_map, resolve_map_path, save_map)
from semantic_mapping.world import MappedObject
from semantic_mapping.world.persistence import map_exists, staging_paths
from test_world import box_surface, obs

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ODD_LABELS = ['stuhl-ä', 'тумба 椅子 🪑', 'say "hi"', "it's", 'two\nlines', 'tab\there',
              'back\\slash', '{"json": [1]}', '!!python/object:os.system', 'x' * 10000]


@pytest.fixture
def world():
    w = WorldModel(WorldConfig(confirm_detections=2))
    w.update([obs(box_surface([0.0, 0.0, 0.4]), track_id=3),
              obs(box_surface([2.0, 1.0, 0.3], seed=1), label='table', class_id=60)], stamp=1.0)
    w.update([obs(box_surface([0.0, 0.0, 0.4], seed=3), track_id=3)], stamp=2.0)
    return w


def state(world):
    """Everything observable about the map, for 'unchanged' checks."""
    return [(o.id, o.label, o.score, o.n_detections, o.confirmed, o.points.tobytes(),
             o.box.center.tobytes(), o.box.extent.tobytes()) for o in world.objects()] + \
        [world.next_id, world.clock]


# ------------------------------------------------------------------------- bad observations

def test_bad_observations_are_refused_with_the_reason_and_the_map_is_unchanged(world):
    before = state(world)
    good = box_surface([0.0, 0.0, 0.4])
    nan = np.full((500, 3), np.nan, np.float32)
    inf_score = obs(good, score=float('inf'))
    bad = [obs(nan), obs(np.zeros((0, 3))), obs(good, score=float('nan')), inf_score,
           obs(good, label=''), obs(np.zeros((7, 4))), obs(good, label='bad\udcff'),
           obs(good, label=b'bytes')]
    r = world.update(bad, stamp=3.0)
    assert r.assigned == [None] * len(bad) and not (r.inserted or r.merged)
    text = ' | '.join(r.rejected)
    assert len(r.rejected) == len(bad)
    assert 'fewer than cleaning.min_points' in text
    assert 'score nan is not a finite number' in text and 'score inf' in text
    assert 'without a label' in text and 'shape (N, 3)' in text
    assert text.count('not a UTF-8 encodable string') == 2
    assert state(world)[:-1] == before[:-1]          # only the data clock moved


def test_huge_cloud_is_refused_before_any_work():
    world = WorldModel(WorldConfig(max_observation_points=1000))
    big = np.random.default_rng(0).uniform(0, 1, (5000, 3)).astype(np.float32)
    t0 = time.process_time()
    r = world.update([obs(big)], stamp=1.0)
    assert time.process_time() - t0 < 0.5
    assert len(world) == 0
    assert 'more than max_observation_points=1000' in r.rejected[0]


def test_nan_rows_are_dropped_and_the_map_stays_finite(world):
    pts = box_surface([5.0, 0.0, 0.4]).copy()
    pts[::3] = np.nan
    pts[1::7, 2] = np.inf
    r = world.update([obs(pts)], stamp=3.0)
    assert len(r.inserted) == 1
    o = world.get(r.inserted[0])
    assert np.isfinite(o.points).all() and np.isfinite(o.centroid).all()
    assert np.isfinite(o.box.center).all() and np.isfinite(o.box.extent).all()


def test_odd_labels_are_data_everywhere(world, tmp_path):
    recs = [obs(box_surface([3.0 + 2 * i, 5.0, 0.4], seed=i), label=lab)
            for i, lab in enumerate(ODD_LABELS)]
    world.update(recs, stamp=3.0)
    for lab in ODD_LABELS:
        found = world.query([0, 0, 0], math.inf, label=lab)
        assert [o.label for o in found] == [lab]
    save_map(str(tmp_path / 'm'), world.objects(), next_id=world.next_id)
    back = {o.label for o in load_map(str(tmp_path / 'm'))}
    assert set(ODD_LABELS) <= back
    from semantic_mapping.ros import markers          # RViz text and colours
    from semantic_mapping.ros.conversions import make_header, object_to_msg
    objs = world.get_all()
    texts = [m.text for m in markers.marker_array(objs, [], make_header(1.0, 'map')).markers
             if m.text]
    for lab in ODD_LABELS:
        assert any(t.startswith(lab + ' #') for t in texts)
    for o in objs:                                     # and the service messages serialize
        object_to_msg(o, True).serialize(io.BytesIO())


# --------------------------------------------------------------------- service arguments

@pytest.mark.parametrize('radius', [float('nan'), -1.0, 0.0, -math.inf])
def test_query_refuses_bad_radius(world, radius):
    with pytest.raises(ValueError, match='radius must be a positive number'):
        world.query([0, 0, 0], radius)


@pytest.mark.parametrize('center', [[np.nan, 0, 0], [0, math.inf, 0], [0, 0]])
def test_query_refuses_bad_center(world, center):
    with pytest.raises(ValueError, match='center must be 3 finite numbers'):
        world.query(center, 1.0)


def test_query_huge_radius_returns_everything_nearest_first(world):
    for r in (1e300, math.inf):
        found = world.query([2.0, 1.0, 0.3], r)
        assert [o.label for o in found] == ['table', 'chair']


def test_remove_100000_ids_with_duplicates_and_unknowns(world):
    ids = list(range(1, 100001)) + [1, 1, 2]
    t0 = time.process_time()
    removed, not_found = world.remove(ids)
    assert time.process_time() - t0 < 2.0
    assert removed == [1, 2] and len(not_found) == 99998 and not_found[0] == 3
    assert len(world) == 0
    assert world.remove([1, 1]) == ([], [1])


# --------------------------------------------------------------------- path confinement

def test_paths_are_confined_to_the_map_dir(tmp_path):
    maps = tmp_path / 'maps'
    (maps / 'kitchen').mkdir(parents=True)
    (tmp_path / 'secret').mkdir()
    os.symlink(str(tmp_path / 'secret'), str(maps / 'escape'))
    os.symlink(str(maps / 'kitchen'), str(maps / 'alias'))
    root = os.path.realpath(str(maps))
    assert resolve_map_path(str(maps), '') == root
    assert resolve_map_path(str(maps), 'kitchen') == os.path.join(root, 'kitchen')
    assert resolve_map_path(str(maps), 'new/sub') == os.path.join(root, 'new', 'sub')
    assert resolve_map_path(str(maps), 'alias') == os.path.join(root, 'kitchen')
    assert resolve_map_path(str(maps), 'kitchen/../other') == os.path.join(root, 'other')
    assert resolve_map_path(str(maps), os.path.join(root, 'kitchen')) == \
        os.path.join(root, 'kitchen')                         # absolute, but inside
    for bad in ('..', '../secret', 'kitchen/../../secret', '/etc', '/tmp', 'escape',
                'escape/inner', str(tmp_path / 'secret'), str(maps) + '_sibling'):
        with pytest.raises(MapPathError, match='outside ~map_dir'):
            resolve_map_path(str(maps), bad)
    with pytest.raises(MapPathError, match='NUL byte'):
        resolve_map_path(str(maps), 'a\0b')
    with pytest.raises(MapPathError, match='no map_dir is configured'):
        resolve_map_path('', 'kitchen')


def test_paths_outside_only_when_explicitly_allowed(tmp_path):
    maps = tmp_path / 'maps'
    maps.mkdir()
    (tmp_path / 'secret').mkdir()
    os.symlink(str(tmp_path / 'secret'), str(maps / 'escape'))
    secret = os.path.realpath(str(tmp_path / 'secret'))
    assert resolve_map_path(str(maps), '../secret', allow_outside=True) == secret
    assert resolve_map_path(str(maps), 'escape', allow_outside=True) == secret
    assert resolve_map_path(str(maps), secret, allow_outside=True) == secret
    assert resolve_map_path('', secret, allow_outside=True) == secret
    with pytest.raises(MapPathError, match='no map_dir'):
        resolve_map_path('', 'relative', allow_outside=True)
    assert WorldConfig().allow_paths_outside_map_dir is False


# ------------------------------------------------------------------ files: executes nothing

def _saved(world, tmp_path):
    path = str(tmp_path / 'map')
    save_map(path, world.objects(), next_id=world.next_id)
    return path


class _Payload:
    """Unpickling this would create the file ``marker``."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, 'w'))


def test_loading_executes_nothing_from_the_files(world, tmp_path):
    path = _saved(world, tmp_path)
    marker = str(tmp_path / 'pwned')
    index = os.path.join(path, 'objects.json')
    doc = json.load(open(index))
    code = "__import__('os').system('touch %s')" % marker
    doc['objects'][0]['label'] = code
    doc['objects'][0]['label_votes'] = {code: doc['objects'][0]['label_votes']['chair']}
    doc['frame_id'] = "eval('1+1')"
    json.dump(doc, open(index, 'w'))
    saved = read_map(path)                       # strings stay strings
    assert saved.objects[0].label == code and saved.frame_id == "eval('1+1')"
    assert not os.path.exists(marker)
    # a pickle where the JSON index or a PLY cloud belongs is refused, never unpickled
    pickle.dump(_Payload(marker), open(os.path.join(path, 'object_1.ply'), 'wb'))
    with pytest.raises(MapFormatError, match='not a PLY'):
        read_map(path)
    pickle.dump(_Payload(marker), open(index, 'wb'))
    with pytest.raises(MapFormatError):
        read_map(path)
    assert not os.path.exists(marker)


def _damage_json(path, fn):
    index = os.path.join(path, 'objects.json')
    doc = json.load(open(index))
    fn(doc)
    with open(index, 'w') as f:
        json.dump(doc, f)


@pytest.mark.parametrize('damage,match', [
    (lambda d: d['objects'][0].__setitem__('track_ids', ['x']), 'track_ids must hold only'),
    (lambda d: d['objects'][0].__setitem__('stamps', [{}]), 'stamps must hold only'),
    (lambda d: d['objects'][0].__setitem__('box', [1, 2, 3]), "'box' has the wrong type"),
    (lambda d: d['objects'][0]['box'].__setitem__('R', [[1, 0], [0, 1]]), 'box.R must be'),
    (lambda d: d['objects'][0].__setitem__('label_votes', []), "'label_votes' has the wrong"),
    (lambda d: d['objects'][0].__setitem__('id', '1'), "'id' must be an integer"),
    (lambda d: d['objects'][0].__setitem__('n_points', 3), 'inconsistent'),
    (lambda d: d.__setitem__('objects', {'a': 1}), "'objects' has the wrong type"),
    (lambda d: d.__setitem__('next_id', 'many'), "'next_id' must be an integer"),
    (lambda d: d['objects'].append(d['objects'][0]), 'not unique'),
    (lambda d: d['objects'][0].__setitem__('cloud', '/etc/passwd'), 'cloud must be a file'),
    (lambda d: d['objects'][0].__setitem__('score', float('nan')), 'finite number'),
])
def test_wrong_types_in_json_are_named(world, tmp_path, damage, match):
    path = _saved(world, tmp_path)
    _damage_json(path, damage)
    with pytest.raises(MapFormatError, match=match):
        read_map(path)


def test_truncated_deep_or_nan_files_are_refused(world, tmp_path):
    path = _saved(world, tmp_path)
    index = os.path.join(path, 'objects.json')
    text = open(index).read()
    for cut in (1, len(text) // 3, len(text) - 2):
        open(index, 'w').write(text[:cut])
        with pytest.raises(MapFormatError, match='not valid JSON'):
            read_map(path)
    open(index, 'w').write('[' * 100000 + ']' * 100000)
    with pytest.raises(MapFormatError):
        read_map(path)
    open(index, 'w').write(text)
    ply = os.path.join(path, 'object_1.ply')
    data = open(ply, 'rb').read()
    head = data.index(b'end_header\n') + len(b'end_header\n')
    body = np.frombuffer(data[head:], '<f4').copy()
    body[4] = np.nan
    open(ply, 'wb').write(data[:head] + body.tobytes())
    with pytest.raises(MapFormatError, match='non-finite'):
        read_map(path)
    open(ply, 'wb').write(data[:head] + data[head:head + 10])
    with pytest.raises(MapFormatError, match='truncated'):
        read_map(path)
    open(ply, 'wb').write(data.replace(b'element vertex', b'element vertex 99999999999 x'))
    with pytest.raises(MapFormatError):
        read_map(path)


def test_a_read_only_place_fails_cleanly_and_keeps_the_old_map(world, tmp_path):
    with pytest.raises(OSError):
        save_map('/proc/semantic_mapping_test_map', world.objects())   # read-only for root too
    path = _saved(world, tmp_path)
    if os.geteuid() != 0:          # permissions do not stop root
        os.chmod(str(tmp_path), 0o555)
        try:
            with pytest.raises(OSError):
                save_map(path, world.objects()[:1])
        finally:
            os.chmod(str(tmp_path), 0o755)
    assert len(load_map(path)) == 2
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    with pytest.raises(OSError):
        save_map(str(blocker / 'map'), world.objects())
    with pytest.raises(NotADirectoryError):
        save_map(str(blocker), world.objects())
    assert blocker.read_text() == 'not a directory'


# ------------------------------------------------------------------ crash during a save

def _saver(path, label, n):
    # a forked child saving a map of n objects over and over; returns (pid, pipe of 's' per save)
    pts = np.random.default_rng(0).uniform(0, 1, (1000, 3)).astype(np.float32)
    objs = [MappedObject(id=i + 1, points=pts, centroid=pts.mean(0).astype(float),
                         box=OrientedBox(np.zeros(3), np.eye(3), np.ones(3)), votes={},
                         label=label) for i in range(n)]
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                          # the child: never returns into pytest
        try:
            os.close(r)
            while True:
                save_map(path, objs, next_id=n + 1)
                os.write(w, b's')
        finally:
            os._exit(1)
    os.close(w)
    return pid, r


def test_sigkill_during_save_leaves_the_old_or_the_new_map_complete(world, tmp_path):
    path = str(tmp_path / 'map')
    save_map(path, world.objects(), next_id=world.next_id)   # the first map: 2 objects
    rng = np.random.default_rng(0)
    n_new = 40
    previous = ({'chair', 'table'}, 2)
    outcomes = []
    for trial in range(10):
        t0 = time.perf_counter()
        pid, pipe = _saver(path, 'new%d' % trial, n_new)
        try:
            if trial % 2:     # let one save finish, then kill somewhere in the next one
                assert os.read(pipe, 1) == b's'
            took = max(time.perf_counter() - t0, 0.02)
            time.sleep(float(rng.uniform(0.0, took)))
        finally:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(pipe)
        saved = read_map(path)            # finishes or undoes the interrupted swap
        got = ({o.label for o in saved.objects}, len(saved.objects))
        new = ({'new%d' % trial}, n_new)
        assert got in (previous, new), (trial, got, previous)
        if trial % 2:
            assert got == new             # a save had finished before the kill
        assert saved.next_id == max(o.id for o in saved.objects) + 1
        if got == new:
            assert all(o.points.shape == (1000, 3) for o in saved.objects)
        leftovers = [e for e in os.listdir(str(tmp_path)) if e.startswith('.map.')]
        assert leftovers == [], leftovers
        outcomes.append(got == new)
        previous = got
    assert not all(outcomes)              # some kills did interrupt a save


def test_a_map_killed_between_the_renames_is_found_at_start_up(world, tmp_path):
    # the world node's start-up asks map_exists (F's finding: it used to look for objects.json
    # first, found none, started empty and its next autosave replaced the recovered map)
    path = str(tmp_path / 'map')
    save_map(path, world.objects(), next_id=world.next_id)
    tmp, old = staging_paths(path)
    os.rename(path, old)                   # killed after the first rename, new map unfinished
    os.makedirs(tmp)
    assert not os.path.exists(path)
    assert map_exists(path)
    assert [o.id for o in load_map(path)] == [1, 2]
    assert not os.path.exists(old) and not os.path.exists(tmp)
    assert not map_exists(str(tmp_path / 'nothing'))
