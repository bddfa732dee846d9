"""Triangle meshes: loading through trimesh, and meshes the project makes itself.

A :class:`Mesh` is plain arrays, so every later stage (intersection, BVH, shading) works on
numpy data and never needs trimesh at trace time.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass
class Mesh:
    """``vertices`` (V, 3) float64, ``faces`` (F, 3) int64 indices into them, and optional
    per-vertex unit ``vertex_normals`` (V, 3) for smooth shading."""
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    vertex_normals: NDArray[np.float64] | None = None

    def triangles(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(v0, v1, v2)``, each (F, 3): the corners of every face."""
        raise NotImplementedError


def load_mesh(path: str) -> Mesh:
    """Load OBJ, PLY, STL, GLB ... through trimesh (scenes are concatenated into one mesh).
    Raises ``ValueError`` naming the file if it cannot be read or has no triangles."""
    raise NotImplementedError


def from_trimesh(tm) -> Mesh:
    """Convert a ``trimesh.Trimesh``."""
    raise NotImplementedError


def make_mesh(kind: str, **params) -> Mesh:
    """A deterministic mesh made by the project: ``icosphere`` (subdivisions, radius),
    ``box`` (extents), ``torus``, ``cylinder``, ``terrain`` (n, seed), ``bumpy_sphere`` ...
    Closed ones are watertight (every edge shared by exactly two faces)."""
    raise NotImplementedError


def transform(mesh: Mesh, scale: float | NDArray = 1.0, translate: NDArray = (0, 0, 0),
              rotate_deg: NDArray = (0, 0, 0)) -> Mesh:
    """A new mesh scaled, then rotated (XYZ Euler degrees), then translated."""
    raise NotImplementedError
