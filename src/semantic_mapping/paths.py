"""Where the shared data lives (the model and the test data; not in the repository).

One lookup for every user (the source of the default model, the tests, the benchmarks):
``$SEMANTIC_MAPPING_SHARED`` when set, else ``shared/`` beside the repository (the source tree:
``<repo>/../shared``). ``scripts/rosenv.sh`` and the Makefile export the variable, and the launch
files default their ``shared_dir`` arg the same way (``$(optenv SEMANTIC_MAPPING_SHARED ...)``).
In an install space there is no repository beside the package: set the variable (or pass the
paths explicitly); the detection node's default model is then found in the model cache
(:mod:`semantic_mapping.detection.models`), which ``make setup`` fills. Nothing here depends on
the working directory: the repository is found from this file's real path.

    >>> model = shared_path(*SHARED_MODEL)
"""

from __future__ import annotations

import os

#: the environment variable that names the shared data directory
SHARED_ENV = 'SEMANTIC_MAPPING_SHARED'

#: the shared model (YOLOv8n-seg, COCO, int8) under the shared directory: the source of the
#: default model (its float32 export, :mod:`semantic_mapping.detection.models`)
SHARED_MODEL = ('models', 'yolov8n-seg-coco-int8.onnx')


def shared_dir() -> str:
    """The shared data directory: ``$SEMANTIC_MAPPING_SHARED``, else ``../shared`` beside the
    repository this module was loaded from (followed through the catkin workspace's symlinks).
    Not checked for existence: callers say what they miss."""
    env = os.environ.get(SHARED_ENV)
    if env:
        return env
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
    return os.path.join(os.path.dirname(repo), 'shared')


def shared_path(*parts: str) -> str:
    """A path under :func:`shared_dir`, e.g. ``shared_path('data', 'redkitchen')``."""
    return os.path.join(shared_dir(), *parts)
