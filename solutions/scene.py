"""Scenes: spheres, meshes, materials, lights, camera, sky and render settings, read from JSON.

The file format (``assets/scenes/*.json``)::

    {
      "camera":  {"position": [0, 1, 1], "forward": [0, -0.1, -1], "right": [1, 0, 0],
                  "up": [0, 1, 0], "tan_half_fov": 1.0}
                 or {"position": ..., "look_at": ..., "up": ..., "vfov_deg": 60},
      "materials": {"red": {"albedo": [0.9, 0.2, 0.2], "ka": 0.05, "kd": 0.7, "ks": 0.4,
                            "shininess": 40, "reflectivity": 0.3,
                            "transparency": 0.0, "ior": 1.5}},
      "spheres": [{"center": [0, 0, -5], "radius": 1, "material": "red"}],
      "meshes":  [{"file": "relative/path.obj"} or {"make": "icosphere", "subdivisions": 3},
                  with optional "scale", "rotate_deg", "translate", "smooth", "material"],
      "lights":  [{"position": [5, 8, -2], "colour": [1, 0.95, 0.85]}],
      "sky": [0.05, 0.08, 0.13],
      "render": {"width": 400, "height": 300, "spp": 1, "pattern": "grid", "max_depth": 4,
                 "shading": "article" | "phong", "offset": "fixed" | "robust",
                 "offset_eps": 0.001, "t_min": 0.001}
    }

Every error names the file and the key path, e.g. ``article.json: spheres[2].radius: must be > 0``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .camera import Camera
from .mesh import Mesh


@dataclass
class Material:
    albedo: NDArray[np.float64]
    ka: float = 0.05
    kd: float = 0.7
    ks: float = 0.3
    shininess: float = 32.0
    reflectivity: float = 0.0
    transparency: float = 0.0
    ior: float = 1.5


@dataclass
class Light:
    position: NDArray[np.float64]
    colour: NDArray[np.float64]


@dataclass
class MeshObject:
    mesh: Mesh
    material: int
    smooth: bool = False


@dataclass
class RenderSettings:
    width: int = 400
    height: int = 300
    spp: int = 1
    pattern: str = "grid"
    seed: int = 0
    max_depth: int = 4
    shading: str = "phong"   # "article": the article's formulas exactly; "phong": clamped, skips lights behind
    offset: str = "robust"   # "fixed": the article's 0.001 along the normal
    offset_eps: float = 1e-3
    t_min: float = 0.0


@dataclass
class Scene:
    camera: Camera
    materials: list[Material]
    sphere_centers: NDArray[np.float64]        # (S, 3)
    sphere_radii: NDArray[np.float64]          # (S,)
    sphere_materials: NDArray[np.int64]        # (S,) indices into materials
    meshes: list[MeshObject] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    sky: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    settings: RenderSettings = field(default_factory=RenderSettings)


def parse_scene(data: dict, source: str = "<scene>", base_dir: str = ".") -> Scene:
    """Build a :class:`Scene` from the decoded JSON; ``ValueError`` naming ``source`` and the key on bad input."""
    raise NotImplementedError


def load_scene(path: str) -> Scene:
    """Read a scene file; relative mesh paths are resolved against the file's folder."""
    raise NotImplementedError
