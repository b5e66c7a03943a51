"""labelCloud annotations: the "centroid_abs" JSON format, and points inside an oriented box.

labelCloud (https://github.com/ch-sa/labelCloud) writes one JSON file per point cloud::

    {
        "folder": "pointclouds", "filename": "scene.ply", "path": "pointclouds/scene.ply",
        "objects": [
            {"name": "cart",
             "centroid": {"x": .., "y": .., "z": ..},                 # metres
             "dimensions": {"length": .., "width": .., "height": ..}, # metres, full sizes
             "rotations": {"x": .., "y": .., "z": ..}}                # degrees, 0..360
        ]
    }

Box convention (as labelCloud's ``BBox.get_vertices`` builds it): in the box's own frame the
length lies along x, the width along y and the height along z, centred on the centroid; the
box is rotated about its centroid first about x, then about y, then about z (fixed axes,
counter-clockwise), so a box point ``p_local`` is at::

    p_world = Rz(z) @ Ry(y) @ Rx(x) @ p_local + centroid

The rotation matrix ``R = Rz @ Ry @ Rx`` therefore has the box axes (length, width, height
directions) as its columns — the same convention as :class:`semantic_mapping.types.OrientedBox`.
labelCloud's "centroid_rel" format is the same file with rotations in radians (-pi..pi); pass
``radians=True`` for it.

A class list (labelCloud's ``_classes.json``) is read and written by :func:`read_classes` and
:func:`write_classes`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping.types import OrientedBox


def euler_xyz_to_matrix(x: float, y: float, z: float, degrees: bool = True) -> np.ndarray:
    """labelCloud's rotation: ``Rz(z) @ Ry(y) @ Rx(x)`` as a (3, 3) float64 matrix.

    Args:
        x, y, z: rotation angles about the fixed x, y and z axes, applied in that order
            (degrees, or radians with ``degrees=False``).
    """
    if degrees:
        x, y, z = math.radians(x), math.radians(y), math.radians(z)
    cx, sx = math.cos(x), math.sin(x)
    cy, sy = math.cos(y), math.sin(y)
    cz, sz = math.cos(z), math.sin(z)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def matrix_to_euler_xyz(R: np.ndarray, degrees: bool = True) -> Tuple[float, float, float]:
    """Inverse of :func:`euler_xyz_to_matrix`: angles (x, y, z) with ``R = Rz @ Ry @ Rx``.

    Returns degrees in [0, 360) (labelCloud's absolute convention), or radians in (-pi, pi]
    with ``degrees=False``. The y angle comes out in [-90°, 90°] before wrapping; at gimbal
    lock (|y| = 90°) x is set to 0 and z carries the whole remaining rotation.
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    sy = -float(np.clip(R[2, 0], -1.0, 1.0))
    y = math.asin(sy)
    if math.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2) > 1e-9:
        x = math.atan2(R[2, 1], R[2, 2])
        z = math.atan2(R[1, 0], R[0, 0])
    else:
        x = 0.0
        z = math.atan2(-R[0, 1], R[1, 1])
    if not degrees:
        return x, y, z
    return tuple(_wrap_degrees(math.degrees(a)) for a in (x, y, z))  # type: ignore[return-value]


def _wrap_degrees(a: float) -> float:
    a = a % 360.0
    return 0.0 if abs(a - 360.0) < 1e-9 or abs(a) < 1e-9 else a


@dataclasses.dataclass
class LabelBox:
    """One annotated object: a label and an oriented box in the cloud's frame.

    Attributes:
        label: class name (labelCloud's ``name``).
        centroid: (3,) float64, box centre, metres.
        dimensions: (3,) float64, full sizes (length, width, height) in metres along the box's
            x, y, z axes.
        R: (3, 3) float64 rotation; its columns are the box's x (length), y (width) and
            z (height) axes in the cloud's frame.
    """

    label: str
    centroid: np.ndarray
    dimensions: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        self.centroid = np.asarray(self.centroid, dtype=np.float64).reshape(3)
        self.dimensions = np.asarray(self.dimensions, dtype=np.float64).reshape(3)
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)

    @classmethod
    def from_euler(cls, label: str, centroid: Sequence[float], dimensions: Sequence[float],
                   rotations: Sequence[float], degrees: bool = True) -> 'LabelBox':
        """A box from labelCloud's fields: ``rotations`` = (x, y, z) angles (degrees)."""
        return cls(label, np.asarray(centroid, dtype=np.float64),
                   np.asarray(dimensions, dtype=np.float64),
                   euler_xyz_to_matrix(*[float(a) for a in rotations], degrees=degrees))

    @classmethod
    def from_oriented_box(cls, label: str, box: OrientedBox) -> 'LabelBox':
        """A box from an :class:`~semantic_mapping.types.OrientedBox` (``extent`` = dimensions).

        A reflection (det R = -1, as some fitting code returns) is made a proper rotation by
        flipping the third axis, which describes the same box.
        """
        R = np.array(box.R, dtype=np.float64).reshape(3, 3)
        if np.linalg.det(R) < 0.0:
            R[:, 2] = -R[:, 2]
        return cls(label, np.array(box.center, dtype=np.float64), np.array(box.extent, dtype=np.float64), R)

    def rotations(self, degrees: bool = True) -> Tuple[float, float, float]:
        """labelCloud's (x, y, z) angles of ``R`` (degrees in [0, 360) by default)."""
        return matrix_to_euler_xyz(self.R, degrees=degrees)

    def oriented_box(self) -> OrientedBox:
        """The same box as an :class:`~semantic_mapping.types.OrientedBox`."""
        return OrientedBox(self.centroid.copy(), self.R.copy(), self.dimensions.copy())

    def vertices(self) -> np.ndarray:
        """(8, 3) float64 corners, metres, in labelCloud's order (bottom face 0-3, top 4-7:
        left back, left front, right front, right back)."""
        half = 0.5 * self.dimensions
        signs = np.array([[-1, -1, -1], [-1, 1, -1], [1, 1, -1], [1, -1, -1],
                          [-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1]], dtype=np.float64)
        return (signs * half) @ self.R.T + self.centroid

    def volume(self) -> float:
        """Box volume, cubic metres."""
        return float(np.prod(self.dimensions))


@dataclasses.dataclass
class LabelFile:
    """A whole labelCloud label file: the point cloud it refers to and its boxes."""

    boxes: List[LabelBox]
    folder: str = ''
    filename: str = ''
    path: str = ''


class LabelFormatError(ValueError):
    """A labelCloud file that cannot be read (says which file and what is wrong)."""


def _xyz(d: Any, keys: Sequence[str], where: str) -> List[float]:
    if not isinstance(d, dict):
        raise LabelFormatError('%s: expected an object with keys %s, got %r' % (where, list(keys), d))
    try:
        values = [float(d[k]) for k in keys]
    except KeyError as e:
        raise LabelFormatError('%s: missing key %s (expected %s)' % (where, e, list(keys))) from None
    except (TypeError, ValueError):
        raise LabelFormatError('%s: values must be numbers, got %r' % (where, d)) from None
    if not all(math.isfinite(v) for v in values):
        raise LabelFormatError('%s: values must be finite, got %r' % (where, d))
    return values


def parse_labels(data: Dict[str, Any], radians: bool = False, source: str = '<json>') -> LabelFile:
    """Parse a loaded labelCloud JSON document (see the module docstring).

    Raises:
        LabelFormatError: a missing key, a non-number, a non-positive dimension.
    """
    if not isinstance(data, dict) or not isinstance(data.get('objects'), list):
        raise LabelFormatError('%s: not a labelCloud label file (no "objects" list); '
                               'export the labels in the "centroid_abs" format' % source)
    boxes = []
    for i, obj in enumerate(data['objects']):
        where = '%s: objects[%d]' % (source, i)
        if not isinstance(obj, dict) or not isinstance(obj.get('name'), str):
            raise LabelFormatError('%s: needs a string "name"' % where)
        centroid = _xyz(obj.get('centroid'), ('x', 'y', 'z'), where + '.centroid')
        dims = _xyz(obj.get('dimensions'), ('length', 'width', 'height'), where + '.dimensions')
        rot = _xyz(obj.get('rotations', {'x': 0, 'y': 0, 'z': 0}), ('x', 'y', 'z'),
                   where + '.rotations')
        if min(dims) <= 0.0:
            raise LabelFormatError('%s.dimensions: sizes must be > 0 metres, got %r' % (where, dims))
        boxes.append(LabelBox.from_euler(obj['name'], centroid, dims, rot, degrees=not radians))
    return LabelFile(boxes, str(data.get('folder', '')), str(data.get('filename', '')),
                     str(data.get('path', '')))


def read_labels(path: str, radians: bool = False) -> LabelFile:
    """Read a labelCloud label file ("centroid_abs": rotations in degrees; ``radians=True``
    for "centroid_rel").

    Raises:
        LabelFormatError: unreadable JSON or a malformed object (message names the file).
        OSError: the file cannot be opened.
    """
    with open(path, 'r', encoding='utf-8') as f:
        try:
            data = json.load(f)
        except ValueError as e:
            raise LabelFormatError('%s: not valid JSON (%s)' % (path, e)) from None
    return parse_labels(data, radians=radians, source=path)


def labels_to_dict(boxes: Sequence[LabelBox], pointcloud_path: str = '', radians: bool = False,
                   decimals: Optional[int] = 8) -> Dict[str, Any]:
    """The labelCloud JSON document for ``boxes`` (key order and layout as labelCloud's export).

    Args:
        boxes: the annotated boxes.
        pointcloud_path: the cloud these labels belong to (fills folder / filename / path).
        radians: write "centroid_rel" rotations (radians, -pi..pi) instead of degrees 0..360.
        decimals: round numbers to this many decimals (labelCloud's default 8); None keeps all.
    """
    def r(v: float) -> float:
        return float(round(float(v), decimals)) if decimals is not None else float(v)

    objects = []
    for b in boxes:
        if radians:
            rot = b.rotations(degrees=False)
        else:
            rot = tuple(_wrap_degrees(r(a)) for a in b.rotations(degrees=True))
        objects.append({
            'name': b.label,
            'centroid': {k: r(v) for k, v in zip(('x', 'y', 'z'), b.centroid)},
            'dimensions': {k: r(v) for k, v in zip(('length', 'width', 'height'), b.dimensions)},
            'rotations': {k: r(v) for k, v in zip(('x', 'y', 'z'), rot)},
        })
    folder = os.path.basename(os.path.dirname(pointcloud_path)) if pointcloud_path else ''
    return {'folder': folder, 'filename': os.path.basename(pointcloud_path),
            'path': pointcloud_path, 'objects': objects}


def write_labels(path: str, boxes: Sequence[LabelBox], pointcloud_path: str = '',
                 radians: bool = False, decimals: Optional[int] = 8) -> None:
    """Write ``boxes`` as a labelCloud label file (tab-indented JSON, like labelCloud).

    Creates the parent directory; see :func:`labels_to_dict` for the arguments.
    """
    doc = labels_to_dict(boxes, pointcloud_path, radians=radians, decimals=decimals)
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent='\t')
        f.write('\n')


def read_classes(path: str) -> List[str]:
    """Class names of a labelCloud ``_classes.json``, ordered by their ``id``."""
    with open(path, 'r', encoding='utf-8') as f:
        data = json.load(f)
    classes = data.get('classes') if isinstance(data, dict) else None
    if not isinstance(classes, list):
        raise LabelFormatError('%s: no "classes" list' % path)
    try:
        return [str(c['name']) for c in sorted(classes, key=lambda c: int(c['id']))]
    except (KeyError, TypeError, ValueError):
        raise LabelFormatError('%s: each class needs "name" and integer "id"' % path) from None


def write_classes(path: str, names: Sequence[str], colors: Optional[Sequence[str]] = None) -> None:
    """Write a labelCloud ``_classes.json`` (object detection, "centroid_abs") for ``names``.

    ``names[i]`` gets id ``i``; ``colors`` are '#rrggbb' strings (a fixed palette if omitted).
    """
    palette = ['#9da2ab', '#f156ff', '#f57900', '#73d216', '#3465a4', '#cc0000', '#edd400',
               '#75507b', '#c17d11', '#06989a']
    classes = []
    for i, name in enumerate(names):
        color = colors[i] if colors is not None else palette[i % len(palette)]
        classes.append({'name': str(name), 'id': i, 'color': color})
    doc = {'classes': classes, 'default': 0, 'type': 'object_detection', 'format': 'centroid_abs',
           'created_with': {'name': 'semantic_mapping', 'version': '0.1.0'}}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=4)
        f.write('\n')


def points_in_box(points: np.ndarray, box: LabelBox, margin: float = 0.0) -> np.ndarray:
    """Which points lie inside an oriented box (faces included).

    Args:
        points: (N, 3) float, metres, in the box's frame.
        box: the box (anything with ``centroid`` or ``center``, ``R`` and ``dimensions`` or
            ``extent``: a :class:`LabelBox` or an :class:`~semantic_mapping.types.OrientedBox`).
        margin: metres added to every half size (negative shrinks the box).

    Returns:
        (N,) bool mask; non-finite points are outside.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    center = getattr(box, 'centroid', None)
    if center is None:
        center = box.center
    dims = getattr(box, 'dimensions', None)
    if dims is None:
        dims = box.extent
    R = np.asarray(box.R, dtype=np.float64).reshape(3, 3)
    half = 0.5 * np.asarray(dims, dtype=np.float64).reshape(3) + float(margin)
    local = (pts - np.asarray(center, dtype=np.float64).reshape(3)) @ R
    with np.errstate(invalid='ignore'):
        return np.all(np.abs(local) <= half, axis=1)
