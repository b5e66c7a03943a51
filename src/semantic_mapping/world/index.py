"""The centroid index of the object map: which objects lie near a point (thesis 5.4.2; ROS-free).

:class:`CentroidIndex` keeps one row per object, in map order: its ID (int64) and its centroid
((3,) float64, metres, world frame), with a scipy KD-tree over them. It answers the candidate
search of re-identification (Algorithm 3, line 2: :meth:`CentroidIndex.near`) and the Query
service (:meth:`CentroidIndex.query`) exactly as a KD-tree built on the current centroids would,
without rebuilding the tree after every frame (Algorithm 2, line 9): the tree keeps the
centroids it was built on and is rebuilt only when many rows are new or one moved far.

The index is not thread-safe; :class:`~semantic_mapping.world.model.WorldModel` uses it under its
lock.

Example::

    index = CentroidIndex(rebuild_shift=0.25)
    index.build([1, 2], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    index.update({2: [1.9, 0.0, 0.0]}, {3: [5.0, 0.0, 0.0]})   # 2 moved, 3 is new
    ids, dist = index.near([0.0, 0.0, 0.0], 2.0)               # ids [1, 2], dist [0.0, 1.9]
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

#: Rows added since the last build after which the tree is rebuilt.
MAX_UNINDEXED_ROWS = 64


class CentroidIndex:
    """IDs and centroids of the map's objects, in map order, with a lazily rebuilt KD-tree.

    Invariants: :attr:`ids` and :attr:`centroids` always hold the current rows (row ``i`` is
    object ``ids[i]``; new objects are appended, so the order is the map's insertion order).
    The KD-tree holds the first :attr:`tree_size` rows as they were when it was built;
    :meth:`near` widens its query by the largest move of a row since then (``shift``), checks
    the rows added since then directly and filters on the current centroids, so it finds
    exactly what a tree of the current centroids would.

    Args:
        rebuild_shift: rebuild the tree once a row has moved more than this since the build,
            metres (> 0; the world model uses a quarter of ``search_radius``, so the widened
            queries stay cheap).
        max_unindexed: rebuild the tree once more than this many rows were added since the
            build.
    """

    def __init__(self, rebuild_shift: float, max_unindexed: int = MAX_UNINDEXED_ROWS):
        self.rebuild_shift = float(rebuild_shift)
        self.max_unindexed = int(max_unindexed)
        self._ids = np.zeros(0, dtype=np.int64)
        self._rows = {}                      # ID -> row
        self._cent = np.zeros((0, 3))
        self._tree: Optional[cKDTree] = None
        self._tree_n, self._shift = 0, 0.0

    def __len__(self) -> int:
        return int(self._ids.shape[0])

    @property
    def ids(self) -> np.ndarray:
        """(N,) int64 object IDs, row order (= map order); read-only view."""
        v = self._ids.view()
        v.flags.writeable = False
        return v

    @property
    def centroids(self) -> np.ndarray:
        """(N, 3) float64 current centroids, metres, row order; read-only view."""
        v = self._cent.view()
        v.flags.writeable = False
        return v

    @property
    def tree_size(self) -> int:
        """Rows the KD-tree was built on (the rows after them are checked directly)."""
        return self._tree_n

    def build(self, ids: Sequence[int], centroids: Iterable[Sequence[float]]) -> None:
        """Replace every row and build the KD-tree over them.

        Args:
            ids: N unique object IDs, in map order.
            centroids: N centroids, (3,) each (or an (N, 3) array), metres; copied as float64.
        """
        n = len(ids)
        self._ids = np.fromiter(ids, dtype=np.int64, count=n)
        self._rows = {int(oid): i for i, oid in enumerate(self._ids.tolist())}
        self._cent = np.fromiter((float(x) for c in centroids for x in c),
                                 dtype=np.float64, count=3 * n).reshape(n, 3)
        self._tree = cKDTree(self._cent.copy()) if n else None
        self._tree_n, self._shift = n, 0.0

    def update(self, changed: Mapping[int, Sequence[float]],
               inserted: Mapping[int, Sequence[float]]) -> None:
        """Move rows and append new ones (nothing removed); rebuilds the tree only when needed.

        Args:
            changed: ID -> new centroid ((3,), metres) of objects already in the index.
            inserted: ID -> centroid of new objects, appended in this order (IDs not in the
                index yet).

        Raises:
            KeyError: a ``changed`` ID is not in the index (nothing is changed then).
        """
        rows = [self._rows[int(oid)] for oid in changed]
        if inserted:
            base = len(self._ids)
            new_ids = list(inserted)
            for k, oid in enumerate(new_ids):
                self._rows[int(oid)] = base + k
            self._ids = np.concatenate([self._ids, np.asarray(new_ids, np.int64)])
            self._cent = np.concatenate([self._cent, np.stack([inserted[i] for i in new_ids])])
        if rows:
            rows_a = np.asarray(rows, dtype=np.int64)
            self._cent[rows_a] = np.stack(list(changed.values()))
            old = rows_a[rows_a < self._tree_n]
            if old.size:
                moved = np.linalg.norm(self._cent[old] - self._tree.data[old], axis=1)
                self._shift = max(self._shift, float(moved.max()))
        if self._tree is None or len(self._ids) - self._tree_n > self.max_unindexed \
                or self._shift > self.rebuild_shift:
            self._tree = cKDTree(self._cent.copy()) if len(self._ids) else None
            self._tree_n, self._shift = len(self._ids), 0.0

    def remove(self, ids: Iterable[int]) -> None:
        """Drop the rows of ``ids`` (unknown IDs ignored) and rebuild the tree over the rest
        (their order is kept)."""
        gone = {int(i) for i in ids}
        keep = [i for i, oid in enumerate(self._ids.tolist()) if oid not in gone]
        if len(keep) == len(self._ids):
            return
        self.build(self._ids[keep].tolist(), self._cent[keep])

    def near(self, centroid: Sequence[float], radius: float) -> Tuple[np.ndarray, np.ndarray]:
        """Objects with a centroid within ``radius`` of ``centroid`` (Algorithm 3, line 2).

        Args:
            centroid: (3,) metres, finite.
            radius: metres, >= 0; infinite = every object.

        Returns:
            (ids (K,) int64, distances (K,) float64 metres), in row (map) order.
        """
        c = np.asarray(centroid, dtype=np.float64)
        if math.isinf(radius):
            return self._ids.copy(), np.linalg.norm(self._cent - c, axis=1)
        if self._tree is None and not len(self._ids):
            return np.zeros(0, np.int64), np.zeros(0)
        idx = np.zeros(0, np.int64)
        if self._tree is not None:
            idx = np.asarray(self._tree.query_ball_point(c, radius + self._shift),
                             dtype=np.int64)
        if len(self._ids) > self._tree_n:
            idx = np.concatenate([idx, np.arange(self._tree_n, len(self._ids))])
        idx.sort()    # map order, whatever the tree's traversal order
        if idx.size == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        d = np.linalg.norm(self._cent[idx] - c, axis=1)
        keep = d <= radius
        return self._ids[idx[keep]], d[keep]

    def query(self, centroid: Sequence[float], radius: float) -> Tuple[np.ndarray, np.ndarray]:
        """:meth:`near`, nearest first (ties in map order): what the Query service returns.

        Returns:
            (ids (K,) int64, distances (K,) float64 metres), by increasing distance.
        """
        ids, d = self.near(centroid, radius)
        order = np.argsort(d, kind='stable')
        return ids[order], d[order]
