"""RViz output of the world map: box edges and labels (MarkerArray), a class-coloured cloud.

Colours come from the label (:func:`semantic_mapping.colours.class_colour`: a fixed palette
indexed by a CRC32 of the name), so a class keeps its colour across runs, nodes and pictures.
"""

from __future__ import annotations

from typing import Iterable, List, Sequence, Tuple

import numpy as np
import rospy
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from semantic_mapping.colours import class_colour
from semantic_mapping.types import ObjectRecord, OrientedBox
from semantic_mapping.world.prior import box_corners

BOX_NS = 'boxes'
LABEL_NS = 'labels'
#: namespace of the boxes of objects that change detection removed
REMOVED_NS = 'removed'
#: their colour (red)
REMOVED_RGB = np.array([230, 30, 30])

# the 12 edges of a box as pairs of corner indices; corner i has sign bits (x, y, z) of i
# (the order of semantic_mapping.world.prior.box_corners)
_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7],
                   [0, 4], [1, 5], [2, 6], [3, 7]])


def box_edges(box: OrientedBox) -> np.ndarray:
    """(24, 3) float64 end points of the 12 edges (a LINE_LIST), metres."""
    return box_corners(box)[_EDGES.reshape(-1)]


def _rgba(rgb: np.ndarray, alpha: float) -> ColorRGBA:
    r, g, b = (float(v) / 255.0 for v in rgb)
    return ColorRGBA(r, g, b, float(alpha))


def object_markers(objects: Sequence[ObjectRecord], header: Header,
                   text_size: float = 0.1, line_width: float = 0.01) -> List[Marker]:
    """For each object, its box edges (ns ``boxes``) and a text label ``"chair #12 0.83"``
    above the box (ns ``labels``), both with marker id = object id. Unconfirmed objects are
    drawn translucent."""
    out = []
    identity = Quaternion(0.0, 0.0, 0.0, 1.0)
    for o in objects:
        colour = _rgba(class_colour(o.label), 1.0 if o.confirmed else 0.4)
        edges = box_edges(o.box)
        m = Marker(header=header, ns=BOX_NS, id=int(o.id), type=Marker.LINE_LIST,
                   action=Marker.ADD)
        m.pose.orientation = identity
        m.scale = Vector3(line_width, 0.0, 0.0)
        m.color = colour
        m.points = [Point(*p) for p in edges.tolist()]
        out.append(m)
        top = float(edges[:, 2].max()) + text_size
        t = Marker(header=header, ns=LABEL_NS, id=int(o.id), type=Marker.TEXT_VIEW_FACING,
                   action=Marker.ADD)
        t.pose = Pose(Point(float(o.box.center[0]), float(o.box.center[1]), top), identity)
        t.scale = Vector3(0.0, 0.0, text_size)
        t.color = colour
        t.text = '%s #%d %.2f' % (o.label, o.id, o.score)
        out.append(t)
    return out


def deletion_markers(ids: Iterable[int], header: Header) -> List[Marker]:
    """DELETE markers (both namespaces) for objects that left the map."""
    out = []
    for oid in ids:
        for ns in (BOX_NS, LABEL_NS):
            m = Marker(header=header, ns=ns, id=int(oid), action=Marker.DELETE)
            m.pose.orientation.w = 1.0
            out.append(m)
    return out


def removed_markers(objects: Sequence[ObjectRecord], header: Header, lifetime: float,
                    text_size: float = 0.1, line_width: float = 0.02) -> List[Marker]:
    """For each object change detection removed: its box edges in red and a text
    ``"removed chair #12"`` (ns ``removed``, marker ids 2 x id and 2 x id + 1), shown for
    ``lifetime`` seconds (RViz drops them then)."""
    out = []
    identity = Quaternion(0.0, 0.0, 0.0, 1.0)
    colour = _rgba(REMOVED_RGB, 1.0)
    life = rospy.Duration.from_sec(float(lifetime))
    for o in objects:
        edges = box_edges(o.box)
        m = Marker(header=header, ns=REMOVED_NS, id=2 * int(o.id), type=Marker.LINE_LIST,
                   action=Marker.ADD, lifetime=life)
        m.pose.orientation = identity
        m.scale = Vector3(line_width, 0.0, 0.0)
        m.color = colour
        m.points = [Point(*p) for p in edges.tolist()]
        t = Marker(header=header, ns=REMOVED_NS, id=2 * int(o.id) + 1,
                   type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, lifetime=life)
        t.pose = Pose(Point(float(o.box.center[0]), float(o.box.center[1]),
                            float(edges[:, 2].max()) + text_size), identity)
        t.scale = Vector3(0.0, 0.0, text_size)
        t.color = colour
        t.text = 'removed %s #%d' % (o.label, o.id)
        out += [m, t]
    return out


def marker_array(objects: Sequence[ObjectRecord], removed: Iterable[int], header: Header,
                 text_size: float = 0.1) -> MarkerArray:
    """One MarkerArray for RViz: DELETE markers for the IDs in ``removed`` first, then the box and
    label markers of ``objects`` (:func:`object_markers`; label height ``text_size`` metres), all
    with ``header``."""
    return MarkerArray(markers=deletion_markers(removed, header)
                       + object_markers(objects, header, text_size))


def coloured_points(objects: Sequence[ObjectRecord],
                    confirmed_only: bool = True) -> Tuple[np.ndarray, np.ndarray]:
    """All points of the (confirmed) objects and their class colours.

    Returns:
        points (N, 3) float32 metres, rgb (N, 3) uint8.
    """
    chosen = [o for o in objects if (o.confirmed or not confirmed_only) and len(o.points)]
    if not chosen:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    points = np.concatenate([np.asarray(o.points, dtype=np.float32) for o in chosen])
    counts = [len(o.points) for o in chosen]
    colours = np.stack([class_colour(o.label) for o in chosen])
    return points, np.repeat(colours, counts, axis=0)

