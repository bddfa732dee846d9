"""Reference images for the chapters' closing renders, made by an independent path.

    python -m tools.references [01 02 03 04 06]      # none: all of them

Each reference avoids the code it checks: 01, 02 and 04 transcribe the article's formulas one
pixel and one sample at a time in plain Python floats (``math``, no numpy, no ``solutions``;
04 reads the scene's JSON with ``json``, not ``solutions.scene``); 03 and 06 intersect through
trimesh (Embree when ``embreex`` is installed, trimesh's own ray-triangle code otherwise), and
06 shades those hits with its own transcription of chapter 06's Phong and shadow ray. The
meshes of 03 and 06 are made by ``solutions.mesh``: they are the scene, not the code under
test. Images are written with Pillow, not ``solutions.image``. The chapter notebooks compare
their closing renders to these (``check_image(image, "NAME.png")``); :data:`MAKERS` maps every
such file to its maker (``tests/test_notebooks.py`` checks that none is missing).

04 takes about 10 s; 06 a few seconds with Embree (longer with trimesh's own engine).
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


def _article_ray(px: float, py: float, width: int, height: int, tan_fov: float = 1.0,
                 position=(0.0, 1.0, 1.0), forward=(0.0, -0.1, -1.0), right=(1.0, 0.0, 0.0),
                 up=(0.0, 1.0, 0.0)):
    """The article's generateRay for sample point (px, py) of the image (pixel units)."""
    forward = _normalize(forward)
    aspect = width / height
    sx = (2 * px / width - 1) * tan_fov * aspect
    sy = (1 - 2 * py / height) * tan_fov
    d = tuple(right[i] * sx + up[i] * sy + forward[i] for i in range(3))
    return tuple(position), _normalize(d)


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
    o, d = _look_at_rays([0.0, 0.5, 3.2], [0.0, 0.0, 0.0], 45, width, height)
    _, index_ray, index_tri = tm.ray.intersects_location(o, d, multiple_hits=False)
    image = np.tile([0.05, 0.08, 0.13], (width * height, 1))
    image[index_ray] = 0.5 + 0.5 * tm.face_normals[index_tri]
    print("ray engine:", type(tm.ray).__module__)
    return _save("03_torus_flat.png", [[tuple(px) for px in row] for row in image.reshape(height, width, 3).tolist()])


def _look_at_rays(eye, target, vfov_deg: float, width: int, height: int):
    """One ray through every pixel centre of a pinhole at ``eye`` looking at ``target`` (up +y),
    row by row: ``(origins, directions)``, (height * width, 3) float64."""
    import numpy as np

    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    k = math.tan(math.radians(vfov_deg) / 2)
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    sx = (2 * xs / width - 1) * k * width / height
    sy = (1 - 2 * ys / height) * k
    d = (sx[..., None] * r + sy[..., None] * u + f).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(eye, d.shape).copy(), d


def phong_spheres(width: int = 400, height: int = 300):
    """04: the article's scene (``assets/scenes/article.json``, read with ``json``): ambient plus
    Phong for every light in front of the surface whose shadow ray reaches it; no reflections.
    The shadow ray starts ``16 eps max(|p|_inf, |c|_inf + r)`` along the normal (the chapter's
    robust offset, written out); primary hits need ``t > 0.001``. One ray per pixel centre."""
    import json

    scene = json.loads((ROOT / "assets" / "scenes" / "article.json").read_text(encoding="utf-8"))
    cam = scene["camera"]
    mats = scene["materials"]
    spheres = [(tuple(float(x) for x in s["center"]), float(s["radius"]), mats[s["material"]])
               for s in scene["spheres"]]
    lights = [(tuple(map(float, l["position"])), tuple(map(float, l["colour"]))) for l in scene["lights"]]
    sky = tuple(map(float, scene["sky"]))
    eps = 2.0 ** -52

    def nearest(o, d, t_min, t_max):
        best, hit = t_max, None
        for s in spheres:
            c, r = s[0], s[1]
            oc = [o[k] - c[k] for k in range(3)]
            b = sum(oc[k] * d[k] for k in range(3))
            # r^2 - |oc - (oc.d) d|^2: the discriminant without cancellation
            disc = r * r - sum((oc[k] - b * d[k]) ** 2 for k in range(3))
            if disc < 0:
                continue
            q = math.sqrt(disc)
            for t in (-b - q, -b + q):
                if t_min < t < best:
                    best, hit = t, s
                    break
        return best, hit

    rows = []
    for y in range(height):
        row = []
        for x in range(width):
            o, d = _article_ray(x + 0.5, y + 0.5, width, height, cam["tan_half_fov"],
                                cam["position"], cam["forward"], cam["right"], cam["up"])
            t, s = nearest(o, d, 1e-3, math.inf)
            if s is None:
                row.append(sky)
                continue
            c, r, m = s
            p = [o[k] + t * d[k] for k in range(3)]
            n = _normalize([(p[k] - c[k]) / r for k in range(3)])
            alb = m["albedo"]
            col = [m["ka"] * alb[k] for k in range(3)]
            delta = 16 * eps * max(max(abs(v) for v in p), max(abs(v) for v in c) + r)
            start = [p[k] + delta * n[k] for k in range(3)]
            for pos, lc in lights:
                to_l = [pos[k] - p[k] for k in range(3)]
                dist = math.sqrt(sum(v * v for v in to_l))
                L = [v / dist for v in to_l]
                nl = sum(n[k] * L[k] for k in range(3))
                if nl <= 0 or nearest(start, L, 0.0, dist)[1] is not None:
                    continue                      # light behind the surface, or in shadow
                R = [2 * nl * n[k] - L[k] for k in range(3)]
                spec = max(-sum(R[k] * d[k] for k in range(3)), 0.0) ** m["shininess"]
                for k in range(3):
                    col[k] += m["kd"] * nl * alb[k] * lc[k] + m["ks"] * spec * lc[k]
            row.append(tuple(col))
        rows.append(row)
    return _save("04_phong.png", rows)


def bvh_meshes(width: int = 320, height: int = 240, shadow_offset: float = 1e-5):
    """06: chapter 06's closing scene (a bumpy sphere and a torus, ~18 000 triangles, made by
    ``solutions.mesh``) at 320x240, one ray per pixel centre. trimesh (Embree if installed)
    says which triangle each ray hits first; the distance is then recomputed in float64 from
    that triangle's plane, because Embree works in float32. Shading is the chapter's, written
    out: flat normals turned toward the viewer, ambient 0.08, and for a light in front of the
    surface whose shadow ray (cast by trimesh from ``shadow_offset`` along the normal, enough
    for Embree's float32) reaches it, Phong with kd 0.8, ks 0.3, shininess 30."""
    import numpy as np
    import trimesh

    from solutions.mesh import make_mesh, transform

    bumpy = transform(make_mesh("bumpy_sphere", faces=12000, seed=2), scale=0.6)
    torus = transform(make_mesh("torus", major_radius=1.0, minor_radius=0.25, major_segments=96,
                                minor_segments=32), scale=1.1, rotate_deg=(70, 0, 20))
    tm = trimesh.Trimesh(np.concatenate([bumpy.vertices, torus.vertices]),
                         np.concatenate([bumpy.faces, torus.faces + len(bumpy.vertices)]), process=False)
    a, e, dist_cam = math.radians(25), math.radians(25), 4.8
    eye = [dist_cam * math.sin(a) * math.cos(e), dist_cam * math.sin(e), dist_cam * math.cos(a) * math.cos(e)]
    o, d = _look_at_rays(eye, [0.0, 0.0, 0.0], 40, width, height)
    light = np.array([3.0, 4.0, 2.0])
    albedo, ka, kd, ks, shininess = np.array([0.85, 0.6, 0.3]), 0.08, 0.8, 0.3, 30.0

    tri = tm.ray.intersects_first(o, d)
    hit = np.flatnonzero(tri >= 0)
    v = tm.vertices[tm.faces[tri[hit]]]                          # (H, 3 corners, 3)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    dh = d[hit]
    t = np.einsum("ij,ij->i", v[:, 0] - o[hit], n) / np.einsum("ij,ij->i", dh, n)
    n[np.einsum("ij,ij->i", n, dh) > 0] *= -1
    p = o[hit] + t[:, None] * dh
    to_l = light - p
    dist = np.linalg.norm(to_l, axis=1)
    L = to_l / dist[:, None]
    nl = np.einsum("ij,ij->i", n, L)
    facing = np.flatnonzero(nl > 0)
    start = p[facing] + shadow_offset * n[facing]
    loc, ray_idx, _ = tm.ray.intersects_location(start, L[facing], multiple_hits=False)
    blocked = np.zeros(len(facing), bool)
    blocked[ray_idx] = np.linalg.norm(loc - start[ray_idx], axis=1) < dist[facing][ray_idx]
    lit = facing[~blocked]
    colour = np.tile(ka * albedo, (len(hit), 1))
    R = 2 * nl[lit, None] * n[lit] - L[lit]
    spec = np.maximum(-np.einsum("ij,ij->i", R, dh[lit]), 0.0) ** shininess
    colour[lit] += kd * nl[lit, None] * albedo + ks * spec[:, None]
    image = np.tile([0.05, 0.08, 0.13], (width * height, 1))
    image[hit] = colour
    print("ray engine:", type(tm.ray).__module__, f"({len(hit)} hits, {len(lit)} lit)")
    return _save("06_bvh.png", [[tuple(px) for px in row] for row in image.reshape(height, width, 3).tolist()])


# reference file -> (chapter key, maker)
MAKERS = {
    "01_checker_floor.png": ("01", checker_floor),
    "02_article_normals.png": ("02", article_normals),
    "03_torus_flat.png": ("03", torus_flat),
    "04_phong.png": ("04", phong_spheres),
    "06_bvh.png": ("06", bvh_meshes),
}

# reference files made outside this repository: file -> where it comes from. Not regenerated.
EXTERNAL = {
    "article_400x300.png": "the article's own JavaScript (section 8, with its shadow-call fix) run "
                           "under Node on assets/scenes/article.json; chapter 05 and tests/test_render.py "
                           "use it as an oracle written by someone else",
    "variations/*.png": "the same JavaScript on variations of the article's scene (variations/*.json, "
                        "how in variations/README.md); tests/test_render.py's oracles for the shortcuts",
}


def main(argv: list[str]) -> int:
    by_key = {key: fn for key, fn in MAKERS.values()}
    unknown = [k for k in argv if k not in by_key]
    if unknown:
        print(f"unknown reference {', '.join(unknown)} (one of {', '.join(sorted(by_key))})", file=sys.stderr)
        return 2
    for key in argv or sorted(by_key):
        by_key[key]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
