"""The committed description and annotation of the shared real clip (data/redkitchen)."""

import json
import os

import numpy as np

from semantic_mapping.eval.labelcloud import read_labels
from semantic_mapping.eval.sanity import SanityRules
from semantic_mapping.sim.coco import COCO_NAMES

CLIP = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', 'data', 'redkitchen')


def test_clip_description_and_annotation():
    with open(os.path.join(CLIP, 'clip.json')) as f:
        clip = json.load(f)
    boxes = read_labels(os.path.join(CLIP, clip['annotations'])).boxes
    labels = sorted(b.label for b in boxes)
    assert labels == ['book', 'book', 'chair', 'chair', 'chair', 'chair', 'cup', 'cup',
                      'dining table', 'sink', 'tv']
    assert all(b.label in COCO_NAMES for b in boxes)
    for b in boxes:          # z-up boxes in the z-up map frame, sizes of real objects
        np.testing.assert_allclose(b.R[:, 2], [0, 0, 1], atol=1e-6)
        assert 0.0 < b.dimensions.min() and b.dimensions.max() < 2.0
    rules = SanityRules.from_dict(clip)
    for b in boxes:          # the annotation itself passes the size rules it is checked with
        assert b.dimensions.max() <= rules.max_box_length.get(b.label, np.inf), b.label
    assert set(rules.placed_classes) <= set(labels)
    up = [float(x) for x in clip['frames_to_bag'][clip['frames_to_bag'].index('--world-up') + 1:][:3]]
    assert abs(np.linalg.norm(up) - 1.0) < 1e-3
