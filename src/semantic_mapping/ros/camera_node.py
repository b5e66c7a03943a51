"""The camera node: publishes synchronized colour, aligned depth and camera_info from a
:mod:`semantic_mapping.camera.frames` source (simulator, folder of frames, RealSense).

Topics (private names; ``launch/camera.launch`` remaps them to the RealSense driver's names):

- ``~color`` (``sensor_msgs/Image`` rgb8), ``~color_info`` (``CameraInfo``), ``~depth``
  (16UC1 millimetres, registered to colour), ``~depth_info``: one of each per frame, all with
  the same header (stamp of the capture, frame ``~optical_frame``).
- ``~instance_mask`` (32SC1, simulator only, while subscribed): ground-truth instance image,
  ``(COCO class id + 1) * 1000 + instance index``, 0 = background.
- ``/tf``: the poses the source knows at the frame's stamp (sim: map -> odom -> base_link ->
  camera_link; folder: map -> optical frame); ``/tf_static``: camera_link -> optical frame (sim).

Frames are produced on a worker thread. The simulator follows wall time: a frame that cannot
be rendered in time is skipped (counted as ``skipped``), so the trajectory runs in real time.
"""

from __future__ import annotations

import threading
import time

import rospy
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from semantic_mapping.camera.config import CameraConfig
from semantic_mapping.camera.frames import CameraFrame, FrameSource, SourceError, open_source
from semantic_mapping.ros.conversions import camera_frame_to_msgs, tf_message
from semantic_mapping.ros.diagnostics import StatsPublisher
from semantic_mapping.ros.worker import KeyedThrottle
from semantic_mapping.timing import StageStats


class CameraNode:
    """Publishers, tf broadcasters and the frame thread around one
    :class:`~semantic_mapping.camera.frames.FrameSource`.

    Every message of a frame (images, camera_info, its transforms) carries the same header:
    ``rospy.Time.now()`` at publication, exactly, and the frame's optical frame.
    """

    def __init__(self, cfg: CameraConfig, source: FrameSource):
        self.cfg = cfg
        self.source = source
        self.stats = StageStats()
        self.pub_color = rospy.Publisher('~color', Image, queue_size=2)
        self.pub_color_info = rospy.Publisher('~color_info', CameraInfo, queue_size=2)
        self.pub_depth = rospy.Publisher('~depth', Image, queue_size=2)
        self.pub_depth_info = rospy.Publisher('~depth_info', CameraInfo, queue_size=2)
        self.pub_mask = rospy.Publisher('~instance_mask', Image, queue_size=2)
        self.tf = tf2_ros.TransformBroadcaster() if cfg.publish_tf else None
        static = source.static_transforms()
        if cfg.publish_tf and static:
            self._static_broadcaster = tf2_ros.StaticTransformBroadcaster()
            self._static_broadcaster.sendTransform(
                tf_message(static, rospy.Time.now()).transforms)
        self._seq = 0
        self.throttle = KeyedThrottle(5.0)
        self._running = True
        self.diag = StatsPublisher(self.stats)
        self._thread = threading.Thread(target=self._loop, name='camera', daemon=True)
        self._thread.start()
        rospy.on_shutdown(self.shutdown)

    def _next_index(self, count: int, t0: float) -> int:
        """Source index of the next frame: for the simulator, the frame that the wall time since
        ``t0`` (``time.monotonic`` seconds) reaches at the simulator's rate, so that frames are
        skipped rather than slowed down when publishing falls behind; for other sources ``count``,
        the frames taken since the (re)start."""
        if self.cfg.source == 'sim':
            # follow wall time so that the simulated robot moves at its real speed
            return int((time.monotonic() - t0) * self.source.rate)
        return count

    def _loop(self) -> None:
        """The capture thread: read and publish frames at the configured rate until shutdown, or the
        end of the source when ``loop`` is off (with ``loop`` on it starts again at frame 0).
        Skipped simulator frames count as ``skipped``; a SourceError counts as ``capture_errors``,
        is logged (throttled per kind) and the next frame is tried 0.1 s later."""
        rate = rospy.Rate(self.cfg.source == 'sim' and self.cfg.sim.rate or self.cfg.rate)
        t0, count, last = time.monotonic(), 0, -1
        n = len(self.source)
        while self._running and not rospy.is_shutdown():
            index = self._next_index(count, t0)
            if index >= n:
                if not self.cfg.loop:
                    rospy.loginfo('%s: end of the source (%d frames); loop is off', rospy.get_name(), n)
                    return
                index, count, t0 = 0, 0, time.monotonic()
            if last >= 0 and index > last + 1:
                self.stats.count('skipped', index - last - 1)
            try:
                with self.stats.time('capture'):
                    frame = self.source.frame(index)
            except SourceError as exc:
                self.throttle.log(rospy.logerr, '%s: %s' % (rospy.get_name(), exc))
                self.stats.count('capture_errors')
                count += 1
                time.sleep(0.1)
                continue
            with self.stats.time('publish'):
                self.publish(frame)
            self.stats.count('frames')
            last, count = index, count + 1
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                return

    def publish(self, frame: CameraFrame) -> None:
        """Publish ``frame``'s transforms, then its images and camera_info, stamped now."""
        header = Header(seq=self._seq, stamp=rospy.Time.now(), frame_id=frame.frame_id)
        self._seq += 1
        msgs = camera_frame_to_msgs(frame, header,
                                    instance_mask=self.pub_mask.get_num_connections() > 0)
        if self.tf is not None and msgs.tf.transforms:
            self.tf.sendTransform(msgs.tf.transforms)
        self.pub_color.publish(msgs.color)
        self.pub_color_info.publish(msgs.info)
        self.pub_depth.publish(msgs.depth)
        self.pub_depth_info.publish(msgs.info)
        if msgs.instance_mask is not None:
            self.pub_mask.publish(msgs.instance_mask)

    def shutdown(self) -> None:
        """Ask the capture loop to end (it checks between frames), stop the diagnostics timer and
        close the source; registered with ``rospy.on_shutdown``."""
        self._running = False
        self.diag.shutdown()
        self.source.close()


def build(cfg: CameraConfig) -> CameraNode:
    """Open the configured source (a clear fatal log when it cannot be opened) and start."""
    try:
        source = open_source(cfg)
    except (SourceError, ValueError) as exc:
        rospy.logfatal('%s: cannot open camera source %r: %s', rospy.get_name(), cfg.source, exc)
        raise
    rospy.loginfo('%s: source %s, %s frames', rospy.get_name(), cfg.source,
                  len(source) if cfg.source != 'realsense' else 'endless')
    return CameraNode(cfg, source)
