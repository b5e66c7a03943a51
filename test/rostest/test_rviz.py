#!/usr/bin/env python3
"""rostest: the shipped RViz config in real RViz (under Xvfb) during a bag replay.

RViz's own status of every display (no error, every enabled display Ok and with data: markers,
map cloud, detection image, tf), the fixed frame ``map`` in the config and in RViz, tf
``map -> camera`` during the replay, and a screenshot that shows the map: the class colour of
every confirmed class in the 3D view, the detection image in its panel
(``support.rviz_view``).
"""

import os
import shutil
import sys
import tempfile
import unittest

import rospy
import rostest

# test/support (the development tooling), through the workspace's link to the repository
sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..'))
from support import reliability  # noqa: E402
from support.rviz_view import capture, check_capture  # noqa: E402
from support.session import RosSession  # noqa: E402


class RvizTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        bag = reliability.replay_bag('lab', float(rospy.get_param('~bag_seconds', 30.0)),
                                     float(rospy.get_param('~bag_rate', 10.0)))
        cls.tmp = tempfile.mkdtemp(prefix='rviz_test_')
        cls.ros = RosSession.attach(os.path.join(cls.tmp, 'ros'))
        try:
            cls.cap = capture(cls.ros, bag, os.path.join(cls.tmp, 'out'),
                              play_seconds=float(rospy.get_param('~play_seconds', 12.0)))
        except Exception:
            for name in ('rviz', 'xvfb'):
                path = cls.ros.log_path(name)
                if os.path.exists(path):
                    print('--- %s\n%s' % (path, open(path, errors='replace').read()[-3000:]))
            cls.ros.close()
            raise
        cls.checks = {name: (ok, detail) for name, ok, detail in check_capture(cls.cap)}
        for name, (ok, detail) in cls.checks.items():
            print('[%s] %s: %s' % ('ok' if ok else 'FAIL', name, detail))

    @classmethod
    def tearDownClass(cls):
        cls.ros.close()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def _check(self, name):
        ok, detail = self.checks[name]
        self.assertTrue(ok, '%s: %s' % (name, detail))

    def test_fixed_frame_is_map(self):
        self._check('fixed frame map')

    def test_no_display_in_error_and_every_display_has_data(self):
        self._check('displays ok, with data')

    def test_tf_map_to_camera_during_the_replay(self):
        self._check('tf map -> camera_color_optical_frame')

    def test_the_3d_view_shows_the_class_colours_of_the_map(self):
        self.assertGreater(len(self.cap.labels), 0, 'no confirmed object in the map')
        self._check('class colours in the 3D view')

    def test_the_detection_image_is_shown(self):
        self._check('detection image shown')


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'rviz', RvizTest)
