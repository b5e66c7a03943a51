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

Frames are processed on a worker thread; a frame arriving while another waits replaces it
(newest wins, counted as ``dropped_frames``), so the node never falls behind the camera. Stage
timings (``convert``, ``preprocess``, ``inference``, ``postprocess``, ``tracking``, ``message``,
``callback``) and counters are published on ``/diagnostics`` and logged every ``~log_every``
frames. Bad input (unsupported encoding, depth not the colour image's size, bad camera_info) is
reported with a throttled error and the frame is skipped.
"""

from __future__ import annotations

import threading
from typing import List, Optional, Tuple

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
                                              image_to_rgb, instance_to_msg,
                                              intrinsics_from_camera_info, numpy_to_image)
from semantic_mapping.ros.diagnostics import StatsPublisher
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance

Frame = Tuple[Image, Image, CameraInfo, Optional[Image]]


class FrameProcessor:
    """Messages of one frame -> DetectionArray (no publishers; usable without a master).

    Raises :class:`ConversionError` with what is wrong and what to do on bad input.
    """

    def __init__(self, backend: Backend, cfg: DetectionConfig, stats: StageStats):
        self.stats = stats
        self.pipeline = DetectionPipeline(backend, cfg.tracker, stats)
        self.needs_instance_mask = bool(backend.needs_instance_mask)

    def convert(self, color: Image, depth: Image, info: CameraInfo, mask: Optional[Image]
                ) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """(H, W, 3) uint8 RGB and the optional (H, W) int32 instance mask, checked."""
        rgb = image_to_rgb(color)
        h, w = rgb.shape[:2]
        d = image_to_depth(depth)
        if d.shape != (h, w):
            raise ConversionError('depth image is %dx%d but the colour image is %dx%d; publish depth '
                                  'registered to colour (e.g. aligned_depth_to_color)'
                                  % (d.shape[1], d.shape[0], w, h))
        intr = intrinsics_from_camera_info(info)
        if (intr.width, intr.height) != (w, h):
            raise ConversionError('camera_info is for %dx%d but the colour image is %dx%d; remap '
                                  '~camera_info to the colour camera\'s info'
                                  % (intr.width, intr.height, w, h))
        inst_mask = None
        if self.needs_instance_mask:
            if mask is None:
                raise ConversionError('the backend needs ~instance_mask but none arrived')
            if mask.encoding != '32SC1':
                raise ConversionError('instance mask encoding is %r; expected 32SC1 instance ids'
                                      % mask.encoding)
            inst_mask = image_to_numpy(mask)
            if inst_mask.shape != (h, w):
                raise ConversionError('instance mask is %dx%d but the colour image is %dx%d'
                                      % (inst_mask.shape[1], inst_mask.shape[0], w, h))
        if not rgb.flags.c_contiguous:
            rgb = np.ascontiguousarray(rgb)
        return rgb, inst_mask

    def process(self, color: Image, depth: Image, info: CameraInfo, mask: Optional[Image] = None
                ) -> Tuple[DetectionArray, np.ndarray, List[Instance]]:
        """The DetectionArray of one frame, with the RGB image and tracked instances."""
        with self.stats.time('convert'):
            rgb, inst_mask = self.convert(color, depth, info, mask)
        tracked = self.pipeline.process(rgb, inst_mask)
        with self.stats.time('message'):
            msg = DetectionArray()
            msg.header = color.header
            msg.detections = [instance_to_msg(i) for i in tracked]
            msg.depth = depth
            msg.camera_info = info
        return msg, rgb, tracked


class DetectionNode:
    """Subscriptions, worker thread and publishers around :class:`FrameProcessor`."""

    def __init__(self, cfg: DetectionConfig, backend: Backend):
        self.cfg = cfg
        self.stats = StageStats()
        self.processor = FrameProcessor(backend, cfg, self.stats)
        self.name = rospy.get_name()
        rospy.loginfo('%s: %s', self.name, backend.describe())
        for note in getattr(backend, 'notes', []) or []:
            rospy.logwarn('%s: %s', self.name, note)
        self.pub = rospy.Publisher('~detections', DetectionArray, queue_size=2)
        self.debug_pub = rospy.Publisher('~debug_image', Image, queue_size=1)
        self._cond = threading.Condition()
        self._pending: Optional[Frame] = None
        self._seq = 0
        self._frames = 0
        self._worker = threading.Thread(target=self._run, name='detection_worker', daemon=True)
        self._worker.start()
        big = 1 << 24
        subs = [message_filters.Subscriber('~color', Image, queue_size=2, buff_size=big),
                message_filters.Subscriber('~depth', Image, queue_size=2, buff_size=big),
                message_filters.Subscriber('~camera_info', CameraInfo, queue_size=2)]
        if backend.needs_instance_mask:
            subs.append(message_filters.Subscriber('~instance_mask', Image, queue_size=2,
                                                   buff_size=big))
        self.sync = message_filters.ApproximateTimeSynchronizer(subs, cfg.sync_queue_size,
                                                                cfg.sync_slop)
        self.sync.registerCallback(self._on_frame)
        self.stats_pub = StatsPublisher(self.stats, log_every=0.0)
        rospy.on_shutdown(self._shutdown)

    # ---------------------------------------------------------------------------- callbacks
    def _on_frame(self, color: Image, depth: Image, info: CameraInfo,
                  mask: Optional[Image] = None) -> None:
        with self._cond:
            if self._pending is not None:
                self.stats.count('dropped_frames')
            self._pending = (color, depth, info, mask)
            self._cond.notify()

    def _run(self) -> None:
        while not rospy.is_shutdown():
            with self._cond:
                while self._pending is None and not rospy.is_shutdown():
                    self._cond.wait(0.5)
                frame, self._pending = self._pending, None
            if frame is None:
                continue
            try:
                self._handle(*frame)
            except ConversionError as exc:
                self.stats.count('bad_frames')
                rospy.logerr_throttle(5.0, '%s: frame skipped: %s' % (self.name, exc))
            except Exception as exc:  # noqa: BLE001 - keep the worker alive, say why
                self.stats.count('failed_frames')
                rospy.logerr_throttle(5.0, '%s: frame failed (%s: %s); the node goes on'
                                      % (self.name, type(exc).__name__, exc))

    def _handle(self, color: Image, depth: Image, info: CameraInfo,
                mask: Optional[Image]) -> None:
        with self.stats.time('callback'):
            msg, rgb, tracked = self.processor.process(color, depth, info, mask)
            self.pub.publish(msg)
        self._frames += 1
        if self.debug_pub.get_num_connections() > 0:
            with self.stats.time('debug_image'):
                self.debug_pub.publish(numpy_to_image(annotate(rgb, tracked), 'rgb8',
                                                      color.header))
        if self.cfg.log_every > 0 and self._frames % self.cfg.log_every == 0:
            rospy.loginfo('%s: %d frames; %s', self.name, self._frames, self.stats.format())

    def _shutdown(self) -> None:
        with self._cond:
            self._cond.notify_all()
        self.stats_pub.shutdown()
