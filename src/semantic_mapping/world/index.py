"""The centroid index of the object map: which objects lie near a point (thesis 5.4.2; ROS-free).

:class:`CentroidIndex` keeps one row per object, in map order: its ID (int64) and its centroid
((3,) float64, metres, world frame), with a scipy KD-tree over them. It answers the candidate
search of re-identification (Algorithm 3, line 2: :meth:`CentroidIndex.near`) and the Query
service (:meth:`CentroidIndex.query`) exactly as a KD-tree built on the current centroids would,
without rebuilding the tree after every frame (Algorithm 2, line 9): the tree keeps the
centroids it was built on; rows added since, and rows that moved far since, are checked
directly, removed rows are dropped from the answers, and the tree is rebuilt only when more
than ``max_unindexed`` rows are checked directly or half the tree's points are gone. Every
change costs O(changed rows) plus, for a removal, an O(N) numpy compaction: no frame pays
for a rebuild over the whole map unless those limits are passed.

The index is not thread-safe; :class:`~semantic_mapping.world.model.WorldModel` uses it under its
lock.

Example::

    index = CentroidIndex(rebuild_shift=0.25)
    index.build([1, 2], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    index.update({2: [1.9, 0.0, 0.0]}, {3: [5.0, 0.0, 0.0]})   # 2 moved, 3 is new
    ids, dist = index.near([0.0, 0.0, 0.0], 2.0)               # ids [1, 2], dist [0.0, 1.9]
    index.remove([1])                                          # no rebuild
"""

from __future__ import annotations

import math
from typing import Dict, Iterable, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

#: Rows added since the last build after which the tree is rebuilt.
MAX_UNINDEXED_ROWS = 64


class CentroidIndex:
    """IDs and centroids of the map's objects, in map order, with a lazily rebuilt KD-tree.

    Invariants: :attr:`ids` and :attr:`centroids` always hold the current rows (row ``i`` is
    object ``ids[i]``; new objects are appended, removed ones leave without changing the
    order of the others, so the order is the map's). The KD-tree holds the centroids as they
    were when it was built; each of its points names the current row it stands for (-1 once
    that row was removed). A row is *direct* when it was added after the build or moved more
    than ``rebuild_shift`` since: direct rows are checked directly by every query. Every
    other row lies within ``shift`` (the largest move of such a row since the build, <=
    ``rebuild_shift``) of its tree point, so :meth:`near`, which widens the tree's query by
    ``shift``, adds the direct rows and filters on the current centroids, finds exactly what a
    tree of the current centroids would.

    Args:
        rebuild_shift: a row that moved more than this since the build is checked directly,
            metres (> 0; the world model uses a quarter of ``search_radius``, so the widened
            queries stay cheap).
        max_unindexed: rebuild the tree once more than this many rows are checked directly.
    """

    def __init__(self, rebuild_shift: float, max_unindexed: int = MAX_UNINDEXED_ROWS):
        self.rebuild_shift = float(rebuild_shift)
        self.max_unindexed = int(max_unindexed)
        self._ids = np.zeros(0, dtype=np.int64)
        self._rows: Dict[int, int] = {}          # ID -> row
        self._cent = np.zeros((0, 3))
        self._tree: Optional[cKDTree] = None
        self._shift = 0.0
        self._point_row = np.zeros(0, np.int64)  # tree point -> current row (-1: removed)
        self._row_point = np.zeros(0, np.int64)  # row -> its tree point (-1: added since)
        self._direct = np.zeros(0, np.int64)     # sorted rows checked directly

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
        """Rows answered through the KD-tree (the others, :attr:`direct_rows`, are checked
        directly)."""
        return len(self._ids) - int(self._direct.size)

    @property
    def direct_rows(self) -> np.ndarray:
        """(D,) int64 sorted rows checked directly by every query (added or moved far since
        the tree was built); a copy."""
        return self._direct.copy()

    def build(self, ids: Sequence[int], centroids: Iterable[Sequence[float]]) -> None:
        """Replace every row and build the KD-tree over them.

        Args:
            ids: N unique object IDs, in map order.
            centroids: N centroids, (3,) each (or an (N, 3) array), metres; copied as float64.
        """
        n = len(ids)
        self._ids = np.array(ids, dtype=np.int64).reshape(n)
        self._rows = dict(zip(self._ids.tolist(), range(n)))
        cent = centroids if isinstance(centroids, np.ndarray) else list(centroids)
        self._cent = np.array(cent, dtype=np.float64).reshape(n, 3)
        self._rebuild()

    def _rebuild(self) -> None:
        """The KD-tree built over the current rows; no row is direct."""
        n = len(self._ids)
        self._tree = cKDTree(self._cent.copy()) if n else None
        self._point_row = np.arange(n, dtype=np.int64)
        self._row_point = np.arange(n, dtype=np.int64)
        self._direct = np.zeros(0, np.int64)
        self._shift = 0.0

    def update(self, changed: Mapping[int, Sequence[float]],
               inserted: Mapping[int, Sequence[float]]) -> None:
        """Move rows and append new ones (nothing removed); rebuilds the tree only when more
        than ``max_unindexed`` rows are checked directly.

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
            self._row_point = np.concatenate([self._row_point,
                                              np.full(len(new_ids), -1, np.int64)])
            # appended rows come after every row: the direct rows stay sorted
            self._direct = np.concatenate([self._direct,
                                           np.arange(base, base + len(new_ids), dtype=np.int64)])
        if rows:
            rows_a = np.asarray(rows, dtype=np.int64)
            self._cent[rows_a] = np.stack(list(changed.values()))
            pts = self._row_point[rows_a]
            tracked = rows_a[pts >= 0]
            if tracked.size:
                moved = np.linalg.norm(self._cent[tracked] - self._tree.data[pts[pts >= 0]],
                                       axis=1)
                far = moved > self.rebuild_shift
                if far.any():
                    self._direct = np.union1d(self._direct, tracked[far])
                if not far.all():
                    self._shift = max(self._shift, float(moved[~far].max()))
        if len(self._ids) and (self._tree is None or self._direct.size > self.max_unindexed):
            self._rebuild()

    def remove(self, ids: Iterable[int]) -> None:
        """Drop the rows of ``ids`` (unknown IDs ignored); the others keep their order. The
        tree is kept (its points of removed rows answer nothing) until half its points are
        gone."""
        gone = [self._rows[i] for i in {int(i) for i in ids} if i in self._rows]
        if not gone:
            return
        keep = np.ones(len(self._ids), bool)
        keep[gone] = False
        new_row = np.cumsum(keep) - 1                  # old row -> new row
        new_row[~keep] = -1
        self._ids, self._cent = self._ids[keep], self._cent[keep]
        self._row_point = self._row_point[keep]
        self._rows = dict(zip(self._ids.tolist(), range(len(self._ids))))
        self._direct = new_row[self._direct]
        self._direct = self._direct[self._direct >= 0]
        live = self._point_row >= 0
        self._point_row[live] = new_row[self._point_row[live]]
        if self._tree is not None and \
                2 * int(np.count_nonzero(self._point_row < 0)) > self._point_row.size:
            self._rebuild()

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
        if not len(self._ids):
            return np.zeros(0, np.int64), np.zeros(0)
        idx = self._direct
        if self._tree is not None:
            pts = np.asarray(self._tree.query_ball_point(c, radius + self._shift),
                             dtype=np.int64)
            rows = self._point_row[pts]
            idx = np.concatenate([rows[rows >= 0], idx])
        # map order, whatever the tree's traversal order; a direct row may come twice
        idx = np.unique(idx)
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
