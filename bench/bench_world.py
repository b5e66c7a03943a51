"""World model benchmark (issues 9 and 15): update time per object and per frame with 100, 1000
and 10 000 objects stored; frame cost vs objects per frame (1, 2, 5, 10); Query and GetAll
latency with and without clouds, in the core and through the service's message path; memory
per object; and how each cost grows from 1000 to 10 000 stored (``world growth ...`` records:
the ratio of the CPU-time medians, 10 = linear in the number stored; GetAll also with the two
sizes taking turns, so both find cold CPU caches, and with the garbage collector's time).

Objects are synthetic, seeded: boxes of COCO-like furniture sizes whose visible faces are
sampled at the default voxel size (0.03 m) with 4 mm noise, on a grid 1.5 m apart. A frame
re-observes stored objects (the merge path: KD-tree, Dice, cleaning, box) from the side first
seen (``same side``: the steady state of a stream, every frame re-observes what is in view) or
from another side (``new side``: exploration, a whole new face is merged in; each object of the
map is shown its new side once), or shows new objects (``insert``; removed again untimed, so the
map keeps its size). Every record has its wall time and, as ``... (CPU time)``, the process CPU
time, which on a shared machine shows the cost without the waiting for other processes.

Run: ``scripts/rosenv.sh .venv/bin/python bench/bench_world.py`` (``OMP_NUM_THREADS=1`` as the
node's launch file sets); about 2-4 minutes on a 2-core VM (building the 10 000-object map and
its first GetAll, which computes every reported cloud, take most of it). Records go to
``bench/out/bench_world.json`` (``bench.common``).
"""

from __future__ import annotations

import gc
import io
import os
import sys
import time
import tracemalloc

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, 'test')]      # bench, and the tests' support package
from bench.common import measure, record, write_results  # noqa: E402
from semantic_mapping.types import ObjectRecord, OrientedBox  # noqa: E402
from semantic_mapping.world import WorldConfig, WorldModel  # noqa: E402
from support import testing  # noqa: E402

SIZES = {'chair': (0.5, 0.5, 0.9), 'dining table': (1.2, 0.8, 0.75), 'tv': (1.0, 0.1, 0.6),
         'potted plant': (0.4, 0.4, 0.6), 'couch': (1.8, 0.9, 0.8)}
LABELS = sorted(SIZES)
STEP = 0.03
SPACING = 1.5
COLUMNS = 40            # objects per grid row
FRAME = 5               # objects per frame where not varied
STORED = (100, 1000, 10000)
GROWTH = (1000, 10000)  # the stored counts the growth records compare
PER_FRAME = (1, 2, 5, 10)
FRAMES = 20             # timed frames per measurement


def face_points(center, size, sides, rng):
    """(N, 3) float32 points, metres, on the faces of the box whose outward normal is in
    ``sides`` (e.g. [(0, +1), (2, +1)]: +x and +z), ``STEP`` apart with 4 mm noise; the points
    where faces meet are kept twice, as a scan sees them."""
    return testing.box_surface(center, size, STEP, sides=sides, noise=0.004, rng=rng,
                               unique=False)


def observation(i, rng, sides):
    """An observation of grid object ``i`` showing its faces ``sides``."""
    label = LABELS[i % len(LABELS)]
    size = SIZES[label]
    gx, gy = i % COLUMNS, i // COLUMNS
    center = np.array([gx * SPACING, gy * SPACING, size[2] / 2])
    pts = face_points(center, size, sides, rng)
    # the box the mapping node would send (used on insert; merges recompute it): the synthetic
    # box itself, so building 5000 objects does not spend minutes on minimal boxes
    return ObjectRecord(label=label, class_id=LABELS.index(label), score=float(rng.uniform(0.5, 1)),
                        points=pts, centroid=pts.mean(axis=0).astype(np.float64),
                        box=OrientedBox(center, np.eye(3), np.asarray(size, np.float64)),
                        stamp=0.0)


FRONT = [(0, -1), (2, 1), (1, -1)]      # a view from -x, -y, above
BACK = [(0, 1), (2, 1), (1, -1)]        # another side: shares the top and -y faces


def measure_wall_cpu(fn, repeat, warmup=0, setup=None):
    """Call ``fn`` as :func:`bench.common.measure` does (``warmup`` untimed calls first,
    ``setup`` untimed before every call); returns (wall, cpu): two (repeat,) float64 arrays of
    seconds per call, wall from ``time.perf_counter``, CPU from ``time.process_time`` (every
    thread of the process)."""
    cpu = []

    def wrapped():
        c0 = time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
    wall = measure(wrapped, repeat=repeat, warmup=warmup, setup=setup)
    return wall, np.asarray(cpu[warmup:])


class CollectorTime:
    """While active (``with``), the process CPU seconds the garbage collector spends
    (``gc.callbacks``): ``seconds`` in all, ``full`` the number of full (generation 2)
    collections."""

    def __init__(self):
        self.seconds, self.full, self._t0 = 0.0, 0, 0.0

    def _callback(self, phase, info):
        if phase == 'start':
            self._t0 = time.process_time()
        else:
            self.seconds += time.process_time() - self._t0
            self.full += info['generation'] == 2

    def __enter__(self):
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc):
        gc.callbacks.remove(self._callback)


def add_time_records(records, name, wall, cpu, scale=1.0, **params):
    """Append two records to ``records``: ``name`` from the ``wall`` seconds and
    ``name + ' (CPU time)'`` from the ``cpu`` seconds, both in ms divided by ``scale`` (e.g. the
    objects per frame, for a per-object figure), with ``params``."""
    records.append(record(name, 'ms', wall * 1e3 / scale, **params))
    records.append(record(name + ' (CPU time)', 'ms', cpu * 1e3 / scale, **params))


def build_map(n, rng, merge_mode='incremental'):
    """A map of ``n`` objects, each seen once from FRONT (FRAME per frame)."""
    world = WorldModel(WorldConfig(merge_mode=merge_mode))
    for start in range(0, n, FRAME):
        world.update([observation(i, rng, FRONT) for i in range(start, min(n, start + FRAME))],
                     stamp=float(start))
    return world


class FrameReplay:
    """Feeds ``frames`` (lists of observations) to ``world.update`` one per call, in turn and
    round again, the i-th call at stamp ``stamp0 + i``; ``expect`` ('merged' or 'inserted') is
    what every observation must do (asserted). Inserted IDs are kept for
    :meth:`remove_inserted`."""

    def __init__(self, world, frames, expect, stamp0):
        self.world, self.frames, self.expect = world, frames, expect
        self.i, self.stamp0 = 0, stamp0
        self.inserted = []

    def update_next(self):
        """Update the world with the next frame (the timed call)."""
        frame = self.frames[self.i % len(self.frames)]
        r = self.world.update(frame, stamp=self.stamp0 + self.i)
        self.i += 1
        if self.expect == 'merged':
            assert len(r.merged) == len(frame), r
        else:
            assert len(r.inserted) == len(frame), r
            self.inserted.extend(r.inserted)

    def remove_inserted(self):
        """Remove the objects inserted so far, so that the map keeps its size (untimed)."""
        self.world.remove(self.inserted)
        self.inserted.clear()


def merge_frames(n, k, rng, sides, count):
    """``count`` frames of ``k`` distinct stored objects of a map of ``n``; with BACK, the
    objects of all frames together are distinct where the map is large enough (each shows its
    new side once)."""
    if sides is BACK and n >= k * count:
        ids = rng.choice(n, k * count, replace=False).reshape(count, k)
    else:
        ids = np.stack([rng.choice(n, k, replace=False) for _ in range(count)])
    return [[observation(int(i), rng, sides) for i in row] for row in ids]


def insert_frames(n, k, rng, count):
    """Frames of ``k`` new objects beyond the map's grid rows."""
    start = (n // COLUMNS + 2) * COLUMNS
    return [[observation(start + k * j + m, rng, FRONT) for m in range(k)] for j in range(count)]


def bench_updates(records, rng):
    """Update cost per frame (FRAME objects) and per object vs stored objects."""
    worlds = {}
    for n in STORED:
        t0 = time.perf_counter()
        world = build_map(n, rng)
        print('built %d objects in %.1f s' % (n, time.perf_counter() - t0), flush=True)
        for kind, sides in (('same side', FRONT), ('new side', BACK)):
            f = FrameReplay(world, merge_frames(n, FRAME, rng, sides, FRAMES), 'merged', 1e4)
            wall, cpu = measure_wall_cpu(f.update_next, repeat=FRAMES)
            add_time_records(records, 'update per frame, merge %s, %d stored' % (kind, n),
                             wall, cpu, stored=n, frame_objects=FRAME, path='merge ' + kind)
            add_time_records(records, 'update per object, merge %s, %d stored' % (kind, n),
                             wall, cpu, scale=FRAME, stored=n, frame_objects=FRAME,
                             path='merge ' + kind)
        f = FrameReplay(world, insert_frames(n, FRAME, rng, FRAMES), 'inserted', 2e4)
        wall, cpu = measure_wall_cpu(f.update_next, repeat=FRAMES, warmup=2,
                                     setup=f.remove_inserted)
        f.remove_inserted()
        add_time_records(records, 'update per object, insert, %d stored' % n, wall, cpu,
                         scale=FRAME, stored=n, frame_objects=FRAME, path='insert')
        records.append(record('world arrays per object, %d stored' % n, 'kB',
                              [world.memory_bytes() / max(len(world), 1) / 1024], stored=n))
        worlds[n] = world
    return worlds


def bench_per_frame(records, world, rng):
    """Frame cost vs objects per frame at 1000 stored (steady state and inserts), and the
    ratio frame(k) / (k x frame(1)): below 1 = sub-linear. The frame sizes take turns (one
    frame of each per round), so they share the machine's load, and every object is a chair
    (with mixed sizes the median of 1-object frames is that of a small object, while a
    10-object frame sums big and small ones: linear work would look super-linear).
    (Parameter ``stored_objects``, not ``stored``, so bench/report.py's plot vs stored takes
    only :func:`bench_updates`.)"""
    n = len(world)
    for kind, path in (('merge same side', 'merged'), ('insert', 'inserted')):
        runs = {}
        chairs = np.arange(0, n, len(LABELS))           # one label: objects of one size, so a
        start = (n // COLUMNS + 2) * COLUMNS             # frame's cost is k x one object's
        for k in PER_FRAME:
            if path == 'merged':
                frames = [[observation(int(i), rng, FRONT) for i in rng.choice(chairs, k, False)]
                          for _ in range(FRAMES)]
            else:
                frames = [[observation(start + len(LABELS) * (k * j + m), rng, FRONT)
                           for m in range(k)] for j in range(FRAMES + 2)]
            runs[k] = FrameReplay(world, frames, path, 3e4 if path == 'merged' else 4e4)
        wall = {k: [] for k in PER_FRAME}
        cpu = {k: [] for k in PER_FRAME}
        for rnd in range(FRAMES + (2 if path == 'inserted' else 0)):
            for k in PER_FRAME:
                f = runs[k]
                t0, c0 = time.perf_counter(), time.process_time()
                f.update_next()
                c1, t1 = time.process_time(), time.perf_counter()
                if path == 'inserted':
                    f.remove_inserted()
                    if rnd < 2:
                        continue          # warm-up rounds
                wall[k].append(t1 - t0)
                cpu[k].append(c1 - c0)
        base = (np.median(wall[1]), np.median(cpu[1]))
        for k in PER_FRAME:
            add_time_records(records, 'update per frame, %s, %d objects per frame, %d stored'
                             % (kind, k, n), np.asarray(wall[k]), np.asarray(cpu[k]),
                             stored_objects=n, objects_per_frame=k, path=kind)
            if k > 1:
                records.append(record(
                    'world frame cost ratio, %s, %d vs 1 objects per frame (< 1 = sub-linear)'
                    % (kind, k), 'ratio', [np.median(cpu[k]) / (k * base[1])],
                    stored_objects=n, objects_per_frame=k, path=kind, clock='cpu',
                    wall_ratio=float(np.median(wall[k]) / (k * base[0]))))


def bench_full_merge(records, rng):
    """The thesis' merge (re-clean the whole concatenated cloud) for comparison."""
    world = build_map(1000, rng, merge_mode='full')
    for kind, sides in (('same side', FRONT), ('new side', BACK)):
        f = FrameReplay(world, merge_frames(1000, FRAME, rng, sides, 10), 'merged', 3e4)
        wall, cpu = measure_wall_cpu(f.update_next, repeat=10)
        add_time_records(records, 'update per object, merge %s, 1000 stored, merge_mode full'
                         % kind, wall, cpu, scale=FRAME, stored_objects=1000,
                         frame_objects=FRAME, path='merge ' + kind, merge_mode='full')


def bench_reads(records, worlds, rng):
    """Query (radius 2 m) and GetAll, core and with the response messages built and
    serialized as the service does, with and without clouds."""
    try:
        from semantic_mapping.ros.conversions import object_to_msg
        from semantic_mapping.srv import GetAllObjectsResponse, QueryObjectsResponse
    except ImportError:
        object_to_msg = None
        print('(ROS messages not importable: run through scripts/rosenv.sh for the message '
              'path timings)')

    def serialized_size(resp):
        """Size in bytes of ``resp`` serialized (the payload the service sends)."""
        buf = io.BytesIO()
        resp.serialize(buf)
        return buf.tell()

    for n in STORED:
        world = worlds[n]
        # the first read computes every object's reported cloud (cached until it changes)
        wall, cpu = measure_wall_cpu(world.get_all, repeat=1)
        add_time_records(records, 'get_all, core, first read, %d stored' % n, wall, cpu,
                         stored=n)
        rows = (n + COLUMNS - 1) // COLUMNS
        centers = np.column_stack([rng.uniform(0, COLUMNS * SPACING, 200),
                                   rng.uniform(0, rows * SPACING, 200), np.zeros(200)])
        calls = iter(range(10 ** 9))     # each call queries the next centre, round the 200
        found = [len(world.query(c, 2.0)) for c in centers[:20]]
        wall, cpu = measure_wall_cpu(lambda: world.query(centers[next(calls) % 200], 2.0),
                                     repeat=200, warmup=10)
        add_time_records(records, 'query radius 2 m, core, %d stored' % n, wall, cpu, stored=n,
                         mean_found=float(np.mean(found)))
        repeat = 10 if n <= 1000 else 5
        with CollectorTime() as collector:
            wall, cpu = measure_wall_cpu(world.get_all, repeat=repeat, warmup=1)
        add_time_records(records, 'get_all, core, %d stored' % n, wall, cpu, stored=n)
        # the garbage collector's share: its collections are triggered by the snapshots made
        # and cost in proportion to every tracked object of the process (all maps built)
        records.append(record('get_all, core, %d stored: garbage collector per call' % n, 'ms',
                              [collector.seconds / (repeat + 1) * 1e3], stored=n,
                              full_collections=collector.full, calls=repeat + 1,
                              clock='cpu'))
        add_time_records(records, 'get_all per object, core, %d stored' % n, wall, cpu,
                         scale=n, stored=n)
        if object_to_msg is None:
            continue
        for clouds in (False, True):
            tag = 'with clouds' if clouds else 'no clouds'

            def query_srv():
                objs = world.query(centers[next(calls) % 200], 2.0)
                return serialized_size(QueryObjectsResponse(
                    objects=[object_to_msg(o, clouds) for o in objs], success=True, message=''))
            wall, cpu = measure_wall_cpu(query_srv, repeat=100, warmup=5)
            add_time_records(records, 'query radius 2 m + response message, %s, %d stored'
                             % (tag, n), wall, cpu, stored=n, include_clouds=clouds)
            if clouds and n > 1000:
                continue          # 120 MB and more per response; the 1000-object figure scales

            def get_all_srv():
                return serialized_size(GetAllObjectsResponse(
                    objects=[object_to_msg(o, clouds) for o in world.get_all()]))
            size = get_all_srv()
            wall, cpu = measure_wall_cpu(get_all_srv, repeat=3 if clouds else 5, warmup=1)
            add_time_records(records, 'get_all + response message, %s, %d stored' % (tag, n),
                             wall, cpu, stored=n, include_clouds=clouds, response_MB=size / 1e6)


def bench_get_all_interleaved(records, worlds):
    """GetAll per object at the :data:`GROWTH` sizes with the sizes taking turns (one call of
    each per round): each call then finds the caches as the other size left them, as a
    service call does between frames. Back to back (:func:`bench_reads`), the smaller map's
    objects stay in the CPU caches from one call to the next and the larger one's do not, so
    that comparison also measures the cache."""
    wall = {n: [] for n in GROWTH}
    cpu = {n: [] for n in GROWTH}
    for rnd in range(6):
        for n in GROWTH:
            t0, c0 = time.perf_counter(), time.process_time()
            worlds[n].get_all()
            c1, t1 = time.process_time(), time.perf_counter()
            if rnd:                          # the first round warms up
                wall[n].append(t1 - t0)
                cpu[n].append(c1 - c0)
    for n in GROWTH:
        add_time_records(records, 'get_all per object, core, %d stored, sizes interleaved' % n,
                         np.asarray(wall[n]), np.asarray(cpu[n]), scale=n, stored=n)


#: the costs compared by :func:`growth_records`: (what, the record name with %d for the count)
GROWTH_COSTS = (
    ('update per object, insert', 'update per object, insert, %d stored (CPU time)', 'operation'),
    ('update per object, merge same side',
     'update per object, merge same side, %d stored (CPU time)', 'operation'),
    ('update per object, merge new side',
     'update per object, merge new side, %d stored (CPU time)', 'operation'),
    ('query radius 2 m, core', 'query radius 2 m, core, %d stored (CPU time)', 'operation'),
    ('get_all per object, core', 'get_all per object, core, %d stored (CPU time)', 'per object'),
    ('get_all per object, core, sizes interleaved',
     'get_all per object, core, %d stored, sizes interleaved (CPU time)', 'per object'),
    ('get_all, core (the whole map)', 'get_all, core, %d stored (CPU time)', 'whole map'),
    ('world arrays per object', 'world arrays per object, %d stored', 'per object'),
)


def growth_records(records):
    """For each cost of :data:`GROWTH_COSTS`: its median at ``GROWTH[1]`` stored over its median
    at ``GROWTH[0]`` (CPU time where timed), as ``world growth A -> B stored: ...`` with the
    param ``linear``: the ratio a cost linear in the number stored would show. One operation
    (an update, a query) is linear at B / A, so sub-linear is well under it; a per-object share
    of a whole-map operation (GetAll per object, arrays per object) is linear at 1 (the whole
    grows as the map), so more than 1 is super-linear; the whole-map GetAll returns every
    object, grows linearly by definition and has no ``linear`` (None)."""
    by_name = {r['name']: r for r in records}
    lo, hi = GROWTH
    for what, name, kind in GROWTH_COSTS:
        a, b = by_name.get(name % lo), by_name.get(name % hi)
        if a is None or b is None or a['median'] <= 0:
            continue
        linear = {'operation': hi / lo, 'per object': 1.0, 'whole map': None}[kind]
        records.append(record('world growth %d -> %d stored: %s' % (lo, hi, what), 'x',
                              [b['median'] / a['median']], linear=linear, kind=kind,
                              clock='cpu' if 'CPU' in name else 'size',
                              **{'median_%d' % lo: a['median'], 'median_%d' % hi: b['median']}))


def bench_memory(records, rng):
    """Everything a stored object holds (Python objects included), traced while building."""
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    world = build_map(1000, np.random.default_rng(1))
    for k in range(20):   # and merged views, so some clouds are full objects
        world.update([observation(int(i), rng, BACK) for i in range(5 * k, 5 * k + 5)],
                     stamp=1e4 + k)
    used = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    n_points = sum(len(o.points) for o in world.get_all())
    records.append(record('world memory per object, 1000 stored', 'kB', [used / 1000 / 1024],
                          stored=1000, mean_points=n_points / 1000.0,
                          array_kB=world.memory_bytes() / 1000 / 1024))


def main():
    rng = np.random.default_rng(0)
    records = []
    t0 = time.perf_counter()
    worlds = bench_updates(records, rng)
    bench_per_frame(records, worlds[1000], rng)
    bench_full_merge(records, rng)
    bench_reads(records, worlds, rng)
    bench_get_all_interleaved(records, worlds)
    worlds.clear()
    bench_memory(records, rng)
    growth_records(records)
    records.append(record('load average during the world benchmark', '1-min',
                          [os.getloadavg()[0]], seconds=time.perf_counter() - t0))
    write_results('bench_world', records)


if __name__ == '__main__':
    main()
