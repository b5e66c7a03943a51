"""The world model: the object map of thesis 5.4 (ROS-free).

- :mod:`.config`: :class:`WorldConfig` (``config/world.yaml``).
- :mod:`.model`: :class:`WorldModel`: the map, its lock and :meth:`WorldModel.update`
  (Algorithm 2 for each observation of a frame), queries, removal, clean-up, loading.
- :mod:`.observation`: checking and preparing the input (:class:`~.observation.Observation`).
- :mod:`.reid`: re-identification, the match and fusion rules (Algorithm 3; dynamic classes;
  the safeguards that keep objects from eating each other).
- :mod:`.objects`: :class:`MappedObject` and what happens to one object (merge, replace,
  observe: votes, stamps, confirmation; the size prior; fuse).
- :mod:`.prior`: the class-size prior (no object longer than its class allows).
- :mod:`.merge`: merge geometry (full and incremental merge, box growth) and the one choice
  of the merge strategy.
- :mod:`.support`: per-cell observation counts, connected pieces, the reported cloud.
- :mod:`.index`: :class:`~.index.CentroidIndex`, the KD-tree over the objects' centroids.
- :mod:`.persistence`: ``save_map`` / ``load_map`` (objects.json + object_<id>.ply).
"""

from semantic_mapping.world.config import WorldConfig
from semantic_mapping.world.model import UpdateResult, WorldModel
from semantic_mapping.world.objects import LabelVote, MappedObject, majority_label
from semantic_mapping.world.persistence import (MapFormatError, MapPathError, load_map, read_map,
                                                resolve_map_path, save_map)

__all__ = ['WorldConfig', 'LabelVote', 'MappedObject', 'UpdateResult', 'WorldModel',
           'majority_label', 'MapFormatError', 'MapPathError', 'load_map', 'read_map',
           'resolve_map_path', 'save_map']
