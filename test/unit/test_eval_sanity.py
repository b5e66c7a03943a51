"""Plain-sense map checks (eval/sanity.py): box lengths per class, one-object classes, places."""

import numpy as np

from semantic_mapping.eval.evaluate import Prediction
from semantic_mapping.eval.labelcloud import LabelBox
from semantic_mapping.eval.sanity import SanityRules, sanity_checks
from semantic_mapping.types import OrientedBox

RULES = SanityRules(max_box_length={'cup': 0.3, 'chair': 1.3}, one_object_classes=['dining table'],
                    placed_classes={'chair': 0.2})


def _pred(i, label, centre, size, confirmed=True):
    box = OrientedBox(np.array(centre, float), np.eye(3), np.array(size, float))
    return Prediction(i, label, 0.9, np.array([centre], float), box, confirmed)


def _gt(label, centre):
    return LabelBox(label, centre, [0.5, 0.5, 0.9], np.eye(3))


def _by_name(checks):
    return {c.name: c for c in checks}


def test_all_fine():
    preds = [_pred(1, 'cup', [0, 0, 0], [0.1, 0.1, 0.1]), _pred(2, 'chair', [1, 0, 0], [0.5, 0.5, 0.9]),
             _pred(3, 'dining table', [2, 0, 0], [2, 1, 0.7]), _pred(4, 'chair', [3, 0, 0], [0.5, 0.5, 0.9])]
    gts = [_gt('chair', [1.1, 0.05, 0]), _gt('chair', [3, 0.1, 0.5])]
    c = _by_name(sanity_checks(preds, gts, RULES))
    assert all(x.ok for x in c.values()), [x.detail for x in c.values()]


def test_a_long_cup_two_tables_and_a_misplaced_chair_fail():
    preds = [_pred(1, 'cup', [0, 0, 0], [1.3, 0.1, 0.1]), _pred(2, 'chair', [1.5, 0, 0], [0.5, 0.5, 0.9]),
             _pred(3, 'dining table', [2, 0, 0], [2, 1, 0.7]), _pred(5, 'dining table', [5, 0, 0], [1, 1, 1]),
             _pred(6, 'cup', [9, 9, 9], [2.0, 0.1, 0.1], confirmed=False)]
    c = _by_name(sanity_checks(preds, [_gt('chair', [1.1, 0, 0])], RULES))
    assert not c['size cup'].ok and '#1 1.30 m' in c['size cup'].detail and '#6' not in c['size cup'].detail
    assert not c['count dining table'].ok and c['count dining table'].detail.startswith('2 confirmed')
    assert not c['place chair'].ok and 'nearest 0.40 m' in c['place chair'].detail
    assert c['size chair'].ok


def test_one_map_chair_for_two_annotated_chairs_fails():
    preds = [_pred(2, 'chair', [1.0, 0, 0], [1.0, 0.5, 0.9])]
    c = _by_name(sanity_checks(preds, [_gt('chair', [0.9, 0, 0]), _gt('chair', [1.1, 0, 0])], RULES))
    assert not c['place chair'].ok and 'claimed by several' in c['place chair'].detail


def test_rules_from_clip_description():
    r = SanityRules.from_dict({'max_box_length': {'cup': 0.3}, 'placed_classes': {'chair': 0.2}})
    assert r.max_box_length == {'cup': 0.3} and r.one_object_classes == [] and r.placed_classes == {'chair': 0.2}
