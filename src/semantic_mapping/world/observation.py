"""Observations checked and prepared for the world model (ROS-free).

:func:`prepare_frame` turns one frame's :class:`~semantic_mapping.types.ObjectRecord` list into
:class:`Observation` entries (or a reason each bad one is refused), outside the map's lock: the
finite points, their centroid and their occupancy-grid cells are computed once here, and
re-identification, merging and support counting read them.

A record is refused (and the map never sees it) when it has

- more than ``max_observation_points`` rows (checked before anything else is computed),
- a score that is not a finite number,
- points that cannot be viewed as (N, 3),
- a stamp that is not finite,
- no label, or a label that is not a UTF-8 encodable ``str``,
- fewer than ``cleaning.min_points`` finite points (NaN/inf rows are dropped first).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Collection, List, Optional, Sequence, Tuple

import numpy as np

from semantic_mapping import occupancy
from semantic_mapping.cloud import as_points
from semantic_mapping.types import ObjectRecord
from semantic_mapping.world.config import WorldConfig


class Rejected(ValueError):
    """An observation the world model refuses; ``str(exc)`` says why (for
    :attr:`~semantic_mapping.world.model.UpdateResult.rejected`)."""


@dataclasses.dataclass
class Observation:
    """One checked observation, with what every later step needs computed once.

    Attributes:
        record: the observation as received (world frame; its ``points`` are not used after
            preparation, ``points`` below are).
        points: (N, 3) float32, C-contiguous, metres, world frame: the record's finite rows,
            N >= ``cleaning.min_points``.
        centroid: (3,) float64, mean of ``points``, metres.
        point_keys: (N,) int64, the ``dice_cell`` occupancy key of each row of ``points``
            (:func:`semantic_mapping.occupancy.point_keys`; -1 outside the packable range).
        keys: (K,) int64, the sorted unique valid ``point_keys``: the cells it occupies
            (what :func:`semantic_mapping.occupancy.voxel_keys` gives).
        stamp: its time, seconds (the frame's stamp when one was given, else the record's).
        dynamic: its label is one of ``dynamic_labels``.
        view_cells: its cells grown for the Dice of re-identification, computed once when
            first needed (:func:`semantic_mapping.world.reid.view_cells`; None until then).
    """

    record: ObjectRecord
    points: np.ndarray
    centroid: np.ndarray
    point_keys: np.ndarray
    keys: np.ndarray
    stamp: float
    dynamic: bool
    view_cells: Optional[Tuple[Optional[np.ndarray], Optional[np.ndarray]]] = \
        dataclasses.field(default=None, repr=False, compare=False)

    @property
    def label(self) -> str:
        """The record's label (non-empty, UTF-8 encodable)."""
        return self.record.label

    @property
    def track_id(self) -> int:
        """The record's tracker ID; -1 = untracked."""
        return int(self.record.track_id)

    @classmethod
    def of(cls, record: ObjectRecord, points: np.ndarray, cell: float, stamp: float,
           dynamic: bool) -> 'Observation':
        """An observation of ``record`` with ``points`` already checked ((N, 3) float32,
        C-contiguous, finite), its cells at ``cell`` metres."""
        point_keys = occupancy.point_keys(points, cell)
        return cls(record=record, points=points, centroid=points.astype(np.float64).mean(axis=0),
                   point_keys=point_keys, keys=np.unique(point_keys[point_keys >= 0]),
                   stamp=stamp, dynamic=dynamic)


def _utf8(label) -> bool:
    """True for a str that encodes to UTF-8 (messages, JSON and markers need that)."""
    if not isinstance(label, str):
        return False
    try:
        label.encode('utf-8')
    except UnicodeEncodeError:
        return False
    return True


def prepare(record: ObjectRecord, cfg: WorldConfig, dynamic_labels: Collection[str],
            stamp: Optional[float] = None) -> Observation:
    """Check one record and prepare it (see the module's list of what is refused).

    Args:
        record: points (N, 3) metres in ``cfg.frame_id``; label, score, stamp as received.
        cfg: ``max_observation_points``, ``cleaning.min_points`` and ``dice_cell`` are used.
        dynamic_labels: the labels of dynamic classes.
        stamp: the frame's time, seconds; None = ``record.stamp``.

    Raises:
        Rejected: why the record is refused.
    """
    try:
        t = float(stamp) if stamp is not None else float(record.stamp)
    except (TypeError, ValueError):
        t = math.nan
    raw = np.asarray(record.points)
    if raw.ndim == 2 and raw.shape[0] > cfg.max_observation_points:
        raise Rejected('%r: %d points, more than max_observation_points=%d (the mapping node '
                       'sends voxelized objects; check its cleaning.voxel_size)'
                       % (record.label, raw.shape[0], cfg.max_observation_points))
    try:
        score = float(record.score)
    except (TypeError, ValueError):
        score = math.nan
    if not math.isfinite(score):
        raise Rejected('%r: score %r is not a finite number (0..1)'
                       % (record.label, record.score))
    try:
        pts = as_points(raw)
    except (TypeError, ValueError) as exc:
        raise Rejected('%r: %s' % (record.label, exc)) from exc
    if not math.isfinite(t):
        raise Rejected('%r: stamp is not finite' % record.label)
    if not record.label:
        raise Rejected('observation without a label')
    if not _utf8(record.label):
        raise Rejected('%r: the label is not a UTF-8 encodable string' % (record.label,))
    if pts.shape[0] < cfg.cleaning.min_points:
        raise Rejected('%r: %d points, fewer than cleaning.min_points=%d'
                       % (record.label, pts.shape[0], cfg.cleaning.min_points))
    return Observation.of(record, pts, cfg.dice_cell, t, record.label in dynamic_labels)


def prepare_frame(records: Sequence[ObjectRecord], cfg: WorldConfig,
                  dynamic_labels: Collection[str], stamp: Optional[float] = None
                  ) -> Tuple[List[Optional[Observation]], List[str]]:
    """:func:`prepare` for each record of one frame.

    Returns:
        (per record, its :class:`Observation` or None when refused; the refusal reasons, in
        record order).
    """
    out: List[Optional[Observation]] = []
    rejected: List[str] = []
    for rec in records:
        try:
            out.append(prepare(rec, cfg, dynamic_labels, stamp))
        except Rejected as exc:
            rejected.append(str(exc))
            out.append(None)
    return out, rejected
