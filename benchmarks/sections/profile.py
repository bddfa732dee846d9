"""2b. Where the traversal's time goes, measured: a cost model from the work counters.

The SAH traversal of the largest default mesh is timed on one thread, and the two numpy
kernels it is made of are timed alone on large contiguous arrays: the slab test (per box)
and the watertight triangle test (per ray-triangle pair). The nodes visited and triangles
tested per ray, times those costs, give what the arithmetic alone takes; the remainder is
the bookkeeping of a numpy traversal (stacks, gathers, compaction). The kernels are those
of the binary float64 walk; the library's wave tests four child boxes per gather in float32
with a float32 pre-test of the triangles, so for it this model is not a ceiling (it measures
above it) but a price list of the float64 kernels.
"""
from __future__ import annotations

import numpy as np

from solutions.aabb import intersect_aabb, safe_inverse
from solutions.accel import THREADED_MIN_RAYS
from solutions.triangle import intersect_triangle

from .. import engines
from ..timing import measure
from ..workloads import DEFAULT_SOURCE, label

KEY = "profile"
TITLE = "2b. Where the traversal's time goes"
TARGET = "a measured breakdown (not a guess) of what limits the rays/s against Embree"
KERNEL_BATCH = 1 << 16   # pairs per kernel call: the size of the traversal's busy iterations


def kernel_costs(setup, runs: int, dtype=np.float64) -> tuple[float, float]:
    """Seconds per box test and per triangle test, on ``KERNEL_BATCH`` real rays and
    boxes/triangles converted to ``dtype``."""
    rng = np.random.default_rng(0)
    n = len(setup.origins)
    ray = rng.integers(0, n, KERNEL_BATCH)
    # Axis-major (3, K) then viewed as (K, 3), as the traversal gathers them
    o = setup.origins[ray].T.copy().T
    inv = safe_inverse(setup.directions[ray]).T.copy().T
    d = setup.directions[ray].T.copy().T
    bvh = setup.engines["sah"].isect.bvh
    node = rng.integers(0, len(bvh.count), KERNEL_BATCH)
    lo, hi = bvh.bounds_min[node].T.copy().T, bvh.bounds_max[node].T.copy().T
    v0, v1, v2 = setup.mesh.triangles()
    face = rng.integers(0, len(v0), KERNEL_BATCH)
    a, b, c = (v[face].T.copy().T for v in (v0, v1, v2))
    o, inv, d, lo, hi, a, b, c = (x.astype(dtype, copy=False) for x in (o, inv, d, lo, hi, a, b, c))
    t = measure({"box": lambda: intersect_aabb(o, inv, lo, hi, 0.0, np.inf),
                 "tri": lambda: intersect_triangle(o, d, a, b, c)}, runs=max(5, runs))
    return t["box"].median / KERNEL_BATCH, t["tri"].median / KERNEL_BATCH


def run(sec, ctx):
    faces = max(ctx.scale.mesh_faces)
    setup = ctx.setup(DEFAULT_SOURCE, faces)
    ours = setup.engines["sah"].isect
    o, d, n = setup.origins, setup.directions, len(setup.origins)
    threads = ours.threads

    def closest(k):
        ours.threads = k
        try:
            return ours.closest(o, d)
        finally:
            ours.threads = threads
    fns = {"1 thread": lambda: closest(1), f"{threads} threads": lambda: closest(threads)}
    if engines.missing("embreex") is None:
        emb = setup.engines["embree"]
        fns["embree"] = lambda: emb.closest(o, d)
    timed = measure(fns, runs=ctx.scale.heavy_runs, warmup=1)
    stats = ours.last_stats  # the same counts on any number of threads
    boxes, pairs = int(stats.nodes_visited.sum()), int(stats.prims_tested.sum())
    box_s, tri_s = kernel_costs(setup, ctx.runs)
    one = timed["1 thread"].median
    box_total, tri_total = boxes * box_s, pairs * tri_s
    rest = max(0.0, one - box_total - tri_total)
    tab = sec.table(["part (one thread)", "count per ray", "ns each", "ms", "share"],
                    caption=f"{label(DEFAULT_SOURCE)} {len(setup.mesh.faces):,} triangles, "
                            f"{ctx.scale.image_size}² primary rays, SAH BVH; kernels timed alone on "
                            f"{KERNEL_BATCH:,} contiguous pairs")
    sec.row(tab, "slab tests (box arithmetic)", boxes / n, 1e9 * box_s, 1e3 * box_total, box_total / one)
    sec.row(tab, "watertight triangle tests", pairs / n, 1e9 * tri_s, 1e3 * tri_total, tri_total / one)
    sec.row(tab, "the rest: stacks, gathers, compaction", None, None, 1e3 * rest, rest / one)
    sec.row(tab, "total traversal", None, None, 1e3 * one, 1.0)
    speedup = one / timed[f"{threads} threads"].median
    if n < 2 * THREADED_MIN_RAYS:
        speedup = 1.0
        sec.note(f"{n:,} rays: too few to split across threads (THREADED_MIN_RAYS = {THREADED_MIN_RAYS:,})")
    else:
        sec.figure(f"thread speed-up ({threads} threads)", f"{speedup:.2f}×")
    ceiling = n / (box_total + tri_total) * speedup
    sec.figure("float64 kernels alone (binary-walk model, all threads)", f"{ceiling / 1e3:,.0f}k rays/s")
    if "embree" in timed:
        embree = timed["embree"].rate(n)
        sec.figure("float64 kernels alone vs Embree", f"{ceiling / embree:.3f}×")
        sec.note(f"Embree in the same run: {embree / 1e6:.2f}M rays/s (one thread). Even with no "
                 f"bookkeeping at all, the numpy kernels for the nodes and triangles a ray visits "
                 f"cost {1e9 * (box_total + tri_total) / n:,.0f} ns per ray on one thread.")
    bars = {"ours (SAH BVH)": n / timed[f"{threads} threads"].median, "float64 kernels alone": ceiling}
    if "embree" in timed:
        bars["Embree (1 thread)"] = timed["embree"].rate(n)
    split = {"slab tests": box_total, "triangle tests": tri_total, "stacks, gathers, compaction": rest}
    sec.chart("profile.png", "left: where one thread's traversal time goes; right: rays/s of ours, of the "
              "kernels alone, and of Embree", lambda axes: draw(axes, split, bars), ncols=2)
    box32, tri32 = kernel_costs(setup, ctx.runs, np.float32)
    sec.note(f"The same kernels in float32: {1e9 * box32:.0f} ns per box and {1e9 * tri32:.0f} ns per "
             f"triangle pair (float64: {1e9 * box_s:.0f} and {1e9 * tri_s:.0f}).")


def draw(axes, split, bars):
    left, right = axes
    bottom = 0.0
    for i, (name, seconds) in enumerate(split.items()):
        left.bar(["one thread"], [1e3 * seconds], bottom=[bottom], color=f"C{i}", label=name)
        bottom += 1e3 * seconds
    left.set_ylabel("ms")
    left.legend(fontsize=8)
    names = list(bars)
    right.bar(names, list(bars.values()), color=["C0", "C2", "C7"][:len(names)])
    if "Embree (1 thread)" in bars:
        right.axhline(bars["Embree (1 thread)"] / 3, color="k", ls="--", lw=1, label="target: 1/3 of Embree")
        right.legend(fontsize=8)
    right.set_yscale("log")
    right.set_ylabel("rays / s")
    right.tick_params(axis="x", labelrotation=15)
