"""Ray-triangle intersection: Moller-Trumbore and a watertight test.

Both take rays ``(..., 3)`` and triangle vertices ``v0, v1, v2`` of shape ``(..., 3)`` that
broadcast together (N rays x M triangles: ``origins[:, None]`` against ``v0[None]``), and
return ``(t, u, v)`` of the broadcast shape, with ``t = inf`` on a miss. Barycentrics follow
the article: the hit point is ``(1 - u - v) v0 + u v1 + v v2``. Both are two-sided.
Degenerate (zero-area) triangles never hit and never give NaN.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def intersect_triangle_mt(origins: Array, directions: Array, v0: Array, v1: Array, v2: Array,
                          t_min: float = 1e-3, t_max: float = np.inf,
                          eps: float = 1e-7) -> tuple[Array, Array, Array]:
    """Moller-Trumbore (1997) as the article writes it, vectorised.

    Rays with ``|det| < eps`` count as parallel. Rays through an edge shared by two
    triangles can miss both (a leak), because each triangle computes the edge test with
    its own rounding. Kept to show where it breaks.
    """
    raise NotImplementedError


def intersect_triangle(origins: Array, directions: Array, v0: Array, v1: Array, v2: Array,
                       t_min: float = 0.0, t_max: float = np.inf) -> tuple[Array, Array, Array]:
    """Watertight ray-triangle test (Woop, Benthin and Wald 2013).

    Shear the vertices into ray space (the ray along +z), evaluate the three 2D edge functions
    and fall back to float64 when one is exactly zero, so a ray through a shared edge or vertex
    of a closed mesh hits at least one of the triangles around it: no cracks.
    """
    raise NotImplementedError


def triangle_normals(v0: Array, v1: Array, v2: Array) -> Array:
    """Unit geometric normals ``normalize((v1 - v0) x (v2 - v0))``; zero for degenerate triangles."""
    raise NotImplementedError


def interpolate_normals(n0: Array, n1: Array, n2: Array, u: Array, v: Array) -> Array:
    """Smooth shading normals ``normalize((1 - u - v) n0 + u n1 + v n2)``, shape ``(..., 3)``."""
    raise NotImplementedError
