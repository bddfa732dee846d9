"""Ray-sphere intersection: the textbook quadratic and a numerically robust form.

All functions broadcast: ``origins``/``directions`` of shape ``(..., 3)`` against
``centers`` ``(..., 3)`` and ``radii`` ``(...)``. For N rays against M spheres pass
``origins[:, None]``, ``directions[:, None]`` and get ``(N, M)``. Misses are ``np.inf``.
Computation happens in the inputs' dtype (float32 stays float32), so the two forms can be
compared in single precision.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def intersect_sphere_naive(origins: Array, directions: Array, centers: Array, radii: Array,
                           t_min: float = 1e-3, t_max: float = np.inf) -> Array:
    """Nearest root in ``(t_min, t_max)`` of the quadratic ``|o + t d - c|^2 = r^2``,
    solved as the article does: ``b^2 - 4ac`` and ``(-b -+ sqrt(D)) / 2a``.

    Loses hits (and precision) once the sphere is far away compared with its radius,
    because ``b^2`` and ``4ac`` are nearly equal and cancel. Kept to show where it breaks.
    """
    raise NotImplementedError


def intersect_sphere(origins: Array, directions: Array, centers: Array, radii: Array,
                     t_min: float = 1e-3, t_max: float = np.inf) -> Array:
    """Nearest root in ``(t_min, t_max)``, robustly.

    Discriminant from the perpendicular distance of the centre to the ray
    (``r^2 - |oc - (oc.d/d.d) d|^2``), and the stable root pair: ``q = -(b' + sign(b') sqrt)``,
    ``t0 = q/a``, ``t1 = c/q``. Rays starting inside the sphere return the exit distance.
    Directions need not be unit length.
    """
    raise NotImplementedError


def nearest_sphere(origins: Array, directions: Array, centers: Array, radii: Array,
                   t_min: float = 1e-3, t_max: float | Array = np.inf,
                   method: str = "robust") -> tuple[Array, NDArray[np.intp]]:
    """Closest hit of N rays ``(N, 3)`` against M spheres ``(M, 3), (M,)``.

    Returns ``(t, index)``: ``t`` of shape ``(N,)`` (``inf`` on a miss) and the index of the
    sphere hit (``-1`` on a miss). ``t_max`` may be per ray, shape ``(N,)``.
    ``method`` is ``"robust"`` or ``"naive"``.
    """
    raise NotImplementedError


def sphere_normals(points: Array, centers: Array, radii: Array) -> Array:
    """Outward unit normals ``(p - c) / r`` at points on the spheres, shape ``(..., 3)``."""
    raise NotImplementedError
