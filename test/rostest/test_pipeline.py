#!/usr/bin/env python3
"""rostest: the whole pipeline on a short simulator bag, checked through the world's services
against the scene's ground truth (labels and positions within a tolerance)."""

import os
import shutil
import subprocess
import sys
import tempfile
import time
import unittest

import numpy as np
import rosgraph
import rospy
import rostest
from geometry_msgs.msg import Point

from semantic_mapping.eval.labelcloud import points_in_box, read_labels
from semantic_mapping.srv import GetAllObjects, QueryObjects

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support
from support.session import wait_until_settled  # noqa: E402


class PipelineTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix='pipeline_test_')
        cls.bag = os.path.join(cls.tmp, 'lab.bag')
        seconds = rospy.get_param('~seconds', 4.0)
        rate = rospy.get_param('~sim_rate', 15.0)
        subprocess.run([sys.executable, os.path.join(ROOT, 'tools', 'make_sim_bag'), '--scene',
                        'lab', '--seconds', str(seconds), '--rate', str(rate), '--gt-every', '3',
                        '--out', cls.bag], check=True, stdout=subprocess.DEVNULL, timeout=120)
        cls.truth = read_labels(os.path.join(cls.tmp, 'lab_gt', 'labels.json')).boxes
        rospy.wait_for_service('/world/get_all_objects', 60.0)
        rospy.wait_for_service('/world/query_objects', 60.0)
        cls.get_all = rospy.ServiceProxy('/world/get_all_objects', GetAllObjects)
        cls.query = rospy.ServiceProxy('/world/query_objects', QueryObjects)
        cls._wait_subscribed('/camera/ground_truth/instance_mask', '/detection')
        cls._wait_subscribed('/objects', '/world')
        play = subprocess.run(['rosbag', 'play', '--clock', '-q', '-r',
                               str(rospy.get_param('~play_rate', 0.5)), cls.bag],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, timeout=120)
        assert play.returncode == 0, 'rosbag play failed'
        cls.objects = cls._settled()

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    @staticmethod
    def _wait_subscribed(topic, node, timeout=30.0):
        master = rosgraph.Master('/test_pipeline')
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            subs = dict(master.getSystemState()[1])
            if node in subs.get(topic, []):
                return
            time.sleep(0.2)
        raise AssertionError('%s does not subscribe %s' % (node, topic))

    @classmethod
    def _settled(cls, quiet=3.0, timeout=40.0):
        """The confirmed objects once the map has not changed for ``quiet`` seconds."""
        def state():
            objs = cls.get_all(confirmed_only=False, include_clouds=False).objects
            return len(objs), sum(o.n_detections for o in objs)
        wait_until_settled(state, timeout, quiet)
        return cls.get_all(confirmed_only=True, include_clouds=False).objects

    def _true_box(self, obj):
        """The annotated box of the object's label that its centroid lies in (with the
        tolerance as margin), or None."""
        tol = rospy.get_param('~tolerance', 0.25)
        c = np.array([[obj.centroid.x, obj.centroid.y, obj.centroid.z]])
        inside = [b for b in self.truth if b.label == obj.label and points_in_box(c, b, tol)[0]]
        return inside[0] if inside else None

    def test_map_objects_are_true_objects(self):
        self.assertGreaterEqual(len(self.objects), 3, 'too few confirmed objects: %s'
                                % [(o.id, o.label) for o in self.objects])
        wrong = [(o.id, o.label, round(o.centroid.x, 2), round(o.centroid.y, 2))
                 for o in self.objects if self._true_box(o) is None]
        self.assertEqual(wrong, [], 'map objects with no true object of their label there')

    def test_no_object_is_mapped_twice(self):
        boxes = [self._true_box(o) for o in self.objects]
        ids = [id(b) for b in boxes if b is not None]
        self.assertEqual(len(ids), len(set(ids)), 'one true object became several map objects')

    def test_query_finds_the_object_at_its_place(self):
        for o in self.objects:
            found = self.query(center=Point(o.centroid.x, o.centroid.y, o.centroid.z), radius=0.3,
                               label=o.label, confirmed_only=True, include_clouds=False).objects
            self.assertTrue(found and found[0].id == o.id, 'query at object %d (%s) returned %s'
                            % (o.id, o.label, [f.id for f in found]))
        far = self.query(center=Point(100.0, 100.0, 0.0), radius=1.0, label='',
                         confirmed_only=False, include_clouds=False).objects
        self.assertEqual(far, [])


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'pipeline', PipelineTest)
