"""Mapping node, bad input (issue 8): every malformed image, camera_info, detection, stamp or
transform gives a DropFrame or a warning that names the problem and what to do, never an
exception out of the processor, and the next good frame is mapped as before. Driven through
MappingProcessor with a real tf2 buffer (no master); the node-level guards (duplicate stamps,
keyed throttling) directly."""

import math

import numpy as np
import pytest
import rospy
import tf2_ros

from semantic_mapping.mapping import MappingConfig
from semantic_mapping.msg import DetectionArray
from semantic_mapping.ros.conversions import cloud_to_points, instance_to_msg, numpy_to_image
from semantic_mapping.ros.mapping_node import (COUNTERS, DropFrame, DuplicateGuard,
                                               MappingProcessor)
from semantic_mapping.types import Instance
from test_mapping_node import CAM, INTR, T_WC, add, buffer_with, instance, message, raw_cfg


def processor(cfg=None, buf=None):
    return MappingProcessor(cfg or MappingConfig(tf_timeout=0.0), buf or buffer_with(T_WC))


def good():
    return message([instance(300, 200, 40, 30, label='cup', track_id=1)], stamp=200.0)


def assert_still_maps(proc):
    """The next good frame after bad ones gives its object at the right place."""
    out, _ = proc.process(good())
    assert [o.label for o in out.objects] == ['cup']
    pts = cloud_to_points(out.objects[0].cloud)
    np.testing.assert_allclose(pts[:, 0], 2.5, atol=0.02)  # 2 m ahead of the camera at x 0.5


def drop(proc, msg, reason='bad_input'):
    with pytest.raises(DropFrame) as exc:
        proc.process(msg)
    assert exc.value.reason == reason
    return str(exc.value)


# ----------------------------------------------------------------------------------- images

@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'mono8', '8UC1', '32SC1', 'yuv422',
                                      'bayer_rggb8', ''])
def test_unsupported_depth_encoding(encoding):
    proc = processor()
    msg = good()
    msg.depth.encoding = encoding
    text = drop(proc, msg)
    assert 'encoding' in text and '16UC1' in text and CAM in text and '200.000000' in text
    assert_still_maps(proc)


def test_wrong_step_and_truncated_depth():
    proc = processor()
    msg = good()
    msg.depth.step = msg.depth.width  # 1 byte per pixel for 16UC1
    assert 'step' in drop(proc, msg)
    msg = good()
    msg.depth.data = msg.depth.data[:len(msg.depth.data) // 2]
    assert 'truncated' in drop(proc, msg)
    msg = good()
    msg.depth.data = b''
    assert 'truncated' in drop(proc, msg)
    msg = good()
    msg.depth.height = msg.depth.width = 0
    assert 'zero size' in drop(proc, msg)
    assert_still_maps(proc)


def test_padded_rows_and_big_endian_depth_are_fine():
    # a larger step (row padding) and big-endian data are valid images, not errors
    proc = processor(raw_cfg())
    msg = good()
    depth = np.full((480, 640), 2000, np.uint16)
    padded = np.zeros((480, 640 + 16), np.uint16)
    padded[:, :640] = depth
    msg.depth.step = padded.shape[1] * 2
    msg.depth.data = padded.tobytes()
    out, _ = proc.process(msg)
    np.testing.assert_allclose(cloud_to_points(out.objects[0].cloud)[:, 0], 2.5, atol=1e-4)
    msg = good()
    msg.depth.is_bigendian = 1
    msg.depth.data = depth.astype('>u2').tobytes()
    out, _ = proc.process(msg)
    np.testing.assert_allclose(cloud_to_points(out.objects[0].cloud)[:, 0], 2.5, atol=1e-4)


def test_colour_and_depth_size_mismatch():
    proc = processor()
    # camera_info (colour) 1280x720, depth 640x480
    msg = good()
    msg.camera_info.width, msg.camera_info.height = 1280, 720
    text = drop(proc, msg)
    assert '640x480' in text and '1280x720' in text and 'registered' in text
    # consistent depth/camera_info, but boxes from a bigger colour image
    msg = message([instance(1000, 600, 100, 80)], stamp=200.0)
    text = drop(proc, msg)
    assert 'outside' in text and 'same size' in text
    assert_still_maps(proc)


@pytest.mark.parametrize('fill', [0, np.nan, np.inf, -np.inf, -1.0, 100.0])
def test_invalid_depth_everywhere_warns_and_publishes_an_empty_array(fill):
    proc = processor()
    if fill == 0:
        depth = np.zeros((480, 640), np.uint16)
    else:
        depth = np.full((480, 640), fill, np.float32)
    insts = [instance(100, 100, 50, 50), instance(300, 200, 40, 30)]
    out, result = proc.process(message(insts, depth=depth, stamp=200.0))
    assert out.objects == [] and out.header.frame_id == 'map'
    assert proc.stats.counters()['objects_dropped_too_few_points'] == 2
    kinds = dict(result.warnings)
    assert 'no_depth' in kinds, result.warnings
    text = kinds['no_depth']
    assert 'no valid depth' in text and 'depth_scale' in text and '0.0 %' in text
    assert CAM in text and '200.000000' in text
    assert_still_maps(proc)


def test_depth_in_the_wrong_unit_is_named():
    # 32FC1 written in millimetres: everything beyond max_depth
    proc = processor()
    depth = np.full((480, 640), 2000.0, np.float32)
    _, result = proc.process(message([instance(300, 200, 40, 30)], depth=depth))
    assert 'no_depth' in dict(result.warnings)
    assert '0.1-6 m' in dict(result.warnings)['no_depth']


def test_partly_invalid_depth_gives_no_warning():
    proc = processor()
    depth = np.full((480, 640), 2000, np.uint16)
    depth[:, :320] = 0
    out, result = proc.process(message([instance(100, 100, 50, 50), instance(400, 200, 40, 30)],
                                       depth=depth))
    assert len(out.objects) == 1 and result.warnings == []


@pytest.mark.parametrize('case', ['zeros', 'missing', 'nan_f', 'neg_f', 'short_K', 'no_size'])
def test_bad_camera_info(case):
    proc = processor()
    msg = good()
    ci = msg.camera_info
    if case == 'zeros':
        ci.K = [0.0] * 9
    elif case == 'missing':  # a default CameraInfo: nothing filled in
        msg.camera_info = type(ci)()
    elif case == 'nan_f':
        K = list(ci.K)
        K[0] = float('nan')
        ci.K = K
    elif case == 'neg_f':
        K = list(ci.K)
        K[4] = -525.0
        ci.K = K
    elif case == 'short_K':
        ci.K = [525.0, 0.0, 319.5]
    elif case == 'no_size':
        ci.width = ci.height = 0
    text = drop(proc, msg)
    assert 'camera_info' in text or 'intrinsics' in text, text
    assert CAM in text
    assert_still_maps(proc)


# ------------------------------------------------------------------------------- detections

def test_empty_zero_area_and_full_frame_masks():
    proc = processor()
    empty = Instance(class_id=1, label='empty', score=0.9, box=(100, 100, 40, 40),
                     mask=np.zeros((40, 40), bool), track_id=1)
    zero_w = Instance(class_id=1, label='zero_w', score=0.9, box=(100, 100, 0, 40),
                      mask=np.zeros((40, 0), bool), track_id=2)
    zero_both = Instance(class_id=1, label='zero', score=0.9, box=(0, 0, 0, 0),
                         mask=np.zeros((0, 0), bool), track_id=3)
    full = Instance(class_id=1, label='wall', score=0.9, box=(0, 0, 640, 480),
                    mask=np.ones((480, 640), bool), track_id=4)
    out, result = proc.process(message([empty, zero_w, zero_both, full], stamp=200.0))
    assert [o.label for o in out.objects] == ['wall']
    assert [r.reason for r in result.instances] == ['too_few_points'] * 3 + ['']
    pts = cloud_to_points(out.objects[0].cloud)
    np.testing.assert_allclose(pts[:, 0], 2.5, atol=0.02)
    assert_still_maps(proc)


def test_mask_not_matching_its_box_skips_only_that_detection():
    proc = processor()
    msg = message([instance(100, 100, 50, 50, label='bad', track_id=1),
                   instance(300, 200, 40, 30, label='good', track_id=2)], stamp=200.0)
    msg.detections[0].box.width = 60  # mask stays 50x50
    out, result = proc.process(msg)
    assert [o.label for o in out.objects] == ['good']
    kinds = dict(result.warnings)
    text = kinds['bad_detection']
    assert "'bad'" in text and '50x50' in text and '60x50' in text and 'cropped to the box' in text
    c = proc.stats.counters()
    assert c['objects_dropped_bad_detection'] == 1 and c['objects_received'] == 2


@pytest.mark.parametrize('breakage', ['colour_mask', 'truncated_mask', 'empty_mask_image'])
def test_undecodable_mask_skips_only_that_detection(breakage):
    proc = processor()
    msg = message([instance(100, 100, 50, 50, label='bad'), instance(300, 200, 40, 30)],
                  stamp=200.0)
    det = msg.detections[0]
    if breakage == 'colour_mask':
        det.mask = numpy_to_image(np.zeros((50, 50, 3), np.uint8), 'rgb8')
    elif breakage == 'truncated_mask':
        det.mask.data = det.mask.data[:10]
    else:
        det.mask = type(det.mask)()
    out, result = proc.process(msg)
    assert len(out.objects) == 1 and 'bad_detection' in dict(result.warnings)
    assert "'bad'" in dict(result.warnings)['bad_detection']


def test_nan_and_inf_scores_are_skipped():
    proc = processor()
    insts = [instance(100, 100, 50, 50, label='nan'), instance(200, 100, 50, 50, label='inf'),
             instance(300, 200, 40, 30, label='ok')]
    msg = message(insts, stamp=200.0)
    msg.detections[0].score = float('nan')
    msg.detections[1].score = float('inf')
    out, result = proc.process(msg)
    assert [o.label for o in out.objects] == ['ok']
    assert all(math.isfinite(o.score) for o in out.objects)
    assert proc.stats.counters()['objects_dropped_bad_score'] == 2


def test_hundreds_of_detections_are_capped_highest_scores_first():
    cfg = MappingConfig(tf_timeout=0.0, max_detections=50)
    proc = processor(cfg)
    insts = []
    for k in range(400):  # 20 x 20 grid of 8x8 boxes
        x, y = 20 + 30 * (k % 20), 20 + 22 * (k // 20)
        insts.append(Instance(class_id=1, label='o%d' % k, score=(k % 97) / 100.0,
                              box=(x, y, 8, 8), mask=np.ones((8, 8), bool), track_id=k))
    out, result = proc.process(message(insts, stamp=200.0))
    mapped = [r for r in result.instances if r.reason != 'too_many']
    assert len(mapped) == 50 and len(result.instances) == 400
    kept_scores = sorted(i.score for i, r in zip(insts, result.instances) if r.reason != 'too_many')
    assert min(kept_scores) >= max(i.score for i, r in zip(insts, result.instances)
                                   if r.reason == 'too_many')
    text = dict(result.warnings)['too_many']
    assert '400 detections' in text and 'max_detections = 50' in text
    assert proc.stats.counters()['objects_dropped_too_many'] == 350
    assert len(out.objects) <= 50
    # default: 100; 0 = no limit
    assert MappingConfig().max_detections == 100
    out, result = processor(MappingConfig(tf_timeout=0.0, max_detections=0)).process(
        message(insts[:120], stamp=200.0))
    assert all(r.reason != 'too_many' for r in result.instances)


# -------------------------------------------------------------------------------- time, tf

def test_zero_stamp_is_refused():
    proc = processor()
    msg = good()
    msg.header.stamp = rospy.Time(0)
    text = drop(proc, msg)
    assert 'zero header.stamp' in text and 'copy the colour image header' in text
    assert_still_maps(proc)


def test_stale_and_future_stamps_are_dropped_with_a_hint(wall_rostime):
    now = rospy.Time.now().to_sec()
    buf = tf2_ros.Buffer(cache_time=rospy.Duration(10.0), debug=False)
    for t in (now - 2.0, now - 1.0, now):
        add(buf, T_WC, rospy.Time.from_sec(t), static=False)
    proc = processor(MappingConfig(tf_timeout=0.0), buf)
    future = message([instance(300, 200, 40, 30)], stamp=now + 3600.0)
    text = drop(proc, future, 'no_transform')
    assert 'ahead of ROS time' in text and 'chrony' in text
    stale = message([instance(300, 200, 40, 30)], stamp=now - 600.0)
    text = drop(proc, stale, 'no_transform')
    assert 'behind ROS time' in text and 'tf_cache_time' in text
    out, _ = proc.process(message([instance(300, 200, 40, 30)], stamp=now - 0.5))
    assert len(out.objects) == 1


def test_missing_transform_then_good_frame():
    proc = processor(buf=buffer_with(T_WC, child='somewhere_else'))
    text = drop(proc, good(), 'no_transform')
    assert CAM in text and 'tf_monitor' in text
    proc.buffer = buffer_with(T_WC)
    assert_still_maps(proc)


def test_duplicate_guard():
    g = DuplicateGuard()
    assert not g.seen(CAM, rospy.Time(10, 5))
    assert g.seen(CAM, rospy.Time(10, 5))          # the same frame again
    assert not g.seen('other', rospy.Time(10, 5))  # another camera at the same time
    assert not g.seen(CAM, rospy.Time(10, 5))
    assert not g.seen(CAM, rospy.Time(9, 0))       # backwards (bag loop): not a duplicate
    g.reset()
    assert not g.seen(CAM, rospy.Time(9, 0))


def test_counters_cover_every_drop_reason():
    for name in ('frames_dropped_duplicate', 'objects_dropped_bad_score',
                 'objects_dropped_bad_detection', 'objects_dropped_too_many',
                 'objects_dropped_low_score', 'objects_dropped_too_few_points', 'warnings'):
        assert name in COUNTERS


def test_a_long_run_of_bad_frames_then_good():
    # every kind of bad frame in a row, then a good one: still mapped, counters add up
    proc = processor()
    bad = []
    m = good()
    m.depth.encoding = 'rgb8'
    bad.append(m)
    m = good()
    m.camera_info.K = [0.0] * 9
    bad.append(m)
    m = good()
    m.depth.data = b'\x00'
    bad.append(m)
    m = good()
    m.header.frame_id = ''
    bad.append(m)
    m = DetectionArray()  # all defaults
    m.header.stamp = rospy.Time(200)
    bad.append(m)
    for msg in bad * 3:
        with pytest.raises(DropFrame):
            proc.process(msg)
    assert_still_maps(proc)


def test_instance_to_msg_round_trip_of_a_good_detection_still_works():
    det = instance_to_msg(instance(10, 10, 5, 4))
    assert det.box.width == 5 and det.mask.width == 5 and det.mask.height == 4
