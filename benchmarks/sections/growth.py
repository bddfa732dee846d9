"""5. Cost growth from tens to a million triangles: brute force against median and SAH BVHs,
and the size below which brute force wins (``solutions.accel.BRUTE_FORCE_MAX_TRIANGLES``)."""
from __future__ import annotations

import numpy as np

from .. import engines
from ..timing import measure
from solutions.mesh import Mesh

from ..workloads import growth_sizes, mesh_rays

KEY = "growth"
TITLE = "5. Cost growth and the brute-force crossover"
TARGET = "the measured crossover agrees with `solutions.accel.BRUTE_FORCE_MAX_TRIANGLES`"
PREVIEW_RAYS = 320 * 240
METHODS = ("brute", "median", "sah")
SMALL = [-1, -2, -4, -8]   # triangle counts below the smallest icosphere, as -count
ACCEL = {"brute": ("brute", "sah"), "median": ("bvh", "median"), "sah": ("bvh", "sah")}  # (accel, bvh_method)


def sized_mesh(n: int, make_mesh):
    """Below 20 triangles the first ``-n`` faces of the 20-face icosphere, else the icosphere of frequency ``n``."""
    if n > 0:
        return make_mesh("icosphere", frequency=n)
    ico = make_mesh("icosphere", frequency=1)
    return Mesh(ico.vertices, ico.faces[:-n])


def brute_ray_count(faces: int, quick: bool) -> int:
    """Brute force tests every triangle: cap rays x triangles so a size costs a few seconds
    at most; 0 (skip) once fewer than 16 rays would fit."""
    n = int((2e6 if quick else 3e6) // faces)
    return n if n >= 16 else 0


def run(sec, ctx):
    from solutions.accel import BRUTE_FORCE_MAX_TRIANGLES
    from solutions.mesh import make_mesh
    tab = sec.table(["triangles", "method", "build ms", "rays/s", "rays timed", "320×240 frame ms (build + trace)"])
    data = {m: {} for m in METHODS}
    for n in SMALL + growth_sizes(ctx.quick):
        mesh = sec.attempt(f"{n} triangles", lambda: sized_mesh(n, make_mesh))
        got = mesh and sec.attempt(f"{20 * n * n} triangles", lambda: measure_size(ctx, mesh))
        for m, (build, rate, n) in (got or {}).items():
            data[m][len(mesh.faces)] = (build, rate)
            sec.row(tab, len(mesh.faces), m, 1e3 * build, rate, n, 1e3 * (build + PREVIEW_RAYS / rate))
    if len(data["brute"]) < 2 or len(data["sah"]) < 2:
        return
    report_crossover(sec, data, BRUTE_FORCE_MAX_TRIANGLES)
    sec.chart("growth_rays.png", "rays/s against triangles (log–log)", lambda ax: draw(ax, data, 1, "rays / s"))
    sec.chart("growth_build.png", "build time against triangles (log–log)",
              lambda ax: draw(ax, {m: data[m] for m in ("median", "sah")}, 0, "build s"))


def measure_size(ctx, mesh) -> dict:
    faces = len(mesh.faces)
    o, d = mesh_rays(mesh, 48 if ctx.quick else 128)
    runs = ctx.scale.heavy_runs
    builds = measure({m: (lambda m=m: engines.Ours(mesh, *ACCEL[m])) for m in METHODS},
                     runs=runs, warmup=0)
    counts = {m: len(o) for m in METHODS}
    counts["brute"] = min(len(o), brute_ray_count(faces, ctx.quick))
    pick = {m: np.linspace(0, len(o) - 1, k).astype(np.intp) for m, k in counts.items() if k}
    traces = measure({m: (lambda m=m: builds[m].result.closest(o[pick[m]], d[pick[m]])) for m in pick},
                     runs=runs, warmup=0)
    return {m: (builds[m].median if m != "brute" else 0.0, traces[m].rate(counts[m]), counts[m]) for m in pick}


def crossover(sizes, brute_cost, bvh_cost) -> float | None:
    """Triangle count where the two cost curves cross (log-log interpolation), or None."""
    diff = np.log(np.asarray(bvh_cost)) - np.log(np.asarray(brute_cost))
    for i in range(1, len(sizes)):
        if diff[i - 1] > 0 >= diff[i]:
            f = diff[i - 1] / (diff[i - 1] - diff[i])
            return float(np.exp(np.log(sizes[i - 1]) + f * (np.log(sizes[i]) - np.log(sizes[i - 1]))))
    return None if diff[0] > 0 else float(sizes[0])


def report_crossover(sec, data, constant):
    sizes = sorted(set(data["brute"]) & set(data["sah"]))
    brute_ray = [1 / data["brute"][s][1] for s in sizes]
    per_ray = crossover(sizes, brute_ray, [1 / data["sah"][s][1] for s in sizes])
    frame = crossover(sizes, [PREVIEW_RAYS * c for c in brute_ray],
                      [data["sah"][s][0] + PREVIEW_RAYS / data["sah"][s][1] for s in sizes])
    txt = lambda x: ("not reached" if x is None else f"≤ {x:,.0f} triangles (the BVH wins at every size)"
                     if x <= sizes[0] else f"≈ {x:,.0f} triangles")
    sec.figure("crossover, trace only (per ray)", txt(per_ray))
    ok = frame is not None and (frame / 2 <= constant <= frame * 2 or (frame <= sizes[0] and constant <= 2 * sizes[0]))
    sec.figure("crossover, SAH build + one 320×240 frame", txt(frame),
               f"BRUTE_FORCE_MAX_TRIANGLES = {constant} (within 2×)", ok if frame else None)


def draw(ax, data, idx, ylabel):
    for m, vals in data.items():
        xs = sorted(vals)
        ax.loglog(xs, [vals[x][idx] for x in xs], "o-", label=m)
    ax.set_xlabel("triangles")
    ax.set_ylabel(ylabel)
    ax.legend()
