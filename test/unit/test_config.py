"""Typed configuration from dicts (YAML / ROS parameters)."""

import dataclasses
from typing import List, Optional, Tuple

import pytest

from semantic_mapping.config import ConfigError, config_from_dict, config_to_dict, describe


@dataclasses.dataclass
class Inner:
    size: float = 0.03
    enabled: bool = True


@dataclasses.dataclass
class Outer:
    name: str = 'x'
    count: int = 3
    ratio: float = 0.5
    classes: List[str] = dataclasses.field(default_factory=list)
    shape: Tuple[int, int] = (640, 480)
    limit: Optional[float] = None
    inner: Inner = dataclasses.field(default_factory=Inner)

    def __post_init__(self):
        if self.count < 0:
            raise ValueError('count must be >= 0, got %d' % self.count)


def test_defaults_and_overrides():
    cfg = config_from_dict(Outer, {'count': 5, 'ratio': 1, 'classes': ['chair'],
                                   'shape': [320, 240], 'inner': {'size': 0.05}})
    assert cfg.count == 5 and cfg.ratio == 1.0 and isinstance(cfg.ratio, float)
    assert cfg.classes == ['chair'] and cfg.shape == (320, 240)
    assert cfg.inner == Inner(size=0.05, enabled=True) and cfg.limit is None
    assert config_from_dict(Outer, {}) == Outer()
    assert config_to_dict(cfg)['shape'] == [320, 240]
    assert 'count: 5' in describe(cfg)


@dataclasses.dataclass
class Custom:
    inner: Inner = dataclasses.field(default_factory=lambda: Inner(size=0.5, enabled=False))


def test_a_nested_config_given_in_part_keeps_its_fields_default():
    # the field's own default (its factory), not the nested class's, fills the missing keys
    assert config_from_dict(Custom, {'inner': {'size': 0.1}}).inner == Inner(0.1, False)
    assert config_from_dict(Custom, {}).inner == Inner(0.5, False)
    assert config_from_dict(Outer, {'inner': {'enabled': False}}).inner == Inner(0.03, False)
    from semantic_mapping.mapping import MappingConfig
    from semantic_mapping.world import WorldConfig
    assert config_from_dict(MappingConfig, {'cloud': {'voxel_size': 0.05}}).cloud \
        .sor_nb_neighbors == MappingConfig().cloud.sor_nb_neighbors == 10
    # and built in code from a dict
    assert MappingConfig(cloud={'voxel_size': 0.05}).cloud.sor_nb_neighbors == 10
    assert config_from_dict(WorldConfig, {'cleaning': {'voxel_size': 0.05}}).cleaning \
        .min_points == WorldConfig().cleaning.min_points == 10


@pytest.mark.parametrize('values,fragment', [
    ({'cuont': 1}, "did you mean 'count'"),
    ({'count': 'many'}, 'count: expected an integer'),
    ({'count': True}, 'expected an integer'),
    ({'ratio': float('nan')}, 'NaN'),
    ({'classes': 'chair'}, 'expected a list'),
    ({'inner': {'size': 'big'}}, 'inner.size'),
    ({'shape': [1, 2, 3]}, 'expected 2 values'),
    ({'count': -1}, 'count must be >= 0'),
])
def test_errors_name_the_parameter(values, fragment):
    with pytest.raises(ConfigError, match=fragment):
        config_from_dict(Outer, values)


@pytest.mark.parametrize('module,cls', [('semantic_mapping.detection.config', 'DetectionConfig'),
                                        ('semantic_mapping.mapping', 'MappingConfig'),
                                        ('semantic_mapping.world', 'WorldConfig')])
def test_every_worker_queue_holds_at_least_one_frame(module, cls):
    import importlib
    config = getattr(importlib.import_module(module), cls)
    assert config_from_dict(config, {'worker_queue': 2}).worker_queue == 2
    with pytest.raises(ConfigError, match='worker_queue must be >= 1'):
        config_from_dict(config, {'worker_queue': 0})
