"""Camera node configuration (defaults identical to ``config/camera.yaml``)."""

from __future__ import annotations

import dataclasses
from typing import List

from semantic_mapping.sim.simulator import SimConfig

SOURCES = ('sim', 'folder', 'realsense')
FOLDER_FORMATS = ('auto', '7scenes', 'tum')
REGISTER_MODES = ('auto', 'on', 'off')

#: 7-Scenes colour camera [fx, fy, cx, cy] (pixels, 640x480), the depth camera at the same centre
#: (its own intrinsics: fx = fy = 585, cx = 320, cy = 240). Measured on the shared redkitchen clip
#: (20 frames, every 15th of 0-299): the depth image registered with candidate intrinsics, its
#: depth discontinuities (a > 5 % jump between neighbours) scored by their mean distance to the
#: colour image's Canny edges (capped at 10 px), grid-searched: 3.31 px at the optimum below,
#: 5.83 px unregistered. A depth pixel (u, v) lands near colour (312 + 0.907 (u - 320),
#: 239.5 + 0.907 (v - 240)): up to ~36 px from where it is at the image border.
SEVEN_SCENES_COLOR = [530.5, 530.5, 312.0, 239.5]


@dataclasses.dataclass
class CameraConfig:
    """Attributes:
        source: 'sim' (render the simulator live), 'folder' (7-Scenes or TUM RGB-D folder) or
            'realsense' (pyrealsense2 device).
        rate: publishing rate (Hz); the realsense source publishes at the device's rate.
        folder: the folder of frames (source 'folder').
        folder_format: 'auto', '7scenes' or 'tum'.
        loop: start the folder again at its end (otherwise the node stops publishing).
        register_depth: 'auto', 'on' or 'off': re-project the folder's depth into the colour
            camera (:func:`~semantic_mapping.camera.registration.register_depth`) so that the
            two images are pixel-aligned, as ``aligned_depth_to_color`` is. 'auto' registers
            7-Scenes (raw, unregistered Kinect images) and not TUM (registered by its driver).
        color_intrinsics: the colour camera's [fx, fy, cx, cy] in pixels for registration
            ([] = the format's calibration: 7-Scenes :data:`SEVEN_SCENES_COLOR`).
        world_up: the folder's world-frame "up" direction [x, y, z] ([] = keep the poses as
            they are); the poses are rotated so that it becomes the map's +z (REP 103).
        publish_tf: publish the source's poses on /tf and /tf_static.
        world_frame, odom_frame, base_frame, camera_link_frame, optical_frame: tf frame names
            (REP 105 / REP 103; the optical frame is the images' frame_id).
        realsense_serial: device serial ('' = first device); realsense_width/height/fps: stream.
        sim: simulator settings (source 'sim').
    """

    source: str = 'sim'
    rate: float = 30.0
    folder: str = ''
    folder_format: str = 'auto'
    loop: bool = True
    register_depth: str = 'auto'
    color_intrinsics: List[float] = dataclasses.field(default_factory=list)
    world_up: List[float] = dataclasses.field(default_factory=list)
    publish_tf: bool = True
    world_frame: str = 'map'
    odom_frame: str = 'odom'
    base_frame: str = 'base_link'
    camera_link_frame: str = 'camera_link'
    optical_frame: str = 'camera_color_optical_frame'
    realsense_serial: str = ''
    realsense_width: int = 640
    realsense_height: int = 480
    realsense_fps: int = 30
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError('source must be one of %s, got %r' % (', '.join(SOURCES), self.source))
        if self.folder_format not in FOLDER_FORMATS:
            raise ValueError('folder_format must be one of %s, got %r'
                             % (', '.join(FOLDER_FORMATS), self.folder_format))
        if self.register_depth not in REGISTER_MODES:
            raise ValueError('register_depth must be one of %s, got %r'
                             % (', '.join(REGISTER_MODES), self.register_depth))
        if self.color_intrinsics and (len(self.color_intrinsics) != 4
                                      or not all(float(x) > 0 for x in self.color_intrinsics[:2])):
            raise ValueError('color_intrinsics must be [fx, fy, cx, cy] with fx, fy > 0 pixels, '
                             'got %r' % (self.color_intrinsics,))
        if self.world_up and len(self.world_up) != 3:
            raise ValueError('world_up must be [x, y, z] or [], got %r' % (self.world_up,))
        if self.rate <= 0.0:
            raise ValueError('rate must be > 0 Hz, got %r' % self.rate)
        if self.source == 'folder' and not self.folder:
            raise ValueError("source 'folder' needs the folder parameter (a 7-Scenes or TUM RGB-D "
                             "directory)")
