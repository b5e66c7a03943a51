"""Which YOLOv8-seg model the detection node and the offline mapper run by default, and the
cache that holds it (ROS-free).

The default (``model_path`` empty) is the float32 export of the shared int8 model
(:data:`semantic_mapping.paths.SHARED_MODEL` under :func:`semantic_mapping.paths.shared_dir`),
made by :func:`semantic_mapping.detection.export.dequantize_model` (what ``tools/export_model
--dequantize`` does) at the source's input size and ONNX opset 17. It gives the int8 model's
detections (``bench/bench_model.py`` compares the two on the whole real clip) and its
``session.run`` is about 4x faster on a CPU; opset 17 loads on onnxruntime 1.16 too (the
Python 3.8 pin, which has no kernel for the int8 model's ``ConvInteger``). With the CUDA
provider the same export is the default: the float ``Conv`` network is what the GPU runs, the
int8 model's dynamic quantization is a CPU technique. The int8 file stays usable by naming it
(``~model_path``, ``offline_mapper --model``).

The export is made once (``make setup``, ``tools/model_cache``, or the first start that needs
it) into :func:`cache_dir` (``$XDG_CACHE_HOME/semantic_mapping/models``, default
``~/.cache/semantic_mapping/models``), outside the repository, with a manifest beside it
(``<name>.json``: the source's path and sha256, the export's sha256, how it was made). Every
start checks both hashes: an export whose source changed (stale) or whose bytes do not match
the manifest (corrupt, truncated) is rebuilt, and when it cannot be rebuilt the start fails
with a :class:`~semantic_mapping.detection.yolo.ModelError` that says why and what to do. When
the shared model is not there (an installed package without the repository beside it) a cached
export whose own hash checks out is used as it is, with a note.

    >>> resolved = default_model()            # builds the cache entry on first use
    >>> resolved.path, resolved.notes
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from typing import Dict, List, Optional

from semantic_mapping import paths
from semantic_mapping.detection.yolo import ModelError

#: file name of the default model (the fp32 export of the shared int8 model) in the cache
DEFAULT_NAME = 'yolov8n-seg-coco-fp32.onnx'
#: ONNX opset of the export (onnxruntime 1.16 and newer read it)
DEFAULT_OPSET = 17
#: manifest format; a manifest of another format or version is treated as absent
MANIFEST_FORMAT = 'semantic_mapping model cache'
MANIFEST_VERSION = 1
#: what to do when the default model cannot be had (appended to every such error)
FIX = ('run `make setup` (or tools/model_cache) where the shared model is, set '
       'SEMANTIC_MAPPING_SHARED to the shared data directory, or name a model explicitly '
       '(~model_path, offline_mapper --model)')


def cache_dir() -> str:
    """The model cache directory: ``$XDG_CACHE_HOME/semantic_mapping/models`` when that
    variable is an absolute path (the XDG rule), else ``~/.cache/semantic_mapping/models``.
    Not created here."""
    base = os.environ.get('XDG_CACHE_HOME', '')
    if not os.path.isabs(base):
        base = os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'semantic_mapping', 'models')


def sha256_file(path: str) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB blocks). Raises OSError."""
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


@dataclasses.dataclass
class ResolvedModel:
    """The model a run uses and how it was found.

    Attributes:
        path: the ONNX file to load (absolute).
        source: the shared int8 model it was exported from ('' when ``path`` was named
            explicitly).
        sha256: hex sha256 of ``path``'s bytes ('' when not checked: an explicit path).
        source_sha256: hex sha256 of ``source`` as recorded in the manifest ('').
        built: whether the export was (re)made by this call.
        seconds: wall time of this call (hashing and, when ``built``, the export), s.
        notes: remarks for the start-up log (rebuilt because stale / corrupt, source missing).
    """

    path: str
    source: str = ''
    sha256: str = ''
    source_sha256: str = ''
    built: bool = False
    seconds: float = 0.0
    notes: List[str] = dataclasses.field(default_factory=list)

    def describe(self) -> str:
        """One line: which model, from what, checked or built."""
        if not self.source:
            return 'model %s (named explicitly)' % self.path
        return ('default model %s: float32 export of %s (sha256 %s of source %s), %s in %.1f s'
                % (self.path, self.source, self.sha256[:12], self.source_sha256[:12],
                   'built' if self.built else 'cache checked', self.seconds))


def manifest_path(model: str) -> str:
    """The manifest beside a cached model: ``<model without .onnx>.json``."""
    return os.path.splitext(model)[0] + '.json'


def read_manifest(model: str) -> Optional[Dict[str, object]]:
    """The manifest of ``model`` (a dict with ``source``, ``source_sha256``, ``sha256``, ...),
    or None when absent, unreadable, not JSON or of another format / version."""
    try:
        with open(manifest_path(model)) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get('format') != MANIFEST_FORMAT \
            or data.get('version') != MANIFEST_VERSION:
        return None
    if not all(isinstance(data.get(k), str) for k in ('source', 'source_sha256', 'sha256')):
        return None
    return data


def _write_json(path: str, data: Dict[str, object]) -> None:
    tmp = '%s.%d.tmp' % (path, os.getpid())
    with open(tmp, 'w') as f:
        json.dump(data, f, indent=1, sort_keys=True)
        f.write('\n')
    os.replace(tmp, path)


def build_export(source: str, dst: str, source_sha256: str = '',
                 opset: int = DEFAULT_OPSET) -> Dict[str, object]:
    """Export the float32 model of the int8 ``source`` to ``dst`` and write its manifest;
    returns the manifest. The export and the manifest are each written to a temporary file and
    renamed into place (export first): a crash leaves no half file, and an export without its
    matching manifest fails the hash check and is rebuilt.

    Raises:
        ModelError: the ``onnx`` package is missing, the source is not a dynamically quantized
            YOLOv8-seg model, or the cache cannot be written (the text says which).
    """
    from semantic_mapping.detection.export import ExportError, dequantize_model

    d = os.path.dirname(os.path.abspath(dst))
    tmp = '%s.%d.tmp' % (dst, os.getpid())
    try:
        os.makedirs(d, exist_ok=True)
        source_sha256 = source_sha256 or sha256_file(source)
        info = dequantize_model(source, tmp, 0, opset=opset)
        sha = sha256_file(tmp)
        os.replace(tmp, dst)
        manifest = {'format': MANIFEST_FORMAT, 'version': MANIFEST_VERSION,
                    'source': os.path.abspath(source), 'source_sha256': source_sha256,
                    'sha256': sha, 'opset': int(opset), 'imgsz': int(info['imgsz']),
                    'convs': int(info['convs']),
                    'made_by': 'semantic_mapping.detection.export.dequantize_model',
                    'created': time.strftime('%Y-%m-%dT%H:%M:%S%z')}
        _write_json(manifest_path(dst), manifest)
        return manifest
    except ImportError as exc:
        raise ModelError('cannot make the default model %s from %s: the onnx package is '
                         'missing (%s); pip install onnx==1.17.0 (requirements.txt), or %s'
                         % (dst, source, exc, FIX))
    except ExportError as exc:
        raise ModelError('cannot make the default model from %s: %s; the source must be a '
                         'dynamically quantized (int8) YOLOv8-seg export such as the shared '
                         'model; or %s' % (source, exc, FIX))
    except OSError as exc:
        raise ModelError('cannot write the default model %s: %s; make %s writable, point '
                         'XDG_CACHE_HOME elsewhere, or %s' % (dst, exc, d, FIX))
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def default_model(source: str = '', cache: str = '', rebuild: bool = False) -> ResolvedModel:
    """The default model: the float32 export of ``source`` (default: the shared int8 model) in
    ``cache`` (default :func:`cache_dir`), checked against its manifest and made or remade
    when missing, stale (the source's sha256 differs) or corrupt (the export's sha256 differs);
    ``rebuild`` remakes it regardless.

    Returns:
        :class:`ResolvedModel` with the export's path and hashes; ``notes`` say what was
        rebuilt and why, or that the source was not there to compare with.

    Raises:
        ModelError: no usable model: the source is missing and the cache holds no intact
            export, or the export cannot be made (the text says what and what to do).
    """
    t0 = time.perf_counter()
    source = os.path.abspath(source or paths.shared_path(*paths.SHARED_MODEL))
    dst = os.path.join(os.path.abspath(cache or cache_dir()), DEFAULT_NAME)
    manifest = read_manifest(dst)
    notes: List[str] = []
    have = os.path.isfile(dst)
    try:
        sha = sha256_file(dst) if have else ''
    except OSError as exc:
        have, sha = False, ''
        notes.append('cannot read the cached default model %s (%s)' % (dst, exc))
    intact = have and manifest is not None and manifest['sha256'] == sha

    if not os.path.isfile(source):
        if intact and not rebuild:
            notes.append('the shared model %s is not there to check the cached export against; '
                         'using %s (made from %s, sha256 %s) as it is'
                         % (source, dst, manifest['source'], str(manifest['source_sha256'])[:12]))
            return ResolvedModel(dst, str(manifest['source']), sha, str(manifest['source_sha256']),
                                 False, time.perf_counter() - t0, notes)
        state = ('missing' if not have else 'without a manifest' if manifest is None
                 else 'to be rebuilt (rebuild requested)' if intact
                 else 'corrupt (sha256 does not match its manifest)')
        why = 'its cached export %s is %s' % (dst, state)
        raise ModelError('default model not available: the shared model %s is missing and %s; %s'
                         % (source, why, FIX))

    try:
        src_sha = sha256_file(source)
    except OSError as exc:
        raise ModelError('cannot read the shared model %s: %s; %s' % (source, exc, FIX))
    if intact and manifest['source_sha256'] == src_sha and not rebuild:
        return ResolvedModel(dst, source, sha, src_sha, False, time.perf_counter() - t0, notes)
    if rebuild:
        reason = 'rebuilt on request'
    elif not have:
        reason = ''
    elif manifest is None:
        reason = 'rebuilt: it had no readable manifest'
    elif manifest['sha256'] != sha:
        reason = 'rebuilt: it was corrupt (sha256 %s, its manifest says %s)' % (
            sha[:12], str(manifest['sha256'])[:12])
    else:
        reason = 'rebuilt: it was stale (made from a source with sha256 %s, now %s)' % (
            str(manifest['source_sha256'])[:12], src_sha[:12])
    made = build_export(source, dst, src_sha)
    if reason:
        notes.append('cached default model %s %s' % (dst, reason))
    return ResolvedModel(dst, source, str(made['sha256']), src_sha, True,
                         time.perf_counter() - t0, notes)


def resolve_model(model_path: str) -> ResolvedModel:
    """The model a run loads: ``model_path`` as given when not empty (not checked here: the
    loader says what is wrong with it), else :func:`default_model`.

    Raises:
        ModelError: ``model_path`` is empty and the default model cannot be had.
    """
    if model_path:
        return ResolvedModel(os.path.abspath(os.path.expanduser(model_path)))
    return default_model()
