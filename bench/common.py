"""Shared helpers for the benchmarks: repeated timing, one record format, machine header.

A record is ``{'name', 'unit', 'median', 'p90', 'n', 'params'}``. Each benchmark script writes
its records to ``bench/out/<script>.json`` with :func:`write_results`.
"""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Any, Callable, Dict, List, Optional

import numpy as np

OUT_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'out')


def measure(fn: Callable[[], Any], repeat: int = 50, warmup: int = 5,
            setup: Optional[Callable[[], Any]] = None) -> np.ndarray:
    """Call ``fn`` ``warmup`` + ``repeat`` times; returns the ``repeat`` durations in seconds.
    ``setup`` (untimed) runs before every call."""
    out = []
    for i in range(warmup + repeat):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        if i >= warmup:
            out.append(dt)
    return np.asarray(out)


def record(name: str, unit: str, samples, **params: Any) -> Dict[str, Any]:
    """A result record from raw samples (already in ``unit``)."""
    a = np.asarray(samples, dtype=np.float64)
    return {'name': name, 'unit': unit, 'median': float(np.median(a)),
            'p90': float(np.percentile(a, 90)), 'n': int(a.size), 'params': params}


def machine() -> Dict[str, Any]:
    import numpy
    info = {'python': platform.python_version(), 'platform': platform.platform(),
            'cpu': platform.processor() or platform.machine(), 'cores': os.cpu_count(),
            'numpy': numpy.__version__}
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    info['cpu'] = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    for mod in ('open3d', 'onnxruntime', 'scipy', 'cv2'):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - optional
            pass
    return info


def write_results(script: str, records: List[Dict[str, Any]]) -> str:
    """Write ``{'machine': ..., 'records': [...]}`` to bench/out/<script>.json; print a table."""
    os.makedirs(OUT_DIR, exist_ok=True)
    path = os.path.join(OUT_DIR, '%s.json' % script)
    with open(path, 'w') as f:
        json.dump({'machine': machine(), 'records': records}, f, indent=1)
    width = max([len(r['name']) for r in records] + [4])
    print('%-*s  %10s  %10s  %5s  %s' % (width, 'name', 'median', 'p90', 'n', 'unit'))
    for r in records:
        print('%-*s  %10.3f  %10.3f  %5d  %s' % (width, r['name'], r['median'], r['p90'], r['n'],
                                               r['unit']))
    print('wrote %s' % path)
    return path
