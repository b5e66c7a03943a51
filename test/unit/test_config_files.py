"""Every config/*.yaml is exactly its component's dataclass defaults (one source of truth)."""

import os

import pytest

from semantic_mapping.config import config_from_dict, config_to_dict, load_yaml

CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', 'config')


def _classes():
    from semantic_mapping.camera.config import CameraConfig
    from semantic_mapping.detection.config import DetectionConfig
    from semantic_mapping.mapping import MappingConfig
    from semantic_mapping.sim.simulator import SimConfig
    from semantic_mapping.world.config import WorldConfig
    return {'camera.yaml': CameraConfig, 'detection.yaml': DetectionConfig,
            'mapping.yaml': MappingConfig, 'sim.yaml': SimConfig, 'world.yaml': WorldConfig}


def test_every_yaml_has_a_config_class():
    yamls = sorted(f for f in os.listdir(CONFIG_DIR) if f.endswith('.yaml'))
    assert yamls == sorted(_classes())


@pytest.mark.parametrize('name', sorted(_classes()))
def test_yaml_equals_dataclass_defaults(name):
    cls = _classes()[name]
    values = load_yaml(os.path.join(CONFIG_DIR, name))
    from_yaml = config_to_dict(config_from_dict(cls, values))  # unknown keys raise
    defaults = config_to_dict(cls())
    assert from_yaml == defaults
    # and the file names every parameter, so users see them all
    missing = sorted(set(defaults) - set(values))
    assert not missing, '%s does not list %s' % (name, missing)
