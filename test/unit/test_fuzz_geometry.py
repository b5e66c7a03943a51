"""Fuzz tests (hypothesis) of projection and the geometry helpers: depth decoding, mask erosion,
back-projection with masks, intrinsics, offsets, strides and ``T_world_camera``, quaternions, and
the mapping of whole frames. No exception on valid-typed input; the invariants hold.
Settings: ``fuzz_common`` (deterministic in CI; ``HYPOTHESIS_PROFILE=stress`` for long runs)."""

import numpy as np
import pytest
from hypothesis import assume, event, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fuzz_common import fuzz, rotations, transforms
from semantic_mapping.geometry import (CameraIntrinsics, make_transform, quaternion_to_rotation,
                                       rotation_to_quaternion, transform_points)
from semantic_mapping.mapping.config import MappingConfig
from semantic_mapping.mapping.depth import decode_depth
from semantic_mapping.mapping.masks import erode_mask
from semantic_mapping.mapping.pipeline import FrameError, map_frame
from semantic_mapping.mapping.projection import backproject, project_masked
from semantic_mapping.cloud import CloudFilterConfig
from semantic_mapping.types import DetectionFrame, Instance


@st.composite
def intrinsics(draw, width=None, height=None, f_min=0.5):
    w = width if width is not None else draw(st.integers(1, 64))
    h = height if height is not None else draw(st.integers(1, 64))
    return CameraIntrinsics(fx=draw(st.floats(f_min, 2000.0)), fy=draw(st.floats(f_min, 2000.0)),
                            cx=draw(st.floats(-100.0, 200.0)), cy=draw(st.floats(-100.0, 200.0)),
                            width=w, height=h)


def float_depth(shape):
    """float32 depth in metres with every kind of invalid value among the valid ones."""
    special = st.sampled_from([0.0, -1.0, float('nan'), float('inf'), -float('inf')])
    return arrays(np.float32, shape, elements=st.one_of(st.floats(0.0625, 50.0, width=32), special))


@st.composite
def depth_images(draw, h, w):
    if draw(st.booleans()):
        return draw(arrays(np.uint16, (h, w), elements=st.one_of(
            st.just(0), st.integers(0, 65535))))
    return draw(float_depth((h, w)))


# ------------------------------------------------------------------------------ depth and masks

@fuzz(60)
@given(st.integers(1, 12).flatmap(lambda h: st.integers(1, 12).flatmap(
    lambda w: depth_images(h, w))),
    st.sampled_from([0.001, 0.0002, 1.0]), st.floats(0.0, 2.0), st.floats(0.5, 100.0))
def test_decode_depth_valid_or_nan(depth, scale, lo, span):
    hi = lo + span
    z = decode_depth(depth, scale, lo, hi)
    assert z.shape == depth.shape and z.dtype == np.float32
    ok = np.isfinite(z)
    assert (z[ok] > 0).all()
    assert (z[ok] >= np.float32(lo)).all() and (z[ok] <= np.float32(hi)).all()
    if depth.dtype == np.uint16:
        assert not ok[depth == 0].any()
        np.testing.assert_allclose(z[ok], depth[ok].astype(np.float64) * scale, rtol=1e-6)
    else:
        assert not ok[~np.isfinite(depth) | (depth <= 0)].any()
        np.testing.assert_array_equal(z[ok], depth[ok])


@fuzz(50)
@given(arrays(np.bool_, st.tuples(st.integers(0, 20), st.integers(0, 20))),
       st.integers(-1, 7), st.integers(-1, 3), st.booleans())
def test_erode_mask_only_removes_pixels(mask, kernel, iterations, transpose):
    if transpose:                              # a non-contiguous view
        mask = mask.T
    out = erode_mask(mask, kernel, iterations)
    assert out.shape == mask.shape and out.dtype == np.bool_
    assert not (out & ~mask).any()
    if kernel <= 1 or iterations <= 0:
        np.testing.assert_array_equal(out, mask)
    elif mask.size:
        # the border counts as background: an odd kernel (centred) clears every border row and
        # column; OpenCV anchors an even kernel at k // 2, so it clears the top and left ones
        assert not out[0, :].any() and not out[:, 0].any()
        if kernel % 2:
            assert not out[-1, :].any() and not out[:, -1].any()


# ---------------------------------------------------------------------------------- projection

@st.composite
def projection_cases(draw):
    intr = draw(intrinsics())
    h = draw(st.integers(0, intr.height))
    w = draw(st.integers(0, intr.width))
    y0 = draw(st.integers(0, intr.height - h))
    x0 = draw(st.integers(0, intr.width - w))
    z = decode_depth(draw(float_depth((h, w))), 1.0, 0.0, 1e3)
    mask = draw(st.one_of(st.none(), arrays(np.bool_, (h, w))))
    stride = draw(st.integers(1, 4))
    return intr, z, mask, (x0, y0), stride


@fuzz(50)
@given(projection_cases(), st.one_of(st.none(), transforms()))
def test_backproject_reprojects_to_its_pixels(case, T):
    intr, z, mask, offset, stride = case
    pts = backproject(z, mask, intr, offset, stride, T)
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 3
    valid = np.isfinite(z) if mask is None else np.isfinite(z) & mask
    sub = valid[::stride, ::stride]
    assert pts.shape[0] == int(np.count_nonzero(sub))
    rows, cols = np.nonzero(sub)
    u = cols * stride + offset[0]
    v = rows * stride + offset[1]
    zz = z[::stride, ::stride][rows, cols].astype(np.float64)
    cam = pts.astype(np.float64)
    if T is not None:                          # back to the camera frame
        cam = (cam - T[:3, 3]) @ T[:3, :3]
        scale = 1.0 + np.abs(T[:3, 3]).max() + np.abs(zz).max(initial=0.0)
        np.testing.assert_allclose(cam[:, 2], zz, rtol=1e-4, atol=1e-5 * scale)
    else:
        np.testing.assert_array_equal(cam[:, 2], zz)
        # x = (u - cx) z / fx exactly as the formula, within float32 rounding
        np.testing.assert_allclose(cam[:, 0], (u - intr.cx) * zz / intr.fx, rtol=1e-5,
                                   atol=1e-6 * (1 + np.abs(u - intr.cx).max(initial=0) *
                                                zz.max(initial=0) / intr.fx))
        np.testing.assert_allclose(cam[:, 1], (v - intr.cy) * zz / intr.fy, rtol=1e-5,
                                   atol=1e-6 * (1 + np.abs(v - intr.cy).max(initial=0) *
                                                zz.max(initial=0) / intr.fy))


@fuzz(40)
@given(projection_cases(), transforms())
def test_backproject_with_transform_is_transform_of_camera_points(case, T):
    intr, z, mask, offset, stride = case
    cam = backproject(z, mask, intr, offset, stride)
    world = backproject(z, mask, intr, offset, stride, T)
    expected = transform_points(T, cam.astype(np.float64))
    scale = 1.0 + np.abs(expected).max(initial=0.0)
    np.testing.assert_allclose(world, expected, rtol=0, atol=1e-5 * scale)
    # no mask = an all-true mask; the identity transform changes nothing
    full = backproject(z, None, intr, offset, stride)
    np.testing.assert_array_equal(full, backproject(z, np.ones(z.shape, bool), intr, offset, stride))
    np.testing.assert_array_equal(backproject(z, mask, intr, offset, stride, np.eye(4)), cam)


@st.composite
def raw_crops(draw):
    """A raw depth crop (uint16 or float32 with every kind of invalid value), its mask,
    intrinsics, offset and stride, and a depth scale and valid range."""
    intr = draw(intrinsics())
    h, w = draw(st.integers(0, intr.height)), draw(st.integers(0, intr.width))
    offset = (draw(st.integers(0, intr.width - w)), draw(st.integers(0, intr.height - h)))
    depth = draw(depth_images(h, w)) if h and w else np.zeros((h, w), draw(
        st.sampled_from([np.uint16, np.float32])))
    mask = draw(arrays(np.bool_, (h, w)))
    lo = draw(st.sampled_from([0.0, 0.1, 1.0]))
    return (intr, depth, mask, offset, draw(st.integers(1, 4)),
            draw(st.sampled_from([0.001, 0.0002, 1.0])), lo, lo + draw(st.sampled_from(
                [0.5, 6.0, float('inf')])))


@fuzz(60)
@given(raw_crops(), st.one_of(st.none(), transforms()))
def test_project_masked_equals_decode_then_backproject(case, T):
    """The mapping's fast path gives the same points in the same order as the two-step one."""
    intr, depth, mask, offset, stride, scale, lo, hi = case
    fast = project_masked(depth, mask, intr, offset, stride, scale, lo, hi, T)
    ref = backproject(decode_depth(depth, scale, lo, hi), mask, intr, offset, stride, T)
    assert fast.dtype == ref.dtype == np.float32
    np.testing.assert_array_equal(fast, ref)


# --------------------------------------------------------------------------------- quaternions

quats = st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4)


@fuzz(60)
@given(quats)
def test_quaternion_gives_a_rotation_and_round_trips(q):
    R = quaternion_to_rotation(*q)
    assert R.shape == (3, 3) and np.isfinite(R).all()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    x, y, z, w = rotation_to_quaternion(R)
    assert w >= 0.0
    assert np.linalg.norm([x, y, z, w]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(quaternion_to_rotation(x, y, z, w), R, atol=1e-9)


@fuzz(60)
@given(rotations(), arrays(np.float64, 3, elements=st.floats(-1e3, 1e3)),
       arrays(np.float64, st.tuples(st.integers(0, 20), st.just(3)), elements=st.floats(-1e3, 1e3)))
def test_transform_points_is_rigid(R, t, pts):
    T = make_transform(R, t)
    out = transform_points(T, pts)
    assert out.shape == pts.shape and out.dtype == pts.dtype
    back = transform_points(np.linalg.inv(T), out)
    np.testing.assert_allclose(back, pts, atol=1e-9 * (1 + np.abs(t).max() + np.abs(pts).max(initial=0)))
    if pts.shape[0] >= 2:                       # distances are kept
        d0 = np.linalg.norm(pts[0] - pts[1])
        assert np.linalg.norm(out[0] - out[1]) == pytest.approx(d0, abs=1e-8 * (1 + np.abs(out).max()))


# ------------------------------------------------------------------------------- whole frames

@st.composite
def scene_depth(draw, h, w):
    """Mostly valid depth (a tilted plane plus noise, uint16 mm or float32 m) with a drawn
    fraction of invalid pixels (0, NaN, inf, negative)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    z0, tilt = draw(st.floats(0.3, 8.0)), draw(st.floats(-0.05, 0.05))
    z = z0 + tilt * np.arange(w)[None, :] + rng.normal(0.0, 0.01, (h, w))
    bad = rng.random((h, w)) < draw(st.sampled_from([0.0, 0.1, 0.5, 1.0]))
    if draw(st.booleans()):
        d = np.clip(np.round(z * 1000.0), 0, 65535).astype(np.uint16)
        d[bad] = 0
        return d, 0.001
    d = z.astype(np.float32)
    d[bad] = rng.choice(np.array([0.0, np.nan, np.inf, -1.0], np.float32), int(bad.sum()))
    return d, 1.0


@st.composite
def frames(draw):
    """A frame whose boxes and masks fit the image (anything from empty to full-frame masks),
    with its depth scale."""
    intr = draw(intrinsics(width=draw(st.integers(1, 80)), height=draw(st.integers(1, 60)),
                           f_min=30.0))
    depth, scale = draw(scene_depth(intr.height, intr.width))
    instances = []
    for _ in range(draw(st.integers(0, 4))):
        x = draw(st.integers(0, intr.width // 2))
        y = draw(st.integers(0, intr.height // 2))
        w = draw(st.integers(0, intr.width - x))
        h = draw(st.integers(0, intr.height - y))
        mask = draw(st.one_of(arrays(np.bool_, (h, w)), st.just(np.ones((h, w), bool)),
                              st.just(np.zeros((h, w), bool))))
        instances.append(Instance(class_id=draw(st.integers(-1, 79)),
                                  label=draw(st.sampled_from(['chair', 'cup', 'person'])),
                                  score=draw(st.one_of(st.floats(0.0, 1.0), st.sampled_from(
                                      [np.nan, np.inf, -np.inf]))), box=(x, y, w, h), mask=mask,
                                  track_id=draw(st.integers(-1, 5))))
    return DetectionFrame(stamp=draw(st.floats(0.0, 1e6)), frame_id='camera',
                          instances=instances, depth=depth, intrinsics=intr), scale


@fuzz(40)
@given(frames(), transforms(), st.integers(0, 5), st.integers(1, 3),
       st.sampled_from(['minimal', 'pca', 'none']), st.integers(1, 8), st.integers(0, 3),
       st.sampled_from([0.0, 0.5]))
def test_map_frame_never_raises_on_fitting_input(frame, T, kernel, stride, box, min_points,
                                                 cap, min_score):
    frame, scale = frame
    cfg = MappingConfig(erosion_kernel=kernel, pixel_stride=stride, box=box, min_depth=0.0,
                        max_detections=cap, min_score=min_score,
                        max_depth=100.0, depth_scale=scale,
                        cloud=CloudFilterConfig(voxel_size=0.05, sor_nb_neighbors=5,
                                                ror_nb_points=2, ror_radius=0.2,
                                                min_points=min_points))
    result = map_frame(frame, T, cfg)
    for r in result.instances:
        event('detection: %s' % (r.reason or 'kept'))
    assert len(result.instances) == len(frame.instances)
    assert len(result.objects) == sum(r.obj is not None for r in result.instances)
    n_many = sum(r.reason == 'too_many' for r in result.instances)
    assert n_many == (max(0, len(frame.instances) - cap) if cap else 0)
    if n_many:     # the highest-scored ones are mapped (NaN counts as lowest)
        key = [s if np.isfinite(s) else -np.inf for s in (i.score for i in frame.instances)]
        worst_mapped = min(k for k, r in zip(key, result.instances) if r.reason != 'too_many')
        best_skipped = max(k for k, r in zip(key, result.instances) if r.reason == 'too_many')
        assert worst_mapped >= best_skipped
    for inst, r in zip(frame.instances, result.instances):
        c = r.counts
        assert c['mask'] == int(np.count_nonzero(inst.mask))
        if r.obj is None:
            assert r.reason in ('low_score', 'bad_score', 'too_many', 'too_few_points')
            assert (r.reason == 'bad_score') == (not np.isfinite(inst.score)) or \
                r.reason == 'too_many'
            assert r.reason != 'low_score' or inst.score < min_score
            continue
        assert np.isfinite(inst.score) and inst.score >= min_score
        # each stage only removes points
        assert c['mask'] >= c['eroded'] >= c['projected'] >= c['finite'] >= c['voxel'] \
            >= c['sor'] >= c['ror'] == r.obj.points.shape[0] >= min_points
        assert r.obj.label == inst.label and r.obj.track_id == inst.track_id
        assert r.obj.points.dtype == np.float32 and np.isfinite(r.obj.points).all()
        np.testing.assert_allclose(r.obj.centroid, r.obj.points.astype(np.float64).mean(axis=0),
                                   atol=1e-4 * (1 + np.abs(r.obj.points).max()))


@fuzz(30)
@given(frames(), transforms())
def test_map_frame_refuses_what_does_not_fit_with_frame_error(frame, T):
    frame, _ = frame
    assume(frame.instances)
    bad = frame.instances[0]
    x, y, w, h = bad.box
    bad.box = (x, y, w + 1, h)                 # mask no longer fits (and maybe leaves the image)
    with pytest.raises(FrameError):
        map_frame(frame, T, MappingConfig())
    bad.box = (x, y, w, h)
    T_bad = T.copy()
    T_bad[0, 0] = np.nan
    with pytest.raises(FrameError):
        map_frame(frame, T_bad, MappingConfig())
