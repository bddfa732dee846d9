"""Triangle meshes: loading through trimesh, and meshes the project makes itself.

A :class:`Mesh` is plain arrays, so every later stage (intersection, BVH, shading) works on
numpy data and never needs trimesh at trace time. Every mesh made or loaded here carries
area-weighted vertex normals for smooth shading.

Conventions of :func:`make_mesh`: y is up, closed meshes are centred on the origin with
outward (counter-clockwise seen from outside) winding, and shared vertices are stored once, so
every edge of a closed mesh is used by exactly two faces (watertight).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .validate import as_vectors


def _read_only(name: str, a, dtype, shape: str) -> NDArray:
    """``a`` as a read-only contiguous (N, 3) copy of ``dtype``; errors name ``name``."""
    raw = as_vectors(name, a)                 # numbers, last axis 3, finite
    if raw.ndim != 2:
        raise ValueError(f"{name}: expected shape {shape}, got {raw.shape}")
    if np.dtype(dtype).kind == "i" and not np.all(raw == np.round(raw)):
        raise ValueError(f"{name}: indices must be whole numbers")
    out = np.array(raw, dtype=dtype, order="C")   # a copy: the mesh owns its arrays
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Mesh:
    """``vertices`` (V, 3) float64, ``faces`` (F, 3) int64 indices into them, and optional
    per-vertex unit ``vertex_normals`` (V, 3) for smooth shading.

    Immutable: the arrays are read-only copies, so what was built from a mesh (a BVH, the
    renderer's cache) can never go stale. Make a new mesh instead (e.g. :func:`transform`)."""
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    vertex_normals: NDArray[np.float64] | None = None

    def __post_init__(self):
        vertices = _read_only("vertices", self.vertices, np.float64, "(V, 3)")
        faces = _read_only("faces", self.faces, np.int64, "(F, 3)")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"faces: indices must be in [0, {len(vertices)})")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        if self.vertex_normals is not None:
            normals = _read_only("vertex_normals", self.vertex_normals, np.float64, "(V, 3)")
            if normals.shape != vertices.shape:
                raise ValueError(f"vertex_normals: expected shape {vertices.shape}, got {normals.shape}")
            object.__setattr__(self, "vertex_normals", normals)

    def triangles(self) -> tuple[NDArray, NDArray, NDArray]:
        """``(v0, v1, v2)``, each (F, 3): the corners of every face."""
        return self.vertices[self.faces[:, 0]], self.vertices[self.faces[:, 1]], self.vertices[self.faces[:, 2]]

    def __len__(self) -> int:
        return len(self.faces)


def vertex_normals(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Area-weighted vertex normals (V, 3): the sum of ``(v1 - v0) x (v2 - v0)`` (twice the
    area times the unit normal) over the faces around each vertex, normalised. Vertices used
    by no face, or whose faces cancel, get a zero normal."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(v1 - v0, v2 - v0)
    acc = np.zeros_like(vertices)
    for k in range(3):
        for axis in range(3):
            acc[:, axis] += np.bincount(faces[:, k], weights=n[:, axis], minlength=len(vertices))
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return acc / np.where(length > 0, length, 1)


def _with_normals(vertices: NDArray, faces: NDArray) -> Mesh:
    return Mesh(vertices, faces, vertex_normals(vertices, faces))


# --- loading -------------------------------------------------------------------------------

def from_trimesh(tm) -> Mesh:
    """Convert a ``trimesh.Trimesh`` (its own normals are ignored: area-weighted ones are computed)."""
    import trimesh

    if not isinstance(tm, trimesh.Trimesh):
        raise TypeError(f"from_trimesh: expected a trimesh.Trimesh, got {type(tm).__name__}")
    return _with_normals(np.array(tm.vertices, dtype=np.float64), np.array(tm.faces, dtype=np.int64))


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Load OBJ, PLY, STL, GLB ... through trimesh (scenes are concatenated into one mesh, with
    their node transforms applied; duplicate vertices are merged, so a closed STL stays closed).
    Raises ``ValueError`` naming the file if it cannot be read or has no triangles."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such mesh file")
    try:
        loaded = trimesh.load(str(path), process=True)
    except Exception as exc:  # trimesh raises many kinds of errors for bad files
        raise ValueError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        loaded = trimesh.util.concatenate(parts) if parts else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{path}: no triangles in the file")
    return from_trimesh(loaded)


# --- meshes made here ----------------------------------------------------------------------

def _icosahedron() -> tuple[NDArray, NDArray]:
    p = (1 + 5 ** 0.5) / 2
    verts = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0],
                      [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
                      [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], dtype=np.float64)
    faces = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
                      [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
                      [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                      [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    return verts / np.linalg.norm(verts, axis=1, keepdims=True), faces


def _geodesic_sphere(frequency: int) -> tuple[NDArray, NDArray]:
    """Unit sphere: every icosahedron face cut into ``frequency**2`` triangles, projected.
    Points are merged by an exact integer key (which icosahedron corners, which weights), so
    points on shared edges are stored once and the mesh is watertight."""
    n = int(frequency)
    ico_v, ico_f = _icosahedron()
    i, j = np.nonzero(np.add.outer(np.arange(n + 1), np.arange(n + 1)) <= n)  # local grid points
    local = -np.ones((n + 1, n + 1), dtype=np.int64)
    local[i, j] = np.arange(len(i))
    a, b = np.nonzero(np.add.outer(np.arange(n), np.arange(n)) <= n - 1)        # up triangles
    up = np.stack([local[a, b], local[a + 1, b], local[a, b + 1]], axis=1)
    a, b = np.nonzero(np.add.outer(np.arange(n), np.arange(n)) <= n - 2)        # down triangles
    down = np.stack([local[a + 1, b], local[a + 1, b + 1], local[a, b + 1]], axis=1)
    tri_local = np.concatenate([up, down])

    weights = np.stack([n - i - j, i, j], axis=1)                               # (P, 3)
    corner = np.broadcast_to(ico_f[:, None, :], (len(ico_f), len(i), 3))        # (20, P, 3)
    w = np.broadcast_to(weights[None], corner.shape)
    corner = np.where(w > 0, corner, 12)                                         # 12: unused
    order = np.argsort(corner, axis=-1, kind="stable")
    corner = np.take_along_axis(corner, order, -1).reshape(-1, 3)
    w = np.take_along_axis(w, order, -1).reshape(-1, 3)
    key = ((corner[:, 0] * 13 + corner[:, 1]) * 13 + corner[:, 2]) * (n + 1) ** 2 \
        + w[:, 0] * (n + 1) + w[:, 1]
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    c, wf = corner[first], w[first].astype(np.float64)
    ext = np.vstack([ico_v, np.zeros(3)])
    pos = (wf[:, :1] * ext[c[:, 0]] + wf[:, 1:2] * ext[c[:, 1]] + wf[:, 2:] * ext[c[:, 2]])
    pos /= np.linalg.norm(pos, axis=1, keepdims=True)
    faces = inverse.reshape(len(ico_f), len(i))[:, tri_local].reshape(-1, 3)
    return pos, faces


def _icosphere(subdivisions: int = 2, radius: float = 1.0, frequency: int | None = None) -> Mesh:
    n = 2 ** int(subdivisions) if frequency is None else int(frequency)
    if n < 1:
        raise ValueError("make_mesh('icosphere'): need subdivisions >= 0 or frequency >= 1")
    v, f = _geodesic_sphere(n)
    return _with_normals(v * float(radius), f)


def _bumpy_sphere(faces: int | None = None, subdivisions: int = 3, radius: float = 1.0,
                  amplitude: float = 0.15, waves: int = 12, sharpness: float = 4.0,
                  seed: int = 0) -> Mesh:
    """Icosphere (``20 n^2`` faces, n chosen so the count is nearest ``faces``) displaced
    radially by a seeded sum of ``waves`` smooth bumps; the radius stays in
    ``radius * (1 +- amplitude)``."""
    if faces is not None:
        n = max(1, int(round((float(faces) / 20) ** 0.5)))
    else:
        n = 2 ** int(subdivisions)
    v, f = _geodesic_sphere(n)
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(int(waves), 3))
    k *= float(sharpness) / np.linalg.norm(k, axis=1, keepdims=True) * rng.uniform(0.5, 1.5, (len(k), 1))
    phase = rng.uniform(0, 2 * np.pi, len(k))
    noise = np.sin(v @ k.T + phase).sum(axis=1) / max(len(k), 1)    # in [-1, 1]
    if not 0 <= amplitude < 1:
        raise ValueError("make_mesh('bumpy_sphere'): amplitude must be in [0, 1)")
    v = v * (float(radius) * (1 + float(amplitude) * noise))[:, None]
    return _with_normals(v, f)


def _box(extents=(1.0, 1.0, 1.0), segments: int = 1) -> Mesh:
    """Axis-aligned box centred on the origin, each side a ``segments x segments`` grid of quads
    split in two; grid points are merged by their integer lattice coordinates."""
    n = int(segments)
    if n < 1:
        raise ValueError("make_mesh('box'): segments must be >= 1")
    ext = np.broadcast_to(np.asarray(extents, dtype=np.float64), (3,))
    if not np.all(ext > 0):
        raise ValueError("make_mesh('box'): extents must be > 0")
    a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b = a.ravel(), b.ravel()
    quads = []
    for axis in range(3):
        u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3           # u x v = +axis
        for side, (ua, va) in ((n, (u_ax, v_ax)), (0, (v_ax, u_ax))):
            corners = []
            for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.zeros((len(a), 3), dtype=np.int64)
                p[:, axis] = side
                p[:, ua], p[:, va] = a + du, b + dv
                corners.append(p)
            quads.append(np.stack(corners, axis=1))
    quads = np.concatenate(quads)                              # (6 n^2, 4, 3) lattice points
    key = (quads[..., 0] * (n + 1) + quads[..., 1]) * (n + 1) + quads[..., 2]
    uniq, inverse = np.unique(key.ravel(), return_inverse=True)
    q = inverse.reshape(-1, 4)
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    lattice = np.stack([uniq // (n + 1) ** 2, uniq // (n + 1) % (n + 1), uniq % (n + 1)], axis=1)
    vertices = (lattice / n - 0.5) * ext
    return _with_normals(vertices, faces)


def _torus(major_radius: float = 1.0, minor_radius: float = 0.3, major_segments: int = 32,
           minor_segments: int = 16) -> Mesh:
    """Torus around the y axis; the tube is a ``minor_segments``-gon swept in ``major_segments`` steps."""
    R, r, m, k = float(major_radius), float(minor_radius), int(major_segments), int(minor_segments)
    if not (0 < r < R) or m < 3 or k < 3:
        raise ValueError("make_mesh('torus'): need 0 < minor_radius < major_radius and >= 3 segments")
    phi = 2 * np.pi * np.arange(m) / m
    theta = 2 * np.pi * np.arange(k) / k
    ring = R + r * np.cos(theta)
    vertices = np.stack([np.cos(phi)[:, None] * ring, np.broadcast_to(r * np.sin(theta), (m, k)),
                         -np.sin(phi)[:, None] * ring], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(m), np.arange(k), indexing="ij")
    i, j = i.ravel(), j.ravel()
    p00, p10 = i * k + j, (i + 1) % m * k + j
    p01, p11 = i * k + (j + 1) % k, (i + 1) % m * k + (j + 1) % k
    faces = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    return _with_normals(vertices, faces)


def _cylinder(radius: float = 1.0, height: float = 2.0, segments: int = 32) -> Mesh:
    """Closed cylinder along y, centred on the origin, caps fanned around a centre vertex."""
    r, h, m = float(radius), float(height), int(segments)
    if r <= 0 or h <= 0 or m < 3:
        raise ValueError("make_mesh('cylinder'): need radius > 0, height > 0, segments >= 3")
    phi = 2 * np.pi * np.arange(m) / m
    ring = np.stack([r * np.cos(phi), np.zeros(m), -r * np.sin(phi)], axis=1)
    bottom, top = ring + [0, -h / 2, 0], ring + [0, h / 2, 0]
    vertices = np.vstack([bottom, top, [[0, -h / 2, 0], [0, h / 2, 0]]])
    i = np.arange(m)
    j = (i + 1) % m
    cb, ct = 2 * m, 2 * m + 1
    faces = np.concatenate([np.stack([i, j, m + j], 1), np.stack([i, m + j, m + i], 1),
                            np.stack([m + i, m + j, np.full(m, ct)], 1),
                            np.stack([j, i, np.full(m, cb)], 1)])
    return _with_normals(vertices, faces)


def _terrain(n: int = 64, size: float = 2.0, height: float = 0.3, octaves: int = 4,
             seed: int = 0) -> Mesh:
    """Open heightfield over ``[-size/2, size/2]^2`` in x-z, heights in y from seeded value
    noise (``octaves`` layers of bilinearly interpolated random lattices); ``2 n^2`` faces,
    normals up."""
    n = int(n)
    if n < 1:
        raise ValueError("make_mesh('terrain'): n must be >= 1")
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, n + 1)
    y = np.zeros((n + 1, n + 1))
    for o in range(int(octaves)):
        cells = 2 ** (o + 1)
        lattice = rng.uniform(-1, 1, (cells + 1, cells + 1))
        g = s * cells
        i0 = np.minimum(g.astype(np.int64), cells - 1)
        f = g - i0
        f = f * f * (3 - 2 * f)
        rows = lattice[i0] * (1 - f)[:, None] + lattice[i0 + 1] * f[:, None]
        y += (rows[:, i0] * (1 - f) + rows[:, i0 + 1] * f) / 2 ** o
    x, z = np.meshgrid((s - 0.5) * size, (s - 0.5) * size, indexing="ij")
    vertices = np.stack([x, y * float(height) / 2, z], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    p00 = (i * (n + 1) + j).ravel()
    p10, p01, p11 = p00 + n + 1, p00 + 1, p00 + n + 2
    faces = np.concatenate([np.stack([p00, p01, p11], 1), np.stack([p00, p11, p10], 1)])
    return _with_normals(vertices, faces)


_MAKERS = {"icosphere": _icosphere, "bumpy_sphere": _bumpy_sphere, "box": _box,
           "torus": _torus, "cylinder": _cylinder, "terrain": _terrain}


def make_mesh(kind: str, **params) -> Mesh:
    """A deterministic mesh made by the project:

    - ``icosphere`` (subdivisions=2 or frequency=n, radius=1): ``20 * 4**subdivisions``
      (``20 n^2``) faces, closed
    - ``bumpy_sphere`` (faces=None or subdivisions=3, radius, amplitude=0.15, waves, seed=0):
      icosphere with seeded radial noise, closed; ``faces`` picks the nearest ``20 n^2``
      (1e3 ... 1e6 and beyond)
    - ``box`` (extents=(1, 1, 1), segments=1): ``12 segments^2`` faces, closed
    - ``torus`` (major_radius=1, minor_radius=0.3, major_segments=32, minor_segments=16), closed
    - ``cylinder`` (radius=1, height=2, segments=32), closed, capped
    - ``terrain`` (n=64, size=2, height=0.3, octaves=4, seed=0): open heightfield

    Closed ones are watertight (every edge shared by exactly two faces)."""
    if kind not in _MAKERS:
        raise ValueError(f"make_mesh: unknown kind {kind!r}; expected one of {sorted(_MAKERS)}")
    maker = _MAKERS[kind]
    allowed = maker.__code__.co_varnames[:maker.__code__.co_argcount]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(f"make_mesh({kind!r}): unknown parameter(s) {unknown}; expected {list(allowed)}")
    for name, value in params.items():
        if value is not None:
            _check_parameter(kind, name, value)
    return maker(**params)


_WHOLE = {"subdivisions", "frequency", "segments", "major_segments", "minor_segments", "n", "octaves",
          "waves", "seed"}
_POSITIVE = {"radius", "size", "major_radius", "minor_radius", "faces", "extents", "segments", "frequency", "n"}


def _check_parameter(kind: str, name: str, value) -> None:
    """Finite numbers; whole numbers where a count is meant; > 0 for sizes (``ValueError`` naming it)."""
    where = f"make_mesh({kind!r}): {name}"
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a number, got {value!r}") from None
    if name == "extents" and a.shape not in ((), (3,)):
        raise ValueError(f"{where} must be one number or three, got shape {a.shape}")
    if a.shape != () and name != "extents":
        raise ValueError(f"{where} must be one number, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where} must be finite, got {value!r}")
    if name in _WHOLE and not np.all(a == np.round(a)):
        raise ValueError(f"{where} must be a whole number, got {value!r}")
    if name in _POSITIVE and not np.all(a > 0):
        raise ValueError(f"{where} must be > 0, got {value!r}")
    if name in ("subdivisions", "octaves", "waves") and not np.all(a >= 0):
        raise ValueError(f"{where} must be >= 0, got {value!r}")


def _rotation(rotate_deg) -> NDArray[np.float64]:
    rx, ry, rz = np.radians(np.broadcast_to(np.asarray(rotate_deg, dtype=np.float64), (3,)))
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def transform(mesh: Mesh, scale: float | NDArray = 1.0, translate: NDArray = (0, 0, 0),
              rotate_deg: NDArray = (0, 0, 0)) -> Mesh:
    """A new mesh scaled, then rotated (XYZ Euler degrees: about x first, then y, then z),
    then translated. ``scale`` may be per axis; a mirroring scale (odd number of negative
    factors) also reverses the winding so faces still point outward. Normals are carried by
    the inverse transpose."""
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if not np.all(np.isfinite(s)) or np.any(s == 0):
        raise ValueError(f"scale: must be finite and non-zero, got {s.tolist()}")
    t = np.broadcast_to(np.asarray(translate, dtype=np.float64), (3,))
    R = _rotation(rotate_deg)
    vertices = (mesh.vertices * s) @ R.T + t
    faces = mesh.faces[:, [0, 2, 1]] if np.prod(np.sign(s)) < 0 else mesh.faces.copy()
    normals = None
    if mesh.vertex_normals is not None:
        normals = (mesh.vertex_normals / s) @ R.T
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals /= np.where(length > 0, length, 1)
    return Mesh(vertices, faces, normals)
