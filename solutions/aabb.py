"""Ray-box (slab) tests for axis-aligned bounding boxes.

Rays ``(N, 3)`` against boxes ``(N, 3)`` / ``(N, 3)`` (paired) or broadcasting shapes.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def intersect_aabb_naive(origins: Array, directions: Array, box_min: Array, box_max: Array,
                         t_min: float = 0.0, t_max: float = np.inf) -> tuple[NDArray[np.bool_], Array, Array]:
    """Textbook slab test with ``1/d``, ``np.minimum``/``np.maximum``. A zero direction
    component with the origin on a slab plane gives ``0 * inf = NaN``, and the comparison
    with NaN drops the box. Kept to show where it breaks. Returns ``(hit, t_enter, t_exit)``."""
    raise NotImplementedError


def intersect_aabb(origins: Array, inv_directions: Array, box_min: Array, box_max: Array,
                   t_min: float | Array = 0.0, t_max: float | Array = np.inf) -> tuple[NDArray[np.bool_], Array, Array]:
    """Robust slab test: NaN-free (``-0.0`` and zero components handled), and the exit
    distance scaled by ``1 + 2 gamma(3)`` (Ize 2013) so rays grazing an edge are not missed.
    Takes precomputed ``inv_directions = 1 / d`` (``inf`` for zero components)."""
    raise NotImplementedError


def safe_inverse(directions: Array) -> Array:
    """``1 / d`` with signed infinities for zero components (``-0.0`` gives ``-inf``), no warnings."""
    raise NotImplementedError
