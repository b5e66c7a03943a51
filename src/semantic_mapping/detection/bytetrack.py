"""ByteTrack (Zhang et al., "ByteTrack: Multi-Object Tracking by Associating Every Detection
Box", ECCV 2022), ROS-free.

Per frame:

1. Detections are split by score: high (>= ``track_high_thresh``), low
   (``track_low_thresh`` < score < high); the rest are dropped.
2. Every tracked and lost track is moved by its Kalman filter (constant velocity in
   x, y, aspect ratio, height).
3. First association: high detections vs tracked + lost tracks, IoU distance (optionally fused
   with the detection score), Hungarian assignment with ``match_thresh``. Lost tracks that match
   are re-found.
4. Second association: low detections vs the tracked tracks still unmatched, IoU distance,
   ``second_match_thresh``. Tracks still unmatched become lost.
5. Unconfirmed tracks (started last frame) vs the remaining high detections
   (``unconfirmed_match_thresh``); an unmatched unconfirmed track is removed.
6. Remaining high detections scoring at least ``new_track_thresh`` start new tracks. A new
   track is unconfirmed (only on the tracker's very first frame is it confirmed at once:
   nothing could have confirmed it earlier).
7. Lost tracks older than ``track_buffer * frame_rate / 30`` frames are removed.

The output is one instance per confirmed track matched in this frame: the matched detection
itself (its own mask, class and score) with the track's ID set. IDs are unique for the
tracker's life (a per-tracker counter, never reused).

When a detection is published: with ``new_track_thresh`` = ``track_high_thresh`` (0.5, the
default) every detection scored >= 0.5 that no track takes starts one. On that first frame it
is not published at all (neither with an ID nor with track_id -1); from the next frame on, when
a high detection of its class matches the track (step 5: 1 - IoU x score <=
``unconfirmed_match_thresh``, i.e. IoU >= 0.6 at score 0.5, any static box), it is published
with the track's ID, the same ID in every later frame it is matched. Why not publish the first
frame with -1: the mapping and world stages key an object's continuity on ``track_id``; a -1
observation would enter the world untracked (matched by geometry only) one frame before the
same object arrives with its ID, and it would let through the one-frame false positives the
unconfirmed stage exists to hold back. The cost is one frame (33 ms at 30 Hz) per new track.
A detection between ``track_low_thresh`` and ``track_high_thresh`` never starts a track; it can
only keep an existing confirmed one (step 4).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from semantic_mapping.detection.config import TrackerConfig
from semantic_mapping.types import Instance

# --------------------------------------------------------------------------------- Kalman filter

_STD_POS = 1.0 / 20
_STD_VEL = 1.0 / 160


class KalmanFilterXYAH:
    """Constant-velocity Kalman filter on (cx, cy, aspect = w / h, h) in pixels, with the
    ByteTrack/DeepSORT noise model (standard deviations proportional to the box height)."""

    def __init__(self) -> None:
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)  # dt = 1 frame
        self.H = np.eye(4, 8)

    @staticmethod
    def initiate(z: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Mean (8,) and covariance (8, 8) of a new track from a measurement (4,)."""
        mean = np.r_[z, np.zeros(4)]
        h = z[3]
        std = np.array([2 * _STD_POS * h, 2 * _STD_POS * h, 1e-2, 2 * _STD_POS * h,
                        10 * _STD_VEL * h, 10 * _STD_VEL * h, 1e-5, 10 * _STD_VEL * h])
        return mean, np.diag(std ** 2)

    def predict(self, means: np.ndarray, covs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Predict (N, 8) means and (N, 8, 8) covariances one frame ahead (vectorized)."""
        h = means[:, 3]
        std = np.stack([_STD_POS * h, _STD_POS * h, np.full_like(h, 1e-2), _STD_POS * h,
                        _STD_VEL * h, _STD_VEL * h, np.full_like(h, 1e-5), _STD_VEL * h], axis=1)
        Q = np.zeros((len(h), 8, 8))
        idx = np.arange(8)
        Q[:, idx, idx] = std ** 2
        means = means @ self.F.T
        covs = self.F @ covs @ self.F.T + Q
        return means, covs

    def update(self, means: np.ndarray, covs: np.ndarray, z: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray]:
        """Correct (N, 8) means and (N, 8, 8) covariances with (N, 4) measurements."""
        h = means[:, 3]
        r = np.stack([_STD_POS * h, _STD_POS * h, np.full_like(h, 1e-1), _STD_POS * h], axis=1)
        S = covs[:, :4, :4].copy()  # H P H^T with H = [I 0]
        idx = np.arange(4)
        S[:, idx, idx] += r ** 2
        PHt = covs[:, :, :4]  # (N, 8, 4)
        K = np.swapaxes(solve_spd(S, np.swapaxes(PHt, 1, 2)), 1, 2)  # (N, 8, 4)
        innov = z - means[:, :4]
        means = means + np.einsum('nij,nj->ni', K, innov)
        covs = covs - K @ S @ np.swapaxes(K, 1, 2)
        return means, covs


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with A X = B for a batch of small symmetric positive-definite systems.

    Gaussian elimination (no pivoting needed for SPD matrices) vectorized over the batch: for
    4x4 systems it avoids a LAPACK call per track, whose thread start-up dominates on a busy CPU.

    Args:
        A: (N, n, n); B: (N, n, k). Returns (N, n, k).
    """
    A = np.array(A, dtype=np.float64, copy=True)
    X = np.array(B, dtype=np.float64, copy=True)
    n = A.shape[1]
    for k in range(n):
        piv = A[:, k, k][:, None]
        f = A[:, k + 1:, k] / piv  # (N, n-k-1)
        A[:, k + 1:, k:] -= f[:, :, None] * A[:, k, k:][:, None, :]
        X[:, k + 1:] -= f[:, :, None] * X[:, k][:, None, :]
    for k in range(n - 1, -1, -1):
        X[:, k] = (X[:, k] - np.einsum('nj,njk->nk', A[:, k, k + 1:], X[:, k + 1:])) \
            / A[:, k, k][:, None]
    return X


# ------------------------------------------------------------------------------------- helpers

def tlwh_to_xyah(tlwh: np.ndarray) -> np.ndarray:
    """(4,) box x, y (top-left), w, h in pixels -> (4,) float64 Kalman measurement cx, cy
    (pixels), aspect w / h, h (pixels; at least 1e-6, so the aspect stays finite)."""
    x, y, w, h = (float(v) for v in tlwh)
    h = max(h, 1e-6)
    return np.array([x + w / 2, y + h / 2, w / h, h])


def tlwh_to_xyah_batch(tlwh: np.ndarray) -> np.ndarray:
    """(N, 4) boxes x, y, w, h in pixels -> (N, 4) float64 measurements, row for row what
    :func:`tlwh_to_xyah` gives (the same float64 operations, vectorized)."""
    tlwh = np.asarray(tlwh, dtype=np.float64).reshape(-1, 4)
    x, y, w = tlwh[:, 0], tlwh[:, 1], tlwh[:, 2]
    h = np.maximum(tlwh[:, 3], 1e-6)
    return np.stack([x + w / 2, y + h / 2, w / h, h], axis=1)


def xyah_to_xyxy(m: np.ndarray) -> np.ndarray:
    """(..., >=4) Kalman means -> (..., 4) x1, y1, x2, y2."""
    cx, cy, a, h = m[..., 0], m[..., 1], m[..., 2], m[..., 3]
    w = a * h
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=-1)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU of (N, 4) and (M, 4) x1, y1, x2, y2 boxes."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(axis=2)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(axis=1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(axis=1)
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-12)


def linear_assignment(cost: np.ndarray, thresh: float
                      ) -> Tuple[List[Tuple[int, int]], List[int], List[int]]:
    """Minimum-cost matching where a pair costing more than ``thresh`` is never made (an
    unmatched row or column costs thresh / 2, as ``lapjv`` with ``cost_limit``).

    Returns:
        matches (row, col), unmatched rows, unmatched columns.
    """
    n, m = cost.shape
    if n == 0 or m == 0:
        return [], list(range(n)), list(range(m))
    big = 1e9
    aug = np.full((n + m, m + n), big)
    aug[:n, :m] = np.where(cost <= thresh, cost, big)
    aug[np.arange(n), m + np.arange(n)] = thresh / 2.0
    aug[n + np.arange(m), np.arange(m)] = thresh / 2.0
    aug[n:, m:] = 0.0
    rows, cols = linear_sum_assignment(aug)
    matches = [(int(r), int(c)) for r, c in zip(rows, cols) if r < n and c < m
               and cost[r, c] <= thresh]
    mr = {r for r, _ in matches}
    mc = {c for _, c in matches}
    return matches, [r for r in range(n) if r not in mr], [c for c in range(m) if c not in mc]


# --------------------------------------------------------------------------------------- tracks

TRACKED, LOST, REMOVED = 'tracked', 'lost', 'removed'


@dataclasses.dataclass
class Track:
    """One tracklet.

    Attributes:
        track_id: ID, unique for the tracker's life (from 1).
        mean: (8,) float64 Kalman state cx, cy, aspect, h and their velocities per frame
            (pixels, pixels/frame).
        cov: (8, 8) float64 state covariance.
        instance: the detection it was last associated with.
        state: ``tracked``, ``lost`` or ``removed``.
        is_activated: confirmed (matched in a second frame, or started on the first frame).
        start_frame, frame_id: tracker frame numbers of its start and of its last match.
        tracklet_len: frames matched since it started or was re-found.
    """

    track_id: int
    mean: np.ndarray
    cov: np.ndarray
    instance: Instance
    state: str = TRACKED
    is_activated: bool = False
    start_frame: int = 0
    frame_id: int = 0  # last frame with an associated detection
    tracklet_len: int = 0

    @property
    def xyxy(self) -> np.ndarray:
        """(4,) float64 x1, y1, x2, y2 in pixels of the Kalman state (the predicted box)."""
        return xyah_to_xyxy(self.mean)

    @property
    def class_id(self) -> int:
        """Class id of the detection last associated with the track."""
        return self.instance.class_id


@dataclasses.dataclass
class _Det:
    instance: Instance
    xyxy: np.ndarray
    score: float


class ByteTracker:
    """ByteTrack over :class:`~semantic_mapping.types.Instance` lists.

    Usage::

        tracker = ByteTracker(TrackerConfig())
        tracked = tracker.update(instances)   # one call per frame, instances untracked
    """

    def __init__(self, cfg: Optional[TrackerConfig] = None):
        self.cfg = cfg or TrackerConfig()
        self.kf = KalmanFilterXYAH()
        self.frame_id = 0
        self.max_time_lost = int(self.cfg.frame_rate / 30.0 * self.cfg.track_buffer)
        self.tracked: List[Track] = []
        self.lost: List[Track] = []
        self._ids = itertools.count(1)

    # -------------------------------------------------------------------------------- helpers
    def _distance(self, tracks: Sequence[Track], dets: Sequence[_Det], fuse: bool) -> np.ndarray:
        if not tracks or not dets:
            return np.zeros((len(tracks), len(dets)))
        iou = iou_matrix(xyah_to_xyxy(np.array([t.mean for t in tracks])),
                         np.array([d.xyxy for d in dets]))
        if fuse:
            iou = iou * np.array([d.score for d in dets])[None, :]
        cost = 1.0 - iou
        if self.cfg.class_aware:
            same = (np.array([t.class_id for t in tracks])[:, None]
                    == np.array([d.instance.class_id for d in dets])[None, :])
            cost[~same] = np.inf
        return cost

    def _predict(self, tracks: Sequence[Track]) -> None:
        if not tracks:
            return
        means = np.array([t.mean for t in tracks])
        covs = np.array([t.cov for t in tracks])
        for t, m in zip(tracks, means):
            if t.state != TRACKED:
                m[7] = 0.0  # a lost track keeps its size
        means, covs = self.kf.predict(means, covs)
        for t, m, c in zip(tracks, means, covs):
            t.mean, t.cov = m, c

    def _update(self, pairs: Sequence[Tuple[Track, _Det]], refind: Sequence[bool]) -> None:
        """Correct the matched tracks with their detections (one batched Kalman update)."""
        if not pairs:
            return
        z = tlwh_to_xyah_batch(np.array([d.instance.box for _, d in pairs], dtype=np.float64))
        means, covs = self.kf.update(np.array([t.mean for t, _ in pairs]),
                                     np.array([t.cov for t, _ in pairs]), z)
        for (t, d), m, c, rf in zip(pairs, means, covs, refind):
            t.mean, t.cov = m, c
            t.instance = d.instance
            t.state = TRACKED
            t.is_activated = True
            t.frame_id = self.frame_id
            t.tracklet_len = 0 if rf else t.tracklet_len + 1

    # ---------------------------------------------------------------------------------- update
    def update(self, instances: Sequence[Instance]) -> List[Instance]:
        """Track one frame's instances.

        Args:
            instances: the frame's detections (box x, y, w, h in pixels; score 0..1).

        Returns:
            The instances of the confirmed tracks matched in this frame, each a copy of its own
            detection with ``track_id`` set, ordered by track ID.
        """
        cfg = self.cfg
        self.frame_id += 1
        dets = []
        for inst in instances:
            x, y, w, h = (float(v) for v in inst.box)
            if w <= 0 or h <= 0:
                continue
            dets.append(_Det(inst, np.array([x, y, x + w, y + h]), float(inst.score)))
        high = [d for d in dets if d.score >= cfg.track_high_thresh]
        low = [d for d in dets if cfg.track_low_thresh < d.score < cfg.track_high_thresh]

        unconfirmed = [t for t in self.tracked if not t.is_activated]
        confirmed = [t for t in self.tracked if t.is_activated]
        pool = confirmed + self.lost
        self._predict(pool)

        activated: List[Track] = []
        refound: List[Track] = []
        lost: List[Track] = []
        removed: List[Track] = []

        # 1. high detections vs tracked + lost
        cost = self._distance(pool, high, cfg.fuse_score)
        matches, u_track, u_high = linear_assignment(cost, cfg.match_thresh)
        was_lost = [pool[ti].state != TRACKED for ti, _ in matches]
        self._update([(pool[ti], high[di]) for ti, di in matches], was_lost)
        for (ti, _), wl in zip(matches, was_lost):
            (refound if wl else activated).append(pool[ti])

        # 2. low detections vs the still-unmatched tracked tracks
        remaining = [pool[i] for i in u_track if pool[i].state == TRACKED]
        cost = self._distance(remaining, low, False)
        matches, u_rem, _ = linear_assignment(cost, cfg.second_match_thresh)
        self._update([(remaining[ti], low[di]) for ti, di in matches], [False] * len(matches))
        activated.extend(remaining[ti] for ti, _ in matches)
        for i in u_rem:
            t = remaining[i]
            t.state = LOST
            lost.append(t)

        # 3. unconfirmed tracks vs the remaining high detections
        rest = [high[i] for i in u_high]
        cost = self._distance(unconfirmed, rest, cfg.fuse_score)
        matches, u_unconf, u_rest = linear_assignment(cost, cfg.unconfirmed_match_thresh)
        self._update([(unconfirmed[ti], rest[di]) for ti, di in matches], [False] * len(matches))
        activated.extend(unconfirmed[ti] for ti, _ in matches)
        for i in u_unconf:
            unconfirmed[i].state = REMOVED
            removed.append(unconfirmed[i])

        # 4. new tracks from confident unmatched detections
        for i in u_rest:
            d = rest[i]
            if d.score < cfg.new_track_thresh:
                continue
            mean, cov = self.kf.initiate(tlwh_to_xyah(np.asarray(d.instance.box, np.float64)))
            t = Track(track_id=next(self._ids), mean=mean, cov=cov, instance=d.instance,
                      state=TRACKED, is_activated=self.frame_id == 1,
                      start_frame=self.frame_id, frame_id=self.frame_id)
            activated.append(t)

        # 5. forget tracks lost for too long
        for t in self.lost:
            if t.state == LOST and self.frame_id - t.frame_id > self.max_time_lost:
                t.state = REMOVED
                removed.append(t)

        self.tracked = [t for t in self.tracked if t.state == TRACKED]
        ids = {id(t) for t in self.tracked}
        self.tracked += [t for t in activated + refound if id(t) not in ids]
        tracked_ids = {id(t) for t in self.tracked}
        self.lost = [t for t in self.lost + lost
                     if t.state == LOST and id(t) not in tracked_ids]
        self._remove_duplicates()

        out = []
        for t in sorted(self.tracked, key=lambda t: t.track_id):
            if t.is_activated and t.frame_id == self.frame_id:
                out.append(dataclasses.replace(t.instance, track_id=t.track_id))
        return out

    def _remove_duplicates(self) -> None:
        """A tracked and a lost track on the same box (IoU > 0.85; of the same class when
        ``class_aware``): keep the longer-lived one."""
        if not self.tracked or not self.lost:
            return
        iou = iou_matrix(xyah_to_xyxy(np.array([t.mean for t in self.tracked])),
                         xyah_to_xyxy(np.array([t.mean for t in self.lost])))
        drop_t, drop_l = set(), set()
        for i, j in zip(*np.nonzero(iou > 0.85)):
            a, b = self.tracked[i], self.lost[j]
            if self.cfg.class_aware and a.class_id != b.class_id:
                continue
            if a.frame_id - a.start_frame > b.frame_id - b.start_frame:
                drop_l.add(j)
            else:
                drop_t.add(i)
        self.tracked = [t for i, t in enumerate(self.tracked) if i not in drop_t]
        self.lost = [t for j, t in enumerate(self.lost) if j not in drop_l]

    def reset(self) -> None:
        """Forget every track (e.g. the image size changed); IDs keep counting up, so an ID is
        never given to two objects."""
        self.tracked, self.lost = [], []

    @property
    def tracks(self) -> List[Track]:
        """Tracked and lost tracks (for inspection)."""
        return self.tracked + self.lost
