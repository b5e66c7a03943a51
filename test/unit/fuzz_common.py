"""Hypothesis settings and strategies shared by the fuzz tests (``test/unit/test_fuzz_*.py``).

The runs are deterministic and short by default (CI): every test is ``@fuzz(n)``, which means
``n`` derandomized examples, no deadline and no example database. A bigger, randomized run::

    HYPOTHESIS_PROFILE=stress scripts/rosenv.sh .venv/bin/python -m pytest -q test/unit/test_fuzz_*.py

multiplies every ``n`` by ``FUZZ_SCALE`` (default 20 under ``stress``) and draws new examples
each time (a failure prints the seed and ``@reproduce_failure`` blob to replay it).
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

PROFILE = os.environ.get('HYPOTHESIS_PROFILE', 'ci').strip().lower() or 'ci'
if PROFILE not in ('ci', 'stress'):
    raise ValueError('HYPOTHESIS_PROFILE must be ci or stress, got %r' % PROFILE)
STRESS = PROFILE == 'stress'
SCALE = int(os.environ.get('FUZZ_SCALE', '20')) if STRESS else 1


def fuzz(max_examples: int) -> Callable:
    """The settings decorator of one fuzz test: ``max_examples`` in CI, x SCALE under stress."""
    return settings(max_examples=max_examples * SCALE, deadline=None, derandomize=not STRESS,
                    database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


def coords(lo: float = -50.0, hi: float = 50.0) -> st.SearchStrategy:
    """Finite float coordinates in [lo, hi] metres."""
    return st.floats(float(np.float32(lo)), float(np.float32(hi)), allow_nan=False,
                     allow_infinity=False, width=32)


def clouds(min_points: int = 0, max_points: int = 60, lo: float = -5.0, hi: float = 5.0,
           dtype=np.float64) -> st.SearchStrategy:
    """(N, 3) clouds with finite coordinates in [lo, hi] metres."""
    return st.integers(min_points, max_points).flatmap(
        lambda n: arrays(dtype, (n, 3), elements=coords(lo, hi)))


@st.composite
def rotations(draw) -> np.ndarray:
    """A random rotation matrix (3, 3) float64 (from a drawn non-zero quaternion)."""
    q = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)), dtype=np.float64)
    n = float(np.linalg.norm(q))
    if n < 1e-3:
        return np.eye(3)
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@st.composite
def transforms(draw, max_translation: float = 20.0) -> np.ndarray:
    """A random rigid transform (4, 4) float64."""
    T = np.eye(4)
    T[:3, :3] = draw(rotations())
    T[:3, 3] = draw(arrays(np.float64, 3, elements=st.floats(-max_translation, max_translation)))
    return T
