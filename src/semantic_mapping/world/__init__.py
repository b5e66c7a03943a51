"""The world model: the object map of thesis 5.4 (ROS-free).

- :mod:`.config`: :class:`WorldConfig` (``config/world.yaml``).
- :mod:`.model`: :class:`MappedObject`, :class:`WorldModel` (KD-tree re-identification, Dice
  merging, confirmation, dynamic classes, clean-up).
- :mod:`.persistence`: ``save_map`` / ``load_map`` (objects.json + object_<id>.ply).
"""

from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.model import (LabelVote, MappedObject, UpdateResult, WorldModel,
                                          majority_label)
from semantic_mapping.world.persistence import (MapFormatError, MapPathError, load_map, read_map,
                                                resolve_map_path, save_map)

__all__ = ['WorldConfig', 'LabelVote', 'MappedObject', 'UpdateResult', 'WorldModel',
           'majority_label', 'MapFormatError', 'MapPathError', 'load_map', 'read_map',
           'resolve_map_path', 'save_map']
