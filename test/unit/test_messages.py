"""Every generated message and service class serializes and deserializes every field."""

import io
import itertools

import genpy
import pytest
import roslib.message

from semantic_mapping import msg as sm_msg
from semantic_mapping import srv as sm_srv

MESSAGES = ['Detection', 'DetectionArray', 'Object', 'ObjectArray']
SERVICES = ['RemoveObjects', 'QueryObjects', 'GetAllObjects', 'CleanUp', 'SaveMap', 'LoadMap']

_counter = itertools.count(1)

_INT_RANGES = {'int8': (-128, 127), 'uint8': (0, 255), 'byte': (-128, 127), 'char': (0, 255),
               'int16': (-2 ** 15, 2 ** 15 - 1), 'uint16': (0, 2 ** 16 - 1),
               'int32': (-2 ** 31, 2 ** 31 - 1), 'uint32': (0, 2 ** 32 - 1),
               'int64': (-2 ** 63, 2 ** 63 - 1), 'uint64': (0, 2 ** 64 - 1)}


def _value(type_name):
    """A distinct, non-default value of a ROS field type (message types recursively)."""
    base, is_array, length = _parse(type_name)
    if is_array:
        if base in ('uint8', 'char'):
            return bytes(bytearray((next(_counter) % 256 for _ in range(length or 3))))
        return [_value(base) for _ in range(length or 2)]
    n = next(_counter)
    if base in _INT_RANGES:
        lo, hi = _INT_RANGES[base]
        return lo + (n * 7919) % (hi - lo) if lo < 0 else n % hi
    if base in ('float32', 'float64'):
        return n + 0.5
    if base == 'bool':
        return n % 2 == 1
    if base == 'string':
        return 'value-%d' % n
    if base == 'time':
        return genpy.Time(n, n * 1000)
    if base == 'duration':
        return genpy.Duration(n, n * 1000)
    cls = roslib.message.get_message_class(base)
    assert cls is not None, 'unknown message type %s' % base
    return _filled(cls)


def _parse(type_name):
    if type_name.endswith(']'):
        base, _, rest = type_name.partition('[')
        size = rest[:-1]
        return base, True, int(size) if size else None
    return type_name, False, None


def _filled(cls):
    m = cls()
    for slot, slot_type in zip(cls.__slots__, cls._slot_types):
        if slot_type == 'Header':
            slot_type = 'std_msgs/Header'
        setattr(m, slot, _value(slot_type))
    return m


def _roundtrip(cls):
    original = _filled(cls)
    buf = io.BytesIO()
    original.serialize(buf)
    copy = cls()
    copy.deserialize(buf.getvalue())
    return original, copy


def _assert_all_fields_equal(a, b, path):
    if isinstance(a, genpy.Message):
        for slot in a.__slots__:
            _assert_all_fields_equal(getattr(a, slot), getattr(b, slot), path + '.' + slot)
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_all_fields_equal(x, y, '%s[%d]' % (path, i))
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-6), path
    else:
        assert a == b, path


@pytest.mark.parametrize('name', MESSAGES)
def test_message_roundtrip(name):
    cls = getattr(sm_msg, name)
    original, copy = _roundtrip(cls)
    _assert_all_fields_equal(original, copy, name)


@pytest.mark.parametrize('name', SERVICES)
@pytest.mark.parametrize('part', ['Request', 'Response'])
def test_service_roundtrip(name, part):
    cls = getattr(sm_srv, name + part)
    original, copy = _roundtrip(cls)
    _assert_all_fields_equal(original, copy, name + part)


def test_fields_users_rely_on():
    """The names navigation code and tools call; none may be dropped or renamed."""
    expect = {
        sm_msg.Detection: ['track_id', 'class_id', 'label', 'score', 'box', 'mask'],
        sm_msg.DetectionArray: ['header', 'detections', 'depth', 'camera_info'],
        sm_msg.Object: ['header', 'id', 'track_id', 'label', 'score', 'centroid', 'box_pose',
                        'box_size', 'cloud', 'first_seen', 'last_seen', 'n_detections',
                        'confirmed', 'dynamic'],
        sm_msg.ObjectArray: ['header', 'objects'],
        sm_srv.RemoveObjectsRequest: ['ids'],
        sm_srv.RemoveObjectsResponse: ['removed', 'not_found'],
        sm_srv.QueryObjectsRequest: ['center', 'radius', 'label', 'confirmed_only',
                                     'include_clouds'],
        sm_srv.QueryObjectsResponse: ['objects'],
        sm_srv.GetAllObjectsRequest: ['confirmed_only', 'include_clouds'],
        sm_srv.GetAllObjectsResponse: ['objects'],
        sm_srv.CleanUpResponse: ['removed'],
        sm_srv.SaveMapRequest: ['path'],
        sm_srv.SaveMapResponse: ['success', 'message'],
        sm_srv.LoadMapRequest: ['path', 'replace'],
        sm_srv.LoadMapResponse: ['success', 'message', 'n_objects'],
    }
    for cls, fields in expect.items():
        missing = [f for f in fields if f not in cls.__slots__]
        assert not missing, '%s lacks %s' % (cls._type, missing)
    assert sm_msg.Object._slot_types[sm_msg.Object.__slots__.index('id')] == 'uint32'
    assert sm_msg.Detection._slot_types[sm_msg.Detection.__slots__.index('box')] == \
        'sensor_msgs/RegionOfInterest'
