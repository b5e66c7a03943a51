"""offline_mapper core (semantic_mapping.ros.offline): a simulator bag mapped without a master,
with the nodes' per-frame code; deterministic; objects where the scene has them."""

import json
import os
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
from semantic_mapping.sim.simulator import SimConfig
from semantic_mapping.types import OrientedBox
from semantic_mapping.world import WorldConfig, load_map

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
SMALL = dict(width=320, height=240, fx=307.5, fy=307.5, cx=159.5, cy=119.5, rate=10.0)


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    path = str(tmp_path_factory.mktemp('offline') / 'lab.bag')
    src = SimSource(CameraConfig(sim=SimConfig(**SMALL)), seconds=1.5)
    record_frames(src, path, len(src))
    return path, src.sim.scene


def mapper():
    return OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                         WorldConfig(confirm_detections=2))


def inside(c, box: OrientedBox, margin: float) -> bool:
    local = (np.asarray(c) - box.center) @ np.asarray(box.R)
    return bool((np.abs(local) <= np.asarray(box.extent) / 2.0 + margin).all())


def test_maps_the_scene_objects_deterministically(sim_bag, tmp_path):
    bag, scene = sim_bag
    m = mapper()
    res = m.run(bag, str(tmp_path / 'a'), progress=False)
    assert res.frames == 15 and res.mapped == 15 and not res.dropped
    objs = load_map(str(tmp_path / 'a'))
    assert len(objs) >= 3
    for o in objs:      # every object lies in a true object's box of its label
        assert any(s.label == o.label and inside(o.centroid, s.box, 0.1) for s in scene.objects), \
            (o.label, o.centroid)
    assert set(res.stage_seconds) >= {'read', 'detection', 'mapping', 'world'}
    assert set(res.stage_cpu_seconds) == set(res.stage_seconds)
    assert all(0.0 <= res.stage_cpu_seconds[k] <= res.stage_seconds[k] + 0.05
               for k in res.stage_seconds)
    assert res.stage_cpu_seconds['mapping'] > 0.0
    assert 'frames' in m.timing_summary(res)
    mapper().run(bag, str(tmp_path / 'b'), progress=False)
    with open(str(tmp_path / 'a' / 'objects.json')) as fa, \
            open(str(tmp_path / 'b' / 'objects.json')) as fb:
        assert json.load(fa) == json.load(fb)
    for o in objs:
        with open(str(tmp_path / 'a' / ('object_%d.ply' % o.id)), 'rb') as fa, \
                open(str(tmp_path / 'b' / ('object_%d.ply' % o.id)), 'rb') as fb:
            assert fa.read() == fb.read()


def test_max_frames_and_a_missing_topic(sim_bag, tmp_path):
    bag, _ = sim_bag
    assert mapper().run(bag, '', progress=False, max_frames=4).frames == 4
    onnx_like = mapper()
    onnx_like.topics.instance_mask = '/no/such/topic'
    with pytest.raises(ValueError, match='no /no/such/topic'):
        onnx_like.run(bag, '', progress=False)


def test_cli(sim_bag, tmp_path):
    bag, _ = sim_bag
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
    bag, _ = sim_bag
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
