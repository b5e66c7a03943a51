"""YOLOv8-seg decoder and letterbox on hand-built output tensors whose right answer is known,
and the model loader's error messages."""

import cv2
import numpy as np
import pytest

from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.decoder import (Letterbox, decode, masks_in_boxes, nms,
                                                preprocess)
from semantic_mapping.detection.yolo import ModelError, YoloSegmenter, parse_names

NC, NM, IN = 3, 32, 320


def outputs(anchors, protos=None, n=50):
    """output0 (1, 4+NC+NM, n) from [(cx, cy, w, h, class, score, coeffs or None)], zeros
    elsewhere; output1 (1, NM, 80, 80)."""
    out0 = np.zeros((1, 4 + NC + NM, n), np.float32)
    for k, (cx, cy, w, h, c, s, coef) in enumerate(anchors):
        out0[0, :4, k] = (cx, cy, w, h)
        out0[0, 4 + c, k] = s
        out0[0, 4 + NC:, k] = coef if coef is not None else np.eye(NM)[0]
    if protos is None:
        protos = np.full((NM, IN // 4, IN // 4), 10.0, np.float32)  # everything "in"
    return out0, protos[None]


def test_letterbox_landscape_and_portrait():
    lb = Letterbox.fit(480, 640, IN, IN)
    assert (lb.new_h, lb.new_w, lb.top, lb.bottom, lb.left, lb.right) == (240, 320, 40, 40, 0, 0)
    lb = Letterbox.fit(640, 480, IN, IN)
    assert (lb.new_h, lb.new_w, lb.top, lb.left, lb.right) == (320, 240, 0, 40, 40)
    lb = Letterbox.fit(360, 640, IN, IN)  # 180 rows of content, 70 pad each side
    assert (lb.new_h, lb.top, lb.bottom) == (180, 70, 70)


def test_preprocess_pads_grey_and_scales():
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = 255
    blob = preprocess(rgb, Letterbox.fit(480, 640, IN, IN))
    assert blob.shape == (1, 3, IN, IN) and blob.dtype == np.float32
    assert blob[0, :, 0, 0] == pytest.approx([114 / 255.0] * 3)  # padding row
    assert blob[0, :, 160, 160] == pytest.approx([1.0, 0.0, 0.0])  # RGB order kept


@pytest.mark.parametrize('h,w', [(480, 640), (640, 480), (IN, IN), (101, 333), (333, 101)])
def test_preprocess_equals_the_plain_letterbox(h, w):
    rng = np.random.default_rng(h + w)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    lb = Letterbox.fit(h, w, IN, IN)
    img = cv2.resize(rgb, (lb.new_w, lb.new_h), interpolation=cv2.INTER_LINEAR)
    want = np.full((1, 3, IN, IN), 114 / 255.0, np.float32)
    want[0, :, lb.top:lb.top + lb.new_h, lb.left:lb.left + lb.new_w] = (
        np.moveaxis(img, 2, 0).astype(np.float32) * np.float32(1.0 / 255.0))
    buf = np.full((1, 3, IN, IN), np.nan, np.float32)  # every value must be written
    np.testing.assert_array_equal(preprocess(rgb, lb, buf), want)
    # a strided view (every other column of a wider image) gives the same input
    wide = np.zeros((h, 2 * w, 3), np.uint8)
    wide[:, ::2] = rgb
    np.testing.assert_array_equal(preprocess(wide[:, ::2], lb), want)


@pytest.mark.parametrize('h,w,expect', [
    (480, 640, (256.0, 208.0, 384.0, 272.0)),   # gain 0.5, pad y 40
    (640, 480, (176.0, 288.0, 304.0, 352.0)),   # gain 0.5, pad x 40
])
def test_box_placement_after_letterbox(h, w, expect):
    out0, out1 = outputs([(160, 160, 64, 32, 1, 0.9, None)])
    d = decode(out0, out1, Letterbox.fit(h, w, IN, IN))
    assert len(d) == 1 and d.class_ids[0] == 1 and d.scores[0] == pytest.approx(0.9)
    assert d.xyxy[0] == pytest.approx(expect, abs=1e-3)
    x1, y1, x2, y2 = expect
    assert tuple(d.boxes[0]) == (int(x1), int(y1), int(x2 - x1), int(y2 - y1))
    assert d.masks[0].shape == (int(y2 - y1), int(x2 - x1)) and d.masks[0].all()


def test_boxes_are_clipped_to_the_image():
    out0, out1 = outputs([(10, 50, 60, 40, 0, 0.8, None)])  # sticks out on the left
    d = decode(out0, out1, Letterbox.fit(480, 640, IN, IN))
    assert d.xyxy[0, 0] == 0.0 and d.boxes[0, 0] == 0
    assert d.xyxy[0, 2] == pytest.approx(80.0)


def test_mask_crop_and_placement():
    protos = np.full((NM, 80, 80), -10.0, np.float32)
    protos[0, 20:40, 30:50] = 10.0  # -> input rows 80..160, cols 120..200 -> image rows 80..240, cols 240..400
    # box: input x 100..180, y 100..140 -> image x 200..360, y 120..200
    out0, out1 = outputs([(140, 120, 80, 40, 2, 0.7, None)], protos)
    d = decode(out0, out1, Letterbox.fit(480, 640, IN, IN))
    assert tuple(d.boxes[0]) == (200, 120, 160, 80)
    m = d.masks[0]
    assert m.shape == (80, 160)
    assert not m[:, :40].any() and m[:, 40:].all()  # image column 240 is the edge
    # the same instance pasted back: nothing outside rows 80..240 / cols 240..400
    inst = d.to_instances(['a', 'b', 'c'])[0]
    full = inst.full_mask(480, 640)
    ys, xs = np.nonzero(full)
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (120, 199, 240, 359)
    assert inst.label == 'c' and inst.track_id == -1


def test_mask_edge_with_fractional_padding():
    # 640x360: content 320x180 in the input, 70 rows of padding: 17.5 prototype rows, so the
    # decoder upsamples 2x first (as Ultralytics); prototype rows 30..50 -> input rows 120..200
    # -> image rows (120 - 70) * 2 = 100 .. 260.
    protos = np.full((NM, 80, 80), -10.0, np.float32)
    protos[0, 30:50, :] = 10.0
    out0, out1 = outputs([(160, 160, 320, 180, 0, 0.9, None)], protos)
    d = decode(out0, out1, Letterbox.fit(360, 640, IN, IN))
    full = d.to_instances(['a', 'b', 'c'])[0].full_mask(360, 640)
    rows = np.nonzero(full.any(axis=1))[0]
    assert abs(rows.min() - 100) <= 1 and abs(rows.max() - 259) <= 1


def _whole_image_masks(protos, coeffs, xyxy, lb, threshold):
    """Reference: every mask's logits on the whole prototype grid (float64), upsampled first
    when the padding is fractional, the letterbox content resized to the image with OpenCV's
    bilinear resize and cropped to the integer box; also the logits, to tell which pixels lie
    on the threshold within float32 rounding."""
    nm, mh, mw = protos.shape
    h, w = lb.height, lb.width
    logits = np.tensordot(coeffs.astype(np.float64), protos.astype(np.float64), 1)
    gain = min(4 * mh / h, 4 * mw / w)
    pad = (4 * mh - max(round(h * gain), 1)) | (4 * mw - max(round(w * gain), 1))
    f = 4 // np.gcd(4, pad | pad // 2)
    if f > 1:
        logits = np.stack([cv2.resize(m, (mw * f, mh * f), interpolation=cv2.INTER_LINEAR)
                           for m in logits])
    ph, pw = logits.shape[1:]
    g = min(ph / h, pw / w)
    top, left = round((ph - max(round(h * g), 1)) / 2 - 0.1), round((pw - max(round(w * g), 1))
                                                                     / 2 - 0.1)
    content = logits[:, top:top + max(round(h * g), 1), left:left + max(round(w * g), 1)]
    cut = np.log(threshold / (1.0 - threshold))
    out = []
    for m, box in zip(content, xyxy):
        x0, y0 = (int(np.clip(np.ceil(v), 0, lim)) for v, lim in zip(box[:2], (w, h)))
        x1, y1 = (int(np.clip(np.ceil(v), lo, lim)) for v, lo, lim in zip(box[2:], (x0, y0),
                                                                          (w, h)))
        full = cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR)[y0:y1, x0:x1]
        out.append(((x0, y0, x1 - x0, y1 - y0), full > cut, full - cut))
    return out


@pytest.mark.parametrize('size', [(480, 640), (360, 640), (640, 480), (500, 333), (100, 100)])
def test_masks_in_boxes_equal_the_whole_image_resize(size):
    h, w = size
    lb = Letterbox.fit(h, w, IN, IN)
    rng = np.random.default_rng(h * w)
    # smooth prototypes (a blurred noise field, as a network's), logits of a few units
    protos = cv2.GaussianBlur(rng.standard_normal((IN // 4, IN // 4, NM)).astype(np.float32),
                              (0, 0), 3.0).transpose(2, 0, 1) * np.float32(8.0)
    protos = np.ascontiguousarray(protos)
    xy = rng.uniform(-20, [w, h], (12, 2))
    wh = rng.uniform(0, [w, h], (12, 2))
    xyxy = np.clip(np.concatenate([xy, xy + wh], axis=1), 0, [w, h, w, h]).astype(np.float32)
    xyxy[0] = (0, 0, w, h)                      # the whole image
    xyxy[1] = (w - 0.5, h - 0.5, w, h)          # one pixel in the corner
    xyxy[2] = (10.2, 5.0, 10.2, 30.0)           # no width
    coeffs = rng.standard_normal((12, NM)).astype(np.float32)
    boxes, masks = masks_in_boxes(protos, coeffs, xyxy, lb, 0.5)
    want = _whole_image_masks(protos, coeffs, xyxy, lb, 0.5)
    assert len(masks) == len(want) == 12
    for box, mask, (wbox, wmask, margin) in zip(boxes, masks, want):
        assert tuple(int(v) for v in box) == wbox
        assert mask.shape == wmask.shape and mask.dtype == bool
        # equal except where the logit is on the threshold to float32 rounding
        differ = mask != wmask
        assert not (differ & (np.abs(margin) > 1e-4)).any()
        assert np.count_nonzero(differ) <= max(mask.size // 10000, 1)
    assert masks[2].shape == (25, 0)


def test_class_aware_nms_and_max_det():
    anchors = [(100, 100, 50, 50, 0, 0.9, None), (102, 101, 50, 50, 0, 0.8, None),  # same class
               (101, 100, 50, 50, 1, 0.7, None),                                    # other class
               (250, 250, 30, 30, 0, 0.6, None)]
    out0, out1 = outputs(anchors)
    lb = Letterbox.fit(320, 320, IN, IN)
    d = decode(out0, out1, lb, iou_threshold=0.7)
    assert sorted(d.scores.tolist()) == pytest.approx([0.6, 0.7, 0.9])
    assert list(d.scores) == sorted(d.scores, reverse=True)
    d = decode(out0, out1, lb, iou_threshold=0.7, max_det=2)
    assert d.scores.tolist() == pytest.approx([0.9, 0.7])


def test_nms_threshold_is_exclusive():
    boxes = np.array([[0, 0, 10, 10], [0, 0, 10, 5]], np.float32)  # IoU 0.5
    assert nms(boxes, np.array([0.9, 0.8]), 0.5).tolist() == [0, 1]
    assert nms(boxes, np.array([0.9, 0.8]), 0.49).tolist() == [0]


def test_class_filter_and_confidence_threshold():
    anchors = [(100, 100, 40, 40, 0, 0.9, None), (200, 200, 40, 40, 1, 0.8, None),
               (50, 250, 40, 40, 2, 0.2, None)]
    out0, out1 = outputs(anchors)
    lb = Letterbox.fit(320, 320, IN, IN)
    d = decode(out0, out1, lb, allowed_classes=[1])
    assert d.class_ids.tolist() == [1]
    assert decode(out0, out1, lb, conf_threshold=0.25).class_ids.tolist() == [0, 1]


def test_empty_output_and_empty_masks():
    out0, out1 = outputs([])
    d = decode(out0, out1, Letterbox.fit(480, 640, IN, IN))
    assert len(d) == 0 and d.to_instances(['a']) == [] and d.xyxy.shape == (0, 4)
    # a detection whose mask is empty is dropped (as Ultralytics)
    out0, out1 = outputs([(160, 160, 40, 40, 0, 0.9, None)],
                         np.full((NM, 80, 80), -10.0, np.float32))
    assert len(decode(out0, out1, Letterbox.fit(480, 640, IN, IN))) == 0


def test_bad_output_shape_is_reported():
    with pytest.raises(ValueError, match='mask coefficients'):
        decode(np.zeros((1, 30, 10), np.float32), np.zeros((1, 32, 80, 80), np.float32),
               Letterbox.fit(320, 320, IN, IN))


def test_parse_names_is_safe():
    assert parse_names("{0: 'person', 1: 'chair'}") == ['person', 'chair']
    assert parse_names('["a", "b"]') == ['a', 'b']
    assert parse_names("__import__('os').system('echo bad')") is None
    assert parse_names("{1: 'a'}") is None  # not 0..n-1
    assert parse_names(None) is None


def test_missing_and_corrupt_model_give_clear_errors(tmp_path):
    with pytest.raises(ModelError, match='not found.*YOLOv8-seg'):
        YoloSegmenter(str(tmp_path / 'nope.onnx'))
    bad = tmp_path / 'bad.onnx'
    bad.write_bytes(b'this is not an onnx model' * 10)
    with pytest.raises(ModelError, match='cannot load.*expected a YOLOv8-seg'):
        YoloSegmenter(str(bad))
    with pytest.raises(ModelError, match='model_path'):
        YoloSegmenter('')


def test_wrong_signature_model_says_what_was_found():
    import os
    path = os.path.join(os.path.dirname(__file__), '..', 'fixtures', 'detection', 'not_yolo.onnx')
    with pytest.raises(ModelError, match=r"not a YOLOv8-seg export: found inputs \[\('images'"):
        YoloSegmenter(path)


def test_config_validation():
    with pytest.raises(ValueError):
        DetectionConfig(conf_threshold=2.0)
    with pytest.raises(ValueError):
        DetectionConfig(backend='tensorrt')
    assert DetectionConfig().iou_threshold == 0.7


def test_yaml_defaults_match_the_dataclass():
    import dataclasses
    import os
    from semantic_mapping.config import config_from_dict, load_yaml
    path = os.path.join(os.path.dirname(__file__), '..', '..', 'config', 'detection.yaml')
    raw = load_yaml(path)
    assert set(raw) == {f.name for f in dataclasses.fields(DetectionConfig)}
    assert config_from_dict(DetectionConfig, raw) == DetectionConfig()
