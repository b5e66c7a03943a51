"""Save and load the object map as plain files (no pickle).

A map is a directory::

    <map>/objects.json        format, version, frame_id, next_id, and one entry per object
    <map>/object_<id>.ply     the object's cloud: binary little-endian PLY, float x, y, z (metres)

Each ``objects.json`` entry has: ``id``, ``label``, ``class_id``, ``score``, ``centroid`` [3],
``box`` {``center`` [3], ``R`` [[3]x3] (columns = box axes), ``extent`` [3]}, ``n_detections``,
``first_seen`` / ``last_seen`` (seconds), ``stamps``, ``confirmed``, ``dynamic``, ``label_votes``
{label: {``count``, ``max_score``, ``total_score``, ``class_id``}}, ``track_ids``, ``track_id``,
``apart`` (IDs of the objects it was seen beside as a separate detection in one frame, never
fused with it; optional: maps saved before it load with none), ``evidence`` (change detection's
:class:`~semantic_mapping.world.change.Evidence`: ``through``, ``since``, ``last``, ``reseen``;
written only when it holds something, optional), ``n_points`` and ``cloud`` (the
PLY file name). Floats are written with full precision, so a
round trip is exact.

Writes are atomic: :func:`save_map` writes a complete new directory beside the target, then
swaps it in with renames; a crash at any point leaves either the old or the new map, and
:func:`load_map` finishes an interrupted swap. Entries of the target directory that are not
part of a map (e.g. other maps saved in sub-directories) are kept.

API (stable; the evaluation reads maps through it)::

    save_map(path, objects, frame_id='map', next_id=0)   # objects: List[MappedObject]
    resolve_map_path(map_dir, path, allow_outside=False) -> str  # confinement to map_dir
    load_map(path) -> List[MappedObject]                 # .id .label .score .points .box ...
    read_map(path) -> SavedMap(objects, frame_id, next_id)

Errors raise :class:`MapFormatError` (a ValueError) naming the file and what is wrong.
Loading parses JSON and PLY only: nothing in a map file is imported, unpickled or evaluated
(labels and other strings stay data), and cloud file names must be ``object_<id>.ply`` inside
the map directory.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from semantic_mapping.types import OrientedBox
from semantic_mapping.world.change import Evidence
from semantic_mapping.world.objects import LabelVote, MappedObject

FORMAT = 'semantic_mapping/world_map'
VERSION = 1
INDEX = 'objects.json'
_PLY_RE = re.compile(r'^object_\d+\.ply$')


class MapFormatError(ValueError):
    """A saved map is missing, unreadable or malformed; the text says which file and why."""


class MapPathError(ValueError):
    """A save/load path is not allowed (outside the map directory) or not a valid path."""


def resolve_map_path(map_dir: str, path: str, allow_outside: bool = False) -> str:
    """The absolute, symlink-free location of the map ``path`` names.

    Args:
        map_dir: the directory maps are kept in (resolved here too); '' = none configured.
        path: relative to ``map_dir`` ('' = ``map_dir`` itself) or absolute.
        allow_outside: False: the resolved path must be ``map_dir`` or lie inside it, so
            ``..``, absolute paths elsewhere and symlinks that lead out are refused;
            True: any path (relative ones still resolve against ``map_dir``).

    Raises:
        MapPathError: no ``map_dir`` (and not ``allow_outside`` with an absolute path), a path
            with a NUL byte, or one that resolves outside ``map_dir``; the text says what to do.
    """
    if not isinstance(path, str):
        raise MapPathError('the map path must be a string, got %s' % type(path).__name__)
    if '\0' in path or '\0' in (map_dir or ''):
        raise MapPathError('the map path %r contains a NUL byte' % path)
    root = os.path.realpath(os.path.expanduser(map_dir)) if map_dir else ''
    if not root:
        if allow_outside and os.path.isabs(path):
            return os.path.realpath(path)
        raise MapPathError("no map_dir is configured; set the world node's map_dir parameter "
                           '(launch arg map_dir) to the directory maps are kept in')
    full = os.path.realpath(os.path.join(root, path)) if path else root
    if allow_outside:
        return full
    try:
        inside = os.path.commonpath([full, root]) == root
    except ValueError:
        inside = False
    if not inside:
        raise MapPathError('path %r is outside ~map_dir (%s, after resolving "..", absolute '
                           'paths and symlinks); give a directory inside it (relative paths '
                           'are relative to it, empty = ~map_dir itself), or set '
                           'allow_paths_outside_map_dir: true' % (path, root))
    return full


@dataclasses.dataclass
class SavedMap:
    """A map as read from disk (:func:`read_map`).

    Attributes:
        objects: the saved objects (points (N, 3) float32 metres in ``frame_id``, read-only).
        frame_id: the frame the map was saved in.
        next_id: the saved map's next free object ID (greater than every saved ID).
    """

    objects: List[MappedObject]
    frame_id: str = 'map'
    next_id: int = 0


# ---------------------------------------------------------------------------------------- PLY

def write_ply(path: str, points: np.ndarray) -> None:
    """Write (N, 3) points as a binary little-endian PLY with float x, y, z (float32)."""
    pts = np.ascontiguousarray(points, dtype='<f4').reshape(-1, 3)
    header = ('ply\nformat binary_little_endian 1.0\ncomment semantic_mapping object cloud\n'
              'element vertex %d\nproperty float x\nproperty float y\nproperty float z\n'
              'end_header\n' % pts.shape[0]).encode('ascii')
    with open(path, 'wb') as f:
        f.write(header)
        f.write(pts.tobytes())
        f.flush()
        os.fsync(f.fileno())


_PLY_TYPES = {'float': 'f4', 'float32': 'f4', 'double': 'f8', 'float64': 'f8',
              'char': 'i1', 'int8': 'i1', 'uchar': 'u1', 'uint8': 'u1', 'short': 'i2',
              'int16': 'i2', 'ushort': 'u2', 'uint16': 'u2', 'int': 'i4', 'int32': 'i4',
              'uint': 'u4', 'uint32': 'u4'}


def read_ply(path: str) -> np.ndarray:
    """Read the vertex x, y, z of a PLY (binary little/big endian or ascii) as (N, 3) float32.

    Raises:
        MapFormatError: missing file, not a PLY, no x/y/z, truncated data, faces or lists.
    """
    try:
        with open(path, 'rb') as f:
            data = f.read()
    except OSError as exc:
        raise MapFormatError('cannot read %s: %s' % (path, exc.strerror or exc))
    end = data.find(b'end_header')
    if not data.startswith(b'ply') or end < 0:
        raise MapFormatError('%s is not a PLY file (no "ply" ... "end_header" header)' % path)
    nl = data.find(b'\n', end)
    header = data[:end].decode('ascii', 'replace').splitlines()
    body = data[nl + 1:] if nl >= 0 else b''
    fmt, n, props, in_vertex = None, None, [], False
    for line in header:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == 'format' and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] == 'element' and len(parts) == 3:
            in_vertex = parts[1] == 'vertex'
            if in_vertex:
                n = int(parts[2]) if parts[2].isdigit() else None
            elif int(parts[2]) if parts[2].isdigit() else 1:
                raise MapFormatError('%s has a %r element; only vertices are supported'
                                     % (path, parts[1]))
        elif parts[0] == 'property' and in_vertex:
            if len(parts) != 3 or parts[1] not in _PLY_TYPES:
                raise MapFormatError('%s: unsupported vertex property %r' % (path, line))
            props.append((parts[2], _PLY_TYPES[parts[1]]))
    names = [p[0] for p in props]
    if n is None or any(c not in names for c in 'xyz'):
        raise MapFormatError('%s: needs an "element vertex N" with x, y, z properties' % path)
    if fmt == 'ascii':
        try:
            table = np.array(body.decode('ascii').split()[:n * len(props)], dtype=np.float64)
            table = table.reshape(n, len(props))
        except (ValueError, UnicodeDecodeError):
            raise MapFormatError('%s: ascii vertex data is truncated or not numeric' % path)
        pts = table[:, [names.index(c) for c in 'xyz']]
    elif fmt in ('binary_little_endian', 'binary_big_endian'):
        e = '<' if fmt == 'binary_little_endian' else '>'
        dtype = np.dtype([(name, e + t) for name, t in props])
        if len(body) < n * dtype.itemsize:
            raise MapFormatError('%s is truncated: %d bytes of vertex data for %d vertices of %d '
                                 'bytes' % (path, len(body), n, dtype.itemsize))
        rec = np.frombuffer(body, dtype=dtype, count=n)
        pts = np.stack([rec['x'], rec['y'], rec['z']], axis=1) if n else np.zeros((0, 3))
    else:
        raise MapFormatError('%s: unsupported PLY format %r' % (path, fmt))
    return np.ascontiguousarray(pts, dtype=np.float32).reshape(-1, 3)


# --------------------------------------------------------------------------------------- JSON

def _floats(v: np.ndarray) -> List[Any]:
    """An array as nested lists of Python floats (for JSON)."""
    return np.asarray(v, dtype=np.float64).tolist()


def _entry(o: MappedObject) -> Dict[str, Any]:
    """The ``objects.json`` entry of one object (its cloud goes to ``object_<id>.ply``)."""
    entry = {
        'id': int(o.id), 'label': o.label, 'class_id': int(o.class_id), 'score': float(o.score),
        'centroid': _floats(o.centroid),
        'box': {'center': _floats(o.box.center), 'R': _floats(o.box.R),
                'extent': _floats(o.box.extent)},
        'n_detections': int(o.n_detections), 'first_seen': float(o.first_seen),
        'last_seen': float(o.last_seen), 'stamps': [float(s) for s in o.stamps],
        'confirmed': bool(o.confirmed), 'dynamic': bool(o.dynamic),
        'label_votes': {k: {'count': int(v.count), 'max_score': float(v.max_score),
                            'total_score': float(v.total_score), 'class_id': int(v.class_id)}
                        for k, v in o.votes.items()},
        'track_ids': [int(t) for t in o.track_ids], 'track_id': int(o.track_id),
        'apart': sorted(int(i) for i in o.apart),
        'n_points': int(np.asarray(o.points).reshape(-1, 3).shape[0]),
        'cloud': 'object_%d.ply' % int(o.id),
    }
    # change detection's hook: the evidence, only when there is some (maps without stay as
    # they were)
    if o.change_evidence is not None and not o.change_evidence.empty():
        entry['evidence'] = o.change_evidence.to_dict()
    return entry


def _evidence(d: Dict[str, Any], where: str) -> Any:
    """The optional ``evidence`` of an entry as an Evidence (None when absent)."""
    if 'evidence' not in d:
        return None
    e = _get(d, 'evidence', dict, where)
    try:
        return Evidence.from_dict(e)
    except (KeyError, TypeError, ValueError) as exc:
        raise MapFormatError('%s: bad evidence %r (%s)' % (where, e, exc))


def _get(d: Dict[str, Any], key: str, kind: Any, where: str) -> Any:
    """``d[key]`` checked to be of ``kind`` (int and float: finite numbers, bools refused),
    else MapFormatError naming ``where``."""
    if key not in d:
        raise MapFormatError('%s: missing field %r' % (where, key))
    v = d[key]
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise MapFormatError('%s: %r must be a finite number, got %r' % (where, key, v))
        return float(v)
    if kind is int and (isinstance(v, bool) or not isinstance(v, int)):
        raise MapFormatError('%s: %r must be an integer, got %r' % (where, key, v))
    if kind not in (int, float) and not isinstance(v, kind):
        raise MapFormatError('%s: %r has the wrong type (%s)' % (where, key, type(v).__name__))
    return v


def _array(v: Any, shape: tuple, where: str) -> np.ndarray:
    """``v`` as a finite float64 array of ``shape``, else MapFormatError naming ``where``."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise MapFormatError('%s must be numbers of shape %s' % (where, shape))
    if a.shape != shape or not np.isfinite(a).all():
        raise MapFormatError('%s must be finite numbers of shape %s, got %r' % (where, shape, v))
    return a


def _numbers(v: List[Any], kind: Any, where: str) -> List[Any]:
    """Every element of the list ``v`` as ``kind`` (int or finite float), else MapFormatError."""
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)) \
                or (kind is int and not isinstance(x, int)) or not math.isfinite(x):
            raise MapFormatError('%s must hold only %s, got %r' % (
                where, 'integers' if kind is int else 'finite numbers', x))
        out.append(kind(x))
    return out


def _object(d: Any, root: str, index: str) -> MappedObject:
    """One ``objects.json`` entry ``d`` and its cloud from directory ``root`` as a
    MappedObject, checked (MapFormatError naming the ``index`` file otherwise)."""
    if not isinstance(d, dict):
        raise MapFormatError('%s: every object must be a mapping' % index)
    oid = _get(d, 'id', int, index)
    where = '%s object %d' % (index, oid)
    if oid <= 0:
        raise MapFormatError('%s: id must be positive' % where)
    box = _get(d, 'box', dict, where)
    votes = {}
    for k, v in _get(d, 'label_votes', dict, where).items():
        w = '%s label_votes[%r]' % (where, k)
        if not isinstance(v, dict):
            raise MapFormatError('%s must be a mapping' % w)
        votes[str(k)] = LabelVote(count=_get(v, 'count', int, w),
                                  max_score=_get(v, 'max_score', float, w),
                                  total_score=_get(v, 'total_score', float, w),
                                  class_id=_get(v, 'class_id', int, w))
    cloud = _get(d, 'cloud', str, where)
    if os.path.basename(cloud) != cloud or not _PLY_RE.match(cloud):
        raise MapFormatError('%s: cloud must be a file name object_<id>.ply in the map '
                             'directory, got %r' % (where, cloud))
    points = read_ply(os.path.join(root, cloud))
    if not np.isfinite(points).all():
        raise MapFormatError('%s: %s has non-finite (NaN or infinite) coordinates'
                             % (where, cloud))
    n_points = _get(d, 'n_points', int, where)
    if points.shape[0] != n_points:
        raise MapFormatError('%s: %s has %d points, objects.json says %d (the map is '
                             'inconsistent)' % (where, cloud, points.shape[0], n_points))
    points.flags.writeable = False
    apart = set(_numbers(_get(d, 'apart', list, where), int, where + ' apart')) \
        if 'apart' in d else set()
    return MappedObject(
        id=oid, points=points, centroid=_array(_get(d, 'centroid', list, where), (3,),
                                               where + ' centroid'),
        box=OrientedBox(center=_array(box.get('center'), (3,), where + ' box.center'),
                        R=_array(box.get('R'), (3, 3), where + ' box.R'),
                        extent=_array(box.get('extent'), (3,), where + ' box.extent')),
        votes=votes, label=_get(d, 'label', str, where), class_id=_get(d, 'class_id', int, where),
        score=_get(d, 'score', float, where),
        track_ids=_numbers(_get(d, 'track_ids', list, where), int, where + ' track_ids'),
        track_id=_get(d, 'track_id', int, where), first_seen=_get(d, 'first_seen', float, where),
        last_seen=_get(d, 'last_seen', float, where),
        n_detections=_get(d, 'n_detections', int, where),
        stamps=_numbers(_get(d, 'stamps', list, where), float, where + ' stamps'),
        confirmed=_get(d, 'confirmed', bool, where), dynamic=_get(d, 'dynamic', bool, where),
        apart=apart, change_evidence=_evidence(d, where))


# ------------------------------------------------------------------------------ atomic swapping

def staging_paths(path: str) -> Tuple[str, str]:
    """The two hidden siblings of map directory ``path`` that a save swaps through:
    (``.<name>.saving``, the new map being written; ``.<name>.old``, the previous map while
    the new one is moved in), absolute."""
    parent, name = os.path.split(os.path.abspath(path).rstrip(os.sep))
    return (os.path.join(parent, '.%s.saving' % name), os.path.join(parent, '.%s.old' % name))


#: The former private name of :func:`staging_paths` (test/rostest/test_faults.py uses it).
_siblings = staging_paths


def _is_map_entry(name: str) -> bool:
    """True for the names a map directory's own files have (objects.json, object_<id>.ply)."""
    return name == INDEX or bool(_PLY_RE.match(name))


def _move_foreign(src: str, dst: str) -> None:
    """Move the entries of ``src`` that are not map files into ``dst``."""
    for name in sorted(os.listdir(src)):
        if not _is_map_entry(name) and not os.path.exists(os.path.join(dst, name)):
            os.rename(os.path.join(src, name), os.path.join(dst, name))


def recover(path: str) -> None:
    """Finish a swap that a crash interrupted (called by save_map and read_map)."""
    path = os.path.abspath(path)
    tmp, old = staging_paths(path)
    if os.path.isdir(old):
        if not os.path.exists(path) and os.path.isfile(os.path.join(tmp, INDEX)):
            os.rename(tmp, path)              # crashed between the two renames: new map wins
        if not os.path.exists(path):
            os.rename(old, path)              # nothing new to install: the old map comes back
        else:
            _move_foreign(old, path)
            shutil.rmtree(old, ignore_errors=True)
    if os.path.isdir(tmp):
        shutil.rmtree(tmp, ignore_errors=True)  # an unfinished save: discard it


def map_exists(path: str) -> bool:
    """True when ``path`` holds a map (an ``objects.json``), after finishing a swap that a
    crash interrupted (a save killed between its two renames leaves no ``path`` at all, only
    its siblings, until :func:`recover` puts the old or the new map back)."""
    path = os.path.abspath(path).rstrip(os.sep)
    try:
        recover(path)
    except OSError:
        pass  # read-only location: look at what is there
    return os.path.isfile(os.path.join(path, INDEX))


def save_map(path: str, objects: Sequence[MappedObject], frame_id: str = 'map',
             next_id: int = 0) -> str:
    """Write ``objects`` as a map directory at ``path`` (created or atomically replaced).

    Args:
        path: the map directory; its parent must exist and be writable.
        objects: the objects to save (e.g. ``WorldModel.objects()``).
        frame_id: the map's frame.
        next_id: the next free ID, so that IDs never repeat after a load.

    Returns:
        The absolute path written.

    Raises:
        OSError: the directory cannot be written (the previous map, if any, is intact).
    """
    path = os.path.abspath(path).rstrip(os.sep)
    if os.path.exists(path) and not os.path.isdir(path):
        raise NotADirectoryError('%s exists and is not a directory' % path)
    recover(path)
    tmp, old = staging_paths(path)
    os.makedirs(tmp)
    try:
        entries = []
        for o in sorted(objects, key=lambda o: o.id):
            write_ply(os.path.join(tmp, 'object_%d.ply' % int(o.id)), o.points)
            entries.append(_entry(o))
        top = max([int(next_id) - 1] + [int(o.id) for o in objects] + [0])
        doc = {'format': FORMAT, 'version': VERSION, 'frame_id': frame_id,
               'next_id': top + 1, 'objects': entries}
        part = os.path.join(tmp, INDEX + '.part')   # the index appears complete or not at all
        with open(part, 'w', encoding='utf-8') as f:
            json.dump(doc, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(part, os.path.join(tmp, INDEX))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if os.path.isdir(path):
        os.rename(path, old)
        os.rename(tmp, path)
        _move_foreign(old, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, path)
    try:  # make the renames durable
        fd = os.open(os.path.dirname(path), os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass
    return path


def read_map(path: str) -> SavedMap:
    """Read a map directory written by :func:`save_map`.

    Raises:
        MapFormatError: no map there, or a missing, truncated or malformed file (nothing is
            returned partially).
    """
    path = os.path.abspath(path).rstrip(os.sep)
    try:
        recover(path)
    except OSError:
        pass  # read-only location: read what is there
    index = os.path.join(path, INDEX)
    if not os.path.isfile(index):
        raise MapFormatError('no map at %s (%s not found); save one with save_map first'
                             % (path, INDEX))
    try:
        with open(index, 'r', encoding='utf-8') as f:
            doc = json.load(f)
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError('cannot read %s: %s' % (index, exc))
    except ValueError as exc:
        raise MapFormatError('%s is not valid JSON (%s); the file is corrupted' % (index, exc))
    except RecursionError:
        raise MapFormatError('%s nests too deeply to be a map; the file is corrupted' % index)
    if not isinstance(doc, dict) or doc.get('format') != FORMAT:
        raise MapFormatError('%s is not a semantic_mapping map (format %r expected)'
                             % (index, FORMAT))
    if doc.get('version') != VERSION:
        raise MapFormatError('%s has version %r; this code reads version %d'
                             % (index, doc.get('version'), VERSION))
    items = _get(doc, 'objects', list, index)
    try:
        objects = [_object(d, path, index) for d in items]
    except MapFormatError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, OverflowError) as exc:
        raise MapFormatError('%s has a malformed object entry (%s: %s); the file is corrupted'
                             % (index, type(exc).__name__, exc))
    ids = [o.id for o in objects]
    if len(set(ids)) != len(ids):
        raise MapFormatError('%s: object IDs are not unique' % index)
    frame_id = _get(doc, 'frame_id', str, index)
    next_id = _get(doc, 'next_id', int, index)
    for o in objects:
        o.frame_id = frame_id
    return SavedMap(objects=objects, frame_id=frame_id, next_id=next_id)


def load_map(path: str) -> List[MappedObject]:
    """The objects of the map directory at ``path`` (see :func:`read_map`)."""
    return read_map(path).objects
