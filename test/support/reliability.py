"""Fault and load tooling for the live pipeline (test/rostest/faults.test, load.test,
scripts/stress.py): start the real nodes with roslaunch, SIGKILL one by its node name (the world
node right after an autosave: :func:`kill_world_after_autosave`), play a simulator bag, hammer
the world node's services from several client processes, sample a node's memory, scan the node
logs for exceptions, and check the map's consistency afterwards.

Everything runs through a :class:`~support.session.RosSession`, so every process started here
ends when the session closes (:meth:`~support.session.RosSession.attach` makes one for a master
that already runs, rostest's).
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
import xmlrpc.client
from typing import Dict, List, Optional, Sequence, Tuple

from support import ROOT, TEST_DIR, bags
from support.session import RosSession
from support.world_client import WorldClient, summary

#: cached simulator bags of the reliability runs (git-ignored)
CACHE_DIR = os.path.join(ROOT, 'stress', 'out', 'cache')

#: node name -> launch file of the package that starts it
LAUNCH_FILES = {'/detection': 'detection.launch', '/mapping': 'mapping.launch',
                '/world': 'world.launch'}


# ------------------------------------------------------------------------------------ inputs

def replay_bag(scene: str = 'lab', seconds: float = 30.0, rate: float = 10.0,
               speed: Optional[float] = None, gt_every: int = 10) -> str:
    """The reliability runs' recording (:func:`support.bags.sim_bag` in :data:`CACHE_DIR`):
    colour noise off (``colour_sigma=0``: the bag compresses ~2.5x), depth noise the default
    ``realsense`` preset. ``speed`` (m/s) overrides the base's speed (the large ``warehouse``
    loop takes 116 s at the default 0.4 m/s). Returns the bag's path."""
    return bags.sim_bag(CACHE_DIR, scene, seconds, rate, speed=speed, gt_every=gt_every,
                        noise_set={'colour_sigma': 0.0})


# ----------------------------------------------------------------------------------- nodes

class Pipeline:
    """The detection (ground-truth backend), mapping and world nodes, each in its own
    ``roslaunch`` so that one can be killed and started again.

    Attributes:
        ros: the session the roslaunches run in.
        world_args: extra ``world.launch`` args, e.g. ``['map_dir:=/tmp/m', 'autosave_period:=2']``.
        launches: node name -> its running roslaunch.
        starts: node name -> how many times it was started (names its log, ``world_2.out``).
    """

    def __init__(self, ros: RosSession, world_args: Sequence[str] = ()):
        self.ros = ros
        self.world_args = list(world_args)
        self.launches: Dict[str, subprocess.Popen] = {}
        self.starts: Dict[str, int] = {}
        self._dead: Dict[str, str] = {}     # node / service name -> URI of a killed node's

    def start(self, node: str) -> None:
        """``roslaunch semantic_mapping <node>.launch`` (log ``<node>_<n>.out``)."""
        args = {'/detection': ['backend:=ground_truth'], '/world': self.world_args}.get(node, [])
        n = self.starts.get(node, 0) + 1
        self.starts[node] = n
        self.launches[node] = self.ros.launch('semantic_mapping', LAUNCH_FILES[node], args,
                                              log_name='%s_%d' % (node.strip('/'), n))

    def start_all(self, timeout: float = 90.0) -> None:
        """Start world, mapping and detection; wait until they are ready (:meth:`wait_ready`)."""
        for node in ('/world', '/mapping', '/detection'):
            self.start(node)
        self.wait_ready(timeout)

    def wait_ready(self, timeout: float = 90.0, nodes: Sequence[str] = ()) -> None:
        """Wait until the given nodes (default: all started) subscribe to their inputs and the
        world's services are up. Asks each node itself (its XML-RPC ``getSubscriptions``), not
        only the master: after a SIGKILL the master still lists the dead node's topics and
        services until a new node of that name registers them again."""
        want = {'/detection': '/camera/ground_truth/instance_mask', '/mapping': '/detection_results',
                '/world': '/objects'}
        deadline = time.monotonic() + timeout
        for node in nodes or list(self.launches):
            while not self._ready(node, want[node]):
                launch = self.launches.get(node)
                if launch is not None and launch.poll() is not None:
                    raise RuntimeError('roslaunch of %s exited with %s; see %s' % (
                        node, launch.returncode,
                        self.ros.log_path('%s_%d' % (node.strip('/'), self.starts[node]))))
                if time.monotonic() > deadline:
                    raise TimeoutError('%s did not subscribe to %s within %.0f s'
                                       % (node, want[node], timeout))
                time.sleep(0.2)

    def _ready(self, node: str, topic: str) -> bool:
        master = xmlrpc.client.ServerProxy(self.ros.uri)
        code, _, uri = master.lookupNode('/reliability', node)
        if code != 1 or uri == self._dead.get(node):
            return False
        try:
            code, _, subs = xmlrpc.client.ServerProxy(uri).getSubscriptions('/reliability')
        except OSError:
            return False
        if code != 1 or topic not in [t for t, _ in subs]:
            return False
        if node == '/world':
            code, _, service = master.lookupService('/reliability', '/world/get_all_objects')
            return code == 1 and service != self._dead.get('/world/get_all_objects')
        return True

    def pid(self, node: str) -> int:
        """The process ID of a running node (its XML-RPC getPid)."""
        code, msg, uri = xmlrpc.client.ServerProxy(self.ros.uri).lookupNode('/reliability', node)
        if code != 1:
            raise RuntimeError('node %s is not registered: %s' % (node, msg))
        code, msg, pid = xmlrpc.client.ServerProxy(uri).getPid('/reliability')
        if code != 1:
            raise RuntimeError('getPid of %s failed: %s' % (node, msg))
        return int(pid)

    def sigkill(self, node: str, timeout: float = 10.0) -> int:
        """SIGKILL the node's process (no shutdown hook runs, nothing is saved), wait until it
        is gone, then end its roslaunch. Returns the killed PID."""
        pid = self.pid(node)
        master = xmlrpc.client.ServerProxy(self.ros.uri)
        self._dead[node] = master.lookupNode('/reliability', node)[2]
        if node == '/world':
            self._dead['/world/get_all_objects'] = master.lookupService(
                '/reliability', '/world/get_all_objects')[2]
        os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + timeout
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if _alive(pid):
            raise RuntimeError('%s (pid %d) survived SIGKILL' % (node, pid))
        launch = self.launches.pop(node, None)
        if launch is not None:
            self.ros.stop(launch)
        return pid

    def stop(self, node: str) -> None:
        """End the node's roslaunch (SIGINT first: the node shuts down as on Ctrl-C)."""
        launch = self.launches.pop(node, None)
        if launch is not None:
            self.ros.stop(launch)

    def stop_all(self) -> None:
        """:meth:`stop` every node started."""
        for node in ('/detection', '/mapping', '/world'):
            self.stop(node)


def _alive(pid: int) -> bool:
    try:
        with open('/proc/%d/stat' % pid) as f:
            return f.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


def play(ros: RosSession, bag: str, rate: float = 1.0, start: float = 0.0,
         duration: float = 0.0, loop: bool = False, log_name: str = 'rosbag_play'
         ) -> subprocess.Popen:
    """``rosbag play --clock`` of ``bag`` (from ``start`` s, for ``duration`` s if > 0, looped)."""
    cmd = ['rosbag', 'play', '--clock', '-q', '-r', str(rate), '-s', str(start)]
    if duration > 0:
        cmd += ['-u', str(duration)]
    if loop:
        cmd.append('-l')
    return ros.popen(cmd + [bag], log_name=log_name)


# --------------------------------------------------------------------------------- the map

def fused_into(missing: dict, later: Dict[int, dict], radius: float = 1.0) -> Optional[int]:
    """The object of ``later`` (id -> :func:`~support.world_client.summary`) that an object no
    longer there could have been fused into (``fuse_fragments``; a fusion keeps the earlier
    ``first_seen`` and adds the detections): same label, centroid within ``radius`` metres,
    first seen no later, at least as many detections; None if there is none (then the object
    was lost)."""
    best = None
    for oid, o in later.items():
        if o['label'] != missing['label'] or o['n_detections'] < missing['n_detections'] \
                or o['first_seen'] > missing['first_seen'] + 1e-3:
            continue
        d = math.dist(o['centroid'], missing['centroid'])
        if d <= radius and (best is None or d < best[0]):
            best = (d, oid)
    return None if best is None else best[1]


def lost_objects(before: Dict[int, dict], after: Dict[int, dict]) -> Tuple[List[int], List[int]]:
    """The confirmed objects of ``before`` missing from ``after`` (both id ->
    :func:`~support.world_client.summary`): (lost, fused), the IDs of those no object of
    ``after`` could have absorbed (:func:`fused_into`) and of those one could."""
    gone = sorted(i for i, o in before.items() if o['confirmed'] and i not in after)
    lost = [i for i in gone if fused_into(before[i], after) is None]
    return lost, [i for i in gone if i not in lost]


def saved_snapshot(map_dir: str) -> Dict[int, dict]:
    """id -> :func:`~support.world_client.summary` of the map saved in ``map_dir`` (what a
    restarted world node loads)."""
    from semantic_mapping.world import read_map
    return {o.id: summary(o) for o in read_map(map_dir).objects}


def consistency_problems(client: WorldClient, n_probes: int = 20, seed: int = 0) -> List[str]:
    """Cross-checks of one settled map: IDs unique and ordered, confirmed_only a subset, every
    object found by a query at its centroid, and queries at random places returning exactly the
    objects whose centroids lie within the radius (the KD-tree agrees with the object list)."""
    problems = []
    objs = client.get_all()
    ids = [o.id for o in objs]
    if ids != sorted(set(ids)):
        problems.append('get_all IDs not unique and ordered: %s' % ids)
    confirmed = {o.id for o in client.get_all(confirmed_only=True)}
    if not confirmed <= set(ids) or confirmed != {o.id for o in objs if o.confirmed}:
        problems.append('confirmed_only %s does not match the confirmed flags' % sorted(confirmed))
    cents = {o.id: (o.centroid.x, o.centroid.y, o.centroid.z) for o in objs}
    for o in objs:
        ans = client.query(cents[o.id], 0.05)
        if not ans.success or o.id not in [f.id for f in ans.objects]:
            problems.append('query at the centroid of #%d did not return it: %s'
                            % (o.id, [f.id for f in ans.objects]))
    rng = random.Random(seed)
    for _ in range(n_probes):
        if not cents:
            break
        base = cents[rng.choice(ids)]
        c = tuple(v + rng.uniform(-1.0, 1.0) for v in base)
        r = rng.uniform(0.3, 3.0)
        ans = client.query(c, r)
        expect = {i for i, p in cents.items() if math.dist(p, c) <= r}
        got = [f.id for f in ans.objects]
        margin = {i for i, p in cents.items() if abs(math.dist(p, c) - r) < 1e-6}
        if (set(got) ^ expect) - margin:
            problems.append('query(%s, %.2f) returned %s, the centroids say %s'
                            % (tuple(round(v, 2) for v in c), r, sorted(got), sorted(expect)))
        dists = [math.dist(cents[i], c) for i in got if i in cents]
        if dists != sorted(dists):
            problems.append('query(%s, %.2f) not ordered nearest first' % (c, r))
    return problems


# ----------------------------------------------------------------------------------- kills

def autosave_marker(map_dir: str) -> Optional[Tuple[int, int]]:
    """(inode, mtime ns) of the saved map's index, ``objects.json``: changes with every
    completed save (a save swaps in a whole new directory); None while there is none."""
    try:
        st = os.stat(os.path.join(map_dir, 'objects.json'))
        return st.st_ino, st.st_mtime_ns
    except OSError:
        return None


def wait_for_autosave(map_dir: str, marker: Optional[Tuple[int, int]], timeout: float) -> None:
    """Wait until a save completes after the one ``marker`` (:func:`autosave_marker`) saw.

    Raises:
        TimeoutError: none within ``timeout`` seconds.
    """
    deadline = time.monotonic() + timeout
    while autosave_marker(map_dir) == marker:
        if time.monotonic() > deadline:
            raise TimeoutError('no autosave of %s within %.0f s' % (map_dir, timeout))
        time.sleep(0.02)


def kill_world_after_autosave(pipe: Pipeline, client: WorldClient, map_dir: str,
                              period: float, tries: int = 20) -> Tuple[Dict[int, dict], int]:
    """The world node's crash right after an autosave, with a snapshot that the save must hold.

    Takes :meth:`WorldClient.snapshot` right after one autosave into ``map_dir`` completed
    (answered within ``period / 2`` seconds of it, so before the next can have started; at most
    ``tries`` attempts), waits for the next autosave (whose map is later than the snapshot) and
    SIGKILLs the world node at once. ``period``: the node's ``autosave_period``, s.

    Returns:
        (the snapshot, the killed PID).

    Raises:
        TimeoutError: no autosave within ``4 period + 10`` s, or no snapshot fast enough.
    """
    timeout = 4.0 * period + 10.0
    for _ in range(tries):
        marker = autosave_marker(map_dir)
        wait_for_autosave(map_dir, marker, timeout)
        seen = time.monotonic()
        marker = autosave_marker(map_dir)
        before = client.snapshot()
        if time.monotonic() - seen < 0.5 * period:
            wait_for_autosave(map_dir, marker, timeout)
            return before, pipe.sigkill('/world')
    raise TimeoutError('get_all never answered within %.1f s of an autosave (%d tries)'
                       % (0.5 * period, tries))


# ------------------------------------------------------------------------------------ load

def _client_main(index: int, seconds: float, seed: int, out_path: str,
                 remove_every: float) -> None:
    """One load client (its own process and ROS node): random query / get_all / remove /
    clean_up calls in a tight loop for ``seconds``; every call's op, start and end
    (``time.monotonic``, comparable across processes), result IDs and error go to ``out_path``
    (JSON)."""
    import rospy
    rospy.init_node('load_client_%d' % index, anonymous=True, disable_signals=True)
    rng = random.Random(seed)
    calls: List[dict] = []
    try:
        client = WorldClient()
    except Exception as exc:  # noqa: BLE001 - reported as a failed call, not a hang
        calls.append({'op': 'connect', 't0': time.monotonic(), 't1': time.monotonic(),
                      'error': repr(exc)})
        _write_json(out_path, {'index': index, 'calls': calls})
        return
    known: List[Tuple[int, Tuple[float, float, float], str]] = []
    last_remove = time.monotonic()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        op = rng.choice(['query', 'query', 'get_all', 'get_all', 'clean_up'])
        if known and time.monotonic() - last_remove >= remove_every:
            op = 'remove'
        rec: dict = {'op': op}
        t0 = time.monotonic()
        try:
            if op == 'get_all':
                clouds = rng.random() < 0.1
                rec['clouds'] = clouds
                objs = client.get_all(confirmed_only=rng.random() < 0.3, include_clouds=clouds)
                rec['ids'] = [o.id for o in objs]
                known = [(o.id, (o.centroid.x, o.centroid.y, o.centroid.z), o.label)
                         for o in objs] or known
            elif op == 'query':
                oid, c, label = rng.choice(known) if known else (0, (0.0, 0.0, 0.0), '')
                ans = client.query(c, rng.uniform(0.2, 3.0), label if rng.random() < 0.3 else '',
                                   rng.random() < 0.5)
                rec['ids'] = [o.id for o in ans.objects]
                if not ans.success:
                    rec['error'] = 'query refused: %s' % ans.message
            elif op == 'remove':
                oid = rng.choice(known)[0]
                ans = client.remove([oid])
                rec['removed'] = list(ans.removed)
                rec['not_found'] = list(ans.not_found)
                known = [k for k in known if k[0] != oid]
                last_remove = time.monotonic()
            else:
                rec['removed'] = client.clean_up()
        except Exception as exc:  # noqa: BLE001 - every failure is counted
            rec['error'] = repr(exc)
        rec['t0'], rec['t1'] = t0, time.monotonic()
        calls.append(rec)
    _write_json(out_path, {'index': index, 'calls': calls})
    rospy.signal_shutdown('load client done')


def _write_json(path: str, data) -> None:
    with open(path + '.part', 'w') as f:
        json.dump(data, f)
    os.replace(path + '.part', path)


def run_clients(ros: RosSession, n_clients: int, seconds: float, out_dir: str, seed: int = 0,
                remove_every: float = 1.0) -> List[dict]:
    """``n_clients`` load clients in parallel, each its own process and ROS node
    (``python -m support.reliability client`` in ``test/``); returns their call lists. A client
    that does not finish is reported as one failed call."""
    os.makedirs(out_dir, exist_ok=True)
    procs = []
    for i in range(n_clients):
        path = os.path.join(out_dir, 'client_%d.json' % i)
        if os.path.exists(path):
            os.remove(path)
        cmd = [sys.executable, '-m', 'support.reliability', 'client', '--index',
               str(i), '--seconds', str(seconds), '--seed', str(seed * 1000 + i), '--out', path,
               '--remove-every', str(remove_every)]
        procs.append((ros.popen(cmd, log_name='load_client_%d' % i, cwd=TEST_DIR), path))
    results = []
    for i, (p, path) in enumerate(procs):
        try:
            p.wait(seconds + 90.0)
        except subprocess.TimeoutExpired:
            pass
        ros.stop(p)
        if os.path.exists(path):
            with open(path) as f:
                results.append(json.load(f))
        else:
            results.append({'index': i, 'calls': [{'op': 'client', 't0': 0.0, 't1': 0.0,
                                                    'error': 'client %d exited with %s and wrote '
                                                             'nothing; see %s' % (
                                                                 i, p.returncode,
                                                                 ros.log_path('load_client_%d'
                                                                              % i))}]})
    return results


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0-100, nearest rank on the sorted values); NaN when empty."""
    if not values:
        return float('nan')
    v = sorted(values)
    k = min(len(v) - 1, max(0, int(math.ceil(q / 100.0 * len(v))) - 1))
    return float(v[k])


def latency_table(results: Sequence[dict]) -> Dict[str, dict]:
    """Per operation (and 'all'): number of calls, failures, p50 / p99 / max latency in ms."""
    per: Dict[str, List[float]] = {}
    fails: Dict[str, int] = {}
    for r in results:
        for c in r['calls']:
            for key in (c['op'], 'all'):
                per.setdefault(key, []).append((c['t1'] - c['t0']) * 1e3)
                fails[key] = fails.get(key, 0) + (1 if 'error' in c else 0)
    return {op: {'calls': len(v), 'failed': fails[op], 'p50_ms': percentile(v, 50),
                 'p99_ms': percentile(v, 99), 'max_ms': max(v)} for op, v in per.items()}


def load_problems(results: Sequence[dict]) -> List[str]:
    """Failed calls, and removed objects that came back: an ID that a remove or clean-up
    removed must not appear in any answer to a call that started after that removal returned
    (a re-observed object is a new object with a new ID), and no two removals remove the same
    ID."""
    problems = []
    removals: Dict[int, Tuple[float, int]] = {}
    for r in results:
        for c in r['calls']:
            if 'error' in c:
                problems.append('client %d: %s failed: %s' % (r['index'], c['op'], c['error']))
            for oid in c.get('removed', []):
                if oid in removals:
                    problems.append('object %d removed twice (clients %d and %d)'
                                    % (oid, removals[oid][1], r['index']))
                removals[oid] = (min(c['t1'], removals.get(oid, (c['t1'],))[0]), r['index'])
    for r in results:
        for c in r['calls']:
            back = [oid for oid in c.get('ids', []) if oid in removals
                    and c['t0'] > removals[oid][0]]
            if back:
                problems.append('client %d: %s %.3f s after their removal returned objects %s'
                                % (r['index'], c['op'], c['t0'] - removals[back[0]][0], back))
    return problems


def removed_ids(results: Sequence[dict]) -> List[int]:
    """Every object ID that a remove or clean-up call of ``results`` removed, sorted."""
    return sorted({oid for r in results for c in r['calls'] for oid in c.get('removed', [])})


# ---------------------------------------------------------------------------------- memory

class RssSampler(threading.Thread):
    """Samples a process's resident set size (psutil) every ``period`` seconds:
    ``samples`` is a list of (seconds since ``t0`` (``time.monotonic``), RSS MiB)."""

    def __init__(self, pid: int, period: float = 1.0):
        super().__init__(name='rss_sampler', daemon=True)
        import psutil
        self.proc = psutil.Process(pid)
        self.period = period
        self.samples: List[Tuple[float, float]] = []
        self._stop_event = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        """The sampling loop (the thread's body), until :meth:`stop` or the process ends."""
        while not self._stop_event.is_set():
            try:
                rss = self.proc.memory_info().rss / 2.0 ** 20
            except Exception:  # noqa: BLE001 - the process ended
                break
            self.samples.append((time.monotonic() - self.t0, rss))
            self._stop_event.wait(self.period)

    def stop(self) -> None:
        """End the sampling and wait for the thread (at most 5 s)."""
        self._stop_event.set()
        self.join(5.0)


# ------------------------------------------------------------------------------------ logs

_BAD_LOG = re.compile(r'Traceback \(most recent call last\)|\bException\b|\bError processing '
                      r'request\b|Segmentation fault|core dumped')


def log_problems(log_dir: str, ignore: Sequence[str] = ()) -> List[str]:
    """Lines that show an exception (a traceback, 'Exception', a failed service handler, a
    crash) in the node logs under ``log_dir`` (the nodes' rospy logs and roslaunch output; not
    the load clients' own nor the master's: rosmaster logs a traceback when it notifies a
    client that has exited); ``ignore``: regular expressions of lines that are expected."""
    found = []
    skip = [re.compile(p) for p in ignore]
    for base, _, files in os.walk(log_dir):
        for name in sorted(files):
            if not (name.endswith('.log') or name.endswith('.out')) \
                    or name.startswith(('load_client', 'master', 'rosmaster')):
                continue
            path = os.path.join(base, name)
            try:
                with open(path, encoding='utf-8', errors='replace') as f:
                    lines = f.read().splitlines()
            except OSError:
                continue
            n = 0
            while n < len(lines):
                line = lines[n]
                n += 1
                if not _BAD_LOG.search(line) or any(s.search(line) for s in skip):
                    continue
                text = [line.strip()[:300]]
                if 'Traceback' in line or 'Exception in thread' in line:
                    while n < len(lines) and len(text) < 40:   # frames + the exception line
                        nxt = lines[n]
                        text.append(nxt.rstrip()[:300])
                        n += 1
                        if not nxt.startswith((' ', '\t')) and not nxt.startswith('Traceback'):
                            break
                found.append('%s:%d: %s' % (os.path.relpath(path, log_dir), n,
                                            '\n'.join(text)))
    return found


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m support.reliability client ...``: one load client (:func:`run_clients`)."""
    import argparse
    ap = argparse.ArgumentParser(description='one load client of the world node (see run_clients)')
    ap.add_argument('role', choices=['client'])
    ap.add_argument('--index', type=int, default=0)
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', required=True, help='JSON file of the calls')
    ap.add_argument('--remove-every', type=float, default=1.0,
                    help='seconds between two removals of this client')
    args = ap.parse_args(argv)
    _client_main(args.index, args.seconds, args.seed, args.out, args.remove_every)
    return 0


if __name__ == '__main__':
    sys.exit(main())
