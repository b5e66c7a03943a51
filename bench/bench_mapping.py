"""Mapping benchmark: time from a received DetectionArray to the serialized ObjectArray, tf2
lookup included, for a 640x480 frame with 5 detections of realistic size; points per object
after each stage.

The frame is the real redkitchen frame 0 (Kinect depth, 16UC1 mm) from the shared data, with
ten hand-drawn instance masks: the dining table, the mug on it, a magazine, the chair behind
and the chair in front (from ~2 k to ~38 k mask pixels each; the five the configuration
variants use), then a third chair, three books and a keyboard. The objects-per-frame series
(issue 9: 1, 2, 5, 10) maps the first n of them, the variants run interleaved round by round
so that other load on the machine hits them alike. Without the shared data a
synthetic frame with the same masks on planes at 1.5-2.5 m is used. ``T_world_camera`` comes
from a real tf2 buffer holding the frame's pose as a dynamic transform at 30 Hz around the
image stamp (so the lookup interpolates). Timed: ``MappingProcessor.process`` (decode the
message, tf2 lookup, erode, project, voxel, SOR, ROR, box, ObjectArray) plus serializing the
ObjectArray, which ``rospy.Publisher.publish`` does in the worker thread. The default
configuration includes the frame's depth view for change detection (``view_cell`` 8: the
ObjectArray's ``view``); ``view_off`` is the same without it, and ``frame_view`` times the view
alone (summary, message, serialization) with its size in bytes. Wall time and process
CPU time are both recorded (the machine's 1-minute load average too): on a shared machine the
wall time includes waiting for a core.

Run: ``scripts/rosenv.sh .venv/bin/python bench/bench_mapping.py`` (``OMP_NUM_THREADS=1`` as
the node's launch file sets).
"""

from __future__ import annotations

import dataclasses
import io
import os
import sys
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import rospy  # noqa: E402
import tf2_ros  # noqa: E402
from geometry_msgs.msg import TransformStamped  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from bench.common import record, write_results  # noqa: E402
from semantic_mapping.geometry import CameraIntrinsics  # noqa: E402
from semantic_mapping.mapping import MappingConfig  # noqa: E402
from semantic_mapping.paths import shared_dir  # noqa: E402
from semantic_mapping.ros.conversions import (frame_to_msg, matrix_to_transform,  # noqa: E402
                                              msg_to_frame_skipping)
from semantic_mapping.ros.mapping_node import MappingProcessor, frame_view  # noqa: E402
from semantic_mapping.types import DetectionFrame, Instance  # noqa: E402

SHARED = shared_dir()
INTR = CameraIntrinsics(fx=585.0, fy=585.0, cx=320.0, cy=240.0, width=640, height=480)
CAMERA = 'camera_color_optical_frame'
STAMP = 1000.0
# (label, class id, polygon in pixels) on redkitchen frame 0
OBJECTS = [
    ('dining table', 60, [(300, 200), (520, 215), (610, 300), (450, 355), (250, 275)]),
    ('cup', 41, [(362, 165), (398, 165), (400, 196), (364, 198)]),
    ('book', 73, [(497, 255), (565, 268), (600, 340), (520, 338)]),
    ('chair', 56, [(178, 130), (298, 128), (296, 300), (182, 330)]),
    ('chair', 56, [(330, 378), (545, 400), (540, 479), (350, 479)]),
    # five more for the objects-per-frame series: the chair behind the table, the two books
    # and the keyboard on the counter, the papers on the table
    ('chair', 56, [(425, 148), (545, 160), (548, 215), (425, 200)]),
    ('book', 73, [(432, 28), (478, 30), (478, 85), (432, 82)]),
    ('book', 73, [(490, 25), (580, 35), (575, 85), (488, 75)]),
    ('keyboard', 66, [(485, 82), (585, 92), (583, 108), (485, 98)]),
    ('book', 73, [(375, 205), (405, 193), (492, 222), (455, 260), (380, 250)]),
]
#: objects per frame for the scaling series (issue 9): the first n of OBJECTS
SERIES = (1, 2, 5, 10)
BASE_OBJECTS = 5  # the variants compare configurations on the first five
STAGES = ('mask', 'eroded', 'projected', 'voxel', 'sor', 'ror')


def scene():
    """(depth uint16 mm, T_world_camera, instances, source name)."""
    base = os.path.join(SHARED, 'data', 'redkitchen')
    path = os.path.join(base, 'frame-000000.depth.png')
    if os.path.exists(path):
        depth = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        T = np.loadtxt(os.path.join(base, 'frame-000000.pose.txt'))
        source = 'redkitchen frame 0'
    else:
        rng = np.random.default_rng(0)
        v = np.arange(480, dtype=np.float64)[:, None]
        depth = np.broadcast_to(1500 + 2.0 * v, (480, 640)) + rng.normal(0, 5, (480, 640))
        depth = depth.astype(np.uint16)
        T = np.eye(4)
        source = 'synthetic planes'
    instances = []
    for i, (label, cls, poly) in enumerate(OBJECTS):
        full = np.zeros((480, 640), np.uint8)
        cv2.fillPoly(full, [np.array(poly, np.int32)], 1)
        ys, xs = np.nonzero(full)
        x, y = int(xs.min()), int(ys.min())
        w, h = int(xs.max()) - x + 1, int(ys.max()) - y + 1
        instances.append(Instance(class_id=cls, label=label, score=0.8, box=(x, y, w, h),
                                  mask=full[y:y + h, x:x + w].astype(bool), track_id=i + 1))
    return depth, T, instances, source


def tf_buffer(T):
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    for k in range(-30, 31):  # 30 Hz for +-1 s around the image stamp
        t = TransformStamped()
        t.header.frame_id = 'map'
        t.header.stamp = rospy.Time.from_sec(STAMP + k / 30.0 + 0.004)
        t.child_frame_id = CAMERA
        t.transform = matrix_to_transform(T)
        buf.set_transform(t, 'bench')
    return buf


class Case:
    """One timed configuration: a message, a MappingProcessor, wall and CPU samples."""

    def __init__(self, name, cfg, msg, buf, n_objects):
        self.name, self.cfg, self.msg, self.n_objects = name, cfg, msg, n_objects
        self.proc = MappingProcessor(cfg, buf)
        self.wall, self.cpu = [], []
        self.out = self.result = None

    def run(self, keep: bool) -> None:
        """process + serialize, as the node's worker thread does (publish serializes)."""
        c0, t0 = time.process_time(), time.perf_counter()
        out, result = self.proc.process(self.msg)
        out.serialize(io.BytesIO())
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if keep:
            self.wall.append(wall)
            self.cpu.append(cpu)
        self.out, self.result = out, result

    def params(self, source):
        wall = np.asarray(self.wall)
        return {'config': self.name, 'source': source, 'detections': self.n_objects,
                'objects_out': len(self.out.objects),
                'omp_threads': os.environ.get('OMP_NUM_THREADS'),
                'pixel_stride': self.cfg.pixel_stride, 'voxel_samples': self.cfg.voxel_samples,
                'box': self.cfg.box,
                'voxel_size': self.cfg.cloud.voxel_size,
                'sor_nb_neighbors': self.cfg.cloud.sor_nb_neighbors,
                'mask_pixels': int(sum(r.counts.get('mask', 0) for r in self.result.instances)),
                'min_ms': float(wall.min() * 1e3), 'p10_ms': float(np.percentile(wall, 10) * 1e3)}


def main(repeat: int = 60, warmup: int = 5) -> None:
    depth, T, instances, source = scene()
    buf = tf_buffer(T)
    base = MappingConfig(tf_timeout=0.0)

    def message(n):
        return frame_to_msg(DetectionFrame(STAMP, CAMERA, instances[:n], depth, INTR))

    five = message(BASE_OBJECTS)
    sor20 = dataclasses.replace(base.cloud, sor_nb_neighbors=20)
    cases = [  # config/mapping.yaml: pixel_stride 2, voxel_samples 3, box none, 10 SOR neighbours
        Case('default', base, five, buf, BASE_OBJECTS),
        Case('box_minimal', dataclasses.replace(base, box='minimal'), five, buf, BASE_OBJECTS),
        Case('box_pca', dataclasses.replace(base, box='pca'), five, buf, BASE_OBJECTS),
        Case('sor_nb_neighbors_20', dataclasses.replace(base, cloud=sor20), five, buf,
             BASE_OBJECTS),
        # a fixed stride of 2 for every object, near or far
        Case('voxel_samples_0', dataclasses.replace(base, voxel_samples=0), five, buf,
             BASE_OBJECTS),
        # every pixel (the thesis)
        Case('pixel_stride_1', dataclasses.replace(base, pixel_stride=1, voxel_samples=0), five,
             buf, BASE_OBJECTS),
        # the defaults before issue 15's mapping rules: fixed stride 2, minimal box, 20 SOR
        # neighbours
        Case('before_issue15_rules', dataclasses.replace(
            base, voxel_samples=0, box='minimal', cloud=sor20), five, buf, BASE_OBJECTS),
        # change detection's depth view (ObjectArray.view) left out
        Case('view_off', dataclasses.replace(base, view_cell=0), five, buf, BASE_OBJECTS),
    ]
    series = {n: (cases[0] if n == BASE_OBJECTS else Case('default', base, message(n), buf, n))
              for n in SERIES}
    timed = cases + [c for n, c in series.items() if n != BASE_OBJECTS]
    for i in range(warmup + repeat):  # round robin: load changes hit every case alike
        for case in timed:
            case.run(keep=i >= warmup)
    records = []
    for case in cases:
        name, params = case.name, case.params(source)
        records.append(record('frame_callback_%s' % name, 'ms', np.asarray(case.wall) * 1e3,
                              **params))
        records.append(record('frame_callback_cpu_%s' % name, 'ms', np.asarray(case.cpu) * 1e3,
                              note='process CPU time: less sensitive to other load', **params))
        for stage, st in case.proc.stats.summary().items():
            records.append(record('stage_%s_%s' % (stage, name), 'ms', [st['median_ms']],
                                  note='median of the stage over the run (per object for '
                                  'project, filter and box)', config=name))
        if name in ('default', 'pixel_stride_1', 'before_issue15_rules'):
            for i, r in enumerate(case.result.instances):
                label = '%d_%s' % (i, instances[i].label.replace(' ', '_'))
                for stage in STAGES:
                    records.append(record('points_%s_%s_%s' % (name, label, stage), 'points',
                                          [r.counts.get(stage, 0)], config=name))
    for n, case in series.items():  # issue 9: callback time vs objects per frame
        params = case.params(source)
        params['objects_per_frame'] = n
        # names as bench/report.py's "mapping vs objects per frame" plot reads them
        records.append(record('frame_callback_default, %d detections' % n, 'ms',
                              np.asarray(case.wall) * 1e3, **params))
        records.append(record('frame_callback_cpu_default, %d detections' % n, 'ms',
                              np.asarray(case.cpu) * 1e3, note='process CPU time', **params))
        records.append(record('per object, %d detections' % n, 'ms',
                              np.asarray(case.wall) * 1e3 / n, **params))
    records += view_records(five, T, base, repeat, warmup)
    records.append(record('load_average_1min', 'load', [os.getloadavg()[0]],
                          note='other processes on the machine while measuring'))
    write_results('bench_mapping', records)


def view_records(msg, T, cfg: MappingConfig, repeat: int, warmup: int):
    """The depth view of one frame alone (change detection): summary of the 640x480 16UC1
    depth, FrameView message and its serialization; wall and CPU ms, bytes on the wire."""
    frame, _ = msg_to_frame_skipping(msg, cfg.undistort)
    wall, cpu, size = [], [], 0
    for i in range(warmup + repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        buff = io.BytesIO()
        frame_view(frame, msg.header, T, cfg).serialize(buff)
        if i >= warmup:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        size = len(buff.getvalue())
    params = {'view_cell': cfg.view_cell, 'depth': '%dx%d %s' % (
        frame.depth.shape[1], frame.depth.shape[0], frame.depth.dtype), 'bytes': size}
    return [record('frame_view', 'ms', np.asarray(wall) * 1e3,
                   note='depth summary + FrameView message + serialization', **params),
            record('frame_view_cpu', 'ms', np.asarray(cpu) * 1e3, note='process CPU time',
                   **params),
            record('frame_view_bytes', 'bytes', [size], note='FrameView on the wire', **params)]


if __name__ == '__main__':
    main()
