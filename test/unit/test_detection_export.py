"""The float32 YOLOv8n-seg made from the shared int8 model (semantic_mapping.detection.export):
same signature, nearly the same outputs at the native 320 input, and a working 640 model whose
head constants were regenerated."""

import cv2
import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.detection.yolo import YoloSegmenter

onnx = pytest.importorskip('onnx')
from semantic_mapping.detection.export import ExportError, _anchors, dequantize_model  # noqa: E402


@pytest.fixture(scope='module')
def int8():
    return require_shared('models', 'yolov8n-seg-coco-int8.onnx')


@pytest.fixture(scope='module')
def rgb():
    bgr = cv2.imread(require_shared('data', 'redkitchen', 'frame-000252.color.jpg'))
    return np.ascontiguousarray(bgr[:, :, ::-1])


def confident(seg, decoded, score=0.5):
    return {seg.names[c] for c, s in zip(decoded.class_ids, decoded.scores) if s > score}


def test_fp32_at_320_matches_the_int8_model(tmp_path_factory, int8, rgb):
    out = str(tmp_path_factory.mktemp('m') / 'fp32-320.onnx')
    info = dequantize_model(int8, out)
    assert info == {'convs': 76, 'removed': 143, 'imgsz': 320, 'anchors': 2100}
    model = onnx.load(out)
    ops = {n.op_type for n in model.graph.node}
    assert not ops & {'ConvInteger', 'DynamicQuantizeLinear', 'MatMulInteger'}
    q, f = YoloSegmenter(int8), YoloSegmenter(out)
    assert (f.input_size, f.names, f.num_masks) == (q.input_size, q.names, q.num_masks)
    blob, _ = q.preprocess(rgb)
    (q0, q1), (f0, f1) = q.run(blob.copy()), f.run(blob.copy())
    assert f0.shape == q0.shape == (1, 116, 2100) and f1.shape == q1.shape
    # int8 activations vs float: class scores within 0.15, the confident detections the same
    assert np.abs(f0[0, 4:84] - q0[0, 4:84]).max() < 0.15
    dq, df = confident(q, q.segment(rgb)), confident(f, f.segment(rgb))
    assert dq == df and {'chair', 'dining table'} <= df


def test_fp32_retargeted_to_640(tmp_path, int8, rgb):
    out = str(tmp_path / 'fp32-640.onnx')
    assert dequantize_model(int8, out, 640)['anchors'] == 8400
    seg = YoloSegmenter(out)
    assert seg.input_size == (640, 640) and seg.metadata['imgsz'] == '[640, 640]'
    blob, _ = seg.preprocess(rgb)
    o0, o1 = seg.run(blob)
    assert o0.shape == (1, 116, 8400) and o1.shape == (1, 32, 160, 160)
    assert {'chair', 'dining table'} <= confident(seg, seg.segment(rgb))


def test_anchor_generation_reproduces_the_export():
    pts, st = _anchors(320, (8, 16, 32))
    assert pts.shape == (1, 2, 2100) and st.shape == (1, 2100)
    assert pts[0, :, 0].tolist() == [0.5, 0.5] and pts[0, :, 40].tolist() == [0.5, 1.5]
    assert st[0, 0] == 8 and st[0, -1] == 32


def test_refuses_what_it_cannot_convert(tmp_path, int8):
    with pytest.raises(ExportError, match='multiple of 32'):
        dequantize_model(int8, str(tmp_path / 'x.onnx'), 300)
    f32 = str(tmp_path / 'f.onnx')
    dequantize_model(int8, f32)
    with pytest.raises(ExportError, match='no ConvInteger'):
        dequantize_model(f32, str(tmp_path / 'y.onnx'))


def test_lower_opset_gives_the_same_outputs(tmp_path, int8):
    import onnxruntime as ort
    a, b = str(tmp_path / 'a.onnx'), str(tmp_path / 'b.onnx')
    dequantize_model(int8, a)
    dequantize_model(int8, b, opset=17)
    m = onnx.load(b)
    assert [o.version for o in m.opset_import if o.domain in ('', 'ai.onnx')] == [17]
    x = np.random.default_rng(0).random((1, 3, 320, 320), dtype=np.float32)
    ra, rb = (ort.InferenceSession(p, providers=['CPUExecutionProvider']).run(None, {'images': x})
              for p in (a, b))
    for p, q in zip(ra, rb):
        np.testing.assert_array_equal(p, q)
    with pytest.raises(ExportError, match='too old'):
        dequantize_model(int8, str(tmp_path / 'c.onnx'), opset=11)


def test_export_model_cli_dequantizes_and_checks(tmp_path, int8):
    import os
    import subprocess
    import sys
    tool = os.path.join(os.path.dirname(__file__), '..', '..', 'tools', 'export_model')
    out = str(tmp_path / 'cli.onnx')
    run = subprocess.run([sys.executable, tool, '--dequantize', int8, '--imgsz', '640', '--opset',
                          '17', '--out', out], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         universal_newlines=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert '76 ConvInteger -> Conv' in run.stdout and 'input 640x640, 80 classes' in run.stdout
    bad = subprocess.run([sys.executable, tool, '--dequantize', out, '--out', str(tmp_path / 'x')],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, universal_newlines=True,
                         timeout=120)
    assert bad.returncode == 2 and 'no ConvInteger nodes' in bad.stderr
