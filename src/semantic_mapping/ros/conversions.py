"""The one place where ROS messages become numpy arrays and core types, and back.

Everything else in the package works on arrays (see :mod:`semantic_mapping.types`). Debian's
cv_bridge is not used: images are read and written with numpy. Functions raise
:class:`ConversionError` (a ValueError) with a message that says what was wrong and what to do.

Stamps stay exact: a function that builds a header takes a ``std_msgs/Header`` or a
``rospy.Time`` and uses it unchanged, so a stamp goes from the camera through detection and
mapping to the world node with its nanoseconds. Float seconds are only for the core (whose types
hold seconds as float) and are turned into a stamp only where a core value is all there is
(:func:`sec_to_stamp`; float64 holds a stamp near 1.7e9 s to about 0.2 us, not to 1 ns).
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple, Union

import genpy
import numpy as np
import rospy
from geometry_msgs.msg import Point, Pose, Quaternion, Transform, TransformStamped, Vector3
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField, RegionOfInterest
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from semantic_mapping.geometry import (CameraIntrinsics, make_transform, quaternion_to_rotation,
                                       rotation_to_quaternion)
from semantic_mapping.msg import Changes, Detection, DetectionArray, FrameView, Object
from semantic_mapping.types import DetectionFrame, Instance, ObjectRecord, OrientedBox

if TYPE_CHECKING:  # annotations only: the camera sources pull in OpenCV
    from semantic_mapping.camera.frames import CameraFrame, FrameTransform
    from semantic_mapping.world.change import Change, DepthView

#: A stamp: ``rospy.Time`` / ``genpy.Time`` (used exactly as given) or float seconds.
Stamp = Union[genpy.Time, float]


class ConversionError(ValueError):
    """A message cannot be converted; the text says why and what to do."""


# encoding -> (numpy dtype, channels)
IMAGE_ENCODINGS: Dict[str, Tuple[np.dtype, int]] = {
    'rgb8': (np.dtype(np.uint8), 3),
    'bgr8': (np.dtype(np.uint8), 3),
    'rgba8': (np.dtype(np.uint8), 4),
    'bgra8': (np.dtype(np.uint8), 4),
    'mono8': (np.dtype(np.uint8), 1),
    '8UC1': (np.dtype(np.uint8), 1),
    '8UC3': (np.dtype(np.uint8), 3),
    'mono16': (np.dtype(np.uint16), 1),
    '16UC1': (np.dtype(np.uint16), 1),
    '32FC1': (np.dtype(np.float32), 1),
    '32SC1': (np.dtype(np.int32), 1),
}

_LITTLE = sys.byteorder == 'little'
_BROKEN = ('; the publisher sent a broken image (check the camera driver or the bag; this frame '
           'is skipped)')


# ----------------------------------------------------------------------------- time and headers

def stamp_to_sec(stamp) -> float:
    """Seconds (float) of a rospy/genpy Time."""
    return stamp.secs + stamp.nsecs * 1e-9


def sec_to_stamp(sec: float) -> rospy.Time:
    """A rospy.Time from seconds (negative or NaN gives time zero; +inf and anything past what
    uint32 seconds hold give the latest representable time)."""
    if not sec > 0.0:
        return rospy.Time(0)
    if not sec < 4294967296.0:
        return rospy.Time(4294967295, 999999999)
    t = rospy.Time.from_sec(sec)
    if t.secs > 4294967295:         # rounding of the nanoseconds up to the next second
        return rospy.Time(4294967295, 999999999)
    return t


def to_stamp(stamp: Stamp) -> genpy.Time:
    """The stamp itself when it is a ``rospy.Time`` / ``genpy.Time`` (exact, not copied), else
    :func:`sec_to_stamp` of float seconds."""
    if isinstance(stamp, genpy.Time):
        return stamp
    return sec_to_stamp(stamp)


def make_header(stamp: Stamp, frame_id: str, seq: int = 0) -> Header:
    """A Header with ``stamp`` (a ``rospy.Time`` is used exactly as given; float seconds go
    through :func:`sec_to_stamp`), ``frame_id`` and ``seq``."""
    return Header(seq=seq, stamp=to_stamp(stamp), frame_id=frame_id)


# ----------------------------------------------------------------------------------------- images

def image_to_numpy(msg: Image) -> np.ndarray:
    """Pixels of an Image as an array: (H, W) for one channel, (H, W, C) otherwise.

    The channel order is the encoding's (no colour conversion); the dtype follows the encoding
    (uint8, uint16, float32, int32). The result may be a read-only view of ``msg.data``.

    Raises:
        ConversionError: unsupported encoding, zero size, ``step`` too small for the width, or
            fewer bytes than ``step * height``.
    """
    enc = msg.encoding
    if enc not in IMAGE_ENCODINGS:
        raise ConversionError('unsupported image encoding %r; supported: %s. Publish one of '
                              'these (e.g. set the camera driver to rgb8 and 16UC1 depth).'
                              % (enc, ', '.join(sorted(IMAGE_ENCODINGS))))
    dtype, channels = IMAGE_ENCODINGS[enc]
    h, w = int(msg.height), int(msg.width)
    if h <= 0 or w <= 0:
        raise ConversionError('image has zero size (%dx%d, encoding %s)' % (w, h, enc))
    row_bytes = w * channels * dtype.itemsize
    step = int(msg.step)
    if step < row_bytes:
        raise ConversionError('image step %d is smaller than width %d x %d bytes per pixel = %d '
                              '(encoding %s); the message is malformed%s'
                              % (step, w, channels * dtype.itemsize, row_bytes, enc, _BROKEN))
    data = msg.data
    if len(data) < step * h:
        raise ConversionError('image data is truncated: %d bytes, expected step %d x height %d = %d '
                              '(encoding %s)%s' % (len(data), step, h, step * h, enc, _BROKEN))
    if isinstance(data, (list, tuple)):
        data = bytes(bytearray(data))
    buf = np.frombuffer(data, dtype=np.uint8, count=step * h).reshape(h, step)[:, :row_bytes]
    if step % dtype.itemsize == 0:
        arr = np.frombuffer(data, dtype=dtype, count=step * h // dtype.itemsize)
        arr = arr.reshape(h, step // dtype.itemsize)[:, :w * channels]
    else:
        arr = np.ascontiguousarray(buf).view(dtype)
    if dtype.itemsize > 1 and bool(msg.is_bigendian) == _LITTLE:
        arr = arr.byteswap()
    if channels > 1:
        arr = arr.reshape(h, w, channels)
    return arr


def image_to_rgb(msg: Image) -> np.ndarray:
    """A colour or mono image as (H, W, 3) uint8 RGB."""
    arr = image_to_numpy(msg)
    enc = msg.encoding
    if enc in ('rgb8', '8UC3'):
        return arr
    if enc == 'bgr8':
        return arr[:, :, ::-1]
    if enc == 'rgba8':
        return arr[:, :, :3]
    if enc == 'bgra8':
        return arr[:, :, 2::-1]
    if enc in ('mono8', '8UC1'):
        return np.repeat(arr[:, :, None], 3, axis=2)
    raise ConversionError('image encoding %r is not a colour image; expected rgb8, bgr8, rgba8, '
                          'bgra8 or mono8' % enc)


def image_to_bgr(msg: Image) -> np.ndarray:
    """A colour or mono image as (H, W, 3) uint8 BGR."""
    if msg.encoding == 'bgr8':
        return image_to_numpy(msg)
    if msg.encoding == 'bgra8':
        return image_to_numpy(msg)[:, :, :3]
    return image_to_rgb(msg)[:, :, ::-1]


def numpy_to_image(arr: np.ndarray, encoding: str, header: Optional[Header] = None) -> Image:
    """An Image message of ``arr`` ((H, W) or (H, W, C)) with the given encoding."""
    if encoding not in IMAGE_ENCODINGS:
        raise ConversionError('unsupported image encoding %r' % encoding)
    dtype, channels = IMAGE_ENCODINGS[encoding]
    arr = np.asarray(arr)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] != channels:
        raise ConversionError('array of shape %s does not fit encoding %s (%d channels)'
                              % (arr.shape, encoding, channels))
    arr = np.ascontiguousarray(arr, dtype=dtype.newbyteorder('<'))
    h, w = arr.shape[:2]
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = h, w
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = w * channels * dtype.itemsize
    msg.data = arr.tobytes()
    return msg


# ----------------------------------------------------------------------------------- camera info

def intrinsics_from_camera_info(msg: CameraInfo, distortion: bool = True) -> CameraIntrinsics:
    """Intrinsics from CameraInfo: K (row-major 3x3), the image size and, with ``distortion``,
    ``distortion_model`` and D.

    A D that is empty or all zero (the simulator's, a RealSense colour stream's) is no
    distortion whatever the model's name: the intrinsics get ``D=()`` and the pinhole code
    path. R (rectification) and P are not read: the images are taken as the raw ones that K
    and D describe (a monocular camera's R is the identity).

    Args:
        msg: the camera info.
        distortion: False ignores D (K only, as for images already rectified).

    Raises:
        ConversionError: K is not 9 values, a focal length is zero, negative or not finite,
            the image size is zero. An unsupported distortion model is not an error here (a
            node that does not project, e.g. the detection node, can use the image);
            ``CameraIntrinsics.validate()`` names it where projection needs it.
    """
    if len(msg.K) != 9:
        raise ConversionError('camera_info K has %d values, expected 9' % len(msg.K))
    D = tuple(float(d) for d in msg.D) if distortion else ()
    if not any(d != 0.0 for d in D):
        D = ()
    intr = CameraIntrinsics(fx=float(msg.K[0]), fy=float(msg.K[4]), cx=float(msg.K[2]),
                            cy=float(msg.K[5]), width=int(msg.width), height=int(msg.height),
                            distortion_model=str(msg.distortion_model) if D else '', D=D)
    try:
        intr.validate(distortion=False)
    except ValueError as exc:
        raise ConversionError(str(exc))
    return intr


def camera_info_from_intrinsics(intr: CameraIntrinsics, header: Optional[Header] = None) -> CameraInfo:
    """A CameraInfo for these intrinsics: their distortion model and D, or an undistorted
    ``plumb_bob`` (D all zero) camera."""
    msg = CameraInfo()
    if header is not None:
        msg.header = header
    msg.width, msg.height = int(intr.width), int(intr.height)
    if intr.distorted:
        msg.distortion_model = intr.distortion_model
        msg.D = list(intr.D)
    else:
        msg.distortion_model = 'plumb_bob'
        msg.D = [0.0] * 5
    msg.K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    msg.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


# ---------------------------------------------------------------------------- poses, transforms

def transform_to_matrix(t: Transform) -> np.ndarray:
    """4x4 float64 of a geometry_msgs/Transform (e.g. ``TransformStamped.transform``)."""
    R = quaternion_to_rotation(t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    return make_transform(R, (t.translation.x, t.translation.y, t.translation.z))


def tf_message(transforms: Iterable[FrameTransform], stamp: Stamp) -> TFMessage:
    """A TFMessage with one TransformStamped per ``FrameTransform`` (parent -> child, ``T``
    (4, 4) float64 metres), all at ``stamp`` (a ``rospy.Time`` is used exactly)."""
    stamp = to_stamp(stamp)
    msg = TFMessage()
    for ft in transforms:
        ts = TransformStamped()
        ts.header = Header(stamp=stamp, frame_id=ft.parent)
        ts.child_frame_id = ft.child
        ts.transform = matrix_to_transform(ft.T)
        msg.transforms.append(ts)
    return msg


def matrix_to_transform(T: np.ndarray) -> Transform:
    """A geometry_msgs/Transform of ``T`` (4, 4) float64 (rotation part orthonormal; metres)."""
    x, y, z, w = rotation_to_quaternion(T[:3, :3])
    return Transform(translation=Vector3(*(float(v) for v in T[:3, 3])),
                     rotation=Quaternion(x, y, z, w))


def pose_to_matrix(p: Pose) -> np.ndarray:
    """4x4 float64 of a geometry_msgs/Pose (quaternion normalized; a zero quaternion gives the
    identity rotation), metres."""
    R = quaternion_to_rotation(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    return make_transform(R, (p.position.x, p.position.y, p.position.z))


def matrix_to_pose(T: np.ndarray) -> Pose:
    """A geometry_msgs/Pose of ``T`` (4, 4) float64 (rotation part orthonormal; metres)."""
    return box_to_pose(T[:3, 3], T[:3, :3])


def box_to_pose(center: Sequence[float], R: np.ndarray) -> Pose:
    """The Pose of an oriented box: position ``center`` (3,) metres, orientation the quaternion of
    ``R`` (3, 3), whose columns are the box axes."""
    x, y, z, w = rotation_to_quaternion(R)
    return Pose(position=Point(*(float(v) for v in center)), orientation=Quaternion(x, y, z, w))


# --------------------------------------------------------------------------------- point clouds

_FLOAT32 = PointField.FLOAT32
_PF_DTYPES = {PointField.INT8: 'i1', PointField.UINT8: 'u1', PointField.INT16: 'i2',
              PointField.UINT16: 'u2', PointField.INT32: 'i4', PointField.UINT32: 'u4',
              PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}


def points_to_cloud(points: np.ndarray, header: Header,
                    rgb: Optional[np.ndarray] = None) -> PointCloud2:
    """An unorganized PointCloud2 with float32 x, y, z (and PCL-packed ``rgb`` if given).

    Args:
        points: (N, 3) metres.
        rgb: optional (N, 3) uint8 colours.
    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    n = pts.shape[0]
    fields = [PointField('x', 0, _FLOAT32, 1), PointField('y', 4, _FLOAT32, 1),
              PointField('z', 8, _FLOAT32, 1)]
    if rgb is None:
        data = np.ascontiguousarray(pts, dtype='<f4')
        step = 12
    else:
        colours = np.asarray(rgb, dtype=np.uint32).reshape(-1, 3)
        if colours.shape[0] != n:
            raise ConversionError('rgb has %d rows for %d points' % (colours.shape[0], n))
        packed = (colours[:, 0] << 16) | (colours[:, 1] << 8) | colours[:, 2]
        data = np.empty((n, 4), dtype='<f4')
        data[:, :3] = pts
        data[:, 3] = packed.astype('<u4').view('<f4')
        fields.append(PointField('rgb', 12, _FLOAT32, 1))
        step = 16
    msg = PointCloud2()
    msg.header = header
    msg.height, msg.width = 1, n
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = step
    msg.row_step = step * n
    msg.is_dense = True
    msg.data = data.tobytes()
    return msg


def cloud_to_points(msg: PointCloud2, skip_nans: bool = True) -> np.ndarray:
    """The x, y, z of a PointCloud2 as (N, 3) float32 (any field layout, organized or not, rows
    padded to ``row_step`` or not).

    Raises:
        ConversionError: no x/y/z field, a field type outside PointField's 1..8, a field that does
            not fit ``point_step``, ``row_step`` shorter than a row, or truncated data.
    """
    width, height = int(msg.width), int(msg.height)
    n = width * height
    if n == 0:
        return np.zeros((0, 3), dtype=np.float32)
    by_name = {f.name: f for f in msg.fields}
    missing = [c for c in 'xyz' if c not in by_name]
    if missing:
        raise ConversionError('point cloud has no %s field(s); fields: %s'
                              % (', '.join(missing), ', '.join(by_name)))
    step = int(msg.point_step)
    endian = '>' if msg.is_bigendian else '<'
    formats = []
    for c in 'xyz':
        f = by_name[c]
        code = _PF_DTYPES.get(f.datatype)
        if code is None:
            raise ConversionError('point cloud field %s has datatype %d; PointField types are 1..8'
                                  % (c, f.datatype))
        if f.offset + np.dtype(code).itemsize > step:
            raise ConversionError('point cloud field %s at offset %d (%d bytes) does not fit '
                                  'point_step %d' % (c, f.offset, np.dtype(code).itemsize, step))
        formats.append(endian + code)
    row = width * step
    row_step = int(msg.row_step) if height > 1 else row
    if row_step < row:
        raise ConversionError('point cloud row_step %d is shorter than width %d x point_step %d'
                              % (row_step, width, step))
    data = msg.data
    if isinstance(data, (list, tuple)):
        data = bytes(bytearray(data))
    need = row_step * (height - 1) + row
    if len(data) < need:
        raise ConversionError('point cloud data is truncated: %d bytes for %d points of %d bytes'
                              '%s' % (len(data), n, step, ' in rows of %d' % row_step
                                      if row_step != row else ''))
    offsets = [by_name[c].offset for c in 'xyz']
    if row_step != row:             # padded rows: take each row's points, then one flat array
        rows = np.frombuffer(data, dtype=np.uint8, count=row_step * (height - 1) + row)
        rows = np.lib.stride_tricks.as_strided(rows, (height, row), (row_step, 1))
        data = np.ascontiguousarray(rows).tobytes()
    if formats == ['<f4'] * 3 and offsets == [0, 4, 8] and step % 4 == 0 and _LITTLE:
        # the usual layout (float32 x, y, z first): one strided copy
        flat = np.frombuffer(data, dtype=np.float32, count=n * step // 4).reshape(n, step // 4)
        pts = np.array(flat[:, :3], dtype=np.float32)
    else:
        dtype = np.dtype({'names': list('xyz'), 'formats': formats, 'offsets': offsets,
                          'itemsize': step})
        rec = np.frombuffer(data, dtype=dtype, count=n)
        pts = np.empty((n, 3), dtype=np.float32)
        pts[:, 0], pts[:, 1], pts[:, 2] = rec['x'], rec['y'], rec['z']
    if skip_nans:
        pts = pts[np.isfinite(pts).all(axis=1)]
    return pts


# ----------------------------------------------------------------------------------- detections

def instance_to_msg(inst: Instance) -> Detection:
    """A Detection with the instance's mask as a mono8 0/255 image of the box's size."""
    x, y, w, h = (int(v) for v in inst.box)
    mask = np.asarray(inst.mask, dtype=bool)
    if mask.shape != (h, w):
        raise ConversionError('instance mask has shape %s, box is %dx%d' % (mask.shape, w, h))
    det = Detection()
    det.track_id = int(inst.track_id)
    det.class_id = int(inst.class_id)
    det.label = inst.label
    det.score = float(inst.score)
    det.box = RegionOfInterest(x_offset=x, y_offset=y, width=w, height=h, do_rectify=False)
    det.mask = numpy_to_image(mask.astype(np.uint8) * 255, 'mono8') if w > 0 and h > 0 else Image(
        height=0, width=0, encoding='mono8', step=0)
    return det


def msg_to_instance(det: Detection) -> Instance:
    """An Instance from a Detection. Raises ConversionError when the mask does not fit the box."""
    box = (int(det.box.x_offset), int(det.box.y_offset), int(det.box.width), int(det.box.height))
    w, h = box[2], box[3]
    if w == 0 or h == 0:
        mask = np.zeros((h, w), dtype=bool)
    else:
        m = image_to_numpy(det.mask)
        if m.ndim != 2:
            raise ConversionError('detection mask must have one channel (mono8), got %s'
                                  % det.mask.encoding)
        if m.shape != (h, w):
            raise ConversionError('detection %r mask is %dx%d but its box is %dx%d; the mask must '
                                  'be cropped to the box' % (det.label, m.shape[1], m.shape[0], w, h))
        mask = m > 0
    return Instance(class_id=int(det.class_id), label=det.label, score=float(det.score), box=box,
                    mask=mask, track_id=int(det.track_id))


def depth_to_image(depth: np.ndarray, header: Optional[Header] = None) -> Image:
    """Depth (H, W) uint16 millimetres -> 16UC1, float32 metres -> 32FC1."""
    if depth.dtype == np.uint16:
        return numpy_to_image(depth, '16UC1', header)
    if depth.dtype == np.float32:
        return numpy_to_image(depth, '32FC1', header)
    raise ConversionError('depth must be uint16 (millimetres) or float32 (metres), got %s'
                          % depth.dtype)


def image_to_depth(msg: Image) -> np.ndarray:
    """Depth image as (H, W) uint16 (16UC1 / mono16, raw units) or float32 (32FC1, metres)."""
    if msg.encoding not in ('16UC1', 'mono16', '32FC1'):
        raise ConversionError('depth image encoding %r is not supported; expected 16UC1 '
                              '(millimetres) or 32FC1 (metres)' % msg.encoding)
    return image_to_numpy(msg)


class CameraMessages(NamedTuple):
    """The messages of one camera frame, all with the same header.

    Attributes:
        color: rgb8 Image. info: CameraInfo (the colour camera's; depth is registered to it).
        depth: 16UC1 Image, millimetres. instance_mask: 32SC1 Image or None.
        tf: TFMessage of the frame's dynamic transforms at the header's stamp (may be empty).
    """

    color: Image
    info: CameraInfo
    depth: Image
    instance_mask: Optional[Image]
    tf: TFMessage


def camera_frame_to_msgs(frame: CameraFrame, header: Header,
                         instance_mask: bool = True) -> CameraMessages:
    """The messages the camera node publishes (and a recorded bag holds) for ``frame``.

    Args:
        frame: RGB (H, W, 3) uint8, depth (H, W) uint16 mm, optional (H, W) int32 instance mask.
        header: used unchanged by every image, the camera_info and (its stamp) the transforms.
        instance_mask: False skips converting the instance mask (None in the result).
    """
    mask = None
    if instance_mask and frame.instance_mask is not None:
        mask = numpy_to_image(frame.instance_mask, '32SC1', header)
    return CameraMessages(color=numpy_to_image(frame.rgb, 'rgb8', header),
                          info=camera_info_from_intrinsics(frame.intrinsics, header),
                          depth=numpy_to_image(frame.depth, '16UC1', header),
                          instance_mask=mask, tf=tf_message(frame.transforms, header.stamp))


def frame_to_msg(frame: DetectionFrame, seq: int = 0) -> DetectionArray:
    """A DetectionArray of a core frame (header from the float ``frame.stamp``), as the
    detection node would publish it: detections, depth, camera_info."""
    header = make_header(frame.stamp, frame.frame_id, seq)
    msg = DetectionArray()
    msg.header = header
    msg.detections = [instance_to_msg(i) for i in frame.instances]
    msg.depth = depth_to_image(frame.depth, header)
    msg.camera_info = camera_info_from_intrinsics(frame.intrinsics, header)
    return msg


def _frame_depth(msg: DetectionArray, distortion: bool = True
                 ) -> Tuple[CameraIntrinsics, np.ndarray]:
    """(intrinsics, depth) of a DetectionArray; ConversionError when either is unusable or
    their sizes differ. ``distortion``: as for :func:`intrinsics_from_camera_info`."""
    intr = intrinsics_from_camera_info(msg.camera_info, distortion)
    depth = image_to_depth(msg.depth)
    if depth.shape != (intr.height, intr.width):
        raise ConversionError('depth image is %dx%d but camera_info says %dx%d; depth must be '
                              'registered to the colour image (e.g. aligned_depth_to_color)'
                              % (depth.shape[1], depth.shape[0], intr.width, intr.height))
    return intr, depth


def msg_to_frame(msg: DetectionArray, distortion: bool = True) -> DetectionFrame:
    """A DetectionFrame from a DetectionArray (``distortion``: read camera_info's D, see
    :func:`intrinsics_from_camera_info`). Raises ConversionError on malformed content."""
    intr, depth = _frame_depth(msg, distortion)
    return DetectionFrame(stamp=stamp_to_sec(msg.header.stamp), frame_id=msg.header.frame_id,
                          instances=[msg_to_instance(d) for d in msg.detections], depth=depth,
                          intrinsics=intr)


# -------------------------------------------------------------------------------------- objects

def object_to_msg(obj: ObjectRecord, include_cloud: bool = True,
                  stamp: Optional[genpy.Time] = None) -> Object:
    """An Object message of ``obj`` (cloud (N, 3) float32 metres in ``obj.frame_id``).

    Args:
        include_cloud: False leaves the cloud empty (its header still set).
        stamp: the exact time that ``obj.stamp`` (float seconds) stands for, when the caller
            has it (the mapping node: the DetectionArray's stamp). It becomes the header and
            cloud stamp and ``first_seen`` / ``last_seen`` where they equal ``obj.stamp`` (a
            fresh observation). Default: from ``obj.stamp`` (:func:`sec_to_stamp`).
    """
    exact = sec_to_stamp(obj.stamp) if stamp is None else stamp
    header = Header(stamp=exact, frame_id=obj.frame_id)
    msg = Object()
    msg.header = header
    msg.id = int(obj.id)
    msg.track_id = int(obj.track_id)
    msg.label = obj.label
    msg.class_id = int(obj.class_id)
    msg.score = float(obj.score)
    msg.centroid = Point(*(float(v) for v in obj.centroid))
    msg.box_pose = box_to_pose(obj.box.center, obj.box.R)
    msg.box_size = Vector3(*(float(v) for v in obj.box.extent))
    if include_cloud:
        msg.cloud = points_to_cloud(obj.points, header)
    else:
        msg.cloud.header = header
    msg.first_seen = exact if obj.first_seen == obj.stamp else sec_to_stamp(obj.first_seen)
    msg.last_seen = exact if obj.last_seen == obj.stamp else sec_to_stamp(obj.last_seen)
    msg.n_detections = int(obj.n_detections)
    msg.confirmed = bool(obj.confirmed)
    msg.dynamic = bool(obj.dynamic)
    return msg


def msg_to_object(msg: Object) -> ObjectRecord:
    """An ObjectRecord of an Object message: cloud as (N, 3) float32 metres (non-finite points left
    out), centroid (3,) and box as float64, stamps (header, ``first_seen``, ``last_seen``) as float
    seconds.

    Raises:
        ConversionError: the cloud cannot be decoded (see :func:`cloud_to_points`).
    """
    c = msg.centroid
    p = pose_to_matrix(msg.box_pose)
    s = msg.box_size
    return ObjectRecord(
        label=msg.label, class_id=int(msg.class_id), score=float(msg.score),
        points=cloud_to_points(msg.cloud), centroid=np.array([c.x, c.y, c.z]),
        box=OrientedBox(center=p[:3, 3].copy(), R=p[:3, :3].copy(), extent=np.array([s.x, s.y, s.z])),
        frame_id=msg.header.frame_id, stamp=stamp_to_sec(msg.header.stamp),
        track_id=int(msg.track_id), id=int(msg.id), first_seen=stamp_to_sec(msg.first_seen),
        last_seen=stamp_to_sec(msg.last_seen), n_detections=int(msg.n_detections),
        confirmed=bool(msg.confirmed), dynamic=bool(msg.dynamic))


def msg_to_frame_skipping(msg: DetectionArray, distortion: bool = True
                          ) -> Tuple[DetectionFrame, List[Tuple[int, str]]]:
    """Like :func:`msg_to_frame`, but a detection that cannot be decoded (mask size not its
    box's, a colour mask, a truncated or zero-size mask image) is left out instead of failing
    the frame; the depth and camera_info must still be good. ``distortion``: read
    camera_info's D (see :func:`intrinsics_from_camera_info`).

    Returns:
        (the frame with the good detections in their order, ``(index in msg.detections,
        what was wrong)`` for each one left out).

    Raises:
        ConversionError: unusable camera_info or depth image, or their sizes differ.
    """
    intr, depth = _frame_depth(msg, distortion)
    instances: List[Instance] = []
    skipped: List[Tuple[int, str]] = []
    for i, det in enumerate(msg.detections):
        try:
            instances.append(msg_to_instance(det))
        except ConversionError as exc:
            skipped.append((i, 'detection %d (%r): %s' % (i, det.label, exc)))
    return (DetectionFrame(stamp=stamp_to_sec(msg.header.stamp), frame_id=msg.header.frame_id,
                           instances=instances, depth=depth, intrinsics=intr), skipped)


# ------------------------------------------------------------------------- change detection

def view_to_msg(view: 'DepthView', header: Header, cell: int) -> FrameView:
    """A :class:`~semantic_mapping.world.change.DepthView` as a FrameView message; ``header``:
    the colour image's (kept as it is), ``cell``: the block side in pixels."""
    msg = FrameView(header=header, cell=int(cell), fx=float(view.fx), fy=float(view.fy),
                    cx=float(view.cx), cy=float(view.cy),
                    camera_pose=matrix_to_transform(view.T_world_camera))
    msg.depth = numpy_to_image(np.asarray(view.depth, dtype=np.float32), '32FC1')
    return msg


def msg_to_view(msg: FrameView) -> Optional['DepthView']:
    """The DepthView of a FrameView message; None for an empty one (no frame_id).

    Raises:
        ConversionError: a depth image that is not 32FC1 or does not decode, or intrinsics
            or a pose that are not finite.
    """
    from semantic_mapping.world.change import DepthView
    if not msg.header.frame_id:
        return None
    if msg.depth.encoding != '32FC1':
        raise ConversionError('FrameView depth must be 32FC1 (metres), got %r'
                              % msg.depth.encoding)
    depth = np.array(image_to_numpy(msg.depth), dtype=np.float32)
    depth[~np.isfinite(depth)] = 0.0
    k = np.array([msg.fx, msg.fy, msg.cx, msg.cy], dtype=np.float64)
    T = transform_to_matrix(msg.camera_pose)
    if not (np.isfinite(k).all() and np.isfinite(T).all() and msg.fx > 0 and msg.fy > 0):
        raise ConversionError('FrameView has non-finite or non-positive intrinsics or pose')
    return DepthView(stamp=stamp_to_sec(msg.header.stamp), depth=depth, fx=float(msg.fx),
                     fy=float(msg.fy), cx=float(msg.cx), cy=float(msg.cy), T_world_camera=T)


def change_to_msg(change: 'Change', frame_id: str) -> Changes:
    """A :class:`~semantic_mapping.world.change.Change` as a Changes message (header: the map
    frame and the frame's stamp)."""
    labels = {r.id: r.label for r in change.records}
    return Changes(header=Header(stamp=sec_to_stamp(change.stamp), frame_id=frame_id),
                   removed=[int(i) for i in change.removed],
                   removed_labels=[labels.get(i, '') for i in change.removed],
                   moved_from=[int(a) for a, _ in change.moved],
                   moved_to=[int(b) for _, b in change.moved],
                   added=[int(i) for i in change.added])
