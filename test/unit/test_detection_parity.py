"""Parity with Ultralytics' own predictor on the real shared model and images.

The reference (boxes, classes, scores, masks with ``retina_masks=True``) was made once with
Ultralytics 8.4 by test/fixtures/detection/make_reference.py (see there how). Same boxes within
a pixel, same classes, mask IoU >= 0.95.
"""

import json
import os

import cv2
import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.detection.backend import make_backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.yolo import YoloSegmenter

FIXTURES = os.path.join(os.path.dirname(__file__), '..', 'fixtures', 'detection')
MODEL = ('models', 'yolov8n-seg-coco-int8.onnx')
# Detections this close to the confidence threshold may legitimately flip between runtimes.
MARGIN = 0.02


def rle_decode(counts, h, w):
    vals = np.zeros(len(counts), dtype=bool)
    vals[1::2] = True
    return np.repeat(vals, counts).reshape(h, w)


def load_reference():
    with open(os.path.join(FIXTURES, 'reference.json')) as f:
        return json.load(f)


REF = load_reference()


@pytest.fixture(scope='module')
def model():
    return YoloSegmenter(require_shared(*MODEL))


def read_rgb(entry):
    bgr = cv2.imread(require_shared('data', entry['path']), cv2.IMREAD_COLOR)
    assert bgr is not None
    if entry['crop_rows']:
        bgr = bgr[entry['crop_rows'][0]:entry['crop_rows'][1]]
    return np.ascontiguousarray(bgr[:, :, ::-1])


def test_model_metadata(model):
    assert model.input_size == (320, 320) and model.stride == 32
    assert model.num_classes == 80 and model.num_masks == 32
    assert model.names[56] == 'chair' and model.names[60] == 'dining table'


@pytest.mark.parametrize('entry', REF['images'], ids=[e['name'] for e in REF['images']])
def test_matches_ultralytics(model, entry):
    rgb = read_rgb(entry)
    h, w = entry['height'], entry['width']
    assert rgb.shape[:2] == (h, w)
    d = model.segment(rgb, REF['conf'], REF['iou'], REF['max_det'])
    ours = list(range(len(d)))
    matched = set()
    thr = REF['conf'] + MARGIN
    for ref in entry['detections']:
        rbox = np.array(ref['xyxy'])
        cand = [i for i in ours if i not in matched and d.class_ids[i] == ref['cls']
                and np.abs(d.xyxy[i] - rbox).max() <= 1.0]
        if not cand:
            assert ref['conf'] < thr, 'Ultralytics %s %.3f %s not found' % (
                ref['label'], ref['conf'], ref['xyxy'])
            continue
        i = min(cand, key=lambda k: np.abs(d.xyxy[k] - rbox).max())
        matched.add(i)
        assert d.scores[i] == pytest.approx(ref['conf'], abs=0.01)
        x, y, bw, bh = (int(v) for v in d.boxes[i])
        assert abs(x - rbox[0]) <= 1 and abs(y - rbox[1]) <= 1
        assert abs(x + bw - rbox[2]) <= 1 and abs(y + bh - rbox[3]) <= 1
        full = np.zeros((h, w), dtype=bool)
        full[y:y + bh, x:x + bw] = d.masks[i]
        gt = rle_decode(ref['mask_rle'], h, w)
        iou = (full & gt).sum() / max((full | gt).sum(), 1)
        assert iou >= 0.95, '%s mask IoU %.3f' % (ref['label'], iou)
    extra = [(d.class_ids[i], float(d.scores[i])) for i in ours
             if i not in matched and d.scores[i] >= thr]
    assert not extra, 'detections Ultralytics does not have: %s' % extra


def test_backend_gives_instances_with_labels():
    cfg = DetectionConfig(model_path=require_shared(*MODEL), classes=['chair', 'dining table'])
    backend = make_backend(cfg)
    assert backend.needs_instance_mask is False
    entry = next(e for e in REF['images'] if e['name'] == 'redkitchen_000000')
    inst = backend.infer(read_rgb(entry), None)
    labels = sorted(i.label for i in inst)
    assert labels == ['chair', 'chair', 'dining table']
    for i in inst:
        assert i.track_id == -1 and i.mask.shape == (i.box[3], i.box[2]) and i.mask.any()


def test_unknown_class_in_allow_list_is_rejected():
    cfg = DetectionConfig(model_path=require_shared(*MODEL), classes=['chiar'])
    with pytest.raises(ValueError, match='chiar'):
        make_backend(cfg)
