"""6. Speed against accuracy, chapter by chapter, with reference data that does not come
from the code under test where possible (closed forms, long double, mpmath, Embree)."""
from __future__ import annotations

import numpy as np

from .. import engines
from ..timing import time_once

KEY = "accuracy"
TITLE = "6. Speed against accuracy, per chapter"
TARGET = "each chapter's robust choice is exact where the naive one fails, at a small cost in time"
LD = np.longdouble


def run(sec, ctx):
    for fn in (ch01_sampling, ch02_spheres, ch03_triangles, ch04_offsets, ch05_fresnel, ch05_depth, ch06_bvh):
        sec.attempt(fn.__doc__.split(":")[0], lambda: fn(sec, ctx))


def ns_per(timing, n) -> float:
    return 1e9 * timing.median / n


def floor(x, eps=1e-9):
    """Zero errors drawn at ``eps`` on a log axis."""
    return np.maximum(np.asarray(x, float), eps)


# -- 01 rays: samples per pixel and pattern, against the exact area of an edge in each pixel

def square_coverage(nx, ny, c):
    """Exact area of {p in [0,1]^2 : nx px + ny py <= c} for ny > 0 (closed form)."""
    alpha, beta = c / ny, -nx / ny
    g = lambda s: np.where(s <= 0, 0.0, np.where(s < 1, s * s / 2, s - 0.5))
    safe = np.where(np.abs(beta) < 1e-12, 1.0, beta)
    return np.where(np.abs(beta) < 1e-12, np.clip(alpha, 0, 1), (g(alpha + beta) - g(alpha)) / safe)


def ch01_sampling(sec, ctx):
    """01 rays: anti-aliasing patterns"""
    from solutions.camera import pixel_samples
    w, h = (64, 48) if ctx.quick else (160, 120)
    rng = np.random.default_rng(1)
    theta = rng.uniform(0.02, np.pi - 0.02, h * w)
    nx, ny = np.cos(theta), np.sin(theta)
    c = rng.uniform(0, 1, h * w) * (np.abs(nx) + ny) + np.minimum(nx, 0)   # the edge crosses the pixel
    exact = square_coverage(nx, ny, c)
    corner = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2).astype(float)

    def estimate(spp, pattern):
        xy = pixel_samples(w, h, spp, pattern, seed=3).reshape(h * w, spp, 2) - corner[:, None]
        return np.mean(nx[:, None] * xy[..., 0] + ny[:, None] * xy[..., 1] <= c[:, None], axis=1)

    tab = sec.table(["spp", "pattern", "ms (160×120 image)", "RMS coverage error"],
                    caption="01 rays: one random edge per pixel; exact coverage in closed form")
    data = {}
    for pattern in ("grid", "jittered", "random"):
        for spp in (1, 4, 16) if ctx.quick else (1, 4, 16, 64, 256):
            t = time_once(lambda: estimate(spp, pattern), ctx.runs)
            err = float(np.sqrt(np.mean((t.result - exact) ** 2)))
            sec.row(tab, spp, pattern, t.ms, err)
            data.setdefault(pattern, []).append((t.ms, err, spp))
    sec.chart("acc01_sampling.png", "01: time against coverage error, by pattern (labels: spp)",
              lambda ax: tradeoff(ax, data, "ms per image", "RMS coverage error"))


def tradeoff(ax, data, xlabel, ylabel):
    """Time (x) against error (y), one line per choice, points labelled."""
    for name, pts in data.items():
        xs, ys, tags = zip(*pts)
        ax.loglog(xs, floor(ys), "o-", label=name)
        for x, y, tag in zip(xs, floor(ys), tags):
            ax.annotate(str(tag), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)


# -- 02 spheres: naive and robust quadratic in float32 and float64, against long double

def sphere_case(distance, n, rng):
    """Unit spheres ``distance`` away, rays from the origin aimed inside the silhouette."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = distance * u
    side = np.cross(u, rng.normal(size=(n, 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    target = centre + 0.9 * rng.uniform(0, 1, (n, 1)) * side
    return np.zeros((n, 3)), target / np.linalg.norm(target, axis=1, keepdims=True), centre, np.ones(n)


def sphere_reference(o, d, c, r):
    """Nearest root in long double by the geometric form, from the same (rounded) inputs."""
    o, d, c, r = (np.asarray(a, LD) for a in (o, d, c, r))
    dd = np.sum(d * d, -1)
    oc = c - o
    b = np.sum(oc * d, -1) / dd
    perp = oc - b[:, None] * d
    h2 = r * r - np.sum(perp * perp, -1)
    return np.where(h2 >= 0, b - np.sqrt(np.maximum(h2, 0) / dd), np.inf)


def ch02_spheres(sec, ctx):
    """02 spheres: naive against robust quadratic"""
    from solutions.sphere import intersect_sphere, intersect_sphere_naive
    n = 2000 if ctx.quick else 20000
    rng = np.random.default_rng(2)
    distances = [10.0 ** k for k in range(1, 7)]
    tab = sec.table(["method", "dtype", "ns/ray", "mean error (rel, miss = 1)", "misses", "error at 1e4 radii"],
                    caption="02 spheres: unit spheres 10 to 1e6 radii away, rays aimed inside the silhouette; "
                            "reference: long double from the same rounded inputs; misses: of rays the reference hits")
    data, curves = {}, {}
    fns = {"naive": intersect_sphere_naive, "robust": intersect_sphere}
    for (name, fn), dt in [(f, dt) for f in fns.items() for dt in (np.float32, np.float64)]:
        errs, misses, times = [], 0, []
        for dist in distances:
            o, d, c, r = (a.astype(dt) for a in sphere_case(dist, n, rng))
            ref = sphere_reference(o, d, c, r)
            t = time_once(lambda: fn(o, d, c, r, 0.0), ctx.runs)
            got, ref = t.result[np.isfinite(ref)], ref[np.isfinite(ref)]   # rays that hit once rounded
            with np.errstate(invalid="ignore"):
                rel = np.where(np.isfinite(got), np.abs(got - ref) / ref, 1.0)
            errs.append(float(np.mean(np.minimum(rel, 1.0))))
            misses += int(np.sum(~np.isfinite(got)))
            times.append(ns_per(t, n))
        key = f"{name} {np.dtype(dt).name}"
        curves[key] = errs
        data[key] = [(float(np.median(times)), float(np.mean(errs)), "")]
        sec.row(tab, name, np.dtype(dt).name, float(np.median(times)), float(np.mean(errs)), misses, errs[3])
    sec.chart("acc02_spheres.png", "02: error against distance (left); time against mean error (right)",
              lambda axes: (by_scale(axes[0], distances, curves, "distance / radius", "mean relative error"),
                            tradeoff(axes[1], data, "ns per ray", "mean relative error")), ncols=2)


def by_scale(ax, xs, curves, xlabel, ylabel):
    for name, ys in curves.items():
        ax.loglog(xs, floor(ys), "o-", label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)


# -- 03 triangles: rays through the shared edges and vertices of a closed mesh must hit

def edge_rays(mesh, n, rng, dtype):
    """Rays from inside a closed mesh through points on its edges (and a tenth through vertices)."""
    f = mesh.faces[rng.integers(0, len(mesh.faces), n)]
    k = rng.integers(0, 3, n)
    a, b = mesh.vertices[f[np.arange(n), k]], mesh.vertices[f[np.arange(n), (k + 1) % 3]]
    s = rng.uniform(0, 1, (n, 1))
    s[: n // 10] = 0.0
    target = a + s * (b - a)
    centre = mesh.vertices.mean(0)
    o = centre + 0.2 * rng.uniform(-1, 1, (n, 3)) * np.ptp(mesh.vertices, 0)
    return o.astype(dtype), (target - o).astype(dtype)


def ch03_triangles(sec, ctx):
    """03 triangles: Moller-Trumbore against watertight"""
    from solutions.mesh import make_mesh
    from solutions.triangle import intersect_triangle, intersect_triangle_mt
    mesh = make_mesh("icosphere", subdivisions=2 if ctx.quick else 3)
    n = 500 if ctx.quick else 4000
    tab = sec.table(["method", "dtype", "ns per ray-triangle test", "leaks", "leak rate"],
                    caption=f"03 triangles: {n:,} rays through edges and vertices of a closed "
                            f"{len(mesh.faces):,}-triangle icosphere (every one must hit)")
    data = {}
    for name, fn in (("Möller–Trumbore", intersect_triangle_mt), ("watertight", intersect_triangle)):
        for dt in (np.float32, np.float64):
            o, d = edge_rays(mesh, n, np.random.default_rng(3), dt)
            v = mesh.vertices.astype(dt)[mesh.faces]
            run_all = lambda: fn(o[:, None], d[:, None], v[None, :, 0], v[None, :, 1], v[None, :, 2], 0.0)[0]
            t = time_once(run_all, ctx.runs)
            leaks = int(np.sum(np.all(~np.isfinite(t.result), axis=1)))
            sec.row(tab, name, np.dtype(dt).name, ns_per(t, n * len(mesh.faces)), leaks, leaks / n)
            data[f"{name} {np.dtype(dt).name}"] = [(ns_per(t, n * len(mesh.faces)), leaks / n, leaks)]
    sec.chart("acc03_triangles.png", "03: time per test against leak rate (labels: leaks; 0 drawn at 1e-9)",
              lambda ax: tradeoff(ax, data, "ns per ray-triangle test", "leak rate"))


# -- 04 offsets: shadows under a small sphere above a big one, from 1e-4 to 1e6 scene units

def shadow_scene(scale, n, rng, dtype):
    """Hit points on the lit top of sphere A (radius ``scale``) under occluder B, light above.
    Returns the points, normals, light, spheres, and the true occlusion (long double)."""
    from solutions.sphere import intersect_sphere, sphere_normals
    centres = np.array([[0, 0, 0], [0.2, 1.6, 0]]) * scale
    radii = np.array([1.0, 0.3]) * scale
    light = np.array([0.0, 100.0, 0.0]) * scale
    target = rng.normal(size=(n, 3)) * [0.5, 0.1, 0.5] + [0, 1, 0]
    target = target / np.linalg.norm(target, axis=1, keepdims=True) * scale
    cam = np.array([0.0, 3.0, 4.0]) * scale
    o = np.broadcast_to(cam, (n, 3)).astype(dtype)
    d = (target - cam).astype(dtype)
    c, r = centres.astype(dtype), radii.astype(dtype)
    t = intersect_sphere(o, d, c[0], r[0], 0.0)
    o, d, t = o[np.isfinite(t)], d[np.isfinite(t)], t[np.isfinite(t)]
    n = len(t)
    p = o + t[:, None] * d
    normal = sphere_normals(p, c[0], r[0])
    lit = np.sum(normal * (light - p), axis=1) > 0
    seg = np.asarray(light, LD) - np.asarray(p, LD)
    dist = np.sqrt(np.sum(seg * seg, -1))
    tb = sphere_reference(p, seg / dist[:, None], np.broadcast_to(c[1], (n, 3)), np.broadcast_to(r[1], n))
    truth = (tb > 0) & (tb < dist)
    return p[lit], normal[lit], light.astype(dtype), c, r, truth[lit]


def ch04_offsets(sec, ctx):
    """04 offsets: fixed against robust shadow-ray offset"""
    from solutions.offset import offset_fixed, offset_robust
    from solutions.sphere import nearest_sphere
    n = 2000 if ctx.quick else 20000
    scales = [10.0 ** k for k in range(-4, 7, 2)]
    tab = sec.table(["offset", "dtype", "ns/ray (offset + shadow test)", "mean error rate", "worst scale error"],
                    caption="04 offsets: shadow-ray errors (acne + leaks) on a sphere under an occluder, scales 1e-4 to 1e6")
    curves, data = {}, {}
    for method in ("fixed", "robust"):
        for dt in (np.float32, np.float64):
            errs, times = [], []
            for scale in scales:
                p, nrm, light, c, r, truth = shadow_scene(scale, n, np.random.default_rng(4), dt)
                to_l = light - p
                dist = np.linalg.norm(to_l, axis=1)
                ldir = to_l / dist[:, None]

                def shadow():
                    o = offset_fixed(p, nrm) if method == "fixed" else offset_robust(p, nrm, ldir, scale=np.linalg.norm(c[0]) + r[0])
                    return np.isfinite(nearest_sphere(o, ldir, c, r, t_min=0.0, t_max=dist)[0])
                t = time_once(shadow, ctx.runs)
                errs.append(float(np.mean(t.result != truth)))
                times.append(ns_per(t, len(p)))
            key = f"{method} {np.dtype(dt).name}"
            curves[key], data[key] = errs, [(float(np.median(times)), float(np.mean(errs)), "")]
            sec.row(tab, method, np.dtype(dt).name, float(np.median(times)), float(np.mean(errs)), max(errs))
    sec.chart("acc04_offsets.png", "04: shadow error rate against scene scale (left); time against error (right); 0 drawn at 1e-9",
              lambda axes: (by_scale(axes[0], scales, curves, "scene scale", "shadow error rate"),
                            tradeoff(axes[1], data, "ns per shadow ray", "mean error rate")), ncols=2)


# -- 05 reflection: Schlick against exact Fresnel (mpmath), and recursion depth against error

def fresnel_mpmath(cos_i, n1, n2):
    """Unpolarised Fresnel reflectance at 40 digits, from the s and p amplitudes."""
    import mpmath as mp
    mp.mp.dps = 40
    out = []
    for ci in cos_i:
        ci = mp.mpf(float(ci))
        st = mp.mpf(n1) / n2 * mp.sqrt(1 - ci * ci)
        if st >= 1:
            out.append(1.0)
            continue
        ct = mp.sqrt(1 - st * st)
        rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
        rp = (n1 * ct - n2 * ci) / (n1 * ct + n2 * ci)
        out.append(float((rs * rs + rp * rp) / 2))
    return np.array(out)


def ch05_fresnel(sec, ctx):
    """05 reflection: Schlick against exact Fresnel"""
    from solutions.optics import fresnel_dielectric, schlick, schlick_naive
    cos_i = np.linspace(1e-4, 1.0, 200 if ctx.quick else 2000)
    big = np.tile(cos_i, 50 if ctx.quick else 500)
    tab = sec.table(["formula", "ns/eval", "max error air→glass", "max error glass→air"],
                    caption="05 reflection: reflectance error against mpmath (40 digits), n = 1.5")
    data = {}
    refs = {(1.0, 1.5): fresnel_mpmath(cos_i, 1.0, 1.5), (1.5, 1.0): fresnel_mpmath(cos_i, 1.5, 1.0)}
    for name, fn in (("exact Fresnel", fresnel_dielectric), ("Schlick", schlick), ("Schlick, article", schlick_naive)):
        t = time_once(lambda: fn(big, 1.5, 1.0), ctx.runs)
        errs = [float(np.max(np.abs(fn(cos_i, a, b) - ref))) for (a, b), ref in refs.items()]
        sec.row(tab, name, ns_per(t, len(big)), *errs)
        data[name] = [(ns_per(t, len(big)), max(errs), "")]
    sec.chart("acc05_fresnel.png", "05: time against worst reflectance error",
              lambda ax: tradeoff(ax, data, "ns per evaluation", "max |R - R_exact|"))


def ch05_depth(sec, ctx):
    """05 reflection: recursion depth against error"""
    from solutions import load_scene, render, to_uint8
    from .whitted import SCENE
    scene = load_scene(str(SCENE))
    w, h = (80, 60) if ctx.quick else (200, 150)
    depths = (1, 2, 3, 4, 6) if ctx.quick else (1, 2, 3, 4, 5, 6, 8)
    scene.settings.max_depth = 12
    ref = to_uint8(render(scene, w, h)[0]).astype(int)
    tab = sec.table(["max depth", "ms", "pixels off by > 1/255", "mean abs error /255"],
                    caption=f"05 reflection: article scene at {w}×{h}, against depth 12 (same renderer: "
                            "this measures convergence, not correctness)")
    pts = []
    for depth in depths:
        scene.settings.max_depth = depth
        t = time_once(lambda: render(scene, w, h)[0], ctx.runs)
        diff = np.abs(to_uint8(t.result).astype(int) - ref).max(-1)
        sec.row(tab, depth, t.ms, float(np.mean(diff > 1)), float(diff.mean()))
        pts.append((t.ms, float(np.mean(diff > 1)), depth))
    sec.chart("acc05_depth.png", "05: render time against error, by max depth (labels)",
              lambda ax: tradeoff(ax, {"article scene": pts}, "ms per render", "fraction of pixels off"))


# -- 06 BVH: the same hits faster; work per frame against disagreement with Embree

def ch06_bvh(sec, ctx):
    """06 bvh: brute force against median and SAH"""
    from ..workloads import DEFAULT_SOURCE, benchmark_mesh, mesh_rays
    from .growth import ACCEL
    mesh = benchmark_mesh(DEFAULT_SOURCE, 1_000 if ctx.quick else 2_000)
    o, d = mesh_rays(mesh, 32 if ctx.quick else 64)
    ref = engines.Embree(mesh).closest(o, d) if engines.missing("embreex") is None else None
    tab = sec.table(["method", "ms (build + trace)", "hit/miss disagreements with Embree", "face disagreements"],
                    caption=f"06 bvh: {len(mesh.faces):,}-triangle bumpy sphere, {len(o):,} primary rays")
    data = {}
    for m in ("brute", "median", "sah"):
        frame = lambda m=m: engines.Ours(mesh, *ACCEL[m]).closest(o, d)
        t = time_once(frame, ctx.scale.heavy_runs, warmup=0)
        face = t.result[1]
        bad = int(np.sum((face >= 0) != (ref[1] >= 0))) if ref else None
        sec.row(tab, m, t.ms, bad, int(np.sum(face != ref[1])) if ref else None)
        data[m] = [(t.ms, (bad or 0) / len(o), bad)]
    sec.chart("acc06_bvh.png", "06: time per frame against disagreement with Embree (labels: rays; 0 drawn at 1e-9)",
              lambda ax: tradeoff(ax, data, "ms per frame (build + trace)", "hit/miss disagreement"))
