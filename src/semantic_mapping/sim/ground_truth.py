"""Ground truth beside a recording: labelCloud boxes, a reference scene cloud and per-object
clouds, accumulated from the exact (noise-free) renders of the visible surfaces.

Layout of ``<dir>``::

    labels.json          labelCloud "centroid_abs" file, one oriented box per object
    _classes.json        labelCloud class list
    scene.ply            reference cloud: visible surfaces (voxel-sampled), float xyz + rgb
    objects/NNN_<label>.ply   the visible points of each object
    objects.json         per object: index, class_id, label, instance value, box, n_points
    trajectory.txt       true optical-frame poses, TUM format (stamp tx ty tz qx qy qz qw)
"""

from __future__ import annotations

import json
import os
from typing import Dict, List, Sequence, Tuple

import numpy as np
import open3d as o3d

from semantic_mapping.eval.labelcloud import LabelBox, write_classes, write_labels
from semantic_mapping.geometry import CameraIntrinsics, rotation_to_quaternion
from semantic_mapping.sim.render import RenderResult
from semantic_mapping.sim.scene import Scene


def backproject(depth: np.ndarray, intr: CameraIntrinsics, stride: int = 1) -> Tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (N, 3) float64 of the valid pixels of a float depth image (metres),
    and their flat pixel indices (N,), taking every ``stride``-th row and column."""
    h, w = depth.shape
    v, u = np.mgrid[0:h:stride, 0:w:stride]
    z = depth[v, u].astype(np.float64)
    ok = z > 0
    u, v, z = u[ok], v[ok], z[ok]
    pts = np.stack([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z], axis=1)
    return pts, v * w + u


class GroundTruthAccumulator:
    """Collects the visible surface points of exact renders, one point per ``voxel`` cell."""

    def __init__(self, scene: Scene, intrinsics: CameraIntrinsics, voxel: float = 0.01,
                 stride: int = 2):
        self.scene = scene
        self.intr = intrinsics
        self.voxel = float(voxel)
        self.stride = int(stride)
        self._keys = np.zeros(0, dtype=np.int64)
        self._pts = np.zeros((0, 3), dtype=np.float64)
        self._rgb = np.zeros((0, 3), dtype=np.uint8)
        self._inst = np.zeros(0, dtype=np.int32)
        self.frames = 0

    def add(self, exact: RenderResult, T_world_camera: np.ndarray) -> None:
        """Add the visible points of one exact render: every ``stride``-th pixel with depth > 0,
        back-projected and moved into the world by ``T_world_camera`` (4, 4) float64 (the true
        optical-frame pose, metres). One point per ``voxel`` cell: the first seen keeps the cell,
        with its colour and instance value (cells are packed 21 bits per axis, so points must lie
        within 2**20 voxels of the origin: about 10 km at 1 cm)."""
        pts, flat = backproject(exact.depth, self.intr, self.stride)
        world = pts @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
        cells = np.floor(world / self.voxel).astype(np.int64) + (1 << 20)
        keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        keys, first = np.unique(keys, return_index=True)
        # keep the first point seen in each cell: insert only cells not stored yet (sorted merge)
        pos = np.searchsorted(self._keys, keys)
        known = np.zeros(keys.shape, dtype=bool)
        if self._keys.size:
            known = self._keys[np.minimum(pos, self._keys.size - 1)] == keys
        new, at = first[~known], pos[~known]
        self._keys = np.insert(self._keys, at, keys[~known])
        self._pts = np.insert(self._pts, at, world[new], axis=0)
        self._rgb = np.insert(self._rgb, at, exact.rgb.reshape(-1, 3)[flat[new]], axis=0)
        self._inst = np.insert(self._inst, at, exact.instance.reshape(-1)[flat[new]])
        self.frames += 1

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64 world points (sorted by voxel key, so reproducible)."""
        return self._pts

    @property
    def instances(self) -> np.ndarray:
        """(N,) int32 instance value of each point (0 = floor, walls)."""
        return self._inst

    @property
    def colours(self) -> np.ndarray:
        """(N, 3) uint8 RGB of each point (the render's shaded colour, noise-free)."""
        return self._rgb

    def object_points(self) -> Dict[int, np.ndarray]:
        """Instance index -> (N, 3) visible points of that object."""
        out = {}
        by_value = {o.instance_value: o.index for o in self.scene.objects}
        for value, index in by_value.items():
            sel = self._inst == value
            if sel.any():
                out[index] = self._pts[sel]
        return out


def _write_ply(path: str, points: np.ndarray, rgb: np.ndarray = None) -> None:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if rgb is not None and len(rgb):
        pc.colors = o3d.utility.Vector3dVector(np.asarray(rgb, np.float64) / 255.0)
    if not o3d.io.write_point_cloud(path, pc, write_ascii=False):
        raise IOError('could not write %s' % path)


def label_boxes(scene: Scene) -> List[LabelBox]:
    """One labelCloud box per scene object (its exact oriented box)."""
    return [LabelBox.from_oriented_box(o.label, o.box) for o in scene.objects]


def write_ground_truth(directory: str, scene: Scene, acc: GroundTruthAccumulator,
                       poses: Sequence[Tuple[float, np.ndarray]]) -> Dict[str, str]:
    """Write the ground-truth files (see the module docstring); returns name -> path."""
    os.makedirs(os.path.join(directory, 'objects'), exist_ok=True)
    paths = {'labels': os.path.join(directory, 'labels.json'),
             'classes': os.path.join(directory, '_classes.json'),
             'scene_cloud': os.path.join(directory, 'scene.ply'),
             'objects': os.path.join(directory, 'objects.json'),
             'trajectory': os.path.join(directory, 'trajectory.txt')}
    _write_ply(paths['scene_cloud'], acc.points, acc.colours)
    write_labels(paths['labels'], label_boxes(scene), pointcloud_path='scene.ply')
    write_classes(paths['classes'], scene.classes())
    per_object = acc.object_points()
    records = []
    for o in scene.objects:
        pts = per_object.get(o.index, np.zeros((0, 3)))
        name = '%03d_%s.ply' % (o.index, o.label.replace(' ', '_'))
        if len(pts):
            _write_ply(os.path.join(directory, 'objects', name), pts)
        records.append({'index': o.index, 'class_id': o.class_id, 'label': o.label,
                        'instance_value': o.instance_value, 'support': o.support,
                        'center': [float(v) for v in o.box.center],
                        'extent': [float(v) for v in o.box.extent],
                        'yaw_deg': float(np.degrees(o.yaw)), 'n_points': int(len(pts)),
                        'cloud': 'objects/%s' % name if len(pts) else ''})
    with open(paths['objects'], 'w', encoding='utf-8') as f:
        json.dump({'scene': scene.name, 'seed': scene.seed, 'objects': records}, f, indent=1)
    with open(paths['trajectory'], 'w', encoding='utf-8') as f:
        f.write('# true camera optical frame poses in map: stamp tx ty tz qx qy qz qw\n')
        for stamp, T in poses:
            q = rotation_to_quaternion(T[:3, :3])
            f.write('%.6f %.6f %.6f %.6f %.8f %.8f %.8f %.8f\n' % ((stamp,) + tuple(T[:3, 3]) + q))
    return paths
