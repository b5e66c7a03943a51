"""The mapping node: ``DetectionArray`` -> one world-frame ``ObjectArray`` per frame.

Topics (private names; ``launch/mapping.launch`` remaps them):

* ``~detections`` (in, ``semantic_mapping/DetectionArray``): masks, depth and camera_info of one
  colour frame (public name ``/detection_results``).
* ``~objects`` (out, ``semantic_mapping/ObjectArray``): the frame's objects, header = world frame
  and the input stamp; each object has id 0, the detection's label, class id, score and track
  id, its cleaned cloud, centroid and box (public name ``/objects``).

Split in three so that the work can be tested and benchmarked without a master:
:class:`ResettingTfListener` (fills a tf2 buffer; clears it when time jumps backwards),
:class:`MappingProcessor` (message -> ObjectArray message, tf2 lookup included; no publishers
or subscribers) and :class:`MappingNode` (subscriber, bounded newest-wins queue, worker thread,
publisher, diagnostics).
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
import rospy
import tf2_py as tf2
import tf2_ros
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.mapping import FrameError, FrameResult, MappingConfig, map_frame
from semantic_mapping.mapping.camera_model import describe as describe_camera_model
from semantic_mapping.msg import DetectionArray, FrameView, ObjectArray
from semantic_mapping.ros.conversions import (ConversionError, msg_to_frame_skipping,
                                              object_to_msg, stamp_to_sec, transform_to_matrix,
                                              view_to_msg)
from semantic_mapping.ros.diagnostics import StatsPublisher
from semantic_mapping.ros.worker import RECV_BUFFER, KeyedThrottle, LatestWorker
from semantic_mapping.timing import StageStats
from semantic_mapping.types import DetectionFrame
from semantic_mapping.world.change import DepthView

#: Counters the node publishes on /diagnostics (all start at 0).
COUNTERS = ('frames_received', 'frames_published', 'frames_dropped_busy',
            'frames_dropped_bad_input', 'frames_dropped_no_transform',
            'frames_dropped_duplicate', 'objects_received', 'objects_published',
            'objects_dropped_too_few_points', 'objects_dropped_low_score',
            'objects_dropped_bad_score', 'objects_dropped_bad_detection',
            'objects_dropped_too_many', 'points_mask', 'points_projected', 'points_voxel',
            'points_sor', 'points_ror', 'tf_resets', 'warnings', 'views_published')


class DropFrame(Exception):
    """A frame cannot be mapped. ``reason`` is the counter suffix (``bad_input``,
    ``no_transform``); the text says what was wrong, with frames and stamps, and what to do.
    ``key`` is the kind of problem its log line is throttled by (default: ``reason``);
    ``error``: logged as an error (a configuration the node cannot work with), not a warning."""

    def __init__(self, reason: str, text: str, key: str = '', error: bool = False):
        super().__init__(text)
        self.reason = reason
        self.key = key or reason
        self.error = error


class DuplicateGuard:
    """Recognizes a frame that was already handled: the same camera frame and stamp as the
    previous one (a detection node restarted mid-frame, two detection nodes on one topic, a
    bag with repeated messages). Mapping it again would count the same view twice in the
    world model."""

    def __init__(self):
        self._last: Optional[Tuple[str, int, int]] = None

    def seen(self, frame_id: str, stamp) -> bool:
        """Whether ``(frame_id, stamp)`` (a ``rospy.Time``, compared to the nanosecond) equals the
        previous call's; this call's becomes the previous one either way."""
        key = (frame_id, int(stamp.secs), int(stamp.nsecs))
        dup = key == self._last
        self._last = key
        return dup

    def reset(self) -> None:
        """Forget the previous frame, so that the next one is never a duplicate."""
        self._last = None


class ResettingTfListener:
    """Fills ``buffer`` from ``/tf`` and ``/tf_static``, like ``tf2_ros.TransformListener``, and
    clears it when time jumps backwards: ROS time (``rosbag play --loop --clock`` with
    ``use_sim_time``), or the stamps of one child frame on ``/tf`` by more than ``stamp_jump``
    seconds (a looping bag without simulated time), or on :meth:`reset`.

    Without the clear, tf2 ignores the replayed transforms as older than what it holds and
    every frame after the loop is dropped. tf2's ``clear()`` keeps static transforms (which
    are latched and not sent again). ``on_reset`` is called after each clear; ``resets``
    counts them.
    """

    def __init__(self, buffer: tf2_ros.Buffer, stamp_jump: float = 1.0,
                 on_reset: Optional[Callable[[], None]] = None):
        self.buffer = buffer
        self.stamp_jump = rospy.Duration.from_sec(stamp_jump)
        self.on_reset = on_reset
        self.resets = 0
        self._lock = threading.Lock()
        self._latest: Dict[str, rospy.Time] = {}
        self._last_now = rospy.Time.now()
        self._subs = [rospy.Subscriber('/tf', TFMessage, self._on_tf, queue_size=100),
                      rospy.Subscriber('/tf_static', TFMessage, self._on_tf_static,
                                       queue_size=100)]

    def check_time(self) -> None:
        """Reset when ROS time is earlier than at the previous call."""
        now = rospy.Time.now()
        with self._lock:
            jumped = now < self._last_now
            back = (self._last_now - now).to_sec()
            self._last_now = now
        if jumped:
            self.reset('ROS time jumped back %.3f s (bag loop?)' % back)

    def reset(self, why: str) -> None:
        """Clear the buffer (static transforms kept) and the newest stamp per child frame, count it
        in ``resets``, log a warning that gives ``why``, then call ``on_reset``."""
        with self._lock:
            self.buffer.clear()
            self._latest.clear()
            self.resets += 1
        rospy.logwarn('%s: cleared the tf buffer (static transforms kept): %s',
                      rospy.get_name(), why)
        if self.on_reset is not None:
            self.on_reset()

    def _on_tf(self, msg: TFMessage) -> None:
        """``/tf``: check for a ROS time jump, then put each transform into the buffer (authority:
        the publisher's caller id); a stamp more than ``stamp_jump`` older than the newest of its
        child frame resets the buffer first."""
        self.check_time()
        who = getattr(msg, '_connection_header', {}).get('callerid', 'default_authority')
        for t in msg.transforms:
            last = self._latest.get(t.child_frame_id)
            if last is not None and t.header.stamp + self.stamp_jump < last:
                self.reset('transform %s -> %s jumped back from %.3f to %.3f s (bag loop?)'
                           % (t.header.frame_id, t.child_frame_id, last.to_sec(),
                              t.header.stamp.to_sec()))
            with self._lock:
                self.buffer.set_transform(t, who)
                if last is None or t.header.stamp > last:
                    self._latest[t.child_frame_id] = t.header.stamp

    def _on_tf_static(self, msg: TFMessage) -> None:
        self.check_time()
        who = getattr(msg, '_connection_header', {}).get('callerid', 'default_authority')
        with self._lock:
            for t in msg.transforms:
                self.buffer.set_transform_static(t, who)

    def unregister(self) -> None:
        """Unsubscribe from ``/tf`` and ``/tf_static``; the buffer keeps what it holds."""
        for s in self._subs:
            s.unregister()


class MappingProcessor:
    """DetectionArray -> ObjectArray with ``T_world_camera`` from a tf2 buffer (no ROS graph).

    Stages timed into ``stats``: ``convert``, ``tf``, ``project``, ``filter``, ``box``,
    ``to_msg``, ``view`` (the depth summary, ``view_cell`` > 0) and ``total``; the counters
    of :data:`COUNTERS` for objects and points.

    The camera model (pinhole, or the lens distortion of camera_info's D with
    ``cfg.undistort``) is checked whenever the frames' intrinsics change: ``log_camera(text,
    error)`` gets one line saying which model back-projection uses
    (:func:`~semantic_mapping.mapping.camera_model.describe`; ``error`` False) or why the
    model cannot be used (``error`` True); an unsupported distortion model drops every frame
    with it (:class:`DropFrame` ``bad_input``, ``error`` set).
    """

    def __init__(self, cfg: MappingConfig, buffer: tf2_ros.Buffer,
                 stats: Optional[StageStats] = None,
                 log_camera: Optional[Callable[[str, bool], None]] = None):
        self.cfg = cfg
        self.buffer = buffer
        self.stats = stats if stats is not None else StageStats()
        self.log_camera = log_camera
        self._camera: Optional[CameraIntrinsics] = None  # the last intrinsics checked
        self._camera_error = ''                          # what is wrong with them, '' if usable

    def check_camera(self, intr: CameraIntrinsics) -> None:
        """Check the camera model of a frame's intrinsics when they changed since the last
        frame, logging the model used (``log_camera``).

        Raises:
            DropFrame('bad_input', error=True): an unsupported distortion model or unusable D
                (the text names the model and what is supported).
        """
        if intr != self._camera:
            self._camera = intr
            try:
                line = describe_camera_model(intr)
                self._camera_error = ''
            except ValueError as exc:
                line = 'camera model unusable, frames from this camera are dropped: %s' % exc
                self._camera_error = str(exc)
            if not self.cfg.undistort:
                line += ' (undistort: false, camera_info D ignored)'
            if self.log_camera is not None:
                self.log_camera(line, bool(self._camera_error))
        if self._camera_error:
            raise DropFrame('bad_input', self._camera_error, key='camera_model', error=True)

    def lookup(self, camera_frame: str, stamp: rospy.Time) -> np.ndarray:
        """``T_world_camera`` (4, 4) float64 at ``stamp``; waits up to ``cfg.tf_timeout``.

        Raises:
            DropFrame('no_transform'): naming both frames, the stamp and tf2's reason.
        """
        world = self.cfg.world_frame
        if not camera_frame:
            raise DropFrame('bad_input', 'DetectionArray has an empty header.frame_id at stamp '
                            '%.6f; the detection node must copy the colour image header'
                            % stamp_to_sec(stamp))
        try:
            t = self.buffer.lookup_transform_core(world, camera_frame, stamp)
        except tf2.TransformException as first:
            error = first
            t = None
            if self.cfg.tf_timeout > 0.0:
                try:
                    if self.buffer.can_transform(world, camera_frame, stamp,
                                                 rospy.Duration.from_sec(self.cfg.tf_timeout)):
                        t = self.buffer.lookup_transform_core(world, camera_frame, stamp)
                except tf2.TransformException as again:
                    error = again
                except rospy.ROSTimeMovedBackwardsException:
                    error = 'ROS time moved backwards while waiting'
            if t is None:
                raise DropFrame('no_transform',
                                'no transform from %r to %r at stamp %.6f (waited %.3f s): %s.%s '
                                'Is the camera in the tf tree (rosrun tf tf_monitor %s %s)? For a '
                                'bag: use_sim_time:=true and rosbag play --clock.'
                                % (camera_frame, world, stamp_to_sec(stamp),
                                   self.cfg.tf_timeout, str(error).strip(),
                                   self._stamp_hint(stamp), world, camera_frame))
        return transform_to_matrix(t.transform)

    def _stamp_hint(self, stamp: rospy.Time) -> str:
        """' The stamp is ... ahead of / behind ROS time ...' when it is far off, else ''."""
        try:
            now = rospy.Time.now()
        except rospy.ROSException:
            return ''
        if now.is_zero():
            return ''
        ahead = (stamp - now).to_sec()
        if ahead > 1.0:
            return (' The stamp is %.3f s ahead of ROS time (%.3f): are the clocks synchronized '
                    '(chrony) and is use_sim_time the same for every node?'
                    % (ahead, now.to_sec()))
        if -ahead > self.cfg.tf_cache_time:
            return (' The stamp is %.3f s behind ROS time (%.3f), older than the %.1f s of tf '
                    'history kept (tf_cache_time): a stale or replayed frame, or a detector '
                    'falling far behind?' % (-ahead, now.to_sec(), self.cfg.tf_cache_time))
        return ''

    def process(self, msg: DetectionArray,
                transform: Optional[Callable[[], np.ndarray]] = None
                ) -> Tuple[ObjectArray, FrameResult]:
        """Map one frame.

        ``transform``, when given, replaces the buffer lookup: it returns the frame's
        ``T_world_camera`` (4, 4) float64 or raises :class:`DropFrame` (the offline mapper's
        pipeline looks transforms up in the process that holds the tf buffer, with
        :meth:`lookup`); it is called only when the frame has detections to map.

        A detection that cannot be decoded (mask not of its box's size, colour or truncated
        mask) or has a NaN/inf score is left out and counted; the frame's other detections are
        mapped. The result's ``warnings`` name those and other suspicious input (no valid depth
        under any detection, more than ``max_detections``) with what to do.

        Returns:
            (the ObjectArray to publish, the per-detection results with point counts).

        Raises:
            DropFrame: bad input (encoding, step, truncated data, depth/camera_info or
                box/depth size mismatch, zero or non-finite focal length, zero stamp) or no
                usable transform. The text names frames and stamps and what to do.
        """
        t0 = time.perf_counter()
        stats = self.stats
        stamp = msg.header.stamp
        with stats.time('convert'):
            try:
                frame, skipped = msg_to_frame_skipping(msg, self.cfg.undistort)
            except ConversionError as exc:
                raise DropFrame('bad_input', 'frame %r at stamp %.6f: %s'
                                % (msg.header.frame_id, stamp_to_sec(stamp), exc))
            try:
                self.check_camera(frame.intrinsics)
            except DropFrame as exc:
                raise DropFrame(exc.reason, 'frame %r at stamp %.6f: %s'
                                % (msg.header.frame_id, stamp_to_sec(stamp), exc), exc.key,
                                exc.error)
        stats.count('objects_received', len(frame.instances) + len(skipped))
        warnings: List[Tuple[str, str]] = []
        if skipped:
            stats.count('objects_dropped_bad_detection', len(skipped))
            warnings.append(('bad_detection', 'left out %d of %d detections: %s'
                             % (len(skipped), len(msg.detections),
                                '; '.join(text for _, text in skipped[:3])
                                + ('; ...' if len(skipped) > 3 else ''))))
        if frame.instances and stamp.is_zero():
            raise DropFrame('bad_input', 'frame %r has a zero header.stamp: the transform at the '
                            'image time cannot be looked up (tf2 would give the latest one); the '
                            'detection node must copy the colour image header' % frame.frame_id)
        T_world_camera: Optional[np.ndarray] = None
        if frame.instances:
            if transform is None:
                with stats.time('tf'):
                    T_world_camera = self.lookup(frame.frame_id, stamp)
            else:
                T_world_camera = transform()
            try:
                result = map_frame(frame, T_world_camera, self.cfg, stats)
            except FrameError as exc:
                raise DropFrame('bad_input', 'frame %r at stamp %.6f: %s'
                                % (frame.frame_id, frame.stamp, exc))
        else:
            result = FrameResult(objects=[], instances=[])
            if self.cfg.view_cell > 0 and not stamp.is_zero():
                T_world_camera = self._view_transform(frame.frame_id, stamp, transform)
        where = 'frame %r at stamp %.6f: ' % (frame.frame_id, frame.stamp)
        result.warnings = [(kind, where + text) for kind, text in warnings + result.warnings]
        if result.warnings:
            stats.count('warnings', len(result.warnings))
        with stats.time('to_msg'):
            # the input stamp itself, not one rebuilt from the core's float seconds
            out = ObjectArray(header=Header(stamp=stamp, frame_id=self.cfg.world_frame),
                              objects=[object_to_msg(obj, stamp=stamp)
                                       for obj in result.objects])
        if self.cfg.view_cell > 0 and T_world_camera is not None:
            with stats.time('view'):
                out.view = frame_view(frame, msg.header, T_world_camera, self.cfg)
            stats.count('views_published')
        for reason, n in result.dropped().items():
            stats.count('objects_dropped_' + reason, n)
        totals: Dict[str, int] = {}
        for r in result.instances:
            for k, v in r.counts.items():
                totals[k] = totals.get(k, 0) + v
        for k in ('mask', 'projected', 'voxel', 'sor', 'ror'):
            if k in totals:
                stats.count('points_' + k, totals[k])
        stats.add('total', time.perf_counter() - t0)
        return out, result


    def _view_transform(self, camera_frame: str, stamp,
                        transform: Optional[Callable[[], np.ndarray]]) -> Optional[np.ndarray]:
        """``T_world_camera`` for the view of a frame without detections, or None when it is not
        known (the frame is still published, with an empty view)."""
        try:
            if transform is not None:
                return transform()
            with self.stats.time('tf'):
                return self.lookup(camera_frame, stamp)
        except DropFrame:
            return None


def frame_view(frame: DetectionFrame, header: Header, T_world_camera: np.ndarray,
               cfg: MappingConfig) -> FrameView:
    """The FrameView of one frame: its depth (metres, ``cfg.min_depth`` and beyond) min-pooled over
    ``cfg.view_cell`` x ``cfg.view_cell`` pixel blocks, the scaled intrinsics and
    ``T_world_camera`` ((4, 4) float64); ``header`` is the input's, kept as it is."""
    # depth beyond max_depth (too far to map objects from) still says what lies behind them
    view = DepthView.from_depth(frame.stamp, frame.depth, frame.intrinsics, T_world_camera,
                                cfg.view_cell, cfg.depth_scale, cfg.min_depth)
    return view_to_msg(view, header, cfg.view_cell)


class MappingNode:
    """Subscriber, newest-wins queue of ``worker_queue`` frames
    (:class:`~semantic_mapping.ros.worker.LatestWorker`, ``frames_dropped_busy``), publisher and
    diagnostics around :class:`MappingProcessor`.

    Attributes:
        worker: runs :meth:`_handle` on each newest frame; an unexpected error drops the frame
            (``frames_dropped_bad_input``), logged with its traceback.
        throttle: the :class:`~semantic_mapping.ros.worker.KeyedThrottle` (5 s per kind of
            problem) of every warning and error line.
    """

    def __init__(self, cfg: MappingConfig):
        self.cfg = cfg
        self.stats = StageStats()
        for name in COUNTERS:
            self.stats.count(name, 0)
        self.buffer = tf2_ros.Buffer(cache_time=rospy.Duration.from_sec(cfg.tf_cache_time),
                                     debug=False)
        self.listener = ResettingTfListener(self.buffer, cfg.stamp_jump_reset,
                                            on_reset=lambda: self.stats.count('tf_resets'))
        self._resets_seen = 0
        self.processor = MappingProcessor(
            cfg, self.buffer, self.stats,
            log_camera=lambda text, error: (rospy.logerr if error else rospy.loginfo)(
                '%s: %s', rospy.get_name(), text))
        self._last_stamp: Optional[float] = None
        self.duplicates = DuplicateGuard()
        self.throttle = KeyedThrottle(5.0)
        self.pub = rospy.Publisher('~objects', ObjectArray, queue_size=5)
        self.stats_pub = StatsPublisher(self.stats, cfg.stats_period, cfg.stats_log_every)
        self.worker = LatestWorker(lambda item: self._handle(*item), self.stats,
                                   dropped='frames_dropped_busy',
                                   failed='frames_dropped_bad_input', log_error=rospy.logerr,
                                   throttle=self.throttle, prefix=rospy.get_name(),
                                   name='mapping_worker', describe=_describe,
                                   depth=cfg.worker_queue)
        self.sub = rospy.Subscriber('~detections', DetectionArray, self._on_detections,
                                    queue_size=1, buff_size=RECV_BUFFER, tcp_nodelay=True)
        rospy.loginfo('%s: mapping %s into %r, publishing %s', rospy.get_name(),
                      self.sub.resolved_name, cfg.world_frame, self.pub.resolved_name)

    def _on_detections(self, msg: DetectionArray) -> None:
        self.stats.count('frames_received')
        self.worker.put((msg, time.perf_counter()))

    def _check_jump(self, msg: DetectionArray) -> None:
        """Clear the tf buffer when the frame stamps jump back and the listener did not already
        (ROS time or /tf stamps jumping back) since the previous frame."""
        self.listener.check_time()
        stamp = stamp_to_sec(msg.header.stamp)
        last, self._last_stamp = self._last_stamp, stamp
        if last is not None and stamp < last - self.cfg.stamp_jump_reset \
                and self.listener.resets == self._resets_seen:
            self.listener.reset('frame stamp jumped back from %.3f to %.3f s' % (last, stamp))
        self._resets_seen = self.listener.resets

    def _warn(self, key: str, text: str) -> None:
        """Log ``text`` unless a message of the same ``key`` was logged in the last 5 s."""
        self.throttle.log(rospy.logwarn, '%s: %s' % (rospy.get_name(), text), key=key)

    def _handle(self, msg: DetectionArray, received: float) -> None:
        """Map one frame (worker thread) and publish it; ``received``: perf_counter seconds
        at reception, for the ``latency`` timing."""
        self._check_jump(msg)
        if self.duplicates.seen(msg.header.frame_id, msg.header.stamp):
            self.stats.count('frames_dropped_duplicate')
            self._warn('duplicate', 'dropped frame %r at stamp %.6f: the same camera frame and '
                       'stamp as the previous frame (mapping it again would count that view '
                       'twice); is a second detection node publishing, or does the bag repeat '
                       'messages?' % (msg.header.frame_id, stamp_to_sec(msg.header.stamp)))
            return
        try:
            out, result = self.processor.process(msg)
        except rospy.ROSInterruptException:
            return  # shutting down
        except DropFrame as exc:
            self.stats.count('frames_dropped_' + exc.reason)
            self.throttle.log(rospy.logerr if exc.error else rospy.logwarn,
                              '%s: dropped a frame: %s' % (rospy.get_name(), exc), key=exc.key)
            return
        for kind, text in result.warnings:
            self._warn('input_' + kind, text)
        with self.stats.time('publish'):
            try:
                self.pub.publish(out)
            except rospy.ROSException:
                return
        self.stats.count('frames_published')
        self.stats.count('objects_published', len(out.objects))
        self.stats.add('latency', time.perf_counter() - received)

    def shutdown(self) -> None:
        """Stop the worker (a frame being mapped finishes), diagnostics and subscriptions."""
        self.worker.stop()
        self.stats_pub.shutdown()
        self.sub.unregister()
        self.listener.unregister()


def _describe(item: Tuple[DetectionArray, float]) -> str:
    """'frame <frame_id> at stamp <s>' of a queued (message, reception time), for error lines."""
    header = item[0].header
    return 'frame %r at stamp %.6f' % (header.frame_id, stamp_to_sec(header.stamp))
