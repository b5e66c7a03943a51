"""Frame sources: each yields :class:`CameraFrame` objects with the poses the source knows."""

from __future__ import annotations

import dataclasses
import glob
import os
import re
from typing import Iterator, List, Optional, Tuple

import cv2
import numpy as np

from semantic_mapping.camera.config import SEVEN_SCENES_COLOR, CameraConfig
from semantic_mapping.camera.registration import register_depth, up_rotation
from semantic_mapping.geometry import CameraIntrinsics, make_transform, quaternion_to_rotation


class SourceError(RuntimeError):
    """A source cannot be opened or read; the text says why and what to do."""


@dataclasses.dataclass
class FrameTransform:
    """``T`` (4, 4) float64 is the pose of ``child`` in ``parent`` (tf's parent -> child)."""

    parent: str
    child: str
    T: np.ndarray


@dataclasses.dataclass
class CameraFrame:
    """One synchronized RGB-D frame.

    Attributes:
        index: frame number; stamp: seconds (source time; sim/folder sources have their own).
        rgb: (H, W, 3) uint8 RGB. depth: (H, W) uint16 millimetres registered to colour, 0 = missing.
        intrinsics: colour intrinsics. frame_id: optical frame of both images.
        transforms: dynamic transforms valid at ``stamp``.
        instance_mask: (H, W) int32 ground-truth instance image (simulator only) or None.
        truth: the simulator's :class:`~semantic_mapping.sim.simulator.SimFrame` (exact render,
            true pose) or None.
    """

    index: int
    stamp: float
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    frame_id: str
    transforms: List[FrameTransform] = dataclasses.field(default_factory=list)
    instance_mask: Optional[np.ndarray] = None
    truth: Optional[object] = None


class FrameSource:
    """Base class: ``len()`` (None = endless), ``frame(i)``, ``static_transforms()``."""

    rate = 30.0

    def __len__(self) -> int:
        raise NotImplementedError

    def frame(self, index: int) -> CameraFrame:
        """Frame number ``index`` (from 0, below ``len(self)``).

        Raises:
            SourceError: the frame cannot be read; the text says why and what to do.
        """
        raise NotImplementedError

    def static_transforms(self) -> List[FrameTransform]:
        """Transforms that never change (sent once on ``/tf_static``); none by default."""
        return []

    def close(self) -> None:
        """Release the device or files; nothing to do by default."""
        pass

    def __iter__(self) -> Iterator[CameraFrame]:
        for i in range(len(self)):
            yield self.frame(i)


class SimSource(FrameSource):
    """The simulator as a source; ``seconds`` bounds ``len()``; ``scene``: a given
    :class:`~semantic_mapping.sim.scene.Scene` (e.g. a second visit) instead of ``cfg.sim``'s."""

    def __init__(self, cfg: CameraConfig, seconds: float = 3600.0, scene=None):
        from semantic_mapping.sim.simulator import Simulator
        self.cfg = cfg
        self.sim = Simulator(cfg.sim, scene)
        self.rate = cfg.sim.rate
        self._n = self.sim.n_frames(seconds)

    def __len__(self) -> int:
        return self._n

    def static_transforms(self) -> List[FrameTransform]:
        """The head's fixed ``camera_link_frame -> optical_frame`` rotation (no translation)."""
        c = self.cfg
        return [FrameTransform(c.camera_link_frame, c.optical_frame, self.sim.trajectory.T_link_optical())]

    def frame(self, index: int) -> CameraFrame:
        """Render simulator frame ``index`` (deterministic, any order), stamped start_time + index /
        rate seconds: noisy ``rgb`` and ``depth``, the exact ``instance_mask``, ``truth`` the
        :class:`~semantic_mapping.sim.simulator.SimFrame`, and three transforms: world to odom
        (identity), odom to base (the published odometry, drifting if configured) and base to
        camera_link (the pan/tilt head)."""
        c = self.cfg
        f = self.sim.frame(index)
        tfs = [FrameTransform(c.world_frame, c.odom_frame, f.T_map_odom),
               FrameTransform(c.odom_frame, c.base_frame, f.T_odom_base),
               FrameTransform(c.base_frame, c.camera_link_frame, f.T_base_link)]
        out = CameraFrame(index=index, stamp=f.stamp, rgb=f.rgb, depth=f.depth,
                          intrinsics=self.sim.intrinsics, frame_id=c.optical_frame,
                          transforms=tfs, instance_mask=f.instance, truth=f)
        return out


def _read_matrix(path: str) -> np.ndarray:
    m = np.loadtxt(path, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise SourceError('%s: expected a 4x4 pose matrix, got shape %s' % (path, m.shape))
    return m


def _imread(path: str, flags: int) -> np.ndarray:
    img = cv2.imread(path, flags)
    if img is None:
        raise SourceError('cannot read image %s (missing or not an image)' % path)
    return img


def detect_format(folder: str) -> str:
    """``'7scenes'`` when ``folder`` holds ``frame-*.color.*`` files, else ``'tum'`` when it holds
    ``rgb.txt`` and ``depth.txt``.

    Raises:
        SourceError: neither layout.
    """
    if glob.glob(os.path.join(folder, 'frame-*.color.*')):
        return '7scenes'
    if os.path.exists(os.path.join(folder, 'rgb.txt')) and os.path.exists(os.path.join(folder, 'depth.txt')):
        return 'tum'
    raise SourceError('%s is neither a 7-Scenes folder (frame-NNNNNN.color.jpg/.depth.png/.pose.txt) '
                      'nor a TUM RGB-D folder (rgb.txt, depth.txt, groundtruth.txt)' % folder)


class FolderSource(FrameSource):
    """A folder of recorded RGB-D frames.

    * 7-Scenes: ``frame-NNNNNN.color.(jpg|png)``, ``frame-NNNNNN.depth.png`` (uint16 mm),
      ``frame-NNNNNN.pose.txt`` (camera-to-world 4x4), ``camera-intrinsics.txt`` (3x3;
      fx=fy=585, cx=320, cy=240 if absent). Stamps: ``start_time + i / rate``.
    * TUM RGB-D: ``rgb.txt``, ``depth.txt`` (depth / 5000 = metres), optional
      ``groundtruth.txt`` (stamp tx ty tz qx qy qz qw); depth and pose associated to each colour
      image by nearest stamp; intrinsics fx=fy=525, cx=319.5, cy=239.5 unless
      ``camera.json`` / ``camera_primesense.json`` gives an ``intrinsic_matrix``.

    7-Scenes depth (raw Kinect, not registered to colour; 65535 = no reading) is re-projected
    into the colour camera (``register_depth``, calibration ``color_intrinsics``, by default
    :data:`~semantic_mapping.camera.config.SEVEN_SCENES_COLOR`), so both images share the colour
    intrinsics that camera_info carries. Poses go on tf as ``world_frame -> optical_frame``,
    rotated so that ``world_up`` is +z when it is given.
    """

    def __init__(self, cfg: CameraConfig, start_time: float = 1700000000.0):
        self.cfg = cfg
        folder = cfg.folder
        if not os.path.isdir(folder):
            raise SourceError('folder %r does not exist; set ~folder to a 7-Scenes or TUM RGB-D directory'
                              % folder)
        self.format = detect_format(folder) if cfg.folder_format == 'auto' else cfg.folder_format
        self.rate = cfg.rate
        self.start_time = start_time
        self._items: List[Tuple[float, str, str, Optional[np.ndarray]]] = []
        if self.format == '7scenes':
            self._load_7scenes(folder)
        else:
            self._load_tum(folder)
        if not self._items:
            raise SourceError('no frames found in %s (format %s)' % (folder, self.format))
        mode = cfg.register_depth
        self.registered = mode == 'on' or (mode == 'auto' and self.format == '7scenes')
        self._color_K = self._K
        if self.registered:
            c = list(cfg.color_intrinsics) or (SEVEN_SCENES_COLOR if self.format == '7scenes'
                                               else [])
            if not c:
                raise SourceError("register_depth 'on' for a %s folder needs color_intrinsics "
                                  "[fx, fy, cx, cy] (the colour camera's calibration)"
                                  % self.format)
            self._color_K = np.array([[c[0], 0.0, c[2]], [0.0, c[1], c[3]], [0.0, 0.0, 1.0]])
        self._R_up = up_rotation(cfg.world_up) if cfg.world_up else None

    def _load_7scenes(self, folder: str) -> None:
        colours = sorted(glob.glob(os.path.join(folder, 'frame-*.color.*')))
        K = np.array([[585.0, 0, 320.0], [0, 585.0, 240.0], [0, 0, 1]])
        kpath = os.path.join(folder, 'camera-intrinsics.txt')
        if os.path.exists(kpath):
            K = np.loadtxt(kpath).reshape(3, 3)
        for i, c in enumerate(colours):
            stem = re.sub(r'\.color\.[a-z]+$', '', c)
            pose_path = stem + '.pose.txt'
            pose = _read_matrix(pose_path) if os.path.exists(pose_path) else None
            self._items.append((self.start_time + i / self.rate, c, stem + '.depth.png', pose))
        self._K, self._depth_scale = K, 1.0

    @staticmethod
    def _list(path: str) -> List[Tuple[float, List[str]]]:
        out = []
        with open(path, 'r', encoding='utf-8') as f:
            for line in f:
                line = line.strip()
                if line and not line.startswith('#'):
                    parts = line.split()
                    out.append((float(parts[0]), parts[1:]))
        return out

    def _load_tum(self, folder: str) -> None:
        rgb = self._list(os.path.join(folder, 'rgb.txt'))
        depth = self._list(os.path.join(folder, 'depth.txt'))
        gt_path = os.path.join(folder, 'groundtruth.txt')
        gt = self._list(gt_path) if os.path.exists(gt_path) else []
        if not depth:
            raise SourceError('%s/depth.txt lists no images' % folder)
        d_t = np.array([t for t, _ in depth])
        g_t = np.array([t for t, _ in gt]) if gt else None
        for t, (name,) in [(t, p[:1]) for t, p in rgb]:
            j = int(np.argmin(np.abs(d_t - t)))
            pose = None
            if g_t is not None:
                k = int(np.argmin(np.abs(g_t - t)))
                v = [float(x) for x in gt[k][1]]
                pose = make_transform(quaternion_to_rotation(*v[3:7]), v[:3])
            self._items.append((t, os.path.join(folder, name), os.path.join(folder, depth[j][1][0]), pose))
        K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
        for name in ('camera.json', 'camera_primesense.json'):
            p = os.path.join(folder, name)
            if os.path.exists(p):
                import json
                with open(p, 'r', encoding='utf-8') as f:
                    m = json.load(f).get('intrinsic_matrix')
                if m and len(m) == 9:
                    K = np.array(m, dtype=np.float64).reshape(3, 3).T  # Open3D stores column-major
                break
        self._K, self._depth_scale = K, 1000.0 / 5000.0

    def __len__(self) -> int:
        return len(self._items)

    def frame(self, index: int) -> CameraFrame:
        """Frame ``index`` (modulo the number of frames) read from disk: rgb (H, W, 3) uint8, depth
        (H, W) uint16 millimetres (TUM's 1/5000 m rescaled; 7-Scenes' 65535 made 0, then
        re-projected into the colour camera when ``registered``), the colour intrinsics, and, when
        the folder has poses, one ``world_frame -> optical_frame`` transform (turned so that
        ``world_up`` is +z).

        Raises:
            SourceError: an image is missing or unreadable, the depth image is not one-channel
                uint16, or depth and colour differ in size.
        """
        stamp, cpath, dpath, pose = self._items[index % len(self._items)]
        bgr = _imread(cpath, cv2.IMREAD_COLOR)
        depth = _imread(dpath, cv2.IMREAD_UNCHANGED)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise SourceError('%s: depth must be a one-channel 16-bit PNG, got %s %s'
                              % (dpath, depth.dtype, depth.shape))
        if self._depth_scale != 1.0:
            depth = np.round(depth.astype(np.float64) * self._depth_scale).astype(np.uint16)
        h, w = bgr.shape[:2]
        if depth.shape != (h, w):
            raise SourceError('%s is %dx%d but the colour image is %dx%d'
                              % (dpath, depth.shape[1], depth.shape[0], w, h))
        if self.format == '7scenes':
            depth = np.where(depth == 65535, np.uint16(0), depth)   # 7-Scenes' "no reading"
        intr = _intrinsics(self._color_K, w, h)
        if self.registered:
            depth = register_depth(depth, _intrinsics(self._K, w, h), intr)
        if pose is not None and self._R_up is not None:
            pose = make_transform(self._R_up, np.zeros(3)) @ pose
        tfs = [FrameTransform(self.cfg.world_frame, self.cfg.optical_frame, pose)] if pose is not None else []
        return CameraFrame(index=index, stamp=stamp, rgb=np.ascontiguousarray(bgr[:, :, ::-1]), depth=depth,
                           intrinsics=intr, frame_id=self.cfg.optical_frame, transforms=tfs)


def _intrinsics(K: np.ndarray, width: int, height: int) -> CameraIntrinsics:
    return CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                            width, height)


class RealSenseSource(FrameSource):
    """A RealSense device through ``pyrealsense2``: colour rgb8 and depth z16 aligned to colour.

    Raises:
        SourceError: pyrealsense2 is not installed, or no (matching) device is connected.
    """

    def __init__(self, cfg: CameraConfig):
        try:
            import pyrealsense2 as rs  # optional dependency
        except ImportError:
            raise SourceError("source 'realsense' needs pyrealsense2: pip install pyrealsense2 "
                              "(or use the vendor driver realsense2_camera, or ~source sim/folder)")
        self.cfg = cfg
        self.rs = rs
        self.rate = float(cfg.realsense_fps)
        ctx = rs.context()
        serials = [d.get_info(rs.camera_info.serial_number) for d in ctx.query_devices()]
        if not serials:
            raise SourceError('no RealSense device found; check the USB 3 cable and udev rules '
                              '(rs-enumerate-devices lists connected devices)')
        if cfg.realsense_serial and cfg.realsense_serial not in serials:
            raise SourceError('RealSense %s not found; connected: %s' % (cfg.realsense_serial, ', '.join(serials)))
        self.pipeline = rs.pipeline()
        conf = rs.config()
        if cfg.realsense_serial:
            conf.enable_device(cfg.realsense_serial)
        conf.enable_stream(rs.stream.color, cfg.realsense_width, cfg.realsense_height, rs.format.rgb8,
                           cfg.realsense_fps)
        conf.enable_stream(rs.stream.depth, cfg.realsense_width, cfg.realsense_height, rs.format.z16,
                           cfg.realsense_fps)
        profile = self.pipeline.start(conf)
        self.depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()
        self.align = rs.align(rs.stream.color)
        vi = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = CameraIntrinsics(vi.fx, vi.fy, vi.ppx, vi.ppy, vi.width, vi.height)
        self._count = 0

    def __len__(self) -> int:
        return 1 << 62

    def frame(self, index: int) -> CameraFrame:
        """The next aligned frame from the device; ``index`` is ignored (frames are numbered from
        1 as they arrive). Stamp: the colour frame's librealsense timestamp (ms) in seconds; depth
        in uint16 millimetres (the device's depth scale applied); no transforms.

        Raises:
            SourceError: no frame within 2 s.
        """
        try:
            frames = self.align.process(self.pipeline.wait_for_frames(2000))
        except RuntimeError as exc:
            raise SourceError('RealSense delivered no frames within 2 s (%s)' % exc)
        c, d = frames.get_color_frame(), frames.get_depth_frame()
        rgb = np.asanyarray(c.get_data()).copy()
        depth = np.asanyarray(d.get_data()).astype(np.float64) * (self.depth_scale * 1000.0)
        self._count += 1
        return CameraFrame(index=self._count, stamp=c.get_timestamp() * 1e-3, rgb=rgb,
                           depth=np.round(depth).astype(np.uint16), intrinsics=self.intrinsics,
                           frame_id=self.cfg.optical_frame)

    def close(self) -> None:
        """Stop the device's pipeline."""
        self.pipeline.stop()


def open_source(cfg: CameraConfig) -> FrameSource:
    """The source ``cfg.source`` names."""
    if cfg.source == 'sim':
        return SimSource(cfg)
    if cfg.source == 'folder':
        return FolderSource(cfg)
    return RealSenseSource(cfg)
