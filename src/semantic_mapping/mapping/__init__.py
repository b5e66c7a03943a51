"""Mapping core (ROS-free): segmentation masks + registered depth -> clean object clouds in the
world frame (thesis 4.1, 4.2, 5.3).

Per detection: crop the depth to the detection's box, decode it to metres
(:mod:`.depth`), leave pixels a smaller detection claims to it and erode the mask against
depth bleeding (:mod:`.masks`), back-project the masked valid pixels with the intrinsics and
transform them with ``T_world_camera`` (:mod:`.projection`), cut the background behind the
object and the support under it (:mod:`.isolate`), then voxel-downsample and remove
statistical and radius outliers (:mod:`semantic_mapping.cloud`). :func:`map_frame` does this for every detection of a frame
(:mod:`.pipeline`); :class:`MappingConfig` holds all parameters (``config/mapping.yaml``).
"""

from semantic_mapping.mapping.config import MappingConfig
from semantic_mapping.mapping.depth import decode_depth
from semantic_mapping.mapping.isolate import background_cut, support_cut, under_footprint
from semantic_mapping.mapping.masks import erode_mask, exclusive_masks
from semantic_mapping.mapping.pipeline import (FrameError, FrameResult, InstanceResult, map_frame,
                                               map_instance)
from semantic_mapping.mapping.projection import (backproject, backproject_pixels,
                                                 project_masked, transform_points)

__all__ = ['MappingConfig', 'decode_depth', 'erode_mask', 'exclusive_masks', 'backproject',
           'backproject_pixels', 'background_cut', 'support_cut', 'under_footprint',
           'map_instance', 'map_frame', 'FrameError', 'FrameResult', 'InstanceResult',
           'project_masked', 'transform_points']
