"""Scenes: spheres, meshes, materials, lights, camera, sky and render settings, read from JSON.

The file format (``assets/scenes/*.json``)::

    {
      "description": "free text (optional)",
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
      "render": {"width": 400, "height": 300, "spp": 1, "pattern": "grid", "seed": 0,
                 "max_depth": 4, "shading": "article" | "phong", "offset": "fixed" | "robust",
                 "offset_eps": 0.001, "t_min": 0.001, "fresnel": "exact" | "schlick",
                 "cutoff": true, "skip_back_lights": true}
    }

``cutoff`` and ``skip_back_lights`` switch the renderer's two shortcuts (both on by default;
false traces the full computation, see :func:`solutions.render.render`): the weight cutoff
changes no pixel by half an 8-bit level or more, skipping lights behind the surface changes
nothing (it applies in "phong" shading only).

Only ``camera`` is required. A sphere or mesh without ``material`` gets the first material
(or a grey default when there are none). In a ``make`` mesh every key other than the
transform keys is a parameter of :func:`solutions.mesh.make_mesh`.

Every error names the file and the key path, e.g. ``article.json: spheres[2].radius: must be > 0``.
"""
from __future__ import annotations

import difflib
import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .camera import SAMPLING_PATTERNS, Camera, from_basis, look_at
from .mesh import Mesh, load_mesh, make_mesh, transform


class SceneError(ValueError):
    """A scene file that cannot be used; the message names the file and the key path."""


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


SHADING_MODES = ("article", "phong")
OFFSET_MODES = ("fixed", "robust")
FRESNEL_MODES = ("exact", "schlick")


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
    fresnel: str = "exact"   # or "schlick" (the corrected form, solutions.optics.schlick)
    cutoff: bool = True      # stop paths whose weight cannot change an 8-bit pixel (< 0.5/255 per sample)
    skip_back_lights: bool = True   # no shadow rays toward lights behind the surface ("phong" only)


@dataclass(eq=False)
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
    material_names: list[str] = field(default_factory=list)
    source: str = "<scene>"
    # Work the renderer keeps between renders of this scene (mesh intersectors and BVHs).
    cache: dict = field(default_factory=dict, repr=False)


# --- checked reading of decoded JSON --------------------------------------------------------

class _Reader:
    """Typed access to decoded JSON with errors that name the source file and the key path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, message: str):
        raise SceneError(f"{self.source}: {path}: {message}" if path else f"{self.source}: {message}")

    def obj(self, value, path: str, allowed: tuple[str, ...] | None = None) -> dict:
        if not isinstance(value, dict):
            self.fail(path, f"expected an object {{...}}, got {_kind(value)}")
        if allowed is not None:
            for key in value:
                if key not in allowed:
                    hint = difflib.get_close_matches(key, allowed, n=1)
                    extra = f" (did you mean {hint[0]!r}?)" if hint else f"; allowed: {', '.join(allowed)}"
                    self.fail(_join(path, key), f"unknown key{extra}")
        return value

    def number(self, value, path: str, *, minimum: float | None = None, exclusive: bool = False,
               maximum: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"expected a number, got {_kind(value)}")
        if not math.isfinite(value):
            self.fail(path, f"must be a finite number, got {value}")
        if minimum is not None and (value <= minimum if exclusive else value < minimum):
            self.fail(path, f"must be {'>' if exclusive else '>='} {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            self.fail(path, f"must be <= {maximum:g}, got {value:g}")
        return float(value)

    def integer(self, value, path: str, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not (isinstance(value, int) or
                                           (isinstance(value, float) and value.is_integer())):
            self.fail(path, f"expected an integer, got {_kind(value)} {value!r}"[:200])
        if minimum is not None and value < minimum:
            self.fail(path, f"must be >= {minimum}, got {int(value)}")
        return int(value)

    def vec3(self, value, path: str, minimum: float | None = None) -> NDArray[np.float64]:
        if not isinstance(value, list) or len(value) != 3:
            got = f"a list of {len(value)}" if isinstance(value, list) else _kind(value)
            self.fail(path, f"expected a list of 3 numbers, got {got}")
        return np.array([self.number(v, f"{path}[{i}]", minimum=minimum) for i, v in enumerate(value)])

    def choice(self, value, path: str, options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            self.fail(path, f"must be one of {', '.join(map(repr, options))}, got {value!r}")
        return value

    def boolean(self, value, path: str) -> bool:
        if not isinstance(value, bool):
            self.fail(path, f"expected true or false, got {_kind(value)}")
        return value

    def array(self, value, path: str) -> list:
        if not isinstance(value, list):
            self.fail(path, f"expected a list [...], got {_kind(value)}")
        return value


def _kind(value) -> str:
    if value is None:
        return "null"
    return {bool: "a boolean", str: "a string", list: "a list", dict: "an object",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


TOP_KEYS = ("description", "camera", "materials", "spheres", "meshes", "lights", "sky", "render")
CAMERA_BASIS = ("position", "forward", "right", "up", "tan_half_fov", "aspect")
CAMERA_LOOK_AT = ("position", "look_at", "up", "vfov_deg", "aspect")
MATERIAL_KEYS = ("albedo", "ka", "kd", "ks", "shininess", "reflectivity", "transparency", "ior")
MESH_TRANSFORM_KEYS = ("material", "scale", "rotate_deg", "translate", "smooth")
DEFAULT_MATERIAL = Material(albedo=np.array([0.7, 0.7, 0.7]))


def _camera(r: _Reader, c) -> Camera:
    c = r.obj(c, "camera")
    if "look_at" in c:
        r.obj(c, "camera", CAMERA_LOOK_AT)
        if "position" not in c:
            r.fail("camera.position", "missing (required)")
        kw = {"aspect": r.number(c["aspect"], "camera.aspect", minimum=0, exclusive=True)} if "aspect" in c else {}
        vfov = r.number(c.get("vfov_deg", 60.0), "camera.vfov_deg", minimum=0, exclusive=True, maximum=179.999)
        position, target = r.vec3(c["position"], "camera.position"), r.vec3(c["look_at"], "camera.look_at")
        up = r.vec3(c.get("up", [0, 1, 0]), "camera.up")
        try:
            return look_at(position, target, up, vfov, **kw)
        except ValueError as exc:
            r.fail("camera", str(exc))
    r.obj(c, "camera", CAMERA_BASIS)
    for key in CAMERA_BASIS[:5]:
        if key not in c:
            r.fail(_join("camera", key), "missing (a camera needs position, forward, right, up, "
                   "tan_half_fov; or position, look_at)")
    vecs = {k: r.vec3(c[k], f"camera.{k}") for k in CAMERA_BASIS[:4]}
    tan = r.number(c["tan_half_fov"], "camera.tan_half_fov", minimum=0, exclusive=True)
    aspect = r.number(c["aspect"], "camera.aspect", minimum=0, exclusive=True) if "aspect" in c else None
    for k in ("forward", "right", "up"):
        if not np.any(vecs[k]):
            r.fail(f"camera.{k}", "must not be the zero vector")
    return from_basis(vecs["position"], vecs["forward"], vecs["right"], vecs["up"], tan, aspect)


def _material(r: _Reader, m, path: str) -> Material:
    m = r.obj(m, path, MATERIAL_KEYS)
    if "albedo" not in m:
        r.fail(_join(path, "albedo"), "missing (required)")
    kw = {"albedo": r.vec3(m["albedo"], _join(path, "albedo"), minimum=0)}
    for key in ("ka", "kd", "ks", "shininess"):
        if key in m:
            kw[key] = r.number(m[key], _join(path, key), minimum=0)
    for key in ("reflectivity", "transparency"):
        if key in m:
            kw[key] = r.number(m[key], _join(path, key), minimum=0, maximum=1)
    if "ior" in m:
        kw["ior"] = r.number(m["ior"], _join(path, "ior"), minimum=0, exclusive=True)
    return Material(**kw)


def _settings(r: _Reader, s) -> RenderSettings:
    names = tuple(f.name for f in fields(RenderSettings))
    s = r.obj(s, "render", names)
    kw = {}
    for key in ("width", "height", "spp", "max_depth", "seed"):
        if key in s:
            kw[key] = r.integer(s[key], f"render.{key}", minimum=0 if key in ("max_depth", "seed") else 1)
    choices = {"pattern": SAMPLING_PATTERNS, "shading": SHADING_MODES,
               "offset": OFFSET_MODES, "fresnel": FRESNEL_MODES}
    for key, options in choices.items():
        if key in s:
            kw[key] = r.choice(s[key], f"render.{key}", options)
    if "offset_eps" in s:
        kw["offset_eps"] = r.number(s["offset_eps"], "render.offset_eps", minimum=0, exclusive=True)
    if "t_min" in s:
        kw["t_min"] = r.number(s["t_min"], "render.t_min", minimum=0)
    for key in ("cutoff", "skip_back_lights"):
        if key in s:
            kw[key] = r.boolean(s[key], f"render.{key}")
    settings = RenderSettings(**kw)
    if settings.pattern != "random" and round(math.sqrt(settings.spp)) ** 2 != settings.spp:
        r.fail("render.spp", f"pattern {settings.pattern!r} needs a square number of samples, got {settings.spp}")
    return settings


def _mesh(r: _Reader, m, path: str, base_dir: Path, material_index) -> MeshObject:
    m = r.obj(m, path)
    has_file, has_make = "file" in m, "make" in m
    if has_file == has_make:
        r.fail(path, "needs exactly one of 'file' or 'make'")
    if has_file:
        r.obj(m, path, ("file",) + MESH_TRANSFORM_KEYS)
        name = m["file"]
        if not isinstance(name, str) or not name:
            r.fail(_join(path, "file"), f"expected a file name, got {_kind(name)}")
        file = Path(name) if Path(name).is_absolute() else base_dir / name
        if not file.is_file():
            r.fail(_join(path, "file"), f"no such mesh file {name!r} (looked in {file.parent})")
        try:
            mesh = load_mesh(str(file))
        except ValueError as exc:
            r.fail(_join(path, "file"), f"cannot use mesh: {exc}")
    else:
        kind = m["make"]
        if not isinstance(kind, str):
            r.fail(_join(path, "make"), f"expected a mesh kind (string), got {_kind(kind)}")
        params = {k: v for k, v in m.items() if k not in ("make",) + MESH_TRANSFORM_KEYS}
        for k, v in params.items():
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            ok = ok or (isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                   and math.isfinite(x) for x in v))
            if not ok:
                r.fail(_join(path, k), f"expected a finite number or list of numbers, got {_kind(v)}")
        try:
            mesh = make_mesh(kind, **params)
        except (ValueError, TypeError) as exc:
            r.fail(path, str(exc))
    scale = m.get("scale", 1.0)
    if isinstance(scale, list):
        scale = r.vec3(scale, _join(path, "scale"))
    else:
        scale = r.number(scale, _join(path, "scale"))
    if np.any(np.asarray(scale) == 0):
        r.fail(_join(path, "scale"), "must not be zero")
    rotate = r.vec3(m.get("rotate_deg", [0, 0, 0]), _join(path, "rotate_deg"))
    translate = r.vec3(m.get("translate", [0, 0, 0]), _join(path, "translate"))
    mesh = transform(mesh, scale=scale, translate=translate, rotate_deg=rotate)
    if len(mesh.faces) == 0:
        r.fail(path, "mesh has no triangles")
    smooth = r.boolean(m.get("smooth", False), _join(path, "smooth"))
    return MeshObject(mesh, material_index(m, path), smooth)


def parse_scene(data: dict, source: str = "<scene>", base_dir: str = ".") -> Scene:
    """Build a :class:`Scene` from the decoded JSON; ``ValueError`` naming ``source`` and the key on bad input."""
    r = _Reader(source)
    data = r.obj(data, "", TOP_KEYS)
    if "camera" not in data:
        r.fail("camera", "missing (required)")
    camera = _camera(r, data["camera"])

    raw_materials = r.obj(data.get("materials", {}), "materials")
    names = list(raw_materials)
    materials = [_material(r, raw_materials[n], f"materials.{n}") for n in names]

    def material_index(item: dict, path: str) -> int:
        if "material" not in item:
            if not materials:
                materials.append(DEFAULT_MATERIAL)
                names.append("default")
            return 0
        name = item["material"]
        if not isinstance(name, str):
            r.fail(_join(path, "material"), f"expected a material name, got {_kind(name)}")
        if name not in raw_materials:
            hint = difflib.get_close_matches(name, list(raw_materials), n=1)
            known = f" (did you mean {hint[0]!r}?)" if hint else f"; defined: {', '.join(raw_materials) or 'none'}"
            r.fail(_join(path, "material"), f"unknown material {name!r}{known}")
        return names.index(name)

    centers, radii, sphere_mats = [], [], []
    for i, s in enumerate(r.array(data.get("spheres", []), "spheres")):
        path = f"spheres[{i}]"
        s = r.obj(s, path, ("center", "radius", "material"))
        for key in ("center", "radius"):
            if key not in s:
                r.fail(_join(path, key), "missing (required)")
        centers.append(r.vec3(s["center"], f"{path}.center"))
        radii.append(r.number(s["radius"], f"{path}.radius", minimum=0, exclusive=True))
        sphere_mats.append(material_index(s, path))

    meshes = [_mesh(r, m, f"meshes[{i}]", Path(base_dir), material_index)
              for i, m in enumerate(r.array(data.get("meshes", []), "meshes"))]

    lights = []
    for i, li in enumerate(r.array(data.get("lights", []), "lights")):
        path = f"lights[{i}]"
        li = r.obj(li, path, ("position", "colour"))
        if "position" not in li:
            r.fail(f"{path}.position", "missing (required)")
        lights.append(Light(r.vec3(li["position"], f"{path}.position"),
                            r.vec3(li.get("colour", [1, 1, 1]), f"{path}.colour", minimum=0)))

    sky = r.vec3(data.get("sky", [0, 0, 0]), "sky", minimum=0)
    settings = _settings(r, data.get("render", {}))
    return Scene(camera=camera, materials=materials,
                 sphere_centers=np.array(centers, dtype=np.float64).reshape(-1, 3),
                 sphere_radii=np.array(radii, dtype=np.float64),
                 sphere_materials=np.array(sphere_mats, dtype=np.int64),
                 meshes=meshes, lights=lights, sky=sky, settings=settings,
                 material_names=names, source=source)


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file; relative mesh paths are resolved against the file's folder."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read ({exc})") from None
    try:
        data = json.loads(text, parse_constant=lambda name: float(name))
    except json.JSONDecodeError as exc:
        raise SceneError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise SceneError(f"{path}: nested too deeply to be a scene") from None
    return parse_scene(data, source=str(path), base_dir=str(p.resolve().parent))
