"""Which backend the detection node runs (ROS-free): :func:`make_backend` picks the one named
by ``DetectionConfig.backend``.

The backends (:class:`~semantic_mapping.detection.onnx_backend.OnnxBackend`,
:class:`~semantic_mapping.detection.ground_truth.GroundTruthBackend`) implement
:class:`~semantic_mapping.detection.base.Backend` and import only that module, never this one,
so the detection package has no import cycle. ``Backend`` and the two backends are re-exported
here for the code that imports them from this module.
"""

from __future__ import annotations

from typing import Optional

from semantic_mapping.detection.base import Backend
from semantic_mapping.detection.config import DetectionConfig
from semantic_mapping.detection.ground_truth import GroundTruthBackend
from semantic_mapping.detection.onnx_backend import OnnxBackend
from semantic_mapping.timing import StageStats

__all__ = ['Backend', 'GroundTruthBackend', 'OnnxBackend', 'make_backend']


def make_backend(cfg: DetectionConfig, stats: Optional[StageStats] = None) -> Backend:
    """The backend named by ``cfg.backend`` (``onnx`` or ``ground_truth``), timing its own
    stages into ``stats`` (None: none until a pipeline sets one).

    Raises:
        ValueError: unknown backend name (the message lists the known ones).
        ModelError: the ``onnx`` backend's model cannot be used.
    """
    if cfg.backend == 'onnx':
        return OnnxBackend(cfg, stats)
    if cfg.backend == 'ground_truth':
        return GroundTruthBackend(cfg.ground_truth, stats)
    raise ValueError("unknown detection backend %r; known: 'onnx', 'ground_truth'" % cfg.backend)
