"""Detection under bad input: model files that cannot be used, execution providers that are
missing, broken image messages, image size changes, and degenerate network outputs (NaN, empty
and full-frame masks, boxes outside the image or without area, hundreds of instances).

Every case must give a clear error that says what was wrong and what to do, and the next good
frame must still be processed. Degenerate outputs come from real ONNX models built here with the
``onnx`` package: the YOLOv8-seg signature with constant outputs, run by onnxruntime through the
node's own backend and FrameProcessor.
"""

import json

import numpy as np
import pytest

from semantic_mapping.detection.backend import OnnxBackend, make_backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.decoder import Letterbox, decode, nms
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.detection.yolo import ModelError, YoloSegmenter, choose_providers
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.ros.conversions import (ConversionError, camera_info_from_intrinsics,
                                              make_header, numpy_to_image)
from semantic_mapping.ros.detection_node import FrameProcessor
from semantic_mapping.timing import StageStats

onnx = pytest.importorskip('onnx')
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

S = 64          # input size of the small models
NC, NM = 2, 32  # classes, mask coefficients
N = 1000        # anchors
NAMES = {0: 'thing', 1: 'other'}
INTR = CameraIntrinsics(fx=500.0, fy=500.0, cx=319.5, cy=239.5, width=640, height=480)


def save_model(path, outputs, meta=None, in_shape=(1, 3, S, S)):
    """An ONNX model with one float input ``images`` and constant outputs (name -> array);
    each output also depends on the input (x 0) so that nothing is folded away."""
    nodes = [helper.make_node('ReduceMean', ['images'], ['mean'], keepdims=0),
             helper.make_node('Mul', ['mean', 'zero'], ['nothing'])]
    inits = [numpy_helper.from_array(np.zeros((), np.float32), 'zero')]
    outs = []
    for name, arr in outputs.items():
        arr = np.asarray(arr, np.float32)
        inits.append(numpy_helper.from_array(arr, name + '_value'))
        nodes.append(helper.make_node('Add', [name + '_value', 'nothing'], [name]))
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    graph = helper.make_graph(nodes, 'test', [helper.make_tensor_value_info(
        'images', TensorProto.FLOAT, list(in_shape))], outs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid('', 17)])
    model.ir_version = 8
    for k, v in (meta or {}).items():
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return str(path)


def seg_outputs(anchors, protos_value=10.0):
    """output0 (1, 4 + NC + NM, N) with the given (cx, cy, w, h, class, score) anchors (model
    input pixels), zeros elsewhere (no detection); output1 (1, NM, S/4, S/4) constant."""
    out0 = np.zeros((1, 4 + NC + NM, N), np.float32)
    for k, (cx, cy, w, h, c, s) in enumerate(anchors):
        out0[0, :4, k] = (cx, cy, w, h)
        out0[0, 4 + c, k] = s
        out0[0, 4 + NC, k] = 1.0  # mask = prototype 0
    out1 = np.full((1, NM, S // 4, S // 4), protos_value, np.float32)
    return {'output0': out0, 'output1': out1}


def seg_model(tmp_path, name, anchors, protos_value=10.0):
    return save_model(tmp_path / name, seg_outputs(anchors, protos_value),
                      {'names': repr(NAMES), 'stride': '32', 'imgsz': '[%d, %d]' % (S, S)})


def messages(rgb, stamp=1.0, depth=None):
    h, w = rgb.shape[:2]
    header = make_header(stamp, 'camera_color_optical_frame')
    intr = CameraIntrinsics(fx=500.0, fy=500.0, cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, width=w,
                            height=h)
    d = depth if depth is not None else np.full((h, w), 1500, np.uint16)
    return (numpy_to_image(rgb, 'rgb8', header), numpy_to_image(d, '16UC1', header),
            camera_info_from_intrinsics(intr, header))


RGB = np.full((480, 640, 3), 90, np.uint8)


# ------------------------------------------------------------------------------------ model files

def test_missing_file_names_the_path_and_what_is_expected(tmp_path):
    with pytest.raises(ModelError, match=r'model file not found: .*nope\.onnx; expected a '
                                         r'YOLOv8-seg ONNX export.*tools/export_model'):
        make_backend(DetectionConfig(model_path=str(tmp_path / 'nope.onnx')))


def test_truncated_model_file_is_refused(tmp_path, shared_model_bytes):
    bad = tmp_path / 'truncated.onnx'
    bad.write_bytes(shared_model_bytes[:len(shared_model_bytes) // 3])
    with pytest.raises(ModelError, match='cannot load .*truncated.onnx with onnxruntime'):
        YoloSegmenter(str(bad))


def test_a_directory_is_not_a_model(tmp_path):
    with pytest.raises(ModelError, match='not found'):
        YoloSegmenter(str(tmp_path))


@pytest.fixture(scope='module')
def shared_model_bytes():
    from conftest import require_shared
    with open(require_shared('models', 'yolov8n-seg-coco-int8.onnx'), 'rb') as f:
        return f.read()


def test_classification_model_is_named_as_such(tmp_path):
    path = save_model(tmp_path / 'cls.onnx', {'output0': np.zeros((1, 1000))})
    with pytest.raises(ModelError, match=r"not a YOLOv8-seg export: found inputs \[\('images', "
                                         r"\[1, 3, 64, 64\]\)\], outputs \[\('output0', \[1, 1000\]"
                                         r"\)\]; this looks like a classification model"):
        YoloSegmenter(path)


def test_detection_model_without_mask_prototypes_is_named_as_such(tmp_path):
    path = save_model(tmp_path / 'det.onnx', {'output0': np.zeros((1, 84, 2100))})
    with pytest.raises(ModelError, match='detection model .*no mask prototypes.*-seg'):
        YoloSegmenter(path)


def test_metadata_task_is_reported(tmp_path):
    path = save_model(tmp_path / 'pose.onnx', {'output0': np.zeros((1, 56, 2100))},
                      {'task': 'pose'})
    with pytest.raises(ModelError, match="task 'pose': export a segmentation model"):
        YoloSegmenter(path)


def test_builtin_nms_export_is_named(tmp_path):
    path = save_model(tmp_path / 'e2e.onnx', {'output0': np.zeros((1, 300, 6))})
    with pytest.raises(ModelError, match='built-in NMS.*nms=False'):
        YoloSegmenter(path)


def test_prototypes_of_the_wrong_size_are_refused(tmp_path):
    out = seg_outputs([])
    out['output1'] = np.zeros((1, NM, 20, 20), np.float32)
    with pytest.raises(ModelError, match='prototypes are 20x20 for a 64x64 input'):
        YoloSegmenter(save_model(tmp_path / 'p.onnx', out))


def test_class_names_that_do_not_match_are_refused(tmp_path):
    path = seg_model(tmp_path, 'ok.onnx', [])
    with pytest.raises(ModelError, match='has 2 classes but 3 class names'):
        YoloSegmenter(path, class_names=['a', 'b', 'c'])


def test_cuda_requested_but_unavailable_falls_back_to_cpu_with_a_clear_note(tmp_path):
    import onnxruntime as ort
    if 'CUDAExecutionProvider' in ort.get_available_providers():
        pytest.skip('this onnxruntime has CUDA')
    path = seg_model(tmp_path, 'ok.onnx', [(32, 32, 10, 10, 0, 0.9)])
    seg = YoloSegmenter(path, providers=['CUDAExecutionProvider', 'CPUExecutionProvider'])
    assert seg.providers == ['CPUExecutionProvider']
    (note,) = seg.notes
    assert 'CUDAExecutionProvider was requested' in note
    assert 'RUNNING ON THE CPU INSTEAD' in note and 'onnxruntime-gpu' in note
    backend = OnnxBackend(DetectionConfig(model_path=path, providers=['CUDAExecutionProvider']))
    assert backend.notes and 'CPUExecutionProvider' in backend.describe()
    assert len(backend.infer(RGB)) == 1  # and it works


def test_choose_providers_keeps_order_and_cpu_last():
    chosen, notes = choose_providers(['TensorrtExecutionProvider', 'CUDAExecutionProvider',
                                      'CPUExecutionProvider'],
                                     ['CUDAExecutionProvider', 'CPUExecutionProvider'])
    assert chosen == ['CUDAExecutionProvider', 'CPUExecutionProvider']
    assert len(notes) == 1 and 'TensorrtExecutionProvider' in notes[0]
    assert choose_providers([], ['CPUExecutionProvider']) == (['CPUExecutionProvider'], [])


# ------------------------------------------------------------------- degenerate network outputs

def run_frames(path, frames, **cfg):
    cfg = DetectionConfig(model_path=path, **cfg)
    stats = StageStats()
    proc = FrameProcessor(make_backend(cfg), cfg, stats)
    out = []
    for i, rgb in enumerate(frames):
        msg, _, tracked = proc.process(*messages(rgb, 1.0 + i / 30.0))
        out.append((msg, tracked, list(proc.warnings)))
    return out, stats


def test_nan_and_inf_outputs_are_dropped_and_reported(tmp_path):
    out = seg_outputs([(20, 30, 10, 10, 0, 0.9), (45, 30, 10, 10, 1, 0.8)])
    out0 = out['output0']
    out0[0, 4, 100:200] = np.nan            # NaN class scores
    out0[0, 5, 200] = np.inf                # an infinite score
    out0[0, :4, 300] = np.nan               # a NaN box with a good score
    out0[0, 4, 300] = 0.95
    out0[0, 4 + NC:, 400] = np.nan          # NaN mask coefficients on a good box
    out0[0, :4, 400] = (32, 50, 8, 8)
    out0[0, 4, 400] = 0.7
    path = save_model(tmp_path / 'nan.onnx', out, {'names': repr(NAMES)})
    results, stats = run_frames(path, [RGB, RGB])
    msg, tracked, warnings = results[-1]
    assert sorted(d.label for d in msg.detections) == ['other', 'thing']
    for d in msg.detections:
        assert np.isfinite(d.score) and 0.0 <= d.score <= 1.0
    assert any('102 NaN or infinite values' in w and 're-export' in w
               for w in warnings), warnings
    assert stats.counters()['nonfinite_outputs'] == 2 * 102


def test_hundreds_of_detections_are_capped_by_max_detections(tmp_path):
    # 900 small boxes on a 30 x 30 grid inside the image content (rows 8..56 of the 64 x 64
    # letterboxed input; no two overlap), scores 0.5..0.95
    gx = (np.arange(30) + 0.5) * (S / 30.0)
    gy = 8 + (np.arange(30) + 0.5) * (48 / 30.0)
    anchors = [(x, y, 1.2, 1.2, 0, 0.5 + 0.45 * k / 900.0)
               for k, (x, y) in enumerate((x, y) for y in gy for x in gx)]
    path = seg_model(tmp_path, 'many.onnx', anchors)
    cfg = DetectionConfig(model_path=path, max_detections=50)
    backend = make_backend(cfg)
    inst = backend.infer(RGB)
    assert len(inst) == 50
    assert min(i.score for i in inst) >= 0.95 - 0.45 * 50 / 900.0 - 1e-6  # the best 50
    assert any('reached ~max_detections (50)' in w for w in backend.frame_warnings)


def test_full_frame_mask_covers_the_image_content(tmp_path):
    # a box over the whole model input: in the 640x480 image it is the whole image
    path = seg_model(tmp_path, 'full.onnx', [(S / 2, S / 2, S, S, 0, 0.9)])
    results, _ = run_frames(path, [RGB, RGB])
    (det,) = results[-1][0].detections
    assert (det.box.x_offset, det.box.y_offset, det.box.width, det.box.height) == (0, 0, 640, 480)
    assert (det.mask.width, det.mask.height) == (640, 480)
    assert min(bytearray(det.mask.data)) == 255


def test_empty_masks_zero_area_and_outside_boxes_are_dropped(tmp_path):
    anchors = [(20, 30, 10, 10, 0, 0.9),        # good
               (40, 30, 0, 0, 0, 0.9),          # zero area
               (40, 30, 10, -5, 1, 0.9),        # negative height
               (-50, -50, 10, 10, 1, 0.9),      # outside the image
               (32, 2, 60, 3, 1, 0.9),          # inside the letterbox padding only
               (1e30, 1e30, 1e30, 1e30, 1, 0.9)]  # absurd but finite
    path = seg_model(tmp_path, 'degenerate.onnx', anchors)
    cfg = DetectionConfig(model_path=path, min_mask_pixels=0)  # even when empty masks are kept
    backend = make_backend(cfg)
    inst = backend.infer(RGB)
    assert [(i.label, i.mask.all()) for i in inst] == [('thing', True)]
    assert all(i.box[2] > 0 and i.box[3] > 0 for i in inst)
    # all masks empty: nothing (Ultralytics drops empty masks too)
    path = seg_model(tmp_path, 'empty.onnx', anchors[:1], protos_value=-10.0)
    assert make_backend(DetectionConfig(model_path=path)).infer(RGB) == []


def test_decode_survives_nan_prototypes():
    lb = Letterbox.fit(480, 640, S, S)
    out = seg_outputs([(20, 30, 10, 10, 0, 0.9)])
    out['output1'][0, 0, 7] = np.nan  # one prototype row through the box
    d = decode(out['output0'], out['output1'], lb)
    assert len(d) == 1 and d.masks[0].any() and d.nonfinite == S // 4  # mask kept, NaN read as 0


def test_nms_early_stop_gives_the_same_first_boxes():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 300, (400, 2)).astype(np.float32)
    boxes = np.hstack([xy, xy + rng.uniform(5, 60, (400, 2)).astype(np.float32)])
    scores = rng.uniform(0, 1, 400).astype(np.float32)
    full = nms(boxes, scores, 0.5)
    for k in (1, 7, 50, len(full), len(full) + 10):
        np.testing.assert_array_equal(nms(boxes, scores, 0.5, max_keep=k), full[:k])


# ----------------------------------------------------------------------------- image messages

@pytest.fixture()
def gt():
    cfg = DetectionConfig(backend='ground_truth')
    return FrameProcessor(GroundTruthBackend(), cfg, StageStats()), cfg


def inst_image(h=480, w=640):
    m = np.zeros((h, w), np.int32)
    m[h // 5:h // 2, w // 10:w // 4] = (56 + 1) * 1000 + 1  # chair
    m[h // 2:h - 10, w // 2:w - 20] = (60 + 1) * 1000 + 2   # dining table
    return m


def gt_msgs(h=480, w=640, stamp=1.0):
    color, depth, info = messages(np.zeros((h, w, 3), np.uint8), stamp)
    return color, depth, info, numpy_to_image(inst_image(h, w), '32SC1', color.header)


def broken(what):
    color, depth, info, mask = gt_msgs(stamp=2.0)
    if what == 'encoding':
        color.encoding = 'yuv422'
        match = r"~color: unsupported image encoding 'yuv422'.*Publish one of these"
    elif what == 'depth_encoding':
        depth.encoding = 'rgb8'
        match = r"~depth: depth image encoding 'rgb8' is not supported; expected 16UC1"
    elif what == 'step':
        color.step = 100
        match = r'~color: image step 100 is smaller than width 640'
    elif what == 'truncated':
        color.data = color.data[:len(color.data) // 2]
        match = r'~color: image data is truncated: 460800 bytes, expected step 1920'
    elif what == 'zero_size':
        color.width = 0
        match = r'~color: image has zero size'
    elif what == 'camera_info_zeros':
        info.K = [0.0] * 9
        match = r'~camera_info: camera_info has zero or negative focal length.*calibrated'
    elif what == 'camera_info_missing_K':
        info.K = []
        match = r"~camera_info: camera_info K has 0 values.*publish the colour camera's calibrated"
    elif what == 'depth_size':
        depth = numpy_to_image(np.zeros((240, 320), np.uint16), '16UC1', color.header)
        match = r'depth image is 320x240 but the colour image is 640x480; publish depth registered'
    elif what == 'mask_size':
        mask = numpy_to_image(inst_image(240, 320), '32SC1', color.header)
        match = r'~instance_mask: instance mask is 320x240 but the colour image is 640x480; publish'
    elif what == 'mask_missing':
        mask = None
        match = r'the backend needs ~instance_mask but none arrived'
    else:
        mask = numpy_to_image(np.zeros((480, 640), np.uint16), '16UC1', color.header)
        match = r"~instance_mask: instance mask encoding is '16UC1'; expected 32SC1"
    return (color, depth, info, mask), match


@pytest.mark.parametrize('what', ['encoding', 'depth_encoding', 'step', 'truncated', 'zero_size',
                                  'camera_info_zeros', 'camera_info_missing_K', 'depth_size',
                                  'mask_size', 'mask_missing', 'mask_encoding'])
def test_bad_message_is_a_clear_error_and_the_next_frame_works(gt, what):
    proc, _ = gt
    proc.process(*gt_msgs(stamp=1.0))
    bad, match = broken(what)
    with pytest.raises(ConversionError, match=match):
        proc.process(*bad)
    msg, _, tracked = proc.process(*gt_msgs(stamp=3.0))
    assert sorted(t.label for t in tracked) == ['chair', 'dining table']
    assert msg.header.stamp.to_sec() == pytest.approx(3.0)


def test_padded_rows_are_read_correctly(gt):
    proc, _ = gt
    color, depth, info, mask = gt_msgs()
    rgb = np.zeros((480, 640, 3), np.uint8)
    padded = np.zeros((480, 640 * 3 + 64), np.uint8)
    padded[:, :640 * 3] = rgb.reshape(480, -1)
    color.step, color.data = 640 * 3 + 64, padded.tobytes()
    _, out_rgb, tracked = proc.process(color, depth, info, mask)
    assert out_rgb.shape == (480, 640, 3) and len(tracked) == 2


def test_size_change_mid_stream_restarts_tracks_with_new_ids(gt):
    proc, _ = gt
    first = [proc.process(*gt_msgs(stamp=1.0 + i / 30.0))[2] for i in range(3)]
    old_ids = {t.track_id for t in first[-1]}
    _, rgb, small = proc.process(*gt_msgs(240, 320, stamp=2.0))
    assert rgb.shape == (240, 320, 3)
    assert any('image size changed from 640x480 to 320x240; tracks restarted' in w
               for w in proc.warnings), proc.warnings
    assert small == []  # new tracks are confirmed from their second frame on
    small = proc.process(*gt_msgs(240, 320, stamp=2.1))[2]
    assert sorted(t.label for t in small) == ['chair', 'dining table']
    assert not old_ids & {t.track_id for t in small}
    assert small[0].box[0] + small[0].box[2] <= 320
    assert proc.stats.counters()['size_changes'] == 1
    proc.process(*gt_msgs(240, 320, stamp=2.2))
    assert proc.warnings == []


def test_onnx_frame_processor_size_change(tmp_path):
    path = seg_model(tmp_path, 'one.onnx', [(32, 32, 20, 20, 0, 0.9)])
    big, small = RGB, np.full((240, 320, 3), 90, np.uint8)
    results, _ = run_frames(path, [big, big, small, small, big, big])
    for (msg, tracked, _), rgb in zip(results, [big, big, small, small, big, big]):
        for d in msg.detections:
            assert d.box.x_offset + d.box.width <= rgb.shape[1]
            assert d.box.y_offset + d.box.height <= rgb.shape[0]
    assert [len(r[1]) for r in results] == [1, 1, 0, 1, 0, 1]
    ids = [r[1][0].track_id for r in results if r[1]]
    assert len(set(ids)) == 3  # one track per stretch of one size, never reused


def test_instance_mask_with_odd_values_is_read_safely():
    from semantic_mapping.detection.ground_truth import MAX_INSTANCE_VALUE, instances_from_mask
    m = np.zeros((50, 60), np.int64)
    m[5:10, 5:10] = (56 + 1) * 1000 + 3
    m[20:30, 20:25] = -7                    # negative: background
    m[40:45, 40:50] = 2 ** 40               # far beyond any class: background
    m[0, 59] = MAX_INSTANCE_VALUE + 1
    m[45:50, 0:3] = 999                     # below the first class: background
    out = instances_from_mask(m)
    assert [(i.label, i.box) for i in out] == [('chair', (5, 5, 5, 5))]
    assert out[0].mask.all()
    m16 = np.zeros((10, 10), np.uint16)
    m16[2:4, 3:6] = (56 + 1) * 1000 + 3
    assert [(i.label, i.box) for i in instances_from_mask(m16)] == [('chair', (3, 2, 3, 2))]
    assert instances_from_mask(np.zeros((0, 0), np.int32)) == []
    with pytest.raises(ValueError, match='integers'):
        instances_from_mask(np.zeros((4, 4), np.float32))


def test_instances_from_mask_matches_a_brute_force_reference():
    from semantic_mapping.detection.ground_truth import instances_from_mask
    rng = np.random.default_rng(11)
    for _ in range(20):
        m = np.zeros((40, 50), np.int32)
        for _ in range(int(rng.integers(0, 8))):
            v = int(rng.integers(1, 81)) * 1000 + int(rng.integers(1, 999))
            y, x = rng.integers(0, 40), rng.integers(0, 50)
            m[y:y + int(rng.integers(1, 15)), x:x + int(rng.integers(1, 15))] = v
        want = []
        for v in sorted(set(np.unique(m).tolist()) - {0}):
            ys, xs = np.nonzero(m == v)
            y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            want.append((v // 1000 - 1, (x0, y0, x1 - x0, y1 - y0), m[y0:y1, x0:x1] == v))
        got = instances_from_mask(m)
        assert [(i.class_id, i.box) for i in got] == [(c, b) for c, b, _ in want]
        for i, (_, _, mask) in zip(got, want):
            np.testing.assert_array_equal(i.mask, mask)


def test_metadata_names_are_never_evaluated(tmp_path):
    path = save_model(tmp_path / 'evil.onnx', seg_outputs([(32, 32, 10, 10, 0, 0.9)]),
                      {'names': "__import__('os').system('touch %s')" % (tmp_path / 'pwned'),
                       'imgsz': json.dumps([S, S])})
    seg = YoloSegmenter(path)
    assert seg.names == ['0', '1'] and not (tmp_path / 'pwned').exists()
    assert any('names' in n for n in seg.notes)


def test_every_backend_is_capped_by_max_detections():
    # 300 ground-truth instances (a 15 x 20 grid of cups), max_detections 25
    m = np.zeros((480, 640), np.int32)
    k = 0
    for r in range(15):
        for c in range(20):
            k += 1
            m[r * 32 + 2:r * 32 + 30, c * 32 + 2:c * 32 + 30] = (41 + 1) * 1000 + k
    cfg = DetectionConfig(backend='ground_truth', max_detections=25)
    stats = StageStats()
    proc = FrameProcessor(GroundTruthBackend(), cfg, stats)
    color, depth, info = messages(np.zeros((480, 640, 3), np.uint8))
    mask = numpy_to_image(m, '32SC1', color.header)
    msg, _, tracked = proc.process(color, depth, info, mask)
    assert len(msg.detections) == len(tracked) == 25
    assert any('300 instances in this frame, more than ~max_detections (25)' in w
               for w in proc.warnings), proc.warnings
    assert stats.counters()['capped_frames'] == 1


def test_cap_keeps_the_highest_scores_and_puts_nan_last():
    from semantic_mapping.detection.backend import Backend
    from semantic_mapping.detection.pipeline import DetectionPipeline
    from semantic_mapping.types import Instance

    class FiveBoxes(Backend):
        """Five fixed person boxes with scores 0.7, NaN, 0.9, 0.8, 0.95."""

        def infer(self, rgb, instance_mask=None):
            return [Instance(class_id=0, label='person', score=s, box=(10 * k, 0, 5, 5),
                             mask=np.ones((5, 5), bool))
                    for k, s in enumerate([0.7, float('nan'), 0.9, 0.8, 0.95])]

    p = DetectionPipeline(FiveBoxes(), stats=StageStats(), max_detections=3)
    out = p.process(np.zeros((10, 60, 3), np.uint8))  # first frame: tracks confirmed at once
    assert [(i.box[0], round(i.score, 2)) for i in out] == [(20, 0.9), (30, 0.8), (40, 0.95)]
    assert p.warnings == ['5 instances in this frame, more than ~max_detections (3); kept the 3 '
                          'highest-scoring']


def test_time_going_back_restarts_tracks_and_duplicates_are_flagged(gt):
    proc, _ = gt
    first = [proc.process(*gt_msgs(stamp=10.0 + i / 30.0))[2] for i in range(3)]
    old_ids = {t.track_id for t in first[-1]}
    assert len(old_ids) == 2 and proc.warnings == []
    proc.process(*gt_msgs(stamp=10.0 + 2 / 30.0))  # the same stamp again
    assert any('two frames with the same stamp' in w for w in proc.warnings), proc.warnings
    looped = proc.process(*gt_msgs(stamp=10.0))[2]  # the bag starts over
    assert any('went back in time by 0.067 s' in w and 'tracks restarted' in w
               for w in proc.warnings), proc.warnings
    assert looped == []
    again = proc.process(*gt_msgs(stamp=10.0 + 1 / 30.0))[2]
    assert len(again) == 2 and not old_ids & {t.track_id for t in again}
    counters = proc.stats.counters()
    assert counters['time_jumps_back'] == 1 and counters['duplicate_stamps'] == 1
