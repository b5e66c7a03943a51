"""Camera node configuration (defaults identical to ``config/camera.yaml``)."""

from __future__ import annotations

import dataclasses

from semantic_mapping.sim.simulator import SimConfig

SOURCES = ('sim', 'folder', 'realsense')
FOLDER_FORMATS = ('auto', '7scenes', 'tum')


@dataclasses.dataclass
class CameraConfig:
    """Attributes:
        source: 'sim' (render the simulator live), 'folder' (7-Scenes or TUM RGB-D folder) or
            'realsense' (pyrealsense2 device).
        rate: publishing rate (Hz); the realsense source publishes at the device's rate.
        folder: the folder of frames (source 'folder').
        folder_format: 'auto', '7scenes' or 'tum'.
        loop: start the folder again at its end (otherwise the node stops publishing).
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
        if self.rate <= 0.0:
            raise ValueError('rate must be > 0 Hz, got %r' % self.rate)
        if self.source == 'folder' and not self.folder:
            raise ValueError("source 'folder' needs the folder parameter (a 7-Scenes or TUM RGB-D "
                             "directory)")
