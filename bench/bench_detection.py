"""Detection benchmark: the bare ``session.run`` vs the node's whole per-frame work.

Input: the real TUM RGB-D frame (640x480, ../shared/data/tum_frame) with ``max_detections``
10, so every frame carries exactly 10 detections; the shared YOLOv8n-seg int8 model on CPU.
"Whole callback" is :meth:`FrameProcessor.process` on real ``sensor_msgs/Image`` messages
(rgb8 colour, 16UC1 depth, camera_info): conversion, letterbox, ``session.run``, decode, NMS,
masks, ByteTrack and building the DetectionArray (publishing excluded). The difference of the
medians is what the node adds around the network (goal: <= 8 ms). Per-stage medians come from
the node's own StageStats. "outside session.run" is measured per call (the call's time minus
its own ``session.run``), so it does not depend on how noisy the network's time is. Run: ``scripts/rosenv.sh .venv/bin/python bench/bench_detection.py``.
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')  # as launch/detection.launch sets it

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench.common import measure, record, write_results  # noqa: E402
from semantic_mapping.detection.backend import make_backend  # noqa: E402
from semantic_mapping.detection.config import DetectionConfig  # noqa: E402
from semantic_mapping.geometry import CameraIntrinsics  # noqa: E402
from semantic_mapping.ros.conversions import (camera_info_from_intrinsics, make_header,  # noqa: E402
                                              numpy_to_image)
from semantic_mapping.ros.detection_node import FrameProcessor  # noqa: E402
from semantic_mapping.timing import StageStats  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.environ.get('SEMANTIC_MAPPING_SHARED',
                        os.path.normpath(os.path.join(HERE, '..', '..', 'shared')))
REPEAT = int(os.environ.get('BENCH_REPEAT', '60'))


def main() -> None:
    model = os.path.join(SHARED, 'models', 'yolov8n-seg-coco-int8.onnx')
    bgr = cv2.imread(os.path.join(SHARED, 'data', 'tum_frame', 'TUM_color.png'), cv2.IMREAD_COLOR)
    depth = cv2.imread(os.path.join(SHARED, 'data', 'tum_frame', 'TUM_depth.png'),
                       cv2.IMREAD_UNCHANGED)
    if bgr is None or depth is None:
        sys.exit('shared data not found under %s (set SEMANTIC_MAPPING_SHARED)' % SHARED)
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    cfg = DetectionConfig(model_path=model, max_detections=10)
    stats = StageStats(window=10 * REPEAT)
    backend = make_backend(cfg)
    proc = FrameProcessor(backend, cfg, stats)
    header = make_header(1.0, 'camera_color_optical_frame')
    color_msg = numpy_to_image(rgb, 'rgb8', header)
    depth_msg = numpy_to_image(depth.astype(np.uint16), '16UC1', header)
    info_msg = camera_info_from_intrinsics(
        CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480), header)

    seg = backend.model
    blob, _ = seg.preprocess(rgb)
    n_det = len(proc.process(color_msg, depth_msg, info_msg)[2]) or len(backend.infer(rgb, None))
    run = measure(lambda: seg.run(blob), repeat=REPEAT, warmup=5) * 1e3
    stats = StageStats(window=10 * REPEAT)  # only the timed calls below
    proc.stats = stats
    proc.pipeline.stats = stats
    backend.stats = stats
    run_times = []
    real_run = seg.run

    def timed_run(b):
        t0 = time.perf_counter()
        out = real_run(b)
        run_times.append(time.perf_counter() - t0)
        return out

    seg.run = timed_run  # the real session.run, timed inside the callback
    whole = measure(lambda: proc.process(color_msg, depth_msg, info_msg), repeat=REPEAT,
                    warmup=5) * 1e3
    seg.run = real_run
    outside = whole - np.asarray(run_times[-REPEAT:]) * 1e3
    dets = backend.infer(rgb, None)
    params = {'image': '640x480 tum_frame', 'detections': len(dets), 'model': os.path.basename(model),
              'providers': seg.providers, 'threads': cfg.intra_op_threads or 'default'}
    records = [record('session.run', 'ms', run, **params),
               record('whole callback', 'ms', whole, **params),
               record('callback outside session.run (per call)', 'ms', outside, **params)]
    for stage, s in stats.summary().items():
        records.append({'name': 'stage %s' % stage, 'unit': 'ms', 'median': s['median_ms'],
                        'p90': s['p90_ms'], 'n': s['n'], 'params': params})
    print('detections per frame: %d (tracked outputs on the first frame: %d)' % (len(dets), n_det))
    write_results('bench_detection', records)


if __name__ == '__main__':
    main()
