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

from .validate import as_directions, as_scalars, as_vectors
from .vec import dot

Array = NDArray[np.floating]


def offset_fixed(points: Array, normals: Array, eps: float = 1e-3) -> Array:
    """The article's offset: ``points + eps * normals`` (always to the normal's side)."""
    p = as_vectors("points", points)
    n = as_directions("normals", normals, p.dtype)
    return p + as_scalars("eps", eps, p.dtype)[..., None] * n


def offset_robust(points: Array, normals: Array, directions: Array,
                  scale: Array | float | None = None) -> Array:
    """Offset by a bound on the hit point's rounding error, to the side ``directions`` leave on.

    The bound grows with ``max(|points|, scale)`` (``scale`` is the size of the object hit:
    for a sphere ``|centre| + radius``, for a triangle its largest vertex coordinate), times a
    few ulps of the dtype, so it works the same from a scene of size 1e-4 to 1e6.

    The distance is ``16 eps max(|p|_inf, scale)`` along the unit *geometric* normal, towards
    ``directions`` (outward when ``dot(n, d) >= 0``, inward for refracted rays). In units of
    ``eps * max(|p|_inf, scale)`` the error budget it covers is: the hit point's own error
    (pbrt's bound for a point reprojected onto a sphere or interpolated on a triangle, about
    ``5 sqrt(3) / 2``), rounding ``p + offset`` (``sqrt(3) / 2``) and the next intersection
    test's error in telling which side of the surface its origin is on (about 2): some 7 in
    all, taken twice over. Measured, acne is gone from 2 up (``tests/test_offset.py``). A point
    computed as ``o + t d`` also carries the error of ``o``: for rays from far away, reproject
    it onto the surface first (sphere: ``c + r * normal``) or pass ``scale >= |o|``.
    Use it with ``t_min = 0`` for the secondary ray, so nothing near the surface is skipped.
    """
    p = as_vectors("points", points)
    n = as_directions("normals", normals, p.dtype)
    d = as_directions("directions", directions, p.dtype)
    size = np.max(np.abs(p), axis=-1)
    if scale is not None:
        size = np.maximum(size, as_scalars("scale", scale, p.dtype))
    delta = 16 * np.finfo(p.dtype).eps * size
    return p + np.where(dot(n, d) < 0, -delta, delta)[..., None] * n
