"""Configuration of the world model and the world node (``config/world.yaml``)."""

from __future__ import annotations

import dataclasses
import math
from typing import List

from semantic_mapping.cloud import CloudFilterConfig


@dataclasses.dataclass
class WorldConfig:
    """Parameters of :class:`~semantic_mapping.world.model.WorldModel` and the world node.

    Defaults are identical to ``config/world.yaml``.

    Attributes:
        frame_id: fixed frame the map is kept in; observations in another frame are refused.
        search_radius: re-identification candidates have their centroid within this distance of
            the new observation's centroid, metres (Algorithm 3, line 2).
        dice_threshold: a candidate with the same label matches when the 3D Dice exceeds this;
            one with a different label needs twice this (Algorithm 3; thesis: 0.2).
        dice_cell: occupancy-grid cell size for the Dice, metres.
        dice_mode: ``local``: an observation is compared with the part of the object within
            ``dice_neighbourhood`` cells of it, with ``dice_tolerance`` cells of tolerance (a
            partial view of a large reconstructed object scores by how well it fits there);
            ``global``: the plain Dice of the whole clouds (thesis Algorithm 3).
        dice_neighbourhood: cells (Chebyshev) around the observation that count as the part of
            the object it could have seen (``local``).
        dice_tolerance: an observation cell is shared when an object cell lies within this many
            cells (``local``; 0 = same cell), absorbing depth noise at cell borders.
        track_gap: an observation goes to the object with its track ID (same label, within
            ``search_radius``) when that object was seen at most this many seconds before;
            0 = track IDs are not used for re-identification.
        fuse_fragments: when one observation matches several objects of its label, they are
            fused into one (fragments of one object that this view connects).
        support_ratio: the reported cloud (services, saved maps) leaves out the points in
            ``dice_cell`` cells seen in fewer frames than this fraction of the most-seen
            neighbouring cell (depth noise beside the surface); 0 = every stored point.
        cleaning: how a merged cloud is voxelized and cleaned (as the mapping node does).
        max_observation_points: an observation with more points is refused (the mapping node
            sends voxelized objects of a few thousand points; a far larger cloud is a wrong
            input that would stall the map).
        merge_mode: ``incremental``: only the part of a new observation farther than one voxel
            from the object's cloud is voxelized and cleaned (with the stored points around it)
            and added; ``full``: the whole concatenated cloud is voxelized and cleaned again at every
            merge (thesis 5.4.1; its cost grows with the object's size).
        confirm_detections: an object is confirmed once seen in at least this many frames ...
        confirm_window: ... within this many seconds; an unconfirmed object whose first
            observation is older than this is removed by clean-up.
        dynamic_labels: classes that move (e.g. person): replaced by their latest observation
            instead of accumulated.
        dynamic_timeout: a dynamic object not seen for this many seconds is removed by
            clean-up.
        publish_rate: rate of ``~objects`` (and of ``~markers`` / ``~map_cloud`` while
            subscribed), Hz; 0 = off.
        cleanup_period: period of the clean-up thread, seconds; 0 = only on request.
        map_dir: directory that ``~save_map`` / ``~load_map`` paths must lie in; the map in it
            is loaded at start-up when it has an ``objects.json``. Empty = no persistence.
        allow_paths_outside_map_dir: False: ``~save_map`` / ``~load_map`` paths must resolve
            (after ``..``, absolute paths and symlinks) to ``map_dir`` or inside it; True: any
            path the node's user may write (relative ones still resolve against ``map_dir``).
        autosave_period: save the map to ``map_dir`` every this many seconds; 0 = off.
        save_on_shutdown: save the map to ``map_dir`` when the node shuts down.
        marker_text_size: height of the text labels in RViz, metres.
    """

    frame_id: str = 'map'
    search_radius: float = 1.0
    dice_threshold: float = 0.2
    dice_cell: float = 0.05
    dice_mode: str = 'local'
    dice_neighbourhood: int = 2
    dice_tolerance: int = 1
    track_gap: float = 2.0
    fuse_fragments: bool = True
    support_ratio: float = 0.1
    cleaning: CloudFilterConfig = dataclasses.field(
        default_factory=lambda: CloudFilterConfig(min_points=20))
    max_observation_points: int = 200000
    merge_mode: str = 'incremental'
    confirm_detections: int = 3
    confirm_window: float = 10.0
    dynamic_labels: List[str] = dataclasses.field(default_factory=lambda: ['person'])
    dynamic_timeout: float = 3.0
    publish_rate: float = 1.0
    cleanup_period: float = 1.0
    map_dir: str = ''
    allow_paths_outside_map_dir: bool = False
    autosave_period: float = 0.0
    save_on_shutdown: bool = True
    marker_text_size: float = 0.1

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError('%s must be a positive number, got %r' % (name, v))

        def non_negative(name: str) -> None:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError('%s must be >= 0 (0 = off), got %r' % (name, v))

        if not self.frame_id:
            raise ValueError('frame_id must not be empty')
        for name in ('search_radius', 'dice_cell', 'confirm_window', 'dynamic_timeout',
                     'marker_text_size'):
            positive(name)
        for name in ('publish_rate', 'cleanup_period', 'autosave_period'):
            non_negative(name)
        if not (0.0 <= self.dice_threshold <= 0.5):
            raise ValueError('dice_threshold must lie in [0, 0.5] (a different label needs twice '
                             'it), got %r' % self.dice_threshold)
        if self.dice_mode not in ('local', 'global'):
            raise ValueError("dice_mode must be 'local' or 'global', got %r" % self.dice_mode)
        if self.dice_neighbourhood < 0 or self.dice_tolerance < 0:
            raise ValueError('dice_neighbourhood and dice_tolerance must be >= 0 cells, got %r '
                             'and %r' % (self.dice_neighbourhood, self.dice_tolerance))
        non_negative('track_gap')
        if not 0.0 <= self.support_ratio <= 1.0:
            raise ValueError('support_ratio must lie in [0, 1], got %r' % self.support_ratio)
        if self.merge_mode not in ('incremental', 'full'):
            raise ValueError("merge_mode must be 'incremental' or 'full', got %r" % self.merge_mode)
        if self.max_observation_points < 1:
            raise ValueError('max_observation_points must be >= 1, got %r'
                             % self.max_observation_points)
        if self.confirm_detections < 1:
            raise ValueError('confirm_detections must be >= 1, got %r' % self.confirm_detections)
