"""RViz output of the world map: box edges, labels, deletions, class-coloured points."""

import numpy as np

from semantic_mapping.geometry import quaternion_to_rotation
from semantic_mapping.ros import markers
from semantic_mapping.ros.conversions import make_header
from semantic_mapping.types import ObjectRecord, OrientedBox
from visualization_msgs.msg import Marker


def record(oid, label, confirmed=True, n=10):
    R = quaternion_to_rotation(0.0, 0.0, np.sin(0.3), np.cos(0.3))
    pts = np.random.default_rng(oid).uniform(-0.2, 0.2, (n, 3)).astype(np.float32)
    return ObjectRecord(label=label, class_id=1, score=0.834, points=pts, centroid=np.zeros(3),
                        box=OrientedBox(np.array([1.0, 2.0, 0.5]), R, np.array([0.4, 0.6, 1.0])),
                        id=oid, confirmed=confirmed)


def test_box_edges_are_the_twelve_edges():
    box = record(1, 'chair').box
    corners = markers.box_corners(box)
    local = (corners - box.center) @ box.R
    np.testing.assert_allclose(np.abs(local), np.tile(box.extent / 2, (8, 1)), atol=1e-12)
    edges = markers.box_edges(box).reshape(12, 2, 3)
    lengths = np.sort(np.linalg.norm(edges[:, 0] - edges[:, 1], axis=1))
    np.testing.assert_allclose(lengths, np.repeat(np.sort(box.extent), 4), atol=1e-12)


def test_marker_array_boxes_labels_and_deletions():
    header = make_header(5.0, 'map')
    ma = markers.marker_array([record(3, 'chair'), record(4, 'tv', confirmed=False)], [7], header)
    by = {(m.ns, m.id): m for m in ma.markers}
    assert by[('boxes', 3)].type == Marker.LINE_LIST and len(by[('boxes', 3)].points) == 24
    assert by[('labels', 3)].text == 'chair #3 0.83'
    assert by[('labels', 4)].color.a < 1.0 == by[('labels', 3)].color.a
    assert by[('boxes', 7)].action == Marker.DELETE and by[('labels', 7)].action == Marker.DELETE
    assert all(m.header.frame_id == 'map' for m in ma.markers)
    # colours follow the class, not the object
    c3, c5 = (markers.marker_array([record(i, 'chair')], [], header).markers[0].color
              for i in (3, 5))
    assert (c3.r, c3.g, c3.b) == (c5.r, c5.g, c5.b)


def test_coloured_points_of_confirmed_objects():
    objs = [record(1, 'chair', n=5), record(2, 'tv', n=7), record(3, 'tv', confirmed=False)]
    pts, rgb = markers.coloured_points(objs)
    assert pts.shape == (12, 3) and rgb.shape == (12, 3) and rgb.dtype == np.uint8
    assert (rgb[:5] == markers.class_colour('chair')).all()
    assert (rgb[5:] == markers.class_colour('tv')).all()
    assert markers.coloured_points([])[0].shape == (0, 3)
