"""Stamps stay exact from the camera through detection to the mapping output (no master).

A stamp with nanoseconds that float seconds round (1700000000.123456789 s: float64 holds it
to ~0.2 us) is published by the camera node's own code, goes through the detection node's
FrameProcessor and the mapping node's MappingProcessor (tf looked up at it), and comes out on
every header of the ObjectArray with the same secs and nsecs."""

import types

import numpy as np
import pytest
import rospy
import tf2_ros

from semantic_mapping.camera.frames import CameraFrame, FrameTransform
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.ros import camera_node
from semantic_mapping.ros.conversions import camera_frame_to_msgs, sec_to_stamp, stamp_to_sec
from semantic_mapping.ros.detection_node import FrameProcessor
from semantic_mapping.ros.mapping_node import MappingProcessor
from semantic_mapping.timing import StageStats
from test_mapping_node import T_WC, raw_cfg

EXACT = (1700000000, 123456789)
INTR = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
CAM = 'camera_color_optical_frame'


def exact_of(t):
    return (t.secs, t.nsecs)


def camera_frame():
    inst = np.zeros((480, 640), np.int32)
    inst[100:200, 50:150] = (56 + 1) * 1000 + 1    # a chair
    inst[300:400, 300:500] = (60 + 1) * 1000 + 2   # a dining table
    return CameraFrame(index=0, stamp=0.0, rgb=np.zeros((480, 640, 3), np.uint8),
                       depth=np.full((480, 640), 1500, np.uint16), intrinsics=INTR,
                       frame_id=CAM, transforms=[FrameTransform('map', CAM, T_WC)],
                       instance_mask=inst)


class FakePub:
    def __init__(self, name, log, connections=1):
        self.name, self.log, self.connections = name, log, connections

    def publish(self, msg):
        self.log.append((self.name, msg))

    def get_num_connections(self):
        return self.connections


class FakeBroadcaster:
    def __init__(self, log):
        self.log = log

    def sendTransform(self, transforms):
        self.log.append(('tf', transforms))


def published_by_the_camera_node(monkeypatch):
    """What CameraNode.publish sends for one frame when ROS time is EXACT: [(topic, msg)]."""
    monkeypatch.setattr(rospy.Time, 'now', staticmethod(lambda: rospy.Time(*EXACT)))
    log = []
    node = types.SimpleNamespace(_seq=0, tf=FakeBroadcaster(log), **{
        'pub_' + name: FakePub(name, log)
        for name in ('color', 'color_info', 'depth', 'depth_info', 'mask')})
    camera_node.CameraNode.publish(node, camera_frame())
    assert node._seq == 1
    return log


def test_the_float_seconds_of_the_stamp_would_not_give_it_back():
    assert exact_of(sec_to_stamp(stamp_to_sec(rospy.Time(*EXACT)))) != EXACT


def test_camera_node_publishes_one_exact_header_transforms_first(monkeypatch):
    log = published_by_the_camera_node(monkeypatch)
    assert [name for name, _ in log] == ['tf', 'color', 'color_info', 'depth', 'depth_info',
                                         'mask']
    (tf,) = log[0][1]
    assert exact_of(tf.header.stamp) == EXACT and (tf.header.frame_id, tf.child_frame_id) == \
        ('map', CAM)
    headers = [msg.header for _, msg in log[1:]]
    assert all(h is headers[0] for h in headers)
    assert exact_of(headers[0].stamp) == EXACT and headers[0].frame_id == CAM
    assert headers[0].seq == 0


def test_camera_node_converts_the_mask_only_for_a_subscriber(monkeypatch):
    monkeypatch.setattr(rospy.Time, 'now', staticmethod(lambda: rospy.Time(*EXACT)))
    log = []
    node = types.SimpleNamespace(_seq=0, tf=None, **{
        'pub_' + name: FakePub(name, log, connections=0)
        for name in ('color', 'color_info', 'depth', 'depth_info', 'mask')})
    camera_node.CameraNode.publish(node, camera_frame())
    assert [name for name, _ in log] == ['color', 'color_info', 'depth', 'depth_info']


def test_camera_stamp_reaches_the_mapping_output_exactly(monkeypatch):
    sent = dict(published_by_the_camera_node(monkeypatch))
    # detection: the ground-truth backend on the instance mask, as in the simulator graph
    det = FrameProcessor(GroundTruthBackend(), DetectionConfig(backend='ground_truth'),
                         StageStats())
    detections, _, tracked = det.process(sent['color'], sent['depth'], sent['color_info'],
                                         sent['mask'])
    assert {t.label for t in tracked} == {'chair', 'dining table'}
    assert exact_of(detections.header.stamp) == EXACT
    assert exact_of(detections.depth.header.stamp) == EXACT
    assert exact_of(detections.camera_info.header.stamp) == EXACT
    # mapping: the camera's transform, only at that exact stamp
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    for t in sent['tf']:
        buf.set_transform(t, 'camera')
    out, result = MappingProcessor(raw_cfg(), buf).process(detections)
    assert len(out.objects) == 2 and not result.warnings
    assert exact_of(out.header.stamp) == EXACT and out.header.frame_id == 'map'
    for obj in out.objects:
        for stamp in (obj.header.stamp, obj.cloud.header.stamp, obj.first_seen, obj.last_seen):
            assert exact_of(stamp) == EXACT
        assert obj.header.frame_id == obj.cloud.header.frame_id == 'map'


def test_recorded_bag_frames_use_one_stamp(tmp_path):
    # the bag writer's frames carry the frame's float seconds: one stamp for every message
    from semantic_mapping.ros.conversions import make_header
    stamp = sec_to_stamp(1700000000.5)
    msgs = camera_frame_to_msgs(camera_frame(), make_header(stamp, CAM, 3))
    assert {exact_of(m.header.stamp) for m in (msgs.color, msgs.info, msgs.depth,
                                               msgs.instance_mask)} == {(1700000000, 500000000)}
    assert exact_of(msgs.tf.transforms[0].header.stamp) == (1700000000, 500000000)


@pytest.fixture
def processor():
    return FrameProcessor(GroundTruthBackend(), DetectionConfig(backend='ground_truth'),
                          StageStats())


def frame_at(secs, nsecs):
    msgs = camera_frame_to_msgs(camera_frame(), rospy.Header(stamp=rospy.Time(secs, nsecs),
                                                             frame_id=CAM))
    return msgs.color, msgs.depth, msgs.info, msgs.instance_mask


def test_detection_compares_stamps_exactly(processor):
    # 100 ns apart: the same float seconds, but not the same stamp
    assert stamp_to_sec(rospy.Time(1700000000, 123456689)) == stamp_to_sec(rospy.Time(*EXACT))
    processor.process(*frame_at(*EXACT))
    processor.process(*frame_at(1700000000, 123456689))       # 100 ns back in time
    counters = processor.stats.counters()
    assert counters.get('time_jumps_back') == 1 and 'duplicate_stamps' not in counters
    assert exact_of(processor.stamp) == (1700000000, 123456689)
    processor.process(*frame_at(1700000000, 123456689))       # the same stamp again
    assert processor.stats.counters().get('duplicate_stamps') == 1
    processor.process(*frame_at(1700000000, 123456789))       # 100 ns later: in order
    counters = processor.stats.counters()
    assert counters.get('time_jumps_back') == 1 and counters.get('duplicate_stamps') == 1
