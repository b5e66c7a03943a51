"""The checks behind the fault and load tests (test/support/reliability.py), on made-up call
records, maps and logs: they must report what they are meant to catch."""

import math
import threading
import time

import numpy as np
import pytest

from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel, save_map
from support import reliability, testing
from support.world_client import summary


def _calls(index, *calls):
    return {'index': index, 'calls': [dict(c) for c in calls]}


def test_a_removed_id_in_a_later_answer_is_reported():
    results = [
        _calls(0, {'op': 'remove', 't0': 1.0, 't1': 1.1, 'removed': [7], 'not_found': []}),
        _calls(1, {'op': 'get_all', 't0': 1.05, 't1': 1.2, 'ids': [7, 8]},   # started before
               {'op': 'query', 't0': 1.3, 't1': 1.4, 'ids': [8, 7]}),        # started after
    ]
    problems = reliability.load_problems(results)
    assert len(problems) == 1 and 'client 1: query' in problems[0] and '[7]' in problems[0]


def test_clean_up_removals_count_and_double_removals_are_reported():
    results = [
        _calls(0, {'op': 'clean_up', 't0': 0.0, 't1': 0.1, 'removed': [3]}),
        _calls(1, {'op': 'remove', 't0': 0.2, 't1': 0.3, 'removed': [3]},
               {'op': 'get_all', 't0': 0.5, 't1': 0.6, 'ids': [3]}),
    ]
    problems = reliability.load_problems(results)
    assert any('removed twice' in p for p in problems)
    assert any('get_all' in p and '[3]' in p for p in problems)
    assert reliability.removed_ids(results) == [3]


def test_failed_calls_are_reported_and_counted():
    results = [_calls(0, {'op': 'query', 't0': 0.0, 't1': 0.002, 'ids': []},
                      {'op': 'query', 't0': 0.01, 't1': 0.05, 'error': 'ServiceException()'})]
    assert reliability.load_problems(results) == [
        'client 0: query failed: ServiceException()']
    table = reliability.latency_table(results)
    assert table['query']['calls'] == 2 and table['query']['failed'] == 1
    assert math.isclose(table['query']['p50_ms'], 2.0, rel_tol=1e-6)
    assert math.isclose(table['all']['max_ms'], 40.0, rel_tol=1e-6)


def test_percentile_nearest_rank():
    values = list(range(1, 101))
    assert reliability.percentile(values, 50) == 50
    assert reliability.percentile(values, 99) == 99
    assert reliability.percentile(values, 100) == 100
    assert math.isnan(reliability.percentile([], 50))


def test_fused_into_needs_label_place_age_and_detections():
    gone = {'label': 'chair', 'n_detections': 5, 'first_seen': 10.0, 'centroid': (0, 0, 0)}
    keep = {'label': 'chair', 'n_detections': 9, 'first_seen': 8.0, 'centroid': (0.3, 0, 0)}
    assert reliability.fused_into(gone, {4: keep}) == 4
    assert reliability.fused_into(gone, {4: dict(keep, label='table')}) is None
    assert reliability.fused_into(gone, {4: dict(keep, centroid=(2.0, 0, 0))}) is None
    assert reliability.fused_into(gone, {4: dict(keep, first_seen=12.0)}) is None
    assert reliability.fused_into(gone, {4: dict(keep, n_detections=4)}) is None


def test_log_problems_finds_tracebacks_but_not_the_clients_or_the_master(tmp_path):
    (tmp_path / 'world_1.out').write_text(
        'ok line\nException in thread Thread-5:\nTraceback (most recent call last):\n'
        '  File "x.py", line 1, in run\n    r.sleep()\nValueError: boom\nafter\n')
    (tmp_path / 'load_client_0.out').write_text('Traceback (most recent call last):\n')
    (tmp_path / 'master.log').write_text('Traceback (most recent call last):\n')
    (tmp_path / 'mapping-2.log').write_text('[WARN] frame dropped: no transform\n')
    found = reliability.log_problems(str(tmp_path))
    assert len(found) == 1
    assert found[0].startswith('world_1.out:') and 'ValueError: boom' in found[0]
    assert 'after' not in found[0]
    assert reliability.log_problems(str(tmp_path), ignore=['Exception in thread']) != found


def test_lost_objects_tells_lost_from_fused():
    chair = {'label': 'chair', 'n_detections': 5, 'first_seen': 10.0, 'centroid': (0, 0, 0),
             'confirmed': True}
    before = {1: chair, 2: dict(chair, centroid=(5.0, 0, 0)), 3: dict(chair, confirmed=False),
              4: chair}
    after = {4: dict(chair, n_detections=12, first_seen=9.0, centroid=(0.2, 0, 0))}
    # 1 may have been fused into 4; nothing near 2; 3 was never confirmed; 4 is still there
    assert reliability.lost_objects(before, after) == ([2], [1])


def _saved_map(path, n):
    model = WorldModel(WorldConfig())
    for i in range(n):
        pts = testing.box_surface((2.0 * i, 0.0, 0.5), (0.5, 0.5, 1.0))
        model.update([ObjectRecord(label='chair', class_id=56, score=0.9, points=pts,
                                   centroid=pts.mean(axis=0).astype(np.float64),
                                   box=OrientedBox.empty(), stamp=1.0 + i)], 1.0 + i)
    save_map(path, model.objects(), next_id=model.next_id)
    return model


def test_saved_snapshot_summarizes_like_the_service(tmp_path):
    model = _saved_map(str(tmp_path / 'm'), 3)
    snap = reliability.saved_snapshot(str(tmp_path / 'm'))
    assert sorted(snap) == sorted(o.id for o in model.objects())
    for o in model.objects():
        s = snap[o.id]
        assert s == summary(o)
        assert s['label'] == 'chair' and s['first_seen'] == pytest.approx(o.first_seen)
        assert all(isinstance(v, float) for v in s['centroid'])
        assert np.allclose(s['centroid'], o.centroid)


def test_wait_for_autosave_sees_a_new_save_and_times_out_without_one(tmp_path):
    path = str(tmp_path / 'm')
    assert reliability.autosave_marker(path) is None
    _saved_map(path, 1)
    marker = reliability.autosave_marker(path)
    assert marker is not None
    with pytest.raises(TimeoutError):
        reliability.wait_for_autosave(path, marker, 0.2)
    saver = threading.Timer(0.3, _saved_map, (path, 2))
    saver.start()
    t0 = time.monotonic()
    reliability.wait_for_autosave(path, marker, 10.0)
    saver.join()
    assert time.monotonic() - t0 >= 0.25
    assert reliability.autosave_marker(path) != marker
    assert len(reliability.saved_snapshot(path)) == 2
