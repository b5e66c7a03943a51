"""Configuration of the world model and the world node (``config/world.yaml``)."""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, List

from semantic_mapping.cloud import CloudFilterConfig

#: The largest plausible side of one instance of each COCO class, metres (``class_max_size``):
#: the longest box side of a large real instance of the class (furniture and appliance
#: catalogue sizes, animal body lengths, vehicle lengths) with some slack for depth noise.
#: Keys are the COCO names with spaces written as underscores (ROS parameter names cannot
#: hold spaces); :func:`max_size_of` looks labels up that way.
COCO_MAX_SIZE: Dict[str, float] = {
    'person': 2.2, 'bicycle': 2.0, 'car': 5.5, 'motorcycle': 2.6, 'airplane': 80.0,
    'bus': 15.0, 'train': 30.0, 'truck': 20.0, 'boat': 30.0, 'traffic_light': 1.5,
    'fire_hydrant': 1.0, 'stop_sign': 1.2, 'parking_meter': 1.8, 'bench': 3.0, 'bird': 1.0,
    'cat': 1.0, 'dog': 1.3, 'horse': 3.0, 'sheep': 1.8, 'cow': 3.0, 'elephant': 7.5,
    'bear': 3.0, 'zebra': 3.0, 'giraffe': 6.0, 'backpack': 0.8, 'umbrella': 1.6,
    'handbag': 0.6, 'tie': 1.6, 'suitcase': 1.0, 'frisbee': 0.35, 'skis': 2.2,
    'snowboard': 1.9, 'sports_ball': 0.8, 'kite': 3.0, 'baseball_bat': 1.1,
    'baseball_glove': 0.4, 'skateboard': 1.2, 'surfboard': 3.5, 'tennis_racket': 0.8,
    'bottle': 0.45, 'wine_glass': 0.35, 'cup': 0.3, 'fork': 0.3, 'knife': 0.45, 'spoon': 0.3,
    'bowl': 0.5, 'banana': 0.4, 'apple': 0.15, 'sandwich': 0.35, 'orange': 0.15,
    'broccoli': 0.4, 'carrot': 0.4, 'hot_dog': 0.35, 'pizza': 0.6, 'donut': 0.2, 'cake': 0.6,
    'chair': 1.3, 'couch': 3.2, 'potted_plant': 2.0, 'bed': 2.6, 'dining_table': 3.0,
    'toilet': 1.0, 'tv': 2.3, 'laptop': 0.6, 'mouse': 0.2, 'remote': 0.35, 'keyboard': 0.6,
    'cell_phone': 0.25, 'microwave': 0.8, 'oven': 1.0, 'toaster': 0.5, 'sink': 1.3,
    'refrigerator': 2.0, 'book': 0.6, 'clock': 1.0, 'vase': 1.0, 'scissors': 0.35,
    'teddy_bear': 1.5, 'hair_drier': 0.4, 'toothbrush': 0.3,
}


def max_size_of(label: str, table: Dict[str, float], default: float) -> float:
    """The largest plausible side of an object of ``label``, metres (``inf`` = no limit).

    ``table`` is looked up by the label with spaces as underscores (``dining table`` ->
    ``dining_table``), then by the label as it is; unlisted labels get ``default``
    (0 = no limit).
    """
    v = table.get(label.replace(' ', '_'), table.get(label))
    if v is None:
        v = default
    return float(v) if v > 0 else math.inf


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
        track_gap: an observation goes to the object with its track ID (same label, its
            centroid within ``search_radius`` or, with ``size_prior``, within the class's
            ``class_max_size``) when that object was seen at most this many seconds before;
            0 = track IDs are not used for re-identification.
        fuse_fragments: when one observation matches several objects of its label, they are
            fused into one (fragments of one object that this view connects), unless a check
            below refuses it.
        cross_label_dice: how a view of another label than the object's is compared:
            ``global``: the Dice of the whole clouds must exceed 2 x ``dice_threshold`` (the
            view covers about what the object is, with a flickering label); ``local``: the
            ``dice_mode`` Dice (a chair beside a table fits the table where it was seen).
        symmetric_dice: the ``local`` Dice counts the shared cells from both sides (view
            cells near the object and object cells near the view, over both sizes), so a view
            that only surrounds a small object does not score as if it were the object; False:
            view cells only, capped at 1.
        max_size_ratio: a view with more than this many times the object's occupied cells
            is not matched to it by the Dice (the object would be a small part of what the
            view saw: a cup inside a view of the table top); 0 = off. The tracker's match is
            not affected (it followed the object in the image).
        size_prior: no object may grow past the largest plausible size of its class
            (``class_max_size``): a merge or a new object whose box would be longer keeps
            only the window of that length with the most evidence (cell support) along each
            box axis; a fusion or a track match whose union would be longer is refused.
        class_max_size: label (spaces as underscores) -> largest plausible box side, metres
            (:data:`COCO_MAX_SIZE` for the 80 COCO classes).
        default_max_size: the same for labels not in ``class_max_size``, metres; 0 = no limit.
        fuse_requires_contact: fragments are fused only when they and the view are one
            connected piece (26-connected ``dice_cell`` cells): two chairs with a gap between
            them stay two even when one view reaches both.
        keep_apart_coobserved: two objects that were seen as separate detections in one
            frame are never fused (the detector told them apart).
        fuse_duplicates: at clean-up, two confirmed static objects of one label that pass the
            checks of a fusion (never seen apart in one frame, their union within the size
            prior, their cells touching with ``fuse_requires_contact``) are fused even though
            no single view matched both (:mod:`semantic_mapping.world.duplicates`).
        stray_share: the reported cloud and box leave out the pieces of an object's cloud
            that are not connected to the rest (26-connected ``dice_cell`` cells) and hold less
            than this share of its evidence (points weighted by their cell's support); 0 = off.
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
        worker_queue: frames of observations that may wait for the update thread; beyond it
            the oldest waiting one is dropped (``dropped``). More than 1 lets a burst wait (up
            to that many frames of latency) instead of being dropped.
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
        change_detection: remove confirmed static objects that the camera looks through
            (:mod:`semantic_mapping.world.change`; needs the frames' depth views from the
            mapping node, ``view_cell`` > 0); False = objects stay for ever (thesis).
        change_min_frames: an object is removed after this many frames in a row in which it
            was seen through and not detected ...
        change_min_seconds: ... spanning at least this many seconds.
        change_through_fraction: a frame sees an object through when at least this share of
            its visible points (in view and range, with depth, not hidden by something nearer)
            have the measured depth behind them ...
        change_min_visible: ... and at least this many of its sampled points are visible.
        change_depth_margin: measured depth within this many metres of a point is its surface;
            farther behind is seen through, farther in front occludes it.
        change_max_range: points farther from the camera than this (metres, along the optical
            axis) are out of range: no evidence.
        change_sample_points: the visibility test uses at most this many points per object.
        change_removed_markers: removed objects are shown in RViz (``~markers``, namespace
            ``removed``) for this many seconds; 0 = not shown.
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
    cross_label_dice: str = 'global'
    symmetric_dice: bool = True
    max_size_ratio: float = 3.0
    size_prior: bool = True
    class_max_size: Dict[str, float] = dataclasses.field(
        default_factory=lambda: dict(COCO_MAX_SIZE))
    default_max_size: float = 3.0
    fuse_requires_contact: bool = True
    keep_apart_coobserved: bool = True
    fuse_duplicates: bool = True
    stray_share: float = 0.1
    support_ratio: float = 0.1
    cleaning: CloudFilterConfig = dataclasses.field(
        default_factory=lambda: CloudFilterConfig(min_points=10))
    max_observation_points: int = 200000
    merge_mode: str = 'incremental'
    confirm_detections: int = 3
    confirm_window: float = 10.0
    dynamic_labels: List[str] = dataclasses.field(default_factory=lambda: ['person'])
    dynamic_timeout: float = 3.0
    worker_queue: int = 1
    publish_rate: float = 1.0
    cleanup_period: float = 1.0
    map_dir: str = ''
    allow_paths_outside_map_dir: bool = False
    autosave_period: float = 0.0
    save_on_shutdown: bool = True
    marker_text_size: float = 0.1
    change_detection: bool = True
    change_min_frames: int = 30
    change_min_seconds: float = 2.0
    change_through_fraction: float = 0.8
    change_min_visible: int = 20
    change_depth_margin: float = 0.15
    change_max_range: float = 5.0
    change_sample_points: int = 300
    change_removed_markers: float = 10.0

    def max_size(self, label: str) -> float:
        """The largest box side an object of ``label`` may have, metres: ``class_max_size``
        (or ``default_max_size``) with ``size_prior`` on, else ``inf``."""
        if not self.size_prior:
            return math.inf
        return max_size_of(label, self.class_max_size, self.default_max_size)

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
        if self.worker_queue < 1:
            raise ValueError('worker_queue must be >= 1 frame, got %r' % self.worker_queue)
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
        if self.cross_label_dice not in ('global', 'local'):
            raise ValueError("cross_label_dice must be 'global' or 'local', got %r"
                             % self.cross_label_dice)
        non_negative('max_size_ratio')
        non_negative('default_max_size')
        for label, size in self.class_max_size.items():
            if not (isinstance(size, (int, float)) and math.isfinite(size) and size > 0):
                raise ValueError('class_max_size[%r] must be a positive number of metres, got %r'
                                 % (label, size))
        if not 0.0 <= self.stray_share < 1.0:
            raise ValueError('stray_share must lie in [0, 1), got %r' % self.stray_share)
        if not 0.0 <= self.support_ratio <= 1.0:
            raise ValueError('support_ratio must lie in [0, 1], got %r' % self.support_ratio)
        if self.merge_mode not in ('incremental', 'full'):
            raise ValueError("merge_mode must be 'incremental' or 'full', got %r" % self.merge_mode)
        if self.max_observation_points < 1:
            raise ValueError('max_observation_points must be >= 1, got %r'
                             % self.max_observation_points)
        for name in ('change_min_seconds', 'change_removed_markers'):
            non_negative(name)
        for name in ('change_depth_margin', 'change_max_range'):
            positive(name)
        if not 0.0 < self.change_through_fraction <= 1.0:
            raise ValueError('change_through_fraction must lie in (0, 1], got %r'
                             % self.change_through_fraction)
        for name in ('change_min_frames', 'change_min_visible', 'change_sample_points'):
            if getattr(self, name) < 1:
                raise ValueError('%s must be >= 1, got %r' % (name, getattr(self, name)))
        if self.confirm_detections < 1:
            raise ValueError('confirm_detections must be >= 1, got %r' % self.confirm_detections)
