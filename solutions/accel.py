"""A mesh ready for tracing: brute force or a BVH, whichever the mesh size makes cheaper.

Below :data:`BRUTE_FORCE_MAX_TRIANGLES` testing every ray against every triangle beats
building and walking a tree (see :func:`measure_crossover` for how it was measured).
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from .bvh import PairIntersector, TraversalStats, build_bvh, closest_hit
from .mesh import Mesh
from .triangle import intersect_triangle, intersect_triangle_mt
from .validate import as_directions, as_limit, as_vectors

# Measured (2 shared cores, numpy 2.4, 320x240 primary rays at random triangle soups) with:
#   python -c "from solutions.accel import measure_crossover; measure_crossover()"
# After the axis-major gathers the BVH won at every size, from 1 triangle on (best of 5:
# 31 ms against 47 ms at 1, 79 against 87 at 2, 106 against 131 at 4); brute force is kept
# for a single triangle, where a tree has nothing to split.
BRUTE_FORCE_MAX_TRIANGLES = 1

_PAIRS_PER_CHUNK = 1 << 20  # brute force: rays x triangles tested per numpy call
# Each thread gets at least this many rays; smaller batches stay on one thread. Measured
# (2 cores, 260k-triangle bumpy sphere): two threads lose below ~40k rays (GIL contention
# between the many small numpy calls), win 1.27x at 64k and 1.4-1.9x at 512x512.
THREADED_MIN_RAYS = 1 << 15


def triangle_boxes(mesh: Mesh) -> tuple[NDArray, NDArray]:
    """``(lo, hi)``, each (F, 3): the bounding box of every face, what :func:`build_bvh` takes."""
    v0, v1, v2 = mesh.triangles()
    return np.minimum(np.minimum(v0, v1), v2), np.maximum(np.maximum(v0, v1), v2)


def triangle_corners(mesh: Mesh, dtype=np.float64) -> NDArray:
    """(9, F): the corners of every face, axis-major (rows: v0 xyz, v1 xyz, v2 xyz), the
    layout :func:`pair_intersector` gathers from."""
    v0, v1, v2 = mesh.triangles()
    return np.ascontiguousarray(np.concatenate([v0, v1, v2], axis=1).T, dtype=dtype)


def pair_intersector(corners: NDArray, origins: NDArray, directions: NDArray, test=intersect_triangle,
                     **limits) -> PairIntersector:
    """``intersect(ray, prim)`` for :func:`closest_hit`: ``test`` (a ray-triangle test such as
    :func:`intersect_triangle`, called with ``limits``) on the pairs named by two index arrays.

    Gathers are axis-major, (3, K) and (9, K) viewed as (K, 3): each coordinate of the pairs is
    contiguous, which numpy's arithmetic runs much faster on. Rays that all start at one point
    (camera rays) pass that point once and let broadcasting do the rest, instead of a gather
    per pair."""
    one_origin = len(origins) > 0 and bool((origins == origins[0]).all())
    o = np.array(origins[0]) if one_origin else origins.T.copy()
    d = directions.T.copy()

    def intersect(ray, prim):
        c = np.take(corners, prim, axis=1)
        o_ray = o if one_origin else np.take(o, ray, axis=1).T
        return test(o_ray, np.take(d, ray, axis=1).T, c[0:3].T, c[3:6].T, c[6:9].T, **limits)
    return intersect


class MeshIntersector:
    """Closest-hit and any-hit queries on one mesh.

    ``accel`` is ``"auto"`` (brute force up to the crossover, BVH above), ``"bvh"`` or
    ``"brute"``; ``method`` is ``"watertight"`` or ``"mt"`` (Moller-Trumbore). BVH queries
    on large batches run on ``threads`` threads (default ``os.cpu_count()``, 1: none), one
    contiguous slice of rays each; numpy releases the GIL in most of the traversal's work."""

    def __init__(self, mesh: Mesh, accel: str = "auto", method: str = "watertight",
                 bvh_method: str = "sah", leaf_size: int = 4, threads: int | None = None) -> None:
        if accel not in ("auto", "bvh", "brute"):
            raise ValueError(f"accel: expected 'auto', 'bvh' or 'brute', got {accel!r}")
        if method not in ("watertight", "mt"):
            raise ValueError(f"method: expected 'watertight' or 'mt', got {method!r}")
        self.mesh = mesh
        self.method = method
        self._test = intersect_triangle if method == "watertight" else intersect_triangle_mt
        self._corners = triangle_corners(mesh)
        n_faces = self._corners.shape[1]
        if accel == "auto":
            accel = "brute" if n_faces <= BRUTE_FORCE_MAX_TRIANGLES else "bvh"
        self.accel = accel
        self.bvh = None
        if accel == "bvh":
            self.bvh = build_bvh(*triangle_boxes(mesh), method=bvh_method, leaf_size=leaf_size)
        self.threads = threads or os.cpu_count() or 1
        self.last_stats: TraversalStats | None = None

    def _traverse(self, o, d, t_min, t_max, stop_at_first):
        """:func:`closest_hit` over the BVH, split into one slice of rays per thread."""
        n = min(self.threads, len(o) // THREADED_MIN_RAYS) if self.threads > 1 else 1
        if n <= 1:
            return closest_hit(self.bvh, o, d, self._pair_intersector(o, d, t_min), t_min, t_max,
                               stop_at_first=stop_at_first)
        bounds = np.linspace(0, len(o), n + 1).astype(int)
        with ThreadPoolExecutor(n) as pool:
            parts = list(pool.map(lambda s: closest_hit(
                self.bvh, o[s], d[s], self._pair_intersector(o[s], d[s], t_min), t_min, t_max[s],
                stop_at_first=stop_at_first), [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]))
        t, face, u, v = (np.concatenate(a) for a in zip(*(p[:4] for p in parts)))
        stats = TraversalStats(np.concatenate([p[4].nodes_visited for p in parts]),
                               np.concatenate([p[4].prims_tested for p in parts]))
        return t, face, u, v, stats

    def _pair_intersector(self, origins, directions, t_min):
        return pair_intersector(self._corners, origins, directions, self._test, t_min=t_min)

    def _brute(self, origins, directions, t_min, t_max):
        """Every ray against every face, in chunks of rays: ``(t, face, u, v)``."""
        n_rays, n_faces = len(origins), self._corners.shape[1]
        t = np.full(n_rays, np.inf, dtype=origins.dtype)
        face = np.full(n_rays, -1, dtype=np.intp)
        u, v = np.zeros_like(t), np.zeros_like(t)
        if n_faces:
            step = max(1, _PAIRS_PER_CHUNK // n_faces)
            intersect = self._pair_intersector(origins, directions, t_min)
            for s in range(0, n_rays, step):
                # Flat (ray, face) pairs: numpy is much faster on (K, 3) rows than on
                # broadcast (n, 1, 3) x (1, F, 3) shapes.
                rays = np.arange(s, min(n_rays, s + step))
                tt, uu, vv = (a.reshape(len(rays), n_faces) for a in
                              intersect(np.repeat(rays, n_faces), np.tile(np.arange(n_faces), len(rays))))
                tt = np.where(tt < t_max[rays, None], tt, np.inf)
                j = np.argmin(tt, axis=1)
                k = np.arange(len(j))
                t[rays] = tt[k, j]
                hit = np.isfinite(tt[k, j])
                face[rays] = np.where(hit, j, -1)
                # a hit beyond t_max is a miss: u = v = 0, as from the BVH
                u[rays], v[rays] = np.where(hit, uu[k, j], 0), np.where(hit, vv[k, j], 0)
        stats = TraversalStats(np.zeros(n_rays, dtype=np.int64), np.full(n_rays, n_faces, dtype=np.int64))
        return t, face, u, v, stats

    def _rays(self, origins, directions, t_min, t_max):
        """Rays flattened to (N, 3); one origin is shared by all directions; checked limits."""
        o = as_vectors("origins", origins).reshape(-1, 3)
        d = as_directions("directions", directions, dtype=o.dtype).reshape(-1, 3)
        if len(o) == 1 and len(d) != 1:
            o = np.broadcast_to(o, d.shape)
        elif len(o) != len(d):
            raise ValueError(f"directions: {len(d)} rays but {len(o)} origins")
        as_limit("t_min", t_min)
        t_max = as_limit("t_max", t_max, o.dtype)
        if t_max.size not in (1, len(d)):
            raise ValueError(f"t_max: expected one value or one per ray ({len(d)}), got shape {t_max.shape}")
        return o, d, np.array(np.broadcast_to(t_max.reshape(-1) if t_max.size > 1 else t_max, (len(d),)))

    def closest(self, origins: NDArray, directions: NDArray, t_min: float = 0.0,
                t_max: float | NDArray = np.inf) -> tuple[NDArray, NDArray[np.intp], NDArray, NDArray]:
        """``(t, face, u, v)`` for each ray, each (N,): rays ``(..., 3)`` are flattened, and one
        origin may serve every direction. ``face = -1`` on a miss; work counters in
        ``self.last_stats``."""
        o, d, t_max = self._rays(origins, directions, t_min, t_max)
        if self.accel == "brute":
            t, face, u, v, self.last_stats = self._brute(o, d, t_min, t_max)
        else:
            t, face, u, v, self.last_stats = self._traverse(o, d, t_min, t_max, stop_at_first=False)
        return t, face, u, v

    def occluded(self, origins: NDArray, directions: NDArray, t_min: float = 0.0,
                 t_max: float | NDArray = np.inf) -> NDArray[np.bool_]:
        """Any hit in ``(t_min, t_max)`` for each ray."""
        o, d, t_max = self._rays(origins, directions, t_min, t_max)
        if self.accel == "brute":
            t, _, _, _, self.last_stats = self._brute(o, d, t_min, t_max)
            return np.isfinite(t)
        _, face, _, _, self.last_stats = self._traverse(o, d, t_min, t_max, stop_at_first=True)
        return face >= 0


def measure_crossover(sizes=(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 4096),
                      width: int = 320, height: int = 240, repeat: int = 3, seed: int = 0) -> list[dict]:
    """Time build + closest hit of a ``width x height`` batch of primary rays, brute force
    against BVH, on random triangle soups of each size in front of a pinhole; prints a table."""
    rng = np.random.default_rng(seed)
    xs = (np.arange(width) + 0.5) / width * 2 - 1
    ys = (np.arange(height) + 0.5) / height * 2 - 1
    x, y = np.meshgrid(xs, ys)
    directions = np.stack([x, y * height / width, -np.full_like(x, 1.5)], axis=-1).reshape(-1, 3)
    origins = np.zeros_like(directions)
    rows = []
    for n in sizes:
        centres = rng.uniform(-1, 1, (n, 3)) * [1, 0.75, 0.5] + [0, 0, -3]
        size = 1.0 / np.sqrt(n)
        vertices = (centres[:, None] + rng.normal(0, size, (n, 3, 3))).reshape(-1, 3)
        mesh = Mesh(vertices, np.arange(3 * n).reshape(-1, 3))
        row = {"triangles": n}
        for accel in ("brute", "bvh"):
            best = np.inf
            for _ in range(repeat):
                start = time.perf_counter()
                MeshIntersector(mesh, accel=accel).closest(origins, directions)
                best = min(best, time.perf_counter() - start)
            row[accel] = best
        rows.append(row)
        print(f"{n:6d} triangles  brute {row['brute'] * 1e3:8.1f} ms  bvh {row['bvh'] * 1e3:8.1f} ms", flush=True)
    return rows
