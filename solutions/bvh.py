"""Bounding volume hierarchy: build (median split, binned SAH) and vectorised traversal.

The tree is stored flat, as arrays indexed by node number (node 0 is the root):
interior nodes have ``count == 0`` and children ``left`` and ``left + 1``; leaves hold the
primitives ``order[first:first + count]``. Traversal runs every ray at once with its own
small stack, and counts the nodes each ray visits and the primitives it tests, so the cost
of a tree can be shown, not just timed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]
# intersect(ray_index (K,), prim_index (K,)) -> (t, u, v), each (K,); t = inf on a miss
PairIntersector = Callable[[NDArray[np.intp], NDArray[np.intp]], tuple[Array, Array, Array]]


@dataclass
class BVH:
    bounds_min: NDArray  # (K, 3)
    bounds_max: NDArray  # (K, 3)
    left: NDArray[np.int32]   # (K,) first child of an interior node, -1 for a leaf
    first: NDArray[np.int32]  # (K,) first primitive slot of a leaf
    count: NDArray[np.int32]  # (K,) primitives in a leaf, 0 for interior nodes
    order: NDArray[np.int64]  # (P,) primitive indices in leaf order
    method: str = "sah"
    leaf_size: int = 4


@dataclass
class TraversalStats:
    """Per-ray work: nodes whose box was tested, primitives whose intersection was tested."""
    nodes_visited: NDArray[np.int64]
    prims_tested: NDArray[np.int64]


def build_bvh(prim_min: Array, prim_max: Array, method: str = "sah", leaf_size: int = 4,
              bins: int = 16) -> BVH:
    """Build over primitives given by their boxes ``(P, 3)``. ``method``: ``"median"``
    (split the widest centroid axis at the median) or ``"sah"`` (binned surface area
    heuristic). All-equal centroids, duplicates, one or zero primitives all build."""
    raise NotImplementedError


def sah_cost(bvh: BVH, traversal_cost: float = 1.0, intersect_cost: float = 1.0) -> float:
    """Expected cost of a random ray hitting the root box, by the surface area heuristic."""
    raise NotImplementedError


def closest_hit(bvh: BVH, origins: Array, directions: Array, intersect: PairIntersector,
                t_min: float = 0.0, t_max: float | Array = np.inf
                ) -> tuple[Array, NDArray[np.intp], Array, Array, TraversalStats]:
    """Nearest hit for every ray: ``(t, prim, u, v, stats)``; ``prim = -1`` on a miss."""
    raise NotImplementedError


def any_hit(bvh: BVH, origins: Array, directions: Array, intersect: PairIntersector,
            t_min: float = 0.0, t_max: float | Array = np.inf) -> tuple[NDArray[np.bool_], TraversalStats]:
    """Is anything hit in ``(t_min, t_max)``? For shadow rays: each ray stops at its first hit."""
    raise NotImplementedError
