"""labelCloud annotations: reading labelCloud's own example, round trips, the rotation
convention and points inside oriented boxes."""

import json
import math
import os

import numpy as np
import pytest

from conftest import require_shared
from semantic_mapping.eval.labelcloud import (LabelBox, LabelFormatError, euler_xyz_to_matrix,
                                              matrix_to_euler_xyz, points_in_box, read_classes,
                                              read_labels, write_classes, write_labels)
from semantic_mapping.types import OrientedBox


def test_reads_labelcloud_example():
    lf = read_labels(require_shared('data', 'labelcloud_example', 'exemplary.json'))
    assert lf.filename == 'exemplary.ply' and lf.folder == 'pointclouds'
    assert len(lf.boxes) == 1
    b = lf.boxes[0]
    assert b.label == 'cart'
    np.testing.assert_allclose(b.centroid, [-0.1908196, -0.23602801, 0.08046184])
    np.testing.assert_allclose(b.dimensions, [0.75, 0.55, 0.15])
    # z = 235 degrees: the length axis points at 235 deg in the x-y plane, height stays up.
    a = math.radians(235.0)
    np.testing.assert_allclose(b.R[:, 0], [math.cos(a), math.sin(a), 0.0], atol=1e-12)
    np.testing.assert_allclose(b.R[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(b.rotations(), (0.0, 0.0, 235.0), atol=1e-9)


def test_example_box_holds_the_cart_points():
    import open3d as o3d
    lf = read_labels(require_shared('data', 'labelcloud_example', 'exemplary.json'))
    pcd = o3d.io.read_point_cloud(require_shared('data', 'labelcloud_example', 'exemplary.ply'))
    pts = np.asarray(pcd.points)
    mask = points_in_box(pts, lf.boxes[0])
    inside = pts[mask]
    assert mask.dtype == np.bool_ and mask.shape == (pts.shape[0],)
    assert 100 < inside.shape[0] < pts.shape[0] // 2
    # every selected point really is within the half sizes in the box frame
    local = (inside - lf.boxes[0].centroid) @ lf.boxes[0].R
    assert np.all(np.abs(local) <= lf.boxes[0].dimensions / 2 + 1e-9)
    # the same box rotated by 90 degrees about z selects a different set
    b = lf.boxes[0]
    turned = LabelBox.from_euler('cart', b.centroid, b.dimensions, (0, 0, 235 + 90))
    assert not np.array_equal(points_in_box(pts, turned), mask)


def test_vertices_follow_labelcloud_order():
    b = LabelBox.from_euler('x', (1.0, 2.0, 3.0), (4.0, 2.0, 1.0), (0, 0, 90))
    v = b.vertices()
    # vertex 3 - vertex 0 is the length vector, 1 - 0 the width vector, 4 - 0 the height vector
    np.testing.assert_allclose(v[3] - v[0], [0.0, 4.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v[1] - v[0], [-2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v[4] - v[0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(v.mean(axis=0), [1.0, 2.0, 3.0])


def test_rotation_order_is_x_then_y_then_z():
    # x by 90 first maps the box's y axis onto z; then z by 90 leaves that z alone and
    # maps the box's x axis onto world y.
    R = euler_xyz_to_matrix(90, 0, 90)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # composing in the other order (z first, then x) gives a different matrix
    assert not np.allclose(R, euler_xyz_to_matrix(90, 0, 0) @ euler_xyz_to_matrix(0, 0, 90))


@pytest.mark.parametrize('angles', [(0, 0, 0), (10, 20, 30), (350, 45, 200), (0, 90, 30),
                                    (0, 270, 10), (123, 300, 359)])
def test_euler_round_trip(angles):
    R = euler_xyz_to_matrix(*angles)
    back = matrix_to_euler_xyz(R)
    assert all(0.0 <= a < 360.0 for a in back)
    np.testing.assert_allclose(euler_xyz_to_matrix(*back), R, atol=1e-9)


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    boxes = []
    for i in range(5):
        boxes.append(LabelBox.from_euler('class%d' % (i % 2), rng.uniform(-5, 5, 3),
                                         rng.uniform(0.1, 2.0, 3), rng.uniform(0, 360, 3)))
    path = str(tmp_path / 'labels' / 'scene.json')
    write_labels(path, boxes, pointcloud_path='pointclouds/scene.ply')
    with open(path) as f:
        doc = json.load(f)
    assert list(doc) == ['folder', 'filename', 'path', 'objects']
    assert doc['folder'] == 'pointclouds' and doc['filename'] == 'scene.ply'
    assert list(doc['objects'][0]) == ['name', 'centroid', 'dimensions', 'rotations']
    assert list(doc['objects'][0]['dimensions']) == ['length', 'width', 'height']
    back = read_labels(path)
    assert [b.label for b in back.boxes] == [b.label for b in boxes]
    for a, b in zip(boxes, back.boxes):
        np.testing.assert_allclose(b.centroid, a.centroid, atol=1e-7)
        np.testing.assert_allclose(b.dimensions, a.dimensions, atol=1e-7)
        np.testing.assert_allclose(b.R, a.R, atol=1e-6)


def test_radians_variant_round_trip(tmp_path):
    b = LabelBox.from_euler('chair', (0, 0, 0), (1, 1, 1), (0, 0, 270))
    path = str(tmp_path / 'rel.json')
    write_labels(path, [b], radians=True)
    with open(path) as f:
        z = json.load(f)['objects'][0]['rotations']['z']
    assert z == pytest.approx(-math.pi / 2)
    np.testing.assert_allclose(read_labels(path, radians=True).boxes[0].R, b.R, atol=1e-7)


def test_oriented_box_conversion():
    R = euler_xyz_to_matrix(0, 0, 30)
    ob = OrientedBox(np.array([1.0, 2.0, 0.5]), R, np.array([0.4, 0.2, 1.0]))
    b = LabelBox.from_oriented_box('chair', ob)
    back = b.oriented_box()
    np.testing.assert_allclose(back.R, R)
    np.testing.assert_allclose(back.extent, [0.4, 0.2, 1.0])
    # reflections become proper rotations describing the same box
    mirrored = OrientedBox(ob.center, R @ np.diag([1.0, 1.0, -1.0]), ob.extent)
    assert np.linalg.det(LabelBox.from_oriented_box('chair', mirrored).R) == pytest.approx(1.0)


def test_points_in_box_hand_cases():
    b = LabelBox.from_euler('t', (1.0, 1.0, 0.0), (2.0, 1.0, 1.0), (0, 0, 90))
    # rotated by 90 deg: the 2 m length now lies along world y
    pts = np.array([[1.0, 1.0, 0.0],      # centre
                    [1.0, 1.9, 0.0],      # along length, inside
                    [1.9, 1.0, 0.0],      # along width, outside (half width 0.5)
                    [1.0, 2.0, 0.5],      # on a corner edge: faces count as inside
                    [1.0, 1.0, 0.6],      # above
                    [np.nan, 1.0, 0.0]])
    np.testing.assert_array_equal(points_in_box(pts, b), [True, True, False, True, False, False])
    np.testing.assert_array_equal(points_in_box(pts, b, margin=0.45)[2], True)
    # works on an OrientedBox too, and on empty input
    np.testing.assert_array_equal(points_in_box(pts, b.oriented_box()), points_in_box(pts, b))
    assert points_in_box(np.zeros((0, 3)), b).shape == (0,)


def test_malformed_files_raise_clear_errors(tmp_path):
    bad = tmp_path / 'bad.json'
    bad.write_text('{"objects": [{"name": "a", "centroid": {"x": 0, "y": 0}, '
                   '"dimensions": {"length": 1, "width": 1, "height": 1}}]}')
    with pytest.raises(LabelFormatError, match='centroid'):
        read_labels(str(bad))
    bad.write_text('{"objects": [{"name": "a", "centroid": {"x": 0, "y": 0, "z": 0}, '
                   '"dimensions": {"length": 0, "width": 1, "height": 1}}]}')
    with pytest.raises(LabelFormatError, match='> 0'):
        read_labels(str(bad))
    bad.write_text('not json')
    with pytest.raises(LabelFormatError, match='JSON'):
        read_labels(str(bad))


def test_classes_file(tmp_path):
    names = read_classes(require_shared('data', 'labelcloud_example', '_classes.json'))
    assert names == ['unassigned', 'cart', 'box']
    path = str(tmp_path / '_classes.json')
    write_classes(path, ['unassigned', 'chair', 'table'])
    assert read_classes(path) == ['unassigned', 'chair', 'table']
    assert os.path.getsize(path) > 0
