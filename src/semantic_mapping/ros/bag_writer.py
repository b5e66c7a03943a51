"""Write :class:`~semantic_mapping.camera.frames.CameraFrame` streams into a ROS 1 bag
(Debian's ``rosbag`` API) with the RealSense driver's topic names, so that ``rosbag play``
replays a simulated or recorded session like the robot's camera."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import os
import sys
import time
from typing import Callable, Dict, List, Optional

import rosbag
from tf2_msgs.msg import TFMessage

from semantic_mapping.camera.frames import CameraFrame, FrameTransform
from semantic_mapping.ros.conversions import (camera_frame_to_msgs, make_header, sec_to_stamp,
                                              tf_message)


@dataclasses.dataclass
class BagTopics:
    """Topic names written (RealSense ROS 1 driver names by default)."""

    color: str = '/camera/color/image_raw'
    color_info: str = '/camera/color/camera_info'
    depth: str = '/camera/aligned_depth_to_color/image_raw'
    depth_info: str = '/camera/aligned_depth_to_color/camera_info'
    instance_mask: str = '/camera/ground_truth/instance_mask'
    tf: str = '/tf'
    tf_static: str = '/tf_static'


class FrameBagWriter:
    """Context manager writing one frame at a time; ``/tf_static`` is latched like
    ``static_transform_publisher``'s, so a late subscriber of ``rosbag play`` still gets it."""

    def __init__(self, path: str, static: List[FrameTransform], topics: Optional[BagTopics] = None,
                 compression: str = 'lz4', callerid: str = '/semantic_mapping_bag'):
        self.path = path
        self.topics = topics or BagTopics()
        parent = os.path.dirname(os.path.abspath(path))
        os.makedirs(parent, exist_ok=True)
        self._bag = rosbag.Bag(path, 'w', compression=compression)
        self._static = list(static)
        self._callerid = callerid
        self._seq = 0
        self.frames = 0
        self.first_stamp: Optional[float] = None
        self.last_stamp: Optional[float] = None

    def __enter__(self) -> 'FrameBagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def write(self, frame: CameraFrame) -> None:
        """Write one frame: ``/tf_static`` before the first, then its ``/tf``, colour,
        camera_info, depth, depth camera_info and instance mask, all at the frame's stamp."""
        t = sec_to_stamp(frame.stamp)   # the frame's float seconds: the one stamp of all
        tp = self.topics
        if self.first_stamp is None and self._static:
            self._bag.write(tp.tf_static, tf_message(self._static, t), t,
                            connection_header={'callerid': self._callerid, 'latching': '1',
                                               'topic': tp.tf_static,
                                               'type': TFMessage._type, 'md5sum': TFMessage._md5sum,
                                               'message_definition': TFMessage._full_text})
        msgs = camera_frame_to_msgs(frame, make_header(t, frame.frame_id, self._seq))
        if frame.transforms:
            self._bag.write(tp.tf, msgs.tf, t)
        self._bag.write(tp.color, msgs.color, t)
        self._bag.write(tp.color_info, msgs.info, t)
        self._bag.write(tp.depth, msgs.depth, t)
        self._bag.write(tp.depth_info, msgs.info, t)
        if msgs.instance_mask is not None:
            self._bag.write(tp.instance_mask, msgs.instance_mask, t)
        self._seq += 1
        self.frames += 1
        if self.first_stamp is None:
            self.first_stamp = frame.stamp
        self.last_stamp = frame.stamp

    def close(self) -> None:
        """Close the bag (once; later calls do nothing). Leaving the ``with`` block calls it."""
        if self._bag is not None:
            self._bag.close()
            self._bag = None

    def summary(self) -> str:
        """One line for the log: the path, the frames written, the seconds from the first to the
        last stamp, and the file's size in MiB."""
        size = os.path.getsize(self.path) if os.path.exists(self.path) else 0
        dur = (self.last_stamp - self.first_stamp) if self.frames else 0.0
        return '%s: %d frames, %.1f s, %.1f MiB' % (self.path, self.frames, dur, size / 2.0 ** 20)



class Progress:
    """A one-line text progress bar on stderr (a line every 10 % when not a terminal)."""

    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label = max(int(total), 1), label
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self._tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self._last = -1

    def update(self, done: int) -> None:
        """Show ``done`` of ``total`` items with the rate (items per second since construction,
        labelled fps) and the estimated seconds left: redrawn in place on a terminal, otherwise one
        line per 10 % step and one at the end."""
        frac = done / self.total
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        bar = '#' * int(30 * frac)
        line = '%s [%-30s] %d/%d  %.1f fps  eta %.0f s' % (self.label, bar, done, self.total,
                                                          done / max(el, 1e-9), eta)
        step = int(frac * 10)
        if self._tty:
            self.stream.write('\r' + line)
            if done >= self.total:
                self.stream.write('\n')
        elif step != self._last or done >= self.total:
            self.stream.write(line + '\n')
        self._last = step
        self.stream.flush()


def record_frames(source, out: str, n_frames: int, topics: Optional[BagTopics] = None,
                  compression: str = 'lz4', on_frame: Optional[Callable[[CameraFrame], None]] = None,
                  label: str = 'bag') -> FrameBagWriter:
    """Write frames 0..n_frames-1 of ``source`` (a FrameSource) into the bag ``out``."""
    progress = Progress(n_frames, label)
    # the next frame is produced on a worker thread while this one is serialized and written
    # (frames are independent of each other, so the result does not depend on the overlap)
    with FrameBagWriter(out, source.static_transforms(), topics, compression) as w, \
            concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(source.frame, 0) if n_frames > 0 else None
        for i in range(n_frames):
            f = pending.result()
            pending = pool.submit(source.frame, i + 1) if i + 1 < n_frames else None
            w.write(f)
            if on_frame is not None:
                on_frame(f)
            progress.update(i + 1)
    return w


def config_digest(values: Dict[str, object]) -> str:
    """sha256 of a JSON-able settings dict, for caching recordings."""
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode('utf-8')).hexdigest()
