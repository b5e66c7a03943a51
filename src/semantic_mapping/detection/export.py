"""A full-precision (float32) YOLOv8-seg ONNX from a dynamically quantized one (ROS-free).

onnxruntime's dynamic int8 quantization (``quantize_dynamic``, as the shared model) rewrites
every ``Conv`` as ``DynamicQuantizeLinear(x) -> ConvInteger(xq, Wq, xzp, Wzp) -> Cast -> Mul(
x_scale * W_scale) [-> Add(bias)]``. :func:`dequantize_model` turns each of those back into a
float ``Conv(x, (Wq - Wzp) * W_scale)`` (the int8-rounded weights, float activations), removes
the quantization nodes and can re-target the model to another square input size: YOLOv8 is fully
convolutional, only the detection head's anchor points, strides and reshape shapes depend on the
input size, and those are regenerated (after checking that the regeneration reproduces the
original ones exactly). The result is the YOLOv8n-seg architecture in float32 at its native or
another input size, which is what the detection benchmark compares against the int8 model.

Needs the ``onnx`` package (imported lazily; the detection node itself does not use it).
"""

from __future__ import annotations

import collections
from typing import Dict, List, Sequence, Tuple

import numpy as np


class ExportError(RuntimeError):
    """The model does not have the structure this conversion expects (the text says what)."""


def _anchors(imgsz: int, strides: Sequence[int]) -> Tuple[np.ndarray, np.ndarray]:
    """YOLOv8 anchor points (1, 2, N) in grid units (+0.5) and strides (1, N), float32, for a
    square ``imgsz`` input, ordered as the head concatenates the levels."""
    pts, st = [], []
    for s in strides:
        n = imgsz // s
        yy, xx = np.meshgrid(np.arange(n, dtype=np.float32) + 0.5,
                             np.arange(n, dtype=np.float32) + 0.5, indexing='ij')
        pts.append(np.stack([xx.ravel(), yy.ravel()]))
        st.append(np.full(n * n, s, dtype=np.float32))
    return np.concatenate(pts, axis=1)[None], np.concatenate(st)[None]


#: operators of a YOLOv8-seg graph whose meaning is the same from opset 13 on (as they are used:
#: Split with a split input, Resize with scales); a lower opset is only written for these
_OPSET_SAFE = {'Conv', 'ConvTranspose', 'Mul', 'Add', 'Sub', 'Div', 'Sigmoid', 'Concat', 'Split',
               'MaxPool', 'Resize', 'Slice', 'Reshape', 'Transpose', 'Softmax', 'Constant'}


def dequantize_model(src: str, dst: str, imgsz: int = 0, strides: Sequence[int] = (8, 16, 32),
                     opset: int = 0) -> Dict[str, int]:
    """Write a float32 copy of the dynamically quantized YOLOv8-seg ONNX ``src`` to ``dst``.

    Args:
        src: the int8 model (``ConvInteger`` convolutions).
        dst: output path.
        imgsz: square input size of the result, pixels (multiple of 32); 0 keeps the source's.
        strides: the head's strides, pixels.
        opset: write this (lower) ONNX opset, e.g. 17 for onnxruntime 1.16 (Python 3.8);
            0 keeps the source's. Only for graphs of operators whose meaning did not change.

    Returns:
        Counts: ``convs`` (ConvInteger nodes replaced), ``removed`` (other nodes removed),
        ``imgsz`` (input size of the result), ``anchors`` (N of the result).

    Raises:
        ExportError: an unexpected graph (the message names the node).
        ImportError: the ``onnx`` package is missing.
    """
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(src)
    g = model.graph
    inits = {t.name: t for t in g.initializer}
    prod = {o: n for n in g.node for o in n.output}
    cons: Dict[str, List] = collections.defaultdict(list)
    for n in g.node:
        for i in n.input:
            cons[i].append(n)

    def arr(name: str) -> np.ndarray:
        if name not in inits:
            raise ExportError('%s is not an initializer' % name)
        return numpy_helper.to_array(inits[name])

    drop = set()  # first outputs of the nodes replaced
    subst = {}  # first output of a ConvInteger -> its float Conv
    new_inits = []
    replaced = 0
    for c in [n for n in g.node if n.op_type == 'ConvInteger']:
        xq, wq_name = c.input[0], c.input[1]
        wzp_name = c.input[3] if len(c.input) > 3 else ''
        dql = prod.get(xq)
        users = cons[c.output[0]]
        if dql is None or dql.op_type != 'DynamicQuantizeLinear' or len(users) != 1 \
                or users[0].op_type != 'Cast':
            raise ExportError('ConvInteger %s is not DynamicQuantizeLinear -> ConvInteger -> Cast'
                              % c.name)
        cast = users[0]
        muls = cons[cast.output[0]]
        if len(muls) != 1 or muls[0].op_type != 'Mul':
            raise ExportError('ConvInteger %s: its Cast is not followed by one Mul' % c.name)
        mul = muls[0]
        scale_in = [i for i in mul.input if i != cast.output[0]][0]
        smul = prod.get(scale_in)
        if smul is None or smul.op_type != 'Mul':
            raise ExportError('ConvInteger %s: scale %s is not x_scale * W_scale' % (c.name, scale_in))
        w_scales = [i for i in smul.input if i in inits]
        if len(w_scales) != 1:
            raise ExportError('ConvInteger %s: no weight scale among %s' % (c.name, list(smul.input)))
        wq = arr(wq_name).astype(np.float32)
        wzp = arr(wzp_name).astype(np.float32) if wzp_name else np.float32(0)
        ws = arr(w_scales[0]).astype(np.float32)
        if wzp.ndim == 1:
            wzp = wzp.reshape(-1, 1, 1, 1)
        if ws.ndim == 1:
            ws = ws.reshape(-1, 1, 1, 1)
        wf = ((wq - wzp) * ws).astype(np.float32)
        wf_name = wq_name.replace('_quantized', '') + '_dequantized'
        new_inits.append(numpy_helper.from_array(wf, wf_name))
        conv = helper.make_node('Conv', [dql.input[0], wf_name], [mul.output[0]],
                                name=c.name.replace('_quant', ''))
        conv.attribute.extend(c.attribute)
        drop.update(n.output[0] for n in (cast, mul))
        subst[c.output[0]] = conv
        replaced += 1
    if replaced == 0:
        raise ExportError('%s has no ConvInteger nodes; it is not a dynamically quantized model'
                          % src)
    kept = [subst.get(n.output[0], n) for n in g.node if n.output[0] not in drop]
    # Remove what nothing uses any more (DynamicQuantizeLinear, scale products), to a fixpoint.
    outputs = {o.name for o in g.output}
    removed = 0
    while True:
        used = {i for n in kept for i in n.input} | outputs
        alive = [n for n in kept if any(o in used for o in n.output)]
        if len(alive) == len(kept):
            break
        removed += len(kept) - len(alive)
        kept = alive
    del g.node[:]
    g.node.extend(kept)
    g.initializer.extend(new_inits)
    used = {i for n in g.node for i in n.input}
    keep_inits = [t for t in g.initializer if t.name in used]
    del g.initializer[:]
    g.initializer.extend(keep_inits)
    inits = {t.name: t for t in g.initializer}

    inp = g.input[0].type.tensor_type.shape.dim
    old = int(inp[2].dim_value)
    if old <= 0 or int(inp[3].dim_value) != old:
        raise ExportError('input %s is not a static square image' % g.input[0].name)
    imgsz = int(imgsz) or old
    if imgsz % max(strides):
        raise ExportError('imgsz %d is not a multiple of %d' % (imgsz, max(strides)))
    n_old = sum((old // s) ** 2 for s in strides)
    n_new = sum((imgsz // s) ** 2 for s in strides)
    if imgsz != old:
        pts_old, st_old = _anchors(old, strides)
        pts_new, st_new = _anchors(imgsz, strides)
        changed = 0
        for t in list(g.initializer):
            a = numpy_helper.to_array(t)
            if a.dtype == np.int64 and a.ndim == 1 and n_old in a.tolist():
                b = np.where(a == n_old, n_new, a)  # reshape shapes [1, 4, 16, N], [1, 4, N]
            elif a.dtype == np.float32 and a.shape == pts_old.shape:
                if not np.array_equal(a, pts_old):
                    raise ExportError('%s looks like anchor points but differs from YOLOv8\'s'
                                      % t.name)
                b = pts_new
            elif a.dtype == np.float32 and a.shape == st_old.shape:
                if not np.array_equal(a, st_old):
                    raise ExportError('%s looks like strides but differs from YOLOv8\'s' % t.name)
                b = st_new
            else:
                continue
            t.CopyFrom(numpy_helper.from_array(b.astype(a.dtype), t.name))
            changed += 1
        if changed < 3:
            raise ExportError('found only %d input-size dependent constants in the head; cannot '
                              're-target to %d' % (changed, imgsz))
        inp[2].dim_value = inp[3].dim_value = imgsz
        for o in g.output:
            dims = o.type.tensor_type.shape.dim
            if len(dims) == 3:
                dims[2].dim_value = n_new
            elif len(dims) == 4:
                dims[2].dim_value = dims[3].dim_value = imgsz // 4
    del g.value_info[:]
    meta = {p.key: p for p in model.metadata_props}
    if 'imgsz' in meta:
        meta['imgsz'].value = '[%d, %d]' % (imgsz, imgsz)
    if 'onnx.infer' in meta:
        meta['onnx.infer'].value = 'dequantized (semantic_mapping.detection.export)'
    note = model.metadata_props.add()
    note.key, note.value = 'dequantized_from', 'int8 dynamic quantization, input %d' % old
    if opset:
        ops = {n.op_type for n in g.node}
        if not ops <= _OPSET_SAFE:
            raise ExportError('cannot lower the opset to %d: the graph has %s'
                              % (opset, ', '.join(sorted(ops - _OPSET_SAFE))))
        if opset < 13:
            raise ExportError('opset %d is too old (13 or newer)' % opset)
        for o in model.opset_import:
            if o.domain in ('', 'ai.onnx'):
                o.version = int(opset)
        model.ir_version = min(model.ir_version, 8)
    onnx.checker.check_model(model)
    onnx.save(model, dst)
    return {'convs': replaced, 'removed': removed, 'imgsz': imgsz, 'anchors': n_new}
