"""A YOLOv8-seg ONNX model on onnxruntime (ROS-free).

Any Ultralytics YOLOv8-seg export works: one input (1, 3, H, W) float32, outputs
(1, 4 + nc + nm, N) and (1, nm, H/4, W/4). Input size, stride and class names come from the
model's metadata (``imgsz``, ``stride``, ``names``, parsed with ``json`` / ``ast.literal_eval``,
never ``eval``); static input dimensions win over ``imgsz``.
"""

from __future__ import annotations

import ast
import json
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.detection.decoder import Decoded, Letterbox, decode, preprocess
from semantic_mapping.timing import StageStats

EXPECTED = ('a YOLOv8-seg ONNX export (Ultralytics format=onnx): one input [1, 3, H, W] float32 '
            'and outputs [1, 4 + nc + 32, N] and [1, 32, H/4, W/4]; see tools/export_model')


class ModelError(RuntimeError):
    """The model file is missing, unreadable or not a YOLOv8-seg export; the text says what
    was found and what is expected."""


def parse_literal(text: Any) -> Any:
    """A metadata value: JSON, else a Python literal (``ast.literal_eval``), else the text."""
    if not isinstance(text, str):
        return text
    for parse in (json.loads, ast.literal_eval):
        try:
            return parse(text)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            continue
    return text


def parse_names(value: Any) -> Optional[List[str]]:
    """Class names from metadata: ``{0: 'person', ...}`` or ``['person', ...]``; None if absent
    or malformed."""
    value = parse_literal(value)
    if isinstance(value, dict):
        try:
            items = sorted((int(k), str(v)) for k, v in value.items())
        except (TypeError, ValueError):
            return None
        if [k for k, _ in items] != list(range(len(items))):
            return None
        return [v for _, v in items]
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        return list(value)
    return None


def _ort_version() -> str:
    try:
        import onnxruntime
        return str(onnxruntime.__version__)
    except ImportError:  # pragma: no cover - onnxruntime is a requirement
        return '(not installed)'


def _static(dim: Any) -> Optional[int]:
    return int(dim) if isinstance(dim, (int, np.integer)) and int(dim) > 0 else None


GPU_HINT = ('to run on the GPU install the onnxruntime-gpu build that matches the CUDA and cuDNN '
            'versions of this machine (pip uninstall onnxruntime; pip install onnxruntime-gpu) '
            'and check nvidia-smi; to silence this, set ~providers: [CPUExecutionProvider]')


def choose_providers(requested: Sequence[str], available: Sequence[str]) -> Tuple[List[str], List[str]]:
    """The requested execution providers that are available (CPU always last) and notes on
    the ones that are not.

    A GPU provider (CUDA, TensorRT, ...) that is not available is a warning, not an error: the
    node falls back to the CPU (slower, but the robot keeps mapping) and the note says so and
    how to get the GPU back.
    """
    chosen, notes = [], []
    for p in requested:
        if p in available:
            if p not in chosen:
                chosen.append(p)
        elif p != 'CPUExecutionProvider':
            notes.append('execution provider %s was requested but this onnxruntime %s does not have '
                         'it (it has: %s); RUNNING ON THE CPU INSTEAD (several times slower); %s'
                         % (p, _ort_version(), ', '.join(available), GPU_HINT))
    if 'CPUExecutionProvider' not in chosen:
        chosen.append('CPUExecutionProvider')
    return chosen, notes


def signature_hint(ins: Sequence[Any], outs: Sequence[Any], meta: Dict[str, str]) -> str:
    """What a model that is not a YOLOv8-seg export most likely is, and what to do ('' if no
    guess); ``ins``/``outs`` are onnxruntime NodeArg lists."""
    task = meta.get('task', '')
    ranks = sorted(len(o.shape) for o in outs)
    if task and task != 'segment':
        return ('; its metadata says task %r: export a segmentation model (a *-seg.pt such as '
                'yolov8n-seg.pt) with tools/export_model' % task)
    if len(ins) != 1 or len(ins[0].shape) != 4:
        return '; the node needs one image input [1, 3, H, W]'
    if ranks == [2]:
        return ('; this looks like a classification model (one [batch, classes] output): the node '
                'needs a YOLOv8-seg model (yolov8n-seg.pt, tools/export_model)')
    if ranks == [3]:
        dims = [d for d in outs[0].shape[1:] if isinstance(d, int)]
        if dims and max(dims) <= 1000 and min(dims) in (6, 7):
            return ('; this looks like an export with built-in NMS (nms=True / end2end): export '
                    'with nms=False (tools/export_model does)')
        return ('; this looks like a YOLOv8 detection model (boxes and classes, no mask '
                'prototypes output): the node needs a segmentation export (*-seg.pt, '
                'tools/export_model)')
    return ''


class YoloSegmenter:
    """YOLOv8-seg instance segmentation with onnxruntime.

    Args:
        model_path: the ONNX file.
        providers: execution providers in order of preference (unavailable ones skipped).
        intra_op_threads: onnxruntime intra-op threads (0 = its default).
        class_names: override of the model's class names (empty = the model's).
        thread_spinning: onnxruntime's intra-op threads busy-wait between runs (its default);
            off, the cores are free for post-processing as soon as a run ends.

    Attributes:
        names: class names (index = class id).
        input_size: (H, W) model input, pixels.
        stride: model stride, pixels.
        providers: providers the session actually uses.
        notes: start-up remarks for the log (providers skipped, metadata missing, ...).

    Raises:
        ModelError: missing, corrupt or wrong-signature model.
    """

    def __init__(self, model_path: str, providers: Sequence[str] = ('CPUExecutionProvider',),
                 intra_op_threads: int = 0, class_names: Sequence[str] = (),
                 thread_spinning: bool = False):
        import onnxruntime as ort

        self.notes: List[str] = []
        if not model_path:
            raise ModelError('no model given; set ~model_path to %s' % EXPECTED)
        if not os.path.isfile(model_path):
            raise ModelError('model file not found: %s; expected %s (name an existing file in '
                             '~model_path / --model, or leave it empty for the default model)'
                             % (model_path, EXPECTED))
        chosen, notes = choose_providers(list(providers), ort.get_available_providers())
        self.notes.extend(notes)
        opts = ort.SessionOptions()
        if intra_op_threads > 0:
            opts.intra_op_num_threads = int(intra_op_threads)
        opts.add_session_config_entry('session.intra_op.allow_spinning',
                                      '1' if thread_spinning else '0')
        try:
            self.session = ort.InferenceSession(model_path, sess_options=opts, providers=chosen)
        except Exception as exc:  # onnxruntime raises its own exception types
            text = str(exc)
            hint = ''
            fp32 = ('tools/export_model --dequantize %s --opset 17 --out MODEL-fp32.onnx makes '
                    'a float32 model that older onnxruntime runs' % model_path)
            if 'ConvInteger' in text:
                hint = (' (this onnxruntime %s has no kernel for the int8 ConvInteger of a '
                        'dynamically quantized model: install onnxruntime 1.30, or %s)'
                        % (ort.__version__, fp32))
            elif 'opset' in text.lower():
                hint = (' (the model\'s ONNX opset is newer than this onnxruntime %s supports: '
                        'install onnxruntime 1.30, or %s)' % (ort.__version__, fp32))
            raise ModelError('cannot load %s with onnxruntime: %s%s; expected %s'
                             % (model_path, text.strip().splitlines()[0] if text.strip() else
                                type(exc).__name__, hint, EXPECTED))
        self.providers = list(self.session.get_providers())
        failed = [p for p in chosen if p not in self.providers]
        if failed:
            # onnxruntime falls back quietly when a provider it has cannot start (no GPU, wrong
            # driver or CUDA/cuDNN libraries missing)
            self.notes.append('execution provider(s) %s could not be started (onnxruntime logged '
                              'why above: usually no GPU visible, a driver or CUDA/cuDNN library '
                              'mismatch); RUNNING ON %s INSTEAD; %s'
                              % (', '.join(failed), ', '.join(self.providers), GPU_HINT))
        meta: Dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map or {})
        self.metadata = meta
        self._check_signature(model_path, meta)
        names = list(class_names) if class_names else parse_names(meta.get('names'))
        if names is None:
            names = [str(i) for i in range(self.num_classes)]
            self.notes.append('model has no readable "names" metadata; labels are class numbers '
                              '(set ~class_names)')
        if len(names) != self.num_classes:
            raise ModelError('%s has %d classes but %d class names were given%s; the names must '
                             'match the model' % (model_path, self.num_classes, len(names),
                                                  ' (~class_names)' if class_names else
                                                  ' (metadata "names")'))
        self.names: List[str] = names
        self._buffer: Optional[np.ndarray] = None
        self._lb_cache: Dict[Tuple[int, int], Letterbox] = {}

    def _check_signature(self, path: str, meta: Dict[str, str]) -> None:
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        found = 'inputs %s, outputs %s' % ([(i.name, i.shape) for i in ins],
                                           [(o.name, o.shape) for o in outs])
        if len(ins) != 1 or len(ins[0].shape) != 4 or len(outs) != 2:
            raise ModelError('%s is not a YOLOv8-seg export: found %s%s; expected %s'
                             % (path, found, signature_hint(ins, outs, meta), EXPECTED))
        inp = ins[0]
        if inp.type != 'tensor(float)':
            raise ModelError('%s input is %s; expected float32: %s' % (path, inp.type, EXPECTED))
        by_rank = {len(o.shape): o for o in outs}
        if set(by_rank) != {3, 4}:
            raise ModelError('%s is not a YOLOv8-seg export: found %s%s; expected %s'
                             % (path, found, signature_hint(ins, outs, meta), EXPECTED))
        det, proto = by_rank[3], by_rank[4]
        self.input_name = inp.name
        self.output_names = [det.name, proto.name]
        c_in = _static(inp.shape[1])
        if c_in is not None and c_in != 3:
            raise ModelError('%s takes %d channels; expected 3 (RGB): %s' % (path, c_in, EXPECTED))
        imgsz = parse_literal(meta.get('imgsz'))
        if isinstance(imgsz, int):
            imgsz = [imgsz, imgsz]
        h, w = _static(inp.shape[2]), _static(inp.shape[3])
        if h is None or w is None:
            if not (isinstance(imgsz, (list, tuple)) and len(imgsz) == 2
                    and all(isinstance(v, int) and v > 0 for v in imgsz)):
                raise ModelError('%s has a dynamic input size and no usable "imgsz" metadata '
                                 '(found %r); export with a fixed imgsz' % (path, meta.get('imgsz')))
            h, w = int(imgsz[0]), int(imgsz[1])
        elif isinstance(imgsz, (list, tuple)) and list(imgsz) != [h, w]:
            self.notes.append('metadata imgsz %s differs from the input shape %dx%d; using the '
                              'input shape' % (imgsz, h, w))
        self.input_size = (h, w)
        stride = parse_literal(meta.get('stride', 32))
        self.stride = int(stride) if isinstance(stride, (int, float)) and stride > 0 else 32
        nm = _static(proto.shape[1])
        rows = _static(det.shape[1])
        if nm is None or rows is None:
            raise ModelError('%s output shapes are not static: found %s; expected %s'
                             % (path, found, EXPECTED))
        if rows - 4 - nm < 1:
            raise ModelError('%s output %s has %d rows, too few for 4 box values, classes and %d '
                             'mask coefficients; expected %s' % (path, det.name, rows, nm, EXPECTED))
        ph, pw = _static(proto.shape[2]), _static(proto.shape[3])
        if ph is not None and pw is not None and (ph * 4 != h or pw * 4 != w):
            raise ModelError('%s prototypes are %dx%d for a %dx%d input; expected H/4 x W/4: %s'
                             % (path, pw, ph, w, h, EXPECTED))
        self.num_masks = nm
        self.num_classes = rows - 4 - nm

    # ------------------------------------------------------------------------------ per frame
    def letterbox(self, height: int, width: int) -> Letterbox:
        """The letterbox of a ``height`` x ``width`` pixel image into the model input (one per
        image size, cached)."""
        key = (int(height), int(width))
        lb = self._lb_cache.get(key)
        if lb is None:
            lb = self._lb_cache[key] = Letterbox.fit(key[0], key[1], *self.input_size)
        return lb

    def preprocess(self, rgb: np.ndarray) -> Tuple[np.ndarray, Letterbox]:
        """(1, 3, H, W) float32 input and the letterbox of an (h, w, 3) uint8 RGB image."""
        lb = self.letterbox(rgb.shape[0], rgb.shape[1])
        if self._buffer is None:
            self._buffer = np.empty((1, 3) + self.input_size, dtype=np.float32)
        return preprocess(rgb, lb, self._buffer), lb

    def run(self, blob: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """``session.run`` on a (1, 3, H, W) float32 input: the raw output0
        (1, 4 + nc + nm, N) float32 and output1 (1, nm, H/4, W/4) float32 prototypes."""
        out0, out1 = self.session.run(self.output_names, {self.input_name: blob})
        return out0, out1

    def segment(self, rgb: np.ndarray, conf_threshold: float = 0.25, iou_threshold: float = 0.7,
                max_det: int = 300, allowed_classes: Optional[Sequence[int]] = None,
                mask_threshold: float = 0.5, min_mask_pixels: int = 1,
                stats: Optional[StageStats] = None) -> Decoded:
        """Detections of an (H, W, 3) uint8 RGB image in its own pixel coordinates.

        Stages ``preprocess``, ``inference`` and ``postprocess`` are timed into ``stats``.
        """
        stats = stats if stats is not None else StageStats(window=1)
        with stats.time('preprocess'):
            blob, lb = self.preprocess(rgb)
        with stats.time('inference'):
            out0, out1 = self.run(blob)
        with stats.time('postprocess'):
            return decode(out0, out1, lb, conf_threshold, iou_threshold, max_det,
                          allowed_classes, mask_threshold, min_mask_pixels)

    def class_ids(self, names: Sequence[str]) -> List[int]:
        """Class ids of ``names``. Raises ValueError naming unknown names (with the known ones)."""
        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise ValueError('unknown class name(s) %s in ~classes; this model knows: %s'
                             % (unknown, ', '.join(self.names)))
        return [self.names.index(n) for n in names]
