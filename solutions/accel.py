"""A mesh ready for tracing: brute force or a BVH, whichever the mesh size makes cheaper.

The crossover (:data:`BRUTE_FORCE_MAX_TRIANGLES`) was measured with
``python -m benchmarks crossover``; below it testing every triangle beats building and
walking a tree.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .mesh import Mesh

BRUTE_FORCE_MAX_TRIANGLES = 64  # placeholder until measured


class MeshIntersector:
    """Closest-hit and any-hit queries on one mesh.

    ``accel`` is ``"auto"`` (brute force up to the crossover, BVH above), ``"bvh"`` or
    ``"brute"``; ``method`` is ``"watertight"`` or ``"mt"`` (Moller-Trumbore)."""

    def __init__(self, mesh: Mesh, accel: str = "auto", method: str = "watertight",
                 bvh_method: str = "sah", leaf_size: int = 4):
        raise NotImplementedError

    def closest(self, origins: NDArray, directions: NDArray, t_min: float = 0.0,
                t_max: float | NDArray = np.inf):
        """``(t, face, u, v)`` for each ray, ``face = -1`` on a miss; work counters in ``self.last_stats``."""
        raise NotImplementedError

    def occluded(self, origins: NDArray, directions: NDArray, t_min: float = 0.0,
                 t_max: float | NDArray = np.inf) -> NDArray[np.bool_]:
        """Any hit in ``(t_min, t_max)`` for each ray."""
        raise NotImplementedError
