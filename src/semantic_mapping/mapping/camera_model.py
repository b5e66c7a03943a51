"""Lens distortion in back-projection: the undistorted ray of every pixel (ROS-free).

A raw (unrectified) image from a lens with distortion ``D`` puts the point (X, Y, Z) of the
camera's optical frame at the pixel ``(fx x_d + cx, fy y_d + cy)``, where ``(x_d, y_d)`` is the
distorted image of the normalized ray ``(x, y) = (X / Z, Y / Z)``:

- ``plumb_bob`` / ``rational_polynomial`` (OpenCV's pinhole model; D = k1, k2, p1, p2, k3
  [, k4, k5, k6]), with r^2 = x^2 + y^2::

      radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
      x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
      y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y

- ``equidistant`` (OpenCV's fisheye model, Kannala-Brandt; D = k1..k4), with r = |(x, y)|,
  theta = atan(r)::

      theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
      (x_d, y_d) = (theta_d / r) (x, y)

Back-projection inverts that: a pixel (u, v) with depth Z (the z coordinate, as a registered
depth image holds) is the point ``(x Z, y Z, Z)`` with ``(x, y)`` the undistorted ray of (u, v),
not ``((u - cx) / fx, (v - cy) / fy)``. Inverting the distortion is an iterative solve
(OpenCV's ``undistortPointsIter`` / ``fisheye.undistortPoints``), far too slow per detection, so
:func:`pixel_rays` does it once for the whole pixel grid of each distinct camera (a cached
(H, W, 2) float32 look-up table) and :func:`backproject_distorted` only indexes it.

Rule: a pixel gets a ray only if distorting that ray again (the forward model above, in numpy,
independent of the solver) lands within :data:`RESIDUAL_PX` of the pixel. Where the solver
did not converge (e.g. image corners beyond the fold of a strong radial polynomial, where the
calibrated model has no inverse) the pixel has no ray (NaN) and makes no point: a point on a
wrong ray would be a wrong point, and no ray at all costs only those pixels.

Intrinsics without distortion (``D`` empty; see
:class:`~semantic_mapping.geometry.CameraIntrinsics`) never come here: the pinhole formula stays
the one code path for them (the simulator's maps are bit-identical to the pinhole code's).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from semantic_mapping.geometry import DISTORTION_MODELS, CameraIntrinsics

#: Supported ``distortion_model`` names (of :data:`~semantic_mapping.geometry.DISTORTION_MODELS`).
SUPPORTED = tuple(DISTORTION_MODELS)

#: A ray is kept when re-distorting it misses its pixel by at most this many pixels (at
#: fx ~ 500 and Z = 5 m, 1e-3 px is 10 micrometres; a converged solve is ~1e-9 px off).
RESIDUAL_PX = 1e-3

# the solver: at most 100 iterations, stop once the reprojection error is below 1e-9 px
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-9)


def _coefficients(intr: CameraIntrinsics) -> np.ndarray:
    """D as float64, plumb_bob's 4-value form padded to 5 (k3 = 0)."""
    d = np.asarray(intr.D, dtype=np.float64)
    if intr.distortion_model == 'plumb_bob' and d.size == 4:
        d = np.r_[d, 0.0]
    return d


def distort_normalized(xy: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Pixels of normalized rays: the lens model forward (see the module docstring).

    Args:
        xy: (N, 2) float normalized ray coordinates x = X / Z, y = Y / Z.
        intr: intrinsics with a supported distortion model (checked).

    Returns:
        (N, 2) float64 pixel coordinates (u, v), pixel centres at integers.
    """
    intr.check_distortion()
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    x, y = xy[:, 0], xy[:, 1]
    d = _coefficients(intr)
    r2 = x * x + y * y
    if intr.distortion_model == 'equidistant':
        r = np.sqrt(r2)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1.0 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
        with np.errstate(invalid='ignore', divide='ignore'):
            scale = np.where(r > 1e-12, theta_d / r, 1.0)
        xd, yd = x * scale, y * scale
    else:
        k = np.zeros(8)
        k[:d.size] = d
        k1, k2, p1, p2, k3, k4, k5, k6 = k
        radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([intr.fx * xd + intr.cx, intr.fy * yd + intr.cy], axis=1)


def undistort_pixels(u: np.ndarray, v: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Undistorted normalized rays of pixels (the inverse of :func:`distort_normalized`).

    Args:
        u, v: (N,) pixel coordinates (columns, rows; any real values).
        intr: intrinsics with a supported distortion model (ValueError otherwise).

    Returns:
        (N, 2) float64 (x, y) with the ray (x, y, 1); NaN where the solve did not reproduce
        the pixel within :data:`RESIDUAL_PX`.
    """
    intr.check_distortion()
    px = np.stack([np.asarray(u, dtype=np.float64).ravel(),
                   np.asarray(v, dtype=np.float64).ravel()], axis=1)
    if px.shape[0] == 0:
        return np.zeros((0, 2))
    src = px.reshape(-1, 1, 2)
    d = _coefficients(intr)
    if intr.distortion_model == 'equidistant':
        xy = cv2.fisheye.undistortPoints(src, intr.K, d, criteria=_CRITERIA)
    else:
        xy = cv2.undistortPointsIter(src, intr.K, d, None, None, _CRITERIA)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    with np.errstate(invalid='ignore', over='ignore'):
        miss = np.abs(distort_normalized(xy, intr) - px).max(axis=1)
    xy[~(miss <= RESIDUAL_PX)] = np.nan  # also NaN residuals
    return xy


@functools.lru_cache(maxsize=2)
def pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    """The undistorted ray of every pixel of the image, computed once per distinct camera.

    Cached (the two most recent cameras): the intrinsics, ``D`` included, are the key, so a
    new CameraInfo with other values computes a new table. 640 x 480 takes ~0.2-0.7 s.

    Args:
        intr: intrinsics with a supported distortion model (ValueError otherwise).

    Returns:
        (height, width, 2) float32, read-only: ``[v, u]`` is (x, y) of pixel (u, v)'s ray
        (x, y, 1); NaN for pixels without a ray (see the module docstring).
    """
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64),
                       np.arange(intr.height, dtype=np.float64))
    rays = undistort_pixels(u.ravel(), v.ravel(), intr).astype(np.float32)
    rays = rays.reshape(intr.height, intr.width, 2)
    rays.flags.writeable = False
    return rays


def backproject_distorted(u: np.ndarray, v: np.ndarray, z: np.ndarray,
                          intr: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points of pixels of a distorted camera: ``(x Z, y Z, Z)`` with (x, y) the
    pixel's undistorted ray.

    Integer pixels inside the image read the cached table of :func:`pixel_rays`; other
    coordinates are undistorted directly (:func:`undistort_pixels`).

    Args:
        u, v: (N,) pixel coordinates (columns, rows).
        z: (N,) depth (z coordinate), metres.
        intr: intrinsics with a supported distortion model.

    Returns:
        (N, 3) float32 metres in the optical frame; a row is NaN where its pixel has no ray.
    """
    u = np.asarray(u)
    v = np.asarray(v)
    z = np.asarray(z, dtype=np.float32)
    n = z.shape[0]
    if n and np.issubdtype(u.dtype, np.integer) and np.issubdtype(v.dtype, np.integer) \
            and 0 <= u.min() and u.max() < intr.width and 0 <= v.min() and v.max() < intr.height:
        xy = pixel_rays(intr)[v, u]
    else:
        xy = undistort_pixels(u, v, intr).astype(np.float32)
    out = np.empty((n, 3), dtype=np.float32)
    out[:, 0] = xy[:, 0] * z
    out[:, 1] = xy[:, 1] * z
    out[:, 2] = z
    return out


def describe(intr: CameraIntrinsics) -> str:
    """One line saying which camera model back-projection uses (the mapping node logs it once
    per camera_info change). For a distorted camera this builds its ray table (so the time is
    spent here, once) and says how many pixels have no ray.

    Raises:
        ValueError: an unsupported distortion model or unusable ``D`` (the text names the
            model and what is supported).
    """
    k = 'fx=%g fy=%g cx=%g cy=%g, %dx%d' % (intr.fx, intr.fy, intr.cx, intr.cy, intr.width,
                                             intr.height)
    if not intr.distorted:
        return ('camera model: pinhole (%s), no lens distortion (D empty or all zero): '
                'X = (u - cx) Z / fx, Y = (v - cy) Z / fy' % k)
    intr.validate()
    rays = pixel_rays(intr)
    missing = int(np.count_nonzero(np.isnan(rays[..., 0])))
    return ('camera model: %s distortion D=[%s] (%s): back-projecting through the undistorted '
            'ray of each pixel (a %dx%d table)%s'
            % (intr.distortion_model, ', '.join('%.6g' % d for d in intr.D), k, intr.width,
               intr.height, '; %d pixels have no ray (the model has no inverse there) and make '
                            'no point' % missing if missing else ''))
