#!/usr/bin/env python3
"""rostest: the camera node's topics arrive with matching stamps and frames; tf resolves the
optical frame in map at the image stamp; the simulator's instance mask arrives on demand."""

import os
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image

from semantic_mapping.ros.conversions import image_to_numpy

COLOR = '/camera/color/image_raw'
DEPTH = '/camera/aligned_depth_to_color/image_raw'
INFO = '/camera/color/camera_info'
DINFO = '/camera/aligned_depth_to_color/camera_info'
MASK = '/camera/ground_truth/instance_mask'


class CameraNodeTest(unittest.TestCase):
    def setUp(self):
        self.source = rospy.get_param('~source')
        self.lock = threading.Lock()
        self.msgs = {}
        self.buf = tf2_ros.Buffer(cache_time=rospy.Duration(30.0))
        self.listener = tf2_ros.TransformListener(self.buf)
        topics = [(COLOR, Image), (DEPTH, Image), (INFO, CameraInfo), (DINFO, CameraInfo)]
        if self.source == 'sim':
            topics.append((MASK, Image))
        self.subs = [rospy.Subscriber(t, c, self._cb, callback_args=t, queue_size=50) for t, c in topics]
        self.topics = [t for t, _ in topics]

    def _cb(self, msg, topic):
        with self.lock:
            self.msgs.setdefault(topic, []).append(msg)

    def _wait(self, n, timeout=60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if all(len(self.msgs.get(t, [])) >= n for t in self.topics):
                    return
            time.sleep(0.1)
        self.fail('topics did not all arrive %d times in %.0f s: %s'
                  % (n, timeout, {t: len(self.msgs.get(t, [])) for t in self.topics}))

    def test_topics_stamps_and_tf(self):
        if self.source == 'folder' and not os.path.isdir(rospy.get_param('~folder')):
            self.skipTest('shared data missing')
        self._wait(5)
        with self.lock:
            msgs = {t: list(v) for t, v in self.msgs.items()}
        colour_stamps = {m.header.stamp for m in msgs[COLOR]}
        for t in self.topics:
            self.assertTrue(colour_stamps & {m.header.stamp for m in msgs[t]}, t)
            for m in msgs[t]:
                self.assertEqual(m.header.frame_id, 'camera_color_optical_frame')
        c, d, info = msgs[COLOR][-1], msgs[DEPTH][-1], msgs[INFO][-1]
        self.assertEqual(c.encoding, 'rgb8')
        self.assertEqual(d.encoding, '16UC1')
        self.assertEqual((c.width, c.height), (info.width, info.height))
        self.assertEqual((d.width, d.height), (info.width, info.height))
        self.assertGreater(info.K[0], 0.0)
        depth = image_to_numpy(d)
        self.assertGreater((depth > 0).mean(), 0.3)
        if self.source == 'sim':
            m = msgs[MASK][-1]
            self.assertEqual(m.encoding, '32SC1')
            vals = np.unique(image_to_numpy(m))
            self.assertTrue((vals[vals > 0] // 1000 >= 1).all())
        stamp = msgs[COLOR][-2].header.stamp
        T = self.buf.lookup_transform('map', 'camera_color_optical_frame', stamp, rospy.Duration(5.0))
        # tf2's Python binding hands the stamp back through a float: equal within a microsecond
        self.assertLess(abs((T.header.stamp - stamp).to_sec()), 1e-6)


if __name__ == '__main__':
    rospy.init_node('test_camera_node')
    rostest.rosrun('semantic_mapping', 'camera_node', CameraNodeTest)
