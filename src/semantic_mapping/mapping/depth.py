"""Depth decoding: 16UC1 (raw units, millimetres by default) or 32FC1 (metres) -> metres."""

from __future__ import annotations

import numpy as np


def decode_depth(depth: np.ndarray, depth_scale: float = 0.001, min_depth: float = 0.0,
                 max_depth: float = float('inf')) -> np.ndarray:
    """Depth in metres with every invalid pixel set to NaN.

    Invalid: 0, NaN, +-inf, negative, below ``min_depth`` or above ``max_depth``.

    Args:
        depth: (H, W) uint16 raw depth (multiplied by ``depth_scale``) or float32/float64
            metres (``depth_scale`` ignored). Any 2D slice (e.g. a box crop) works.
        depth_scale: metres per uint16 unit (0.001 for millimetres, 0.0002 for TUM's 1/5000).
        min_depth, max_depth: valid range, metres (inclusive).

    Returns:
        (H, W) float32 metres, NaN where invalid.

    Raises:
        ValueError: a dtype that is neither uint16 nor floating point.
    """
    d = np.asarray(depth)
    if d.dtype == np.uint16:
        # in float64, then rounded once: 1234 mm gives the same float32 as a 32FC1 of 1.234 m
        z = (d * float(depth_scale)).astype(np.float32)
        invalid = d == 0
    elif np.issubdtype(d.dtype, np.floating):
        z = d.astype(np.float32, copy=True)
        invalid = ~np.isfinite(z) | (z <= 0.0)
    else:
        raise ValueError('depth must be uint16 (16UC1, raw units) or float32 (32FC1, metres), '
                         'got %s' % d.dtype)
    with np.errstate(invalid='ignore'):
        invalid |= (z < np.float32(min_depth)) | (z > np.float32(max_depth))
    z[invalid] = np.nan
    return z
