"""Point-cloud operations shared by the mapping node and the world model (ROS-free).

Every function takes and returns points as an (N, 3) float32 array in metres (any frame; the
operations are frame-independent) and never raises for empty, tiny or degenerate input. Rows
with a NaN or an infinite coordinate are dropped before any filter. Voxel downsampling
(thesis 4.1.3) and the box (Open3D's minimal oriented bounding box, thesis 4.4) are Open3D's;
the outlier filters (4.2.1, 4.2.2) follow Open3D's definitions exactly but run on one scipy
cKDTree k-nearest-neighbour query that serves both (Open3D builds a tree and searches twice).

Typical use (mapping of one detection, merging of two observations in the world model)::

    cfg = CloudFilterConfig()                       # voxel 0.03 m, SOR, ROR, min_points
    points, counts = clean_cloud(raw_points, cfg)   # counts: points left after each stage
    if points.shape[0] >= cfg.min_points:
        box = oriented_box(points)

Open3D parallelizes some loops with OpenMP. On a small, shared CPU (the robot's 2-4 cores run
the detector too) the OpenMP threads spin against each other and get ~10x slower; the nodes'
launch files set ``OMP_NUM_THREADS=1`` for that reason. The cKDTree queries are single-threaded.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, Optional, Tuple

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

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
    if not np.isfinite(pts).all():                  # the row test only when a row fails
        pts = pts[np.isfinite(pts).all(axis=1)]
    return pts


def _to_o3d(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))


#: Open3D indexes voxels with an int: a grid wider than this many voxels raises "voxel_size is
#: too small" (PointCloud::VoxelDownSample); such a cloud is voxelized in numpy instead.
_O3D_MAX_VOXELS = 2147483647.0


def _voxel_centroids64(pts: np.ndarray, voxel: float) -> np.ndarray:
    """Open3D's ``voxel_down_sample`` of finite (N >= 2, 3) float32 points as (M, 3) float64;
    the same grid (anchored half a voxel below the minimum) in numpy when it is too wide for
    Open3D (e.g. a stray point kilometres away)."""
    # the overall range bounds every axis' range (and is much cheaper to reduce)
    if float(pts.max()) - float(pts.min()) + voxel <= voxel * _O3D_MAX_VOXELS:
        return np.asarray(_to_o3d(pts).voxel_down_sample(voxel).points)
    p = pts.astype(np.float64)
    lo = p.min(axis=0)
    if float((p.max(axis=0) - lo).max()) + voxel <= voxel * _O3D_MAX_VOXELS:
        return np.asarray(_to_o3d(pts).voxel_down_sample(voxel).points)
    _, inv = np.unique(np.floor((p - (lo - 0.5 * voxel)) / voxel), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = np.bincount(inv).astype(np.float64)
    return np.stack([np.bincount(inv, weights=p[:, k]) / n for k in range(3)], axis=1)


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
    return _voxel_centroids64(pts, float(voxel)).astype(np.float32)


def _knn(pts: np.ndarray, k: int) -> Tuple[cKDTree, np.ndarray, np.ndarray]:
    """(tree, distances (N, k), indices (N, k)) of the k nearest points of each (N, 3) point,
    the point itself included (distance 0), nearest first; 1 <= k <= N. Float64 like Open3D's
    own search; single-threaded. The tree splits at the sliding midpoint, not the median
    (``balanced_tree=False``): built faster, and the search is exact either way (the same
    distances; indices may differ only among equally distant points)."""
    tree = cKDTree(np.asarray(pts, dtype=np.float64), balanced_tree=False)
    d, i = tree.query(tree.data, k=k)
    if k == 1:
        d, i = d[:, None], i[:, None]
    return tree, d, i


def _sor_mask(avg: np.ndarray, std_ratio: float) -> np.ndarray:
    """Open3D's statistical outlier test on the (N,) mean neighbour distances (self included):
    threshold = mean + ``std_ratio`` * std over the points (std with N - 1); a point is kept
    when its mean distance is > 0 and below the threshold. Returns the (N,) bool keep mask."""
    n = avg.shape[0]
    pos = avg > 0.0
    mean = float(avg[pos].sum()) / n
    sq = float(np.square(avg[pos] - mean).sum())
    std = np.sqrt(sq / (n - 1)) if n > 1 else 0.0
    return pos & (avg < mean + float(std_ratio) * std)


def _ror_mask(tree: cKDTree, dist: np.ndarray, index: np.ndarray, keep: np.ndarray,
              nb_points: int, radius: float) -> np.ndarray:
    """Points of ``keep`` with more than ``nb_points`` points of ``keep`` (themselves included)
    within ``radius``, from the k-nearest lists; a point whose whole list lies within the
    radius and that is not already decided gets an exact ball query."""
    count = np.count_nonzero((dist <= radius) & keep[index], axis=1)
    out = keep & (count > nb_points)
    unsure = np.flatnonzero(keep & ~out & (dist[:, -1] <= radius))
    if unsure.size:
        for j, nbrs in zip(unsure, tree.query_ball_point(tree.data[unsure], radius)):
            out[j] = int(np.count_nonzero(keep[np.asarray(nbrs, dtype=np.int64)])) > nb_points
    return out


def statistical_outlier_removal(points: np.ndarray, nb_neighbors: int,
                                std_ratio: float) -> np.ndarray:
    """Drop points whose mean distance to their ``nb_neighbors`` nearest neighbours exceeds the
    cloud's mean of that distance by more than ``std_ratio`` standard deviations.

    Open3D's ``remove_statistical_outlier`` semantics (the point itself is one of the
    neighbours, at distance 0; standard deviation with N - 1; kept when the mean distance is
    > 0 and below ``mean + std_ratio * std``), with one scipy cKDTree query.
    ``nb_neighbors`` <= 0 turns it off; a cloud with fewer than 3 points is returned as is (no
    statistics); a cloud with at most ``nb_neighbors`` points uses N - 1 neighbours.

    Args:
        points: (N, 3) metres.

    Returns:
        (M, 3) float32, the inliers in input order.
    """
    pts = as_points(points)
    n = pts.shape[0]
    if nb_neighbors <= 0 or n < 3:
        return pts
    _, d, _ = _knn(pts, int(min(nb_neighbors, n - 1)))
    return pts[_sor_mask(d.sum(axis=1) / d.shape[1], std_ratio)]


def radius_outlier_removal(points: np.ndarray, nb_points: int, radius: float) -> np.ndarray:
    """Keep the points that have at least ``nb_points`` other points within ``radius`` metres.

    Open3D's ``remove_radius_outlier`` semantics, with a scipy cKDTree. ``nb_points`` <= 0 or
    ``radius`` <= 0 turns it off.

    Args:
        points: (N, 3) metres.

    Returns:
        (M, 3) float32, the inliers in input order.
    """
    pts = as_points(points)
    if nb_points <= 0 or radius <= 0.0 or pts.shape[0] == 0:
        return pts
    tree = cKDTree(pts.astype(np.float64))
    count = tree.query_ball_point(tree.data, float(radius), return_length=True)
    return pts[np.asarray(count) > int(nb_points)]


def clean_cloud(points: np.ndarray, cfg: CloudFilterConfig) -> Tuple[np.ndarray, Dict[str, int]]:
    """Voxel downsampling, then statistical, then radius outlier removal (thesis 4.1.3, 4.2).

    The same result as :func:`voxel_downsample`, :func:`statistical_outlier_removal` and
    :func:`radius_outlier_removal` in turn (Open3D's definitions), with one k-nearest-neighbour
    query (scipy cKDTree) of the voxelized cloud serving both outlier filters (the radius
    counts of the SOR inliers are taken from the same neighbour lists; only a point whose
    whole list lies inside the radius and that would be dropped gets an exact ball query).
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
    p64: Optional[np.ndarray] = None  # float64 points after voxelization
    if n >= cfg.min_points and cfg.voxel_size > 0.0 and n > 1:
        p64 = _voxel_centroids64(pts, float(cfg.voxel_size))
        n = int(p64.shape[0])
    counts['voxel'] = n
    do_ror = cfg.ror_nb_points > 0 and cfg.ror_radius > 0.0
    keep: Optional[np.ndarray] = None
    if n >= cfg.min_points and cfg.sor_nb_neighbors > 0 and n >= 3:
        p64 = p64 if p64 is not None else pts.astype(np.float64)
        k_sor = int(min(cfg.sor_nb_neighbors, n - 1))
        k = int(min(n, max(k_sor, cfg.ror_nb_points + 1))) if do_ror else k_sor
        tree, d, i = _knn(p64, k)
        keep = _sor_mask(d[:, :k_sor].sum(axis=1) / k_sor, cfg.sor_std_ratio)
        n = int(np.count_nonzero(keep))
    counts['sor'] = n
    if n >= cfg.min_points and do_ror and n > 0:
        if keep is None:
            p64 = p64 if p64 is not None else pts.astype(np.float64)
            tree, d, i = _knn(p64, int(min(n, cfg.ror_nb_points + 1)))
            keep = np.ones(n, dtype=bool)
        keep = _ror_mask(tree, d, i, keep, int(cfg.ror_nb_points), float(cfg.ror_radius))
        n = int(np.count_nonzero(keep))
    counts['ror'] = n
    if p64 is None:
        return pts, counts
    return (p64[keep] if keep is not None else p64).astype(np.float32), counts


def _det3(m) -> float:
    """Determinant of a 3x3 nested sequence (plain floats: no numpy call overhead)."""
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def _right_handed(R: np.ndarray) -> np.ndarray:
    R = np.array(R, dtype=np.float64)
    if _det3(R.tolist()) < 0.0:
        R[:, 2] = -R[:, 2]
    return R


def _sym3_eigenvalues(c) -> Tuple[float, float, float]:
    """Eigenvalues (ascending) of a symmetric 3x3 nested sequence, closed form (Smith 1961)."""
    q = (c[0][0] + c[1][1] + c[2][2]) / 3.0
    p1 = c[0][1] ** 2 + c[0][2] ** 2 + c[1][2] ** 2
    p2 = (c[0][0] - q) ** 2 + (c[1][1] - q) ** 2 + (c[2][2] - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    if not p > 0.0:
        return q, q, q
    b = [[(c[i][j] - (q if i == j else 0.0)) / p for j in range(3)] for i in range(3)]
    r = min(1.0, max(-1.0, _det3(b) / 2.0))
    phi = math.acos(r) / 3.0
    hi = q + 2.0 * p * math.cos(phi)
    lo = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return lo, 3.0 * q - hi - lo, hi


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
    """True when the points do not span 3D (fewer than 4, collinear or coplanar): the smallest
    singular value of the centred cloud at most ``rel_tol`` times the largest (from the 3x3
    scatter matrix, whose eigenvalues are the squared singular values)."""
    n = pts.shape[0]
    if n < 4:
        return True
    p64 = pts.astype(np.float64)
    centered = p64 - p64.sum(axis=0) / n
    lo, _, hi = _sym3_eigenvalues((centered.T @ centered).tolist())
    return not hi > 0.0 or lo <= (rel_tol ** 2) * hi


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
