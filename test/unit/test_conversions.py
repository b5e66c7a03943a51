"""Message <-> array conversions (no master needed)."""

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField
from std_msgs.msg import Header

from semantic_mapping.geometry import CameraIntrinsics, quaternion_to_rotation
from semantic_mapping.ros import conversions as cv
from semantic_mapping.types import DetectionFrame, Instance, ObjectRecord, OrientedBox

RNG = np.random.default_rng(7)


@pytest.mark.parametrize('encoding,dtype,channels', [
    ('rgb8', np.uint8, 3), ('bgr8', np.uint8, 3), ('rgba8', np.uint8, 4), ('bgra8', np.uint8, 4),
    ('mono8', np.uint8, 1), ('16UC1', np.uint16, 1), ('32FC1', np.float32, 1),
    ('32SC1', np.int32, 1)])
def test_image_roundtrip(encoding, dtype, channels):
    shape = (5, 7) if channels == 1 else (5, 7, channels)
    arr = (RNG.random(shape) * 200).astype(dtype)
    msg = cv.numpy_to_image(arr, encoding)
    assert msg.step == 7 * channels * np.dtype(dtype).itemsize
    back = cv.image_to_numpy(msg)
    assert back.dtype == dtype and back.shape == shape
    np.testing.assert_array_equal(back, arr)


def test_padded_rows_are_cropped():
    arr = np.arange(4 * 3, dtype=np.uint16).reshape(4, 3)
    padded = np.zeros((4, 5), dtype=np.uint16)
    padded[:, :3] = arr
    msg = Image(height=4, width=3, encoding='16UC1', step=10, data=padded.tobytes())
    np.testing.assert_array_equal(cv.image_to_numpy(msg), arr)


def test_odd_step_padding():
    arr = np.arange(6, dtype=np.uint16).reshape(2, 3)
    raw = b''.join(row.tobytes() + b'\x00' for row in arr)  # step 7: not a multiple of 2
    msg = Image(height=2, width=3, encoding='16UC1', step=7, data=raw)
    np.testing.assert_array_equal(cv.image_to_numpy(msg), arr)


def test_big_endian_depth():
    arr = np.array([[1, 256], [1000, 65535]], dtype=np.uint16)
    msg = Image(height=2, width=2, encoding='16UC1', step=4, is_bigendian=1,
                data=arr.astype('>u2').tobytes())
    np.testing.assert_array_equal(cv.image_to_numpy(msg), arr)


def test_colour_orders():
    rgb = (RNG.random((3, 4, 3)) * 255).astype(np.uint8)
    for enc, arr in [('rgb8', rgb), ('bgr8', rgb[:, :, ::-1]),
                     ('rgba8', np.dstack([rgb, np.full((3, 4), 9, np.uint8)])),
                     ('bgra8', np.dstack([rgb[:, :, ::-1], np.full((3, 4), 9, np.uint8)]))]:
        msg = cv.numpy_to_image(arr, enc)
        np.testing.assert_array_equal(cv.image_to_rgb(msg), rgb)
        np.testing.assert_array_equal(cv.image_to_bgr(msg), rgb[:, :, ::-1])


@pytest.mark.parametrize('msg,fragment', [
    (Image(height=2, width=2, encoding='yuv422', step=4, data=b'\0' * 8), 'unsupported'),
    (Image(height=2, width=2, encoding='16UC1', step=3, data=b'\0' * 8), 'step'),
    (Image(height=2, width=2, encoding='16UC1', step=4, data=b'\0' * 7), 'truncated'),
    (Image(height=0, width=2, encoding='mono8', step=2, data=b''), 'zero size'),
])
def test_bad_images_raise_clear_errors(msg, fragment):
    with pytest.raises(cv.ConversionError, match=fragment):
        cv.image_to_numpy(msg)


def test_camera_info():
    intr = CameraIntrinsics(585.0, 586.0, 320.0, 240.0, 640, 480)
    back = cv.intrinsics_from_camera_info(cv.camera_info_from_intrinsics(intr))
    assert back == intr
    with pytest.raises(cv.ConversionError, match='focal length'):
        cv.intrinsics_from_camera_info(CameraInfo(width=640, height=480))


def test_camera_info_distortion_is_read_and_zero_d_is_pinhole():
    info = cv.camera_info_from_intrinsics(CameraIntrinsics(585.0, 586.0, 320.0, 240.0, 640, 480))
    assert (info.distortion_model, list(info.D)) == ('plumb_bob', [0.0] * 5)
    assert cv.intrinsics_from_camera_info(info).D == ()      # D all zero: no distortion
    info.D = [-0.2, 0.05, 0.001, 0.0, 0.0]
    intr = cv.intrinsics_from_camera_info(info)
    assert intr.distorted and intr.distortion_model == 'plumb_bob'
    assert intr.D == (-0.2, 0.05, 0.001, 0.0, 0.0)
    assert cv.intrinsics_from_camera_info(info, distortion=False) == intr.pinhole()
    back = cv.camera_info_from_intrinsics(intr)
    assert back.distortion_model == 'plumb_bob' and tuple(back.D) == intr.D
    assert cv.intrinsics_from_camera_info(back) == intr
    # an empty model name and D: pinhole; an unknown model with zero D: pinhole too
    assert cv.intrinsics_from_camera_info(CameraInfo(
        width=640, height=480, K=info.K, distortion_model='', D=[])).D == ()
    assert not cv.intrinsics_from_camera_info(CameraInfo(
        width=640, height=480, K=info.K, distortion_model='fisheye624', D=[0.0] * 4)).distorted
    # an unknown model with non-zero D converts (the detection node needs no projection) and
    # is refused where projection needs it, naming the model
    odd = cv.intrinsics_from_camera_info(CameraInfo(
        width=640, height=480, K=info.K, distortion_model='fisheye624', D=[0.1] * 4))
    assert odd.distortion_model == 'fisheye624'
    with pytest.raises(ValueError, match="'fisheye624' with non-zero D is not supported"):
        odd.validate()


def test_point_cloud_roundtrip_with_and_without_rgb():
    pts = RNG.normal(size=(100, 3)).astype(np.float32)
    header = Header(frame_id='map')
    msg = cv.points_to_cloud(pts, header)
    assert msg.width == 100 and msg.point_step == 12
    np.testing.assert_array_equal(cv.cloud_to_points(msg), pts)
    rgb = (RNG.random((100, 3)) * 255).astype(np.uint8)
    msg = cv.points_to_cloud(pts, header, rgb)
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'rgb']
    np.testing.assert_array_equal(cv.cloud_to_points(msg), pts)
    packed = np.frombuffer(msg.data, dtype='<f4').reshape(100, 4)[:, 3].view('<u4')
    np.testing.assert_array_equal((packed >> 16) & 255, rgb[:, 0])
    assert cv.cloud_to_points(cv.points_to_cloud(np.zeros((0, 3)), header)).shape == (0, 3)


def test_cloud_with_foreign_layout_and_nans():
    # x,y,z after an intensity field, float64, with a NaN point
    dt = np.dtype([('i', '<f4'), ('x', '<f8'), ('y', '<f8'), ('z', '<f8')])
    rec = np.zeros(3, dtype=dt)
    rec['x'], rec['y'], rec['z'] = [1, 2, np.nan], [3, 4, 5], [6, 7, 8]
    msg = PointCloud2(height=1, width=3, point_step=dt.itemsize, row_step=3 * dt.itemsize,
                      data=rec.tobytes(), fields=[
                          PointField('i', 0, PointField.FLOAT32, 1),
                          PointField('x', 4, PointField.FLOAT64, 1),
                          PointField('y', 12, PointField.FLOAT64, 1),
                          PointField('z', 20, PointField.FLOAT64, 1)])
    np.testing.assert_array_equal(cv.cloud_to_points(msg), [[1, 3, 6], [2, 4, 7]])
    assert cv.cloud_to_points(msg, skip_nans=False).shape == (3, 3)


def _xyz_fields(z_offset=8, datatype=PointField.FLOAT32):
    return [PointField('x', 0, PointField.FLOAT32, 1), PointField('y', 4, PointField.FLOAT32, 1),
            PointField('z', z_offset, datatype, 1)]


@pytest.mark.parametrize('fields, step, fragment', [
    (_xyz_fields(datatype=0), 12, 'datatype 0'),
    (_xyz_fields(z_offset=10), 12, 'does not fit point_step 12'),
    (_xyz_fields(), 0, 'does not fit point_step 0'),
])
def test_malformed_cloud_gives_a_conversion_error(fields, step, fragment):
    msg = PointCloud2(height=1, width=2, fields=fields, point_step=step, row_step=step * 2,
                      data=bytes(64))
    with pytest.raises(cv.ConversionError, match=fragment):
        cv.cloud_to_points(msg)
    short = PointCloud2(height=1, width=4, fields=_xyz_fields(), point_step=12, row_step=48,
                        data=bytes(47))
    with pytest.raises(cv.ConversionError, match='truncated'):
        cv.cloud_to_points(short)


def test_organized_cloud_with_padded_rows():
    pts = np.arange(12, dtype='<f4').reshape(2, 2, 3)
    data = np.full((2, 36), 255, np.uint8)          # 2 rows of 2 points (16 bytes each) + 4 pad
    for r in range(2):
        for c in range(2):
            data[r, c * 16:c * 16 + 12] = pts[r, c].view(np.uint8)
    msg = PointCloud2(height=2, width=2, fields=_xyz_fields(), point_step=16, row_step=36,
                      data=data.tobytes())
    np.testing.assert_array_equal(cv.cloud_to_points(msg, skip_nans=False), pts.reshape(4, 3))
    msg.row_step = 20                                 # shorter than a row
    with pytest.raises(cv.ConversionError, match='row_step 20'):
        cv.cloud_to_points(msg)


def test_big_endian_cloud_takes_the_general_path():
    pts = RNG.normal(size=(5, 3)).astype('>f4')
    msg = PointCloud2(height=1, width=5, fields=_xyz_fields(), point_step=12, row_step=60,
                      is_bigendian=True, data=pts.tobytes())
    np.testing.assert_array_equal(cv.cloud_to_points(msg), pts.astype(np.float32))


def test_stamps_ros_time_cannot_hold_are_clamped():
    assert cv.sec_to_stamp(float('nan')).to_sec() == 0.0
    assert cv.sec_to_stamp(-1.0).to_sec() == 0.0
    for sec in (float('inf'), 5e9, 4294967295.9999999999):
        t = cv.sec_to_stamp(sec)
        assert (t.secs, t.nsecs) == (4294967295, 999999999)
    assert cv.sec_to_stamp(1700000000.25).to_sec() == pytest.approx(1700000000.25)
    import io
    rec = ObjectRecord(label='cup', class_id=41, score=0.5, points=np.zeros((0, 3), np.float32),
                       centroid=np.zeros(3), box=OrientedBox.empty(), stamp=float('inf'))
    cv.object_to_msg(rec).serialize(io.BytesIO())       # a publishable message


def test_transform_and_pose_roundtrip():
    R = quaternion_to_rotation(0.1, -0.3, 0.5, 0.8)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [1.0, -2.0, 0.5]
    np.testing.assert_allclose(cv.transform_to_matrix(cv.matrix_to_transform(T)), T, atol=1e-12)
    np.testing.assert_allclose(cv.pose_to_matrix(cv.matrix_to_pose(T)), T, atol=1e-12)


def _instance(track_id=3):
    mask = np.zeros((4, 6), dtype=bool)
    mask[1:3, 2:5] = True
    return Instance(class_id=56, label='chair', score=0.75, box=(10, 20, 6, 4), mask=mask,
                    track_id=track_id)


def test_detection_frame_roundtrip():
    depth = (RNG.random((48, 64)) * 5000).astype(np.uint16)
    frame = DetectionFrame(stamp=12.5, frame_id='camera_color_optical_frame',
                           instances=[_instance(3), _instance(-1)], depth=depth,
                           intrinsics=CameraIntrinsics(50.0, 50.0, 32.0, 24.0, 64, 48))
    back = cv.msg_to_frame(cv.frame_to_msg(frame))
    assert back.stamp == pytest.approx(12.5) and back.frame_id == frame.frame_id
    assert back.intrinsics == frame.intrinsics
    np.testing.assert_array_equal(back.depth, depth)
    for a, b in zip(frame.instances, back.instances):
        assert (a.class_id, a.label, a.box, a.track_id) == (b.class_id, b.label, b.box, b.track_id)
        assert b.score == pytest.approx(a.score)
        np.testing.assert_array_equal(a.mask, b.mask)
    full = back.instances[0].full_mask(48, 64)
    assert full.sum() == 6 and full[21:23, 12:15].all()


def test_detection_mask_not_matching_box_is_rejected():
    det = cv.instance_to_msg(_instance())
    det.box.width = 5
    with pytest.raises(cv.ConversionError, match='cropped to the box'):
        cv.msg_to_instance(det)


def test_depth_size_mismatch_is_rejected():
    frame = DetectionFrame(stamp=1.0, frame_id='cam', instances=[],
                           depth=np.zeros((10, 10), np.float32),
                           intrinsics=CameraIntrinsics(5.0, 5.0, 5.0, 5.0, 12, 10))
    with pytest.raises(cv.ConversionError, match='registered'):
        cv.msg_to_frame(cv.frame_to_msg(frame))


def test_object_roundtrip():
    R = quaternion_to_rotation(0.0, 0.0, 0.38268343, 0.92387953)
    pts = RNG.normal(size=(50, 3)).astype(np.float32)
    rec = ObjectRecord(label='cup', class_id=41, score=0.9, points=pts,
                       centroid=pts.mean(axis=0).astype(np.float64),
                       box=OrientedBox(np.array([1.0, 2.0, 3.0]), R, np.array([0.1, 0.2, 0.3])),
                       frame_id='map', stamp=100.25, track_id=7, id=12, first_seen=90.0,
                       last_seen=100.25, n_detections=4, confirmed=True, dynamic=False)
    back = cv.msg_to_object(cv.object_to_msg(rec))
    np.testing.assert_array_equal(back.points, pts)
    np.testing.assert_allclose(back.box.R, R, atol=1e-7)
    np.testing.assert_allclose(back.box.extent, [0.1, 0.2, 0.3])
    assert (back.label, back.class_id, back.id, back.track_id, back.n_detections) == \
        ('cup', 41, 12, 7, 4)
    assert back.confirmed and not back.dynamic
    assert back.first_seen == pytest.approx(90.0) and back.stamp == pytest.approx(100.25)
    light = cv.object_to_msg(rec, include_cloud=False)
    assert light.cloud.width == 0 and len(light.cloud.data) == 0


# ------------------------------------------------------------------------- exact stamps
# 1700000000.123456789 s: float64 holds it only to ~0.2 us, so a stamp rebuilt from float
# seconds comes back with other nanoseconds (checked in the first test, so the others can fail)
EXACT = (1700000000, 123456789)


def exact():
    import rospy
    return rospy.Time(*EXACT)


def test_float_seconds_would_round_the_stamp():
    t = cv.sec_to_stamp(cv.stamp_to_sec(exact()))
    assert (t.secs, t.nsecs) != EXACT


def test_make_header_keeps_a_time_exactly_and_converts_seconds():
    import genpy
    h = cv.make_header(exact(), 'cam', seq=4)
    assert (h.stamp.secs, h.stamp.nsecs, h.frame_id, h.seq) == EXACT + ('cam', 4)
    g = cv.make_header(genpy.Time(*EXACT), 'cam')
    assert (g.stamp.secs, g.stamp.nsecs) == EXACT
    f = cv.make_header(12.25, 'map')
    assert (f.stamp.secs, f.stamp.nsecs) == (12, 250000000)
    assert cv.make_header(float('nan'), 'map').stamp.is_zero()     # sec_to_stamp's rules
    t = exact()
    assert cv.to_stamp(t) is t and cv.to_stamp(3.5).to_sec() == 3.5


def test_tf_message_is_at_the_exact_stamp():
    from semantic_mapping.camera.frames import FrameTransform
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    msg = cv.tf_message([FrameTransform('map', 'odom', T), FrameTransform('odom', 'base', np.eye(4))],
                        exact())
    assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == \
        [('map', 'odom'), ('odom', 'base')]
    assert all((t.header.stamp.secs, t.header.stamp.nsecs) == EXACT for t in msg.transforms)
    np.testing.assert_allclose(cv.transform_to_matrix(msg.transforms[0].transform), T)
    assert cv.tf_message([], exact()).transforms == []
    assert cv.tf_message([FrameTransform('a', 'b', T)], 2.5).transforms[0].header.stamp.to_sec() \
        == 2.5


def _record(**kw):
    pts = RNG.normal(size=(20, 3)).astype(np.float32)
    values = dict(label='cup', class_id=41, score=0.9, points=pts, centroid=pts.mean(axis=0),
                  box=OrientedBox.empty(), frame_id='map', stamp=cv.stamp_to_sec(exact()),
                  track_id=2)
    values.update(kw)
    values.setdefault('first_seen', values['stamp'])
    values.setdefault('last_seen', values['stamp'])
    return ObjectRecord(**values)


def test_object_to_msg_with_the_exact_stamp_of_a_fresh_observation():
    m = cv.object_to_msg(_record(), stamp=exact())
    for t in (m.header.stamp, m.cloud.header.stamp, m.first_seen, m.last_seen):
        assert (t.secs, t.nsecs) == EXACT
    assert m.header.frame_id == m.cloud.header.frame_id == 'map'
    assert cv.cloud_to_points(m.cloud).shape == (20, 3)
    # without it: every stamp from the float seconds, as before
    f = cv.object_to_msg(_record())
    assert f.header.stamp == f.first_seen == cv.sec_to_stamp(cv.stamp_to_sec(exact()))


def test_object_to_msg_keeps_other_first_and_last_seen():
    m = cv.object_to_msg(_record(first_seen=100.5, last_seen=200.25), False, stamp=exact())
    assert (m.header.stamp.secs, m.header.stamp.nsecs) == EXACT
    assert m.first_seen.to_sec() == 100.5 and m.last_seen.to_sec() == 200.25
    assert m.cloud.width == 0 and m.cloud.header.stamp == m.header.stamp


def test_camera_frame_messages_share_the_header():
    from semantic_mapping.camera.frames import CameraFrame, FrameTransform
    intr = CameraIntrinsics(50.0, 50.0, 32.0, 24.0, 64, 48)
    rgb = (RNG.random((48, 64, 3)) * 255).astype(np.uint8)
    depth = (RNG.random((48, 64)) * 5000).astype(np.uint16)
    inst = np.zeros((48, 64), np.int32)
    inst[5:10, 5:10] = 57001
    frame = CameraFrame(index=0, stamp=1.0, rgb=rgb, depth=depth, intrinsics=intr,
                        frame_id='cam', transforms=[FrameTransform('map', 'cam', np.eye(4))],
                        instance_mask=inst)
    header = Header(seq=7, stamp=exact(), frame_id='cam')
    m = cv.camera_frame_to_msgs(frame, header)
    for msg in (m.color, m.info, m.depth, m.instance_mask):
        assert msg.header is header
    assert (m.color.encoding, m.depth.encoding, m.instance_mask.encoding) == \
        ('rgb8', '16UC1', '32SC1')
    np.testing.assert_array_equal(cv.image_to_numpy(m.color), rgb)
    np.testing.assert_array_equal(cv.image_to_numpy(m.depth), depth)
    np.testing.assert_array_equal(cv.image_to_numpy(m.instance_mask), inst)
    assert cv.intrinsics_from_camera_info(m.info) == intr
    (tf,) = m.tf.transforms
    assert (tf.header.stamp.secs, tf.header.stamp.nsecs) == EXACT and tf.child_frame_id == 'cam'
    assert cv.camera_frame_to_msgs(frame, header, instance_mask=False).instance_mask is None
