"""Vector helpers on arrays of shape ``(..., 3)``: the numpy counterpart of a Vec3 class.

Operations act on the last axis and broadcast over the others, so one call handles a
single vector, a row of rays, or a whole image of them.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def dot(a: Array, b: Array) -> Array:
    """Dot product over the last axis: ``(..., 3), (..., 3) -> (...)``."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a: Array) -> Array:
    """Euclidean length over the last axis: ``(..., 3) -> (...)``."""
    return np.sqrt(dot(a, a))


def normalize(a: Array) -> Array:
    """Unit vectors along ``a``; zero vectors stay zero instead of becoming NaN."""
    n = norm(a)
    return a / np.where(n > 0, n, 1)[..., None]


def cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (broadcasting), faster than ``np.cross`` for small arrays."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)
