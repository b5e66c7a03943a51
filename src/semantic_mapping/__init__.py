"""semantic_mapping: object-level 3D semantic mapping.

The core (everything outside :mod:`semantic_mapping.ros`) imports no ROS module: it works on
numpy arrays and plain dataclasses. :mod:`semantic_mapping.ros` holds the node classes and the
one module that converts ROS messages to arrays and back (:mod:`semantic_mapping.ros.conversions`).
"""

__version__ = '0.1.0'
