"""make_sim_bag's core: the same seed gives the same bag (hash of the message data)."""

import hashlib

import rosbag

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import SimSource
from semantic_mapping.ros.bag_writer import record_frames
from semantic_mapping.sim.simulator import SimConfig

SMALL = dict(width=96, height=72, fx=92.0, fy=92.0, cx=47.5, cy=35.5)


def _record(path, seed):
    src = SimSource(CameraConfig(sim=SimConfig(seed=seed, **SMALL)), seconds=0.3)
    record_frames(src, str(path), len(src))
    h = hashlib.sha256()
    topics = {}
    with rosbag.Bag(str(path)) as bag:
        for topic, raw, t in bag.read_messages(raw=True):
            h.update(topic.encode() + raw[1] + str(t.to_nsec()).encode())
            topics[topic] = topics.get(topic, 0) + 1
    return h.hexdigest(), topics


def test_same_seed_same_bag(tmp_path):
    a, topics = _record(tmp_path / 'a.bag', 3)
    b, _ = _record(tmp_path / 'b.bag', 3)
    c, _ = _record(tmp_path / 'c.bag', 4)
    assert a == b
    assert a != c
    assert topics['/tf_static'] == 1
    for t in ('/camera/color/image_raw', '/camera/color/camera_info',
              '/camera/aligned_depth_to_color/image_raw', '/camera/aligned_depth_to_color/camera_info',
              '/camera/ground_truth/instance_mask', '/tf'):
        assert topics[t] == 9, t


def test_bag_messages_decode(tmp_path):
    from semantic_mapping.ros.conversions import image_to_numpy
    src = SimSource(CameraConfig(sim=SimConfig(**SMALL)), seconds=0.1)
    record_frames(src, str(tmp_path / 'd.bag'), len(src))
    f = src.frame(len(src) - 1)
    with rosbag.Bag(str(tmp_path / 'd.bag')) as bag:
        got = {topic: msg for topic, msg, _ in bag.read_messages()}  # the last of each topic
        latching = {c.topic: c.header.get('latching') for c in bag._get_connections()}
    assert latching['/tf_static'] in ('1', b'1')
    assert (image_to_numpy(got['/camera/ground_truth/instance_mask']) == f.instance_mask).all()
    assert (image_to_numpy(got['/camera/color/image_raw']) == f.rgb).all()
    depth = got['/camera/aligned_depth_to_color/image_raw']
    assert depth.encoding == '16UC1' and depth.header.frame_id == 'camera_color_optical_frame'
    tf = got['/tf_static'].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ('camera_link', 'camera_color_optical_frame')


def test_make_sim_bag_cli_writes_bag_and_ground_truth_and_caches(tmp_path):
    import json
    import os
    import subprocess
    import sys
    root = os.path.join(os.path.dirname(__file__), '..', '..')
    cfg = tmp_path / 'sim.yaml'
    cfg.write_text('width: 96\nheight: 72\nfx: 92.0\nfy: 92.0\ncx: 47.5\ncy: 35.5\n')
    out = tmp_path / 'lab.bag'
    cmd = [sys.executable, os.path.join(root, 'tools', 'make_sim_bag'), '--config', str(cfg),
           '--seconds', '0.2', '--out', str(out), '--gt-every', '2', '--noise-set', 'colour_sigma=0']
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert first.returncode == 0, first.stderr
    assert '6 frames' in first.stdout
    gt = tmp_path / 'lab_gt'
    for name in ('labels.json', '_classes.json', 'scene.ply', 'objects.json', 'trajectory.txt'):
        assert (gt / name).exists(), name
    assert len(json.loads((gt / 'labels.json').read_text())['objects']) == 30
    with rosbag.Bag(str(out)) as bag:
        assert bag.get_message_count('/camera/color/image_raw') == 6
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and 'up to date' in again.stdout
    bad = subprocess.run(cmd[:-1] + ['nope=1'], capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and 'unknown noise parameter' in bad.stderr
