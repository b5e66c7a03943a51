"""World model benchmark: update time per object and per frame (5 objects per frame) with 10,
100 and 1000 objects stored, Query and GetAll latency at 1000 objects, memory per object.

Objects are synthetic, seeded: boxes of COCO-like furniture sizes whose visible faces are
sampled at the default voxel size (0.03 m) with 4 mm noise, on a grid 1.5 m apart. A frame
re-observes five stored objects (the merge path: KD-tree, Dice, cleaning, box) from the side
first seen (steady state) or from another side (a new face), or shows five new objects (the
insert path). Run: ``scripts/rosenv.sh .venv/bin/python
bench/bench_world.py`` (``OMP_NUM_THREADS=1`` as the node's launch file sets).
"""

from __future__ import annotations

import os
import sys
import time
import tracemalloc

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench.common import measure, record, write_results  # noqa: E402
from semantic_mapping import testing  # noqa: E402
from semantic_mapping.cloud import oriented_box  # noqa: E402
from semantic_mapping.types import ObjectRecord  # noqa: E402
from semantic_mapping.world import WorldConfig, WorldModel  # noqa: E402

SIZES = {'chair': (0.5, 0.5, 0.9), 'dining table': (1.2, 0.8, 0.75), 'tv': (1.0, 0.1, 0.6),
         'potted plant': (0.4, 0.4, 0.6), 'couch': (1.8, 0.9, 0.8)}
LABELS = sorted(SIZES)
STEP = 0.03
SPACING = 1.5
FRAME = 5


def view(center, size, sides, rng):
    """Points on the box faces whose outward normal is in ``sides`` (e.g. [(0, +1), (2, +1)])."""
    return testing.box_surface(center, size, STEP, sides=sides, noise=0.004, rng=rng,
                               unique=False)


def observation(i, rng, sides):
    label = LABELS[i % len(LABELS)]
    size = SIZES[label]
    gx, gy = i % 40, i // 40
    center = np.array([gx * SPACING, gy * SPACING, size[2] / 2])
    pts = view(center, size, sides, rng)
    return ObjectRecord(label=label, class_id=LABELS.index(label), score=float(rng.uniform(0.5, 1)),
                        points=pts, centroid=pts.mean(axis=0).astype(np.float64),
                        box=oriented_box(pts), stamp=0.0)


FRONT = [(0, -1), (2, 1), (1, -1)]      # a view from -x, -y, above
BACK = [(0, 1), (2, 1), (1, -1)]        # another side: shares the top and -y faces


def measure2(fn, repeat, warmup=0, setup=None):
    """Like bench.common.measure, but returns (wall, cpu) seconds per call: on a shared machine
    the process CPU time shows the cost without the waiting for other processes."""
    cpu = []

    def wrapped():
        c0 = time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
    wall = measure(wrapped, repeat=repeat, warmup=warmup, setup=setup)
    return wall, np.asarray(cpu[warmup:])


def add(records, name, wall, cpu, scale=1.0, **params):
    records.append(record(name, 'ms', wall * 1e3 / scale, **params))
    records.append(record(name + ' (CPU time)', 'ms', cpu * 1e3 / scale, **params))


def build(n, rng, merge_mode='incremental'):
    world = WorldModel(WorldConfig(merge_mode=merge_mode))
    for start in range(0, n, FRAME):
        world.update([observation(i, rng, FRONT) for i in range(start, min(n, start + FRAME))],
                     stamp=float(start))
    return world


def main():
    rng = np.random.default_rng(0)
    records = []
    pool = {}
    for n in (10, 100, 1000):
        world = build(n, rng)
        # re-observations of 5 stored objects per frame: from the side they were first seen
        # from (the steady state of a stream: every frame re-observes what is in view), and
        # from another side (exploration: a whole new face is merged in)
        for kind, sides in (('same side', FRONT), ('new side', BACK)):
            frames = [[observation(int(i), rng, sides) for i in rng.choice(n, FRAME,
                                                                            replace=False)]
                      for _ in range(30)]
            it = iter(range(10 ** 9))

            def merge_frame():
                k = next(it)
                r = world.update(frames[k % len(frames)], stamp=1e4 + k)
                assert len(r.merged) == FRAME, r
            wall, cpu = measure2(merge_frame, repeat=30)
            add(records, 'update per frame, merge %s (5 objects), %d stored' % (kind, n), wall,
                cpu, stored=n)
            add(records, 'update per object, merge %s, %d stored' % (kind, n), wall, cpu,
                scale=FRAME, stored=n)

        # new objects far from the map (insert path); removed again so the size stays n
        new = [[observation(10 ** 4 + 5 * k + j, rng, FRONT) for j in range(FRAME)]
               for k in range(30)]
        it2 = iter(range(10 ** 9))
        inserted = []

        def insert_frame():
            r = world.update(new[next(it2) % len(new)], stamp=2e4)
            inserted.extend(r.inserted)

        def undo():
            world.remove(inserted)
            inserted.clear()
        wall, cpu = measure2(insert_frame, repeat=30, warmup=3, setup=undo)
        add(records, 'update per object, insert, %d stored' % n, wall, cpu, scale=FRAME,
            stored=n)
        pool[n] = world

    # the thesis' merge (re-clean the whole concatenated cloud) for comparison
    world = build(1000, rng, merge_mode='full')
    for kind, sides in (('same side', FRONT), ('new side', BACK)):
        frames = [[observation(int(i), rng, sides) for i in rng.choice(1000, FRAME, replace=False)]
                  for _ in range(15)]
        it3 = iter(range(10 ** 9))
        wall, cpu = measure2(lambda: world.update(frames[next(it3) % len(frames)], stamp=3e4),
                             repeat=15)
        add(records, 'update per object, merge %s, 1000 stored, merge_mode full' % kind, wall,
            cpu, scale=FRAME, stored=1000)

    world = pool[1000]
    extent = 40 * SPACING
    centers = rng.uniform(0, extent, (200, 3)) * [1, 1 / 1.6, 0]
    ci = iter(range(10 ** 9))
    wall, cpu = measure2(lambda: world.query(centers[next(ci) % 200], 2.0), repeat=200, warmup=10)
    add(records, 'query radius 2 m, 1000 stored', wall, cpu, stored=1000)
    wall, cpu = measure2(lambda: world.get_all(), repeat=30, warmup=3)
    add(records, 'get_all, 1000 stored', wall, cpu, stored=1000)
    try:  # what the service adds: the messages (no clouds / with clouds)
        from semantic_mapping.ros.conversions import object_to_msg
        t = measure(lambda: [object_to_msg(o, False) for o in world.get_all()], repeat=10,
                    warmup=2)
        records.append(record('get_all + messages, no clouds, 1000 stored', 'ms', t * 1e3, stored=1000))
        res = world.query(centers[0], 2.0)
        t = measure(lambda: [object_to_msg(o, False) for o in world.query(centers[0], 2.0)],
                    repeat=100, warmup=5)
        records.append(record('query + messages, no clouds, 1000 stored', 'ms', t * 1e3, stored=1000,
                              found=len(res)))
    except ImportError:
        print('(ROS messages not importable: run through scripts/rosenv.sh for the message '
              'timings)')

    # memory: everything a stored object holds, measured with tracemalloc while building
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    world = build(1000, np.random.default_rng(1))
    for k in range(20):   # and merged views, so the clouds are full objects
        world.update([observation(int(i), rng, BACK) for i in range(5 * k, 5 * k + 5)],
                     stamp=1e4 + k)
    used = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    n_points = sum(len(o.points) for o in world.get_all())
    records.append(record('memory per object, 1000 stored', 'kB', [used / 1000 / 1024], stored=1000,
                          mean_points=n_points / 1000.0,
                          array_kB=world.memory_bytes() / 1000 / 1024))
    records.append(record('load average during the run', '1-min', [os.getloadavg()[0]]))
    write_results('bench_world', records)


if __name__ == '__main__':
    main()
