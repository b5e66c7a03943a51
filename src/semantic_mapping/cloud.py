"""Point-cloud operations shared by the mapping node and the world model (ROS-free).

Every function takes and returns points as an (N, 3) float32 array in metres (any frame; the
operations are frame-independent) and never raises for empty, tiny or degenerate input. Rows
with a NaN or an infinite coordinate are dropped before any filter. Filtering uses Open3D
(thesis 4.1.3, 4.2.1, 4.2.2); the box is Open3D's minimal oriented bounding box (thesis 4.4).

Typical use (mapping of one detection, merging of two observations in the world model)::

    cfg = CloudFilterConfig()                       # voxel 0.03 m, SOR, ROR, min_points
    points, counts = clean_cloud(raw_points, cfg)   # counts: points left after each stage
    if points.shape[0] >= cfg.min_points:
        box = oriented_box(points)

Open3D parallelizes its neighbour searches with OpenMP. On a small, shared CPU (the robot's
2-4 cores run the detector too) the OpenMP threads spin against each other and the filters get
~10x slower; the nodes' launch files set ``OMP_NUM_THREADS=1`` for that reason.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

import numpy as np
import open3d as o3d

from semantic_mapping.types import OrientedBox

__all__ = ['CloudFilterConfig', 'as_points', 'voxel_downsample', 'statistical_outlier_removal',
           'radius_outlier_removal', 'clean_cloud', 'oriented_box', 'pca_box', 'STAGES']

#: Keys of the counts that :func:`clean_cloud` returns, in pipeline order.
STAGES = ('input', 'finite', 'voxel', 'sor', 'ror')


@dataclasses.dataclass
class CloudFilterConfig:
    """Parameters of :func:`clean_cloud` (one object's cloud, thesis 4.1.3 and 4.2).

    Attributes:
        voxel_size: voxel edge for downsampling, metres (thesis: 0.03); 0 turns it off.
        sor_nb_neighbors: neighbours whose mean distance statistical outlier removal compares;
            0 turns SOR off.
        sor_std_ratio: a point is an outlier when its mean neighbour distance exceeds the cloud's
            mean by more than this many standard deviations.
        ror_nb_points: radius outlier removal keeps a point with at least this many other
            points within ``ror_radius``; 0 turns ROR off.
        ror_radius: radius of that neighbourhood, metres.
        min_points: an object with fewer points left after cleaning is dropped by the caller
            (mapping, world model); :func:`clean_cloud` also skips the remaining stages once a
            cloud falls below it.
    """

    voxel_size: float = 0.03
    sor_nb_neighbors: int = 20
    sor_std_ratio: float = 2.0
    ror_nb_points: int = 4
    ror_radius: float = 0.08
    min_points: int = 5

    def __post_init__(self) -> None:
        if not self.voxel_size >= 0.0:
            raise ValueError('voxel_size must be >= 0 metres (0 = off), got %r' % self.voxel_size)
        if self.sor_nb_neighbors < 0:
            raise ValueError('sor_nb_neighbors must be >= 0 (0 = off), got %r'
                             % self.sor_nb_neighbors)
        if self.sor_nb_neighbors > 0 and not self.sor_std_ratio > 0.0:
            raise ValueError('sor_std_ratio must be > 0, got %r' % self.sor_std_ratio)
        if self.ror_nb_points < 0:
            raise ValueError('ror_nb_points must be >= 0 (0 = off), got %r' % self.ror_nb_points)
        if self.ror_nb_points > 0 and not self.ror_radius > 0.0:
            raise ValueError('ror_radius must be > 0 metres, got %r' % self.ror_radius)
        if self.min_points < 1:
            raise ValueError('min_points must be >= 1, got %r' % self.min_points)


def as_points(points: np.ndarray) -> np.ndarray:
    """``points`` as a C-contiguous (N, 3) float32 array with the non-finite rows removed.

    Raises:
        ValueError: the array cannot be viewed as (N, 3).
    """
    pts = np.asarray(points)
    if pts.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError('points must have shape (N, 3), got %s' % (pts.shape,))
    pts = np.ascontiguousarray(pts, dtype=np.float32)
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():
        pts = pts[finite]
    return pts


def _to_o3d(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))


def _from_o3d(cloud: o3d.geometry.PointCloud) -> np.ndarray:
    return np.asarray(cloud.points, dtype=np.float32).reshape(-1, 3)


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Replace the points of each occupied voxel (edge ``voxel`` metres) by their centroid.

    Open3D's ``voxel_down_sample``. ``voxel`` <= 0 returns the (finite) points unchanged.

    Args:
        points: (N, 3) metres.
        voxel: voxel edge, metres.

    Returns:
        (M, 3) float32, M <= N, one point per occupied voxel.
    """
    pts = as_points(points)
    if voxel <= 0.0 or pts.shape[0] <= 1:
        return pts
    return _from_o3d(_to_o3d(pts).voxel_down_sample(float(voxel)))


def statistical_outlier_removal(points: np.ndarray, nb_neighbors: int,
                                std_ratio: float) -> np.ndarray:
    """Drop points whose mean distance to their ``nb_neighbors`` nearest neighbours exceeds the
    cloud's mean of that distance by more than ``std_ratio`` standard deviations.

    Open3D's ``remove_statistical_outlier``. ``nb_neighbors`` <= 0 turns it off; a cloud with
    fewer than 3 points is returned as is (no statistics); a cloud with at most
    ``nb_neighbors`` points uses N - 1 neighbours.

    Args:
        points: (N, 3) metres.

    Returns:
        (M, 3) float32, the inliers in input order.
    """
    pts = as_points(points)
    n = pts.shape[0]
    if nb_neighbors <= 0 or n < 3:
        return pts
    k = int(min(nb_neighbors, n - 1))
    _, index = _to_o3d(pts).remove_statistical_outlier(nb_neighbors=k, std_ratio=float(std_ratio))
    return pts[np.asarray(index, dtype=np.int64)]


def radius_outlier_removal(points: np.ndarray, nb_points: int, radius: float) -> np.ndarray:
    """Keep the points that have at least ``nb_points`` other points within ``radius`` metres.

    Open3D's ``remove_radius_outlier``. ``nb_points`` <= 0 or ``radius`` <= 0 turns it off.

    Args:
        points: (N, 3) metres.

    Returns:
        (M, 3) float32, the inliers in input order.
    """
    pts = as_points(points)
    if nb_points <= 0 or radius <= 0.0 or pts.shape[0] == 0:
        return pts
    _, index = _to_o3d(pts).remove_radius_outlier(nb_points=int(nb_points), radius=float(radius))
    return pts[np.asarray(index, dtype=np.int64)]


def clean_cloud(points: np.ndarray, cfg: CloudFilterConfig) -> Tuple[np.ndarray, Dict[str, int]]:
    """Voxel downsampling, then statistical, then radius outlier removal (thesis 4.1.3, 4.2).

    The same as :func:`voxel_downsample`, :func:`statistical_outlier_removal` and
    :func:`radius_outlier_removal` in turn, with one Open3D cloud passed between the stages.
    Stages stop early once fewer than ``cfg.min_points`` points are left; the caller drops
    such an object (``points.shape[0] < cfg.min_points``).

    Args:
        points: (N, 3) metres, one object.
        cfg: filter parameters.

    Returns:
        (points, counts): the cleaned (M, 3) float32 points and the number of points after each
        stage, keys :data:`STAGES` (``input`` rows given, ``finite`` after dropping NaN/inf
        rows, ``voxel``, ``sor``, ``ror``; a skipped stage repeats the previous count).
    """
    raw = np.asarray(points)
    counts: Dict[str, int] = {'input': int(raw.shape[0]) if raw.size else 0}
    pts = as_points(raw)
    n = int(pts.shape[0])
    counts['finite'] = n
    pcd: Optional[o3d.geometry.PointCloud] = None
    if n >= cfg.min_points and cfg.voxel_size > 0.0 and n > 1:
        pcd = _to_o3d(pts).voxel_down_sample(float(cfg.voxel_size))
        n = len(pcd.points)
    counts['voxel'] = n
    if n >= cfg.min_points and cfg.sor_nb_neighbors > 0 and n >= 3:
        pcd = pcd if pcd is not None else _to_o3d(pts)
        k = int(min(cfg.sor_nb_neighbors, n - 1))
        pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=k, std_ratio=float(cfg.sor_std_ratio))
        n = len(pcd.points)
    counts['sor'] = n
    if n >= cfg.min_points and cfg.ror_nb_points > 0 and cfg.ror_radius > 0.0 and n > 0:
        pcd = pcd if pcd is not None else _to_o3d(pts)
        pcd, _ = pcd.remove_radius_outlier(nb_points=int(cfg.ror_nb_points),
                                           radius=float(cfg.ror_radius))
        n = len(pcd.points)
    counts['ror'] = n
    return (_from_o3d(pcd) if pcd is not None else pts), counts


def _right_handed(R: np.ndarray) -> np.ndarray:
    R = np.array(R, dtype=np.float64)
    if np.linalg.det(R) < 0.0:
        R[:, 2] = -R[:, 2]
    return R


def pca_box(points: np.ndarray, min_extent: float = 0.005) -> OrientedBox:
    """The box aligned with the principal axes of ``points`` (largest variance first), its sides
    at least ``min_extent`` metres. Works for any N >= 1 (collinear, coplanar, repeated points);
    N = 0 gives :meth:`OrientedBox.empty`.

    Args:
        points: (N, 3) metres.

    Returns:
        OrientedBox with a right-handed ``R`` (columns = axes) and ``extent`` >= ``min_extent``.
    """
    pts = as_points(points).astype(np.float64)
    n = pts.shape[0]
    if n == 0:
        return OrientedBox.empty()
    mu = pts.mean(axis=0)
    if n == 1:
        R = np.eye(3)
    else:
        cov = np.cov((pts - mu).T, bias=True)
        w, V = np.linalg.eigh(cov)
        R = _right_handed(V[:, ::-1])
    local = (pts - mu) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    center = mu + R @ ((lo + hi) * 0.5)
    extent = np.maximum(hi - lo, float(min_extent))
    return OrientedBox(center=center, R=R, extent=extent)


def _is_degenerate(pts: np.ndarray, rel_tol: float = 1e-6) -> bool:
    """True when the points do not span 3D (fewer than 4, collinear or coplanar)."""
    if pts.shape[0] < 4:
        return True
    centered = pts.astype(np.float64) - pts.mean(axis=0)
    s = np.linalg.svd(centered, compute_uv=False)
    return not s[0] > 0.0 or s[2] <= rel_tol * s[0]


def oriented_box(points: np.ndarray, min_extent: float = 0.005) -> OrientedBox:
    """Minimal oriented bounding box of a cloud, as Open3D computes it
    (``get_minimal_oriented_bounding_box``, thesis 4.4).

    Never raises: a cloud that does not span 3D (fewer than 4 points, collinear, coplanar) or
    on which Open3D/qhull fails gets :func:`pca_box` instead; an empty cloud gets
    :meth:`OrientedBox.empty`. Every side is at least ``min_extent`` metres.

    Args:
        points: (N, 3) metres.
        min_extent: smallest side length, metres.

    Returns:
        OrientedBox (``center`` (3,), right-handed ``R`` (3, 3) with the box axes as columns,
        ``extent`` (3,) full side lengths), float64, in the frame of ``points``.
    """
    pts = as_points(points)
    if pts.shape[0] == 0:
        return OrientedBox.empty()
    if _is_degenerate(pts):
        return pca_box(pts, min_extent)
    try:
        obb = _to_o3d(pts).get_minimal_oriented_bounding_box(robust=False)
        center = np.asarray(obb.center, dtype=np.float64).copy()
        R = np.asarray(obb.R, dtype=np.float64)
        extent = np.asarray(obb.extent, dtype=np.float64).copy()
    except RuntimeError:
        return pca_box(pts, min_extent)
    if not (np.isfinite(center).all() and np.isfinite(R).all() and np.isfinite(extent).all()):
        return pca_box(pts, min_extent)
    return OrientedBox(center=center, R=_right_handed(R), extent=np.maximum(extent, min_extent))
