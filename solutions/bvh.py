"""Bounding volume hierarchy: build (median split, binned SAH) and vectorised traversal.

The tree is stored flat, as arrays indexed by node number (node 0 is the root):
interior nodes have ``count == 0`` and children ``left`` and ``left + 1``; leaves hold the
primitives ``order[first:first + count]``. Traversal runs every ray at once with its own
small stack, and counts the nodes each ray visits and the primitives it tests, so the cost
of a tree can be shown, not just timed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .aabb import intersect_aabb, safe_inverse
from .validate import as_directions, as_vectors

Array = NDArray[np.floating]
# intersect(ray_index (K,), prim_index (K,)) -> (t, u, v), each (K,); t = inf on a miss
PairIntersector = Callable[[NDArray[np.intp], NDArray[np.intp]], tuple[Array, Array, Array]]


@dataclass
class BVH:
    """A flat tree of K nodes over P primitives (see the module docstring for the layout)."""
    bounds_min: NDArray  # (K, 3)
    bounds_max: NDArray  # (K, 3)
    left: NDArray[np.int32]   # (K,) first child of an interior node, -1 for a leaf
    first: NDArray[np.int32]  # (K,) first primitive slot of a leaf
    count: NDArray[np.int32]  # (K,) primitives in a leaf, 0 for interior nodes
    order: NDArray[np.int64]  # (P,) primitive indices in leaf order
    method: str = "sah"
    leaf_size: int = 4


@dataclass
class TraversalStats:
    """Per-ray work: nodes whose box was tested, primitives whose intersection was tested."""
    nodes_visited: NDArray[np.int64]
    prims_tested: NDArray[np.int64]


def build_bvh(prim_min: Array, prim_max: Array, method: str = "sah", leaf_size: int = 4,
              bins: int = 16) -> BVH:
    """Build over primitives given by their boxes ``(P, 3)``. ``method``: ``"median"``
    (split the widest centroid axis at the median) or ``"sah"`` (binned surface area
    heuristic). All-equal centroids, duplicates, one or zero primitives all build."""
    lo = as_vectors("prim_min", prim_min).reshape(-1, 3)
    hi = as_vectors("prim_max", prim_max, dtype=lo.dtype).reshape(-1, 3)
    if lo.shape != hi.shape:
        raise ValueError(f"prim_max: shape {hi.shape} does not match prim_min {lo.shape}")
    if method not in ("sah", "median"):
        raise ValueError(f"method: expected 'sah' or 'median', got {method!r}")
    if leaf_size < 1 or bins < 2:
        raise ValueError(f"leaf_size must be >= 1 and bins >= 2, got {leaf_size}, {bins}")
    n_prims = len(lo)
    # Rows: box min (xyz), box max, centroid; one column per primitive still being split.
    data = np.concatenate([lo.T, hi.T, (lo.T + hi.T) * 0.5])
    # The tree grows one level at a time (breadth first). Every primitive still in a node to
    # be split knows that node's position `seg` in the level; per-node sums, minima and
    # maxima are scatter reductions over `seg` (np.bincount, np.minimum.at), so a level costs
    # a few passes over the primitives however many nodes it has, and nothing is sorted.
    prims = np.arange(n_prims)
    seg = np.zeros(n_prims, dtype=np.intp)
    leaf_of = np.zeros(n_prims, dtype=np.intp)  # the leaf node of each primitive
    box_min = np.full((1, 3), np.inf, dtype=lo.dtype)
    box_max = np.full((1, 3), -np.inf, dtype=lo.dtype)
    if n_prims:
        box_min, box_max = lo.min(axis=0, keepdims=True), hi.max(axis=0, keepdims=True)
    n = np.array([n_prims])
    level_first = 0
    levels = []  # per level: (bounds_min, bounds_max, left, count) of its nodes
    while True:
        level_size = len(n)
        is_leaf = n <= leaf_size
        n_split = int(np.count_nonzero(~is_leaf))
        left = np.full(level_size, -1, dtype=np.int32)
        left[~is_leaf] = level_first + level_size + 2 * np.arange(n_split)
        levels.append((box_min, box_max, left, np.where(is_leaf, n, 0)))
        in_leaf = is_leaf[seg]
        leaf_of[prims[in_leaf]] = level_first + seg[in_leaf]
        if n_split == 0:
            break
        if in_leaf.any():  # primitives in leaves are done
            keep = np.flatnonzero(~in_leaf)
            prims, data, seg = prims[keep], np.take(data, keep, axis=1), seg[keep]
        lo, hi, centroid = data[0:3], data[3:6], data[6:9]
        seg = (np.cumsum(~is_leaf) - 1)[seg]
        n, nodes = n[~is_leaf], np.arange(n_split)

        # Bin the centroids of each node into n_bins slabs of its box, along its widest axis.
        node_min, node_max = box_min[~is_leaf].T, box_max[~is_leaf].T
        axis = np.argmax(node_max - node_min, axis=0)
        axis_min, axis_len = node_min[axis, nodes], node_max[axis, nodes] - node_min[axis, nodes]
        # Near the leaves most nodes hold a handful of primitives: fewer bins keep the
        # per-bin arrays (n_bins x nodes) no larger than the primitives themselves.
        n_bins = int(min(bins, max(2, np.ceil(n.mean()))))
        scale = n_bins / np.where(axis_len > 0, axis_len, 1)
        prim_axis = axis[seg]
        coord = np.take_along_axis(centroid, prim_axis[None], axis=0)[0]
        b = np.minimum(((coord - axis_min[seg]) * scale[seg]).astype(np.intp), n_bins - 1)
        key = b * n_split + seg  # bin-major: row k holds bin k of every node
        count = np.bincount(key, minlength=n_bins * n_split).reshape(n_bins, n_split)
        n_left = np.cumsum(count, axis=0)[:-1]
        n_right = n - n_left
        if method == "median":  # only counts are needed; child boxes are reduced below
            cost = np.abs(n_left - n / 2)
        else:
            bin_min = np.full((3, n_bins * n_split), np.inf, dtype=lo.dtype)
            bin_max = np.full((3, n_bins * n_split), -np.inf, dtype=lo.dtype)
            for d in range(3):
                np.minimum.at(bin_min[d], key, lo[d])
                np.maximum.at(bin_max[d], key, hi[d])
            bin_min = bin_min.reshape(3, n_bins, n_split)
            bin_max = bin_max.reshape(3, n_bins, n_split)
            # Candidate split k (1 .. n_bins-1) sends bins [0, k) left and [k, n_bins) right.
            # Sweeping prefix and suffix unions gives both children's boxes for every k at once.
            left_min = np.minimum.accumulate(bin_min, axis=1)[:, :-1]
            left_max = np.maximum.accumulate(bin_max, axis=1)[:, :-1]
            right_min = np.minimum.accumulate(bin_min[:, ::-1], axis=1)[:, -2::-1]
            right_max = np.maximum.accumulate(bin_max[:, ::-1], axis=1)[:, -2::-1]
            # Surface area heuristic: half areas of the children times their counts.
            with np.errstate(invalid="ignore"):  # an empty side's box is inf - inf
                ext_l, ext_r = left_max - left_min, right_max - right_min
                area_l = ext_l[0] * ext_l[1] + ext_l[1] * ext_l[2] + ext_l[2] * ext_l[0]
                area_r = ext_r[0] * ext_r[1] + ext_r[1] * ext_r[2] + ext_r[2] * ext_r[0]
                cost = area_l * n_left + area_r * n_right
        cost = np.where((n_left > 0) & (n_right > 0), cost, np.inf)
        k = np.argmin(cost, axis=0)
        go_right = b > k[seg]

        # All centroids in one bin (equal centroids, duplicates, a few large primitives):
        # split in half by count, in the order of the centroids along the axis.
        stuck_node = ~np.isfinite(cost[k, nodes])
        if stuck_node.any():
            stuck = np.flatnonzero(stuck_node[seg])
            stuck = stuck[np.lexsort((coord[stuck], seg[stuck]))]
            per_node = np.bincount(seg[stuck], minlength=n_split)
            rank = np.arange(stuck.size) - (np.cumsum(per_node) - per_node)[seg[stuck]]
            go_right[stuck] = rank >= n[seg[stuck]] // 2

        # Children of node j are 2j (left) and 2j+1 (right) in the next level. Their boxes come
        # from the sweeps (SAH), or from a reduction over their primitives (median, stuck nodes).
        children = 2 * seg + go_right
        if method == "median":
            child_min = np.full((2 * n_split, 3), np.inf, dtype=lo.dtype)
            child_max = np.full((2 * n_split, 3), -np.inf, dtype=lo.dtype)
            redo = slice(None)
        else:
            child_min = np.stack([left_min[:, k, nodes], right_min[:, k, nodes]]).transpose(2, 0, 1).reshape(-1, 3)
            child_max = np.stack([left_max[:, k, nodes], right_max[:, k, nodes]]).transpose(2, 0, 1).reshape(-1, 3)
            redo = np.flatnonzero(stuck_node[seg])
            child_min[np.repeat(stuck_node, 2)], child_max[np.repeat(stuck_node, 2)] = np.inf, -np.inf
        if method == "median" or stuck_node.any():
            child_min, child_max = child_min.T.copy(), child_max.T.copy()  # (3, children): rows contiguous
            for d in range(3):
                np.minimum.at(child_min[d], children[redo], lo[d, redo])
                np.maximum.at(child_max[d], children[redo], hi[d, redo])
            child_min, child_max = child_min.T, child_max.T

        seg = 2 * seg + go_right
        n = np.bincount(seg, minlength=2 * n_split)
        box_min, box_max = child_min, child_max
        level_first += level_size

    box_min, box_max, left, count = (np.concatenate(parts) for parts in zip(*levels))
    # Primitives in leaf order: leaves are numbered in node order, so the leaf of node i
    # starts after all primitives of leaves with smaller node numbers.
    order = np.argsort(leaf_of, kind="stable").astype(np.int64)
    first = np.where(count > 0, np.cumsum(count) - count, 0)
    return BVH(box_min, box_max, left.astype(np.int32), first.astype(np.int32),
               count.astype(np.int32), order, method, leaf_size)


def sah_cost(bvh: BVH, traversal_cost: float = 1.0, intersect_cost: float = 1.0) -> float:
    """Expected cost of a random ray hitting the root box, by the surface area heuristic."""
    ext = np.maximum(bvh.bounds_max - bvh.bounds_min, 0)
    area = ext[:, 0] * ext[:, 1] + ext[:, 1] * ext[:, 2] + ext[:, 2] * ext[:, 0]
    if not area[0] > 0:  # a point or a segment: every ray hitting the root hits every node
        area = np.ones_like(area)
    interior = bvh.left >= 0
    cost = (traversal_cost * area[interior].sum()
            + intersect_cost * (area[~interior] * bvh.count[~interior]).sum())
    return float(cost / area[0])


def closest_hit(bvh: BVH, origins: Array, directions: Array, intersect: PairIntersector,
                t_min: float = 0.0, t_max: float | Array = np.inf, stop_at_first: bool = False,
                batch_size: int = 1 << 18) -> tuple[Array, NDArray[np.intp], Array, Array, TraversalStats]:
    """Nearest hit for every ray: ``(t, prim, u, v, stats)``; ``prim = -1`` on a miss.

    All rays walk the tree together, each with its own stack of nodes still to visit.
    ``stop_at_first`` ends a ray at its first hit (any-hit queries). Rays are traced in
    batches of ``batch_size`` to bound the memory of the stacks."""
    origins = as_vectors("origins", origins).reshape(-1, 3)
    directions = as_directions("directions", directions, dtype=origins.dtype).reshape(-1, 3)
    if len(origins) != len(directions):
        raise ValueError(f"directions: {len(directions)} rays but {len(origins)} origins")
    n_rays = len(origins)
    inv = safe_inverse(directions)
    best_t = np.array(np.broadcast_to(np.asarray(t_max, dtype=origins.dtype), (n_rays,)))
    best_prim = np.full(n_rays, -1, dtype=np.intp)
    best_u = np.zeros(n_rays, dtype=origins.dtype)
    best_v = np.zeros(n_rays, dtype=origins.dtype)
    stats = TraversalStats(np.zeros(n_rays, dtype=np.int64), np.zeros(n_rays, dtype=np.int64))
    is_leaf = bvh.left < 0
    # Columns to gather per ray and per node: origin and 1/d, box min and max (6 rows each).
    # np.take is much faster than a[index], and in this axis-major layout each coordinate
    # of a gathered batch is contiguous, which the slab test's arithmetic runs faster on.
    ray_cols = np.concatenate([origins, inv], axis=1).T.copy()
    node_cols = np.concatenate([bvh.bounds_min, bvh.bounds_max], axis=1).T.copy()

    # A ray's stack never holds more than one node per level plus one. The stacks of all
    # rays are one flat array: entry h of ray slot s is at s * width + h.
    width, level = 1, np.array([0])
    while level.size:
        width += 1
        level = bvh.left[level[~is_leaf[level]]]
        level = np.concatenate([level, level + 1])
    batch = min(n_rays, batch_size)
    stack = np.zeros(batch * width, dtype=np.int32)
    stack_t = np.zeros(batch * width, dtype=best_t.dtype)
    size = np.zeros(batch, dtype=np.intp)

    for start in range(0, n_rays, batch_size):
        rays = np.arange(start, min(n_rays, start + batch_size))
        hit, t_enter, _ = intersect_aabb(origins[start:start + batch], inv[start:start + batch],
                                         bvh.bounds_min[0], bvh.bounds_max[0], t_min,
                                         best_t[start:start + batch])
        stats.nodes_visited[rays] += 1
        active = rays[hit]
        stack[(active - start) * width] = 0
        stack_t[(active - start) * width] = t_enter[hit]
        size[active - start] = 1
        while active.size:
            # Pop one node per ray; skip it if a hit nearer than its box was found meanwhile.
            slot = active - start
            size[slot] -= 1
            top = slot * width + size[slot]
            node = np.take(stack, top)
            wanted = np.take(stack_t, top) <= np.take(best_t, active)
            leaf = np.flatnonzero(wanted & is_leaf[node])
            inner = np.flatnonzero(wanted & ~is_leaf[node])

            # Leaves: test the ray against each primitive of its leaf, keep the nearest hit.
            if leaf.size:
                ray, node_l = active[leaf], node[leaf]
                count, first = bvh.count[node_l], bvh.first[node_l]
                column = np.arange(count.max())
                valid = column < count[:, None]
                slots = (first[:, None] + column)[valid]
                t, u, v = intersect(np.broadcast_to(ray[:, None], valid.shape)[valid], bvh.order[slots])
                stats.prims_tested[ray] += count
                t_all = np.full(valid.shape, np.inf, dtype=best_t.dtype)
                u_all, v_all = np.zeros_like(t_all), np.zeros_like(t_all)
                t_all[valid], u_all[valid], v_all[valid] = np.where(t > t_min, t, np.inf), u, v
                rows, j = np.arange(len(ray)), np.argmin(t_all, axis=1)
                closer = t_all[rows, j] < best_t[ray]
                ray, rows, j = ray[closer], rows[closer], j[closer]
                best_t[ray] = t_all[rows, j]
                best_prim[ray] = bvh.order[first[rows] + j]
                best_u[ray], best_v[ray] = u_all[rows, j], v_all[rows, j]
                if stop_at_first:
                    size[ray - start] = 0

            # Interior nodes: test both children; push the farther (if both are hit), then
            # the nearer, so the nearer is popped next.
            if inner.size:
                ray, child = active[inner], bvh.left[node[inner]]
                k = len(ray)
                pair_rays = np.concatenate([ray, ray])
                r = np.take(ray_cols, pair_rays, axis=1)
                b = np.take(node_cols, np.concatenate([child, child + 1]), axis=1)
                hit, t_enter, _ = intersect_aabb(r[:3].T, r[3:].T, b[:3].T, b[3:].T, t_min,
                                                 np.take(best_t, pair_rays))
                stats.nodes_visited[ray] += 2
                t_enter = np.where(hit, t_enter, np.inf)
                right_nearer = t_enter[k:] < t_enter[:k]
                near, far = child + right_nearer, child + ~right_nearer
                both, one = hit[:k] & hit[k:], hit[:k] | hit[k:]
                base = (ray - start) * width + size[ray - start]
                stack[base[both]] = far[both]
                stack_t[base[both]] = np.maximum(t_enter[:k], t_enter[k:])[both]
                stack[(base + both)[one]] = near[one]
                stack_t[(base + both)[one]] = np.minimum(t_enter[:k], t_enter[k:])[one]
                size[ray - start] += one.astype(np.intp) + both
            active = active[size[active - start] > 0]
    best_t[best_prim < 0] = np.inf  # it still holds t_max where nothing was hit
    return best_t, best_prim, best_u, best_v, stats


def any_hit(bvh: BVH, origins: Array, directions: Array, intersect: PairIntersector,
            t_min: float = 0.0, t_max: float | Array = np.inf) -> tuple[NDArray[np.bool_], TraversalStats]:
    """Is anything hit in ``(t_min, t_max)``? For shadow rays: each ray stops at its first hit."""
    _, prim, _, _, stats = closest_hit(bvh, origins, directions, intersect, t_min, t_max,
                                       stop_at_first=True)
    return prim >= 0, stats
