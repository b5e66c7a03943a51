"""The checks of RViz's status and screenshot (support.rviz_view), on trees shaped as RViz's
Displays panel writes them (support.rviz_runner) and on synthetic screenshots; RViz itself runs
in test/rostest/rviz.test."""

import copy

import numpy as np
import pytest

from semantic_mapping.colours import class_colour
from support import rviz_view
from support.rviz_view import (class_pixel_counts, colour_pixels, config_displays,
                               config_fixed_frame, crop, display_statuses, image_panel_problem,
                               status_problems)


def node(name, value='', *children):
    return {'name': name, 'value': value, 'children': list(children)}


def status(level, **items):
    return node('Status: %s' % level, '', *[node(k, v) for k, v in items.items()])


def healthy():
    """status.json as RViz writes it with the shipped config once every display has data."""
    tree = node('root', 'True',
                node('Global Options', '', node('Fixed Frame', 'map')),
                node('Global Status: Ok', '', node('Fixed Frame', 'OK')),
                node('Grid', 'True', status('Ok', Transform='Transform OK')),
                node('TF', 'True', status('Ok', map='Transform OK'),
                     node('Frames', '', node('All Enabled', 'True'), node('map', 'True'),
                          node('camera_color_optical_frame', 'True'))),
                node('Objects (boxes and labels)', 'True', status('Ok', Topic='OK'),
                     node('Marker Topic', '/world/markers'),
                     node('Namespaces', '', node('boxes', 'True'), node('labels', 'True'))),
                node('Map cloud (confirmed objects)', 'True',
                     status('Ok', Topic='15 messages received', Points='')),
                node('Detections', 'True',
                     status('Ok', Image='175 images received', Topic='OK')))
    return {'fixed_frame': 'map', 'tree': tree}


def find(tree, name):
    return next(c for c in tree['children'] if c['name'] == name)


def test_the_shipped_config_is_what_the_checks_expect():
    assert config_fixed_frame() == 'map'
    names = {d['Name']: d['Class'] for d in config_displays()}
    assert names == {'Grid': 'rviz/Grid', 'TF': 'rviz/TF',
                     'Objects (boxes and labels)': 'rviz/MarkerArray',
                     'Map cloud (confirmed objects)': 'rviz/PointCloud2',
                     'Detections': 'rviz/Image'}


def test_statuses_are_read_as_the_panel_shows_them():
    rows = {s.name: s for s in display_statuses(healthy()['tree'])}
    assert list(rows) == ['Global Status', 'Grid', 'TF', 'Objects (boxes and labels)',
                          'Map cloud (confirmed objects)', 'Detections']
    assert rows['Detections'].level == 'Ok' and rows['Detections'].enabled
    assert rows['Detections'].items == {'Image': '175 images received', 'Topic': 'OK'}
    assert rows['Global Status'].items == {'Fixed Frame': 'OK'}


def test_a_healthy_view_has_no_problem():
    assert status_problems(healthy()) == []


@pytest.mark.parametrize('break_it, expect', [
    (lambda s: find(s['tree'], 'Detections')['children'].__setitem__(
        0, status('Warn', Image='No Image received', Topic='OK')), 'Detections: status Warn'),
    (lambda s: find(s['tree'], 'Detections')['children'].__setitem__(
        0, status('Ok', Image='No Image received')), 'Detections: no image'),
    (lambda s: find(s['tree'], 'Map cloud (confirmed objects)')['children'].__setitem__(
        0, status('Error', Topic='Error subscribing: bad topic')), 'status Error'),
    (lambda s: find(s['tree'], 'Map cloud (confirmed objects)')['children'].__setitem__(
        0, status('Ok', Topic='OK')), 'no cloud received'),
    (lambda s: find(find(s['tree'], 'Objects (boxes and labels)'), 'Namespaces')[
        'children'].pop(), 'marker namespaces labels not received'),
    (lambda s: find(find(s['tree'], 'TF'), 'Frames')['children'].pop(),
     'frame camera_color_optical_frame not in TF'),
    (lambda s: s['tree']['children'].__setitem__(
        1, node('Global Status: Error', '', node('Fixed Frame', 'Fixed Frame [map] does not '
                                                 'exist'))), 'Global Status: status Error'),
    (lambda s: s.__setitem__('fixed_frame', 'odom'), "RViz uses fixed frame 'odom'"),
    (lambda s: s['tree']['children'].pop(), "display 'Detections' is not in RViz's panel"),
])
def test_each_problem_is_named(break_it, expect):
    st = copy.deepcopy(healthy())
    break_it(st)
    problems = status_problems(st)
    assert any(expect in p for p in problems), problems


def test_a_disabled_display_is_not_held_against_the_view():
    st = healthy()
    det = find(st['tree'], 'Detections')
    det['value'] = 'False'
    det['children'][0] = status('Warn', Image='No Image received')
    assert status_problems(st) == []


def test_a_config_with_another_fixed_frame_is_a_problem(tmp_path):
    text = open(rviz_view.RVIZ_CONFIG, encoding='utf-8').read().replace('Fixed Frame: map',
                                                                      'Fixed Frame: odom')
    path = tmp_path / 'other.rviz'
    path.write_text(text)
    st = healthy()
    st['fixed_frame'] = 'odom'
    assert status_problems(st, str(path)) == ["the config's fixed frame is 'odom', not map"]


def test_class_colours_are_counted_in_the_view_only():
    img = np.full((100, 200, 3), 48, np.uint8)            # RViz's background
    img[10:20, 10:20] = class_colour('chair')             # 100 px in the view
    img[50:55, 150:160] = class_colour('tv') + np.array([6, -6, 3], np.int16).astype(np.uint8)
    img[80:90, 10:20] = class_colour('cup')               # outside the view rect below
    view = crop(img, [0, 0, 200, 70])
    counts = class_pixel_counts(view, ['chair', 'tv', 'cup', 'chair'])
    assert counts == {'chair': 100, 'cup': 0, 'tv': 50}
    assert colour_pixels(view, class_colour('tv'), tolerance=5) == 0


def test_the_image_panel_placeholder_is_told_from_an_image():
    placeholder = np.full((200, 340, 3), 255, np.uint8)
    placeholder[:, :30] = 0                                # black bars
    placeholder[80:120, 60:280] = 0                        # "No Image"
    assert 'placeholder' in image_panel_problem(placeholder)
    rng = np.random.default_rng(0)
    photo = rng.integers(0, 256, (200, 340, 3), dtype=np.uint8)
    assert image_panel_problem(photo) is None
    assert image_panel_problem(photo[:0]) == 'the panel is not on screen'
