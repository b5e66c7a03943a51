"""Depth-camera and colour noise with one parameter per effect, and named presets.

All randomness comes from the ``numpy`` Generator the caller passes (the simulator seeds one
per frame from the scene seed and the frame index), so a frame is reproducible bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict

import numpy as np
from scipy import ndimage


@dataclasses.dataclass
class NoiseParams:
    """Attributes (0 disables an effect):
        depth_sigma_const: axial noise sigma at zero range (m).
        depth_sigma_quad: axial noise growth, sigma = const + quad * z^2 (m / m^2).
        flying_pixel_prob: probability that a pixel at a depth edge takes a depth between
            foreground and background (flying pixels / bleeding).
        edge_threshold: depth jump within 3x3 pixels that counts as an edge (m).
        grazing_angle_deg: incidence angle (from the surface normal) above which depth is lost.
        dropout_prob: random missing depth per pixel.
        min_range, max_range: depth outside [min, max] m is missing (0).
        colour_sigma: Gaussian colour noise (0..255 units).
    """

    depth_sigma_const: float = 0.0
    depth_sigma_quad: float = 0.0
    flying_pixel_prob: float = 0.0
    edge_threshold: float = 0.1
    grazing_angle_deg: float = 90.0
    dropout_prob: float = 0.0
    min_range: float = 0.0
    max_range: float = 1e9
    colour_sigma: float = 0.0


#: 'none' gives exact depth (up to the 1 mm quantization) and colour
PRESETS: Dict[str, NoiseParams] = {
    'none': NoiseParams(),
    'realsense': NoiseParams(depth_sigma_const=0.001, depth_sigma_quad=0.0015,
                             flying_pixel_prob=0.5, edge_threshold=0.08, grazing_angle_deg=80.0,
                             dropout_prob=0.005, min_range=0.2, max_range=6.0, colour_sigma=2.0),
    'heavy': NoiseParams(depth_sigma_const=0.002, depth_sigma_quad=0.004, flying_pixel_prob=0.9,
                         edge_threshold=0.05, grazing_angle_deg=72.0, dropout_prob=0.03,
                         min_range=0.3, max_range=4.5, colour_sigma=6.0),
}


def make_noise(preset: str, overrides: Dict[str, float]) -> NoiseParams:
    """The preset's parameters with ``overrides`` (field name -> value) applied."""
    if preset not in PRESETS:
        raise ValueError('unknown noise preset %r; presets: %s' % (preset, ', '.join(sorted(PRESETS))))
    fields = {f.name for f in dataclasses.fields(NoiseParams)}
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError('unknown noise parameter(s) %s; known: %s' % (', '.join(bad), ', '.join(sorted(fields))))
    return dataclasses.replace(PRESETS[preset], **{k: float(v) for k, v in overrides.items()})


def apply_depth_noise(z: np.ndarray, cos_incidence: np.ndarray, p: NoiseParams,
                      rng: np.random.Generator) -> np.ndarray:
    """Noisy depth from true depth.

    Args:
        z: (H, W) float32 true depth (m), 0 where nothing was hit.
        cos_incidence: (H, W) float32 |cos| of the angle between ray and surface normal.
    Returns:
        (H, W) float32 depth (m), 0 = missing.
    """
    out = z.astype(np.float32, copy=True)
    valid = out > 0.0
    if p.flying_pixel_prob > 0.0:
        big = np.where(valid, out, np.float32(0.0))
        zmax = ndimage.maximum_filter(big, size=3)
        zmin = ndimage.minimum_filter(np.where(valid, out, np.float32(np.inf)), size=3)
        edge = valid & np.isfinite(zmin) & ((zmax - zmin) > p.edge_threshold)
        hit = edge & (rng.random(out.shape) < p.flying_pixel_prob)
        mix = rng.random(out.shape, dtype=np.float32)
        out = np.where(hit, zmin + mix * (zmax - zmin), out).astype(np.float32)
    if p.depth_sigma_const > 0.0 or p.depth_sigma_quad > 0.0:
        sigma = p.depth_sigma_const + p.depth_sigma_quad * out * out
        out = out + sigma * rng.standard_normal(out.shape, dtype=np.float32)
    drop = ~valid
    if p.grazing_angle_deg < 90.0:
        drop |= cos_incidence < math.cos(math.radians(p.grazing_angle_deg))
    if p.dropout_prob > 0.0:
        drop |= rng.random(out.shape) < p.dropout_prob
    drop |= (out < p.min_range) | (out > p.max_range)
    out[drop] = 0.0
    return out


def apply_colour_noise(rgb: np.ndarray, p: NoiseParams, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 with Gaussian noise of sigma ``colour_sigma`` added (clipped)."""
    if p.colour_sigma <= 0.0:
        return rgb
    n = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(p.colour_sigma)
    return np.clip(rgb.astype(np.float32) + n, 0.0, 255.0).astype(np.uint8)


def depth_to_mm(z: np.ndarray) -> np.ndarray:
    """(H, W) float metres -> uint16 millimetres (rounded; 0 stays missing; > 65.535 m missing)."""
    mm = np.round(z * 1000.0)
    mm[(mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)
