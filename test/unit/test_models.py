"""The default model (semantic_mapping.detection.models): the float32 export of the shared int8
model, made once into the model cache and checked by sha256 every time (a stale or corrupt
export is remade, and without the shared model an intact export is still used); the onnx
backend loads it when no model is named, and it gives the int8 model's detections on real
frames (semantic_mapping.detection.agreement)."""

import json
import os

import cv2
import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.detection.agreement import mask_iou, match_frame, summarize
from semantic_mapping.detection.bytetrack import iou_matrix
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.decoder import Decoded
from semantic_mapping.detection.models import (DEFAULT_NAME, cache_dir, default_model,
                                               manifest_path, read_manifest, resolve_model,
                                               sha256_file)
from semantic_mapping.detection.yolo import ModelError, YoloSegmenter

onnx = pytest.importorskip('onnx')


@pytest.fixture(scope='module')
def int8():
    return require_shared('models', 'yolov8n-seg-coco-int8.onnx')


@pytest.fixture(scope='module')
def built(int8, tmp_path_factory):
    """A cache directory holding the default model made from the shared one."""
    cache = str(tmp_path_factory.mktemp('cache'))
    return cache, default_model(int8, cache)


def copy_cache(built, tmp_path):
    cache = str(tmp_path / 'cache')
    os.makedirs(cache)
    for name in (DEFAULT_NAME, os.path.basename(manifest_path(DEFAULT_NAME))):
        with open(os.path.join(built[0], name), 'rb') as f, \
                open(os.path.join(cache, name), 'wb') as g:
            g.write(f.read())
    return cache


def test_cache_dir_follows_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert cache_dir() == os.path.join(str(tmp_path), 'semantic_mapping', 'models')
    monkeypatch.setenv('XDG_CACHE_HOME', 'relative/dir')     # not absolute: ignored (XDG rule)
    assert cache_dir() == os.path.join(os.path.expanduser('~'), '.cache', 'semantic_mapping',
                                       'models')


def test_first_use_builds_the_export_with_its_hashes(built, int8):
    cache, res = built
    assert res.built and res.path == os.path.join(cache, DEFAULT_NAME)
    man = read_manifest(res.path)
    assert man['sha256'] == sha256_file(res.path) == res.sha256
    assert man['source_sha256'] == sha256_file(int8) == res.source_sha256
    assert man['source'] == os.path.abspath(int8) and man['opset'] == 17
    ops = {n.op_type for n in onnx.load(res.path).graph.node}
    assert 'Conv' in ops and not ops & {'ConvInteger', 'DynamicQuantizeLinear'}
    q, f = YoloSegmenter(int8), YoloSegmenter(res.path)
    assert (f.input_size, f.names, f.num_masks) == (q.input_size, q.names, q.num_masks)


def test_an_intact_export_is_reused(built, int8, tmp_path):
    cache = copy_cache(built, tmp_path)
    path = os.path.join(cache, DEFAULT_NAME)
    os.utime(path, (1000000000, 1000000000))
    res = default_model(int8, cache)
    assert not res.built and not res.notes and res.sha256 == built[1].sha256
    assert os.path.getmtime(path) == 1000000000       # not rewritten


def test_a_corrupt_export_is_rebuilt(built, int8, tmp_path):
    cache = copy_cache(built, tmp_path)
    path = os.path.join(cache, DEFAULT_NAME)
    with open(path, 'r+b') as f:        # flip bytes in the middle (weights), as a bad disk would
        f.seek(os.path.getsize(path) // 2)
        f.write(b'\xff' * 64)
    res = default_model(int8, cache)
    assert res.built and any('corrupt' in n for n in res.notes), res.notes
    assert sha256_file(path) == read_manifest(path)['sha256'] == built[1].sha256


def test_a_truncated_export_or_a_missing_manifest_is_rebuilt(built, int8, tmp_path):
    cache = copy_cache(built, tmp_path)
    path = os.path.join(cache, DEFAULT_NAME)
    with open(path, 'r+b') as f:
        f.truncate(1000)
    assert default_model(int8, cache).built
    os.remove(manifest_path(path))
    res = default_model(int8, cache)
    assert res.built and any('no readable manifest' in n for n in res.notes)
    assert sha256_file(path) == built[1].sha256


def test_an_export_of_another_source_is_stale_and_rebuilt(built, int8, tmp_path):
    # another int8 model: the shared one with one more metadata entry (a new release, say)
    model = onnx.load(int8)
    extra = model.metadata_props.add()
    extra.key, extra.value = 'release', 'test'
    other = str(tmp_path / 'other-int8.onnx')
    onnx.save(model, other)
    cache = copy_cache(built, tmp_path)
    res = default_model(other, cache)
    assert res.built and any('stale' in n for n in res.notes), res.notes
    man = read_manifest(res.path)
    assert man['source_sha256'] == sha256_file(other) != built[1].source_sha256
    assert not default_model(other, cache).built       # now up to date


def test_without_the_shared_model_an_intact_export_is_used(built, tmp_path):
    cache = copy_cache(built, tmp_path)
    res = default_model(str(tmp_path / 'no' / 'int8.onnx'), cache)
    assert not res.built and res.sha256 == built[1].sha256
    assert any('not there to check' in n for n in res.notes)


def test_without_the_shared_model_no_cache_or_a_corrupt_one_is_an_error(built, tmp_path):
    missing = str(tmp_path / 'no' / 'int8.onnx')
    with pytest.raises(ModelError, match=r'default model not available: the shared model .*'
                                         r'int8\.onnx is missing and its cached export .* is '
                                         r'missing; run `make setup`'):
        default_model(missing, str(tmp_path / 'empty'))
    cache = copy_cache(built, tmp_path)
    with open(os.path.join(cache, DEFAULT_NAME), 'r+b') as f:
        f.truncate(5000)
    with pytest.raises(ModelError, match=r'corrupt \(sha256 does not match its manifest\)'):
        default_model(missing, cache)


def test_an_unwritable_cache_or_an_unquantized_source_is_an_error(built, int8, tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('a file where the cache directory would go')
    with pytest.raises(ModelError, match=r'cannot write the default model .*XDG_CACHE_HOME'):
        default_model(int8, str(blocker / 'models'))
    with pytest.raises(ModelError, match=r'no ConvInteger nodes.*dynamically quantized \(int8\)'):
        default_model(built[1].path, str(tmp_path / 'c2'))     # the fp32 export as the source


def test_a_broken_manifest_counts_as_none(built, tmp_path):
    cache = copy_cache(built, tmp_path)
    path = os.path.join(cache, DEFAULT_NAME)
    for text in ('not json', json.dumps({'format': 'other', 'version': 1}),
                 json.dumps([1, 2])):
        with open(manifest_path(path), 'w') as f:
            f.write(text)
        assert read_manifest(path) is None


def test_resolve_model_keeps_a_named_model(int8):
    res = resolve_model(int8)
    assert (res.path, res.source, res.built) == (os.path.abspath(int8), '', False)


def test_the_onnx_backend_loads_the_default_model_when_none_is_named(monkeypatch, tmp_path, int8,
                                                                    built):
    from semantic_mapping.detection.backend import make_backend
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    backend = make_backend(DetectionConfig(model_path=''))
    assert backend.resolved.path == os.path.join(str(tmp_path), 'semantic_mapping', 'models',
                                                 DEFAULT_NAME)
    assert backend.resolved.built and backend.resolved.source == os.path.abspath(int8)
    assert sha256_file(backend.resolved.path) == built[1].sha256       # same bytes every time
    assert 'default model' in backend.describe() and 'float32 export of' in backend.describe()
    named = make_backend(DetectionConfig(model_path=int8))
    assert named.resolved.path == os.path.abspath(int8)
    # the log names the file it loaded (symlinks resolved: ../shared may be one)
    assert os.path.realpath(int8) in named.describe()


# ---------------------------------------------------------------------------------- agreement

def decoded(boxes, classes, scores, shape=(100, 100)):
    """A Decoded with full-box masks of the given integer x, y, w, h boxes."""
    boxes = np.asarray(boxes, np.int64).reshape(-1, 4)
    xyxy = np.concatenate([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]], axis=1).astype(np.float32)
    masks = [np.ones((int(b[3]), int(b[2])), bool) for b in boxes]
    return Decoded(xyxy, np.asarray(scores, np.float32), np.asarray(classes, np.int64), boxes,
                   masks)


def test_box_and_mask_iou():
    assert iou_matrix(np.array([[0., 0, 10, 10]]), np.array([[5., 0, 15, 10]]))[0, 0] == \
        pytest.approx(1 / 3)
    assert iou_matrix(np.array([[0., 0, 0, 10]]), np.array([[0., 0, 0, 10]]))[0, 0] == 0.0  # no area
    a = np.zeros((10, 10), bool)
    a[:, :5] = True                      # left half of a box at (0, 0)
    b = np.ones((10, 5), bool)           # a box at (5, 0): the right half in image coordinates
    assert mask_iou((0, 0, 10, 10), a, (5, 0, 5, 10), b) == 0.0
    assert mask_iou((0, 0, 10, 10), a, (0, 0, 5, 10), b) == 1.0


def test_matching_is_per_class_and_greedy_by_box_iou():
    a = decoded([[0, 0, 20, 20], [50, 50, 20, 20]], [1, 2], [0.9, 0.6])
    # b: a class-1 box slightly off, a class-1 box exactly on a's class-2 box, one extra
    b = decoded([[1, 0, 20, 20], [50, 50, 20, 20], [0, 0, 21, 20]], [1, 1, 1], [0.8, 0.7, 0.3])
    fm = match_frame(a, b)
    assert [(p.i, p.j) for p in fm.pairs] == [(0, 2)]       # IoU 0.952 beats 0.905
    assert fm.unmatched_a == [(1, 2, pytest.approx(0.6))]    # class 2 never pairs with class 1
    assert [j for j, _, _ in fm.unmatched_b] == [0, 1]
    assert fm.agreeing == 1 and not fm.same
    same = match_frame(a, a)
    assert same.same and same.agreeing == 2
    s = summarize([fm, same], confident=0.5)
    assert (s['frames'], s['frames_same'], s['pairs'], s['agreeing']) == (2, 1, 3, 3)
    assert (s['unmatched_a'], s['unmatched_b'], s['max_unmatched_score']) == (1, 2,
                                                                              pytest.approx(0.8))
    # objects scoring >= 0.5: pair (0, 2) and both pairs of `same`, plus a[1] and b[0], b[1]
    assert (s['confident'], s['confident_agreeing']) == (6, 3)


@pytest.mark.parametrize('frame', [228, 252])
def test_the_default_model_detects_what_the_int8_model_detects(built, int8, frame):
    """On two real frames (7 detections each, 5 of them able to start a track): the same
    detections, each pair of the same class with box and mask IoU >= 0.9. (The models differ
    by the int8 model's activation quantization; on other frames a weak detection near
    conf_threshold may appear in one model only: the whole clip's figures are
    bench/bench_model.py's.)"""
    bgr = cv2.imread(require_shared('data', 'redkitchen', 'frame-%06d.color.jpg' % frame))
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    q, f = YoloSegmenter(int8), YoloSegmenter(built[1].path)
    cfg = DetectionConfig()
    dq, df = (m.segment(rgb, cfg.conf_threshold, cfg.iou_threshold, cfg.max_detections, None,
                        cfg.mask_threshold, cfg.min_mask_pixels) for m in (q, f))
    fm = match_frame(dq, df)
    assert fm.same and len(dq) >= 5, fm
    s = summarize([fm], confident=cfg.tracker.new_track_thresh)
    assert s['confident'] >= 3 and s['confident_agreeing'] == s['confident'], s
