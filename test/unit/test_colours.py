"""Class colours: the common indoor classes are told apart; every name has a stable colour."""

import numpy as np

from semantic_mapping.colours import FIRST_CLASSES, PALETTE, class_colour
from semantic_mapping.sim.coco import COCO_NAMES
from semantic_mapping.sim.scene import build_scene


def _distinct(labels):
    return len({tuple(int(c) for c in class_colour(n)) for n in labels}) == len(set(labels))


def test_the_first_classes_are_coco_classes_with_a_colour_each():
    assert len(FIRST_CLASSES) == len(PALETTE) == len(set(FIRST_CLASSES))
    assert set(FIRST_CLASSES) <= set(COCO_NAMES)
    assert _distinct(FIRST_CLASSES)
    # strong colours for the first ten
    assert (class_colour('chair') == PALETTE[0]).all()
    assert (class_colour('potted plant') == PALETTE[9]).all()


def test_the_lab_scenes_classes_are_told_apart():
    labels = build_scene('lab').classes()
    assert len(labels) >= 10
    assert _distinct(labels)


def test_colours_are_pinned_and_read_only():
    # the colours every picture and RViz view shows: a change here is a change users see
    assert class_colour('chair').tolist() == [31, 119, 180]
    assert class_colour('dining table').tolist() == [255, 127, 14]
    assert class_colour('tv').tolist() == [214, 39, 40]
    assert class_colour('bench').tolist() == [174, 199, 232]
    assert not class_colour('chair').flags.writeable


def test_any_name_has_a_stable_palette_colour():
    for name in COCO_NAMES + ['forklift', '', 'pallet jack']:
        c = class_colour(name)
        assert c.dtype == np.uint8 and c.shape == (3,)
        assert any((c == p).all() for p in PALETTE)
        assert (class_colour(name) == c).all()
    # other COCO classes by index
    assert (class_colour('airplane') == PALETTE[COCO_NAMES.index('airplane') % 20]).all()
