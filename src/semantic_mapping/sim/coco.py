"""COCO class names in the order of the YOLOv8 COCO models (class id = index, 0..79).

The single table of the package; the instance image of the simulator encodes these ids.
"""

from __future__ import annotations

from typing import Dict, List

COCO_NAMES: List[str] = [
    'person', 'bicycle', 'car', 'motorcycle', 'airplane', 'bus', 'train', 'truck', 'boat',
    'traffic light', 'fire hydrant', 'stop sign', 'parking meter', 'bench', 'bird', 'cat', 'dog',
    'horse', 'sheep', 'cow', 'elephant', 'bear', 'zebra', 'giraffe', 'backpack', 'umbrella',
    'handbag', 'tie', 'suitcase', 'frisbee', 'skis', 'snowboard', 'sports ball', 'kite',
    'baseball bat', 'baseball glove', 'skateboard', 'surfboard', 'tennis racket', 'bottle',
    'wine glass', 'cup', 'fork', 'knife', 'spoon', 'bowl', 'banana', 'apple', 'sandwich', 'orange',
    'broccoli', 'carrot', 'hot dog', 'pizza', 'donut', 'cake', 'chair', 'couch', 'potted plant',
    'bed', 'dining table', 'toilet', 'tv', 'laptop', 'mouse', 'remote', 'keyboard', 'cell phone',
    'microwave', 'oven', 'toaster', 'sink', 'refrigerator', 'book', 'clock', 'vase', 'scissors',
    'teddy bear', 'hair drier', 'toothbrush',
]

COCO_IDS: Dict[str, int] = {name: i for i, name in enumerate(COCO_NAMES)}

#: instance image value = (class_id + 1) * INSTANCE_FACTOR + instance index (1..999); 0 = background
INSTANCE_FACTOR = 1000


def class_id(name: str) -> int:
    """COCO class id of a class name; KeyError with the known names otherwise."""
    try:
        return COCO_IDS[name]
    except KeyError:
        raise KeyError('unknown COCO class %r; known: %s' % (name, ', '.join(COCO_NAMES)))


def encode_instance(class_id_: int, index: int) -> int:
    """The instance image value of object ``index`` (1..999) of class ``class_id_``."""
    if not 1 <= index < INSTANCE_FACTOR:
        raise ValueError('instance index %d out of range 1..%d' % (index, INSTANCE_FACTOR - 1))
    return (int(class_id_) + 1) * INSTANCE_FACTOR + int(index)


def decode_instance(value):
    """(class_id, index) of instance image values (scalars or int arrays); background gives (-1, 0)."""
    return value // INSTANCE_FACTOR - 1, value % INSTANCE_FACTOR
