"""The backend interface (detection/base.py) and the factory (detection/backend.py): each
backend instance owns its lists, make_backend picks by name, the old import path still works."""

import numpy as np
import pytest
from conftest import require_shared

from semantic_mapping.detection import backend as factory
from semantic_mapping.detection.base import Backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.detection.onnx_backend import OnnxBackend
from semantic_mapping.timing import StageStats
from semantic_mapping.types import Instance


class _Fixed(Backend):
    """A backend that defines no ``__init__`` of its own (as a test double would)."""

    def infer(self, rgb, instance_mask=None):
        self.frame_warnings.append('frame of %dx%d' % (rgb.shape[1], rgb.shape[0]))
        return [Instance(class_id=0, label='person', score=0.9, box=(0, 0, 2, 2),
                         mask=np.ones((2, 2), bool))]


@pytest.mark.parametrize('make', [Backend, _Fixed, GroundTruthBackend],
                         ids=['Backend', 'subclass without __init__', 'GroundTruthBackend'])
def test_two_instances_share_no_list(make):
    a, b = make(), make()
    for name in ('names', 'notes', 'frame_warnings'):
        assert getattr(a, name) is not getattr(b, name), name
        before = list(getattr(b, name))
        getattr(a, name).append('only a')
        assert getattr(b, name) == before, name
        assert getattr(make(), name) == before, name   # nor with a backend made later
    assert 'names' not in vars(Backend) and 'frame_warnings' not in vars(Backend)


def test_warnings_of_one_backend_do_not_reach_another():
    a, b = _Fixed(), _Fixed()
    a.infer(np.zeros((4, 6, 3), np.uint8), None)
    assert a.frame_warnings == ['frame of 6x4'] and b.frame_warnings == []


def test_stats_are_per_instance():
    s = StageStats()
    assert Backend(s).stats is s and Backend().stats is None
    assert GroundTruthBackend(stats=s).stats is s


def test_make_backend_picks_by_name_and_lists_the_known_ones():
    gt = factory.make_backend(DetectionConfig(backend='ground_truth'))
    assert type(gt) is GroundTruthBackend and gt.needs_instance_mask
    cfg = DetectionConfig()
    cfg.backend = 'yolo'   # past the config's own check, as a caller's object could be
    with pytest.raises(ValueError, match="unknown detection backend 'yolo'; known: 'onnx', "
                                         "'ground_truth'"):
        factory.make_backend(cfg)


def test_make_backend_onnx_gives_an_onnx_backend_with_its_own_notes():
    model = require_shared('models', 'yolov8n-seg-coco-int8.onnx')
    a = factory.make_backend(DetectionConfig(model_path=model))
    b = factory.make_backend(DetectionConfig(model_path=model))
    assert type(a) is OnnxBackend and not a.needs_instance_mask
    assert a.notes is not b.notes and a.frame_warnings is not b.frame_warnings
    assert len(a.names) == 80 and a.names[56] == 'chair'


@pytest.mark.parametrize('asked, cores, threads', [(3, 8, 3), (1, 16, 1), (0, 8, 4), (0, 2, 1),
                                                    (0, 1, 1), (0, None, 1)])
def test_onnx_threads_default_to_half_the_cores(monkeypatch, asked, cores, threads):
    from semantic_mapping.detection import config as det_config
    monkeypatch.setattr(det_config.os, 'cpu_count', lambda: cores)
    assert det_config.onnx_threads(DetectionConfig(intra_op_threads=asked)) == threads


def test_onnx_backend_session_uses_the_chosen_threads():
    model = require_shared('models', 'yolov8n-seg-coco-int8.onnx')
    b = factory.make_backend(DetectionConfig(model_path=model, intra_op_threads=2))
    assert b.threads == 2 and '2 intra-op threads' in b.describe()
    assert b.model.session.get_session_options().intra_op_num_threads == 2


def test_old_import_path_names_the_same_classes():
    assert factory.Backend is Backend and factory.OnnxBackend is OnnxBackend
    assert factory.GroundTruthBackend is GroundTruthBackend
    assert issubclass(GroundTruthBackend, Backend) and issubclass(OnnxBackend, Backend)
