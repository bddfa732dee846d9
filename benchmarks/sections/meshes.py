"""2. Primary rays against big meshes: our BVHs against Embree, trimesh and Mitsuba 3."""
from __future__ import annotations

import numpy as np

from .. import engines
from ..context import OLD
from ..timing import measure, ratio, time_once
from ..workloads import label

KEY = "meshes"
TITLE = "2. Meshes: primary rays"
TARGET = ("ours ≥ 0.2× Embree's rays/s at ~260k triangles and ≥ 0.17× at ~1M (issue 13; 1/3 remains "
          "the aim); hit/miss agreement with Embree ≥ 99.99 %, t within 1e-5 relative")
RATIO_TARGETS = (0.2, 0.17)   # smaller and larger mesh size
TRIMESH_RAYS = 2048           # trimesh's engine is timed on a subset of the rays, then scaled
TRIMESH_MAX_FACES = 300_000   # its R-tree build above this takes longer than the rest together


def agreement(got, ref) -> tuple[float, float, float]:
    """Hit/miss agreement, fraction of common hits with t within 1e-5 relative, max relative t error."""
    (t, face), (t_ref, face_ref) = got, ref
    same = np.mean((face >= 0) == (face_ref >= 0))
    both = (face >= 0) & (face_ref >= 0)
    rel = np.abs(t[both] - t_ref[both]) / t_ref[both]
    return float(same), float(np.mean(rel <= 1e-5)) if both.any() else 1.0, float(rel.max(initial=0))


def exact_t(o, d, v0, v1, v2) -> float:
    """Distance along the ray to the plane of the triangle, in 50-digit arithmetic (mpmath):
    an oracle independent of both engines."""
    import mpmath as mp
    with mp.workdps(50):
        o, d, a, b, c = ([mp.mpf(float(x)) for x in p] for p in (o, d, v0, v1, v2))
        e1, e2 = [b[i] - a[i] for i in range(3)], [c[i] - a[i] for i in range(3)]
        n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]]
        return float(sum((a[i] - o[i]) * n[i] for i in range(3)) / sum(d[i] * n[i] for i in range(3)))


def disputed_t(setup, got, ref, limit: int = 200) -> tuple[int, float, float]:
    """For the rays both engines hit whose t differ by more than 1e-5 relative: how many,
    and the largest relative error of each engine's t against :func:`exact_t` of the triangle
    it reported (at most ``limit`` rays are checked)."""
    (t, face), (t_ref, face_ref) = got, ref
    both = (face >= 0) & (face_ref >= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        far = np.flatnonzero(both & (np.abs(t - t_ref) > 1e-5 * np.abs(t_ref)))
    err = {"ours": 0.0, "ref": 0.0}
    for i in far[:limit]:
        for key, tt, f in (("ours", t, face), ("ref", t_ref, face_ref)):
            exact = exact_t(setup.origins[i], setup.directions[i], *setup.mesh.vertices[setup.mesh.faces[f[i]]])
            err[key] = max(err[key], abs(float(tt[i]) - exact) / abs(exact))
    return len(far), err["ours"], err["ref"]


def subset(n: int, k: int) -> np.ndarray:
    """``k`` ray indices spread evenly over the image (the first rows alone would all miss)."""
    return np.linspace(0, n - 1, k).astype(np.intp) if k < n else np.arange(n)


def optional_engine(sec, name, make, ctx):
    why = engines.missing({"trimesh": "rtree", "mitsuba": "mitsuba"}[name])
    if ctx.quick and name == "mitsuba":
        why = "skipped in quick mode"
    if why:
        if f"{name}: {why}" not in sec.notes:
            sec.note(f"{name}: {why}")
        return None
    return sec.attempt(name, make)


def run(sec, ctx):
    tab = sec.table(["mesh", "triangles", "engine", "rays/s", "vs Embree", "hit/miss agree", "t ≤ 1e-5 rel", "max rel t"],
                    caption=f"{ctx.scale.image_size}×{ctx.scale.image_size} primary rays, closest hit, median of runs")
    chart = {}
    for source in ctx.sources:
        for faces in ctx.scale.mesh_faces:
            setup = sec.attempt(f"{label(source)} {faces:,}", lambda: ctx.setup(source, faces))
            if setup is not None:
                measure_mesh(sec, ctx, tab, setup, source, chart, top=faces == max(ctx.scale.mesh_faces),
                             target=RATIO_TARGETS[ctx.scale.mesh_faces.index(faces)])
    if chart:
        sec.chart("meshes_rays.png", "rays/s by engine and mesh (log scale)", lambda ax: draw(ax, chart))


def measure_mesh(sec, ctx, tab, setup, source, chart, top, target):
    o, d, n = setup.origins, setup.directions, len(setup.origins)
    faces = len(setup.mesh.faces)
    fns = {k: (lambda e=e: e.closest(o, d)) for k, e in setup.engines.items()}
    timings = measure(fns, runs=ctx.scale.heavy_runs, warmup=0)   # no JIT or cache to warm
    setup.primary = {k: t.result for k, t in timings.items()}
    ref = setup.primary.get("embree")
    for name, engine in (("trimesh", lambda: engines.Trimesh(setup.mesh)), ("mitsuba", lambda: engines.Mitsuba(setup.mesh))):
        if name == "trimesh" and faces > TRIMESH_MAX_FACES:
            sec.note(f"trimesh at {faces:,} triangles: skipped (R-tree build too slow)")
            continue
        e = optional_engine(sec, name, engine, ctx)
        if e is not None:
            pick = subset(n, (TRIMESH_RAYS // (16 if ctx.quick else 1)) if name == "trimesh" else n)
            t = time_once(lambda: e.closest(o[pick], d[pick]), runs=1 if name == "trimesh" else ctx.scale.heavy_runs)
            timings[name] = t
            setup.primary[name] = t.result
    for name, t in timings.items():
        k = len(t.result[0])
        pick = subset(n, k)
        vs = ratio(timings["embree"], t) if ref is not None and k == n else (
            (k / t.median) / timings["embree"].rate(n) if ref is not None else None)
        agree = agreement(t.result, (ref[0][pick], ref[1][pick])) if ref is not None else (None,) * 3
        sec.row(tab, label(source), faces, name, t.rate(k), vs, *agree)
        chart.setdefault(name, {})[f"{label(source)}\n{faces / 1e3:,.0f}k"] = t.rate(k)
        if ref is not None and (name == "sah" or (top and name in ("median", OLD))):
            sec.figure(f"{name} BVH rays/s vs Embree, {label(source)} {faces:,}", f"{vs:.3f}×",
                       f"≥ {target:g}×" if name == "sah" else "–", vs >= target if name == "sah" else None)
        if name == "sah" and ref is not None:
            sec.figure(f"SAH hit/miss agreement with Embree, {label(source)} {faces:,}", f"{100 * agree[0]:.4f} %",
                       "≥ 99.99 %", agree[0] >= 0.9999)
            sec.figure(f"SAH t within 1e-5 rel. of Embree, {label(source)} {faces:,}",
                       f"{100 * agree[1]:.4f} % (max {agree[2]:.1e})", "all", agree[1] == 1.0)
            count, ours_err, embree_err = disputed_t(setup, t.result, ref)
            if count:
                sec.figure(f"rays where SAH and Embree t differ > 1e-5, {label(source)} {faces:,}: "
                           "error against exact (mpmath) t", f"{count}: ours {ours_err:.1e}, Embree {embree_err:.1e}",
                           "ours ≤ 1e-5", ours_err <= 1e-5)
    if ref is None:
        sec.note("Embree (embreex): not installed; no agreement figures")


def draw(ax, chart):
    groups = list(next(iter(chart.values())).keys())
    width = 0.8 / len(chart)
    for i, (name, vals) in enumerate(chart.items()):
        xs = [groups.index(g) + i * width for g in vals]
        ax.bar(xs, list(vals.values()), width, label=name)
    ax.set_xticks([j + 0.4 - width / 2 for j in range(len(groups))], groups)
    ax.set_yscale("log")
    ax.set_ylabel("rays / s")
    ax.legend()
