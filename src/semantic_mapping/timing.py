"""Per-stage timing and counters for the nodes and benchmarks (ROS-free).

Usage::

    stats = StageStats(window=300)
    with stats.time('inference'):
        ...
    stats.count('dropped_frames')
    stats.summary()   # {'inference': {'median_ms': .., 'p90_ms': .., 'n': ..}, ...}
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from typing import Deque, Dict, Iterator

import numpy as np


class StageStats:
    """Rolling per-stage durations (last ``window`` samples each) and monotonic counters.

    Thread-safe: nodes time stages on worker threads and publish from a timer thread.
    """

    def __init__(self, window: int = 300):
        self.window = int(window)
        self._samples: Dict[str, Deque[float]] = collections.OrderedDict()
        self._counters: Dict[str, int] = collections.OrderedDict()
        self._lock = threading.Lock()

    @contextlib.contextmanager
    def time(self, stage: str) -> Iterator[None]:
        """Time the body of a ``with`` block as one sample of ``stage``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(stage, time.perf_counter() - t0)

    def add(self, stage: str, seconds: float) -> None:
        """One sample of ``seconds`` for ``stage`` (created on first use; beyond ``window`` samples
        the oldest is dropped)."""
        with self._lock:
            q = self._samples.get(stage)
            if q is None:
                q = self._samples[stage] = collections.deque(maxlen=self.window)
            q.append(float(seconds))

    def count(self, name: str, n: int = 1) -> None:
        """Add ``n`` to the counter ``name`` (created at 0: ``count(name, 0)`` makes it show before
        the first event)."""
        with self._lock:
            self._counters[name] = self._counters.get(name, 0) + int(n)

    def counters(self) -> Dict[str, int]:
        """A copy of the counters, name -> int, in the order they were created."""
        with self._lock:
            return dict(self._counters)

    def state(self) -> Dict[str, Dict]:
        """The samples and counters as plain data (JSON-serializable): ``{'samples': {stage:
        [seconds, ...]}, 'counters': {name: int}}``, for :meth:`merge` in another process."""
        with self._lock:
            return {'samples': dict((k, list(v)) for k, v in self._samples.items()),
                    'counters': dict(self._counters)}

    def merge(self, state: Dict[str, Dict]) -> None:
        """Add another instance's :meth:`state`: its samples (seconds) to each stage's, its
        counters to the counters of the same name."""
        for stage, samples in state.get('samples', {}).items():
            for s in samples:
                self.add(stage, s)
        for name, n in state.get('counters', {}).items():
            self.count(name, n)

    def summary(self) -> Dict[str, Dict[str, float]]:
        """Per stage: median and p90 in milliseconds over the window, and the sample count."""
        with self._lock:
            items = [(k, np.asarray(v, dtype=np.float64)) for k, v in self._samples.items() if v]
        return {k: {'median_ms': float(np.median(a) * 1e3),
                    'p90_ms': float(np.percentile(a, 90) * 1e3), 'n': int(a.size)}
                for k, a in items}

    def format(self) -> str:
        """One line: ``stage median/p90 ms`` for each stage, then the counters."""
        parts = ['%s %.2f/%.2f ms' % (k, v['median_ms'], v['p90_ms'])
                 for k, v in self.summary().items()]
        parts += ['%s=%d' % kv for kv in self.counters().items()]
        return ', '.join(parts) if parts else 'no samples yet'
