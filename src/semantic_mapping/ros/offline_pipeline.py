"""The offline mapper's process pipeline: mapping workers and the world process.

:class:`Pipeline` forks ``N`` mapping processes and one world process; the process that makes
it (the *front*: bag reading, tf buffer, detection, which holds the onnxruntime session and
ByteTrack) feeds it one frame at a time in bag order::

    front --frame i--> mapping worker i mod N --ObjectArray i--> world process --summary--> front

- frame ``i`` goes to worker ``i mod N`` and the world process takes frame ``i`` from worker
  ``i mod N``: the world model sees the frames in bag order, as a serial run does, with no
  reordering buffer; mapping one frame depends only on its DetectionArray and transform, so the
  workers can run ahead of each other by up to ``queue_size`` frames;
- every frame goes through, a dropped one as its index and stamp alone, so that the world
  process runs ``clean_up`` on the same frames' stamps as a serial run;
- messages cross the pipes as bytes (``multiprocessing`` connections' ``send_bytes``): a JSON
  header (index, stamp, transform as exact float64 values, drop reason, log lines) and the ROS
  messages serialized as ROS serializes them (genpy), the same bytes the live nodes exchange;
  nothing is pickled;
- each receiving end has a reader thread with a bounded queue of ``queue_size`` frames: a
  sender blocks when its receiver is that far behind;
- an exception in a worker or in the world process comes back to the front as
  :class:`PipelineError` with the traceback; a process that dies without a word (killed)
  closes its pipes, and the front learns it from the end-of-file the others then see, never by
  waiting forever.

The children are forked (``fork`` start method): the mapping and world code they run does not
touch the front's onnxruntime threads, and they get their configuration by inheritance.
"""

from __future__ import annotations

import io
import json
import multiprocessing
import queue
import threading
import time
import traceback
from multiprocessing.connection import Connection
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.mapping import MappingConfig
from semantic_mapping.msg import DetectionArray, ObjectArray
from semantic_mapping.ros.mapping_node import DropFrame, MappingProcessor
from semantic_mapping.ros.world_node import update_from_msg
from semantic_mapping.timing import StageStats
from semantic_mapping.world import WorldConfig, WorldModel, read_map, save_map

#: one message on a pipe: (header, payloads)
Item = Tuple[Dict[str, Any], List[bytes]]


class PipelineError(RuntimeError):
    """A stage of the pipeline failed; the text names the process and has its traceback."""


def serialize(msg) -> bytes:
    """A ROS message's wire bytes (what ``rospy`` sends)."""
    buff = io.BytesIO()
    msg.serialize(buff)
    return buff.getvalue()


def send(conn: Connection, meta: Dict[str, Any], blobs: Sequence[bytes] = ()) -> None:
    """Send one item: the JSON header ``meta`` (it must not hold the key ``n``), then each blob.
    One writer per connection."""
    conn.send_bytes(json.dumps(dict(meta, n=len(blobs))).encode('utf-8'))
    for b in blobs:
        conn.send_bytes(b)


def receive(conn: Connection) -> Item:
    """The next item :func:`send` sent. Raises EOFError / OSError when the other end closed."""
    meta = json.loads(conn.recv_bytes().decode('utf-8'))
    blobs = [conn.recv_bytes() for _ in range(int(meta.pop('n')))]
    return meta, blobs


class Inbox:
    """A reader thread that receives items from ``conn`` into a queue of ``size`` items;
    :meth:`get` returns the next, or None once the other end is closed (or a read failed)."""

    def __init__(self, conn: Connection, size: int):
        self._conn = conn
        self._q: 'queue.Queue[Optional[Item]]' = queue.Queue(maxsize=max(int(size), 1))
        self._thread = threading.Thread(target=self._run, name='offline_inbox', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while True:
                self._q.put(receive(self._conn))
        except (EOFError, OSError, ValueError):
            self._q.put(None)

    def get(self) -> Optional[Item]:
        """The next item, oldest first; None: no more will come."""
        return self._q.get()


def _given_transform(meta: Dict[str, Any]) -> Callable[[], np.ndarray]:
    """The ``transform`` argument of :meth:`MappingProcessor.process` from a frame header: the
    front's lookup result (``tf``: 16 floats, row-major) or its failure (``tf_error``: reason,
    text, key, error flag), raised as that DropFrame."""
    def transform() -> np.ndarray:
        if meta.get('tf') is None:
            reason, text, key, error = meta['tf_error']
            raise DropFrame(reason, text, key, bool(error))
        return np.asarray(meta['tf'], dtype=np.float64).reshape(4, 4)
    return transform


def _mapping_worker(k: int, cfg: MappingConfig, conn_in: Connection, conn_out: Connection,
                    queue_size: int) -> None:
    """Worker ``k``: DetectionArray + transform -> ObjectArray for each frame it gets; at the end
    ``{'end': k, 'stats', 'wall', 'cpu'}`` (its mapping stats and stage seconds), on an error
    ``{'error': text}``."""
    stats = StageStats(window=1000000)
    processor = MappingProcessor(cfg, None, stats)
    inbox = Inbox(conn_in, queue_size)
    wall = cpu = 0.0
    try:
        while True:
            item = inbox.get()
            if item is None:
                break
            meta, blobs = item
            out = {'i': meta['i'], 'stamp': meta['stamp']}
            payload: List[bytes] = []
            if blobs:
                t0, c0 = time.perf_counter(), time.thread_time()
                try:
                    msg = DetectionArray().deserialize(blobs[0])
                    objects, _ = processor.process(msg, _given_transform(meta))
                    payload.append(serialize(objects))
                except DropFrame as exc:
                    out['drop'] = exc.reason
                wall += time.perf_counter() - t0
                cpu += time.thread_time() - c0
            send(conn_out, out, payload)
        send(conn_out, {'end': k, 'stats': stats.state(), 'wall': wall, 'cpu': cpu})
    except (BrokenPipeError, EOFError):
        return                                   # the world process is gone; it reports why
    except Exception:  # noqa: BLE001 - any failure goes back to the front
        try:
            send(conn_out, {'error': 'mapping worker %d: %s' % (k, traceback.format_exc())})
        except OSError:
            pass


class CleanupClock:
    """When the world node's clean-up runs on the data clock: not at the first frame, then at
    each frame whose stamp is ``period`` seconds or more past the previous clean-up's (or the
    first frame's); never with ``period`` <= 0."""

    def __init__(self, period: float):
        self.period = float(period)
        self.next: Optional[float] = None

    def due(self, stamp: float) -> bool:
        """Whether a clean-up runs after the frame of ``stamp`` (seconds)."""
        if self.next is None:
            self.next = stamp + self.period
            return False
        if self.period > 0 and stamp >= self.next:
            self.next = stamp + self.period
            return True
        return False


def load_into(model: WorldModel, map_dir: str) -> int:
    """Continue the saved map at ``map_dir`` (a second visit): its objects, IDs, next free ID
    and change-detection evidence go into ``model`` (replacing what it holds); returns how
    many objects.

    Raises:
        MapFormatError: no readable map there. ValueError: it is in another frame than the
            model's.
    """
    saved = read_map(map_dir)
    if saved.frame_id != model.cfg.frame_id:
        raise ValueError('the map at %s is in frame %r, the world model maps in %r'
                         % (map_dir, saved.frame_id, model.cfg.frame_id))
    return len(model.load(saved.objects, replace=True, next_id=saved.next_id))


def change_entry(result) -> Optional[Dict[str, Any]]:
    """A frame's change detection as a JSON-able entry (stamp, removed IDs and labels, moved
    pairs, added IDs), or None when it changed nothing."""
    ch = result.change if result is not None else None
    if ch is None or not (ch.removed or ch.added):
        return None
    return {'stamp': ch.stamp, 'removed': list(ch.removed),
            'labels': [r.label for r in ch.records], 'moved': [list(m) for m in ch.moved],
            'added': list(ch.added)}


def _world_process(cfg: WorldConfig, inboxes: List[Inbox], conn_out: Connection,
                   out_dir: str, load_dir: str = '') -> None:
    """Frames in order from the workers (frame i from worker i mod N) into a world model,
    clean-ups on their stamps, the last clean-up and the saved map; sends the summary (or
    ``{'error': text}``) to the front."""
    try:
        summary = _world_loop(cfg, inboxes, out_dir, load_dir)
    except Exception:  # noqa: BLE001 - any failure goes back to the front
        summary = {'error': 'world process: %s' % traceback.format_exc()}
    try:
        send(conn_out, summary)
    except OSError:
        pass


def _world_loop(cfg: WorldConfig, inboxes: List[Inbox], out_dir: str,
                load_dir: str = '') -> Dict[str, Any]:
    n = len(inboxes)
    model = WorldModel(cfg)
    loaded = load_into(model, load_dir) if load_dir else 0
    changes: List[Dict[str, Any]] = []
    world_stats = StageStats(window=1000000)
    mapping_stats = StageStats(window=1000000)
    clock = CleanupClock(cfg.cleanup_period)
    seconds = {'mapping': 0.0, 'world': 0.0, 'clean_up': 0.0}
    cpu = dict.fromkeys(seconds, 0.0)
    dropped: Dict[str, int] = {}
    mapped = 0
    stamps: List[float] = []
    ended: set = set()

    def take(k: int) -> Dict[str, Any]:
        item = inboxes[k].get()
        if item is None:
            raise PipelineError('mapping worker %d stopped without a word (killed?)' % k)
        meta, blobs = item
        if 'error' in meta:
            raise PipelineError(meta['error'])
        if 'end' in meta:
            ended.add(k)
            mapping_stats.merge(meta['stats'])
            seconds['mapping'] += meta['wall']
            cpu['mapping'] += meta['cpu']
        meta['blobs'] = blobs
        return meta

    def timed(stage: str, fn: Callable[[], Any]) -> Any:
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return fn()
        finally:
            seconds[stage] += time.perf_counter() - t0
            cpu[stage] += time.thread_time() - c0

    def clean_up() -> None:
        world_stats.count('cleaned', len(model.clean_up()))

    i = 0
    while True:
        meta = take(i % n)
        if 'end' in meta:                      # frame i does not exist: every worker is done
            for k in range(n):
                if k not in ended and 'end' not in take(k):
                    raise PipelineError('mapping worker %d sent frames after the last' % k)
            break
        if meta['i'] != i:
            raise PipelineError('frame %d arrived where frame %d was due' % (meta['i'], i))
        if 'drop' in meta:
            dropped[meta['drop']] = dropped.get(meta['drop'], 0) + 1
        elif meta['blobs']:
            blob = meta['blobs'][0]
            result, _ = timed('world', lambda: update_from_msg(
                model, ObjectArray().deserialize(blob), world_stats))
            entry = change_entry(result)
            if entry is not None:
                changes.append(entry)
            mapped += 1
        stamps.append(meta['stamp'])
        if clock.due(meta['stamp']):
            timed('clean_up', clean_up)
        i += 1
    timed('clean_up', clean_up)
    objs = model.objects()
    map_dir = save_map(out_dir, objs, frame_id=cfg.frame_id, next_id=model.next_id) \
        if out_dir else ''
    return {'mapped': mapped, 'dropped': dropped, 'objects': len(objs),
            'confirmed': sum(1 for o in objs if o.confirmed), 'map_dir': map_dir,
            'first': stamps[0] if stamps else None, 'last': stamps[-1] if stamps else None,
            'seconds': seconds, 'cpu': cpu, 'world_stats': world_stats.state(),
            'mapping_stats': mapping_stats.state(), 'loaded': loaded, 'changes': changes}


class Pipeline:
    """``workers`` mapping processes and the world process, forked at construction.

    Args:
        workers: mapping processes, >= 1.
        mapping: the mapping parameters (the workers' :class:`MappingProcessor`).
        world: the world model parameters.
        out_dir: where the world process saves the map ('' = not saved).
        queue_size: frames each receiving end buffers, >= 1.
        load_dir: a saved map the world process continues (:func:`load_into`; '' = none).

    :meth:`put` one frame after the other, then :meth:`finish` for the summary; :meth:`close`
    (always, e.g. in ``finally``) ends the processes. Raises :class:`PipelineError` from
    :meth:`put` or :meth:`finish` when a stage failed.
    """

    def __init__(self, workers: int, mapping: MappingConfig, world: WorldConfig,
                 out_dir: str = '', queue_size: int = 4, load_dir: str = ''):
        if workers < 1:
            raise ValueError('workers must be >= 1, got %r' % (workers,))
        ctx = multiprocessing.get_context('fork')
        self.n = int(workers)
        self._i = 0
        # every pipe end is open in each process forked after it was made: each child closes
        # the ends it does not use, so that an end-of-file reaches the reader when the only
        # writer goes
        to_workers = [ctx.Pipe(duplex=False) for _ in range(self.n)]      # (recv, send)
        to_world = [ctx.Pipe(duplex=False) for _ in range(self.n)]
        self._result, result_send = ctx.Pipe(duplex=False)
        ends = [e for p in to_workers + to_world for e in p] + [self._result, result_send]
        self.procs: List[multiprocessing.process.BaseProcess] = []
        for k in range(self.n):
            mine = (to_workers[k][0], to_world[k][1])
            self.procs.append(ctx.Process(target=_child, name='offline_mapping_%d' % k, args=(
                [e for e in ends if all(e is not m for m in mine)], _mapping_worker,
                (k, mapping, to_workers[k][0], to_world[k][1], queue_size)), daemon=True))
        mine_w = [r for r, _ in to_world] + [result_send]
        self.procs.append(ctx.Process(target=_child, name='offline_world', args=(
            [e for e in ends if all(e is not m for m in mine_w)], _world_child,
            (world, [r for r, _ in to_world], result_send, out_dir, queue_size, load_dir)),
            daemon=True))
        for p in self.procs:
            p.start()
        for e in ends:
            if e is not self._result and all(e is not s for _, s in to_workers):
                e.close()
        self._send = [s for _, s in to_workers]

    def put(self, meta: Dict[str, Any], blobs: Sequence[bytes] = ()) -> None:
        """The next frame (in bag order): ``meta`` has ``stamp`` (s) and, with a DetectionArray
        in ``blobs``, ``tf`` or ``tf_error`` (see :func:`_given_transform`)."""
        try:
            send(self._send[self._i % self.n], dict(meta, i=self._i), blobs)
        except OSError:              # the worker is gone: the world process says why
            raise PipelineError(self._failure())
        self._i += 1

    def finish(self, timeout: float = 3600.0) -> Dict[str, Any]:
        """Close the input and wait for the world process's summary (see :func:`_world_loop`)."""
        for s in self._send:
            s.close()
        summary = self._wait(timeout)
        if 'error' in summary:
            raise PipelineError(summary['error'])
        return summary

    def _wait(self, timeout: float) -> Dict[str, Any]:
        deadline = time.monotonic() + timeout
        while not self._result.poll(0.2):
            if not self.procs[-1].is_alive() or time.monotonic() > deadline:
                if self._result.poll(0):
                    break
                return {'error': 'the world process %s' % (
                    'died with exit code %s' % self.procs[-1].exitcode
                    if not self.procs[-1].is_alive() else 'did not finish in %.0f s' % timeout)}
        try:
            return receive(self._result)[0]
        except (EOFError, OSError) as exc:
            return {'error': 'the world process closed its pipe: %s' % exc}

    def _failure(self) -> str:
        for s in self._send:
            s.close()
        return self._wait(60.0).get('error', 'a mapping worker stopped early')

    def close(self) -> None:
        """Close the pipes and end the processes: after :meth:`finish` they have ended; after
        a failure the workers end at the end of their input, the world process when its result
        pipe is gone, and any still running after 5 s is terminated."""
        for s in self._send:
            s.close()
        self._result.close()
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5.0)


def _world_child(cfg: WorldConfig, conns: List[Connection], conn_out: Connection, out_dir: str,
                 queue_size: int, load_dir: str) -> None:
    _world_process(cfg, [Inbox(c, queue_size) for c in conns], conn_out, out_dir, load_dir)


def _child(close: List[Connection], target: Callable[..., None], args: tuple) -> None:
    """A forked child: close the pipe ends it does not use, then run ``target(*args)``."""
    for c in close:
        c.close()
    target(*args)
