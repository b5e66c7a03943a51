"""Read a bag's RGB-D frames with their camera poses, without a master.

:func:`rgbd_frames` yields one :class:`RgbdFrame` per depth image of a recording made by
``frames_to_bag`` / ``make_sim_bag`` / the RealSense driver (``rosbag record``): the depth, the
colour image nearest to its stamp (within ``slop``), the camera_info intrinsics and
``T_world_camera`` looked up in a ``tf2_ros.Buffer`` filled with the bag's whole ``/tf`` and
``/tf_static`` at the depth image's stamp. Used by ``tools/reference_cloud``.
"""

from __future__ import annotations

import dataclasses
from typing import Iterator, Optional

import numpy as np
import rosbag
import rospy
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.ros.bag_writer import BagTopics
from semantic_mapping.ros.conversions import (image_to_depth, image_to_rgb,
                                              intrinsics_from_camera_info, stamp_to_sec,
                                              transform_to_matrix)
from semantic_mapping.ros.offline import StampPairer, read_tf


@dataclasses.dataclass
class RgbdFrame:
    """One depth image with what is needed to place it in the world.

    Attributes:
        stamp: depth header stamp, seconds.
        depth: (H, W) uint16 millimetres or float32 metres (as recorded), 0 = missing.
        rgb: (H, W, 3) uint8 colour nearest in time (None if none within the slop).
        intrinsics: the camera_info's pinhole intrinsics (of the image the depth is registered to).
        T_world_camera: (4, 4) float64 pose of the depth's optical frame in ``world_frame``.
    """

    stamp: float
    depth: np.ndarray
    rgb: Optional[np.ndarray]
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray


def count_depth(bag_path: str, topics: Optional[BagTopics] = None) -> int:
    """How many depth images the bag holds (0 if it has no depth topic)."""
    topics = topics or BagTopics()
    with rosbag.Bag(bag_path, 'r') as bag:
        info = bag.get_type_and_topic_info().topics
        return info[topics.depth].message_count if topics.depth in info else 0


def rgbd_frames(bag_path: str, world_frame: str = 'map', topics: Optional[BagTopics] = None,
                slop: float = 0.05, every: int = 1) -> Iterator[RgbdFrame]:
    """Every ``every``-th depth frame of the bag that has a camera_info and a transform.

    Raises:
        ValueError: the bag lacks the depth or camera_info topic (the message lists its topics).
        OSError / rosbag.ROSBagException: the bag cannot be read.
    """
    topics = topics or BagTopics()
    kinds = {topics.depth: 'depth', topics.color_info: 'info', topics.color: 'rgb'}
    with rosbag.Bag(bag_path, 'r') as bag:
        info = bag.get_type_and_topic_info().topics
        missing = [t for t in (topics.depth, topics.color_info) if t not in info]
        if missing:
            raise ValueError('%s has no %s (it has: %s)' % (bag_path, ', '.join(missing),
                                                           ', '.join(sorted(info))))
        if topics.color not in info:
            del kinds[topics.color]
        span = max(bag.get_end_time() - bag.get_start_time(), 0.0)
        buffer = tf2_ros.Buffer(cache_time=rospy.Duration.from_sec(span + 60.0), debug=False)
        read_tf(bag, buffer, topics)
        others = [k for k in kinds.values() if k != 'depth']
        # StampPairer pairs each entry added as 'color' with the others: here the depth leads
        pairer = StampPairer(others, slop)
        classes = {'depth': Image, 'info': CameraInfo, 'rgb': Image}
        n = 0

        def frames(final: bool) -> Iterator[RgbdFrame]:
            nonlocal n
            for depth_msg, parts in pairer.ready(final):
                n += 1
                if (n - 1) % every or parts.get('info') is None:
                    continue
                stamp = depth_msg.header.stamp
                try:
                    t = buffer.lookup_transform_core(world_frame, depth_msg.header.frame_id, stamp)
                except tf2_ros.TransformException:
                    continue
                colour = parts.get('rgb')
                yield RgbdFrame(stamp=stamp_to_sec(stamp), depth=image_to_depth(depth_msg),
                                rgb=image_to_rgb(colour) if colour is not None else None,
                                intrinsics=intrinsics_from_camera_info(parts['info']),
                                T_world_camera=transform_to_matrix(t.transform))

        for topic, raw, _ in bag.read_messages(topics=list(kinds), raw=True):
            kind = kinds[topic]
            msg = classes[kind]().deserialize(raw[1])
            pairer.add('color' if kind == 'depth' else kind, msg)
            yield from frames(False)
        yield from frames(True)
