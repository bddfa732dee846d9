"""4. Secondary rays on the mesh scene: any-hit shadow rays and mirror rays from the primary hits."""
from __future__ import annotations

import numpy as np

from ..timing import measure, ratio
from ..workloads import label, light_position

KEY = "shadows"
TITLE = "4. Shadow and secondary rays"
TARGET = "ours ≥ 0.2× Embree's rays/s on the same rays at ~260k triangles (issue 13)"
RATIO_TARGET = 0.2


def secondary_rays(setup):
    """From the primary hits (our SAH BVH): shadow rays to a point light and mirror rays,
    both started with the robust offset (of float32, Embree's precision). Returns (shadow (o, d, t_max), mirror (o, d))."""
    from solutions.offset import offset_robust
    from solutions.optics import reflect
    from solutions.triangle import triangle_normals
    if "sah" not in setup.primary:
        setup.primary["sah"] = setup.engines["sah"].closest(setup.origins, setup.directions)
    t, face = setup.primary["sah"]
    hit = face >= 0
    o, d, f = setup.origins[hit], setup.directions[hit], face[hit]
    p = o + t[hit, None] * d
    tri = setup.mesh.vertices[setup.mesh.faces[f]]
    n = triangle_normals(tri[:, 0], tri[:, 1], tri[:, 2])
    n = np.where((np.sum(n * d, axis=1) > 0)[:, None], -n, n)
    scale = float(np.abs(setup.mesh.vertices).max())
    to_light = light_position(setup.mesh) - p
    dist = np.linalg.norm(to_light, axis=1)
    ls = to_light / dist[:, None]
    r = reflect(d, n)
    # Offsets sized for float32, Embree's precision, so that every engine gets the same rays.
    f32 = lambda *a: (x.astype(np.float32) for x in a)
    start = lambda p, n, w: offset_robust(*f32(p, n, w), scale).astype(np.float64)
    return (start(p, n, ls), ls, dist), (start(p, n, r), r)


def run(sec, ctx):
    tab = sec.table(["mesh", "triangles", "rays", "engine", "rays/s", "vs Embree", "agree with Embree"])
    for source in ctx.sources:
        for faces in ctx.scale.mesh_faces:
            setup = sec.attempt(f"{label(source)} {faces:,}", lambda: ctx.setup(source, faces))
            rays = setup and sec.attempt("secondary rays", lambda: secondary_rays(setup))
            if rays:
                small = faces == min(ctx.scale.mesh_faces)
                measure_kind(sec, ctx, tab, setup, "shadow (any hit)", rays[0], True, small)
                measure_kind(sec, ctx, tab, setup, "mirror (closest)", rays[1], False, small)


def engines_of(setup):
    """Our SAH BVH and Embree (the median BVH is compared in sections 2 and 3)."""
    return [(k, e) for k, e in setup.engines.items() if k != "median"]


def measure_kind(sec, ctx, tab, setup, kind, rays, occluded, small):
    if occluded:
        o, d, tmax = rays
        fns = {k: (lambda e=e: e.occluded(o, d, 0.0, tmax)) for k, e in engines_of(setup)}
    else:
        o, d = rays
        fns = {k: (lambda e=e: e.closest(o, d)[1] >= 0) for k, e in engines_of(setup)}
    timings = measure(fns, runs=ctx.scale.heavy_runs, warmup=0)
    ref = timings.get("embree")
    mesh = label(setup.source)
    for name, t in timings.items():
        vs = ratio(ref, t) if ref else None
        agree = float(np.mean(t.result == ref.result)) if ref else None
        sec.row(tab, mesh, len(setup.mesh.faces), kind, name, t.rate(len(o)), vs, agree)
        if name == "sah" and ref:
            sec.figure(f"SAH {kind} vs Embree, {mesh} {len(setup.mesh.faces):,}", f"{vs:.3f}×",
                       f"≥ {RATIO_TARGET:g}×" if small else "–", vs >= RATIO_TARGET if small else None)

