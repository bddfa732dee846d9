"""3. BVH build: time, quality (SAH cost, work per ray), size and peak memory at ~1M triangles."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..timing import time_once
from ..workloads import ROOT, label

KEY = "build"
TITLE = "3. BVH build"
TARGET = "SAH build plus widening to the 4-wide tree of ~1M triangles < 2 s"
SAH_BUILD_TARGET_S = 2.0


def bvh_bytes(bvh) -> int:
    return sum(a.nbytes for a in (bvh.bounds_min, bvh.bounds_max, bvh.left, bvh.first, bvh.count, bvh.order))


def wide_bytes(isect) -> int:
    """The 4-wide tree (float64 boxes, children, leaves) and its float32 frame (boxes, triangles)."""
    w, f = isect.wide, isect._last_frame
    return sum(a.nbytes for a in (w.boxes, w.child, w.first, w.count)) + (f.boxes.nbytes + f.tris.nbytes if f else 0)


def peak_memory(setup, method: str) -> dict | None:
    """Build + trace in a fresh interpreter, so earlier sections' memory does not count."""
    with tempfile.TemporaryDirectory() as td:
        path = Path(td) / "mesh.npz"
        np.savez(path, vertices=setup.mesh.vertices, faces=setup.mesh.faces,
                 origins=setup.origins, directions=setup.directions)
        r = subprocess.run([sys.executable, "-m", "benchmarks.peak_memory", str(path), method],
                           capture_output=True, text=True, cwd=ROOT, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "peak_memory failed")
    return json.loads(r.stdout.strip().splitlines()[-1])


def run(sec, ctx):
    from solutions.accel import widen
    from solutions.bvh import sah_cost
    faces = max(ctx.scale.mesh_faces)
    tab = sec.table(["mesh", "triangles", "build", "build + widen s (median)", "of which widen s", "SAH cost",
                     "boxes/ray", "tris/ray", "BVH bytes/tri", "wide tree + frame bytes/tri", "peak RSS MB",
                     "RSS over input MB", "traced peak MB"])
    for source in ctx.sources:
        setup = sec.attempt(f"{label(source)} {faces:,}", lambda: ctx.setup(source, faces))
        if setup is None:
            continue
        for method in ("median", "sah"):
            row = sec.attempt(f"{method} build stats", lambda: method_row(setup, method, sah_cost))
            mem = sec.attempt(f"{method} peak memory", lambda: peak_memory(setup, method)) or {}
            if row is None:
                continue
            build_s = setup.build_times[method].median
            widen_s = time_once(lambda: widen(setup.engines[method].isect.bvh), runs=ctx.scale.heavy_runs).median
            sec.row(tab, label(source), len(setup.mesh.faces), method, build_s, widen_s, *row,
                    mem.get("rss_peak_mb"), mem.get("rss_peak_mb", 0) - mem.get("rss_loaded_mb", 0) if mem else None,
                    mem.get("traced_peak_mb"))
            if method == "sah":
                sec.figure(f"SAH build + widening, {label(source)} {len(setup.mesh.faces):,}", f"{build_s:.2f} s",
                           f"< {SAH_BUILD_TARGET_S:g} s", build_s < SAH_BUILD_TARGET_S)
        if "embree" in setup.build_times:
            sec.note(f"Embree build (embreex, float32, {label(source)}): "
                     f"{setup.build_times['embree'].median:.3f} s")
    sec.note("build + widen: MeshIntersector's construction (binned SAH or median build, then the collapse "
             "to the 4-wide tree); boxes/ray (the four child boxes of each wide node visited) and tris/ray "
             "(float32 pre-tests): mean over the primary rays of section 2; "
             "peak memory: build + trace of those rays in a fresh process")


def method_row(setup, method: str, sah_cost):
    engine = setup.engines[method]
    if method not in setup.primary:
        setup.primary[method] = engine.closest(setup.origins, setup.directions)
    isect = engine.isect
    stats, bvh = isect.last_stats, isect.bvh
    return (sah_cost(bvh), float(np.mean(stats.nodes_visited)), float(np.mean(stats.prims_tested)),
            bvh_bytes(bvh) / len(setup.mesh.faces), wide_bytes(isect) / len(setup.mesh.faces))
