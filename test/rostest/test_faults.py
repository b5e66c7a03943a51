#!/usr/bin/env python3
"""rostest: faults of the live pipeline on a replayed simulator bag (real master, the real
detection (ground-truth backend), mapping and world nodes, each in its own roslaunch).

- The world node, autosaving into ``map_dir``, is SIGKILLed during the replay right after an
  autosave: the file holds every object of a map snapshot taken before that autosave began;
  the restarted node reloads exactly the file, and objects created afterwards get new IDs.
- Detection and then mapping are SIGKILLed during a (looped) replay and started again: the
  world node keeps running with its map unchanged while they are down, and the map grows again
  once they are back.
- A crash during a save: the world node, saving a 40-object map every 0.05 s, is SIGKILLed at
  random moments and restarted; and a crash between the save's two renames (the state built
  on disk as the kill would leave it). Every restart comes up with the whole map.
"""

import os
import random
import shutil
import sys
import tempfile
import time
import unittest

import numpy as np
import rospy
import rostest

from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel, read_map, save_map
from semantic_mapping.world import persistence

# test/support (the development tooling), through the workspace's link to the repository
sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..'))
from support import reliability  # noqa: E402
from support.reliability import Pipeline, lost_objects  # noqa: E402
from support.session import RosSession, wait_until_settled  # noqa: E402
from support.testing import box_surface  # noqa: E402
from support.world_client import WorldClient, summary  # noqa: E402


def _wait(cond, timeout, what, interval=0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError('timed out after %.0f s waiting for %s' % (timeout, what))


class FaultsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.rate = float(rospy.get_param('~play_rate', 1.0))
        cls.period = float(rospy.get_param('~autosave_period', 2.0))
        cls.bag = reliability.replay_bag('lab', float(rospy.get_param('~bag_seconds', 30.0)),
                                         float(rospy.get_param('~bag_rate', 10.0)))
        cls.tmp = tempfile.mkdtemp(prefix='faults_test_')
        cls.ros = RosSession.attach(os.path.join(cls.tmp, 'ros'))

    @classmethod
    def tearDownClass(cls):
        cls.ros.close()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def setUp(self):
        self.pipe = None
        self.play = None

    def tearDown(self):
        if self.play is not None:
            self.ros.stop(self.play)
        if self.pipe is not None:
            self.pipe.stop_all()

    def _world_log_problems(self):
        return reliability.log_problems(self.ros.env['ROS_LOG_DIR'])

    # -------------------------------------------------------------------------- world kill
    def test_world_sigkill_after_autosave_reloads_the_map(self):
        map_dir = os.path.join(self.tmp, 'maps')
        os.makedirs(map_dir)
        self.pipe = Pipeline(self.ros, ['map_dir:=%s' % map_dir,
                                        'autosave_period:=%g' % self.period])
        self.pipe.start_all()
        client = WorldClient()
        first_part = 14.0
        self.play = reliability.play(self.ros, self.bag, self.rate, duration=first_part)
        _wait(lambda: len(client.get_all(confirmed_only=True)) >= 3, 60.0 / self.rate,
              'three confirmed objects')
        # a snapshot taken right after one autosave completed, then the next autosave (whose
        # map is later than the snapshot), then SIGKILL at once
        before, world_pid = reliability.kill_world_after_autosave(self.pipe, client, map_dir,
                                                                  self.period)
        self.assertTrue(self.play.poll() is None, 'the bag ended before the kill: not mid-run')
        saved = read_map(map_dir)
        saved_objs = {o.id: o for o in saved.objects}
        self.assertGreaterEqual(sum(o['confirmed'] for o in before.values()), 3)
        for oid, o in before.items():
            s = saved_objs.get(oid)
            if o['confirmed'] and s is not None:
                self.assertAlmostEqual(s.first_seen, o['first_seen'], places=3)
                self.assertGreaterEqual(s.n_detections, o['n_detections'])
        lost, _ = lost_objects(before, {i: summary(x) for i, x in saved_objs.items()})
        self.assertEqual([(i, before[i]['label']) for i in lost], [],
                         'confirmed before the last autosave, missing from the saved map (pid %d '
                         'killed)' % world_pid)

        # restart once the first part of the bag has ended: the node must load the file as is
        self.play.wait(60.0 / self.rate)
        time.sleep(1.0)
        self.pipe.start('/world')
        self.pipe.wait_ready(nodes=['/world'])
        reloaded = client.snapshot()
        self.assertEqual(sorted(reloaded), sorted(saved_objs))
        for oid, s in saved_objs.items():
            r = reloaded[oid]
            self.assertEqual((r['label'], r['n_detections'], r['confirmed']),
                             (s.label, s.n_detections, s.confirmed), 'object %d' % oid)

        # the rest of the bag: new objects get IDs the saved map never used
        self.play = reliability.play(self.ros, self.bag, self.rate, start=first_part)
        self.play.wait(120.0 / self.rate)
        final = client.settled()
        new = sorted(set(final) - set(saved_objs))
        self.assertTrue(new, 'no new object after the restart: the ID check would be empty')
        self.assertGreaterEqual(min(new), saved.next_id, 'new IDs %s, saved next_id %d'
                                % (new, saved.next_id))
        for oid in set(final) & set(saved_objs):
            self.assertLessEqual(final[oid]['first_seen'], saved_objs[oid].first_seen + 1e-3,
                                 'object %d is a new object under an old ID' % oid)
        self.assertEqual(self._world_log_problems(), [])

    # ------------------------------------------------------------- detection / mapping kill
    def test_detection_and_mapping_restart_during_replay(self):
        self.pipe = Pipeline(self.ros)
        self.pipe.start_all()
        client = WorldClient()
        world_pid = self.pipe.pid('/world')
        self.play = reliability.play(self.ros, self.bag, self.rate, loop=True)

        def detections():
            return sum(o['n_detections'] for o in client.snapshot().values())
        _wait(lambda: len(client.get_all(confirmed_only=True)) >= 3, 60.0 / self.rate,
              'three confirmed objects')
        for node in ('/detection', '/mapping'):
            self.pipe.sigkill(node)
            # frames already on their way arrive; then nothing may change
            wait_until_settled(client.snapshot, 20.0, 2.0)
            down = client.snapshot()
            time.sleep(4.0)
            still = client.snapshot()
            self.assertEqual(still, down, 'the map changed while %s was down' % node)
            self.assertEqual(self.pipe.pid('/world'), world_pid, 'the world node restarted')
            self.pipe.start(node)
            self.pipe.wait_ready(nodes=[node])
            total = sum(o['n_detections'] for o in still.values())
            _wait(lambda: detections() >= total + 20, 60.0 / self.rate,
                  'the map to grow after %s came back (from %d detections)' % (node, total))
            after = client.snapshot()
            lost, _ = lost_objects(still, after)
            self.assertEqual([(i, still[i]['label']) for i in lost], [],
                             'confirmed objects lost after %s came back' % node)
        self.assertEqual(self.pipe.pid('/world'), world_pid)
        self.assertEqual(self._world_log_problems(), [])

    # ------------------------------------------------------------------- crash during save
    @staticmethod
    def _synthetic_map(path, n=40):
        """Save a map of ``n`` separate box-shaped chairs at ``path``; returns their IDs."""
        model = WorldModel(WorldConfig())
        for i in range(n):
            pts = box_surface((2.0 * (i % 8), 2.0 * (i // 8), 0.5), (0.5, 0.5, 1.0))
            rec = ObjectRecord(label='chair', class_id=56, score=0.9, points=pts,
                               centroid=pts.mean(axis=0).astype(np.float64),
                               box=OrientedBox.empty(), stamp=1.0 + i)
            model.update([rec], 1.0 + i)
        save_map(path, model.objects(), next_id=model.next_id)
        return sorted(o.id for o in model.objects())

    def test_world_sigkill_during_saves_leaves_a_whole_map(self):
        map_dir = os.path.join(self.tmp, 'maps_saving')
        ids = self._synthetic_map(map_dir)
        self.assertEqual(len(ids), 40)
        self.pipe = Pipeline(self.ros, ['map_dir:=%s' % map_dir, 'autosave_period:=0.05'])
        rng = random.Random(0)
        for cycle in range(int(rospy.get_param('~save_kills', 5))):
            self.pipe.start('/world')
            self.pipe.wait_ready(nodes=['/world'])
            client = WorldClient()
            self.assertEqual(sorted(client.snapshot()), ids, 'restart %d' % cycle)
            time.sleep(rng.uniform(0.2, 1.0))       # saving every 0.05 s: the kill hits one
            self.pipe.sigkill('/world')
            self.assertEqual(sorted(o.id for o in read_map(map_dir).objects), ids,
                             'after kill %d' % (cycle + 1))
        self.assertEqual(self._world_log_problems(), [])

    def test_world_start_after_a_crash_between_the_save_renames(self):
        # save_map swaps the new map in with rename(D, .D.old), rename(.D.saving, D): the state
        # a kill between the two leaves is built here (the sibling names are the module's)
        map_dir = os.path.join(self.tmp, 'maps_renames')
        ids = self._synthetic_map(map_dir, 5)
        tmp, old = persistence._siblings(map_dir)
        self._synthetic_map(tmp, 5)
        os.rename(map_dir, old)
        self.pipe = Pipeline(self.ros, ['map_dir:=%s' % map_dir, 'autosave_period:=0.5'])
        self.pipe.start('/world')
        self.pipe.wait_ready(nodes=['/world'])
        client = WorldClient()
        self.assertEqual(sorted(client.snapshot()), ids, 'the node did not load the map')
        time.sleep(1.5)                              # autosaves happened
        self.assertEqual(sorted(o.id for o in read_map(map_dir).objects), ids,
                         'the map on disk after the autosaves')


if __name__ == '__main__':
    rostest.rosrun('semantic_mapping', 'faults', FaultsTest)
