"""Class colours shared by every picture of a map: RViz's markers and map cloud
(:mod:`semantic_mapping.ros.markers`), the 3D renders of saved maps
(:mod:`semantic_mapping.eval.render`) and the checks of RViz screenshots.

A class's colour comes from its name, so a class keeps its colour across runs, nodes and
pictures: the 20 classes of :data:`FIRST_CLASSES` (the indoor classes a room map holds most
often) each have a colour of their own (the palette's 10 strong colours for the first ten, its 10
light ones for the next ten); every other COCO class takes the palette entry of its COCO index
modulo 20, and any other name the entry of a CRC32 of its UTF-8 bytes. ROS-free.
"""

from __future__ import annotations

import zlib

import numpy as np

from semantic_mapping.sim.coco import COCO_NAMES

#: 20 well-separated colours, (20, 3) uint8 RGB 0..255: 10 strong ones, then 10 lighter
PALETTE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    [174, 199, 232], [255, 187, 120], [152, 223, 138], [255, 152, 150], [197, 176, 213],
    [196, 156, 148], [247, 182, 210], [199, 199, 199], [219, 219, 141], [158, 218, 229]],
    dtype=np.uint8)
PALETTE.setflags(write=False)     # class_colour hands out rows of it


#: the classes that get a palette entry of their own, in palette order (strong colours first)
FIRST_CLASSES = ('chair', 'dining table', 'couch', 'tv', 'laptop', 'cup', 'bottle', 'book',
                 'keyboard', 'potted plant', 'bench', 'bed', 'person', 'refrigerator', 'sink',
                 'microwave', 'mouse', 'toilet', 'clock', 'vase')
_SLOT = {name: i for i, name in enumerate(FIRST_CLASSES)}
_COCO = {name: i for i, name in enumerate(COCO_NAMES)}


def class_colour(label: str) -> np.ndarray:
    """(3,) uint8 RGB of a class name (stable across runs; distinct among
    :data:`FIRST_CLASSES`)."""
    if label in _SLOT:
        return PALETTE[_SLOT[label]]
    if label in _COCO:
        return PALETTE[_COCO[label] % len(PALETTE)]
    return PALETTE[zlib.crc32(label.encode('utf-8')) % len(PALETTE)]
