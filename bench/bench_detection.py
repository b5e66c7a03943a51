"""Detection benchmark: the bare ``session.run`` vs the node's whole per-frame work, per model,
and the ground-truth backend's cost per frame.

ONNX models, all on the real TUM RGB-D frame (640x480, ../shared/data/tum_frame), CPU:

- ``int8``: the shared YOLOv8n-seg int8 model (input 320), ``max_detections`` 10;
- ``fp32 320`` and ``fp32 640``: full-precision YOLOv8n-seg-architecture models. A real
  Ultralytics export found in ``bench/out/models/yolov8n-seg-320.onnx`` / ``-640.onnx``
  (``tools/export_model yolov8n-seg.pt --imgsz N --out ...``, in a separate venv) is used as
  is; otherwise the bench makes one from the shared int8 model with
  :func:`semantic_mapping.detection.export.dequantize_model` (float Conv on the dequantized
  int8 weights, float activations, re-targeted to 640 by regenerating the head's anchors)
  into ``bench/out/models/`` (git-ignored; never committed) and reuses it on later runs. Without
  the ``onnx`` package the fp32 models are skipped with the reason printed.

"Whole callback" is :meth:`FrameProcessor.process` on real ``sensor_msgs/Image`` messages
(rgb8 colour, 16UC1 depth, camera_info): conversion, letterbox, ``session.run``, decode, NMS,
masks, ByteTrack and building the DetectionArray (publishing excluded). ``session.run`` alone
and the whole callback are timed interleaved (one of each per iteration), so load swings on a
shared machine hit both alike; "outside session.run" is per call (the call's time minus its own
``session.run``). Per-stage medians come from the node's own StageStats.

Ground-truth backend: the simulator's ``lab`` scene at 640x480, instance images of frames along
its path, as rendered (~12 instances) and with only the 3 largest instances of each frame:
``GroundTruthBackend.infer`` alone and the whole callback (32SC1 instance image in,
DetectionArray out, ByteTrack included), wall and thread CPU time.

``BENCH_REPEAT`` (default 30) iterations per model, fewer (at least 10) when a model has used
``BENCH_BUDGET_S`` (default 30 s); about 30 s on a quiet 2-core machine, 2 minutes at load 8.
Run: ``scripts/rosenv.sh .venv/bin/python bench/bench_detection.py``.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Dict, List, Optional, Tuple

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')  # as launch/detection.launch sets it

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench.common import OUT_DIR, record, write_results  # noqa: E402
from semantic_mapping.detection.backend import make_backend  # noqa: E402
from semantic_mapping.detection.config import DetectionConfig  # noqa: E402
from semantic_mapping.detection.ground_truth import GroundTruthBackend  # noqa: E402
from semantic_mapping.geometry import CameraIntrinsics  # noqa: E402
from semantic_mapping.paths import shared_dir  # noqa: E402
from semantic_mapping.ros.conversions import (camera_info_from_intrinsics, make_header,  # noqa: E402
                                              numpy_to_image)
from semantic_mapping.ros.detection_node import FrameProcessor  # noqa: E402
from semantic_mapping.timing import StageStats  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = shared_dir()
REPEAT = int(os.environ.get('BENCH_REPEAT', '30'))
BUDGET_S = float(os.environ.get('BENCH_BUDGET_S', '30'))  # per model; at least 10 iterations
MODEL_DIR = os.path.join(OUT_DIR, 'models')
INT8 = os.path.join(SHARED, 'models', 'yolov8n-seg-coco-int8.onnx')


def fp32_model(imgsz: int) -> Tuple[Optional[str], str]:
    """(path, how it was obtained) of a float32 YOLOv8n-seg at ``imgsz``; (None, why) if none."""
    exported = os.path.join(MODEL_DIR, 'yolov8n-seg-%d.onnx' % imgsz)
    if os.path.isfile(exported):
        return exported, 'Ultralytics export'
    path = os.path.join(MODEL_DIR, 'yolov8n-seg-dequantized-%d.onnx' % imgsz)
    if os.path.isfile(path) and os.path.getmtime(path) >= os.path.getmtime(INT8):
        return path, 'dequantized int8 (cached)'
    try:
        from semantic_mapping.detection.export import ExportError, dequantize_model
        os.makedirs(MODEL_DIR, exist_ok=True)
        tmp = path + '.tmp'
        dequantize_model(INT8, tmp, imgsz)
        os.replace(tmp, path)
        return path, 'dequantized int8'
    except ImportError as exc:
        return None, ('the onnx package is missing (%s); .venv/bin/pip install onnx==1.17.0, or put '
                      'a real export at %s (tools/export_model)' % (exc, exported))
    except (ExportError, OSError, ValueError) as exc:
        return None, 'cannot make it from %s: %s' % (INT8, exc)


def tum_messages():
    bgr = cv2.imread(os.path.join(SHARED, 'data', 'tum_frame', 'TUM_color.png'), cv2.IMREAD_COLOR)
    depth = cv2.imread(os.path.join(SHARED, 'data', 'tum_frame', 'TUM_depth.png'),
                       cv2.IMREAD_UNCHANGED)
    if bgr is None or depth is None:
        sys.exit('shared data not found under %s (set SEMANTIC_MAPPING_SHARED)' % SHARED)
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    header = make_header(1.0, 'camera_color_optical_frame')
    info = camera_info_from_intrinsics(
        CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480), header)
    return rgb, (numpy_to_image(rgb, 'rgb8', header),
                 numpy_to_image(depth.astype(np.uint16), '16UC1', header), info)


def bench_model(label: str, path: str, source: str, rgb: np.ndarray, msgs) -> List[Dict]:
    """Interleaved session.run / whole-callback timing of one model."""
    cfg = DetectionConfig(model_path=path, max_detections=10)
    backend = make_backend(cfg)
    seg = backend.model
    stats = StageStats(window=10 * REPEAT)
    proc = FrameProcessor(backend, cfg, stats)
    blob, _ = seg.preprocess(rgb)
    blob = blob.copy()  # the callback refills the segmenter's buffer
    real_run = seg.run
    inner: List[float] = []

    def timed_run(b):
        t0 = time.perf_counter()
        out = real_run(b)
        inner.append(time.perf_counter() - t0)
        return out

    for _ in range(2):  # warm-up (onnxruntime's first runs, tracks confirmed)
        real_run(blob)
        proc.process(*msgs)
    stats = StageStats(window=10 * REPEAT)
    proc.stats = proc.pipeline.stats = backend.stats = stats
    seg.run = timed_run
    run_ms, whole_ms, run_cpu, whole_cpu = [], [], [], []
    n_det = 0
    start = time.perf_counter()
    for i in range(REPEAT):
        if i >= 10 and time.perf_counter() - start > BUDGET_S:
            print('%s: stopped after %d iterations (BENCH_BUDGET_S %.0f s)' % (label, i, BUDGET_S))
            break
        c0, t0 = time.process_time(), time.perf_counter()
        real_run(blob)
        run_ms.append(time.perf_counter() - t0)
        run_cpu.append(time.process_time() - c0)
        c0, t0 = time.process_time(), time.perf_counter()
        n_det = len(proc.process(*msgs)[2])
        whole_ms.append(time.perf_counter() - t0)
        whole_cpu.append(time.process_time() - c0)
    seg.run = real_run
    n_raw = len(backend.infer(rgb))
    run_ms, whole_ms = np.asarray(run_ms) * 1e3, np.asarray(whole_ms) * 1e3
    outside = whole_ms - np.asarray(inner[-len(whole_ms):]) * 1e3
    params = {'model': os.path.basename(path), 'precision': label.split()[0], 'source': source,
              'input size': '%dx%d' % (seg.input_size[1], seg.input_size[0]),
              'image': '640x480 tum_frame', 'detections': n_raw, 'tracked': n_det,
              'max_detections': cfg.max_detections, 'providers': seg.providers,
              'threads': getattr(backend, 'threads', None)}
    records = [record('%s session.run' % label, 'ms', run_ms, **params),
               record('%s whole callback' % label, 'ms', whole_ms, **params),
               record('%s callback outside session.run (per call)' % label, 'ms', outside, **params),
               record('%s session.run (process CPU)' % label, 'ms', np.asarray(run_cpu) * 1e3,
                      **params),
               record('%s whole callback (process CPU)' % label, 'ms',
                      np.asarray(whole_cpu) * 1e3, **params)]
    for stage, s in stats.summary().items():
        records.append({'name': '%s stage %s' % (label, stage), 'unit': 'ms',
                        'median': s['median_ms'], 'p90': s['p90_ms'], 'n': s['n'],
                        'params': params})
    print('%s: %s (%s), input %s, %d detections per frame (%d tracked)'
          % (label, path, source, params['input size'], n_raw, n_det))
    return records


def largest(instance: np.ndarray, k: int) -> np.ndarray:
    """The instance image with only its ``k`` largest instances (the rest background)."""
    values, counts = np.unique(instance[instance > 0], return_counts=True)
    keep = values[np.argsort(-counts, kind='stable')[:k]]
    return np.where(np.isin(instance, keep), instance, 0).astype(np.int32)


def bench_ground_truth() -> List[Dict]:
    """GroundTruthBackend.infer and the whole callback on simulator lab frames, as rendered
    (all visible instances) and with only the 3 largest instances of each frame."""
    from semantic_mapping.sim.simulator import SimConfig, Simulator
    sim = Simulator(SimConfig(scene='lab', noise='none'))
    frames = [sim.frame(i) for i in range(0, 1200, 60)]
    header = make_header(1.0, 'camera_color_optical_frame')
    info = camera_info_from_intrinsics(sim.intrinsics, header)
    depth = [numpy_to_image(f.depth, '16UC1' if f.depth.dtype == np.uint16 else '32FC1', header)
             for f in frames]
    color = [numpy_to_image(f.rgb, 'rgb8', header) for f in frames]
    records = []
    for label, images in (('', [f.instance.astype(np.int32) for f in frames]),
                          (' (3 largest objects)', [largest(f.instance, 3) for f in frames])):
        n_obj = float(np.mean([len(np.unique(m)) - 1 for m in images]))
        masks = [numpy_to_image(m, '32SC1', header) for m in images]
        backend = GroundTruthBackend()
        proc = FrameProcessor(GroundTruthBackend(), DetectionConfig(backend='ground_truth'),
                              StageStats())
        infer_ms, infer_cpu, whole_ms, whole_cpu = [], [], [], []
        for rep in range(4):
            for f, c, d, m, mm in zip(frames, color, depth, images, masks):
                c0, t0 = time.thread_time(), time.perf_counter()
                backend.infer(f.rgb, m)
                if rep:
                    infer_ms.append(time.perf_counter() - t0)
                    infer_cpu.append(time.thread_time() - c0)
                c0, t0 = time.thread_time(), time.perf_counter()
                proc.process(c, d, info, mm)
                if rep:
                    whole_ms.append(time.perf_counter() - t0)
                    whole_cpu.append(time.thread_time() - c0)
        params = {'scene': 'lab', 'image': '640x480', 'frames': len(frames),
                  'objects per frame': round(n_obj, 1)}
        print('ground truth%s: %d lab frames, %.1f objects per frame' % (label, len(frames), n_obj))
        for name, samples in (('backend infer', infer_ms), ('backend infer (thread CPU)', infer_cpu),
                              ('whole callback', whole_ms),
                              ('whole callback (thread CPU)', whole_cpu)):
            records.append(record('ground_truth %s%s' % (name, label), 'ms',
                                  np.asarray(samples) * 1e3, **params))
    return records


def main() -> None:
    if not os.path.isfile(INT8):
        sys.exit('shared model not found: %s (set SEMANTIC_MAPPING_SHARED)' % INT8)
    rgb, msgs = tum_messages()
    records = bench_model('int8', INT8, 'shared model', rgb, msgs)
    for imgsz in (320, 640):
        path, how = fp32_model(imgsz)
        if path is None:
            print('SKIPPED fp32 %d: %s' % (imgsz, how))
            continue
        records += bench_model('fp32 %d' % imgsz, path, how, rgb, msgs)
    records += bench_ground_truth()
    write_results('bench_detection', records)


if __name__ == '__main__':
    main()
