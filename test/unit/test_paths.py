"""The one shared-data lookup (semantic_mapping.paths): the environment variable wins, else
``shared/`` beside the repository the package was loaded from."""

import os

from semantic_mapping import paths

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))


def test_the_environment_variable_wins(monkeypatch, tmp_path):
    monkeypatch.setenv('SEMANTIC_MAPPING_SHARED', str(tmp_path))
    assert paths.shared_dir() == str(tmp_path)
    assert paths.shared_path('data', 'x') == os.path.join(str(tmp_path), 'data', 'x')
    assert paths.shared_path(*paths.SHARED_MODEL) == os.path.join(
        str(tmp_path), 'models', 'yolov8n-seg-coco-int8.onnx')


def test_default_is_shared_beside_the_repository(monkeypatch):
    monkeypatch.delenv('SEMANTIC_MAPPING_SHARED', raising=False)
    assert paths.shared_dir() == os.path.join(os.path.dirname(REPO), 'shared')
    monkeypatch.setenv('SEMANTIC_MAPPING_SHARED', '')       # empty counts as unset
    assert paths.shared_dir() == os.path.join(os.path.dirname(REPO), 'shared')
