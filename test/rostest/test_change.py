#!/usr/bin/env python3
"""rostest: change detection live. The first visit is mapped offline into ``map_dir``; the
running world node loads it (``~load_map``); the second visit (one object removed, one moved)
is played through detection and mapping; ``~get_all_objects`` and ``~changes`` are checked
against the scenes (semantic_mapping.eval.revisit)."""

import os
import subprocess
import sys
import threading
import time
import unittest

import rosgraph
import rospy
import rostest

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import SimSource
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.eval.revisit import check_maps, truth_of_scene
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.msg import Changes
from semantic_mapping.ros.bag_writer import record_frames
from semantic_mapping.ros.conversions import msg_to_object
from semantic_mapping.ros.offline import OfflineMapper
from semantic_mapping.sim.revisit import RevisitConfig, ViewTimes, second_visit
from semantic_mapping.sim.simulator import SimConfig, Simulator
from semantic_mapping.srv import GetAllObjects, LoadMap
from semantic_mapping.world import WorldConfig, load_map

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
sys.path.insert(0, os.path.join(ROOT, 'test'))      # the development tooling, test/support
from support.session import wait_until_settled  # noqa: E402

SMALL = dict(width=320, height=240, fx=307.5, fy=307.5, cx=159.5, cy=119.5, rate=10.0)
SECONDS = 8.0


class ChangeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node('test_change')
        cls.map_dir = rospy.get_param('~map_dir')
        os.makedirs(cls.map_dir, exist_ok=True)
        c1 = SimConfig(**SMALL)
        first = SimSource(CameraConfig(sim=c1), seconds=SECONDS)
        bag1 = os.path.join(cls.map_dir, 'v1.bag')
        record_frames(first, bag1, len(first))
        c2 = SimConfig(start_time=c1.start_time + 3600.0, **SMALL)
        sim2 = Simulator(c2)
        scene2, cls.rev = second_visit(sim2.scene, RevisitConfig(remove=1, move=1, hide=False),
                                       ViewTimes(sim2, sim2.n_frames(SECONDS)))
        second = SimSource(CameraConfig(sim=c2), seconds=SECONDS, scene=scene2)
        cls.bag2 = os.path.join(cls.map_dir, 'v2.bag')
        record_frames(second, cls.bag2, len(second))
        cls.scenes = (first.sim.scene, scene2)
        OfflineMapper(DetectionConfig(backend='ground_truth'), MappingConfig(),
                      WorldConfig(), workers=0).run(bag1, os.path.join(cls.map_dir, 'first'),
                                                    progress=False)
        cls.first = load_map(os.path.join(cls.map_dir, 'first'))
        rospy.wait_for_service('/world/load_map', 60.0)
        cls.get_all = rospy.ServiceProxy('/world/get_all_objects', GetAllObjects)
        cls.loaded = rospy.ServiceProxy('/world/load_map', LoadMap)(path='first', replace=True)
        cls.changes = []
        cls.lock = threading.Lock()
        cls.sub = rospy.Subscriber('/world/changes', Changes, cls._on_change, queue_size=50)
        cls._wait_subscribed('/camera/ground_truth/instance_mask', '/detection')
        cls._wait_subscribed('/objects', '/world')
        cls._wait_subscribed('/world/changes', '/test_change', publisher=True)
        play = subprocess.run(['rosbag', 'play', '--clock', '-q', '-r',
                               str(rospy.get_param('~play_rate', 0.5)), cls.bag2],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, timeout=120)
        assert play.returncode == 0, 'rosbag play failed'
        wait_until_settled(lambda: sum(o.n_detections for o in cls.get_all(
            confirmed_only=False, include_clouds=False).objects), 40.0, 3.0)
        cls.after = [msg_to_object(o) for o in cls.get_all(confirmed_only=False,
                                                           include_clouds=True).objects]

    @classmethod
    def _on_change(cls, msg):
        with cls.lock:
            cls.changes.append(msg)

    @staticmethod
    def _wait_subscribed(topic, node, timeout=30.0, publisher=False):
        master = rosgraph.Master('/test_change')
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = master.getSystemState()
            table = dict(state[0] if publisher else state[1])
            if node in table.get(topic, []) or (publisher and table.get(topic)):
                return
            time.sleep(0.2)
        raise AssertionError('%s does not %s %s' % (node, 'publish' if publisher else
                                                    'subscribe', topic))

    def test_the_first_map_was_loaded(self):
        self.assertTrue(self.loaded.success, self.loaded.message)
        self.assertEqual(self.loaded.n_objects, len(self.first))

    def test_second_visit_removes_the_gone_and_keeps_the_rest(self):
        report = check_maps(self.first, self.after, truth_of_scene(self.scenes[0]),
                            truth_of_scene(self.scenes[1]), self.rev.to_dict())
        self.assertEqual(report.removed_left, [], report.lines())
        self.assertEqual(report.moved_wrong, [], report.lines())
        self.assertEqual(report.lost, [], report.lines())
        self.assertEqual(report.duplicates, [], report.lines())

    def test_changes_announced_the_removals(self):
        with self.lock:
            removed = [i for m in self.changes for i in m.removed]
            labels = [s for m in self.changes for s in m.removed_labels]
        ids = {o.id for o in self.after}
        self.assertTrue(removed, 'no removal on /world/changes')
        self.assertFalse(set(removed) & ids, 'announced as removed but still in the map')
        first = {o.id: o.label for o in self.first}
        self.assertEqual(labels, [first[i] for i in removed])
        with self.lock:
            stamps = [m.header.stamp.to_sec() for m in self.changes]
        self.assertTrue(all(s >= SimConfig.start_time + 3600.0 for s in stamps), stamps)


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'change', ChangeTest)
