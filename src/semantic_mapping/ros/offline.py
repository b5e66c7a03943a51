"""Offline mapping: detection, mapping and world over a bag, without a master.

``rosrun semantic_mapping offline_mapper --bag B --out MAP_DIR`` (``tools/offline_mapper``)
uses :class:`OfflineMapper`. It runs the nodes' own per-frame code on the bag's messages, in
bag order, one frame at a time and nothing dropped:

- detection: :class:`semantic_mapping.ros.detection_node.FrameProcessor` (the backend from
  :func:`~semantic_mapping.detection.backend.make_backend` + ByteTrack) on the colour, depth,
  camera_info (and, for the ground-truth backend, instance mask) messages of one colour stamp;
- mapping: :class:`semantic_mapping.ros.mapping_node.MappingProcessor` on that DetectionArray,
  with ``T_world_camera`` looked up at the image stamp in a ``tf2_ros.Buffer`` filled from the
  bag's ``/tf`` and ``/tf_static``. The bag is read once, in bag order; a frame is processed when
  the bag has been read ``tf_lookahead`` seconds (bag record time) past its colour image, so its
  lookup sees every transform recorded up to then (and all of them at the end of the bag): same
  bag, same map. A transform recorded later than that after the image would also be too late
  for the live mapping node (``tf_timeout``);
- world: :class:`semantic_mapping.world.WorldModel.update` with the frame's objects converted
  as the world node converts them (:func:`~semantic_mapping.ros.conversions.msg_to_object`),
  and :meth:`~semantic_mapping.world.WorldModel.clean_up` every ``cleanup_period`` seconds of
  bag time and once at the end (the world node's clean-up thread, on the data clock).

With ``workers`` >= 1 the stages run pipelined in processes
(:mod:`semantic_mapping.ros.offline_pipeline`): the same code on the same frames in the same
order for every sequential stage, so the same map, byte for byte.

Differences from the live graph: no frame is dropped (the nodes drop frames when busy), and the
colour/depth/info/mask messages are paired by stamp (nearest within ``sync_slop``) instead of
``message_filters.ApproximateTimeSynchronizer``, which needs ROS time.
"""

from __future__ import annotations

import collections
import dataclasses
import os
import sys
import time
from typing import Deque, Dict, Iterator, List, Optional, Sequence, TextIO, Tuple

import rosbag
import rospy
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image
from tf2_msgs.msg import TFMessage

from semantic_mapping.detection.backend import Backend, make_backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.ros.bag_writer import BagTopics, Progress
from semantic_mapping.ros.conversions import (ConversionError, intrinsics_from_camera_info,
                                              stamp_to_sec)
from semantic_mapping.ros.detection_node import FrameProcessor
from semantic_mapping.ros.mapping_node import DropFrame, MappingProcessor
from semantic_mapping.ros.offline_pipeline import (CleanupClock, Pipeline, change_entry,
                                                   load_into, serialize)
from semantic_mapping.ros.world_node import update_from_msg
from semantic_mapping.timing import StageStats
from semantic_mapping.world import WorldConfig, WorldModel, save_map


@dataclasses.dataclass
class OfflineResult:
    """What one run did.

    Attributes:
        frames: colour frames read; ``mapped``: frames whose objects reached the world model.
        dropped: per reason (``bad_input``, ``no_transform``, ``detection``), frames skipped.
        objects: objects in the map at the end; ``confirmed`` of them confirmed.
        seconds: wall time of the whole run; ``bag_seconds``: time the frames span.
        stage_cpu_seconds: the same stages' CPU time of the thread that ran them (s).
        stage_seconds: total wall seconds per top-level stage (``read``, ``detection``,
            ``mapping``, ``world``, ``clean_up``); pipelined, summed over the processes, with
            the (de)serialization of the messages between them.
        map_dir: where the map was saved ('' if not saved).
        loaded: objects of the map the run continued (``load_dir``), 0 if none.
        changes: per frame in which change detection removed or confirmed objects: its
            ``stamp``, ``removed`` IDs and their ``labels``, ``moved`` (removed, likely new)
            pairs and ``added`` IDs.
    """

    frames: int = 0
    mapped: int = 0
    dropped: Dict[str, int] = dataclasses.field(default_factory=dict)
    objects: int = 0
    confirmed: int = 0
    seconds: float = 0.0
    bag_seconds: float = 0.0
    stage_seconds: Dict[str, float] = dataclasses.field(default_factory=dict)
    stage_cpu_seconds: Dict[str, float] = dataclasses.field(default_factory=dict)
    map_dir: str = ''
    loaded: int = 0
    changes: List[Dict[str, object]] = dataclasses.field(default_factory=list)


class _Totals:
    """Wall and thread-CPU seconds per stage: ``m = tot.mark()`` ... ``tot.add(stage, m)``."""

    def __init__(self, stages: Sequence[str]):
        self.wall: Dict[str, float] = collections.OrderedDict((k, 0.0) for k in stages)
        self.cpu: Dict[str, float] = collections.OrderedDict((k, 0.0) for k in stages)

    @staticmethod
    def mark() -> Tuple[float, float]:
        return time.perf_counter(), time.thread_time()

    def add(self, stage: str, mark: Tuple[float, float]) -> None:
        self.wall[stage] += time.perf_counter() - mark[0]
        self.cpu[stage] += time.thread_time() - mark[1]


class StampPairer:
    """Pairs each colour message with the depth, camera_info (and mask) message nearest to its
    header stamp within ``slop`` seconds, in bag order (deterministic).

    :meth:`add` buffers a message; :meth:`ready` returns the colour frames that can be decided
    (every other topic has a message at least as new as the colour stamp + slop, or the bag
    ended); a colour frame without a partner within ``slop`` is returned with ``None`` there.
    """

    def __init__(self, others: Sequence[str], slop: float):
        self.others = list(others)
        self.slop = float(slop)
        self.color: Deque[Tuple[float, object]] = collections.deque()
        self.queues: Dict[str, Deque[Tuple[float, object]]] = {k: collections.deque()
                                                               for k in self.others}

    def add(self, kind: str, msg) -> None:
        """Buffer ``msg`` (any message with a Header) under ``kind``: ``'color'`` or one of
        ``others`` (KeyError otherwise), at its header stamp in float seconds."""
        t = stamp_to_sec(msg.header.stamp)
        (self.color if kind == 'color' else self.queues[kind]).append((t, msg))

    def ready(self, final: bool = False) -> List[Tuple[object, Dict[str, object]]]:
        """The colour frames that can be decided now, oldest first, each as (colour message, {kind:
        the message nearest its stamp within ``slop``, or None}); ``final=True`` (the bag ended)
        decides all that are left. A partner stays buffered for later colour frames until it is
        older than their stamp - ``slop``; of two equally near, the earlier in bag order wins."""
        out = []
        while self.color:
            t, color = self.color[0]
            if not final and any(not q or q[-1][0] < t + self.slop for q in self.queues.values()):
                break
            self.color.popleft()
            parts: Dict[str, object] = {}
            for kind, q in self.queues.items():
                while q and q[0][0] < t - self.slop:      # too old for this and later frames
                    q.popleft()
                best = min(((abs(tq - t), i) for i, (tq, _) in enumerate(q)
                            if abs(tq - t) <= self.slop), default=None)
                parts[kind] = q[best[1]][1] if best is not None else None
            out.append((color, parts))
        return out


def add_tf(buffer: tf2_ros.Buffer, raw: tuple, static: bool) -> int:
    """Put one raw ``/tf`` or ``/tf_static`` bag message (``read_messages(raw=True)``'s tuple)
    into ``buffer``; returns how many transforms it held. Decoded as ``tf2_msgs/TFMessage``
    (tf2 wants those types, not the bag's own dynamically generated classes)."""
    msg = TFMessage().deserialize(raw[1])
    for t in msg.transforms:
        if static:
            buffer.set_transform_static(t, 'bag')
        else:
            buffer.set_transform(t, 'bag')
    return len(msg.transforms)


def read_tf(bag: rosbag.Bag, buffer: tf2_ros.Buffer, topics: BagTopics) -> int:
    """Put every transform of the bag's ``/tf`` and ``/tf_static`` into ``buffer``; returns
    how many. (A separate pass over the bag: for a compressed bag it decompresses every chunk.)"""
    n = 0
    for topic, raw, _ in bag.read_messages(topics=[topics.tf, topics.tf_static], raw=True):
        if raw[2] != TFMessage._md5sum:
            raise ValueError('%s holds %s messages, not tf2_msgs/TFMessage' % (topic, raw[0]))
        n += add_tf(buffer, raw, topic == topics.tf_static)
    return n


def default_workers() -> int:
    """The mapping processes ``tools/offline_mapper`` uses by default: one per core beyond the
    first (which reads the bag and detects), at least 1, at most 4."""
    return max(1, min(4, (os.cpu_count() or 1) - 1))


#: message class per kind of topic the offline mapper reads
_KIND_TYPES = {'color': Image, 'depth': Image, 'mask': Image, 'info': CameraInfo}


class OfflineMapper:
    """Detection + mapping + world over a bag, frame by frame, in one process.

    Args:
        detection: detection parameters (``backend``, ``model_path``, tracker, ...).
        mapping: mapping parameters; ``tf_timeout`` is ignored (the buffer holds the whole
            bag's tf, nothing is waited for).
        world: world model parameters (``frame_id`` must be ``mapping.world_frame``).
        topics: the bag's topic names (the RealSense driver's by default).
        backend: a ready backend (default: ``make_backend(detection)``).
        tf_lookahead: seconds of bag record time read past a colour image before the frame is
            processed (the transforms its lookup can use), >= 0.
        workers: 0: every stage in this process, one frame after the other (serial); N >= 1:
            pipelined (:mod:`~semantic_mapping.ros.offline_pipeline`): reading, tf and detection
            here, mapping in N forked processes, the world model in one more. The same map
            either way.
        queue_size: frames each pipelined stage buffers ahead of the next, >= 1.

    Attributes:
        model: the serial run's world model (pipelined, the world process holds it; the map is
            saved from there).
        detection_stats, mapping_stats, world_stats: the components' stage samples and
            counters (pipelined, gathered from the processes at the end).
    """

    def __init__(self, detection: DetectionConfig, mapping: MappingConfig, world: WorldConfig,
                 topics: Optional[BagTopics] = None, backend: Optional[Backend] = None,
                 tf_lookahead: float = 1.0, workers: int = 0, queue_size: int = 4):
        if not tf_lookahead >= 0.0:
            raise ValueError('tf_lookahead must be >= 0 seconds, got %r' % (tf_lookahead,))
        if workers < 0 or queue_size < 1:
            raise ValueError('workers must be >= 0 and queue_size >= 1, got %r and %r'
                             % (workers, queue_size))
        self.workers = int(workers)
        self.queue_size = int(queue_size)
        self.tf_lookahead = float(tf_lookahead)
        if world.frame_id != mapping.world_frame:
            raise ValueError('the mapping world_frame %r and the world frame_id %r differ; set '
                             'both to the same frame' % (mapping.world_frame, world.frame_id))
        self.detection_cfg = detection
        self.mapping_cfg = dataclasses.replace(mapping, tf_timeout=0.0)
        self.world_cfg = world
        self.topics = topics or BagTopics()
        self.detection_stats = StageStats(window=100000)
        self.mapping_stats = StageStats(window=100000)
        self.world_stats = StageStats(window=100000)
        self.backend = backend if backend is not None else make_backend(detection)
        self.detector = FrameProcessor(self.backend, detection, self.detection_stats)
        self.model = WorldModel(world)
        self.buffer: Optional[tf2_ros.Buffer] = None
        self.mapper: Optional[MappingProcessor] = None
        self.load_dir = ''
        self._changes: List[Dict[str, object]] = []

    def _topic_kinds(self) -> Dict[str, str]:
        tp = self.topics
        kinds = {tp.color: 'color', tp.depth: 'depth', tp.color_info: 'info'}
        if self.detector.needs_instance_mask:
            kinds[tp.instance_mask] = 'mask'
        return kinds

    def run(self, bag_path: str, out_dir: str = '', progress: bool = True,
            max_frames: int = 0, stream: Optional[TextIO] = None,
            load_dir: str = '') -> OfflineResult:
        """Map the bag; save the map to ``out_dir`` (if given). With ``load_dir``, the map saved
        there is continued (a second visit: its objects keep their IDs and change-detection
        evidence), as a world node started on that ``map_dir`` and fed the bag would.

        Raises:
            OSError / rosbag.ROSBagException: the bag cannot be read, the map not written.
            ValueError: the bag lacks a topic the run needs (the message lists the bag's).
            PipelineError: with ``workers`` >= 1, a mapping worker or the world process failed
                (the text has its traceback).
            MapFormatError / ValueError: ``load_dir`` holds no readable map in the world frame.
        """
        stream = stream or sys.stderr
        res = OfflineResult()
        if load_dir:
            # checked here (the pipelined world process loads its own copy)
            res.loaded = load_into(self.model, load_dir)
            self.load_dir = load_dir
        tot = _Totals(('read', 'detection', 'mapping', 'world', 'clean_up'))
        t_start = time.perf_counter()
        kinds = self._topic_kinds()
        with rosbag.Bag(bag_path, 'r') as bag:
            types, tf_static, total = self._open(bag, bag_path, kinds, max_frames, stream)
            bar = Progress(total, 'offline_mapper', stream) if progress else None
            frames = self._frames(bag, types, kinds, tf_static, tot)
            if self.workers:
                first, last = self._run_pipelined(frames, res, tot, bar, max_frames, out_dir)
            else:
                first, last = self._run_serial(frames, res, tot, bar, max_frames)
        if not self.workers:
            res.changes = list(self._changes)
            self._clean_up(tot)
            objs = self.model.objects()
            res.objects = len(objs)
            res.confirmed = sum(1 for o in objs if o.confirmed)
            if out_dir:
                res.map_dir = save_map(out_dir, objs, frame_id=self.world_cfg.frame_id,
                                       next_id=self.model.next_id)
        res.bag_seconds = (last - first) if first is not None else 0.0
        res.seconds = time.perf_counter() - t_start
        res.stage_seconds = dict(tot.wall)
        res.stage_cpu_seconds = dict(tot.cpu)
        return res

    def _open(self, bag: rosbag.Bag, bag_path: str, kinds: Dict[str, str], max_frames: int,
              stream: TextIO) -> Tuple[Dict[str, type], Dict[str, bool], int]:
        """Check the bag's topics and types, make the tf buffer and the mapping processor;
        returns (message class per topic read, /tf and /tf_static -> static, frames to map)."""
        info = bag.get_type_and_topic_info().topics
        missing = [t for t in kinds if t not in info]
        if missing:
            raise ValueError('%s has no %s (it has: %s); for the ground_truth detector the '
                             'bag needs the simulator\'s instance mask (make_sim_bag)'
                             % (bag_path, ', '.join(missing), ', '.join(sorted(info))))
        types = dict((t, _KIND_TYPES[k]) for t, k in kinds.items())
        tf_static = {self.topics.tf: False, self.topics.tf_static: True}
        for t in tf_static:
            if t in info and t not in types:
                types[t] = TFMessage
        for t, cls in types.items():
            if info[t].msg_type != cls._type:
                raise ValueError('%s: %s holds %s messages, expected %s'
                                 % (bag_path, t, info[t].msg_type, cls._type))
        n_color = info[self.topics.color].message_count
        total = min(n_color, max_frames) if max_frames > 0 else n_color
        span = max(bag.get_end_time() - bag.get_start_time(), 0.0)
        self.buffer = tf2_ros.Buffer(cache_time=rospy.Duration.from_sec(span + 60.0),
                                     debug=False)
        if not any(info[t].message_count for t in tf_static if t in info):
            print('offline_mapper: %s has no transforms on %s / %s; every frame will be '
                  'dropped (no T_world_camera)' % (bag_path, self.topics.tf,
                                                  self.topics.tf_static), file=stream)
        self.mapper = MappingProcessor(
            self.mapping_cfg, self.buffer, self.mapping_stats,
            log_camera=lambda text, error: print('offline_mapper: %s' % text, file=stream))
        return types, tf_static, total

    def _frames(self, bag: rosbag.Bag, types: Dict[str, type], kinds: Dict[str, str],
                tf_static: Dict[str, bool], tot: '_Totals'
                ) -> Iterator[Tuple[object, Dict[str, object]]]:
        """The bag's colour frames in bag order, each (colour message, {kind: partner or None})
        once the bag has been read ``tf_lookahead`` seconds past it (the transforms recorded up
        to then are in the buffer); reading time goes to ``read``."""
        pairer = StampPairer([k for k in kinds.values() if k != 'color'],
                             self.detection_cfg.sync_slop)
        received: Dict[int, float] = {}        # id(colour message) -> bag record time
        waiting: Deque[Tuple[float, object, Dict[str, object]]] = collections.deque()
        t0 = tot.mark()
        for topic, raw, t_bag in bag.read_messages(topics=list(types), raw=True):
            now = t_bag.to_sec()
            if topic in tf_static:
                add_tf(self.buffer, raw, tf_static[topic])
            else:
                msg = types[topic]().deserialize(raw[1])
                kind = kinds[topic]
                if kind == 'color':
                    received[id(msg)] = now
                self._pairer_add(pairer, kind, msg, received, waiting)
            tot.add('read', t0)
            while waiting and waiting[0][0] + self.tf_lookahead <= now:
                yield waiting.popleft()[1:]
            t0 = tot.mark()
        for color, parts in pairer.ready(final=True):
            waiting.append((received.pop(id(color)), color, parts))
        tot.add('read', t0)
        while waiting:
            yield waiting.popleft()[1:]

    @staticmethod
    def _pairer_add(pairer: StampPairer, kind: str, msg, received: Dict[int, float],
                    waiting: Deque[Tuple[float, object, Dict[str, object]]]) -> None:
        pairer.add(kind, msg)
        for color, parts in pairer.ready():
            waiting.append((received.pop(id(color)), color, parts))

    def _run_serial(self, frames: Iterator[Tuple[object, Dict[str, object]]],
                    res: OfflineResult, tot: '_Totals', bar: Optional[Progress],
                    max_frames: int) -> Tuple[Optional[float], Optional[float]]:
        """Every stage in this process, one frame after the other; returns the first and last
        frame stamps (s)."""
        first = last = None
        clock = CleanupClock(self.world_cfg.cleanup_period)
        for color, parts in frames:
            stamp = self._frame(color, parts, res, tot)
            first = stamp if first is None else first
            last = stamp
            if clock.due(stamp):
                self._clean_up(tot)
            if bar is not None:
                bar.update(res.frames)
            if max_frames > 0 and res.frames >= max_frames:
                break
        return first, last

    def _run_pipelined(self, frames: Iterator[Tuple[object, Dict[str, object]]],
                       res: OfflineResult, tot: '_Totals', bar: Optional[Progress],
                       max_frames: int, out_dir: str
                       ) -> Tuple[Optional[float], Optional[float]]:
        """Reading and detection here, mapping in ``workers`` processes, the world model in
        another (:class:`~semantic_mapping.ros.offline_pipeline.Pipeline`); the result's
        counts, stage seconds (summed over the processes, (de)serialization included) and map
        come from the world process. Returns the first and last frame stamps (s)."""
        pipe = Pipeline(self.workers, self.mapping_cfg, self.world_cfg, out_dir,
                        self.queue_size, self.load_dir)
        try:
            for color, parts in frames:
                stamp = stamp_to_sec(color.header.stamp)
                det_msg = self._detect(color, parts, res, tot)
                meta: Dict[str, object] = {'stamp': stamp}
                blobs: List[bytes] = []
                if det_msg is not None:
                    t0 = tot.mark()
                    self._check_camera(det_msg)
                    try:
                        with self.mapping_stats.time('tf'):
                            T = self.mapper.lookup(color.header.frame_id, color.header.stamp)
                        meta['tf'] = T.reshape(-1).tolist()
                    except DropFrame as exc:
                        meta['tf_error'] = [exc.reason, str(exc), exc.key, exc.error]
                    blobs.append(serialize(det_msg))
                    tot.add('detection', t0)
                pipe.put(meta, blobs)
                if bar is not None:
                    bar.update(res.frames)
                if max_frames > 0 and res.frames >= max_frames:
                    break
            summary = pipe.finish()
        finally:
            pipe.close()
        res.mapped = summary['mapped']
        for reason, n in summary['dropped'].items():
            res.dropped[reason] = res.dropped.get(reason, 0) + n
        res.objects, res.confirmed = summary['objects'], summary['confirmed']
        res.map_dir = summary['map_dir']
        res.changes = summary['changes']
        for stage in ('mapping', 'world', 'clean_up'):
            tot.wall[stage] += summary['seconds'][stage]
            tot.cpu[stage] += summary['cpu'][stage]
        self.mapping_stats.merge(summary['mapping_stats'])
        self.world_stats.merge(summary['world_stats'])
        return summary['first'], summary['last']

    def _check_camera(self, det_msg) -> None:
        """The camera model line of the serial run (logged when the intrinsics change); a
        frame with an unusable model is dropped by its worker, as the serial run drops it."""
        try:
            self.mapper.check_camera(intrinsics_from_camera_info(det_msg.camera_info,
                                                                 self.mapping_cfg.undistort))
        except (ConversionError, DropFrame):
            pass

    def _clean_up(self, tot: '_Totals') -> None:
        t0 = tot.mark()
        removed = self.model.clean_up()
        self.world_stats.count('cleaned', len(removed))
        tot.add('clean_up', t0)

    def _detect(self, color, parts: Dict[str, object], res: OfflineResult, tot: '_Totals'):
        """Count the frame; its DetectionArray, or None when it is dropped (``unpaired``: a
        partner message is missing; ``detection``: bad input)."""
        res.frames += 1
        if any(v is None for v in parts.values()):
            res.dropped['unpaired'] = res.dropped.get('unpaired', 0) + 1
            return None
        t0 = tot.mark()
        try:
            det_msg, _, _ = self.detector.process(color, parts['depth'], parts['info'],
                                                  parts.get('mask'))
        except ConversionError:
            res.dropped['detection'] = res.dropped.get('detection', 0) + 1
            return None
        finally:
            tot.add('detection', t0)
        return det_msg

    def _frame(self, color, parts: Dict[str, object], res: OfflineResult,
               tot: '_Totals') -> float:
        """Detection, mapping and world for one colour frame; returns its stamp (s)."""
        stamp = stamp_to_sec(color.header.stamp)
        det_msg = self._detect(color, parts, res, tot)
        if det_msg is None:
            return stamp
        t0 = tot.mark()
        try:
            out, _ = self.mapper.process(det_msg)
        except DropFrame as exc:
            res.dropped[exc.reason] = res.dropped.get(exc.reason, 0) + 1
            return stamp
        finally:
            tot.add('mapping', t0)
        t0 = tot.mark()
        self.update_world(out)
        tot.add('world', t0)
        res.mapped += 1
        return stamp

    def update_world(self, msg) -> None:
        """One ObjectArray into the world model, exactly as the world node updates it."""
        result, _ = update_from_msg(self.model, msg, self.world_stats)
        entry = change_entry(result)
        if entry is not None:
            self._changes.append(entry)

    def timing_summary(self, res: OfflineResult) -> str:
        """A multi-line summary: totals per stage, then each component's stage medians."""
        lines = ['%d frames (%.1f s of bag) in %.1f s: %.1f frames/s, %.2fx real time; %d mapped, '
                 'dropped %s' % (res.frames, res.bag_seconds, res.seconds,
                                 res.frames / max(res.seconds, 1e-9),
                                 res.bag_seconds / max(res.seconds, 1e-9), res.mapped,
                                 ', '.join('%s %d' % kv for kv in sorted(res.dropped.items()))
                                 or 'none')]
        lines.append('%-10s %9s %9s %13s' % ('stage', 'total s', 'ms/frame', 'CPU ms/frame'))
        for k, v in res.stage_seconds.items():
            lines.append('%-10s %9.2f %9.2f %13.2f' % (k, v, 1e3 * v / max(res.frames, 1),
                                                       1e3 * res.stage_cpu_seconds.get(k, 0.0)
                                                       / max(res.frames, 1)))
        for name, st in (('detection', self.detection_stats), ('mapping', self.mapping_stats),
                         ('world', self.world_stats)):
            lines.append('%s: %s' % (name, st.format()))
        for ch in res.changes:
            if ch['removed']:
                moved = dict((a, b) for a, b in ch['moved'])
                lines.append('change detection at %.3f: removed %s' % (ch['stamp'], ', '.join(
                    '%s #%d%s' % (label, oid, ' (moved? now #%d)' % moved[oid]
                                  if oid in moved else '')
                    for oid, label in zip(ch['removed'], ch['labels']))))
        if res.loaded:
            lines.append('continued a map of %d objects' % res.loaded)
        lines.append('map: %d objects (%d confirmed)%s' % (res.objects, res.confirmed,
                                                           ' in %s' % res.map_dir
                                                           if res.map_dir else ''))
        return '\n'.join(lines)
