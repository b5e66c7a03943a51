#!/usr/bin/env python3
"""rostest: bags from make_sim_bag and frames_to_bag play with ``rosbag play`` into a real
master; their topics arrive with the documented types and stamps and tf lookups succeed."""

import os
import shutil
import subprocess
import tempfile
import threading
import time
import unittest

import numpy as np
import rospkg
import rospy
import rostest
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image

from semantic_mapping.geometry import quaternion_to_rotation
from semantic_mapping.paths import shared_dir
from semantic_mapping.ros.conversions import image_to_numpy, stamp_to_sec, transform_to_matrix

PKG = rospkg.RosPack().get_path('semantic_mapping')
SHARED = shared_dir()
TOPICS = {
    '/camera/color/image_raw': (Image, 'rgb8'),
    '/camera/color/camera_info': (CameraInfo, None),
    '/camera/aligned_depth_to_color/image_raw': (Image, '16UC1'),
    '/camera/aligned_depth_to_color/camera_info': (CameraInfo, None),
    '/camera/ground_truth/instance_mask': (Image, '32SC1'),
}


class _Collector:
    def __init__(self, topics):
        self.lock = threading.Lock()
        self.msgs = {t: [] for t in topics}
        self.subs = [rospy.Subscriber(t, TOPICS[t][0], self._cb, callback_args=t, queue_size=200)
                     for t in topics]

    def _cb(self, msg, topic):
        with self.lock:
            self.msgs[topic].append(msg)

    def close(self):
        for s in self.subs:
            s.unregister()


class SimBagTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node('test_sim_bag')
        cls.tmp = tempfile.mkdtemp(prefix='sim_bag_test_')

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def _play(self, bag, topics):
        buf = tf2_ros.Buffer(cache_time=rospy.Duration(60.0))
        listener = tf2_ros.TransformListener(buf)
        col = _Collector(topics)
        time.sleep(1.0)  # let the subscriptions connect before the player starts
        subprocess.run(['rosbag', 'play', '-q', '--delay=1', bag], check=True, timeout=120)
        time.sleep(1.0)
        col.close()
        del listener
        return col.msgs, buf

    def _check_stream(self, msgs, n_frames, frame_id):
        stamps = None
        for topic, got in msgs.items():
            _, encoding = TOPICS[topic]
            self.assertGreaterEqual(len(got), 0.9 * n_frames, topic)
            for m in got:
                self.assertEqual(m.header.frame_id, frame_id, topic)
                if encoding:
                    self.assertEqual(m.encoding, encoding, topic)
                    self.assertEqual((m.width, m.height), (640, 480), topic)
                else:
                    self.assertGreater(m.K[0], 0.0, topic)
            s = sorted(stamp_to_sec(m.header.stamp) for m in got)
            stamps = set(s) if stamps is None else stamps & set(s)
        # colour, depth, infos (and mask) share their stamps
        self.assertGreaterEqual(len(stamps), 0.8 * n_frames)
        return sorted(stamps)

    def test_make_sim_bag_plays(self):
        bag = os.path.join(self.tmp, 'lab.bag')
        subprocess.run([os.path.join(PKG, 'tools', 'make_sim_bag'), '--scene', 'lab', '--seconds', '1',
                        '--out', bag, '--gt-every', '10'], check=True, timeout=180)
        gt = os.path.join(self.tmp, 'lab_gt')
        self.assertTrue(os.path.exists(os.path.join(gt, 'labels.json')))
        msgs, buf = self._play(bag, list(TOPICS))
        stamps = self._check_stream(msgs, 30, 'camera_color_optical_frame')
        mask = image_to_numpy(msgs['/camera/ground_truth/instance_mask'][5])
        vals = np.unique(mask)
        self.assertTrue(((vals == 0) | ((vals // 1000 >= 1) & (vals % 1000 >= 1))).all(), vals)
        truth = {}
        for line in open(os.path.join(gt, 'trajectory.txt')):
            if not line.startswith('#'):
                v = [float(x) for x in line.split()]
                truth[round(v[0], 3)] = v[1:]
        for stamp in stamps[2:-2:5]:
            t = rospy.Time.from_sec(stamp)
            for parent, child in (('map', 'odom'), ('odom', 'base_link'), ('base_link', 'camera_link'),
                                  ('camera_link', 'camera_color_optical_frame')):
                buf.lookup_transform(parent, child, t, rospy.Duration(1.0))
            T = transform_to_matrix(buf.lookup_transform('map', 'camera_color_optical_frame', t,
                                                         rospy.Duration(1.0)).transform)
            v = truth[round(stamp, 3)]
            np.testing.assert_allclose(T[:3, 3], v[:3], atol=1e-5)
            np.testing.assert_allclose(T[:3, :3], quaternion_to_rotation(*v[3:]), atol=1e-5)

    def test_frames_to_bag_plays(self):
        folder = os.path.join(SHARED, 'data', 'redkitchen')
        if not os.path.isdir(folder):
            if os.environ.get('CI', '').lower() == 'true':
                self.fail('shared data missing: %s' % folder)
            self.skipTest('shared data missing: %s' % folder)
        bag = os.path.join(self.tmp, 'kitchen.bag')
        subprocess.run([os.path.join(PKG, 'tools', 'frames_to_bag'), '--format', '7scenes', '--in', folder,
                        '--out', bag, '--max-frames', '30'], check=True, timeout=120)
        topics = [t for t in TOPICS if 'ground_truth' not in t]
        msgs, buf = self._play(bag, topics)
        stamps = self._check_stream(msgs, 30, 'camera_color_optical_frame')
        pose = np.loadtxt(os.path.join(folder, 'frame-000010.pose.txt'))
        t = rospy.Time.from_sec(stamps[0] + 10 / 30.0) if len(stamps) == 30 else None
        T = transform_to_matrix(buf.lookup_transform('map', 'camera_color_optical_frame',
                                                     rospy.Time.from_sec(stamps[10]) if t is None else t,
                                                     rospy.Duration(1.0)).transform)
        if t is not None:
            # 7-Scenes rotations are orthonormal only to ~1e-4; tf normalizes the quaternion
            np.testing.assert_allclose(T[:3, 3], pose[:3, 3], atol=1e-6)
            np.testing.assert_allclose(T[:3, :3], pose[:3, :3], atol=1e-3)


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'sim_bag', SimBagTest)
