"""Class colours shared by every picture of a map: RViz's markers and map cloud
(:mod:`semantic_mapping.ros.markers`), the 3D renders of saved maps
(:mod:`semantic_mapping.eval.render`) and the checks of RViz screenshots.

A class's colour comes from its name (a fixed palette indexed by a CRC32 of the UTF-8 name), so
a class keeps its colour across runs, nodes and pictures. ROS-free.
"""

from __future__ import annotations

import zlib

import numpy as np

#: 20 well-separated colours, (20, 3) uint8 RGB 0..255
PALETTE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    [174, 199, 232], [255, 187, 120], [152, 223, 138], [255, 152, 150], [197, 176, 213],
    [196, 156, 148], [247, 182, 210], [199, 199, 199], [219, 219, 141], [158, 218, 229]],
    dtype=np.uint8)


def class_colour(label: str) -> np.ndarray:
    """(3,) uint8 RGB of a class name (stable across runs)."""
    return PALETTE[zlib.crc32(label.encode('utf-8')) % len(PALETTE)]
