"""Typed node configuration from the node's private (``~``) ROS parameters."""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Dict, Type, TypeVar

import rospy

from semantic_mapping.config import ConfigError, config_from_dict, describe

T = TypeVar('T')


def load_config(cls: Type[T], namespace: str = '~') -> T:
    """Build the config dataclass ``cls`` from the parameters under ``namespace``, once.

    Parameters the dataclass does not know are reported as a warning (with the closest known
    name) and ignored; a value of the wrong type raises :class:`ConfigError` with the parameter's
    full name. The resulting config is logged at start-up.
    """
    raw: Dict[str, Any] = rospy.get_param(namespace, {}) or {}
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    values = {}
    for key, value in raw.items():
        if key in known:
            values[key] = value
        else:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            rospy.logwarn('%s: ignoring unknown parameter %s%s', rospy.get_name(),
                          rospy.resolve_name(namespace + key) if namespace == '~' else key,
                          ' (did you mean %r?)' % close[0] if close else '')
    try:
        cfg = config_from_dict(cls, values, where=rospy.resolve_name(namespace).rstrip('/'))
    except ConfigError as exc:
        rospy.logfatal('%s: bad parameter: %s', rospy.get_name(), exc)
        raise
    rospy.loginfo('%s configuration\n%s', rospy.get_name(), describe(cfg))
    return cfg
