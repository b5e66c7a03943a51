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
