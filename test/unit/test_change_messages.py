"""Change detection's messages (issue #16): the mapping node's FrameView in each ObjectArray
(frames without detections included), its conversion to the world model's DepthView, the world
node's update path with it, ~changes and the removed markers."""

import io

import numpy as np
import rospy
from std_msgs.msg import Header

from semantic_mapping.msg import FrameView, ObjectArray
from semantic_mapping.ros import markers
from semantic_mapping.ros.conversions import (ConversionError, change_to_msg, msg_to_view,
                                              view_to_msg)
from semantic_mapping.ros.mapping_node import MappingProcessor
from semantic_mapping.ros.world_node import update_from_msg
from semantic_mapping.timing import StageStats
from semantic_mapping.world import WorldConfig, WorldModel
from semantic_mapping.world.change import Change, DepthView, summarize_depth
from test_mapping_node import CAM, INTR, T_WC, buffer_with, instance, message, raw_cfg
from test_world import box_surface, obs


def test_every_frame_carries_its_view_with_the_input_header():
    depth = np.full((INTR.height, INTR.width), 2000, np.uint16)
    depth[:40, :] = 0
    depth[100:108, 200:208] = 1500
    for instances in ([instance(300, 220, 20, 15)], []):          # with and without detections
        msg = message(instances, depth=depth)
        proc = MappingProcessor(raw_cfg(), buffer_with(T_WC))
        out, _ = proc.process(msg)
        v = out.view
        assert v.header == msg.header and v.cell == 8
        assert (v.depth.height, v.depth.width, v.depth.encoding) == (60, 80, '32FC1')
        view = msg_to_view(v)
        np.testing.assert_array_equal(view.depth, summarize_depth(depth, 8, 0.001, 0.1))
        assert view.depth[0, 0] == 0.0 and view.depth[12, 25] == np.float32(1.5)
        np.testing.assert_allclose(view.T_world_camera, T_WC, atol=1e-12)
        assert (view.fx, view.cx) == (INTR.fx / 8, (INTR.cx - 3.5) / 8)
        assert view.stamp == msg.header.stamp.to_sec()
        assert proc.stats.counters()['views_published'] == 1


def test_no_view_without_transform_or_with_view_cell_0():
    msg = message([])
    out, _ = MappingProcessor(raw_cfg(), buffer_with(T_WC, child='other')).process(msg)
    assert out.view.header.frame_id == '' and msg_to_view(out.view) is None
    out, _ = MappingProcessor(raw_cfg(view_cell=0), buffer_with(T_WC)).process(
        message([instance(300, 220, 20, 15)]))
    assert out.view.header.frame_id == '' and len(out.objects) == 1


def test_view_round_trip_is_exact_and_bad_views_are_refused():
    rng = np.random.default_rng(2)
    view = DepthView(stamp=12.5, depth=rng.uniform(0, 5, (6, 9)).astype(np.float32), fx=60.0,
                     fy=61.0, cx=4.5, cy=2.5, T_world_camera=T_WC)
    header = Header(stamp=rospy.Time(12, 500000000), frame_id=CAM)
    msg = view_to_msg(view, header, 8)
    buff = io.BytesIO()
    msg.serialize(buff)
    back = msg_to_view(FrameView().deserialize(buff.getvalue()))
    np.testing.assert_array_equal(back.depth, view.depth)
    np.testing.assert_allclose(back.T_world_camera, T_WC, atol=1e-12)
    assert (back.fx, back.fy, back.cx, back.cy, back.stamp) == (60.0, 61.0, 4.5, 2.5, 12.5)
    msg.fx = float('nan')
    try:
        msg_to_view(msg)
    except ConversionError:
        pass
    else:
        raise AssertionError('a NaN focal length was accepted')


def _looked_through(stamp):
    """An ObjectArray without objects whose view looks through everything (a wall 4 m away;
    camera = world frame)."""
    from semantic_mapping.geometry import CameraIntrinsics
    intr = CameraIntrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)
    view = DepthView.from_depth(stamp, np.full((48, 64), 4.0, np.float32), intr, np.eye(4), 4)
    header = Header(stamp=rospy.Time.from_sec(stamp), frame_id='cam')
    return ObjectArray(header=Header(stamp=rospy.Time.from_sec(stamp), frame_id='map'),
                       view=view_to_msg(view, header, 4))


def test_world_update_takes_the_view_and_reports_changes():
    model = WorldModel(WorldConfig(confirm_detections=1, change_min_frames=3,
                                   change_min_seconds=0.15))
    model.update([obs(box_surface([0.0, 0.0, 2.0]))], stamp=1.0)
    stats = StageStats()
    results = [update_from_msg(model, _looked_through(1.1 + 0.1 * k), stats)[0] for k in range(3)]
    assert results[-1].change.removed == [1] and model.ids() == []
    assert stats.counters()['views'] == 3 and stats.counters()['change_removed'] == 1
    msg = change_to_msg(results[-1].change, 'map')
    assert list(msg.removed) == [1] and list(msg.removed_labels) == ['chair']
    assert msg.header.frame_id == 'map' and abs(msg.header.stamp.to_sec() - 1.3) < 1e-6
    ms = markers.removed_markers(results[-1].change.records, msg.header, 10.0)
    assert [(m.ns, m.id) for m in ms] == [('removed', 2), ('removed', 3)]
    assert ms[0].lifetime.to_sec() == 10.0 and ms[1].text == 'removed chair #1'


def test_added_and_moved_are_reported_once():
    model = WorldModel(WorldConfig(confirm_detections=1, change_min_frames=3,
                                   change_min_seconds=0.15))
    model.update([obs(box_surface([0.0, 0.0, 2.0]))], stamp=1.0)
    far = box_surface([3.0, 0.0, 8.0], seed=3)          # out of the view's range
    changes = []
    for k in range(4):
        msg = _looked_through(1.1 + 0.1 * k)
        res = model.update([obs(far, track_id=9)], stamp=1.1 + 0.1 * k,
                           view=msg_to_view(msg.view))
        changes.append(res.change)
    assert changes[0].added == [2] and not any(c.added for c in changes[1:])
    removed = [c for c in changes if c.removed]
    assert len(removed) == 1 and removed[0].moved == [(1, 2)]


def test_an_empty_change_publishes_nothing_but_converts():
    msg = change_to_msg(Change(stamp=5.0), 'map')
    assert list(msg.removed) == [] and list(msg.added) == []
