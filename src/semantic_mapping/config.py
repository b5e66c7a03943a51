"""Typed configuration: dataclasses filled from plain dicts (YAML files or ROS parameters).

Every component has one config dataclass with defaults that match ``config/*.yaml``. A node
loads its private parameters once at start-up with :func:`config_from_dict` and logs
:func:`describe`. Unknown keys and wrong types raise :class:`ConfigError` naming the key, the
value found and what is expected.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import typing
from typing import Any, Dict, List, Mapping, Optional, Tuple, Type, TypeVar

import yaml

T = TypeVar('T')


class ConfigError(ValueError):
    """A configuration value is missing, unknown or of the wrong type."""


def _origin(tp: Any) -> Any:
    return getattr(tp, '__origin__', None)


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and return it converted."""
    if tp is Any:
        return value
    origin = _origin(tp)
    if origin is typing.Union:
        args = tp.__args__
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError('; '.join(errors))
    if origin in (list, List):
        if not isinstance(value, (list, tuple)):
            raise ConfigError('%s: expected a list, got %r' % (where, value))
        (item_tp,) = tp.__args__ or (Any,)
        return [_convert(v, item_tp, '%s[%d]' % (where, i)) for i, v in enumerate(value)]
    if origin in (tuple, Tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError('%s: expected a list, got %r' % (where, value))
        args = tp.__args__
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], '%s[%d]' % (where, i)) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError('%s: expected %d values, got %r' % (where, len(args), value))
        return tuple(_convert(v, a, '%s[%d]' % (where, i)) for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Dict):
        if not isinstance(value, Mapping):
            raise ConfigError('%s: expected a mapping, got %r' % (where, value))
        key_tp, val_tp = tp.__args__ or (Any, Any)
        return {_convert(k, key_tp, where): _convert(v, val_tp, '%s.%s' % (where, k))
                for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError('%s: expected a mapping, got %r' % (where, value))
        return config_from_dict(tp, value, where)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError('%s: expected true or false, got %r' % (where, value))
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError('%s: expected an integer, got %r' % (where, value))
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if math.isnan(float(value)):
                raise ConfigError('%s: expected a number, got NaN' % where)
            return float(value)
        raise ConfigError('%s: expected a number, got %r' % (where, value))
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError('%s: expected a string, got %r' % (where, value))
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise ConfigError('%s: expected %s, got %r' % (where, tp.__name__, value))
    return value


def config_from_dict(cls: Type[T], values: Mapping[str, Any], where: str = '') -> T:
    """Build the dataclass ``cls`` from ``values``; missing keys keep their defaults (also
    within a nested config given in part: the values of the field's own default factory, e.g.
    the mapping's ``cloud`` with its 10 SOR neighbours, not the nested class's defaults).

    Raises:
        ConfigError: a key that ``cls`` does not have (with the closest known key), or a value
            of the wrong type. Validation in the dataclass's ``__post_init__`` may raise too.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError('%r is not a dataclass' % (cls,))
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in values.items():
        name = '%s.%s' % (where, key) if where else str(key)
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = ' (did you mean %r?)' % close[0] if close else ''
            raise ConfigError('unknown parameter %r%s; known: %s'
                              % (name, hint, ', '.join(sorted(fields))))
        default = fields[key].default_factory  # type: ignore[misc]
        if isinstance(value, Mapping) and dataclasses.is_dataclass(hints[key]) \
                and default is not dataclasses.MISSING:
            # a nested config given in part keeps its field's defaults for the rest (the
            # mapping's cloud has 10 SOR neighbours where CloudFilterConfig has 20); one level:
            # deeper nested values it leaves out are its own field defaults
            base = default()
            value = dict({f.name: getattr(base, f.name) for f in dataclasses.fields(base)
                          if f.init}, **value)
        kwargs[key] = _convert(value, hints[key], name)
    try:
        return cls(**kwargs)  # type: ignore[call-arg]
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError('%s: %s' % (where or cls.__name__, exc))


def config_to_dict(cfg: Any) -> Dict[str, Any]:
    """The plain-dict form of a config dataclass (tuples become lists), e.g. for YAML."""
    def plain(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(dataclasses.asdict(cfg))


def describe(cfg: Any) -> str:
    """A multi-line, sorted ``key: value`` listing of a config, for the start-up log."""
    text = yaml.safe_dump(config_to_dict(cfg), default_flow_style=None, sort_keys=True)
    return '%s:\n  %s' % (type(cfg).__name__, text.strip().replace('\n', '\n  '))


def load_yaml(path: str) -> Dict[str, Any]:
    """Read a YAML mapping with ``yaml.safe_load`` (never executes anything from the file)."""
    with open(path, 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError('%s: expected a mapping at the top level, got %s'
                          % (path, type(data).__name__))
    return data


def load_config(cls: Type[T], config_dir: str, name: str,
                overrides: Optional[Mapping[str, Any]] = None) -> T:
    """``cls`` from ``config_dir/name.yaml`` (the dataclass defaults when the file is missing)
    with ``overrides`` applied: a nested mapping (e.g. ``{'ground_truth': {'preset': ...}}``)
    updates the file's mapping, it does not replace it.

    Raises:
        ConfigError: the file or a value is not what ``cls`` takes.
    """
    path = os.path.join(config_dir, name + '.yaml')
    values = load_yaml(path) if os.path.exists(path) else {}
    for k, v in (overrides or {}).items():
        if isinstance(v, dict) and isinstance(values.get(k), dict):
            values[k] = dict(values[k], **v)
        else:
            values[k] = v
    return config_from_dict(cls, values, where=path)
