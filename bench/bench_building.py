"""A building-sized map: the simulator's :func:`~semantic_mapping.sim.scene.build_building`
(36 seeded ``lab`` rooms on a grid, 1077 objects) mapped room after room, then read, saved and
loaded. ``python -m bench bench_building``.

Each room is driven once around its camera path (1 m/s, frames at 2 Hz, ``realsense`` depth
noise, 640x480); each frame's exact instances (the ground-truth masks, every object in view,
track ID = the object: an ideal tracker) go through the mapping pipeline
(:func:`semantic_mapping.mapping.map_frame`, ``config/mapping.yaml``'s defaults) and one
:meth:`WorldModel.update` (``config/world.yaml``'s defaults; clean-up every second of data, as
the world node), with the room's pose in the building. No ROS, no bag: the frames are rendered
in the process. Measured: the map's size against the ground truth (objects, confirmed, the
objects seen in enough frames to be confirmed, how many of those the map holds, same-label
duplicates), the stored arrays' bytes and the process's resident memory, the world update per
frame and per object while the map grows, the periodic clean-up (which also fuses same-label
duplicates, ``fuse_duplicates``), Query (2 m radius) and GetAll in the core and with
the service's response message, and saving and loading the map (``save_map`` / ``load_map`` +
``WorldModel.load``). About 3 minutes on the 2-core dev machine.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

# Open3D's multi-threaded outlier removal is not deterministic; one thread, as offline_mapper
os.environ.setdefault('OMP_NUM_THREADS', '1')
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from bench.common import record, write_results  # noqa: E402
from semantic_mapping.detection.ground_truth import instances_with_values  # noqa: E402
from semantic_mapping.mapping import MappingConfig, map_frame  # noqa: E402
from semantic_mapping.sim.coco import decode_instance  # noqa: E402
from semantic_mapping.sim.scene import build_building  # noqa: E402
from semantic_mapping.sim.simulator import SimConfig, Simulator  # noqa: E402
from semantic_mapping.types import DetectionFrame  # noqa: E402
from semantic_mapping.world import WorldConfig, WorldModel, load_map, save_map  # noqa: E402

#: frame rate (Hz) and base speed (m/s) of each room's drive around its path
RATE, SPEED = 2.0, 1.0
#: seconds of data between two rooms (the clean-up's clock runs on)
ROOM_GAP = 20.0
#: the ground-truth object of a track ID: room * KEY + instance index
KEY = 1000


def rss_mib() -> float:
    """The process's resident memory, MiB (Linux ``/proc/self/statm``)."""
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 2.0 ** 20


def confirmable(stamps, n: int, window: float) -> bool:
    """True when ``n`` of the sorted ``stamps`` (s) lie within ``window`` seconds."""
    s = np.asarray(sorted(stamps))
    return s.size >= n and bool((s[n - 1:] - s[:s.size - n + 1] <= window).any())


def inside(points: np.ndarray, box, margin: float = 0.03) -> np.ndarray:
    """(N,) bool: the points (N, 3) inside the oriented ``box`` grown by ``margin`` m."""
    local = (points - box.center) @ np.asarray(box.R)
    return np.all(np.abs(local) <= 0.5 * np.asarray(box.extent) + margin, axis=1)


def attribute(obj, building) -> int:
    """The ground-truth key (room * KEY + index) of the same-label object holding most of a map
    object's points, -1 when none holds any."""
    best, best_n = -1, 0
    pts = np.asarray(obj.points, dtype=np.float64)
    for k, room in enumerate(building.rooms):
        local = pts - building.offsets[k]
        hx, hy = room.half_size
        c = local.mean(axis=0)
        if abs(c[0]) > hx + 0.5 or abs(c[1]) > hy + 0.5:
            continue
        for o in room.objects:
            if o.label != obj.label:
                continue
            n = int(np.count_nonzero(inside(local, o.box)))
            if n > best_n:
                best, best_n = k * KEY + o.index, n
    return best


def drive(building, world, mcfg, cleanups=None):
    """Map every room; returns (per ground-truth key, the stamps of its accepted observations;
    per frame, (stored before, objects, world update wall s)). ``cleanups``, a list, gets the
    wall seconds of each periodic clean-up."""
    accepted = {}
    per_frame = []
    cleanups = [] if cleanups is None else cleanups
    t0 = 0.0
    next_cleanup = None
    for k, room in enumerate(building.rooms):
        sim = Simulator(SimConfig(scene='lab', seed=room.seed, rate=RATE, speed=SPEED), scene=room)
        T_room = building.T_world_room(k)
        n = sim.n_frames(sim.trajectory.loop_seconds)
        for i in range(n):
            f = sim.frame(i)
            stamp = t0 + i / RATE
            insts, keys = [], []
            for value, inst in instances_with_values(f.instance):
                inst.track_id = k * KEY + int(decode_instance(value)[1])
                insts.append(inst)
                keys.append(inst.track_id)
            frame = DetectionFrame(stamp=stamp, frame_id='camera', instances=insts,
                                   depth=f.depth, intrinsics=sim.intrinsics)
            res = map_frame(frame, T_room @ f.T_map_camera, mcfg)
            obs = [r.obj for r in res.instances if r.obj is not None]
            okeys = [key for key, r in zip(keys, res.instances) if r.obj is not None]
            stored = len(world)
            w0 = time.perf_counter()
            up = world.update(obs, stamp)
            dt = time.perf_counter() - w0
            per_frame.append((stored, len(obs), dt))
            for key, oid in zip(okeys, up.assigned):
                if oid is not None:
                    accepted.setdefault(key, []).append(stamp)
            if next_cleanup is None or stamp >= next_cleanup:
                c0 = time.perf_counter()
                world.clean_up()
                cleanups.append(time.perf_counter() - c0)
                next_cleanup = stamp + world.cfg.cleanup_period
        t0 += n / RATE + ROOM_GAP
        print('room %d/%d: %d frames, %d objects in the map' % (k + 1, len(building.rooms), n,
                                                               len(world)), flush=True)
    world.clean_up(t0)
    return accepted, per_frame


def map_figures(building, world, accepted, records):
    """How the map compares with the ground truth."""
    cfg = world.cfg
    seen = {key for key, st in accepted.items()
            if confirmable(st, cfg.confirm_detections, cfg.confirm_window)}
    owner = {}
    confirmed = [o for o in world.objects() if o.confirmed]
    for o in confirmed:
        owner.setdefault(attribute(o, building), []).append(o.id)
    held = sum(1 for key in seen if key in owner)
    dups = sum(len(ids) - 1 for key, ids in owner.items() if key >= 0 and len(ids) > 1)
    p = dict(rooms=len(building.rooms), gt_objects=building.n_objects)
    records += [record('building: ground-truth objects', 'objects', [building.n_objects], **p),
                record('building: objects seen in enough frames to be confirmed', 'objects',
                       [len(seen)], rule='%d accepted observations within %g s'
                       % (cfg.confirm_detections, cfg.confirm_window), **p),
                record('building: map objects', 'objects', [len(world)], **p),
                record('building: confirmed map objects', 'objects', [len(confirmed)], **p),
                record('building: seen objects the map holds (confirmed)', '%',
                       [100.0 * held / max(len(seen), 1)], held=held, seen=len(seen), **p),
                record('building: same-label duplicates (confirmed)', 'objects', [dups], **p),
                record('building: confirmed objects of no ground-truth object', 'objects',
                       [len(owner.get(-1, []))], **p)]


def growth_records(per_frame, records):
    """World update per frame and per object, by how many objects were stored."""
    a = np.array(per_frame, dtype=np.float64)
    for lo, hi in ((0, 250), (250, 500), (500, 750), (750, 10 ** 9)):
        sel = (a[:, 0] >= lo) & (a[:, 0] < hi) & (a[:, 1] > 0)
        if not sel.any():
            continue
        tag = '%d+ stored' % lo if hi > 10 ** 8 else '%d-%d stored' % (lo, hi)
        records.append(record('building: world update per frame, %s' % tag, 'ms',
                              1e3 * a[sel, 2], objects_per_frame=float(a[sel, 1].mean())))
        records.append(record('building: world update per object, %s' % tag, 'ms',
                              1e3 * a[sel, 2] / a[sel, 1]))


def timed(fn, repeat):
    """(wall seconds per call, the last result) of ``repeat`` calls."""
    out, res = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        res = fn()
        out.append(time.perf_counter() - t)
    return np.asarray(out), res


def read_records(building, world, records):
    """Query (2 m) and GetAll, core and with the response messages; save and load."""
    n = len(world)
    rng = np.random.default_rng(0)
    lo, hi = building.offsets.min(axis=0), building.offsets.max(axis=0)
    centres = rng.uniform(lo - (4.5, 3.5, 0.0), hi + (4.5, 3.5, 0.0), (200, 3))
    centres[:, 2] = 0.5
    it = iter(np.tile(centres, (4, 1)))
    world.get_all()        # the reported clouds are cached after the first read
    wall, found = timed(lambda: world.query(next(it), 2.0), 200)
    records.append(record('building: query 2 m, core', 'ms', 1e3 * wall, stored=n))
    wall, objs = timed(world.get_all, 5)
    records.append(record('building: get_all, core', 'ms', 1e3 * wall, stored=n))
    try:
        from io import BytesIO
        from semantic_mapping.ros.conversions import object_to_msg
        from semantic_mapping.srv import GetAllObjectsResponse, QueryObjectsResponse
    except ImportError as exc:          # no ROS messages built: the core figures only
        print('no service messages (%s): core figures only' % exc)
    else:
        def size(resp):
            buf = BytesIO()
            resp.serialize(buf)
            return buf.tell()

        def query_srv():
            got = world.query(next(it), 2.0)
            return size(QueryObjectsResponse(objects=[object_to_msg(o, False) for o in got],
                                             success=True, message=''))
        wall, _ = timed(query_srv, 200)
        records.append(record('building: query 2 m + response message', 'ms', 1e3 * wall,
                              stored=n))
        for clouds in (False, True):
            def get_all_srv():
                return size(GetAllObjectsResponse(
                    objects=[object_to_msg(o, clouds) for o in world.get_all()]))
            wall, nbytes = timed(get_all_srv, 3)
            records.append(record('building: get_all + response message, %s clouds'
                                  % ('with' if clouds else 'without'), 'ms', 1e3 * wall,
                                  stored=n, bytes=int(nbytes)))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'map')
        saves = []
        for _ in range(3):
            t = time.perf_counter()
            save_map(path, world.objects(), frame_id=world.cfg.frame_id, next_id=world.next_id)
            saves.append(time.perf_counter() - t)
        disk = sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))
        records.append(record('building: save map', 's', saves, stored=n, bytes=disk))
        loads = []
        for _ in range(3):
            t = time.perf_counter()
            fresh = WorldModel(world.cfg)
            fresh.load(load_map(path))
            loads.append(time.perf_counter() - t)
        if len(fresh) != n:
            raise RuntimeError('the loaded map holds %d objects, the saved one %d'
                               % (len(fresh), n))
        records.append(record('building: load map', 's', loads, stored=n))


def main(argv=None) -> None:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rooms', type=int, nargs=2, default=(6, 6), metavar=('X', 'Y'),
                    help='rooms along x and y (a smaller building for a quick look)')
    args = ap.parse_args(argv)
    records = []
    t = time.perf_counter()
    building = build_building(tuple(args.rooms))
    records.append(record('building: build the scene', 's', [time.perf_counter() - t],
                          rooms=len(building.rooms), objects=building.n_objects))
    world = WorldModel(WorldConfig())
    rss0 = rss_mib()
    t = time.perf_counter()
    cleanups = []
    accepted, per_frame = drive(building, world, MappingConfig(), cleanups)
    records.append(record('building: map every room (render, mapping, world)', 's',
                          [time.perf_counter() - t], frames=len(per_frame)))
    records.append(record('building: clean-up (every %g s of data)' % world.cfg.cleanup_period,
                          'ms', 1e3 * np.asarray(cleanups), stored=len(world)))
    map_figures(building, world, accepted, records)
    growth_records(per_frame, records)
    records.append(record('building: stored arrays', 'MiB', [world.memory_bytes() / 2.0 ** 20],
                          stored=len(world)))
    records.append(record('building: resident memory growth while mapping', 'MiB',
                          [rss_mib() - rss0], stored=len(world)))
    read_records(building, world, records)
    write_results('bench_building', records)


if __name__ == '__main__':
    main()
