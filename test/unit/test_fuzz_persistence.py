"""Fuzz tests (hypothesis) of saved maps (semantic_mapping.world.persistence): a map of random
objects (any label text, any cloud size) round-trips exactly and keeps its IDs and next ID; a
corrupted or partial map (any JSON value replaced or removed, truncated or garbled files, PLY
headers and bodies mangled) gives a MapFormatError that names the problem, never another
exception and never a partial map. Settings: ``fuzz_common``."""

import json
import os
import tempfile

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fuzz_common import fuzz, rotations
from semantic_mapping.types import OrientedBox
from semantic_mapping.world import WorldConfig, WorldModel
from semantic_mapping.world import LabelVote, MappedObject
from semantic_mapping.world.persistence import INDEX, MapFormatError, read_map, save_map

text = st.text(max_size=12)


@st.composite
def mapped_objects(draw, oid):
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    n = draw(st.integers(0, 30))
    pts = (rng.normal(0, 1, (n, 3)) * draw(st.sampled_from([1e-3, 1.0, 1e3]))).astype(np.float32)
    labels = draw(st.lists(text, min_size=1, max_size=3, unique=True))
    votes = {lb: LabelVote(count=draw(st.integers(1, 50)), max_score=draw(st.floats(0, 1)),
                           total_score=draw(st.floats(0, 50)), class_id=draw(st.integers(-1, 99)))
             for lb in labels}
    first = draw(st.floats(0.0, 1e9))
    return MappedObject(
        id=oid, points=pts, centroid=pts.astype(np.float64).mean(axis=0) if n else np.zeros(3),
        box=OrientedBox(rng.normal(0, 5, 3), draw(rotations()), rng.uniform(0.005, 3, 3)),
        votes=votes, label=labels[0], class_id=votes[labels[0]].class_id,
        score=draw(st.floats(0, 1)), track_ids=sorted(draw(st.sets(st.integers(0, 10**6),
                                                                   max_size=4))),
        track_id=draw(st.integers(-1, 10**6)), first_seen=first,
        last_seen=first + draw(st.floats(0.0, 1e5)), n_detections=draw(st.integers(1, 10**6)),
        stamps=draw(st.lists(st.floats(0.0, 1e9), max_size=5)), confirmed=draw(st.booleans()),
        dynamic=draw(st.booleans()))


@st.composite
def maps(draw):
    ids = draw(st.lists(st.integers(1, 10**9), unique=True, max_size=5))
    return [draw(mapped_objects(i)) for i in ids], draw(st.integers(0, 10**9 + 10))


@fuzz(20)
@given(maps(), text)
def test_map_round_trip(case, frame_id):
    objects, next_id = case
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, 'map')
        save_map(path, objects, frame_id=frame_id, next_id=next_id)
        saved = read_map(path)
    assert saved.frame_id == frame_id
    assert saved.next_id > max([o.id for o in objects] + [next_id - 1, 0])
    assert [o.id for o in saved.objects] == sorted(o.id for o in objects)
    by_id = {o.id: o for o in objects}
    for o in saved.objects:
        a = by_id[o.id]
        np.testing.assert_array_equal(o.points, a.points)
        assert (o.label, o.class_id, o.score, o.track_ids, o.track_id, o.first_seen, o.last_seen,
                o.n_detections, o.stamps, o.confirmed, o.dynamic) == \
            (a.label, a.class_id, a.score, a.track_ids, a.track_id, a.first_seen, a.last_seen,
             a.n_detections, a.stamps, a.confirmed, a.dynamic)
        assert o.votes == a.votes
        np.testing.assert_array_equal(o.box.R, a.box.R)
        np.testing.assert_array_equal(o.box.center, a.box.center)
    # loading into a map that has objects: IDs stay unique, the next ID is above all of them
    model = WorldModel(WorldConfig())
    model.load(saved.objects, replace=True, next_id=saved.next_id)
    ids = model.load(saved.objects, replace=False, next_id=saved.next_id)
    all_ids = model.ids()
    assert len(all_ids) == len(set(all_ids)) == 2 * len(objects)
    assert not set(ids) & {o.id for o in objects}
    assert model.next_id > max(all_ids + [saved.next_id - 1])


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | text,
    lambda children: st.lists(children, max_size=3) | st.dictionaries(text, children, max_size=3),
    max_leaves=6)


def paths(doc, prefix=()):
    """Every (container, key) position in a JSON document."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((doc, k))
            out += paths(v)
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append((doc, i))
            out += paths(v)
    return out


def read_or_format_error(path):
    """read_map's result, or None after a MapFormatError with a message (nothing else)."""
    try:
        return read_map(path)
    except MapFormatError as exc:
        assert str(exc).strip()
        return None


@st.composite
def small_maps(draw):
    ids = draw(st.lists(st.integers(1, 99), unique=True, min_size=1, max_size=3))
    return [draw(mapped_objects(i)) for i in ids]


@fuzz(60)
@given(small_maps(), st.data())
def test_corrupted_index_gives_map_format_error(objects, data):
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, 'map')
        save_map(path, objects, next_id=0)
        index = os.path.join(path, INDEX)
        with open(index) as f:
            doc = json.load(f)
        how = data.draw(st.sampled_from(['replace', 'delete', 'truncate', 'bytes', 'dup_id']))
        if how in ('replace', 'delete'):
            where = paths(doc)
            container, key = where[data.draw(st.integers(0, len(where) - 1))]
            if how == 'replace':
                container[key] = data.draw(json_values)
            else:
                del container[key]
            raw = json.dumps(doc).encode()
        elif how == 'dup_id':
            doc['objects'].append(dict(doc['objects'][0]))
            raw = json.dumps(doc).encode()
        else:
            raw = open(index, 'rb').read()
            if how == 'truncate':
                raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
            else:
                pos = data.draw(st.integers(0, len(raw) - 1))
                raw = raw[:pos] + data.draw(st.binary(min_size=1, max_size=4)) + raw[pos + 1:]
        with open(index, 'wb') as f:
            f.write(raw)
        saved = read_or_format_error(path)
        if how == 'dup_id':
            assert saved is None
        if saved is not None:          # a harmless change (or an entry removed): a usable map
            assert {o.id for o in saved.objects} <= {o.id for o in objects}
            if how not in ('replace', 'delete'):
                assert len(saved.objects) == len(objects)
            model = WorldModel(WorldConfig())
            model.load(saved.objects, next_id=saved.next_id)


@fuzz(50)
@given(small_maps(), st.data())
def test_corrupted_cloud_file_gives_map_format_error(objects, data):
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, 'map')
        save_map(path, objects)
        o = objects[data.draw(st.integers(0, len(objects) - 1))]
        ply = os.path.join(path, 'object_%d.ply' % o.id)
        raw = open(ply, 'rb').read()
        head = raw.index(b'end_header\n') + len(b'end_header\n')
        how = data.draw(st.sampled_from(['truncate', 'bytes', 'header_line', 'missing', 'nan']))
        if how == 'truncate':
            raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
        elif how == 'bytes':
            pos = data.draw(st.integers(0, len(raw) - 1))
            raw = raw[:pos] + data.draw(st.binary(min_size=1, max_size=6)) + raw[pos + 1:]
        elif how == 'header_line':
            lines = raw[:head].split(b'\n')
            i = data.draw(st.integers(0, len(lines) - 1))
            lines[i] = data.draw(st.sampled_from([
                b'format ascii 1.0', b'format binary_big_endian 1.0', b'element vertex -1',
                b'element vertex 99999999999', b'element face 3', b'property list uchar int x',
                b'property double x', b'property float x', b'property int8 w', b'',
                b'element vertex', b'format', b'\xff\xfe']))
            raw = b'\n'.join(lines) + raw[head:]
        elif how == 'nan':
            body = np.frombuffer(raw[head:], '<f4').copy()
            if body.size:
                body[data.draw(st.integers(0, body.size - 1))] = np.nan
            raw = raw[:head] + body.tobytes()
        if how == 'missing':
            os.remove(ply)
        else:
            with open(ply, 'wb') as f:
                f.write(raw)
        saved = read_or_format_error(path)
        if how == 'missing' or (how == 'nan' and o.points.shape[0]):
            assert saved is None, 'a map with a %s cloud was read' % how
        if saved is not None:
            assert len(saved.objects) == len(objects)
            for s in saved.objects:
                assert s.points.dtype == np.float32 and np.isfinite(s.points).all()
