"""Ray-box (slab) tests for axis-aligned bounding boxes.

Rays ``(N, 3)`` against boxes ``(N, 3)`` / ``(N, 3)`` (paired) or broadcasting shapes.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validate import as_vectors

Array = NDArray[np.floating]


def intersect_aabb_naive(origins: Array, directions: Array, box_min: Array, box_max: Array,
                         t_min: float = 0.0, t_max: float = np.inf) -> tuple[NDArray[np.bool_], Array, Array]:
    """Textbook slab test with ``1/d``, ``np.minimum``/``np.maximum``. A zero direction
    component with the origin on a slab plane gives ``0 * inf = NaN``, and the comparison
    with NaN drops the box. Kept to show where it breaks. Returns ``(hit, t_enter, t_exit)``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / directions
        t0 = (box_min - origins) * inv
        t1 = (box_max - origins) * inv
    t_near = np.minimum(t0, t1)
    t_far = np.maximum(t0, t1)
    t_enter = np.maximum(np.max(t_near, axis=-1), t_min)
    t_exit = np.minimum(np.min(t_far, axis=-1), t_max)
    return t_enter <= t_exit, t_enter, t_exit


def intersect_aabb(origins: Array, inv_directions: Array, box_min: Array, box_max: Array,
                   t_min: float | Array = 0.0, t_max: float | Array = np.inf) -> tuple[NDArray[np.bool_], Array, Array]:
    """Robust slab test: NaN-free (``-0.0`` and zero components handled), and the exit
    distance scaled by ``1 + 2 gamma(3)`` (Ize 2013) so rays grazing an edge are not missed.
    Takes precomputed ``inv_directions = 1 / d`` (``inf`` for zero components)."""
    # The sign bit of 1/d says which plane of each slab the ray meets first (-0.0 -> -inf
    # counts as negative), so no min/max of the two planes is needed. (Selecting the two
    # distances, not the planes, keeps every array the same shape: faster for broadcast boxes.)
    negative = np.signbit(inv_directions)
    with np.errstate(invalid="ignore"):
        # A zero component with the origin on that slab's plane gives 0 * inf = NaN.
        # The ray then lies in the plane, inside the closed slab, so that axis must not
        # limit the interval: np.fmax / np.fmin skip NaN, which does exactly that.
        t_min_plane = (box_min - origins) * inv_directions
        t_max_plane = (box_max - origins) * inv_directions
    t_near = np.where(negative, t_max_plane, t_min_plane)
    t_far = np.where(negative, t_min_plane, t_max_plane)
    t_enter = np.fmax(np.fmax(np.fmax(t_near[..., 0], t_near[..., 1]), t_near[..., 2]), t_min)
    t_exit = np.fmin(np.fmin(t_far[..., 0], t_far[..., 1]), t_far[..., 2])
    # Each t carries at most 3 roundings (subtract, multiply, and 1/d); widening the exit
    # by 1 + 2 gamma(3) keeps t_enter <= t_exit for rays that touch the box (Ize 2013).
    unit_roundoff = np.finfo(t_exit.dtype).eps / 2
    gamma3 = 3 * unit_roundoff / (1 - 3 * unit_roundoff)
    t_exit = np.fmin(t_exit * (1 + 2 * gamma3), t_max)
    return t_enter <= t_exit, t_enter, t_exit


def safe_inverse(directions: Array) -> Array:
    """``1 / d`` with signed infinities for zero components (``-0.0`` gives ``-inf``), no warnings."""
    directions = as_vectors("directions", directions)
    with np.errstate(divide="ignore"):
        return 1.0 / directions

