"""The detection node: instance segmentation + ByteTrack on a synchronized RGB-D stream.

Topics (private names; ``launch/detection.launch`` remaps them to the public ones):

- in ``~color`` (``sensor_msgs/Image``: rgb8, bgr8, rgba8, bgra8 or mono8), ``~depth``
  (16UC1 millimetres or 32FC1 metres, registered to colour), ``~camera_info``, synchronized with
  ``message_filters.ApproximateTimeSynchronizer`` (``~sync_queue_size``, ``~sync_slop``); and
  ``~instance_mask`` (32SC1) only when the backend needs it (``~backend: ground_truth``).
- out ``~detections`` (``semantic_mapping/DetectionArray``): the colour header, one Detection
  per tracked instance (mask cropped to its box), the depth and camera_info messages as
  received; ``~debug_image`` (rgb8, masks, boxes, ``#track label score``) only while someone
  subscribes.

Frames are processed on a worker thread with up to ``~worker_queue`` frames waiting (default 1:
a frame arriving while another waits replaces it; newest wins, counted as ``dropped_frames``),
so the node never falls behind the camera. Stage
timings (``convert``, ``preprocess``, ``inference``, ``postprocess``, ``tracking``, ``message``,
``callback``) and counters are published on ``/diagnostics`` and logged every ``~log_every``
frames. Bad input (unsupported encoding, wrong ``step``, truncated data, depth not the colour
image's size, bad camera_info) is reported with a throttled error naming the topic, and the frame
is skipped (``bad_frames``); the next good frame is processed as usual. Frames that go through
but with a problem are warned about, throttled: an image size change or a stamp going back in
time (tracks restart; ``size_changes``, ``time_jumps_back``), a repeated stamp
(``duplicate_stamps``, still processed), NaN or
infinite network outputs (dropped, ``nonfinite_outputs``), more instances than
``~max_detections`` (``capped_frames``). Throttling is per kind of message, so one recurring
problem does not hide another.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

import message_filters
import numpy as np
import rospy
from sensor_msgs.msg import CameraInfo, Image

from semantic_mapping.detection.backend import Backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.draw import annotate
from semantic_mapping.detection.pipeline import DetectionPipeline
from semantic_mapping.msg import DetectionArray
from semantic_mapping.ros.conversions import (ConversionError, image_to_depth, image_to_numpy,
                                              image_to_rgb, instance_to_msg, stamp_to_sec,
                                              intrinsics_from_camera_info, numpy_to_image)
from semantic_mapping.ros.diagnostics import StatsPublisher
from semantic_mapping.ros.worker import RECV_BUFFER, KeyedThrottle, LatestWorker
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance

Frame = Tuple[Image, Image, CameraInfo, Optional[Image]]


TOPICS = {'color': '~color', 'depth': '~depth', 'camera_info': '~camera_info',
          'instance_mask': '~instance_mask'}


class FrameProcessor:
    """Messages of one frame -> DetectionArray (no publishers; usable without a master).

    Raises :class:`ConversionError` with what is wrong (and on which topic) and what to do on
    bad input; the next good frame is processed normally. When the colour image size changes or
    its stamp goes back in time (a bag loop), the tracks are restarted (IDs keep counting up).

    Args:
        topics: role (``color``, ``depth``, ``camera_info``, ``instance_mask``) -> topic name used
            in error messages (default: the private names).

    Attributes:
        warnings: problems with the last frame that did not stop it (size change, time going
            back, a repeated stamp, network output with NaN, more instances than
            ``max_detections``); the node logs them, throttled.
        size: (width, height) pixels of the last colour image, or None before the first.
        stamp: the last colour image's stamp (``rospy.Time``, exact), or None before the first.
    """

    def __init__(self, backend: Backend, cfg: DetectionConfig, stats: StageStats,
                 topics: Optional[Dict[str, str]] = None):
        self.stats = stats
        self.backend = backend
        self.pipeline = DetectionPipeline(backend, cfg.tracker, stats, cfg.max_detections)
        self.needs_instance_mask = bool(backend.needs_instance_mask)
        self.topics = dict(TOPICS, **(topics or {}))
        self.size: Optional[Tuple[int, int]] = None
        self.stamp: Optional[rospy.Time] = None  # of the last frame processed, exact
        self.warnings: List[str] = []

    def _read(self, role: str, fn: Callable[[Image], np.ndarray], msg: Image) -> np.ndarray:
        try:
            return fn(msg)
        except ConversionError as exc:
            raise ConversionError('%s: %s' % (self.topics[role], exc))

    def convert(self, color: Image, depth: Image, info: CameraInfo, mask: Optional[Image]
                ) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """(H, W, 3) uint8 RGB and the optional (H, W) int32 instance mask, checked."""
        rgb = self._read('color', image_to_rgb, color)
        h, w = rgb.shape[:2]
        d = self._read('depth', image_to_depth, depth)
        if d.shape != (h, w):
            raise ConversionError('depth image is %dx%d but the colour image is %dx%d; publish depth '
                                  'registered to colour (e.g. aligned_depth_to_color)'
                                  % (d.shape[1], d.shape[0], w, h))
        try:
            intr = intrinsics_from_camera_info(info)
        except ConversionError as exc:
            text = str(exc)
            raise ConversionError('%s: %s%s' % (self.topics['camera_info'], text,
                                                '' if text.endswith('?') else
                                                '; publish the colour camera\'s calibrated '
                                                'camera_info'))
        if (intr.width, intr.height) != (w, h):
            raise ConversionError('camera_info is for %dx%d but the colour image is %dx%d; remap '
                                  '~camera_info to the colour camera\'s info'
                                  % (intr.width, intr.height, w, h))
        inst_mask = None
        if self.needs_instance_mask:
            if mask is None:
                raise ConversionError('the backend needs %s but none arrived'
                                      % self.topics['instance_mask'])
            if mask.encoding != '32SC1':
                raise ConversionError('%s: instance mask encoding is %r; expected 32SC1 instance '
                                      'ids' % (self.topics['instance_mask'], mask.encoding))
            inst_mask = self._read('instance_mask', image_to_numpy, mask)
            if inst_mask.shape != (h, w):
                raise ConversionError('%s: instance mask is %dx%d but the colour image is %dx%d; '
                                      'publish the instance mask rendered with the colour camera'
                                      % (self.topics['instance_mask'], inst_mask.shape[1],
                                         inst_mask.shape[0], w, h))
        if not rgb.flags.c_contiguous:
            rgb = np.ascontiguousarray(rgb)
        return rgb, inst_mask

    def process(self, color: Image, depth: Image, info: CameraInfo, mask: Optional[Image] = None
                ) -> Tuple[DetectionArray, np.ndarray, List[Instance]]:
        """The DetectionArray of one frame, with the RGB image and tracked instances."""
        with self.stats.time('convert'):
            rgb, inst_mask = self.convert(color, depth, info, mask)
        self.warnings = []
        size = (rgb.shape[1], rgb.shape[0])
        if self.size is not None and size != self.size:
            self.pipeline.tracker.reset()
            self.stats.count('size_changes')
            self.warnings.append('%s: image size changed from %dx%d to %dx%d; tracks restarted '
                                 '(one camera stream per node)' % ((self.topics['color'],)
                                                                  + self.size + size))
        self.size = size
        # compared exactly (secs, nsecs): float seconds near 1.7e9 s cannot tell 100 ns apart
        stamp = rospy.Time(color.header.stamp.secs, color.header.stamp.nsecs)
        if self.stamp is not None and stamp < self.stamp:
            self.pipeline.tracker.reset()
            self.stats.count('time_jumps_back')
            self.warnings.append('%s: image stamp went back in time by %.3f s (a bag loop or a '
                                 'restarted recording?); tracks restarted'
                                 % (self.topics['color'], (self.stamp - stamp).to_sec()))
        elif self.stamp is not None and stamp == self.stamp:
            self.stats.count('duplicate_stamps')
            self.warnings.append('%s: two frames with the same stamp %.3f s; processed both (is '
                                 'the camera or bag publishing a frame twice?)'
                                 % (self.topics['color'], stamp_to_sec(stamp)))
        self.stamp = stamp
        tracked = self.pipeline.process(rgb, inst_mask)
        self.warnings.extend(self.pipeline.warnings)
        with self.stats.time('message'):
            msg = DetectionArray()
            msg.header = color.header
            msg.detections = [instance_to_msg(i) for i in tracked]
            msg.depth = depth
            msg.camera_info = info
        return msg, rgb, tracked


class DetectionNode:
    """Subscriptions, worker thread and publishers around :class:`FrameProcessor`.

    Attributes:
        worker: the :class:`~semantic_mapping.ros.worker.LatestWorker` that runs the frames
            (newest wins, ``dropped_frames``; an unexpected error counts ``failed_frames``).
        throttle: the :class:`~semantic_mapping.ros.worker.KeyedThrottle` (5 s per kind of
            message) of every warning and error line.
    """

    def __init__(self, cfg: DetectionConfig, backend: Backend):
        self.cfg = cfg
        self.stats = StageStats()
        self.processor = FrameProcessor(backend, cfg, self.stats,
                                        {k: '%s (%s)' % (v, rospy.resolve_name(v))
                                         for k, v in TOPICS.items()})
        self.name = rospy.get_name()
        rospy.loginfo('%s: %s', self.name, backend.describe())
        for note in getattr(backend, 'notes', []) or []:
            rospy.logwarn('%s: %s', self.name, note)
        self.pub = rospy.Publisher('~detections', DetectionArray, queue_size=2)
        self.debug_pub = rospy.Publisher('~debug_image', Image, queue_size=1)
        self._frames = 0
        self.throttle = KeyedThrottle(5.0)
        self.worker = LatestWorker(self._handle_frame, self.stats, dropped='dropped_frames',
                                   failed='failed_frames', log_error=rospy.logerr,
                                   throttle=self.throttle, prefix=self.name,
                                   name='detection_worker', describe=_describe,
                                   depth=cfg.worker_queue)
        subs = [message_filters.Subscriber('~color', Image, queue_size=2, buff_size=RECV_BUFFER),
                message_filters.Subscriber('~depth', Image, queue_size=2, buff_size=RECV_BUFFER),
                message_filters.Subscriber('~camera_info', CameraInfo, queue_size=2)]
        if backend.needs_instance_mask:
            subs.append(message_filters.Subscriber('~instance_mask', Image, queue_size=2,
                                                   buff_size=RECV_BUFFER))
        self.sync = message_filters.ApproximateTimeSynchronizer(subs, cfg.sync_queue_size,
                                                                cfg.sync_slop)
        self.sync.registerCallback(self._on_frame)
        self.stats_pub = StatsPublisher(self.stats, log_every=0.0)
        rospy.on_shutdown(self._shutdown)

    # ---------------------------------------------------------------------------- callbacks
    def _on_frame(self, color: Image, depth: Image, info: CameraInfo,
                  mask: Optional[Image] = None) -> None:
        self.worker.put((color, depth, info, mask))

    def _handle_frame(self, frame: Frame) -> None:
        """One frame on the worker thread; bad input is counted and logged, throttled."""
        try:
            self._handle(*frame)
        except ConversionError as exc:
            self.stats.count('bad_frames')
            self._log(rospy.logerr, 'frame skipped: %s' % exc)

    def _handle(self, color: Image, depth: Image, info: CameraInfo,
                mask: Optional[Image]) -> None:
        """One synchronized frame on the worker thread: detect and track, publish the
        DetectionArray, log the processor's warnings (throttled per kind), and publish the annotated
        debug image while someone subscribes to it."""
        with self.stats.time('callback'):
            msg, rgb, tracked = self.processor.process(color, depth, info, mask)
            self.pub.publish(msg)
        for warning in self.processor.warnings:
            self._log(rospy.logwarn, warning)
        self._frames += 1
        if self.debug_pub.get_num_connections() > 0:
            with self.stats.time('debug_image'):
                self.debug_pub.publish(numpy_to_image(annotate(rgb, tracked), 'rgb8',
                                                      color.header))
        if self.cfg.log_every > 0 and self._frames % self.cfg.log_every == 0:
            rospy.loginfo('%s: %d frames; %s', self.name, self._frames, self.stats.format())

    def _log(self, log: Callable[[str], None], text: str) -> None:
        """``log`` (rospy.logerr / logwarn) ``text`` at most once per 5 s per kind of message
        (its text with the numbers left out), so one recurring problem does not hide another."""
        self.throttle.log(log, '%s: %s' % (self.name, text))

    def _shutdown(self) -> None:
        self.worker.stop()
        self.stats_pub.shutdown()


def _describe(frame: Frame) -> str:
    """'frame <frame_id> at stamp <s>' of a frame's colour image, for error lines."""
    header = frame[0].header
    return 'frame %r at stamp %.6f' % (header.frame_id, stamp_to_sec(header.stamp))
