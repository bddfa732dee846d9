"""Reference images for chapters 01-03, made by an independent path.

    python -m tools.references [01 02 03]

Each reference avoids the code it checks: 01 and 02 transcribe the article's formulas one
pixel and one sample at a time in plain Python floats (``math``, no numpy, no ``solutions``);
03 intersects through trimesh (Embree when ``embreex`` is installed, trimesh's own ray-triangle
code otherwise) and shades with trimesh's normals and barycentrics. Images are written with
Pillow, not ``solutions.image``. The chapter notebooks compare their closing renders to these.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "assets" / "reference"


def _save(name: str, rows: list[list[tuple[float, float, float]]]) -> Path:
    from PIL import Image

    h, w = len(rows), len(rows[0])
    img = Image.new("RGB", (w, h))
    img.putdata([tuple(round(min(max(c, 0.0), 1.0) * 255) for c in px) for row in rows for px in row])
    path = OUT / name
    img.save(path)
    print(path.relative_to(ROOT))
    return path


def _normalize(v):
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n)


def _article_ray(px: float, py: float, width: int, height: int, tan_fov: float = 1.0):
    """The article's generateRay for sample point (px, py) of the image (pixel units)."""
    forward = _normalize((0.0, -0.1, -1.0))
    right, up = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    aspect = width / height
    sx = (2 * px / width - 1) * tan_fov * aspect
    sy = (1 - 2 * py / height) * tan_fov
    d = tuple(right[i] * sx + up[i] * sy + forward[i] for i in range(3))
    return (0.0, 1.0, 1.0), _normalize(d)


def checker_floor(width: int = 320, height: int = 240, n: int = 4):
    """01: the article camera over the checker floor y = -1, n x n grid samples per pixel."""
    light, dark = (0.85, 0.85, 0.8), (0.15, 0.2, 0.3)
    rows = []
    for y in range(height):
        row = []
        for x in range(width):
            acc = [0.0, 0.0, 0.0]
            for j in range(n):
                for i in range(n):
                    o, d = _article_ray(x + (i + 0.5) / n, y + (j + 0.5) / n, width, height)
                    if d[1] < 0:
                        t = (-1.0 - o[1]) / d[1]
                        hx, hz = o[0] + t * d[0], o[2] + t * d[2]
                        c = dark if (math.floor(hx) + math.floor(hz)) % 2 == 1 else light
                    else:
                        k = 1 - min(d[1], 1.0)
                        c = (min(0.45 + 0.35 * k, 1.0), min(0.6 + 0.3 * k, 1.0), min(0.9 + 0.1 * k, 1.0))
                    for ch in range(3):
                        acc[ch] += c[ch]
            row.append(tuple(a / (n * n) for a in acc))
        rows.append(row)
    return _save("01_checker_floor.png", rows)


def article_normals(width: int = 320, height: int = 240):
    """02: the article's four spheres through its camera, normals as colours, one ray per pixel
    (the article's intersectSphere, closest hit with t > 0.001)."""
    spheres = [((0.0, 0.0, -5.0), 1.0), ((-2.5, 0.0, -6.0), 1.0), ((2.5, 0.0, -6.0), 1.0),
               ((0.0, -101.0, -5.0), 100.0)]
    sky = (0.05, 0.08, 0.13)
    rows = []
    for y in range(height):
        row = []
        for x in range(width):
            o, d = _article_ray(x + 0.5, y + 0.5, width, height)
            best, normal = math.inf, None
            for c, r in spheres:
                oc = (o[0] - c[0], o[1] - c[1], o[2] - c[2])
                a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                b = 2 * (oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2])
                cc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - r * r
                disc = b * b - 4 * a * cc
                if disc < 0:
                    continue
                sq = math.sqrt(disc)
                t1, t2 = (-b - sq) / (2 * a), (-b + sq) / (2 * a)
                t = t1 if t1 > 0.001 else t2 if t2 > 0.001 else None
                if t is not None and t < best:
                    best = t
                    p = (o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2])
                    normal = _normalize((p[0] - c[0], p[1] - c[1], p[2] - c[2]))
            row.append(sky if normal is None else tuple(0.5 + 0.5 * k for k in normal))
        rows.append(row)
    return _save("02_article_normals.png", rows)


def torus_flat(width: int = 320, height: int = 240):
    """03: the chapter's torus (made by ``solutions.mesh``, written as OBJ and read back by
    trimesh: the scene, not the code under test), flat normals as colours. Rays are generated
    here from the camera formula and cast by trimesh; normals are trimesh's face normals."""
    import tempfile

    import numpy as np
    import trimesh

    from solutions.mesh import make_mesh, transform

    mesh = transform(make_mesh("torus", major_segments=24, minor_segments=12), rotate_deg=(60, 0, 20))
    path = Path(tempfile.mkdtemp()) / "torus.obj"
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    tm = trimesh.load(path, force="mesh")
    eye, target = np.array([0.0, 0.5, 3.2]), np.zeros(3)
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    k = math.tan(math.radians(45) / 2)
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    sx = (2 * xs / width - 1) * k * width / height
    sy = (1 - 2 * ys / height) * k
    d = (sx[..., None] * r + sy[..., None] * u + f).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(eye, d.shape)
    _, index_ray, index_tri = tm.ray.intersects_location(o, d, multiple_hits=False)
    image = np.tile([0.05, 0.08, 0.13], (width * height, 1))
    image[index_ray] = 0.5 + 0.5 * tm.face_normals[index_tri]
    print("ray engine:", type(tm.ray).__module__)
    return _save("03_torus_flat.png", [[tuple(px) for px in row] for row in image.reshape(height, width, 3).tolist()])


def main(argv: list[str]) -> int:
    makers = {"01": checker_floor, "02": article_normals, "03": torus_flat}
    for key in argv or sorted(makers):
        makers[key]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
