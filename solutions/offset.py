"""Where a secondary ray starts: nudging the origin off the surface it leaves.

A hit point computed in floating point lies a little above or below the true surface, so a
shadow or reflected ray started exactly there can hit the same surface again (shadow acne).
The article moves it by a fixed ``0.001`` along the normal: too little when the scene is large
(acne comes back) and too much when it is small (the ray starts beyond thin geometry and
light leaks). The robust offset scales with the floating-point error of the hit point.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def offset_fixed(points: Array, normals: Array, eps: float = 1e-3) -> Array:
    """The article's offset: ``points + eps * normals`` (always to the normal's side)."""
    raise NotImplementedError


def offset_robust(points: Array, normals: Array, directions: Array,
                  scale: Array | float | None = None) -> Array:
    """Offset by a bound on the hit point's rounding error, to the side ``directions`` leave on.

    The bound grows with ``max(|points|, scale)`` (``scale`` is the size of the object hit:
    for a sphere ``|centre| + radius``, for a triangle its largest vertex coordinate), times a
    few ulps of the dtype, so it works the same from a scene of size 1e-4 to 1e6."""
    raise NotImplementedError
