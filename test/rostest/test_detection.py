#!/usr/bin/env python3
"""rostest: the detection node on a real clip from ../shared/data/redkitchen.

The test node publishes colour (rgb8), depth (16UC1) and camera_info for each frame with the
same stamp, waits for that frame's DetectionArray, then publishes the next. It checks the
labels ('dining table' and 'chair' among them), that track IDs are stable over consecutive
frames, the header/depth/camera_info pass-through, the masks' shapes, the debug image, that
broken frames (unsupported encoding, truncated data, wrong step, zero camera_info) are skipped
without stopping the node, that the image size may change mid-stream, and that a second
detection node refuses to start (exit code 2, the reason in its log) with a missing or corrupt
model.
"""

import collections
import os
import subprocess
import tempfile
import threading
import time
import unittest

import cv2
import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import CameraInfo, Image

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.msg import DetectionArray
from semantic_mapping.paths import shared_dir
from semantic_mapping.ros.conversions import camera_info_from_intrinsics, numpy_to_image

FRAME_ID = 'camera_color_optical_frame'


class ClipPublisher:
    """Publishes redkitchen frames (colour, depth, camera_info) with one stamp per frame."""

    def __init__(self):
        self.color = rospy.Publisher(rospy.get_param('~color_topic'), Image, queue_size=2)
        self.depth = rospy.Publisher(rospy.get_param('~depth_topic'), Image, queue_size=2)
        self.info = rospy.Publisher(rospy.get_param('~camera_info_topic'), CameraInfo,
                                    queue_size=2)
        self.dir = os.path.join(shared_dir(), 'data', 'redkitchen')
        self.intr = CameraIntrinsics(fx=585.0, fy=585.0, cx=320.0, cy=240.0, width=640, height=480)

    def frame(self, k):
        base = os.path.join(self.dir, 'frame-%06d' % k)
        bgr = cv2.imread(base + '.color.jpg', cv2.IMREAD_COLOR)
        depth = cv2.imread(base + '.depth.png', cv2.IMREAD_UNCHANGED)
        if bgr is None or depth is None:
            raise IOError('cannot read %s.{color.jpg,depth.png}' % base)
        return np.ascontiguousarray(bgr[:, :, ::-1]), depth.astype(np.uint16)

    def messages(self, rgb, depth, stamp, encoding='rgb8'):
        """(colour, depth, camera_info) of one frame; intrinsics scaled to the image size."""
        header = rospy.Header(stamp=stamp, frame_id=FRAME_ID)
        s = rgb.shape[1] / float(self.intr.width)
        intr = CameraIntrinsics(fx=self.intr.fx * s, fy=self.intr.fy * s, cx=self.intr.cx * s,
                                cy=self.intr.cy * s, width=rgb.shape[1], height=rgb.shape[0])
        info = camera_info_from_intrinsics(intr, header)
        color = numpy_to_image(rgb, encoding, header) if encoding == 'rgb8' else \
            numpy_to_image(rgb[:, :, 0].astype(np.uint16) * 256, encoding, header)
        return color, numpy_to_image(depth, '16UC1', header), info

    def publish(self, rgb, depth, stamp, encoding='rgb8'):
        self.publish_messages(*self.messages(rgb, depth, stamp, encoding))

    def publish_messages(self, color, depth, info):
        self.depth.publish(depth)
        self.info.publish(info)
        self.color.publish(color)


class DetectionNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        if not os.path.isdir(os.path.join(shared_dir(), 'data', 'redkitchen')):
            if os.environ.get('CI', '').lower() == 'true':
                raise AssertionError('shared data missing: %s (set SEMANTIC_MAPPING_SHARED)'
                                     % shared_dir())
            raise unittest.SkipTest('shared data not found in %s' % shared_dir())
        cls.clip = ClipPublisher()
        cls.lock = threading.Lock()
        cls.by_stamp = {}
        cls.arrived = threading.Condition(cls.lock)
        cls.debug = []
        cls.diag = []
        rospy.Subscriber(rospy.get_param('~detections_topic'), DetectionArray, cls._on_dets,
                         queue_size=50, buff_size=1 << 24)
        rospy.Subscriber(rospy.get_param('~debug_topic'), Image, cls._on_debug, queue_size=2,
                         buff_size=1 << 24)
        rospy.Subscriber('/diagnostics', DiagnosticArray, cls._on_diag, queue_size=10)
        cls._wait_connected()
        cls.results = cls._run_clip()

    @classmethod
    def _on_dets(cls, msg):
        with cls.arrived:
            cls.by_stamp[msg.header.stamp.to_nsec()] = msg
            cls.arrived.notify_all()

    @classmethod
    def _on_debug(cls, msg):
        cls.debug.append(msg)

    @classmethod
    def _on_diag(cls, msg):
        cls.diag.extend(s for s in msg.status if s.name == '/detection')

    @classmethod
    def _wait_connected(cls, timeout=60.0):
        deadline = time.monotonic() + timeout
        pubs = (cls.clip.color, cls.clip.depth, cls.clip.info)
        while time.monotonic() < deadline:
            if all(p.get_num_connections() > 0 for p in pubs):
                time.sleep(1.0)  # let the subscriber side finish connecting
                return
            time.sleep(0.2)
        raise AssertionError('the detection node did not subscribe within %.0f s' % timeout)

    @classmethod
    def _send(cls, rgb, depth, stamp, encoding='rgb8', timeout=20.0):
        """Publish one frame (re-sending while nothing comes back) and wait for its result."""
        deadline = time.monotonic() + timeout
        key = stamp.to_nsec()
        while time.monotonic() < deadline:
            cls.clip.publish(rgb, depth, stamp, encoding)
            with cls.arrived:
                cls.arrived.wait_for(lambda: key in cls.by_stamp, timeout=3.0)
                if key in cls.by_stamp:
                    return cls.by_stamp[key]
            if encoding != 'rgb8':
                return None
        return None

    @classmethod
    def _send_messages(cls, color, depth, info, timeout=3.0):
        """Publish one prepared frame and wait for its DetectionArray (None if none came)."""
        key = color.header.stamp.to_nsec()
        cls.clip.publish_messages(color, depth, info)
        with cls.arrived:
            cls.arrived.wait_for(lambda: key in cls.by_stamp, timeout=timeout)
            return cls.by_stamp.get(key)

    @classmethod
    def _run_clip(cls):
        first = rospy.get_param('~first_frame')
        n = rospy.get_param('~n_frames')
        out = []
        for i, k in enumerate(range(first, first + n)):
            rgb, depth = cls.clip.frame(k)
            stamp = rospy.Time(1000, 0) + rospy.Duration.from_sec(i / 30.0)
            msg = cls._send(rgb, depth, stamp)
            out.append((stamp, msg))
        return out

    # ------------------------------------------------------------------------------- tests
    def test_every_frame_answered_with_its_header_depth_and_camera_info(self):
        missing = [i for i, (_, m) in enumerate(self.results) if m is None]
        self.assertFalse(missing, 'no DetectionArray for frames %s' % missing)
        for stamp, m in self.results:
            self.assertEqual(m.header.stamp, stamp)
            self.assertEqual(m.header.frame_id, FRAME_ID)
            self.assertEqual((m.depth.encoding, m.depth.width, m.depth.height), ('16UC1', 640, 480))
            self.assertEqual(m.camera_info.K[0], 585.0)
            for d in m.detections:
                self.assertEqual((d.mask.encoding, d.mask.width, d.mask.height),
                                 ('mono8', d.box.width, d.box.height))
                self.assertGreater(max(bytearray(d.mask.data)), 0)
                self.assertGreaterEqual(d.track_id, 1)

    def test_labels_include_dining_table_and_chair(self):
        labels = collections.Counter(d.label for _, m in self.results if m for d in m.detections)
        self.assertIn('dining table', labels, labels)
        self.assertIn('chair', labels, labels)

    def test_track_ids_are_stable(self):
        frames = [m for _, m in self.results if m is not None]
        self.assertGreaterEqual(len(frames), 30)
        seen = collections.defaultdict(list)   # track id -> frame indices
        label_of = collections.defaultdict(set)
        for i, m in enumerate(frames):
            ids = [d.track_id for d in m.detections]
            self.assertEqual(len(ids), len(set(ids)), 'a track ID twice in one frame')
            for d in m.detections:
                seen[d.track_id].append(i)
                label_of[d.track_id].add(d.label)
        for tid, labels in label_of.items():
            self.assertEqual(len(labels), 1, 'track %d changed class: %s' % (tid, labels))
        for label in ('dining table', 'chair'):
            tracks = [t for t in seen if label in label_of[t]]
            self.assertTrue(tracks, label)
            longest = max(tracks, key=lambda t: len(seen[t]))
            idx = seen[longest]
            # one ID over most of the clip, in consecutive frames
            self.assertGreaterEqual(len(idx), 0.6 * len(frames),
                                    '%s: longest track %d seen in %d of %d frames (%s)'
                                    % (label, longest, len(idx), len(frames), dict(seen)))
            runs = np.diff(idx)
            self.assertGreaterEqual(int((runs == 1).sum()), len(idx) * 0.8 - 1)

    def test_debug_image_published_to_a_subscriber(self):
        self.assertTrue(self.debug, 'no debug image while subscribed')
        img = self.debug[-1]
        self.assertEqual((img.encoding, img.width, img.height), ('rgb8', 640, 480))

    def test_bad_encoding_is_skipped_and_node_goes_on(self):
        rgb, depth = self.clip.frame(rospy.get_param('~first_frame'))
        bad = rospy.Time(2000, 0)
        self.assertIsNone(self._send(rgb, depth, bad, encoding='16UC1', timeout=3.0))
        good = self._send(rgb, depth, rospy.Time(2001, 0))
        self.assertIsNotNone(good, 'the node stopped answering after a bad frame')

    def test_broken_messages_are_skipped_and_node_goes_on(self):
        rgb, depth = self.clip.frame(rospy.get_param('~first_frame'))
        for k, what in enumerate(('truncated', 'step', 'yuv', 'camera_info')):
            color, d, info = self.clip.messages(rgb, depth, rospy.Time(3000 + k, 0))
            if what == 'truncated':
                color.data = color.data[:len(color.data) // 2]
            elif what == 'step':
                color.step = 100
            elif what == 'yuv':
                color.encoding = 'yuv422'
            else:
                info.K = [0.0] * 9
            self.assertIsNone(self._send_messages(color, d, info), what)
        good = self._send(rgb, depth, rospy.Time(3010, 0))
        self.assertIsNotNone(good, 'the node stopped answering after broken messages')
        self.assertIn('dining table', {det.label for det in good.detections})

    def test_image_size_change_mid_stream(self):
        rgb, depth = self.clip.frame(rospy.get_param('~first_frame'))
        small_rgb = cv2.resize(rgb, (320, 240), interpolation=cv2.INTER_AREA)
        small_depth = cv2.resize(depth, (320, 240), interpolation=cv2.INTER_NEAREST)
        small = [self._send(small_rgb, small_depth, rospy.Time(4000, k * 33000000))
                 for k in range(3)]
        self.assertTrue(all(m is not None for m in small), 'no answer to 320x240 frames')
        self.assertEqual((small[-1].depth.width, small[-1].depth.height), (320, 240))
        self.assertTrue(small[-1].detections, 'no detections at 320x240')
        for det in small[-1].detections:
            self.assertLessEqual(det.box.x_offset + det.box.width, 320)
            self.assertLessEqual(det.box.y_offset + det.box.height, 240)
        back = [self._send(rgb, depth, rospy.Time(4001, k * 33000000)) for k in range(2)]
        self.assertTrue(back[-1] is not None and back[-1].detections, 'nothing after 640x480 again')

    def test_node_refuses_to_start_with_a_bad_model(self):
        bad = tempfile.NamedTemporaryFile(suffix='.onnx', delete=False)
        bad.write(b'not an onnx model' * 64)
        bad.close()
        try:
            for path, expect in (('/nonexistent/model.onnx', 'model file not found'),
                                 (bad.name, 'cannot load')):
                proc = subprocess.run(['rosrun', 'semantic_mapping', 'detection_node',
                                       '__name:=detection_bad_model', '_model_path:=' + path],
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      timeout=90, universal_newlines=True)
                self.assertEqual(proc.returncode, 2, proc.stdout[-2000:])
                self.assertIn(expect, proc.stdout)
                self.assertIn('tools/export_model', proc.stdout)
        finally:
            os.unlink(bad.name)

    def test_stage_timing_on_diagnostics(self):
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not self.diag:
            time.sleep(0.2)
        self.assertTrue(self.diag, 'no /diagnostics status from /detection')
        keys = {kv.key for kv in self.diag[-1].values}
        for stage in ('inference', 'postprocess', 'tracking', 'callback'):
            self.assertIn('%s median ms' % stage, keys)


if __name__ == '__main__':
    rospy.init_node('test_detection')
    rostest.rosrun('semantic_mapping', 'detection_clip', DetectionNodeTest)
