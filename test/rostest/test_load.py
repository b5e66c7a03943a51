#!/usr/bin/env python3
"""rostest: the world node's services under load while a bag streams (real master, the real
detection (ground-truth backend), mapping and world nodes).

Several client processes call query / get_all / remove / clean_up in a tight loop for a
bounded time while ``rosbag play --clock -l`` streams the lab scene. Afterwards: no call
failed, no node logged an exception, no removed ID came back in an answer to a later call (an
object seen again is a new object with a new ID), and the settled map is consistent (IDs
unique, confirmed flags, queries agree with the object list). The p50 / p99 latency per
service is printed (the long run, 4 clients x 60 s, is ``scripts/stress.py``).
"""

import os
import shutil
import sys
import tempfile
import time
import unittest

import rospy
import rostest

# test/support (the development tooling), through the workspace's link to the repository
sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..'))
from support import reliability  # noqa: E402
from support.reliability import Pipeline  # noqa: E402
from support.session import RosSession  # noqa: E402
from support.world_client import WorldClient  # noqa: E402


class LoadTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.bag = reliability.replay_bag('lab', float(rospy.get_param('~bag_seconds', 30.0)),
                                         float(rospy.get_param('~bag_rate', 10.0)))
        cls.tmp = tempfile.mkdtemp(prefix='load_test_')
        cls.ros = RosSession.attach(os.path.join(cls.tmp, 'ros'))
        cls.pipe = Pipeline(cls.ros)
        cls.play = None
        try:
            cls.pipe.start_all()
            cls.client = WorldClient()
            cls.play = reliability.play(cls.ros, cls.bag, float(rospy.get_param('~play_rate', 3.0)),
                                        loop=True)
            deadline = time.monotonic() + 60.0
            while len(cls.client.get_all()) < 5 and time.monotonic() < deadline:
                time.sleep(0.2)
            cls.objects_at_start = len(cls.client.get_all())
            cls.results = reliability.run_clients(
                cls.ros, int(rospy.get_param('~clients', 3)),
                float(rospy.get_param('~seconds', 15.0)), os.path.join(cls.tmp, 'clients'),
                remove_every=float(rospy.get_param('~remove_every', 1.0)))
            cls.ros.stop(cls.play)
            cls.play = None
            cls.final = cls.client.settled()
            cls.table = reliability.latency_table(cls.results)
            print('\nload: %d objects when the clients started, %d at the end; %d removed'
                  % (cls.objects_at_start, len(cls.final), len(reliability.removed_ids(cls.results))))
            for op in sorted(cls.table):
                t = cls.table[op]
                print('  %-9s %5d calls  %d failed  p50 %7.1f ms  p99 %7.1f ms  max %7.1f ms'
                      % (op, t['calls'], t['failed'], t['p50_ms'], t['p99_ms'], t['max_ms']))
        except Exception:
            cls.tearDownClass()
            raise

    @classmethod
    def tearDownClass(cls):
        if cls.play is not None:
            cls.ros.stop(cls.play)
        cls.pipe.stop_all()
        cls.ros.close()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_clients_made_calls_and_none_failed(self):
        self.assertGreaterEqual(self.objects_at_start, 5, 'the map never had 5 objects')
        per_client = [len(r['calls']) for r in self.results]
        self.assertTrue(all(n >= 20 for n in per_client), 'calls per client: %s' % per_client)
        failed = [p for p in reliability.load_problems(self.results) if 'failed' in p]
        self.assertEqual(failed, [])
        for op in ('query', 'get_all', 'remove', 'clean_up'):
            self.assertGreater(self.table.get(op, {}).get('calls', 0), 0, 'no %s call' % op)

    def test_removed_objects_do_not_come_back(self):
        removed = reliability.removed_ids(self.results)
        self.assertTrue(removed, 'nothing was removed: the check would be empty')
        back = [p for p in reliability.load_problems(self.results) if 'failed' not in p]
        self.assertEqual(back, [])
        self.assertEqual(sorted(set(removed) & set(self.final)), [],
                         'removed objects in the final map')

    def test_map_is_consistent_afterwards(self):
        self.assertTrue(self.final, 'the map is empty after the load')
        self.assertEqual(reliability.consistency_problems(self.client), [])

    def test_no_exception_in_any_node_log(self):
        self.assertEqual(reliability.log_problems(self.ros.env['ROS_LOG_DIR']), [])


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'load', LoadTest)
