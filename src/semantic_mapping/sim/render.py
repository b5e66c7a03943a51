"""Ray casting of a :class:`~semantic_mapping.sim.scene.Scene` with Open3D's CPU
``RaycastingScene``: z-depth, instance image and a shaded colour image per camera pose."""

from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d

from semantic_mapping.geometry import CameraIntrinsics
from semantic_mapping.sim.scene import Scene
from semantic_mapping.sim.shapes import Mesh

_SUN = np.array([0.35, 0.5, 0.79])
_SUN = _SUN / np.linalg.norm(_SUN)


@dataclasses.dataclass
class RenderResult:
    """One exact (noise-free) view.

    Attributes:
        depth: (H, W) float32 z-depth in metres along the optical axis, 0 where nothing was hit.
        instance: (H, W) int32 instance image, (class_id + 1) * 1000 + index, 0 = background.
        rgb: (H, W, 3) uint8 shaded colour.
        cos_incidence: (H, W) float32 |cos| of the angle between the ray and the surface normal.
    """

    depth: np.ndarray
    instance: np.ndarray
    rgb: np.ndarray
    cos_incidence: np.ndarray


class Renderer:
    """Casts one ray per pixel centre: pixel (u, v) looks along ((u - cx)/fx, (v - cy)/fy, 1),
    the same convention as the mapping node's back-projection, so t_hit is the z-depth."""

    def __init__(self, scene: Scene, intrinsics: CameraIntrinsics, threads: int = 0):
        self.intrinsics = intrinsics
        self.threads = int(threads)
        self._rc = o3d.t.geometry.RaycastingScene()
        values, colours = [], []
        meshes = [(scene.structure, 0)] + [(o.mesh, o.instance_value) for o in scene.objects]
        offsets = []
        n = 0
        for mesh, value in meshes:
            gid = self._add(mesh)
            if gid != len(values):
                raise RuntimeError('Open3D assigned geometry id %d, expected %d' % (gid, len(values)))
            values.append(value)
            offsets.append(n)
            colours.append(mesh.colours)
            n += mesh.triangles.shape[0]
        self._values = np.asarray(values + [0], dtype=np.int32)
        self._offsets = np.asarray(offsets + [0], dtype=np.int64)
        self._colours = np.concatenate(colours + [np.zeros((1, 3), np.float32)]).astype(np.float32)
        # the miss slot stays black
        self._invalid_slot = len(values)
        self._structure_gid = 0
        w, h = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        dirs = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                         np.ones_like(u)], axis=-1).reshape(-1, 3)
        self._dirs = dirs.astype(np.float32)
        self._inv_norm = (1.0 / np.linalg.norm(dirs, axis=1)).astype(np.float32)

    def _add(self, mesh: Mesh) -> int:
        t = o3d.t.geometry.TriangleMesh()
        t.vertex.positions = o3d.core.Tensor(mesh.vertices.astype(np.float32))
        t.triangle.indices = o3d.core.Tensor(mesh.triangles.astype(np.int32))
        return int(self._rc.add_triangles(t))

    def render(self, T_world_camera: np.ndarray) -> RenderResult:
        """Render from the optical frame pose ``T_world_camera`` (4, 4)."""
        intr = self.intrinsics
        R = T_world_camera[:3, :3].astype(np.float32)
        t = T_world_camera[:3, 3].astype(np.float32)
        rays = np.empty((self._dirs.shape[0], 6), dtype=np.float32)
        rays[:, :3] = t
        rays[:, 3:] = self._dirs @ R.T
        res = self._rc.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        t_hit = res['t_hit'].numpy()
        gid = res['geometry_ids'].numpy()
        hit = np.isfinite(t_hit)
        gid = np.where(hit, gid, np.uint32(self._invalid_slot)).astype(np.intp)
        depth = np.where(hit, t_hit, np.float32(0.0))
        instance = self._values[gid]
        tri = self._offsets[gid] + res['primitive_ids'].numpy()
        tri[~hit] = len(self._colours) - 1
        colour = self._colours[tri]
        normals = res['primitive_normals'].numpy()
        # |cos| of the incidence angle: normal . ray / |ray|; world ray = R @ camera ray
        cos_inc = np.abs(np.einsum('ij,ij->i', normals, rays[:, 3:])) * self._inv_norm
        sun = np.abs(normals @ _SUN.astype(np.float32))
        shade = 0.3 + 0.45 * sun + 0.35 * cos_inc
        # a checker on the floor so that it has texture
        floor = (gid == self._structure_gid) & (np.abs(rays[:, 5] * depth + t[2]) < 0.01)
        cx = np.floor(2.0 * (t[0] + rays[:, 3] * depth))
        cy = np.floor(2.0 * (t[1] + rays[:, 4] * depth))
        odd = floor & ((cx + cy) % 2 > 0)
        shade[odd] *= np.float32(0.8)
        np.minimum(shade, 1.0, out=shade)
        colour *= (shade * 255.0)[:, None]
        colour += 0.5
        rgb = colour.astype(np.uint8)
        h, w = intr.height, intr.width
        return RenderResult(depth=depth.reshape(h, w), instance=instance.reshape(h, w),
                            rgb=rgb.reshape(h, w, 3), cos_incidence=cos_inc.reshape(h, w))
