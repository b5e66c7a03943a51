"""Fuzz tests (hypothesis) of the message conversions (semantic_mapping.ros.conversions).

Round trips through the wire format (genpy serialize / deserialize): images of every supported
encoding with random sizes, row padding and byte order; depth; PointCloud2 with any x/y/z
layout; Detection / DetectionArray and Object messages with random contents. Malformed
messages (unknown encodings, short steps, truncated data, PointField types outside 1..8, fields
past point_step, padded or short row_step, stamps ROS time cannot hold) give a
:class:`ConversionError` (a ValueError) with a message, never another
exception: that is the one the nodes catch. Settings: ``fuzz_common``.
"""

import io
import string

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fuzz_common import fuzz, rotations
from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.msg import Detection, DetectionArray
from semantic_mapping.ros import conversions as conv
from semantic_mapping.ros.conversions import ConversionError
from semantic_mapping.types import DetectionFrame, Instance, ObjectRecord, OrientedBox
from sensor_msgs.msg import Image, PointCloud2, PointField

ENCODINGS = sorted(conv.IMAGE_ENCODINGS)
COLOUR = ('rgb8', 'bgr8', 'rgba8', 'bgra8', 'mono8', '8UC1', '8UC3')


def wire(msg):
    """The message after serialization and deserialization (what a subscriber gets)."""
    buf = io.BytesIO()
    msg.serialize(buf)
    out = type(msg)()
    out.deserialize(buf.getvalue())
    return out


def pixels(encoding, h, w):
    dtype, channels = conv.IMAGE_ENCODINGS[encoding]
    shape = (h, w) if channels == 1 else (h, w, channels)
    if dtype.kind == 'f':
        return arrays(dtype, shape, elements=st.floats(width=32, allow_nan=False))
    return arrays(dtype, shape)


@st.composite
def images(draw):
    enc = draw(st.sampled_from(ENCODINGS))
    h, w = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    return enc, draw(pixels(enc, h, w))


def expect_conversion_error(fn, *args):
    """Call fn; it either returns or raises ConversionError with a message. Returns the result
    or None."""
    try:
        return fn(*args)
    except ConversionError as exc:
        assert str(exc).strip(), 'ConversionError without a message'
        return None


# --------------------------------------------------------------------------------------- images

@fuzz(80)
@given(images())
def test_image_round_trip_every_encoding(case):
    enc, arr = case
    msg = wire(conv.numpy_to_image(arr, enc))
    assert (msg.height, msg.width, msg.encoding) == (arr.shape[0], arr.shape[1], enc)
    back = conv.image_to_numpy(msg)
    assert back.dtype == arr.dtype and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)
    if enc in COLOUR:
        rgb, bgr = conv.image_to_rgb(msg), conv.image_to_bgr(msg)
        assert rgb.shape == bgr.shape == arr.shape[:2] + (3,) and rgb.dtype == np.uint8
        np.testing.assert_array_equal(rgb, bgr[:, :, ::-1])
        if enc in ('rgb8', 'rgba8', '8UC3'):
            np.testing.assert_array_equal(rgb, arr[:, :, :3])
        elif enc in ('bgr8', 'bgra8'):
            np.testing.assert_array_equal(bgr, arr[:, :, :3])
        else:
            np.testing.assert_array_equal(rgb, np.repeat(arr[:, :, None], 3, axis=2))
    else:
        with pytest.raises(ConversionError):
            conv.image_to_rgb(msg)


@fuzz(80)
@given(images(), st.integers(0, 9), st.booleans(), st.integers(0, 2**16))
def test_image_with_row_padding_and_any_byte_order(case, pad, big, seed):
    """A publisher's image with padded rows (step > width x pixel size, also odd padding) in
    either byte order decodes to the same pixels."""
    enc, arr = case
    dtype, channels = conv.IMAGE_ENCODINGS[enc]
    h, w = arr.shape[:2]
    row = np.ascontiguousarray(arr, dtype=dtype.newbyteorder('>' if big else '<'))
    row = row.reshape(h, -1).view(np.uint8).reshape(h, -1)
    junk = np.random.default_rng(seed).integers(0, 256, (h, pad), dtype=np.uint8)
    data = np.concatenate([row, junk], axis=1).tobytes()
    msg = wire(Image(height=h, width=w, encoding=enc, is_bigendian=int(big),
                     step=row.shape[1] + pad, data=data))
    back = conv.image_to_numpy(msg)
    assert back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)


@fuzz(100)
@given(st.sampled_from(ENCODINGS + ['bayer_rggb8', '16SC1', '', 'RGB8', '32FC3', 'jpeg']),
       st.integers(0, 9), st.integers(0, 9), st.integers(0, 80), st.integers(0, 400),
       st.booleans())
def test_malformed_image_gives_conversion_error(enc, h, w, step, nbytes, big):
    msg = Image(height=h, width=w, encoding=enc, step=step, is_bigendian=int(big),
                data=bytes(nbytes))
    for fn in (conv.image_to_numpy, conv.image_to_rgb, conv.image_to_bgr, conv.image_to_depth):
        out = expect_conversion_error(fn, msg)
        if out is not None:
            assert out.shape[:2] == (h, w)
    if enc not in conv.IMAGE_ENCODINGS or h == 0 or w == 0 or nbytes < step * h:
        with pytest.raises(ConversionError):
            conv.image_to_numpy(msg)


@fuzz(60)
@given(st.one_of(arrays(np.uint16, st.tuples(st.integers(1, 10), st.integers(1, 10))),
                 arrays(np.float32, st.tuples(st.integers(1, 10), st.integers(1, 10)))))
def test_depth_round_trip_with_nan_and_inf(depth):
    msg = wire(conv.depth_to_image(depth))
    assert msg.encoding == ('16UC1' if depth.dtype == np.uint16 else '32FC1')
    back = conv.image_to_depth(msg)
    assert back.dtype == depth.dtype
    np.testing.assert_array_equal(back, depth)      # NaN == NaN here


@fuzz(20)
@given(arrays(st.sampled_from([np.int8, np.uint8, np.int32, np.float64, np.bool_]), (3, 4)))
def test_depth_of_another_dtype_gives_conversion_error(depth):
    with pytest.raises(ConversionError):
        conv.depth_to_image(depth)


# --------------------------------------------------------------------------------- point clouds

finite_or_not = st.one_of(st.floats(-1e4, 1e4, width=32),
                          st.sampled_from([np.nan, np.inf, -np.inf]))


@fuzz(60)
@given(arrays(np.float32, st.tuples(st.integers(0, 40), st.just(3)), elements=finite_or_not),
       st.booleans(), st.integers(0, 2**16))
def test_point_cloud_round_trip(points, with_rgb, seed):
    rgb = np.random.default_rng(seed).integers(0, 256, points.shape, dtype=np.uint8) \
        if with_rgb else None
    msg = wire(conv.points_to_cloud(points, conv.make_header(1.5, 'map'), rgb))
    assert msg.width * msg.height == points.shape[0]
    np.testing.assert_array_equal(conv.cloud_to_points(msg, skip_nans=False), points)
    finite = points[np.isfinite(points).all(axis=1)]
    np.testing.assert_array_equal(conv.cloud_to_points(msg), finite)
    if with_rgb:
        raw = np.frombuffer(msg.data, dtype='<u4').reshape(-1, 4)[:, 3]
        np.testing.assert_array_equal((raw >> 16) & 255, rgb[:, 0])
        np.testing.assert_array_equal(raw & 255, rgb[:, 2])


_PF = {PointField.INT8: 'i1', PointField.UINT8: 'u1', PointField.INT16: 'i2',
       PointField.UINT16: 'u2', PointField.INT32: 'i4', PointField.UINT32: 'u4',
       PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}


@st.composite
def cloud_layouts(draw):
    """x, y, z (and maybe other fields) of any datatype at any non-overlapping offsets."""
    names = list('xyz') + draw(st.lists(st.sampled_from(['rgb', 'intensity', 'ring', 't']),
                                        unique=True, max_size=2))
    names = draw(st.permutations(names))
    fields, offset = [], 0
    for name in names:
        dt = draw(st.sampled_from(sorted(_PF)))
        offset += draw(st.integers(0, 3))
        fields.append((name, offset, dt))
        offset += np.dtype(_PF[dt]).itemsize
    point_step = offset + draw(st.integers(0, 5))
    return fields, point_step


@fuzz(80)
@given(cloud_layouts(), st.integers(0, 6), st.integers(1, 4), st.booleans(), st.integers(0, 2**16))
def test_cloud_to_points_reads_any_layout(layout, width, height, big, seed):
    fields, point_step = layout
    e = '>' if big else '<'
    dtype = np.dtype({'names': [f[0] for f in fields],
                      'formats': [e + _PF[f[2]] for f in fields],
                      'offsets': [f[1] for f in fields], 'itemsize': point_step})
    rng = np.random.default_rng(seed)
    n = width * height
    rec = np.zeros(n, dtype=dtype)
    for name, _, dt in fields:
        kind = np.dtype(_PF[dt])
        if kind.kind == 'f':
            rec[name] = rng.uniform(-100, 100, n)
        else:
            info = np.iinfo(kind)
            rec[name] = rng.integers(max(info.min, -100), min(info.max, 100) + 1, n)
    msg = PointCloud2(height=height, width=width, is_bigendian=big, point_step=point_step,
                      row_step=point_step * width, is_dense=False, data=rec.tobytes(),
                      fields=[PointField(name, off, dt, 1) for name, off, dt in fields])
    pts = conv.cloud_to_points(wire(msg))
    assert pts.dtype == np.float32 and pts.shape == (n, 3)
    for k, c in enumerate('xyz'):
        np.testing.assert_array_equal(pts[:, k], rec[c].astype(np.float32))


@fuzz(60)
@given(cloud_layouts(), st.integers(1, 5), st.integers(2, 4), st.integers(1, 7))
def test_organized_cloud_with_row_padding(layout, width, height, pad):
    """row_step > width x point_step (padded rows of an organized cloud) is read row by row."""
    fields, point_step = layout
    dtype = np.dtype({'names': [f[0] for f in fields], 'formats': ['<' + _PF[f[2]] for f in fields],
                      'offsets': [f[1] for f in fields], 'itemsize': point_step})
    rec = np.zeros((height, width), dtype=dtype)
    for k, c in enumerate('xyz'):
        rec[c] = (np.arange(width * height).reshape(height, width) % 50) + k
    rows = np.concatenate([rec.view(np.uint8).reshape(height, -1),
                           np.full((height, pad), 255, np.uint8)], axis=1)
    msg = PointCloud2(height=height, width=width, is_bigendian=False, point_step=point_step,
                      row_step=point_step * width + pad, is_dense=True, data=rows.tobytes(),
                      fields=[PointField(name, off, dt, 1) for name, off, dt in fields])
    pts = conv.cloud_to_points(wire(msg))
    assert pts.shape == (width * height, 3)
    for k, c in enumerate('xyz'):
        np.testing.assert_array_equal(pts[:, k], rec[c].reshape(-1).astype(np.float32))


@fuzz(100)
@given(st.lists(st.tuples(st.sampled_from(['x', 'y', 'z', 'rgb']), st.integers(0, 24),
                          st.integers(0, 9), st.integers(0, 2)), max_size=5),
       st.integers(0, 24), st.integers(0, 5), st.integers(0, 3), st.integers(0, 200),
       st.booleans())
def test_malformed_cloud_gives_conversion_error(fields, point_step, width, height, nbytes, big):
    """Unknown datatypes, fields past point_step, zero point_step, missing fields, short data:
    a ConversionError (the world node skips that object), never another exception."""
    msg = PointCloud2(height=height, width=width, is_bigendian=big, point_step=point_step,
                      row_step=point_step * width, data=bytes(nbytes),
                      fields=[PointField(n, o, d, c) for n, o, d, c in fields])
    out = expect_conversion_error(conv.cloud_to_points, msg)
    if out is not None:
        assert out.dtype == np.float32 and out.ndim == 2 and out.shape[1] == 3
        assert out.shape[0] <= width * height


# ----------------------------------------------------------------------------------- detections

labels = st.text(alphabet=string.printable + 'äöü中文 \x00', max_size=20)


@st.composite
def instances(draw, max_w=40, max_h=30):
    w, h = draw(st.integers(0, 12)), draw(st.integers(0, 12))
    return Instance(class_id=draw(st.integers(-2**31, 2**31 - 1)), label=draw(labels),
                    score=draw(st.floats(width=32)),
                    box=(draw(st.integers(0, max_w)), draw(st.integers(0, max_h)), w, h),
                    mask=draw(arrays(np.bool_, (h, w))),
                    track_id=draw(st.integers(-2**31, 2**31 - 1)))


def same_score(a, b):
    return (np.isnan(a) and np.isnan(b)) or np.float32(a) == np.float32(b)


@fuzz(80)
@given(instances())
def test_detection_round_trip(inst):
    back = conv.msg_to_instance(wire(conv.instance_to_msg(inst)))
    assert (back.class_id, back.label, back.box, back.track_id) == \
        (inst.class_id, inst.label, tuple(inst.box), inst.track_id)
    assert same_score(back.score, inst.score)
    assert back.mask.dtype == np.bool_
    np.testing.assert_array_equal(back.mask, inst.mask)


@st.composite
def detection_frames(draw):
    w, h = draw(st.integers(1, 24)), draw(st.integers(1, 24))
    intr = CameraIntrinsics(fx=draw(st.floats(1.0, 1e3)), fy=draw(st.floats(1.0, 1e3)),
                            cx=draw(st.floats(-50, 50)), cy=draw(st.floats(-50, 50)),
                            width=w, height=h)
    depth = draw(st.one_of(arrays(np.uint16, (h, w)), arrays(np.float32, (h, w))))
    return DetectionFrame(stamp=draw(st.floats(0.0, 2e9)), frame_id=draw(labels),
                          instances=draw(st.lists(instances(w, h), max_size=4)), depth=depth,
                          intrinsics=intr)


@fuzz(40)
@given(detection_frames())
def test_detection_array_round_trip(frame):
    back = conv.msg_to_frame(wire(conv.frame_to_msg(frame, seq=3)))
    assert back.frame_id == frame.frame_id
    assert back.stamp == pytest.approx(frame.stamp, abs=2e-6)
    assert len(back.instances) == len(frame.instances)
    for a, b in zip(frame.instances, back.instances):
        assert (a.label, tuple(a.box), a.track_id) == (b.label, b.box, b.track_id)
        np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(back.depth, frame.depth)
    for k in ('fx', 'fy', 'cx', 'cy', 'width', 'height'):
        assert getattr(back.intrinsics, k) == getattr(frame.intrinsics, k)


@fuzz(80)
@given(st.integers(0, 6), st.integers(0, 6), st.integers(0, 6), st.integers(0, 6),
       st.sampled_from(ENCODINGS + ['bad']), st.integers(0, 100))
def test_malformed_detection_gives_conversion_error(bw, bh, mw, mh, enc, nbytes):
    """A mask that does not fit its box, of another encoding or truncated."""
    det = Detection(label='cup', score=0.5)
    det.box.width, det.box.height = bw, bh
    det.mask = Image(height=mh, width=mw, encoding=enc, step=mw, data=bytes(nbytes))
    out = expect_conversion_error(conv.msg_to_instance, det)
    if out is not None:
        assert out.mask.shape == (bh, bw) and out.mask.dtype == np.bool_
    msg = DetectionArray(detections=[det])
    msg.camera_info.width, msg.camera_info.height = 4, 3
    msg.camera_info.K = [0.0] * 9              # no intrinsics
    with pytest.raises(ConversionError):
        conv.msg_to_frame(msg)


# -------------------------------------------------------------------------------------- objects

@st.composite
def object_records(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    n = draw(st.integers(0, 50))
    pts = (rng.normal(0, 1, (n, 3)) * draw(st.sampled_from([0.01, 1.0, 100.0]))).astype(np.float32)
    first = draw(st.floats(0.0, 2e9))
    return ObjectRecord(
        label=draw(labels), class_id=draw(st.integers(-2**31, 2**31 - 1)),
        score=draw(st.floats(0.0, 1.0)), points=pts,
        centroid=rng.normal(0, 10, 3), frame_id=draw(labels),
        box=OrientedBox(rng.normal(0, 10, 3), draw(rotations()), rng.uniform(0, 5, 3)),
        stamp=draw(st.floats(0.0, 2e9)), track_id=draw(st.integers(-2**31, 2**31 - 1)),
        id=draw(st.integers(0, 2**32 - 1)), first_seen=first,
        last_seen=first + draw(st.floats(0.0, 1e6)), n_detections=draw(st.integers(0, 2**32 - 1)),
        confirmed=draw(st.booleans()), dynamic=draw(st.booleans()))


@fuzz(80)
@given(object_records(), st.booleans())
def test_object_round_trip(rec, with_cloud):
    back = conv.msg_to_object(wire(conv.object_to_msg(rec, include_cloud=with_cloud)))
    for k in ('label', 'class_id', 'frame_id', 'track_id', 'id', 'n_detections', 'confirmed',
              'dynamic'):
        assert getattr(back, k) == getattr(rec, k), k
    assert np.float32(back.score) == np.float32(rec.score)
    for k in ('stamp', 'first_seen', 'last_seen'):
        assert getattr(back, k) == pytest.approx(getattr(rec, k), abs=2e-6), k
    np.testing.assert_allclose(back.centroid, rec.centroid, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.box.center, rec.box.center, atol=1e-12)
    np.testing.assert_allclose(back.box.extent, rec.box.extent, atol=1e-12)
    np.testing.assert_allclose(back.box.R, rec.box.R, atol=1e-9)
    if with_cloud:
        np.testing.assert_array_equal(back.points, rec.points)
    else:
        assert back.points.shape == (0, 3)


@fuzz(40)
@given(object_records(), st.sampled_from(['stamp', 'first_seen', 'last_seen']),
       st.sampled_from([float('nan'), -1.0, float('inf'), 5e9, 1e300]))
def test_object_with_stamps_out_of_range_still_gives_a_message(rec, field, value):
    """Stamps ROS time cannot hold (negative, NaN, inf, beyond 2**32 s) become a message that
    can be published (or a ConversionError), never another exception."""
    setattr(rec, field, value)
    msg = expect_conversion_error(conv.object_to_msg, rec)
    if msg is not None:
        back = conv.msg_to_object(wire(msg))
        assert np.isfinite(getattr(back, field))


@fuzz(40)
@given(detection_frames(), st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6),
                                              st.sampled_from(ENCODINGS + ['bad']),
                                              st.integers(0, 60)), max_size=4),
       st.randoms(use_true_random=False))
def test_bad_detections_are_skipped_not_fatal(frame, bad, rnd):
    """msg_to_frame_skipping keeps every good detection in order and names every bad one."""
    msg = conv.frame_to_msg(frame)
    good = list(msg.detections)
    for bw, bh, enc, nbytes in bad:
        det = Detection(label='bad', score=0.1)
        det.box.width, det.box.height = bw, bh
        det.mask = Image(height=bh + 1, width=bw, encoding=enc, step=bw, data=bytes(nbytes))
        msg.detections.insert(rnd.randint(0, len(msg.detections)), det)
    out, skipped = conv.msg_to_frame_skipping(wire(msg))
    assert len(out.instances) + len(skipped) == len(msg.detections)
    assert len(out.instances) >= len(good)
    assert all(isinstance(i, int) and why.strip() for i, why in skipped)
    assert [msg.detections[i].label for i, _ in skipped] == ['bad'] * len(skipped)
    kept = [i for i in out.instances if i.label != 'bad' or i.score != np.float32(0.1)]
    assert len(kept) == len(good)
    for a, b in zip(frame.instances, kept):
        assert (a.label, tuple(a.box)) == (b.label, b.box)
        np.testing.assert_array_equal(a.mask, b.mask)
