"""Lens distortion in back-projection (mapping/camera_model.py): synthetic cameras whose 3D
points are known, projected with OpenCV's own cv2.projectPoints, their depth rendered and
back-projected by the mapping code."""

import cv2
import numpy as np
import pytest

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.mapping import MappingConfig, backproject, map_frame, project_masked
from semantic_mapping.mapping.camera_model import (backproject_distorted, describe,
                                                   distort_normalized, pixel_rays,
                                                   undistort_pixels)
from semantic_mapping.mapping.pipeline import FrameError
from semantic_mapping.mapping.projection import backproject_pixels
from semantic_mapping.types import DetectionFrame, Instance

W, H = 640, 480
K = dict(fx=522.0, fy=518.5, cx=322.7, cy=241.4, width=W, height=H)
# how far the lens moves a pixel, at most (the corners): plumb_bob 75 px (a wide-angle webcam),
# rational_polynomial 11 px (coefficients of the kind an Azure Kinect colour camera publishes),
# equidistant 55 px
CAMERAS = {
    'plumb_bob': CameraIntrinsics(**K, distortion_model='plumb_bob',
                                  D=(-0.28, 0.09, 0.0012, -0.0007, -0.012)),
    'rational_polynomial': CameraIntrinsics(**K, distortion_model='rational_polynomial',
                                            D=(0.45, -2.6, 0.0008, -0.0004, 1.5, 0.33,
                                               -2.4, 1.4)),
    'equidistant': CameraIntrinsics(**K, distortion_model='equidistant',
                                    D=(0.12, -0.05, 0.011, -0.002)),
}


def project_cv(points, intr):
    """cv2.projectPoints (fisheye.projectPoints for equidistant) of (N, 3) camera-frame points."""
    pts = np.asarray(points, np.float64).reshape(-1, 1, 3)
    D = np.asarray(intr.D, np.float64)
    if intr.distortion_model == 'equidistant':
        px, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), intr.K, D)
    else:
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), intr.K, D)
    return px.reshape(-1, 2)


def points_on_pixels(px, z, intr):
    """The 3D points at depth ``z`` whose cv2.projectPoints projection is exactly pixel ``px``:
    Newton's method on cv2.projectPoints (finite-difference Jacobian), independent of the
    undistortion under test."""
    xy = (px - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
    ones = np.ones((len(px), 1))
    for _ in range(30):
        f0 = project_cv(np.c_[xy, ones], intr)
        eps = 1e-7
        jx = (project_cv(np.c_[xy + [eps, 0.0], ones], intr) - f0) / eps
        jy = (project_cv(np.c_[xy + [0.0, eps], ones], intr) - f0) / eps
        J = np.stack([jx, jy], axis=2)                       # (N, 2, 2): d pixel / d (x, y)
        xy = xy - np.linalg.solve(J, (f0 - px)[:, :, None])[:, :, 0]
    pts = np.c_[xy * z[:, None], z]
    assert np.abs(project_cv(pts, intr) - px).max() < 1e-6  # known points on those pixels
    return pts


def grid_scene(intr, step=16):
    """Pixels every ``step`` px (image borders included) and their known 3D points on a tilted
    plane 1.2-3.4 m away; (H, W) float32 depth with NaN elsewhere."""
    us = np.r_[0:intr.width:step, intr.width - 1]
    vs = np.r_[0:intr.height:step, intr.height - 1]
    vv, uu = np.meshgrid(vs, us, indexing='ij')             # row-major order
    px = np.c_[uu.ravel(), vv.ravel()].astype(np.float64)
    z = 1.2 + 1.6 * px[:, 0] / intr.width + 0.6 * px[:, 1] / intr.height
    pts = points_on_pixels(px, z, intr)
    depth = np.full((intr.height, intr.width), np.nan, np.float32)
    depth[vv.ravel(), uu.ravel()] = pts[:, 2]
    return px.astype(np.int64), pts, depth


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_distorted_depth_backprojects_to_the_known_points_within_1_mm(model):
    intr = CAMERAS[model]
    px, truth, depth = grid_scene(intr)
    got = project_masked(depth, np.ones(depth.shape, bool), intr)
    assert got.shape == truth.shape
    err = np.linalg.norm(got - truth, axis=1)
    assert err.max() < 1e-3, 'worst %.4f m at pixel %s' % (err.max(), px[err.argmax()])
    # the same through backproject (decoded depth) and with a crop offset
    np.testing.assert_array_equal(backproject(depth, None, intr), got)
    crop = project_masked(depth[100:300, 200:500], np.ones((200, 300), bool), intr, (200, 100))
    inside = (px[:, 0] >= 200) & (px[:, 0] < 500) & (px[:, 1] >= 100) & (px[:, 1] < 300)
    assert np.linalg.norm(crop - truth[inside], axis=1).max() < 1e-3
    # the control: K alone is centimetres off at the border (the test can fail)
    pinhole = project_masked(depth, np.ones(depth.shape, bool), intr.pinhole())
    assert np.linalg.norm(pinhole - truth, axis=1).max() > 0.02


def test_uint16_depth_and_the_mapping_pipeline_use_the_rays():
    intr = CAMERAS['plumb_bob']
    px, truth, depth = grid_scene(intr, step=40)
    mm = np.zeros(depth.shape, np.uint16)
    z_mm = np.round(truth[:, 2] * 1000.0)
    mm[px[:, 1], px[:, 0]] = z_mm
    truth = truth * (z_mm / 1000.0 / truth[:, 2])[:, None]  # the same rays at whole millimetres
    got = project_masked(mm, np.ones(mm.shape, bool), intr, depth_scale=0.001)
    assert np.linalg.norm(got - truth, axis=1).max() < 1e-3
    cfg = MappingConfig(erosion_kernel=0, pixel_stride=1, box='none')
    cfg.cloud.voxel_size, cfg.cloud.sor_nb_neighbors, cfg.cloud.ror_nb_points = 0.0, 0, 0
    cfg.cloud.min_points = 1
    inst = Instance(class_id=1, label='thing', score=0.9, box=(0, 0, W, H),
                    mask=np.ones((H, W), bool), track_id=1)
    res = map_frame(DetectionFrame(0.0, 'cam', [inst], mm, intr), np.eye(4), cfg)
    np.testing.assert_allclose(np.sort(res.objects[0].points, axis=0), np.sort(truth, axis=0),
                               atol=1e-3)


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_float_pixels_and_the_table_agree_and_invert_the_lens_model(model):
    intr = CAMERAS[model]
    rng = np.random.default_rng(4)
    u = rng.integers(0, W, 500)
    v = rng.integers(0, H, 500)
    z = rng.uniform(0.5, 5.0, 500).astype(np.float32)
    table = backproject_distorted(u, v, z, intr)
    direct = backproject_distorted(u.astype(np.float64), v.astype(np.float64), z, intr)
    np.testing.assert_allclose(table, direct, atol=1e-5)
    # re-projected by OpenCV, each point lands on its pixel
    np.testing.assert_allclose(project_cv(table, intr), np.c_[u, v], atol=2e-3)
    # our forward model is OpenCV's
    xy = rng.uniform(-0.6, 0.6, (200, 2))
    np.testing.assert_allclose(distort_normalized(xy, intr), project_cv(np.c_[xy, np.ones(200)],
                                                                        intr), atol=1e-8)


def test_pixels_without_an_inverse_make_no_point():
    # k1 = -0.5 at fx = 300: the radial map r (1 - 0.5 r^2) peaks at r_d = 0.544, the corners
    # (r_d up to 1.33) have no ray
    intr = CameraIntrinsics(300.0, 300.0, 319.5, 239.5, W, H, 'plumb_bob', (-0.5, 0, 0, 0, 0))
    rays = pixel_rays(intr)
    assert np.isnan(rays[0, 0]).all() and np.isnan(rays[H - 1, W - 1]).all()
    assert np.isfinite(rays[240, 320]).all() and np.isfinite(rays[240, 420]).all()
    depth = np.full((H, W), 2.0, np.float32)
    pts = project_masked(depth, np.ones((H, W), bool), intr)
    assert np.isfinite(pts).all()
    assert len(pts) == np.count_nonzero(np.isfinite(rays[..., 0])) < H * W
    assert 'have no ray' in describe(intr)


def test_ray_table_is_cached_per_camera_and_read_only():
    a = CAMERAS['plumb_bob']
    b = CameraIntrinsics(**K, distortion_model='plumb_bob', D=list(a.D))  # equal, not the same
    assert pixel_rays(a) is pixel_rays(b)
    assert not pixel_rays(a).flags.writeable
    c = CameraIntrinsics(**K, distortion_model='plumb_bob', D=(-0.2, 0.0, 0.0, 0.0, 0.0))
    assert pixel_rays(c) is not pixel_rays(a)
    assert pixel_rays(a).shape == (H, W, 2) and pixel_rays(a).dtype == np.float32


def test_zero_distortion_is_the_pinhole_code_path_bit_for_bit():
    rng = np.random.default_rng(2)
    u = rng.integers(0, W, 1000)
    v = rng.integers(0, H, 1000)
    z = rng.uniform(0.3, 6.0, 1000).astype(np.float32)
    pin = CameraIntrinsics(**K)
    zero = CameraIntrinsics(**K, distortion_model='plumb_bob', D=(0.0,) * 5)
    assert not zero.distorted and not pin.distorted
    expected = np.empty((1000, 3), np.float32)  # the pinhole formula as the code has it
    expected[:, 0] = (u.astype(np.float32) - np.float32(K['cx'])) * z / np.float32(K['fx'])
    expected[:, 1] = (v.astype(np.float32) - np.float32(K['cy'])) * z / np.float32(K['fy'])
    expected[:, 2] = z
    for intr in (pin, zero):
        got = backproject_pixels(u, v, z, intr)
        assert got.dtype == np.float32 and np.array_equal(got, expected)
    assert 'pinhole' in describe(zero) and 'no lens distortion' in describe(zero)


@pytest.mark.parametrize('model,D,fragment', [
    ('fisheye624', (0.1, 0.0, 0.0, 0.0), "'fisheye624' with non-zero D is not supported"),
    ('', (0.1, 0.0, 0.0, 0.0, 0.0), "'' with non-zero D is not supported"),
    ('plumb_bob', (0.1, 0.0, 0.0), 'has 3 coefficients'),
    ('rational_polynomial', (0.1, 0.0, 0.0, 0.0, 0.0), 'takes 8'),
    ('plumb_bob', (float('nan'), 0.0, 0.0, 0.0, 0.0), 'not finite'),
])
def test_unsupported_distortion_is_a_clear_error(model, D, fragment):
    intr = CameraIntrinsics(**K, distortion_model=model, D=D)
    with pytest.raises(ValueError, match=fragment) as exc:
        intr.validate()
    if 'not supported' in fragment:
        for name in ('plumb_bob', 'rational_polynomial', 'equidistant'):
            assert name in str(exc.value)
    intr.validate(distortion=False)  # K and the size are fine
    with pytest.raises(ValueError, match=fragment):
        describe(intr)
    with pytest.raises(ValueError, match=fragment):
        undistort_pixels(np.array([1.0]), np.array([2.0]), intr)
    inst = Instance(class_id=1, label='thing', score=0.9, box=(0, 0, 4, 4),
                    mask=np.ones((4, 4), bool))
    with pytest.raises(FrameError, match=fragment):
        map_frame(DetectionFrame(0.0, 'cam', [inst], np.full((H, W), 1000, np.uint16), intr),
                  np.eye(4), MappingConfig())
