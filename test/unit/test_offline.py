"""offline_mapper core (semantic_mapping.ros.offline): a simulator bag mapped without a master,
with the nodes' per-frame code: the objects the simulator's ground truth has, where it has
them; the same map from the same bag, byte for byte; a timing summary with the run's numbers."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import SimSource
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.ros.bag_writer import record_frames
from semantic_mapping.ros.offline import OfflineMapper, StampPairer
from semantic_mapping.sim.coco import INSTANCE_FACTOR
from semantic_mapping.sim.simulator import SimConfig
from semantic_mapping.types import OrientedBox
from semantic_mapping.world import WorldConfig, load_map

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
SMALL = dict(width=320, height=240, fx=307.5, fy=307.5, cx=159.5, cy=119.5, rate=10.0)


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    """The bag (15 frames of the lab scene at 320x240, 10 Hz), its scene and, per instance
    value, the pixel count of the instance in each frame that shows it (from the simulator's
    instance images, the ground truth the ground-truth backend reads)."""
    path = str(tmp_path_factory.mktemp('offline') / 'lab.bag')
    src = SimSource(CameraConfig(sim=SimConfig(**SMALL)), seconds=1.5)
    record_frames(src, path, len(src))
    pixels = {}
    for i in range(len(src)):
        values, counts = np.unique(src.frame(i).instance_mask, return_counts=True)
        for v, n in zip(values.tolist(), counts.tolist()):
            if v >= INSTANCE_FACTOR:
                pixels.setdefault(v, []).append(n)
    return path, src.sim.scene, pixels


@pytest.fixture(scope='module')
def mapped(sim_bag, tmp_path_factory):
    """One run over the bag: (mapper, result, saved map directory, the saved objects)."""
    out = str(tmp_path_factory.mktemp('mapped') / 'map')
    m = mapper()
    res = m.run(sim_bag[0], out, progress=False)
    return m, res, out, load_map(out)


def mapper():
    return OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                         WorldConfig(confirm_detections=2))


def inside(c, box: OrientedBox, margin: float) -> bool:
    local = (np.asarray(c) - box.center) @ np.asarray(box.R)
    return bool((np.abs(local) <= np.asarray(box.extent) / 2.0 + margin).all())


def fraction_inside(points, box: OrientedBox, margin: float) -> float:
    """Fraction of the (N, 3) points (metres) inside ``box`` grown by ``margin`` metres."""
    local = (np.asarray(points, np.float64) - box.center) @ np.asarray(box.R)
    return float((np.abs(local) <= np.asarray(box.extent) / 2.0 + margin).all(axis=1).mean())


def test_maps_the_scene_objects_where_the_simulator_has_them(sim_bag, mapped):
    _, scene, pixels = sim_bag
    _, res, _, objs = mapped
    assert res.frames == 15 and res.mapped == 15 and not res.dropped
    assert res.objects == len(objs) and res.confirmed == sum(o.confirmed for o in objs)
    # each object is one true object of its label: its centroid in that object's box and at
    # least 90 % of its points within 5 cm of it (the depth is noisy), in no other's box
    truth = {}
    for o in objs:
        owners = [s for s in scene.objects
                  if s.label == o.label and fraction_inside(o.points, s.box, 0.05) >= 0.9]
        assert len(owners) == 1, (o.id, o.label, o.centroid, [s.index for s in owners])
        assert inside(o.centroid, owners[0].box, 0.1), (o.label, o.centroid)
        truth[o.id] = owners[0].instance_value
    confirmed = [truth[o.id] for o in objs if o.confirmed]
    assert len(confirmed) == len(set(confirmed)), 'a true object mapped twice: %s' % confirmed
    # every object the camera sees well (in 2/3 of the frames, once over 2 % of the image) is
    # a confirmed object of the map; these are the lab's two chairs and table nearest the path
    # (objects seen less may be confirmed too: each was checked above to be one true object)
    image = SMALL['width'] * SMALL['height']
    well_seen = sorted(v for v, n in pixels.items() if len(n) >= 10 and max(n) >= 0.02 * image)
    assert len(well_seen) == 3
    assert set(well_seen) <= set(confirmed), (well_seen, confirmed)
    by_value = {s.instance_value: s for s in scene.objects}
    assert sorted(by_value[v].label for v in well_seen) == ['chair', 'chair', 'dining table']


def test_stage_times(mapped):
    _, res, _, _ = mapped
    assert list(res.stage_seconds) == ['read', 'detection', 'mapping', 'world', 'clean_up']
    assert set(res.stage_cpu_seconds) == set(res.stage_seconds)
    assert all(0.0 <= res.stage_cpu_seconds[k] <= res.stage_seconds[k] + 0.05
               for k in res.stage_seconds)
    assert res.stage_cpu_seconds['mapping'] > 0.0
    assert 0.0 < sum(res.stage_seconds.values()) <= res.seconds


def test_timing_summary_reports_the_run(sim_bag, mapped):
    _, _, pixels = sim_bag
    m, res, out, objs = mapped
    lines = m.timing_summary(res).splitlines()
    head = re.match(r'^(\d+) frames \(([\d.]+) s of bag\) in ([\d.]+) s: ([\d.]+) frames/s, '
                    r'([\d.]+)x real time; (\d+) mapped, dropped (.+)$', lines[0])
    assert head, lines[0]
    frames, bag_s, run_s, fps, speed, n_mapped, dropped = head.groups()
    assert (int(frames), int(n_mapped), dropped) == (15, 15, 'none')
    assert float(bag_s) == pytest.approx(1.4, abs=1e-9)        # 15 frames at 10 Hz
    assert float(run_s) == pytest.approx(res.seconds, abs=0.051)
    assert float(fps) == pytest.approx(15 / res.seconds, abs=0.051)
    assert float(speed) == pytest.approx(res.bag_seconds / res.seconds, abs=0.0051)
    assert lines[1].split() == ['stage', 'total', 's', 'ms/frame', 'CPU', 'ms/frame']
    stages = lines[2:2 + len(res.stage_seconds)]
    assert [ln.split()[0] for ln in stages] == list(res.stage_seconds)
    for ln in stages:
        name, total, per_frame, cpu_per_frame = ln.split()
        assert float(total) == pytest.approx(res.stage_seconds[name], abs=0.0051), ln
        assert float(per_frame) == pytest.approx(1e3 * res.stage_seconds[name] / 15,
                                                 abs=0.0051), ln
        assert float(cpu_per_frame) == pytest.approx(
            1e3 * res.stage_cpu_seconds[name] / 15, abs=0.0051), ln
    parts = dict(ln.split(': ', 1) for ln in lines[2 + len(res.stage_seconds):-1])
    assert sorted(parts) == ['detection', 'mapping', 'world']
    counters = {k: dict(kv.split('=') for kv in v.split(', ') if '=' in kv)
                for k, v in parts.items()}
    # the exact backend detects every visible instance of every frame
    assert counters['detection'] == {'frames': '15',
                                     'detections': str(sum(len(n) for n in pixels.values()))}
    assert counters['world']['frames'] == '15'
    assert lines[-1] == 'map: %d objects (%d confirmed) in %s' % (
        len(objs), sum(o.confirmed for o in objs), out)


def test_the_same_bag_twice_gives_identical_maps(sim_bag, mapped, tmp_path):
    _, _, first, _ = mapped
    again = str(tmp_path / 'again')
    mapper().run(sim_bag[0], again, progress=False)
    names = sorted(os.listdir(first))
    assert names == sorted(os.listdir(again)) and 'objects.json' in names and len(names) > 3
    for name in names:   # the index and every object's cloud, byte for byte
        with open(os.path.join(first, name), 'rb') as fa, \
                open(os.path.join(again, name), 'rb') as fb:
            assert fa.read() == fb.read(), name


def test_max_frames_and_a_missing_topic(sim_bag, tmp_path):
    bag = sim_bag[0]
    assert mapper().run(bag, '', progress=False, max_frames=4).frames == 4
    onnx_like = mapper()
    onnx_like.topics.instance_mask = '/no/such/topic'
    with pytest.raises(ValueError, match='no /no/such/topic'):
        onnx_like.run(bag, '', progress=False)


def test_cli(sim_bag, tmp_path):
    bag = sim_bag[0]
    out = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'offline_mapper'), '--bag',
                          bag, '--out', str(tmp_path / 'm'), '--detector', 'ground_truth',
                          '--no-progress'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         timeout=120)
    text = out.stdout.decode()
    assert out.returncode == 0, text
    assert 'ms/frame' in text and os.path.exists(str(tmp_path / 'm' / 'objects.json'))
    bad = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'offline_mapper'), '--bag',
                          str(tmp_path / 'none.bag'), '--out', str(tmp_path / 'x'),
                          '--detector', 'ground_truth'], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, timeout=60)
    assert bad.returncode == 2 and b'offline_mapper:' in bad.stdout


class _Msg:
    def __init__(self, t):
        import rospy
        self.header = type('H', (), {'stamp': rospy.Time.from_sec(t)})()
        self.t = t


def test_stamp_pairer_takes_the_nearest_within_slop():
    p = StampPairer(['depth'], slop=0.02)
    p.add('color', _Msg(1.00))
    p.add('depth', _Msg(0.90))
    p.add('depth', _Msg(1.01))
    assert p.ready() == []                     # a nearer depth may still come
    p.add('depth', _Msg(1.05))
    (color, parts), = p.ready()
    assert color.t == 1.00 and parts['depth'].t == 1.01
    p.add('color', _Msg(2.0))
    (color, parts), = p.ready(final=True)      # the bag ended: no partner within slop
    assert parts['depth'] is None


def test_one_pass_reading_checks_types_and_lookahead(sim_bag, tmp_path):
    bag = sim_bag[0]
    wrong = mapper()
    wrong.topics.depth = '/tf'                 # a TFMessage topic where an Image is expected
    with pytest.raises(ValueError, match='/tf holds tf2_msgs/TFMessage messages, expected '
                                         'sensor_msgs/Image'):
        wrong.run(bag, '', progress=False)
    with pytest.raises(ValueError, match='tf_lookahead'):
        OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(), WorldConfig(),
                      tf_lookahead=-1.0)
    # the simulator records each transform with its image: any lookahead gives the same map
    outs = []
    for i, look in enumerate((0.0, 10.0)):
        m = OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                          WorldConfig(confirm_detections=2), tf_lookahead=look)
        res = m.run(bag, str(tmp_path / str(i)), progress=False)
        assert res.mapped == res.frames == 15
        with open(str(tmp_path / str(i) / 'objects.json')) as f:
            outs.append(json.load(f))
    assert outs[0] == outs[1]


# ------------------------------------------------------------------------- pipelined runs

@pytest.fixture
def deadline():
    """Fail a test that runs over 120 s instead of hanging the suite (a stuck pipeline)."""
    import signal

    def expired(signum, frame):
        raise TimeoutError('the offline pipeline did not finish in 120 s')
    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def pipelined(workers=2, **kw):
    return OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                         WorldConfig(confirm_detections=2), workers=workers, **kw)


def same_files(a, b):
    names = sorted(os.listdir(a))
    assert names == sorted(os.listdir(b)) and 'objects.json' in names and len(names) > 3
    for name in names:   # the index and every object's cloud, byte for byte
        with open(os.path.join(a, name), 'rb') as fa, open(os.path.join(b, name), 'rb') as fb:
            assert fa.read() == fb.read(), name


@pytest.mark.parametrize('workers, queue_size', [(1, 1), (2, 4), (3, 2)])
def test_the_pipelined_run_gives_the_serial_map(sim_bag, mapped, tmp_path, deadline, workers,
                                               queue_size):
    import multiprocessing
    serial, res, first, _ = mapped
    m = pipelined(workers, queue_size=queue_size)
    out = str(tmp_path / 'piped')
    got = m.run(sim_bag[0], out, progress=False)
    same_files(first, out)
    assert (got.frames, got.mapped, got.dropped, got.objects, got.confirmed) == (
        res.frames, res.mapped, res.dropped, res.objects, res.confirmed)
    assert got.map_dir == out
    assert got.bag_seconds == res.bag_seconds
    # every stage ran somewhere and reported: the components' counters are the serial run's
    for name in ('detection_stats', 'mapping_stats', 'world_stats'):
        assert getattr(m, name).counters() == getattr(serial, name).counters(), name
    assert all(got.stage_cpu_seconds[k] > 0.0 for k in ('read', 'detection', 'mapping', 'world'))
    assert multiprocessing.active_children() == []     # the workers are gone


def test_pipelined_max_frames(sim_bag, tmp_path, deadline):
    serial = mapper().run(sim_bag[0], str(tmp_path / 's'), progress=False, max_frames=6)
    piped = pipelined().run(sim_bag[0], str(tmp_path / 'p'), progress=False, max_frames=6)
    assert piped.frames == serial.frames == 6 and piped.mapped == 6
    same_files(str(tmp_path / 's'), str(tmp_path / 'p'))


def test_a_failing_worker_stops_the_run_with_its_traceback(sim_bag, tmp_path, deadline,
                                                          monkeypatch):
    import multiprocessing
    from semantic_mapping.ros import offline_pipeline
    from semantic_mapping.ros.offline_pipeline import PipelineError
    real = offline_pipeline.MappingProcessor.process
    calls = []

    def bad_frame(self, msg, transform=None):      # runs in the forked workers
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError('cannot map this frame')
        return real(self, msg, transform)
    monkeypatch.setattr(offline_pipeline.MappingProcessor, 'process', bad_frame)
    with pytest.raises(PipelineError, match=r'(?s)mapping worker \d: Traceback.*RuntimeError: '
                                            r'cannot map this frame'):
        pipelined().run(sim_bag[0], str(tmp_path / 'm'), progress=False)
    assert not os.path.exists(str(tmp_path / 'm'))       # no map from a failed run
    assert multiprocessing.active_children() == []


def test_a_killed_worker_or_a_failing_world_stops_the_run(sim_bag, tmp_path, deadline,
                                                          monkeypatch):
    import multiprocessing
    from semantic_mapping.ros import offline_pipeline
    from semantic_mapping.ros.offline_pipeline import PipelineError
    real = offline_pipeline.MappingProcessor.process
    calls = []

    def dies(self, msg, transform=None):
        calls.append(1)
        if len(calls) == 2:
            os._exit(3)                               # no word, no traceback
        return real(self, msg, transform)
    monkeypatch.setattr(offline_pipeline.MappingProcessor, 'process', dies)
    with pytest.raises(PipelineError, match='stopped without a word'):
        pipelined().run(sim_bag[0], '', progress=False)
    monkeypatch.setattr(offline_pipeline.MappingProcessor, 'process', real)

    def world_fails(model, msg, stats):
        raise ValueError('the world cannot take it')
    monkeypatch.setattr(offline_pipeline, 'update_from_msg', world_fails)
    with pytest.raises(PipelineError, match=r'(?s)world process: Traceback.*ValueError: the '
                                            r'world cannot take it'):
        pipelined(1).run(sim_bag[0], '', progress=False)
    assert multiprocessing.active_children() == []


def test_a_failing_front_ends_the_workers(sim_bag, deadline):
    import multiprocessing
    m = pipelined()
    real = m.detector.process
    calls = []

    def fails(*a):
        calls.append(1)
        if len(calls) == 4:
            raise KeyError('no such thing')
        return real(*a)
    m.detector.process = fails
    with pytest.raises(KeyError, match='no such thing'):
        m.run(sim_bag[0], '', progress=False)
    assert multiprocessing.active_children() == []


def test_cli_serial_and_pipelined_write_the_same_map(sim_bag, tmp_path):
    maps = []
    for workers in ('0', '2'):
        out = str(tmp_path / ('m' + workers))
        run = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'offline_mapper'),
                              '--bag', sim_bag[0], '--out', out, '--detector', 'ground_truth',
                              '--no-progress', '--workers', workers], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, timeout=120)
        assert run.returncode == 0, run.stdout.decode()
        # the camera model line once, as the serial run logs it
        assert run.stdout.decode().count('camera model: pinhole') == 1, run.stdout.decode()
        maps.append(out)
    same_files(*maps)
    bad = subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'offline_mapper'), '--bag',
                          sim_bag[0], '--out', str(tmp_path / 'x'), '--workers', '-1'],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=60)
    assert bad.returncode == 2 and b'--workers must be >= 0' in bad.stdout
