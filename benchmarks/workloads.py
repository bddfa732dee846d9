"""Deterministic inputs: benchmark meshes at a target size, cameras that frame them, rays."""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solutions.camera import look_at, primary_rays
from solutions.mesh import Mesh

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SOURCE = "bumpy_sphere"


@dataclass(frozen=True)
class Scale:
    """How big a run is: ``--quick`` for CI, full for the committed report."""
    quick: bool
    runs: int

    @property
    def heavy_runs(self) -> int:
        """Runs for things that take seconds (1M-triangle builds, brute force)."""
        return 1 if self.quick else max(1, min(3, self.runs))

    @property
    def mesh_faces(self) -> tuple[int, ...]:
        return (5_000, 20_000) if self.quick else (260_000, 1_000_000)

    @property
    def image_size(self) -> int:
        return 96 if self.quick else 512


def subdivisions_for(base_faces: int, target: int) -> int:
    """How many 1-to-4 subdivisions bring ``base_faces`` closest to ``target`` (in log)."""
    return max(0, int(round(np.log(target / base_faces) / np.log(4))))


def _subdivide(vertices: np.ndarray, faces: np.ndarray, target: int) -> Mesh:
    import trimesh
    for _ in range(subdivisions_for(len(faces), target)):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return Mesh(np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64))


def base_mesh(source: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a mesh file, before subdivision."""
    import trimesh
    tm = trimesh.load(source, force="mesh", process=True)
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)


@functools.lru_cache(maxsize=4)
def benchmark_mesh(source: str, faces: int) -> Mesh:
    """About ``faces`` triangles: the project's bumpy sphere made at that size, or a mesh
    file subdivided (1 to 4) to the nearest power-of-4 multiple of its size."""
    if source == DEFAULT_SOURCE:
        from solutions.mesh import make_mesh
        return make_mesh(DEFAULT_SOURCE, faces=faces)
    return _subdivide(*base_mesh(source), faces)


def label(source: str) -> str:
    return "bumpy sphere" if source == DEFAULT_SOURCE else Path(source).stem


def bounds(mesh: Mesh) -> tuple[np.ndarray, float]:
    """Centre and radius of the mesh's bounding box."""
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    return (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)


def framing_camera(mesh: Mesh, vfov_deg: float = 40.0):
    """A camera looking at the mesh from the front-right-above so it fills most of the frame."""
    centre, radius = bounds(mesh)
    view = np.array([0.35, 0.3, 1.0]) / np.linalg.norm([0.35, 0.3, 1.0])
    distance = 0.75 * radius / np.tan(np.radians(vfov_deg) / 2)
    return look_at(centre + distance * view, centre, (0, 1, 0), vfov_deg)


def mesh_rays(mesh: Mesh, size: int) -> tuple[np.ndarray, np.ndarray]:
    """``size`` x ``size`` primary rays (float64) through pixel centres, framing ``mesh``."""
    return primary_rays(framing_camera(mesh), size, size)


def light_position(mesh: Mesh) -> np.ndarray:
    centre, radius = bounds(mesh)
    return centre + radius * np.array([2.0, 4.0, 3.0])


def growth_sizes(quick: bool) -> list[int]:
    """Icosphere frequencies ``n`` for the cost-growth sweep: ``20 n^2`` triangles, 20 to 1.3M."""
    return [1, 2, 3, 4, 6, 8, 12, 16, 32] + ([] if quick else [64, 128, 256])
