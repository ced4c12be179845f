"""Elementwise functions on arrays as the C library computes them, for the reference paths.

numpy computes ``arctan2`` (and ``exp``, ``log``, ``arccos``, ...) with SIMD code of its own on
CPUs with AVX-512, which differs from the C library's in the last bit for a few per cent of the
arguments; the numba kernels call the C library on every CPU. A reference that the kernels are
checked against bit for bit (``stretch.FAST = False``) takes these functions from here, so the
two paths agree on every CPU. About 0.2 us an element: for references, not hot loops.
"""
from __future__ import annotations

import math

import numpy as np

_atan2 = np.frompyfunc(math.atan2, 2, 1)


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``np.arctan2(y, x)`` [rad] computed by the C library's ``atan2``, as float64."""
    return np.asarray(_atan2(np.asarray(y, float), np.asarray(x, float)), dtype=float)
