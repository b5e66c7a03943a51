#!/usr/bin/env python3
"""rostest: the world node on a real master maps streamed ObjectArrays, answers every service
through ``rosservice call``, publishes its outputs, and a saved map reloads identically in a new
node (over ~load_map, and at start-up from ~map_dir). Each test stands alone: any order."""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import yaml
from sensor_msgs.msg import PointCloud2
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from semantic_mapping.msg import ObjectArray
from semantic_mapping.ros import conversions
from semantic_mapping.srv import (GetAllObjects, LoadMap, QueryObjects, RemoveObjects,
                                  SaveMap)
from semantic_mapping.types import ObjectRecord, OrientedBox

# test/support (the development tooling), through the workspace's link to the repository
sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..'))
from support import testing  # noqa: E402


def box_surface(center, size, step=0.03, seed=0):
    return testing.box_surface(center, size, step, noise=0.002, seed=seed)


def record(points, label, class_id, score, stamp):
    return ObjectRecord(label=label, class_id=class_id, score=score, points=points,
                        centroid=points.mean(axis=0).astype(np.float64), box=OrientedBox.empty(),
                        frame_id='map', stamp=stamp)


def rosservice(*args, check=True):
    out = subprocess.run(['rosservice', 'call'] + list(args), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, timeout=60)
    text = out.stdout.decode('utf-8', 'replace')
    if check and out.returncode != 0:
        raise AssertionError('rosservice call %s failed (%d): %s' % (args, out.returncode, text))
    return out.returncode, text


def parsed(text):
    return yaml.safe_load(text)


class WorldNodeTest(unittest.TestCase):
    """Each test stands alone and runs in any order: :meth:`setUp` empties ``/world`` and maps
    the same three frames into it again, with stamps after every earlier test's; a test that
    needs a node in another state (``/world_reload``, a restarted node) loads its own map into
    it. The class holds only the connections and the frames' clouds."""

    @classmethod
    def setUpClass(cls):
        cls.map_dir = rospy.get_param('~map_dir')
        cls.pub = rospy.Publisher('/objects', ObjectArray, queue_size=10)
        for name in ('/world/get_all_objects', '/world/remove_objects', '/world/load_map',
                     '/world_reload/load_map'):
            rospy.wait_for_service(name, timeout=60)
        deadline = time.monotonic() + 30
        while cls.pub.get_num_connections() == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        cls.get_all = rospy.ServiceProxy('/world/get_all_objects', GetAllObjects)
        cls.remove = rospy.ServiceProxy('/world/remove_objects', RemoveObjects)
        cls.chair = box_surface([1.0, 0.0, 0.4], (0.4, 0.4, 0.8))
        cls.table = box_surface([3.0, 1.0, 0.4], (1.0, 0.6, 0.8), seed=1)

    def setUp(self):
        # data stamps from the wall clock: later than any earlier test's, so nothing a test
        # sends is older than what the map has seen (clean-up compares against the latest)
        self.t0 = time.time()
        ids = [o.id for o in self.get_all(False, False).objects]
        if ids:
            self.assertEqual(sorted(self.remove(ids).removed), sorted(ids))
        self.assertEqual(list(self.get_all(False, False).objects), [])
        # three frames: each sees part of the chair and the whole table
        for i in range(3):
            stamp = self.t0 + 0.5 * i
            part = self.chair[self.chair[:, 0] < 1.05] if i % 2 == 0 \
                else self.chair[self.chair[:, 0] > 0.95]
            msg = ObjectArray()
            msg.header = conversions.make_header(stamp, 'map')
            msg.objects = [conversions.object_to_msg(record(part, 'chair', 56, 0.8, stamp)),
                           conversions.object_to_msg(record(self.table, 'dining table', 60, 0.6,
                                                            stamp))]
            self.pub.publish(msg)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                objs = self.get_all(False, False).objects
                if len(objs) == 2 and all(o.n_detections == i + 1 for o in objs):
                    break
                time.sleep(0.05)
            self.assertEqual([(o.label, o.n_detections) for o in objs],
                             [('chair', i + 1), ('dining table', i + 1)],
                             'frame %d of the set-up was not mapped' % i)

    def _objects(self, node='/world', clouds=True):
        return rospy.ServiceProxy(node + '/get_all_objects', GetAllObjects)(False, clouds).objects

    def _assert_same(self, a_list, b_list):
        self.assertEqual([o.id for o in a_list], [o.id for o in b_list])
        for a, b in zip(a_list, b_list):
            self.assertEqual((a.label, a.class_id, a.n_detections, a.confirmed, a.dynamic),
                             (b.label, b.class_id, b.n_detections, b.confirmed, b.dynamic))
            self.assertAlmostEqual(a.score, b.score, places=6)
            self.assertEqual(a.centroid, b.centroid)
            self.assertEqual(a.box_pose, b.box_pose)
            self.assertEqual(a.box_size, b.box_size)
            self.assertEqual(a.first_seen, b.first_seen)
            self.assertEqual(a.last_seen, b.last_seen)
            np.testing.assert_array_equal(conversions.cloud_to_points(a.cloud),
                                          conversions.cloud_to_points(b.cloud))

    def test_1_frames_are_mapped_and_merged(self):
        objs = self._objects()
        self.assertEqual(len(objs), 2, [o.label for o in objs])
        chair = [o for o in objs if o.label == 'chair'][0]
        self.assertEqual(chair.n_detections, 3)
        self.assertTrue(chair.confirmed)
        pts = conversions.cloud_to_points(chair.cloud)
        self.assertLess(pts[:, 0].min(), 0.83)    # both halves merged
        self.assertGreater(pts[:, 0].max(), 1.17)
        self.assertEqual(chair.header.frame_id, 'map')

    def test_2_services_via_rosservice(self):
        _, text = rosservice('/world/get_all_objects', '{confirmed_only: true, include_clouds: false}')
        got = parsed(text)['objects']
        self.assertEqual(sorted(o['label'] for o in got), ['chair', 'dining table'])

        _, text = rosservice('/world/query_objects', '{center: {x: 1.0, y: 0.0, z: 0.4}, '
                             'radius: 5.0, label: "", confirmed_only: false, include_clouds: false}')
        self.assertEqual([o['label'] for o in parsed(text)['objects']], ['chair', 'dining table'])
        _, text = rosservice('/world/query_objects', '{center: {x: 1.0, y: 0.0, z: 0.4}, '
                             'radius: 5.0, label: "dining table", confirmed_only: false, '
                             'include_clouds: false}')
        self.assertEqual([o['label'] for o in parsed(text)['objects']], ['dining table'])

        for radius in ('.nan', '-1.0'):
            _, text = rosservice('/world/query_objects', '{center: {x: 0, y: 0, z: 0}, radius: %s}'
                                 % radius)
            answer = parsed(text)
            self.assertFalse(answer['success'])
            self.assertEqual(answer['objects'], [])
            self.assertIn('radius must be a positive number', answer['message'])

        _, text = rosservice('/world/remove_objects', '{ids: [999]}')
        self.assertEqual(parsed(text)['not_found'], [999])
        self.assertEqual(parsed(text)['removed'], [])

        _, text = rosservice('/world/clean_up', '{}')
        self.assertEqual(parsed(text)['removed'], [])

        _, text = rosservice('/world/save_map', '{path: "../outside"}')
        res = parsed(text)
        self.assertFalse(res['success'])
        self.assertIn('outside ~map_dir', res['message'])

        _, text = rosservice('/world/load_map', '{path: "does_not_exist", replace: true}')
        res = parsed(text)
        self.assertFalse(res['success'])
        self.assertIn('no map at', res['message'])
        self.assertEqual(res['n_objects'], 2)

        _, text = rosservice('/world/save_map', '{path: "via_rosservice"}')
        self.assertTrue(parsed(text)['success'], text)
        self.assertTrue(os.path.isfile(os.path.join(self.map_dir, 'via_rosservice', 'objects.json')))
        _, text = rosservice('/world/load_map', '{path: "via_rosservice", replace: true}')
        res = parsed(text)
        self.assertTrue(res['success'], text)
        self.assertEqual(res['n_objects'], 2)
        self.assertEqual(len(self._objects()), 2)   # bad requests changed nothing

    def test_3_outputs_published(self):
        arrays = rospy.wait_for_message('/world/objects', ObjectArray, timeout=10)
        self.assertEqual(len(arrays.objects), 2)
        self.assertEqual(len(arrays.objects[0].cloud.data), 0)   # no clouds at the rate
        ma = rospy.wait_for_message('/world/markers', MarkerArray, timeout=10)
        boxes = [m for m in ma.markers if m.type == Marker.LINE_LIST]
        texts = sorted(m.text for m in ma.markers if m.type == Marker.TEXT_VIEW_FACING)
        self.assertEqual(len(boxes), 2)
        self.assertEqual(len(boxes[0].points), 24)
        self.assertTrue(texts[0].startswith('chair #'), texts)
        self.assertRegex(texts[0], r'^chair #\d+ 0\.80$')
        cloud = rospy.wait_for_message('/world/map_cloud', PointCloud2, timeout=10)
        self.assertIn('rgb', [f.name for f in cloud.fields])
        total = sum(len(conversions.cloud_to_points(o.cloud)) for o in self._objects())
        self.assertEqual(cloud.width, total)

    def test_4_saved_map_reloads_in_new_nodes(self):
        before = self._objects()
        _, text = rosservice('/world/save_map', '{path: "reload"}')
        self.assertTrue(parsed(text)['success'], text)
        # a fresh node loads it over its service
        res = rospy.ServiceProxy('/world_reload/load_map', LoadMap)('reload', True)
        self.assertTrue(res.success, res.message)
        self._assert_same(before, self._objects('/world_reload'))
        # a node started on a map_dir with a saved map loads it at start-up
        _, text = rosservice('/world/save_map', '{path: "restart"}')
        self.assertTrue(parsed(text)['success'], text)
        proc = subprocess.Popen(
            ['rosrun', 'semantic_mapping', 'world_node', '__name:=world_restart',
             '_map_dir:=%s' % os.path.join(self.map_dir, 'restart'), '_save_on_shutdown:=false',
             '~observations:=/world_restart_unused'], start_new_session=True)
        try:
            rospy.wait_for_service('/world_restart/get_all_objects', timeout=60)
            self._assert_same(before, self._objects('/world_restart'))
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(20)

    def test_5_remove_deletes_markers(self):
        objs = self._objects(clouds=False)
        table = [o for o in objs if o.label == 'dining table'][0]
        # a viewer that listens all along (as RViz does): it has drawn the table ...
        arrays = []
        cv = threading.Condition()

        def on_markers(msg):
            with cv:
                arrays.append(msg)
                cv.notify_all()
        sub = rospy.Subscriber('/world/markers', MarkerArray, on_markers)
        self.addCleanup(sub.unregister)

        def wait_for(pred, what, start=0):
            deadline = time.monotonic() + 10
            with cv:
                while time.monotonic() < deadline:
                    for k in range(start, len(arrays)):
                        if any(pred(m) for m in arrays[k].markers):
                            return k
                    cv.wait(0.2)
            self.fail('no MarkerArray %s in 10 s' % what)
        drawn = wait_for(lambda m: m.action == Marker.ADD and m.id == table.id
                         and m.type == Marker.LINE_LIST, 'drawing the table')
        # ... and after the removal a later array deletes its box and its label
        _, text = rosservice('/world/remove_objects', '{ids: [%d, %d]}' % (table.id, table.id))
        self.assertEqual(parsed(text)['removed'], [table.id])
        k = wait_for(lambda m: m.action == Marker.DELETE and m.id == table.id,
                     'deleting the table', drawn + 1)
        self.assertEqual(sorted(m.ns for m in arrays[k].markers
                                if m.action == Marker.DELETE and m.id == table.id),
                         ['boxes', 'labels'])
        self.assertEqual([o.label for o in self._objects(clouds=False)], ['chair'])

    def _fingerprint(self):
        return [(o.id, o.label, o.n_detections, o.score, tuple(o.box_size.__getstate__()),
                 len(o.cloud.data)) for o in self._objects()]

    def test_6_bad_requests_and_inputs_change_nothing(self):
        before = self._fingerprint()
        save = rospy.ServiceProxy('/world/save_map', SaveMap)
        load = rospy.ServiceProxy('/world/load_map', LoadMap)
        query = rospy.ServiceProxy('/world/query_objects', QueryObjects)
        remove = rospy.ServiceProxy('/world/remove_objects', RemoveObjects)
        outside = os.path.join(os.path.dirname(os.path.realpath(self.map_dir)), 'outside_maps')
        os.makedirs(outside, exist_ok=True)
        self.addCleanup(shutil.rmtree, outside, True)
        link = os.path.join(self.map_dir, 'escape')
        if not os.path.lexists(link):
            os.symlink(outside, link)
            self.addCleanup(os.remove, link)
        for path in ('..', '../outside_maps', outside, '/tmp', 'escape', 'escape/x', 'a\0b'):
            res = save(path)
            self.assertFalse(res.success, path)
            self.assertTrue('outside ~map_dir' in res.message or 'NUL' in res.message,
                            res.message)
            res = load(path, True)
            self.assertFalse(res.success, path)
            self.assertEqual(res.n_objects, len(before))
        self.assertEqual(os.listdir(outside), [])          # nothing written out there
        # a place inside map_dir that cannot be written (a file where a directory must be)
        with open(os.path.join(self.map_dir, 'blocker'), 'w') as f:
            f.write('a file')
        self.addCleanup(os.remove, os.path.join(self.map_dir, 'blocker'))
        for path in ('blocker', 'blocker/map'):
            res = save(path)
            self.assertFalse(res.success, path)
            self.assertIn('could not save the map', res.message)
            self.assertIn('previous map there is intact', res.message)
        # a corrupted map inside map_dir: refused with the reason, the map unchanged
        broken = os.path.join(self.map_dir, 'broken')
        os.makedirs(broken, exist_ok=True)
        self.addCleanup(shutil.rmtree, broken, True)
        with open(os.path.join(broken, 'objects.json'), 'w') as f:
            f.write('{"format": "semantic_mapping/world_map", "version": 1, "objects": [')
        res = load('broken', True)
        self.assertFalse(res.success)
        self.assertIn('not valid JSON', res.message)
        self.assertIn('unchanged', res.message)
        # odd labels and huge or bad radii
        for label in ('тумба 椅子 🪑', 'say "hi"\nnext line', "it's", 'x' * 100000):
            res = query(Point(0, 0, 0), 1e300, label, False, False)
            self.assertTrue(res.success, res.message)
            self.assertEqual(res.objects, [])
        res = query(Point(0, 0, 0), float('inf'), '', False, False)
        self.assertEqual(len(res.objects), len(before))
        for radius in (float('nan'), -1.0, 0.0):
            self.assertFalse(query(Point(0, 0, 0), radius, '', False, True).success)
        res = query(Point(float('nan'), 0, 0), 1.0, '', False, False)
        self.assertFalse(res.success)
        self.assertIn('center', res.message)
        # 100 000 unknown IDs (and duplicates) in one request
        ids = list(range(10 ** 6, 10 ** 6 + 100000)) + [10 ** 6] * 10
        t0 = time.monotonic()
        res = remove(ids)
        self.assertLess(time.monotonic() - t0, 30.0)
        self.assertEqual(list(res.removed), [])
        self.assertEqual(len(res.not_found), 100000)
        # bad observations: wrong frame, only NaN points, NaN score, empty cloud
        chair = [o for o in self._objects() if o.label == 'chair'][0]
        pts = conversions.cloud_to_points(chair.cloud)
        nan = np.full_like(pts, np.nan)
        bad = [('odom', pts, 0.8), ('map', nan, 0.8), ('map', pts, float('nan')),
               ('map', pts[:0], 0.8)]
        for frame, p, score in bad:
            msg = ObjectArray()
            msg.header = conversions.make_header(self.t0 + 10.0, frame)
            msg.objects = [conversions.object_to_msg(record(p, 'chair', 56, score,
                                                            self.t0 + 10.0))]
            msg.objects[0].header.frame_id = frame
            self.pub.publish(msg)
            time.sleep(0.3)
        time.sleep(0.5)
        self.assertEqual(self._fingerprint(), before)
        # the node is alive and still maps
        msg = ObjectArray()
        msg.header = conversions.make_header(self.t0 + 11.0, 'map')
        msg.objects = [conversions.object_to_msg(record(pts, 'chair', 56, 0.8, self.t0 + 11.0))]
        self.pub.publish(msg)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            now = [o for o in self._objects(clouds=False) if o.id == chair.id]
            if now and now[0].n_detections == chair.n_detections + 1:
                break
            time.sleep(0.1)
        self.assertEqual(now[0].n_detections, chair.n_detections + 1)

    def test_7_include_clouds_on_a_big_map(self):
        # 300 objects of 4000 points (14 MB of clouds) loaded into the spare node
        from semantic_mapping.world import save_map
        from semantic_mapping.world.model import MappedObject
        rng = np.random.default_rng(0)
        objs = []
        for i in range(300):
            pts = (rng.uniform(-0.3, 0.3, (4000, 3)) + [1.5 * (i % 20), 1.5 * (i // 20), 0.4])
            pts = pts.astype(np.float32)
            objs.append(MappedObject(id=i + 1, points=pts, centroid=pts.mean(0).astype(float),
                                     box=OrientedBox(pts.mean(0).astype(float), np.eye(3),
                                                     np.full(3, 0.6)),
                                     votes={}, label='crate', n_detections=3, confirmed=True))
        save_map(os.path.join(self.map_dir, 'big'), objs, next_id=301)
        res = rospy.ServiceProxy('/world_reload/load_map', LoadMap)('big', True)
        self.assertTrue(res.success, res.message)
        self.assertEqual(res.n_objects, 300)
        t0 = time.monotonic()
        got = self._objects('/world_reload', clouds=True)
        took = time.monotonic() - t0
        self.assertEqual(len(got), 300)
        self.assertEqual(sum(o.cloud.width for o in got), 300 * 4000)
        self.assertLess(took, 30.0)
        none = self._objects('/world_reload', clouds=False)
        self.assertEqual([len(o.cloud.data) for o in none], [0] * 300)
        q = rospy.ServiceProxy('/world_reload/query_objects', QueryObjects)(
            Point(0, 0, 0.4), 2.0, '', False, True)
        self.assertTrue(q.success)
        self.assertEqual([o.cloud.width for o in q.objects], [4000] * len(q.objects))
        self.assertGreater(len(q.objects), 0)


if __name__ == '__main__':
    rospy.init_node('test_world_node', anonymous=True)
    rostest.rosrun('semantic_mapping', 'world_node', WorldNodeTest)
