"""End to end: the offline mapper's frames per second and the live pipeline's sustained rate.

``python -m bench bench_e2e`` (or ``python bench/bench_e2e.py [--only offline|live|live-onnx]``):

- offline mapper (:class:`semantic_mapping.ros.offline.OfflineMapper`, what
  ``tools/offline_mapper`` runs), each run twice back to back: serial (``--workers 0``, records
  ``offline serial ...``) and pipelined with the tool's default workers (``offline ...``), on
  a 10 s recording of the simulator's ``lab`` scene with the
  ground-truth detector (no network): every object (~9 per frame), and only instances of at
  least ``MIN_PIXELS_3`` visible pixels (~3 objects per frame, the issue's goal). Frames per
  second (wall, and per second of CPU of the process and its children), wall time per frame
  (serial), and ms per frame of each stage (read, detection, mapping, world; pipelined, summed
  over the processes), with the load average at the start;
- offline mapper with the ONNX detector (the default model: the float32 export of the shared
  int8 model, :mod:`semantic_mapping.detection.models`; CPU) on the first ``KITCHEN_FRAMES``
  frames of the shared real clip (7-Scenes redkitchen, via ``tools/frames_to_bag``): frames per
  second with and without ``session.run``;
- the live ROS pipeline (``semantic_mapping.launch``, ground-truth detector, ``use_sim_time``) on
  a private master while ``rosbag play --clock -r R`` plays the lab recording at R = 0.5, 0.75, 1,
  1.5, 2, 3 (15-90 Hz; it stops once more than half the frames are lost): frames mapped per second, frames dropped (played colour frames that never
  reached the world model; per node: detection ``dropped_frames``, mapping
  ``frames_dropped_busy``, world ``dropped``, and what the subscriber queues lost), and the
  highest input rate with zero drops;
- the live pipeline with the real network (``backend:=onnx``, the default model, CPU) while
  ``rosbag play -r 1`` plays the first ``KITCHEN_LIVE_FRAMES`` frames of the real clip at its
  30 Hz: the detection node takes the newest frame whenever it is free, so the records are the
  frames detected and mapped per second, the frames it skipped, and the lag growth (arrival at
  ``/objects`` minus the frame's stamp, last tenth against first: ~0 s when the graph does not
  fall behind the camera).

The recordings are cached in ``bench/out/cache/`` (made once; ~1 minute).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

os.environ.setdefault('OMP_NUM_THREADS', '1')   # as the nodes and tools run Open3D
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, 'test')]      # bench, and the tests' support package

import numpy as np  # noqa: E402

from bench.common import OUT_DIR, record, write_results  # noqa: E402
from semantic_mapping.paths import shared_path  # noqa: E402
from support import bags  # noqa: E402

CACHE = os.path.join(OUT_DIR, 'cache')
LAB_SECONDS = 10.0
#: ground-truth instances with fewer visible pixels are left out: ~3 objects per frame in the lab
MIN_PIXELS_3 = 7000
KITCHEN_FRAMES = 40
#: frames of the real clip the live ONNX run plays (10 s at 30 Hz)
KITCHEN_LIVE_FRAMES = 300
#: interleaved serial / pipelined runs of the ~3 objects per frame offline measurement
OFFLINE_REPEAT = 3
RATES = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
BAG_HZ = 30.0


def log(msg: str) -> None:
    print('[bench_e2e %s] %s' % (time.strftime('%H:%M:%S'), msg), flush=True)


def lab_bag() -> str:
    """The lab recording (made once into bench/out/cache/; the default noise)."""
    t0 = time.monotonic()
    bag = bags.sim_bag(CACHE, 'lab', LAB_SECONDS, BAG_HZ)
    log('lab bag %s (%.0f s)' % (os.path.relpath(bag, ROOT), time.monotonic() - t0))
    return bag


def kitchen_bag(frames: int = KITCHEN_FRAMES) -> Optional[str]:
    """The first ``frames`` frames of the shared redkitchen clip as a bag (None without the
    shared data: the ONNX runs are skipped)."""
    folder = shared_path('data', 'redkitchen')
    if not os.path.isdir(folder):
        log('no %s: the ONNX run is skipped' % folder)
        return None
    return bags.frames_bag(folder, CACHE, frames, timeout=300)


def configs(**det: Any):
    from semantic_mapping.config import config_from_dict, load_yaml
    from semantic_mapping.detection.config import DetectionConfig
    from semantic_mapping.mapping import MappingConfig
    from semantic_mapping.world import WorldConfig

    def load(cls, name, overrides):
        values = load_yaml(os.path.join(ROOT, 'config', name + '.yaml'))
        for k, v in overrides.items():
            if isinstance(v, dict):
                values.setdefault(k, {}).update(v)
            else:
                values[k] = v
        return config_from_dict(cls, values)
    mcfg = load(MappingConfig, 'mapping', {})
    return (load(DetectionConfig, 'detection', det), mcfg,
            load(WorldConfig, 'world', {'frame_id': mcfg.world_frame}))


# ---------------------------------------------------------------------------------- offline

class Samples:
    """Samples per record name over repeated runs, in first-seen order; the per-run
    ``wall_s``, ``cpu_s`` and ``load_average_1min`` params become lists (one value a run)."""

    PER_RUN = ('wall_s', 'cpu_s', 'load_average_1min')

    def __init__(self):
        self.items: Dict[str, Dict[str, Any]] = {}

    def add(self, name: str, unit: str, samples, **params: Any) -> None:
        item = self.items.setdefault(name, {'unit': unit, 'samples': [], 'params': {}})
        item['samples'].extend(float(v) for v in np.asarray(samples, dtype=np.float64).ravel())
        for k, v in params.items():
            if k in self.PER_RUN:
                item['params'].setdefault(k, []).append(v)
            else:
                item['params'][k] = v

    def records(self) -> List[Dict[str, Any]]:
        return [record(name, it['unit'], it['samples'], runs=len(it['params'].get('wall_s', [1])),
                       **it['params']) for name, it in self.items.items()]


def offline(bag: str, label: str, records: Samples, workers: Optional[int] = None,
            **det: Any) -> None:
    """One offline run of ``bag``: ``workers`` None = the tool's default pipeline (records
    ``offline <label>: ...``), 0 = serial (``offline serial <label>: ...``)."""
    import resource
    from semantic_mapping.ros.offline import OfflineMapper, default_workers

    n_workers = default_workers() if workers is None else int(workers)
    prefix = 'offline %s' % label if workers is None else 'offline serial %s' % label
    dcfg, mcfg, wcfg = configs(**det)
    mapper = OfflineMapper(dcfg, mcfg, wcfg, workers=n_workers)
    per_frame: List[float] = []
    if not n_workers:
        inner = mapper._frame

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                per_frame.append(time.perf_counter() - t0)
        mapper._frame = timed
    load = os.getloadavg()[0]
    c0 = time.process_time()
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    res = mapper.run(bag, '', progress=False)
    k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the pipeline's processes have ended (joined) by now: their CPU is in RUSAGE_CHILDREN
    cpu = time.process_time() - c0 + (k1.ru_utime - k0.ru_utime) + (k1.ru_stime - k0.ru_stime)
    n = max(res.frames, 1)
    counters = mapper.detection_stats.counters()
    params = {'bag': os.path.basename(bag), 'detector': dcfg.backend, 'frames': res.frames,
              'mapped': res.mapped, 'objects_per_frame': round(counters.get('detections', 0) / n, 2),
              'objects_in_map': res.objects, 'wall_s': round(res.seconds, 2),
              'cpu_s': round(cpu, 2), 'workers': n_workers,
              'load_average_1min': round(load, 2)}
    if dcfg.backend == 'ground_truth':
        params['min_pixels'] = dcfg.ground_truth.min_pixels
    else:
        params['model'] = os.path.basename(mapper.backend.resolved.path)
    fps = res.frames / max(res.seconds, 1e-9)
    records.add('%s: frames/s' % prefix, 'frames/s', [fps], **params)
    records.add('%s: frames/s of process CPU' % prefix, 'frames/s', [res.frames / max(cpu, 1e-9)],
                **params)
    if per_frame:
        records.add('%s: wall time per frame' % prefix, 'ms', np.asarray(per_frame) * 1e3,
                    **params)
    for stage, seconds in res.stage_seconds.items():
        records.add('%s: stage %s' % (prefix, stage), 'ms/frame', [1e3 * seconds / n],
                    **params)
        records.add('%s: stage %s (thread CPU)' % (prefix, stage), 'ms/frame',
                    [1e3 * res.stage_cpu_seconds.get(stage, 0.0) / n], **params)
    if dcfg.backend == 'onnx':
        run = float(sum(mapper.detection_stats._samples.get('inference', ())))  # noqa: SLF001
        outside = max(res.seconds - run, 1e-9)
        records.add('%s: frames/s outside session.run' % prefix, 'frames/s',
                    [res.frames / outside], **params)
    log('%s (%d workers, load %.1f): %d frames in %.1f s (%.1f frames/s, %.1f per CPU second), '
        '%.2f objects/frame; stages ms/frame wall (thread CPU): %s' % (
            prefix, n_workers, load, res.frames, res.seconds, fps, res.frames / max(cpu, 1e-9),
            params['objects_per_frame'],
            ', '.join('%s %.1f (%.1f)' % (k, 1e3 * v / n, 1e3 * res.stage_cpu_seconds.get(k, 0) / n)
                      for k, v in res.stage_seconds.items())))


# ------------------------------------------------------------------------------------- live

class Listener:
    """Counts ObjectArray messages on /objects and keeps each node's latest /diagnostics."""

    def __init__(self):
        import rospy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from semantic_mapping.msg import ObjectArray
        self.rospy = rospy
        self.lock = threading.Lock()
        self.objects = 0
        self.arrivals: List[Tuple[float, float]] = []    # (wall time, frame stamp) of /objects
        self.diag: Dict[str, Dict[str, str]] = {}
        self.subs = [rospy.Subscriber('/objects', ObjectArray, self._on_objects, queue_size=100),
                     rospy.Subscriber('/diagnostics', DiagnosticArray, self._on_diag,
                                      queue_size=20)]
        self.clock = rospy.Publisher('/clock', Clock, queue_size=1)
        self.Clock = Clock

    def reset(self) -> None:
        with self.lock:
            self.objects = 0
            self.arrivals = []
            self.diag = {}

    def _on_objects(self, msg) -> None:
        now = time.monotonic()
        with self.lock:
            self.objects += 1
            self.arrivals.append((now, msg.header.stamp.to_sec()))

    def lag_growth(self) -> Optional[float]:
        """How much later (s) the last tenth of the frames reached /objects than the first tenth,
        relative to when the camera took them: the median of (arrival - stamp) over the last
        tenth minus that over the first. ~0 when the graph keeps up with the input (it may drop
        frames), growing with the run's length when a queue builds up. None with < 20 frames."""
        with self.lock:
            a = np.asarray(self.arrivals, dtype=np.float64)
        if len(a) < 20:
            return None
        lag = a[:, 0] - a[:, 1]
        k = max(len(a) // 10, 1)
        return float(np.median(lag[-k:]) - np.median(lag[:k]))

    def _on_diag(self, msg) -> None:
        with self.lock:
            for st in msg.status:
                self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def counter(self, node: str, key: str) -> int:
        with self.lock:
            try:
                return int(float(self.diag.get(node, {}).get(key, 0)))
            except ValueError:
                return 0

    def medians(self) -> Dict[str, Dict[str, float]]:
        """Per node, the median ms of each timed stage (its latest diagnostics)."""
        out: Dict[str, Dict[str, float]] = {}
        with self.lock:
            for node, values in self.diag.items():
                for k, v in values.items():
                    if k.endswith(' median ms'):
                        try:
                            out.setdefault(node, {})[k[:-len(' median ms')]] = round(float(v), 2)
                        except ValueError:
                            pass
        return out

    def tick_clock(self, t: float) -> None:
        self.clock.publish(self.Clock(clock=self.rospy.Time.from_sec(t)))


def node_cpu(launch_pid: int) -> Dict[str, float]:
    """CPU seconds (user + system) so far of each node roslaunch started, by node name."""
    import psutil
    out: Dict[str, float] = {}
    try:
        children = psutil.Process(launch_pid).children(recursive=True)
    except psutil.Error:
        return out
    for p in children:
        try:
            cmd = ' '.join(p.cmdline())
            t = p.cpu_times()
        except psutil.Error:
            continue
        for name in ('detection', 'mapping', 'world'):
            if '__name:=%s' % name in cmd:
                out[name] = t.user + t.system
    return out


def wait_cpu(p: subprocess.Popen, timeout: float) -> float:
    """Wait for ``p`` to end; returns the CPU seconds it and its children used (sampled every
    0.2 s until it exits, so the last fraction of a second may be missing)."""
    import psutil
    deadline = time.monotonic() + timeout
    used = 0.0
    try:
        proc = psutil.Process(p.pid)
    except psutil.Error:
        proc = None
    while p.poll() is None:
        if time.monotonic() > deadline:
            raise TimeoutError('rosbag play still running after %.0f s' % timeout)
        if proc is not None:      # the rosbag script runs the C++ player as its child
            try:
                t = proc.cpu_times()
                used = t.user + t.system + t.children_user + t.children_system + sum(
                    c.user + c.system for c in (k.cpu_times() for k in proc.children(True)))
            except psutil.Error:
                pass
        time.sleep(0.2)
    return used


def bag_frames(bag: str):
    import rosbag
    from semantic_mapping.ros.bag_writer import BagTopics
    tp = BagTopics()
    with rosbag.Bag(bag) as b:
        info = b.get_type_and_topic_info().topics
        return info[tp.color].message_count, b.get_end_time(), [
            t for t in (tp.color, tp.depth, tp.color_info, tp.instance_mask, tp.tf, tp.tf_static)
            if t in info]


def live_config_dir(min_pixels: int) -> str:
    """A copy of config/ whose detection.yaml leaves out ground-truth instances of fewer than
    ``min_pixels`` visible pixels (the launch files' config_dir arg points at it)."""
    import shutil
    import yaml
    d = tempfile.mkdtemp(prefix='bench_e2e_config_')
    src = os.path.join(ROOT, 'config')
    for name in os.listdir(src):
        shutil.copy(os.path.join(src, name), d)
    path = os.path.join(d, 'detection.yaml')
    with open(path) as f:
        det = yaml.safe_load(f)
    det['ground_truth']['min_pixels'] = int(min_pixels)
    with open(path, 'w') as f:
        yaml.safe_dump(det, f)
    return d


def play_and_settle(ros, lis: 'Listener', launch, bag: str, topics: Sequence[str], rate: float,
                    end_time: float, timeout: float, log_name: str, quiet: float = 2.0):
    """Reset ``lis``, ``rosbag play --clock -r rate`` ``topics`` of ``bag``, then keep the sim
    clock going past ``end_time`` (diagnostics and workers run on it) until the world node has
    taken every frame still on its way. Returns (the play process, its wall seconds, the CPU
    seconds it used, {node: CPU seconds it used meanwhile})."""
    from support.session import wait_until_settled
    lis.reset()
    cpu0 = node_cpu(launch.pid)
    t0 = time.monotonic()
    play = ros.popen(['rosbag', 'play', '--clock', '-q', '--wait-for-subscribers', '-r',
                      str(rate), bag, '--topics'] + list(topics), log_name=log_name)
    play_cpu = wait_cpu(play, timeout)
    t_play = time.monotonic() - t0
    t_sim = [end_time]

    def poll():
        t_sim[0] += 0.1
        lis.tick_clock(t_sim[0])
        return (lis.objects, lis.counter('/world', 'frames'))
    wait_until_settled(poll, timeout=20.0, quiet=quiet, interval=0.1)
    cpu1 = node_cpu(launch.pid)
    return play, t_play, play_cpu, dict((k, round(cpu1[k] - cpu0.get(k, 0.0), 2)) for k in cpu1)


def live(bag: str, records: List[Dict[str, Any]], rates=RATES,
         variants: Sequence[Optional[int]] = (None, MIN_PIXELS_3),
         kitchen: bool = True) -> None:
    """The live graph at each ``rosbag play`` rate, for each of ``variants`` (one rospy
    session for all: rospy cannot start twice in a process): None = every ground-truth
    instance (records ``live ...``), a number = instances with fewer visible pixels left out
    (``live ~3 objects per frame: ...``); then, with ``kitchen``, the real network on the real
    clip at 30 Hz (:func:`live_onnx`; its failure is raised after the records so far are
    kept)."""
    from support.session import RosSession

    n_color, end_time, topics = bag_frames(bag) if variants else (0, 0.0, [])
    with RosSession() as ros:
        ros.init_node('bench_e2e')
        import rospy
        lis = Listener()
        try:
            for min_pixels in variants:
                prefix = 'live ~3 objects per frame:' if min_pixels else 'live'
                extra = ['config_dir:=%s' % live_config_dir(min_pixels)] if min_pixels else []
                sustained = 0.0
                dropping = False
                for rate in sorted(rates):
                    hz = BAG_HZ * rate
                    map_dir = tempfile.mkdtemp(prefix='bench_e2e_map_')
                    launch = ros.launch('semantic_mapping', 'semantic_mapping.launch',
                                        ['use_sim_time:=true', 'backend:=ground_truth',
                                         'map_dir:=%s' % map_dir] + extra,
                                        log_name='roslaunch_%g_%s' % (rate, min_pixels or 'all'))
                    try:
                        ros.wait_for_nodes(['/detection', '/mapping', '/world'], timeout=120)
                        _wait_subscribed(ros, {'/detection_results': '/mapping', '/objects': '/world'})
                        play, t_play, play_cpu, node_cpu_s = play_and_settle(
                            ros, lis, launch, bag, topics, rate, end_time,
                            LAB_SECONDS / rate * 3 + 60,
                            'rosbag_play_%g_%s' % (rate, min_pixels or 'all'))
                        world = lis.counter('/world', 'frames')
                        mapped = lis.objects
                        det_drop = lis.counter('/detection', 'dropped_frames')
                        map_drop = lis.counter('/mapping', 'frames_dropped_busy')
                        world_drop = lis.counter('/world', 'dropped')
                        got = world if world else mapped
                        dropped = max(n_color - got, 0)
                        lost = max(dropped - det_drop - map_drop - world_drop, 0)
                        params = {'input_hz': hz, 'play_rate': rate, 'frames_played': n_color,
                                  'played_in_s': round(t_play, 2), 'objects_messages': mapped,
                                  'world_frames': world, 'detection_dropped': det_drop,
                                  'mapping_dropped_busy': map_drop, 'world_dropped': world_drop,
                                  'lost_in_queues': lost,
                                  'node_cpu_s': node_cpu_s,
                                  'rosbag_play_cpu_s': round(play_cpu, 2),
                                  'stage_median_ms': lis.medians()}
                        params['min_pixels'] = min_pixels or 1
                        records.append(record('%s mapped rate, input %g Hz' % (prefix, hz),
                                              'frames/s', [got / max(t_play, 1e-9)], **params))
                        records.append(record('%s dropped frames, input %g Hz' % (prefix, hz),
                                              'frames', [dropped], **params))
                        log('%s -r %g (%g Hz): %d of %d frames reached the world node in %.1f s; '
                            'dropped %d (detection %d, mapping %d, world %d, queues %d); CPU s: nodes '
                            '%s, rosbag play %.1f; stage medians ms %s'
                            % (prefix, rate, hz, got, n_color, t_play, dropped, det_drop, map_drop,
                               world_drop, lost, params['node_cpu_s'], play_cpu,
                               params['stage_median_ms']))
                        if dropped == 0 and not dropping:   # zero drops at this and every lower rate
                            sustained = hz
                        dropping = dropping or dropped > 0
                        if play.returncode != 0:
                            log('rosbag play exited with %s; see %s' % (play.returncode,
                                                                        ros.log_path('rosbag_play_%g_%s' % (rate, min_pixels or 'all'))))
                    finally:
                        ros.stop(launch)
                    if dropped > n_color // 2:
                        break
                records.append(record('%s sustained rate (zero drops)' % prefix, 'Hz',
                                      [sustained], rates=list(rates), detector='ground_truth',
                                      bag=os.path.basename(bag), min_pixels=min_pixels or 1))
            if kitchen:
                try:
                    live_onnx(ros, lis, records)
                except Exception as exc:  # noqa: BLE001 - keep the ground-truth records
                    log('live onnx run failed: %s: %s' % (type(exc).__name__, exc))
                    raise
        finally:
            rospy.signal_shutdown('bench done')


def live_onnx(ros, lis: 'Listener', records: List[Dict[str, Any]]) -> None:
    """The live graph with the real network (default model, CPU) while ``rosbag play -r 1``
    plays ``KITCHEN_LIVE_FRAMES`` of the real clip (:func:`kitchen_bag`) at its 30 Hz: the
    detection node takes the newest frame whenever it is free (the others count as its
    ``dropped_frames``), so it maps what it can; records the frames detected and mapped per second, the drops, and the lag
    growth (does the graph fall behind the camera?). Nothing without the shared clip."""
    bag = kitchen_bag(KITCHEN_LIVE_FRAMES)
    if bag is None:
        return
    n_color, end_time, topics = bag_frames(bag)
    map_dir = tempfile.mkdtemp(prefix='bench_e2e_map_')
    launch = ros.launch('semantic_mapping', 'semantic_mapping.launch',
                        ['use_sim_time:=true', 'backend:=onnx', 'map_dir:=%s' % map_dir],
                        log_name='roslaunch_onnx')
    try:
        ros.wait_for_nodes(['/detection', '/mapping', '/world'], timeout=120)
        _wait_subscribed(ros, {'/detection_results': '/mapping', '/objects': '/world'})
        time.sleep(3.0)     # margin after the nodes registered (the model loads before that)
        _, t_play, play_cpu, node_cpu_s = play_and_settle(
            ros, lis, launch, bag, topics, 1.0, end_time, n_color / BAG_HZ * 3 + 60,
            'rosbag_play_onnx', quiet=3.0)
        detected = lis.counter('/detection', 'frames')
        det_drop = lis.counter('/detection', 'dropped_frames')
        world = lis.counter('/world', 'frames')
        growth = lis.lag_growth()
        params = {'input_hz': BAG_HZ, 'play_rate': 1.0, 'frames_played': n_color,
                  'played_in_s': round(t_play, 2), 'detected': detected,
                  'detection_dropped': det_drop, 'world_frames': world,
                  'objects_messages': lis.objects,
                  'node_cpu_s': node_cpu_s,
                  'rosbag_play_cpu_s': round(play_cpu, 2), 'stage_median_ms': lis.medians(),
                  'bag': os.path.basename(bag), 'load_average_1min': round(os.getloadavg()[0], 2)}
        prefix = 'live onnx (default model, CPU), real clip at 30 Hz:'
        records.append(record('%s frames detected per second' % prefix, 'frames/s',
                              [detected / max(t_play, 1e-9)], **params))
        records.append(record('%s frames mapped per second' % prefix, 'frames/s',
                              [world / max(t_play, 1e-9)], **params))
        records.append(record('%s frames the detection node skipped (newest wins)' % prefix,
                              'frames', [det_drop], **params))
        if growth is not None:
            records.append(record('%s lag growth, last tenth vs first' % prefix, 's', [growth],
                                  **params))
        log('%s %d of %d frames detected, %d reached the world node in %.1f s (%.1f / %.1f per s); '
            'detection skipped %d; lag growth %s s; CPU s: nodes %s, rosbag play %.1f; stage '
            'medians ms %s' % (prefix, detected, n_color, world, t_play, detected / t_play,
                               world / t_play, det_drop,
                               'n/a' if growth is None else '%.3f' % growth,
                               params['node_cpu_s'], play_cpu, params['stage_median_ms']))
    finally:
        ros.stop(launch)


def _wait_subscribed(ros, wanted: Dict[str, str], timeout: float = 60.0) -> None:
    """Wait until each topic has the given node among its subscribers."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        subs = dict((t, set(n)) for t, n in ros.system_state()[1])
        if all(node in subs.get(topic, ()) for topic, node in wanted.items()):
            return
        time.sleep(0.2)
    raise TimeoutError('subscriptions not up after %.0f s: %s' % (timeout, wanted))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--only', choices=['offline', 'live', 'live-onnx'],
                    help='one part (live-onnx: only the real network on the real clip, live)')
    ap.add_argument('--rates', type=float, nargs='+', default=list(RATES),
                    help='rosbag play rates for the live run')
    args = ap.parse_args()
    records: List[Dict[str, Any]] = []
    failures: List[str] = []
    try:
        measure_all(args, records, failures)
    except KeyboardInterrupt:       # python -m bench's time limit: keep what was measured
        failures.append('interrupted (time limit or Ctrl-C); the records so far are kept')
    write_results('bench_e2e', records)
    if failures:
        sys.exit('bench_e2e: ' + '; '.join(failures))


def measure_all(args, records: List[Dict[str, Any]], failures: List[str]) -> None:
    if args.only == 'live-onnx':
        if not os.path.isdir(shared_path('data', 'redkitchen')):
            failures.append('no shared redkitchen clip for the live ONNX run')
        else:
            live('', records, (), variants=())
        return
    bag = lab_bag()
    if args.only in (None, 'offline'):
        # serial and pipelined interleaved, OFFLINE_REPEAT times for the goal's ~3 objects per
        # frame: the machine's state drifts, the medians compare them under the same one
        acc = Samples()
        try:
            for _ in range(OFFLINE_REPEAT):
                for workers in (0, None):
                    offline(bag, 'lab, ground truth, ~3 objects per frame', acc, workers,
                            backend='ground_truth', ground_truth={'min_pixels': MIN_PIXELS_3})
            for workers in (0, None):
                offline(bag, 'lab, ground truth, all objects', acc, workers,
                        backend='ground_truth')
            kb = kitchen_bag()
            if kb is not None:
                try:
                    for workers in (0, None):
                        offline(kb, 'redkitchen, onnx (default model, CPU)', acc, workers,
                                backend='onnx')
                except Exception as exc:  # noqa: BLE001 - the live part still runs
                    failures.append('onnx offline run: %s: %s' % (type(exc).__name__, exc))
        finally:
            records.extend(acc.records())
    if args.only in (None, 'live'):
        try:
            live(bag, records, args.rates)
        except Exception as exc:  # noqa: BLE001 - keep the offline records
            failures.append('live pipeline: %s: %s' % (type(exc).__name__, exc))


if __name__ == '__main__':
    main()
