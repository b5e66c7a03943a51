"""MappingProcessor: DetectionArray message -> ObjectArray, with a real tf2 buffer (no master);
ResettingTfListener's bag-loop reset fed through its /tf callback."""

import numpy as np
import pytest
import rospy
import tf2_ros
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage

from semantic_mapping.cloud import CloudFilterConfig
from semantic_mapping.geometry import CameraIntrinsics, make_transform
from semantic_mapping.mapping import MappingConfig
from semantic_mapping.ros.conversions import (cloud_to_points, frame_to_msg, matrix_to_transform,
                                              msg_to_object)
from semantic_mapping.ros.mapping_node import DropFrame, MappingProcessor, ResettingTfListener
from semantic_mapping.types import DetectionFrame, Instance

INTR = CameraIntrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)
CAM = 'camera_color_optical_frame'
# camera 1.2 m above the map origin at x = 0.5, looking along world +x (optical z = world x,
# optical x = world -y, optical y = world -z)
R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_WC = make_transform(R_WC, [0.5, 0.0, 1.2])


def buffer_with(T, stamp=None, static=True, child=CAM, parent='map'):
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    add(buf, T, stamp, static, child, parent)
    return buf


def add(buf, T, stamp=None, static=True, child=CAM, parent='map'):
    t = TransformStamped()
    t.header.frame_id = parent
    t.header.stamp = stamp if stamp is not None else rospy.Time(0)
    t.child_frame_id = child
    t.transform = matrix_to_transform(T)
    if static:
        buf.set_transform_static(t, 'test')
    else:
        buf.set_transform(t, 'test')


def instance(x, y, w, h, label='box', track_id=5):
    return Instance(class_id=2, label=label, score=0.8, box=(x, y, w, h),
                    mask=np.ones((h, w), bool), track_id=track_id)


def message(instances, depth=None, stamp=100.25, frame_id=CAM, intr=INTR):
    if depth is None:
        depth = np.full((intr.height, intr.width), 2000, np.uint16)
    return frame_to_msg(DetectionFrame(stamp, frame_id, instances, depth, intr))


def raw_cfg(**kw):
    off = CloudFilterConfig(voxel_size=0.0, sor_nb_neighbors=0, ror_nb_points=0, min_points=1)
    return MappingConfig(cloud=off, erosion_kernel=0, tf_timeout=0.0, pixel_stride=1, **kw)


def test_world_coordinates_match_the_tf2_transform():
    x, y, w, h = 300, 220, 20, 15
    msg = message([instance(x, y, w, h)])
    proc = MappingProcessor(raw_cfg(), buffer_with(T_WC))
    out, result = proc.process(msg)
    assert out.header.frame_id == 'map' and out.header.stamp == msg.header.stamp
    assert len(out.objects) == 1
    obj = out.objects[0]
    assert obj.header.frame_id == 'map' and obj.header.stamp == msg.header.stamp
    assert obj.cloud.header.frame_id == 'map'
    assert (obj.id, obj.label, obj.class_id, obj.track_id) == (0, 'box', 2, 5)
    assert obj.score == pytest.approx(0.8)
    pts = cloud_to_points(obj.cloud)
    v, u = np.mgrid[y:y + h, x:x + w]
    cam = np.c_[(u.ravel() - INTR.cx) * 2.0 / INTR.fx, (v.ravel() - INTR.cy) * 2.0 / INTR.fy,
                np.full(u.size, 2.0)]
    world = cam @ R_WC.T + [0.5, 0.0, 1.2]
    np.testing.assert_allclose(pts, world, atol=1e-5)
    # a plane 2 m in front of the camera: world x = 2.5, heights around 1.2 m
    np.testing.assert_allclose(pts[:, 0], 2.5, atol=1e-5)
    rec = msg_to_object(obj)
    np.testing.assert_allclose(rec.centroid, world.mean(axis=0), atol=1e-5)


def test_transform_interpolated_at_the_image_stamp():
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    add(buf, make_transform(R_WC, [0.0, 0.0, 1.0]), rospy.Time(100), static=False)
    add(buf, make_transform(R_WC, [1.0, 0.0, 1.0]), rospy.Time(101), static=False)
    proc = MappingProcessor(raw_cfg(), buf)
    out, _ = proc.process(message([instance(319, 239, 2, 2)], stamp=100.25))
    pts = cloud_to_points(out.objects[0].cloud)
    # camera at x = 0.25 at t = 100.25; points 2 m ahead along world x
    np.testing.assert_allclose(pts[:, 0], 2.25, atol=1e-4)


def test_missing_and_too_old_transform_drop_the_frame_naming_frames_and_stamps():
    msg = message([instance(10, 10, 20, 20)], stamp=50.5)
    proc = MappingProcessor(raw_cfg(), buffer_with(T_WC, child='other_frame'))
    with pytest.raises(DropFrame) as exc:
        proc.process(msg)
    assert exc.value.reason == 'no_transform'
    text = str(exc.value)
    assert CAM in text and "'map'" in text and '50.500000' in text
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    add(buf, T_WC, rospy.Time(100), static=False)
    add(buf, T_WC, rospy.Time(101), static=False)
    with pytest.raises(DropFrame) as exc:
        MappingProcessor(raw_cfg(), buf).process(msg)  # 50.5 s: before the buffer's history
    assert exc.value.reason == 'no_transform' and 'extrapolation' in str(exc.value).lower()
    stats = proc.stats.counters()
    assert stats.get('objects_received') == 1


def test_bad_input_drops_the_frame():
    buf = buffer_with(T_WC)
    proc = MappingProcessor(raw_cfg(), buf)
    # depth and camera_info sizes differ
    msg = message([instance(10, 10, 20, 20)])
    msg.camera_info.width, msg.camera_info.height = 1280, 720
    with pytest.raises(DropFrame) as exc:
        proc.process(msg)
    assert exc.value.reason == 'bad_input' and 'camera_info says 1280x720' in str(exc.value)
    # a box outside the depth image (colour bigger than depth)
    msg = message([instance(600, 400, 100, 100)])
    with pytest.raises(DropFrame) as exc:
        proc.process(msg)
    assert exc.value.reason == 'bad_input' and 'outside' in str(exc.value)
    # zero focal length
    msg = message([instance(10, 10, 20, 20)])
    msg.camera_info.K = [0.0] * 9
    with pytest.raises(DropFrame) as exc:
        proc.process(msg)
    assert exc.value.reason == 'bad_input' and 'focal length' in str(exc.value)
    assert CAM in str(exc.value) and '100.250000' in str(exc.value)
    # an empty frame id cannot be looked up
    with pytest.raises(DropFrame) as exc:
        proc.process(message([instance(10, 10, 20, 20)], frame_id=''))
    assert exc.value.reason == 'bad_input'


def test_one_message_per_frame_with_every_object_and_counters():
    insts = [instance(50 + 110 * i, 100, 90, 80, label='o%d' % i, track_id=i) for i in range(5)]
    insts.append(instance(600, 10, 1, 1, label='speck'))
    proc = MappingProcessor(MappingConfig(tf_timeout=0.0, box='minimal'), buffer_with(T_WC))
    out, result = proc.process(message(insts))
    assert [o.label for o in out.objects] == ['o0', 'o1', 'o2', 'o3', 'o4']
    assert [o.track_id for o in out.objects] == [0, 1, 2, 3, 4]
    c = proc.stats.counters()
    assert c['objects_received'] == 6 and c['objects_dropped_too_few_points'] == 1
    assert c['points_mask'] > c['points_projected'] > c['points_voxel'] >= c['points_ror'] > 0
    for o in out.objects:
        assert o.box_size.x > 0 and o.box_size.y > 0 and o.box_size.z > 0
        assert cloud_to_points(o.cloud).shape[0] >= 5
    assert {'convert', 'tf', 'project', 'filter', 'box', 'to_msg', 'total'} <= \
        set(proc.stats.summary())
    # the default: no per-frame box (the world node fits each map object's box)
    out, _ = MappingProcessor(MappingConfig(tf_timeout=0.0), buffer_with(T_WC)).process(
        message(insts))
    assert len(out.objects) == 5
    assert all(o.box_size.x == o.box_size.y == o.box_size.z == 0.0 for o in out.objects)


def test_frame_without_detections_gives_an_empty_array_without_tf():
    proc = MappingProcessor(raw_cfg(), tf2_ros.Buffer(debug=False))
    out, _ = proc.process(message([], stamp=7.0))
    assert out.objects == [] and out.header.frame_id == 'map' and out.header.stamp.secs == 7


def tf_message(t, x, child=CAM):
    m = TransformStamped()
    m.header.frame_id, m.child_frame_id = 'map', child
    m.header.stamp = rospy.Time.from_sec(t)
    m.transform = matrix_to_transform(make_transform(R_WC, [x, 0.0, 1.2]))
    return TFMessage(transforms=[m])


def test_listener_clears_the_buffer_when_tf_stamps_jump_back(wall_rostime):
    # a bag played with --loop but without simulated time: the /tf stamps start over
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    resets = []
    listener = ResettingTfListener(buf, stamp_jump=1.0, on_reset=lambda: resets.append(1))
    try:
        add(buf, T_WC, child='static_cam')  # a static transform survives the clear
        for t in (100.0, 100.1, 100.2):
            listener._on_tf(tf_message(t, 0.0))
        listener._on_tf(tf_message(99.5, 0.0))  # out of order by less than stamp_jump: kept
        assert resets == []
        for t in (20.0, 20.1):
            listener._on_tf(tf_message(t, 1.0))
        assert resets == [1] and listener.resets == 1
        proc = MappingProcessor(raw_cfg(), buf)
        out, _ = proc.process(message([instance(319, 239, 2, 2)], stamp=20.05))
        np.testing.assert_allclose(cloud_to_points(out.objects[0].cloud)[:, 0], 3.0, atol=1e-4)
        out, _ = proc.process(message([instance(319, 239, 2, 2)], stamp=20.05,
                                      frame_id='static_cam'))
        np.testing.assert_allclose(cloud_to_points(out.objects[0].cloud)[:, 0], 2.5, atol=1e-4)
    finally:
        listener.unregister()


def test_camera_model_logged_once_per_change_and_unsupported_model_drops_frames():
    lines = []
    proc = MappingProcessor(raw_cfg(), buffer_with(T_WC),
                            log_camera=lambda text, error: lines.append((text, error)))
    x, y, w, h = 0, 0, 40, 30            # a corner, where the lens moves pixels most
    pin, _ = proc.process(message([instance(x, y, w, h)]))
    proc.process(message([instance(x, y, w, h)], stamp=100.5))
    assert len(lines) == 1 and not lines[0][1] and 'pinhole' in lines[0][0]
    lens = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, 'plumb_bob',
                            (-0.25, 0.07, 0.0, 0.0, 0.0))
    out, _ = proc.process(message([instance(x, y, w, h)], stamp=101.0, intr=lens))
    assert len(lines) == 2 and not lines[1][1]
    assert 'plumb_bob' in lines[1][0] and 'undistorted ray' in lines[1][0]
    pts, pin_pts = cloud_to_points(out.objects[0].cloud), cloud_to_points(pin.objects[0].cloud)
    assert np.abs(pts - pin_pts).max() > 0.1   # the corner rays differ by decimetres at 2 m
    np.testing.assert_allclose(pts[:, 0], 2.5, atol=1e-5)   # still on the plane 2 m ahead
    odd = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, 'fisheye624', (0.1,) * 4)
    for stamp in (102.0, 102.5):
        with pytest.raises(DropFrame) as exc:
            proc.process(message([instance(x, y, w, h)], stamp=stamp, intr=odd))
        assert exc.value.reason == 'bad_input' and exc.value.error
        assert exc.value.key == 'camera_model'
        text = str(exc.value)
        assert "'fisheye624'" in text and 'plumb_bob' in text and 'equidistant' in text
        assert CAM in text
    assert len(lines) == 3 and lines[2][1] and "'fisheye624'" in lines[2][0]  # once, an error
    with pytest.raises(DropFrame):                       # also a frame without detections
        proc.process(message([], stamp=103.0, intr=odd))
    out, _ = proc.process(message([instance(x, y, w, h)], stamp=104.0))
    assert len(lines) == 4 and 'pinhole' in lines[3][0] and len(out.objects) == 1


def test_undistort_false_ignores_camera_info_d():
    lines = []
    lens = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480, 'plumb_bob',
                            (-0.25, 0.07, 0.0, 0.0, 0.0))
    proc = MappingProcessor(raw_cfg(undistort=False), buffer_with(T_WC),
                            log_camera=lambda text, error: lines.append((text, error)))
    out, _ = proc.process(message([instance(0, 0, 40, 30)], intr=lens))
    ref, _ = MappingProcessor(raw_cfg(), buffer_with(T_WC)).process(
        message([instance(0, 0, 40, 30)]))
    np.testing.assert_array_equal(cloud_to_points(out.objects[0].cloud),
                                  cloud_to_points(ref.objects[0].cloud))
    assert len(lines) == 1 and 'pinhole' in lines[0][0] and 'undistort: false' in lines[0][0]
