"""A mesh ready for tracing: brute force or a BVH, whichever the mesh size makes cheaper.

Below :data:`BRUTE_FORCE_MAX_TRIANGLES` testing every ray against every triangle beats
building and walking a tree (see :func:`measure_crossover` for how it was measured).

The tree is chapter 06's binary SAH tree (:func:`~solutions.bvh.build_bvh`) collapsed to four
children per node (:func:`widen`) and walked as a wave (:func:`wide_hits`): no stack per ray,
float32 boxes and a float32 pre-test, and the exact ray-triangle test deciding every pair the
pre-test cannot rule out. (Chapter 06's own ``closest_hit`` walks the binary tree with a stack
per ray: the version to learn from.)
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .bvh import BVH, PairIntersector, TraversalStats, build_bvh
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


# --- the fast path: a 4-wide tree walked as a wave ------------------------------------------

WIDTH = 4        # children per node of the wide tree
_MISS = np.iinfo(np.int32).max   # the key of a child box the ray misses
# Float32 pre-test of a ray-triangle pair (see _leaf_pairs): a pair goes on to the exact test
# unless float32 says it misses by more than these margins. Measured on the 1M-triangle bunny:
# float32 Moller-Trumbore is off by up to ~1e-5 in barycentric units there.
_BARY_MARGIN = 1e-4
_T_MARGIN = 1e-3        # relative, on t
_GRAZING = 1e-3         # |cos| of the angle between ray and triangle plane below which float32 is not trusted
# On top of those, a bound on float32's own error for the pair: 16 eps R |d| L / |det|, with R
# the reach of rays and mesh from the frame's centre and L the triangle's longest edge (the
# error of s . (d x e2) over det): large for small triangles seen from afar.
_ERROR_FACTOR = 16 * float(np.finfo(np.float32).eps)


@dataclass
class WideBVH:
    """A 4-wide tree collapsed from a binary :class:`~solutions.bvh.BVH`: M nodes, L leaves.

    Node ``m`` keeps its (up to) four children's boxes in one row of ``boxes`` (M, 24),
    axis-major: min x of children 0-3, min y, min z, max x, max y, max z (an empty slot, or the
    root of a tree without primitives, holds NaN, which every ray misses), so a ray fetches all four
    boxes with one gather. ``child`` (M, 4) int32: a child ``c >= 0`` is node ``c``, ``c < 0``
    is leaf ``~c``. Leaf ``l`` holds the faces ``order[first[l]:first[l] + count[l]]``."""
    boxes: NDArray[np.float64]        # (M, 24)
    child: NDArray[np.int32]          # (M, 4)
    first: NDArray[np.int64]          # (L,)
    count: NDArray[np.int64]          # (L,)
    order: NDArray[np.int64]          # (P,) face indices in leaf order


def widen(bvh: BVH) -> WideBVH:
    """Collapse a binary tree into a 4-wide one, top down: each wide node starts as one binary
    node and opens, up to three times, its interior child of largest surface area (replacing
    it by its two children). Every primitive stays in exactly one leaf, every box is a binary
    node's box, so a wide child's box contains everything below it."""
    if not isinstance(bvh, BVH):
        raise TypeError(f"bvh: expected a BVH (solutions.bvh.build_bvh), got {type(bvh).__name__}")
    left = bvh.left.astype(np.intp)
    ext = np.maximum(bvh.bounds_max - bvh.bounds_min, 0)
    area = ext[:, 0] * ext[:, 1] + ext[:, 1] * ext[:, 2] + ext[:, 2] * ext[:, 0]
    openable = np.where(left >= 0, area, -1.0)   # -1: a leaf, never opened
    boxes, child, leaves = [], [], []
    front = np.array([0], dtype=np.intp)          # the binary node each wide node starts from
    n_nodes = n_leaves = 0
    while front.size:
        w = front.size
        slots = np.full((w, WIDTH), -1, dtype=np.intp)
        slots[:, 0] = front
        filled = np.ones(w, dtype=np.intp)
        rows = np.arange(w)
        for _ in range(WIDTH - 1):
            a = np.where(slots >= 0, np.take(openable, slots), -1.0)
            j = np.argmax(a, axis=1)
            go = np.flatnonzero(a[rows, j] >= 0)
            b = slots[go, j[go]]
            slots[go, j[go]] = left[b]
            slots[go, filled[go]] = left[b] + 1
            filled[go] += 1
        used = slots >= 0
        inner = used & (np.take(left, slots) >= 0)
        leaf = used & ~inner
        code = np.zeros((w, WIDTH), dtype=np.int64)
        n_inner, n_leaf = int(inner.sum()), int(leaf.sum())
        code[inner] = n_nodes + w + np.arange(n_inner)     # row-major: the next level's order
        code[leaf] = ~(n_leaves + np.arange(n_leaf))
        leaves.append(slots[leaf])
        lo, hi = bvh.bounds_min[np.maximum(slots, 0)], bvh.bounds_max[np.maximum(slots, 0)]   # (w, 4, 3)
        empty = ~used[..., None] | np.any(lo > hi, axis=2, keepdims=True)
        lo, hi = np.where(empty, np.nan, lo), np.where(empty, np.nan, hi)
        boxes.append(np.concatenate([lo.transpose(0, 2, 1), hi.transpose(0, 2, 1)], axis=1).reshape(w, 6 * WIDTH))
        child.append(code.astype(np.int32))
        n_nodes += w
        n_leaves += n_leaf
        front = slots[inner]
    leaf_node = np.concatenate(leaves)
    return WideBVH(np.concatenate(boxes), np.concatenate(child), bvh.first[leaf_node].astype(np.int64),
                   bvh.count[leaf_node].astype(np.int64), bvh.order)


def _round32(x: NDArray, up: bool) -> NDArray[np.float32]:
    """``x`` in float32, rounded up (``up``) or down: never on the wrong side of ``x``."""
    y = np.asarray(x).astype(np.float32)
    off = (y < x) if up else (y > x)
    return np.where(off, np.nextafter(y, np.float32(np.inf if up else -np.inf)), y)


def _grow(roundings: int) -> np.float32:
    """``1 + 2 gamma(n)`` in float32: widening an exit distance by it keeps every box a ray
    touches in exact arithmetic hit after ``n`` float32 roundings of each distance (Ize 2013)."""
    u = np.finfo(np.float32).eps / 2
    return np.float32(1 + 2 * roundings * u / (1 - roundings * u) + 2 * u)


@dataclass
class WideFrame:
    """What the float32 walk reads, shifted by ``centre`` (the rays' shared origin, or the
    mesh's centre), axis-major so that a gather of columns gives contiguous rows: the boxes
    ``(24, M)`` rounded outwards and grown by ``pad`` (room for the rounding of ray origins),
    and per leaf slot the triangle ``(11, P)``: ``v0 - centre``, ``e1 = v1 - v0``,
    ``e2 = v2 - v0``, ``|e1 x e2|`` and the longest edge's length, all float32."""
    centre: NDArray[np.float64]
    pad: float
    boxes: NDArray[np.float32]
    tris: NDArray[np.float32]
    radius: float       # the farthest vertex from the centre


def wide_frame(wide: WideBVH, corners: NDArray, centre: NDArray, pad: float = 0.0) -> WideFrame:
    """The float32 tree and triangles of ``wide`` as seen from ``centre``; ``corners`` (9, F)
    as :func:`triangle_corners` gives them."""
    c6 = np.tile(np.repeat(centre, WIDTH), 2)
    lo, hi = wide.boxes[:, :3 * WIDTH], wide.boxes[:, 3 * WIDTH:]
    boxes = np.concatenate([_round32(lo - c6[:3 * WIDTH] - pad, up=False),
                            _round32(hi - c6[3 * WIDTH:] + pad, up=True)], axis=1).T
    c = np.take(corners, wide.order, axis=1)
    v0, e1, e2 = c[0:3] - centre[:, None], c[3:6] - c[0:3], c[6:9] - c[0:3]
    n = np.cross(e1, e2, axis=0)
    length = lambda a: np.sqrt(np.sum(a * a, axis=0))
    longest = np.maximum(np.maximum(length(e1), length(e2)), length(e2 - e1))
    tris = np.concatenate([v0, e1, e2, length(n)[None], longest[None]]).astype(np.float32)
    radius = float(np.max(np.abs(c.reshape(3, 3, -1) - centre[None, :, None]), initial=0.0)) * np.sqrt(3)
    return WideFrame(np.asarray(centre, np.float64), pad, np.ascontiguousarray(boxes), tris, radius)


_GROW = _grow(5)   # d rounded, 1/d, the origin's subtraction, the product (and one to spare)


def wide_hits(wide: WideBVH, frame: WideFrame, origins: NDArray, directions: NDArray,
              intersect: PairIntersector, t_min: float, t_max: NDArray, any_hit: bool = False
              ) -> tuple[NDArray, NDArray[np.intp], NDArray, NDArray, TraversalStats]:
    """Closest (or any) hit of every ray ``(N, 3)`` in the wide tree: ``(t, face, u, v, stats)``,
    ``face = -1`` and ``t = inf`` on a miss; ``t_max`` (N,) in the rays' dtype.

    No ray has a stack. Every round, each ray still walking tests the four child boxes of its
    node in float32 (one gather of 24 rows), steps to the nearest child it hits, and puts the
    others it hits into a pool shared by all rays; the slot of a child sits in the two low bits
    of its entry distance's float32 bits, so the nearest child is one integer minimum. A ray
    whose step lands in a leaf tests the leaf's triangles and stops; when no ray walks any
    more, the pool, less the entries farther than their ray's best hit, is the next wave.

    Triangles are first tested in float32 (Moller-Trumbore); a pair goes on to ``intersect``
    (the exact test, in the rays' dtype, which decides) unless float32 says it misses by more
    than ``_BARY_MARGIN`` in barycentrics or ``_T_MARGIN`` in t, or unless the ray grazes the
    triangle's plane. So the hits are the exact test's: as watertight as it is."""
    n_rays = len(origins)
    dtype = origins.dtype
    best = np.array(t_max, dtype=dtype)
    best32 = _round32(best, up=True)
    t_min32 = _round32(t_min, up=False)
    face = np.full(n_rays, -1, dtype=np.intp)
    best_u, best_v = np.zeros(n_rays, dtype=dtype), np.zeros(n_rays, dtype=dtype)
    # Rays axis-major in float32: direction, 1/d (a zero component gives +-1e30, not inf: no
    # 0 * inf = NaN for a ray lying in a slab's plane), origin relative to the frame's centre.
    d32 = np.ascontiguousarray(directions.T, dtype=np.float32)
    tiny = np.float32(1e-30)
    inv = np.float32(1) / np.where(np.abs(d32) < tiny, np.copysign(tiny, d32), d32)
    shared = n_rays > 0 and bool(np.all(origins == frame.centre))
    o32 = None if shared else np.ascontiguousarray((origins - frame.centre).T, dtype=np.float32)
    d_len = np.sqrt(np.sum(d32 * d32, axis=0))
    reach = 0.0 if shared or n_rays == 0 else float(np.max(np.abs(o32)))
    error_scale = np.float32(_ERROR_FACTOR * np.sqrt(3) * (reach + frame.radius))
    child = np.ascontiguousarray(wide.child.T, dtype=np.intp)     # (4, M): slot-major, as the keys
    slot = np.arange(WIDTH, dtype=np.int32)[:, None]
    visits, tested = [], []      # ray of every node visit and of every pair tested: the counters

    def child_keys(ray, node):
        """(4, K) int32: entry distance of each child box with its slot in the low bits; _MISS."""
        b = np.take(frame.boxes, node, axis=1)
        i = np.take(inv, ray, axis=1)
        planes = []
        for a in range(3):
            lo, hi = b[WIDTH * a:WIDTH * (a + 1)], b[WIDTH * (3 + a):WIDTH * (4 + a)]
            if o32 is not None:
                o = np.take(o32[a], ray)
                lo, hi = lo - o, hi - o
            planes.append((lo * i[a], hi * i[a]))
        near = np.maximum(np.minimum(*planes[0]), t_min32)
        far = np.maximum(*planes[0])
        for t0, t1 in planes[1:]:
            np.maximum(near, np.minimum(t0, t1), out=near)
            np.minimum(far, np.maximum(t0, t1), out=far)
        far *= _GROW
        np.minimum(far, np.take(best32, ray), out=far)
        keys = (near.view(np.int32) & np.int32(-4)) | slot   # t rounded down by < 4 ulps
        return np.where(near <= far, keys, np.int32(_MISS))

    def test_leaves(ray, leaf):
        """Test the rays against the triangles of their leaves; keep the nearest hits."""
        count = np.take(wide.count, leaf)
        start = np.cumsum(count) - count
        ray = np.repeat(ray, count)
        pos = np.arange(len(ray)) + np.repeat(np.take(wide.first, leaf) - start, count)
        tested.append(ray)
        keep = maybe_hit(ray, pos)
        if keep.size == 0:
            return
        ray, f = np.take(ray, keep), np.take(wide.order, np.take(pos, keep))
        t, u, v = intersect(ray, f)
        hit = np.flatnonzero(t < np.take(best, ray))          # in the kernel's precision, then stored
        ray, f = np.take(ray, hit), np.take(f, hit)
        t, u, v = (np.take(a, hit).astype(dtype, copy=False) for a in (t, u, v))
        if any_hit:
            win = np.arange(len(ray))
            best32[ray] = -1                      # every box and pool entry of the ray is now missed
        else:
            np.minimum.at(best, ray, t)
            win = np.flatnonzero(t == np.take(best, ray))
            best32[ray] = _round32(np.take(best, ray), up=True)
        r = np.take(ray, win)
        best[r], face[r], best_u[r], best_v[r] = (np.take(a, win) for a in (t, f, u, v))

    def maybe_hit(ray, pos):
        """Indices of the pairs float32 Moller-Trumbore cannot rule out."""
        # answer 03_triangles: return np.arange(len(ray))  # a release: every pair goes to the exact test
        tri = np.take(frame.tris, pos, axis=1)
        d = np.take(d32, ray, axis=1)
        v0, e1, e2 = tri[0:3], tri[3:6], tri[6:9]
        s = -v0 if o32 is None else np.take(o32, ray, axis=1) - v0
        p = (d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2], d[0] * e2[1] - d[1] * e2[0])
        q = (s[1] * e1[2] - s[2] * e1[1], s[2] * e1[0] - s[0] * e1[2], s[0] * e1[1] - s[1] * e1[0])
        det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = 1 / det
            u = (s[0] * p[0] + s[1] * p[1] + s[2] * p[2]) * f
            v = (d[0] * q[0] + d[1] * q[1] + d[2] * q[2]) * f
            t = (e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]) * f
            d_len_k, abs_det = np.take(d_len, ray), np.abs(det)
            err = (error_scale * tri[10]) * d_len_k / abs_det
            m = _BARY_MARGIN + err
            ok = (u >= -m) & (v >= -m) & (u + v <= 1 + m)
            m += _T_MARGIN
            ok &= (t * (1 + m) > t_min32) & (t * (1 - m) < np.take(best32, ray))
        ok |= abs_det <= _GRAZING * d_len_k * tri[9]
        return np.flatnonzero(ok)
        # end answer

    def step(ray, code):
        """Rays at child ``code``: test the leaves now, return the rays at nodes and their nodes."""
        at_leaf = np.flatnonzero(code < 0)
        if at_leaf.size:
            test_leaves(np.take(ray, at_leaf), ~np.take(code, at_leaf))
        at_node = np.flatnonzero(code >= 0)
        return np.take(ray, at_node), np.take(code, at_node)

    ray, node = step(np.arange(n_rays), np.zeros(n_rays, dtype=np.intp))
    while ray.size:                      # one wave
        pool_ray, pool_child, pool_key = [], [], []
        while ray.size:                  # one round
            visits.append(ray)
            keys = child_keys(ray, node)
            codes = np.take(child, node, axis=1)                  # (4, K) like keys
            nearest = keys.min(axis=0)
            others = np.flatnonzero((keys != np.int32(_MISS)) & (keys != nearest))
            if others.size:
                pool_ray.append(np.take(ray, others % len(ray)))
                pool_child.append(np.take(codes, others))
                pool_key.append(np.take(keys, others))
            go = np.flatnonzero(nearest != np.int32(_MISS))
            ray, node = step(np.take(ray, go), np.take(codes, (np.take(nearest, go) & 3) * len(node) + go))
        if not pool_ray:
            break
        ray, code, key = (np.concatenate(p) for p in (pool_ray, pool_child, pool_key))
        keep = np.flatnonzero(key <= (np.take(best32, ray).view(np.int32) | 3))
        ray, node = step(np.take(ray, keep), np.take(code, keep))
    best[face < 0] = np.inf
    stats = TraversalStats(WIDTH * np.bincount(np.concatenate(visits or [np.zeros(0, np.intp)]), minlength=n_rays),
                           np.bincount(np.concatenate(tested or [np.zeros(0, np.intp)]), minlength=n_rays))
    return best, face, best_u, best_v, stats


class MeshIntersector:
    """Closest-hit and any-hit queries on one mesh.

    ``accel`` is ``"auto"`` (brute force up to the crossover, BVH above), ``"bvh"`` or
    ``"brute"``; ``method`` is ``"watertight"`` or ``"mt"`` (Moller-Trumbore), the exact test
    that decides every hit. ``bvh`` is the binary tree (``bvh_method``, ``leaf_size``), ``wide``
    its 4-wide collapse, which the queries walk (:func:`wide_hits`); ``last_stats`` counts per
    ray the child boxes tested (four per wide node visited) and the triangles pre-tested. BVH
    queries on large batches run on ``threads`` threads (default ``os.cpu_count()``, 1: none),
    one contiguous slice of rays each; numpy releases the GIL in most of the traversal's work."""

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
        self.bvh = self.wide = self._last_frame = None
        if accel == "bvh":
            self.bvh = build_bvh(*triangle_boxes(mesh), method=bvh_method, leaf_size=leaf_size)
            self.wide = widen(self.bvh)
            self._centre = (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)) / 2 if len(mesh.vertices) else np.zeros(3)
        self.threads = threads or os.cpu_count() or 1
        self.last_stats: TraversalStats | None = None

    def _frame(self, o: NDArray) -> WideFrame:
        """The float32 frame for these origins: shifted by the shared origin, else by the mesh's
        centre with room for the origins' rounding (the last one is kept for the next query)."""
        shared = len(o) > 0 and bool((o == o[0]).all())
        centre = np.array(o[0], np.float64) if shared else self._centre
        pad = 0.0
        if not shared and len(o):
            reach = float(np.max(np.abs(o - centre)))
            pad = 2.0 ** np.ceil(np.log2(reach * 2.0 ** -22)) if reach > 0 else 0.0
        f = self._last_frame
        if f is None or f.pad != pad or not np.array_equal(f.centre, centre):
            f = self._last_frame = wide_frame(self.wide, self._corners, centre, pad)
        return f

    def _traverse(self, o, d, t_min, t_max, stop_at_first):
        """:func:`wide_hits` over the wide tree, split into one slice of rays per thread."""
        frame = self._frame(o)
        n = min(self.threads, len(o) // THREADED_MIN_RAYS) if self.threads > 1 else 1

        def walk(s):
            return wide_hits(self.wide, frame, o[s], d[s], self._pair_intersector(o[s], d[s], t_min),
                             t_min, t_max[s], any_hit=stop_at_first)
        if n <= 1:
            return walk(slice(None))
        bounds = np.linspace(0, len(o), n + 1).astype(int)
        with ThreadPoolExecutor(n) as pool:
            parts = list(pool.map(walk, [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]))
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
