#!/usr/bin/env python3
"""rostest: DetectionArrays into the mapping node (static tf, simulated time) -> ObjectArrays.

Each test stands alone (its own stamps, counters read against its own start): any order."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from rosgraph_msgs.msg import Clock, Log
from tf2_msgs.msg import TFMessage

from semantic_mapping.geometry import CameraIntrinsics, make_transform
from semantic_mapping.mapping.camera_model import undistort_pixels
from semantic_mapping.msg import DetectionArray, ObjectArray
from semantic_mapping.ros.conversions import cloud_to_points, frame_to_msg, matrix_to_transform
from semantic_mapping.types import DetectionFrame, Instance

INTR = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
# the static tf of mapping.test: optical z = map x, optical x = map -y, optical y = map -z
R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
t_WC = np.array([0.5, 0.0, 1.2])
MOVING = 'moving_camera_optical_frame'


class SimClock:
    """Publishes /clock every 10 ms of wall time; :meth:`set` jumps it (e.g. back, a bag loop).

    It also publishes, on /tf at each clock tick, ``map`` -> ``moving_camera`` (the static
    camera's rotation, translation ``(moving_x, 0, 1.2)``), as a bag's robot pose would come.
    """

    def __init__(self, start: float):
        self._pub = rospy.Publisher('/clock', Clock, queue_size=10)
        self._tf = rospy.Publisher('/tf', TFMessage, queue_size=10)
        self.moving_x = 0.5
        self._t = start
        self._lock = threading.Lock()
        self._run = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def set(self, t: float) -> None:
        with self._lock:
            self._t = t

    def _loop(self) -> None:
        while self._run:
            with self._lock:
                self._t += 0.01
                t = self._t
            stamp = rospy.Time.from_sec(t)
            self._pub.publish(Clock(clock=stamp))
            tf = TransformStamped()
            tf.header.stamp, tf.header.frame_id, tf.child_frame_id = stamp, 'map', MOVING
            tf.transform = matrix_to_transform(make_transform(R_WC, [self.moving_x, 0.0, 1.2]))
            self._tf.publish(TFMessage(transforms=[tf]))
            time.sleep(0.01)

    def now(self) -> float:
        with self._lock:
            return self._t

    def stop(self) -> None:
        self._run = False


def box(x, y, w, h, label, track_id):
    return Instance(class_id=56, label=label, score=0.9, box=(x, y, w, h),
                    mask=np.ones((h, w), bool), track_id=track_id)


def frame(stamp, instances, depth_m=2.0, frame_id='camera_color_optical_frame', intr=INTR):
    depth = np.full((intr.height, intr.width), int(depth_m * 1000), np.uint16)
    return frame_to_msg(DetectionFrame(stamp, frame_id, instances, depth, intr))


class MappingTest(unittest.TestCase):
    """Each test stands alone and runs in any order: :meth:`setUp` moves simulated time 5 s past
    everything sent before (every test sends stamps within 4 s of its :attr:`t0`), puts the
    moving camera back, forgets the received ObjectArrays and takes a fresh diagnostics snapshot
    that the test's counters are read against. The class holds only the connections."""

    @classmethod
    def setUpClass(cls):
        cls.clock = SimClock(1000.0)
        cls.cv = threading.Condition()
        cls.received = []
        cls.diag = {}
        cls.diag_stamp = 0.0
        cls.diag_count = 0
        cls.pub = rospy.Publisher('/detection_results', DetectionArray, queue_size=5)
        cls.sub = rospy.Subscriber('/objects', ObjectArray, cls._on_objects)
        cls.diag_sub = rospy.Subscriber('/diagnostics', DiagnosticArray, cls._on_diag)
        # both directions connected to the mapping node before the first frame
        deadline = time.monotonic() + 30.0
        while (cls.pub.get_num_connections() == 0 or cls.sub.get_num_connections() == 0) \
                and time.monotonic() < deadline:
            time.sleep(0.1)

    @classmethod
    def tearDownClass(cls):
        cls.clock.stop()

    @classmethod
    def _on_objects(cls, msg):
        with cls.cv:
            cls.received.append(msg)
            cls.cv.notify_all()

    @classmethod
    def _on_diag(cls, msg):
        for s in msg.status:
            if s.name == '/mapping':
                with cls.cv:
                    cls.diag = {kv.key: kv.value for kv in s.values}
                    cls.diag_stamp = msg.header.stamp.to_sec()
                    cls.diag_count += 1
                    cls.cv.notify_all()

    def setUp(self):
        self.clock.moving_x = 0.5
        self.t0 = self.clock.now() + 5.0
        self.clock.set(self.t0)
        with self.cv:
            del self.received[:]
        # a second of simulated time later, whatever an earlier test sent has been counted (a
        # timer catching up after the jump forward publishes at once: count time, not messages)
        self.base = self.fresh_diagnostics(self.t0 + 1.0)

    def fresh_diagnostics(self, not_before, timeout=15.0):
        """The mapping node's counters (name -> int) from the first /diagnostics status that
        arrives from now on stamped ``not_before`` (simulated seconds) or later."""
        deadline = time.monotonic() + timeout
        with self.cv:
            start = self.diag_count
            while not (self.diag_count > start and self.diag_stamp >= not_before) \
                    and time.monotonic() < deadline:
                self.cv.wait(0.2)
            self.assertTrue(self.diag_count > start and self.diag_stamp >= not_before,
                            'no /diagnostics from /mapping stamped after %.2f s in %.0f s'
                            % (not_before, timeout))
            return {k: int(v) for k, v in self.diag.items() if v.lstrip('-').isdigit()}

    def send(self, msg, timeout=15.0):
        """Publish a DetectionArray; the ObjectArray with its stamp, or None after ``timeout``."""
        self.assertGreater(self.pub.get_num_connections(), 0, 'mapping node not subscribed')
        self.pub.publish(msg)
        deadline = time.monotonic() + timeout
        with self.cv:
            while time.monotonic() < deadline:
                for m in self.received:
                    if m.header.stamp == msg.header.stamp:
                        return m
                self.cv.wait(0.1)
        return None

    def counter(self, name, at_least, timeout=15.0):
        """Wait until counter ``name`` rose by ``at_least`` since :meth:`setUp`; the rise."""
        deadline = time.monotonic() + timeout
        rise = None
        with self.cv:
            while time.monotonic() < deadline:
                rise = int(self.diag.get(name, -1)) - self.base.get(name, 0)
                if rise >= at_least:
                    return rise
                self.cv.wait(0.2)
        self.fail('counter %s rose by %s in %.0f s, expected >= %d (at the start: %s, now: %s)'
                  % (name, rise, timeout, at_least, self.base.get(name), self.diag.get(name)))

    def check_world_points(self, obj, x, y, w, h, depth_m=2.0, camera_x=0.5):
        pts = cloud_to_points(obj.cloud)
        self.assertGreaterEqual(pts.shape[0], 5)
        # the plane 2 m ahead of the camera is the plane map x = camera x + 2
        np.testing.assert_allclose(pts[:, 0], camera_x + depth_m, atol=0.01)
        # inside the box's frustum: map y = -X, map z = 1.2 - Y
        X = (np.array([x, x + w - 1]) - INTR.cx) * depth_m / INTR.fx
        Y = (np.array([y, y + h - 1]) - INTR.cy) * depth_m / INTR.fy
        self.assertTrue(np.all((pts[:, 1] >= -X[1] - 0.02) & (pts[:, 1] <= -X[0] + 0.02)))
        self.assertTrue(np.all((pts[:, 2] >= 1.2 - Y[1] - 0.02) & (pts[:, 2] <= 1.2 - Y[0] + 0.02)))
        c = obj.centroid
        cam = np.array([(x + (w - 1) / 2 - INTR.cx) * depth_m / INTR.fx,
                        (y + (h - 1) / 2 - INTR.cy) * depth_m / INTR.fy, depth_m])
        np.testing.assert_allclose([c.x, c.y, c.z], R_WC @ cam + [camera_x, 0.0, 1.2], atol=0.03)

    def test_1_objects_in_world_frame(self):
        msg = frame(self.t0 + 0.5, [box(100, 120, 120, 100, 'tv', 3),
                                    box(400, 260, 90, 80, 'chair', 8)])
        out = self.send(msg)
        self.assertIsNotNone(out, 'no ObjectArray for the frame at t0 + 0.5 s')
        self.assertEqual(out.header.frame_id, 'map')
        self.assertEqual(out.header.stamp, msg.header.stamp)
        self.assertEqual([o.label for o in out.objects], ['tv', 'chair'])
        self.assertEqual([o.track_id for o in out.objects], [3, 8])
        for o, (x, y, w, h) in zip(out.objects, [(100, 120, 120, 100), (400, 260, 90, 80)]):
            self.assertEqual(o.header.frame_id, 'map')
            self.assertEqual(o.id, 0)
            self.check_world_points(o, x, y, w, h)
        self.assertEqual(self.counter('frames_published', 1), 1)
        self.assertEqual(self.counter('objects_published', 2), 2)

    def test_2_bad_frames_dropped_node_goes_on(self):
        bad = frame(self.t0 + 1.0, [box(10, 10, 50, 50, 'cup', 1)])
        bad.camera_info.width, bad.camera_info.height = 1280, 720  # depth/colour size mismatch
        self.assertIsNone(self.send(bad, timeout=3.0))
        self.counter('frames_dropped_bad_input', 1)
        zero_f = frame(self.t0 + 1.2, [box(10, 10, 50, 50, 'cup', 1)])
        zero_f.camera_info.K = [0.0] * 9
        self.assertIsNone(self.send(zero_f, timeout=3.0))
        self.counter('frames_dropped_bad_input', 2)
        no_tf = frame(self.t0 + 1.4, [box(10, 10, 50, 50, 'cup', 1)],
                      frame_id='unknown_optical_frame')
        self.assertIsNone(self.send(no_tf, timeout=3.0))
        self.counter('frames_dropped_no_transform', 1)
        good = frame(self.t0 + 1.6, [box(300, 200, 60, 60, 'cup', 1)])
        out = self.send(good)
        self.assertIsNotNone(out, 'the node stopped mapping after bad frames')
        self.check_world_points(out.objects[0], 300, 200, 60, 60)

    def test_2_5_burst_newest_wins(self):
        insts = [box(20 + 120 * i, 100, 110, 200, 'chair', 10 + i) for i in range(5)]
        stamps = [self.t0 + 2.0 + 0.01 * i for i in range(20)]
        for t in stamps:  # far faster than the node maps them
            self.pub.publish(frame(t, insts))
        last = self.send(frame(self.t0 + 2.5, insts))
        self.assertIsNotNone(last, 'the newest frame of a burst was not mapped')
        self.assertEqual(len(last.objects), 5)
        time.sleep(1.0)
        with self.cv:
            got = [m.header.stamp.to_sec() for m in self.received]
        self.assertLess(len(got), len(stamps) + 1, 'no frame was dropped in a burst')
        self.assertEqual(got, sorted(got))
        # every frame the node received was either published or counted as dropped
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self.cv:
                d = dict(self.diag)
            n = {k: int(d.get(k, -1)) for k in ('frames_received', 'frames_published',
                                                 'frames_dropped_busy', 'frames_dropped_bad_input',
                                                 'frames_dropped_no_transform',
                                                 'frames_dropped_duplicate')}
            if n['frames_received'] == n['frames_published'] + n['frames_dropped_busy'] \
                    + n['frames_dropped_bad_input'] + n['frames_dropped_no_transform'] \
                    + n['frames_dropped_duplicate'] \
                    and n['frames_dropped_busy'] - self.base['frames_dropped_busy'] >= 1:
                return
            time.sleep(0.2)
        self.fail('frame counters do not add up after a burst, or no frame was dropped busy: '
                  '%s (at the start: %s)' % (n, self.base))

    def test_2_7_malformed_input_then_good_frame(self):
        # issue 8: malformed messages from a careless publisher; the node drops or trims them,
        # counts them, and maps the next good frame
        enc = frame(self.t0 + 3.0, [box(10, 10, 50, 50, 'cup', 1)])
        enc.depth.encoding = 'rgb8'
        self.assertIsNone(self.send(enc, timeout=3.0))
        trunc = frame(self.t0 + 3.1, [box(10, 10, 50, 50, 'cup', 1)])
        trunc.depth.data = trunc.depth.data[:1000]
        self.assertIsNone(self.send(trunc, timeout=3.0))
        self.counter('frames_dropped_bad_input', 2)
        # a NaN score and a mask that does not fit its box: only those two are left out
        mixed = frame(self.t0 + 3.2, [box(10, 10, 50, 50, 'nan', 1),
                                      box(100, 100, 40, 40, 'misfit', 2),
                                      box(300, 200, 60, 60, 'cup', 3)])
        mixed.detections[0].score = float('nan')
        mixed.detections[1].box.width = 30
        out = self.send(mixed)
        self.assertIsNotNone(out, 'a frame with two bad detections gave no ObjectArray')
        self.assertEqual([o.label for o in out.objects], ['cup'])
        self.check_world_points(out.objects[0], 300, 200, 60, 60)
        self.counter('objects_dropped_bad_score', 1)
        self.counter('objects_dropped_bad_detection', 1)
        # hundreds of detections: capped at max_detections (100), highest scores first
        many = [Instance(class_id=1, label='speck', score=0.5 + (k % 50) / 100.0,
                         box=(20 + 30 * (k % 20), 20 + 30 * (k // 20), 10, 10),
                         mask=np.ones((10, 10), bool), track_id=k) for k in range(300)]
        out = self.send(frame(self.t0 + 3.4, many))
        self.assertIsNotNone(out, 'no ObjectArray for a frame with 300 detections')
        self.assertLessEqual(len(out.objects), 100)
        self.counter('objects_dropped_too_many', 200)
        # the same frame twice: mapped once
        again = frame(self.t0 + 3.6, [box(300, 200, 60, 60, 'cup', 3)])
        self.assertIsNotNone(self.send(again))
        self.pub.publish(again)
        self.counter('frames_dropped_duplicate', 1)
        good = frame(self.t0 + 3.8, [box(200, 150, 80, 80, 'book', 4)])
        out = self.send(good)
        self.assertIsNotNone(out, 'the node stopped mapping after malformed input')
        self.check_world_points(out.objects[0], 200, 150, 80, 80)

    def test_2_8_lens_distortion_used_logged_and_unsupported_model_refused(self):
        logs = []
        sub = rospy.Subscriber('/rosout', Log, lambda m: logs.append(m) if m.name == '/mapping'
                               and 'camera model' in m.msg else None)
        try:
            lens = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, 'plumb_bob',
                                    (-0.25, 0.07, 0.0, 0.0, 0.0))
            x, y, w, h = 0, 0, 60, 50          # the image corner, where the lens moves pixels
            out = self.send(frame(self.t0 + 1.0, [box(x, y, w, h, 'cup', 1)], intr=lens))
            self.assertIsNotNone(out, 'no ObjectArray for a camera with plumb_bob distortion')
            pts = cloud_to_points(out.objects[0].cloud)
            np.testing.assert_allclose(pts[:, 0], 2.5, atol=0.01)   # the plane 2 m ahead
            # inside the frustum of the box's undistorted corner rays (map y = -X, z = 1.2 - Y)
            rays = undistort_pixels(np.array([x, x + w - 1.0]), np.array([y, y + h - 1.0]), lens)
            X, Y = rays[:, 0] * 2.0, rays[:, 1] * 2.0
            self.assertTrue(np.all((pts[:, 1] >= -X[1] - 0.02) & (pts[:, 1] <= -X[0] + 0.02)))
            self.assertTrue(np.all((pts[:, 2] >= 1.2 - Y[1] - 0.02)
                                   & (pts[:, 2] <= 1.2 - Y[0] + 0.02)))
            # barrel distortion: the corner pixel's true ray lies further out than K alone says
            self.assertGreater(pts[:, 1].max(), -(x - 319.5) * 2.0 / 525.0 + 0.05,
                               'the points lie where K alone would put them')
            odd = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, 'fisheye624',
                                   (0.1, 0.0, 0.0, 0.0))
            self.assertIsNone(self.send(frame(self.t0 + 1.2, [box(x, y, w, h, 'cup', 1)],
                                              intr=odd), timeout=3.0))
            self.counter('frames_dropped_bad_input', 1)
            out = self.send(frame(self.t0 + 1.4, [box(300, 200, 60, 60, 'cup', 1)]))
            self.assertIsNotNone(out, 'the node stopped mapping after an unsupported camera model')
            self.check_world_points(out.objects[0], 300, 200, 60, 60)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not any(
                    m.level == Log.ERROR and 'fisheye624' in m.msg for m in logs):
                time.sleep(0.1)
            texts = [m.msg for m in logs]
            self.assertTrue(any('plumb_bob distortion' in t and m.level == Log.INFO
                                for t, m in zip(texts, logs)), texts)
            self.assertTrue(any(m.level == Log.ERROR and "'fisheye624'" in m.msg
                                and 'not supported' in m.msg and 'plumb_bob' in m.msg
                                for m in logs), texts)
        finally:
            sub.unregister()

    def jump_back(self, seconds, moving_x=None):
        """Map a frame of the moving camera, then move simulated time ``seconds`` back (as
        ``rosbag play --loop`` starts over), the moving camera to ``moving_x`` (m) if given;
        returns the new time once the clock is 0.35 s past it."""
        # setUp waited until t0 + 1: the pose of the last second is this test's
        before = frame(self.clock.now() - 0.3, [box(200, 150, 80, 80, 'book', 4)],
                       frame_id=MOVING)
        out = self.send(before)
        self.assertIsNotNone(out, 'no ObjectArray for a camera on /tf')
        self.check_world_points(out.objects[0], 200, 150, 80, 80, camera_x=self.clock.moving_x)
        if moving_x is not None:
            self.clock.moving_x = moving_x
        back = self.clock.now() - seconds
        self.clock.set(back)
        # the clock thread ticks every 10 ms of wall time, slower on a loaded machine: wait
        # for it rather than for a fixed wall time
        deadline = time.time() + 10.0
        while self.clock.now() <= back + 0.35 and time.time() < deadline:
            time.sleep(0.05)
        self.assertGreater(self.clock.now(), back + 0.35)
        return back

    def test_3_bag_loop(self):
        # the pose differs at the new times, so a buffer that kept the first pass would either
        # drop the frames (tf2 ignores transforms older than it holds) or map them wrongly
        back = self.jump_back(80.0, moving_x=1.5)
        after = frame(back + 0.2, [box(200, 150, 80, 80, 'book', 4)], frame_id=MOVING,
                      depth_m=1.5)
        out = self.send(after)
        self.assertIsNotNone(out, 'no ObjectArray after time jumped back: the tf buffer still '
                                  'held the transforms of the first pass')
        self.check_world_points(out.objects[0], 200, 150, 80, 80, depth_m=1.5, camera_x=1.5)
        # and the static camera still works (static transforms survive the clear)
        out = self.send(frame(back + 0.3, [box(300, 200, 60, 60, 'cup', 1)]))
        self.assertIsNotNone(out, 'the static transform was lost when the buffer was cleared')
        self.check_world_points(out.objects[0], 300, 200, 60, 60)

    def test_4_diagnostics_survive_the_time_jump(self):
        back = self.jump_back(60.0)
        out = self.send(frame(back + 0.2, [box(300, 200, 60, 60, 'cup', 1)]))
        self.assertIsNotNone(out, 'no ObjectArray after time jumped back')
        # the counters are still published after the jump, and count it
        self.counter('tf_resets', 1, timeout=10.0)
        after = self.fresh_diagnostics(back + 1.0)
        self.assertGreaterEqual(after['frames_published'] - self.base['frames_published'], 2)


if __name__ == '__main__':
    rospy.init_node('test_mapping_node', anonymous=True)
    rostest.rosrun('semantic_mapping', 'mapping_node', MappingTest)
