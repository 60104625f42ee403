"""Bit-for-bit comparison of results (the core's batch and backend invariance)."""
import numpy as np


def identical(a, b) -> bool:
    """Same shape, dtype and bits: NaN equals NaN, and -0.0 differs from 0.0."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)))
    return bool(np.array_equal(a, b))
