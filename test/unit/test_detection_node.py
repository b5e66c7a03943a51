"""The detection node's per-frame work (FrameProcessor) on real messages, without a master:
encodings, checks on bad input, pass-through of header/depth/camera_info, tracking across
frames, and the instance-mask path of a backend that needs it."""

import cv2
import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.detection.backend import make_backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.draw import annotate
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.ros.conversions import (ConversionError, camera_info_from_intrinsics,
                                              make_header, msg_to_frame, numpy_to_image)
from semantic_mapping.ros.detection_node import FrameProcessor
from semantic_mapping.timing import StageStats

INTR = CameraIntrinsics(fx=585.0, fy=585.0, cx=320.0, cy=240.0, width=640, height=480)


@pytest.fixture(scope='module')
def backend():
    return make_backend(DetectionConfig(
        model_path=require_shared('models', 'yolov8n-seg-coco-int8.onnx')))


@pytest.fixture(scope='module')
def frame():
    base = require_shared('data', 'redkitchen', 'frame-000252.color.jpg')[:-len('.color.jpg')]
    bgr = cv2.imread(base + '.color.jpg', cv2.IMREAD_COLOR)
    depth = cv2.imread(base + '.depth.png', cv2.IMREAD_UNCHANGED).astype(np.uint16)
    return np.ascontiguousarray(bgr[:, :, ::-1]), depth


def msgs(rgb, depth, encoding='rgb8', stamp=5.0):
    header = make_header(stamp, 'camera_color_optical_frame')
    if encoding == 'rgb8':
        color = numpy_to_image(rgb, 'rgb8', header)
    elif encoding == 'bgr8':
        color = numpy_to_image(rgb[:, :, ::-1], 'bgr8', header)
    elif encoding == 'bgra8':
        color = numpy_to_image(np.dstack([rgb[:, :, ::-1], np.full(rgb.shape[:2], 255, np.uint8)]),
                               'bgra8', header)
    else:
        color = numpy_to_image(rgb[:, :, 0], encoding, header)
    d = numpy_to_image(depth, '16UC1' if depth.dtype == np.uint16 else '32FC1', header)
    return color, d, camera_info_from_intrinsics(INTR, header)


def test_encodings_give_the_same_detections_and_pass_through(backend, frame):
    rgb, depth = frame
    results = {}
    for enc in ('rgb8', 'bgr8', 'bgra8'):
        proc = FrameProcessor(backend, DetectionConfig(), StageStats())
        color, d, info = msgs(rgb, depth, enc)
        proc.process(color, d, info)
        msg, out_rgb, tracked = proc.process(color, d, info)  # 2nd frame: tracks confirmed
        assert np.array_equal(out_rgb, rgb)
        assert msg.header is color.header and msg.depth is d and msg.camera_info is info
        results[enc] = sorted((x.label, x.box) for x in tracked)
        back = msg_to_frame(msg)  # what the mapping node reads
        assert len(back.instances) == len(tracked) and back.depth.shape == (480, 640)
    assert results['rgb8'] == results['bgr8'] == results['bgra8']
    assert {'chair', 'dining table'} <= {label for label, _ in results['rgb8']}


def test_mono8_and_float_depth_are_accepted(backend, frame):
    rgb, depth = frame
    proc = FrameProcessor(backend, DetectionConfig(), StageStats())
    color, d, info = msgs(rgb, depth.astype(np.float32) / 1000.0, 'mono8')
    msg, out_rgb, _ = proc.process(color, d, info)
    assert out_rgb.shape == (480, 640, 3) and msg.depth.encoding == '32FC1'


@pytest.mark.parametrize('what', ['encoding', 'depth_size', 'info_size'])
def test_bad_input_raises_a_clear_conversion_error(backend, frame, what):
    rgb, depth = frame
    proc = FrameProcessor(backend, DetectionConfig(), StageStats())
    if what == 'encoding':
        color, d, info = msgs(rgb, depth, '16UC1')
        match = 'not a colour image'
    elif what == 'depth_size':
        color, d, info = msgs(rgb, depth[:240])
        match = 'registered to colour'
    else:
        color, d, info = msgs(rgb, depth)
        info.width = 320
        match = 'camera_info is for 320x480'
    with pytest.raises(ConversionError, match=match):
        proc.process(color, d, info)


def test_track_ids_stable_over_consecutive_frames(backend):
    proc = FrameProcessor(backend, DetectionConfig(), StageStats())
    ids = []
    for k in range(252, 262):
        base = require_shared('data', 'redkitchen', 'frame-%06d.color.jpg' % k)[:-10]
        bgr = cv2.imread(base + '.color.jpg', cv2.IMREAD_COLOR)
        depth = cv2.imread(base + '.depth.png', cv2.IMREAD_UNCHANGED).astype(np.uint16)
        _, _, tracked = proc.process(*msgs(np.ascontiguousarray(bgr[:, :, ::-1]), depth,
                                           stamp=10 + k / 30.0))
        ids.append({(t.track_id, t.label) for t in tracked})
    common = set.intersection(*ids[1:])
    assert {label for _, label in common} >= {'chair', 'dining table'}, ids


def test_instance_mask_backend_goes_through_the_same_tracker():
    gt = GroundTruthBackend()
    assert gt.needs_instance_mask
    proc = FrameProcessor(gt, DetectionConfig(backend='ground_truth'), StageStats())
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.full((480, 640), 1500, np.uint16)
    inst = np.zeros((480, 640), np.int32)
    inst[100:200, 50:150] = (56 + 1) * 1000 + 1   # a chair
    inst[300:400, 300:500] = (60 + 1) * 1000 + 2  # a dining table
    color, d, info = msgs(rgb, depth)
    with pytest.raises(ConversionError, match='instance_mask'):
        proc.process(color, d, info, None)
    mask_msg = numpy_to_image(inst, '32SC1', color.header)
    out = [proc.process(color, d, info, mask_msg)[2] for _ in range(3)]
    last = {t.label: t for t in out[-1]}
    assert set(last) == {'chair', 'dining table'}
    assert last['chair'].box == (50, 100, 100, 100) and last['chair'].mask.all()
    assert {t.track_id for t in out[0]} == {t.track_id for t in out[-1]}
    assert annotate(rgb, out[-1]).shape == (480, 640, 3)
