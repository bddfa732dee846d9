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
    """Build over primitives given by their boxes ``(P, 3)``. Both methods bin the centroids
    (``bins`` of them) along the widest axis of the node's box and cut at a bin boundary:
    ``"median"`` at the one nearest to halving the count (a binned median), ``"sah"`` at the
    one of least surface area heuristic cost. All-equal centroids, duplicates, one or zero
    primitives all build."""
    lo = as_vectors("prim_min", prim_min).reshape(-1, 3)
    hi = as_vectors("prim_max", prim_max, dtype=lo.dtype).reshape(-1, 3)
    if lo.shape != hi.shape:
        raise ValueError(f"prim_max: shape {hi.shape} does not match prim_min {lo.shape}")
    if method not in ("sah", "median"):
        raise ValueError(f"method: expected 'sah' or 'median', got {method!r}")
    if leaf_size < 1 or bins < 2:
        raise ValueError(f"leaf_size must be >= 1 and bins >= 2, got {leaf_size}, {bins}")
    n_prims = len(lo)
    # Box min, box max and centroid of the primitives still being split, one column per
    # primitive: each coordinate is a contiguous row, which the passes below run along.
    lo, hi = lo.T.copy(), hi.T.copy()
    centroid = (lo + hi) * 0.5
    # The tree grows one level at a time (breadth first). Every primitive still in a node to
    # be split knows that node's position `seg` in the level; per-node sums, minima and
    # maxima are scatter reductions over `seg` (np.bincount, np.minimum.at), so a level costs
    # a few passes over the primitives however many nodes it has, and nothing is sorted.
    prims = np.arange(n_prims)
    seg = np.zeros(n_prims, dtype=np.intp)
    leaf_of = np.zeros(n_prims, dtype=np.intp)  # the leaf node of each primitive
    # Boxes of the level's nodes, one column per node (row d: coordinate d).
    box_min = np.full((3, 1), np.inf, dtype=lo.dtype)
    box_max = np.full((3, 1), -np.inf, dtype=lo.dtype)
    if n_prims:
        box_min, box_max = lo.min(axis=1, keepdims=True), hi.max(axis=1, keepdims=True)
    n = np.array([n_prims])
    level_first = 0
    levels = []  # per level: (bounds_min, bounds_max, left, count) of its nodes
    while True:
        level_size = len(n)
        is_leaf = n <= leaf_size
        n_split = int(np.count_nonzero(~is_leaf))
        left = np.full(level_size, -1, dtype=np.int32)
        left[~is_leaf] = level_first + level_size + 2 * np.arange(n_split)
        levels.append((box_min.T, box_max.T, left, np.where(is_leaf, n, 0)))
        if n_split < level_size:  # primitives in leaves are done: drop them, renumber the rest
            in_leaf = is_leaf[seg]
            leaf_of[prims[in_leaf]] = level_first + seg[in_leaf]
            if n_split == 0:
                break
            keep = np.flatnonzero(~in_leaf)
            prims = prims[keep]
            lo, hi, centroid = (np.take(a, keep, axis=1) for a in (lo, hi, centroid))
            seg = (np.cumsum(~is_leaf) - 1)[seg[keep]]
            n, box_min, box_max = n[~is_leaf], box_min[:, ~is_leaf], box_max[:, ~is_leaf]
        nodes = np.arange(n_split)

        # Bin the centroids of each node into n_bins slabs of its box, along its widest axis.
        axis = np.argmax(box_max - box_min, axis=0)
        axis_min = box_min[axis, nodes]
        axis_len = box_max[axis, nodes] - axis_min
        # Near the leaves most nodes hold a handful of primitives: fewer bins keep the
        # per-bin arrays (n_bins x nodes) no larger than the primitives themselves.
        n_bins = int(min(bins, max(2, np.ceil(n.mean()))))
        scale = n_bins / np.where(axis_len > 0, axis_len, 1)
        # Per-primitive gathers use np.take, much faster than fancy indexing. The centroid
        # coordinate along the node's axis, centroid[axis[seg[i]], i], is one flat gather.
        coord = np.take(centroid, np.take(axis, seg) * len(seg) + np.arange(len(seg)))
        b = (coord - np.take(axis_min, seg)) * np.take(scale, seg)
        b = np.minimum(b.astype(np.intp), n_bins - 1)
        key = b * n_split + seg  # bin-major: row k holds bin k of every node
        # Prefix sums over the bins, as one whole-level step per bin (np.cumsum along axis 0
        # is several times slower): n_left[i] primitives of each node lie in bins 0..i.
        n_left = np.bincount(key, minlength=n_bins * n_split).reshape(n_bins, n_split)
        for i in range(1, n_bins):
            n_left[i] += n_left[i - 1]
        n_left = n_left[:-1]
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
            # Candidate split k (0 .. n_bins-2) sends bins 0..k left and k+1.. right. Sweeping
            # prefix and suffix unions gives both children's boxes for every k at once: bins
            # 0..i in left_min[:, i], bins i.. in right_min[:, i] (again one step per bin).
            right_min, right_max = bin_min.copy(), bin_max.copy()
            left_min, left_max = bin_min, bin_max  # swept in place
            for i in range(1, n_bins):
                np.minimum(left_min[:, i - 1], left_min[:, i], out=left_min[:, i])
                np.maximum(left_max[:, i - 1], left_max[:, i], out=left_max[:, i])
                j = n_bins - 1 - i
                np.minimum(right_min[:, j + 1], right_min[:, j], out=right_min[:, j])
                np.maximum(right_max[:, j + 1], right_max[:, j], out=right_max[:, j])
            # Surface area heuristic: half areas of the children times their counts.
            with np.errstate(invalid="ignore"):  # an empty side's box is inf - inf
                ext_l = left_max[:, :-1] - left_min[:, :-1]
                ext_r = right_max[:, 1:] - right_min[:, 1:]
                area_l = ext_l[0] * ext_l[1] + ext_l[1] * ext_l[2] + ext_l[2] * ext_l[0]
                area_r = ext_r[0] * ext_r[1] + ext_r[1] * ext_r[2] + ext_r[2] * ext_r[0]
                cost = area_l * n_left + area_r * n_right
        cost = np.where((n_left > 0) & (n_right > 0), cost, np.inf)
        k = np.argmin(cost, axis=0)
        go_right = b > np.take(k, seg)

        # All centroids in one bin (equal centroids, duplicates, a few large primitives):
        # split in half by count, in the order of the centroids along the axis.
        stuck_node = ~np.isfinite(cost[k, nodes])
        if stuck_node.any():
            stuck = np.flatnonzero(stuck_node[seg])
            by_coord = stuck[np.lexsort((coord[stuck], seg[stuck]))]
            per_node = np.bincount(seg[by_coord], minlength=n_split)
            rank = np.arange(stuck.size) - (np.cumsum(per_node) - per_node)[seg[by_coord]]
            go_right[by_coord] = rank >= n[seg[by_coord]] // 2

        # Children of node j are 2j (left) and 2j+1 (right) in the next level. Their boxes come
        # from the sweeps (SAH), or from a reduction over their primitives (median, stuck nodes).
        seg = 2 * seg + go_right
        n = np.bincount(seg, minlength=2 * n_split)
        if method == "median":
            box_min = np.full((3, 2 * n_split), np.inf, dtype=lo.dtype)
            box_max = np.full((3, 2 * n_split), -np.inf, dtype=lo.dtype)
            redo = slice(None)
        else:
            # The sweeps at node j's split k: flat column k * n_split + j of the (3, bins x nodes)
            # arrays; the right child's bins start one bin (n_split columns) later.
            at_k = k * n_split + nodes
            box_min = np.stack([np.take(left_min.reshape(3, -1), at_k, axis=1),
                                np.take(right_min.reshape(3, -1), at_k + n_split, axis=1)], axis=2).reshape(3, -1)
            box_max = np.stack([np.take(left_max.reshape(3, -1), at_k, axis=1),
                                np.take(right_max.reshape(3, -1), at_k + n_split, axis=1)], axis=2).reshape(3, -1)
            if stuck_node.any():
                redo = stuck
                box_min[:, np.repeat(stuck_node, 2)], box_max[:, np.repeat(stuck_node, 2)] = np.inf, -np.inf
        if method == "median" or stuck_node.any():
            for d in range(3):
                np.minimum.at(box_min[d], seg[redo], lo[d, redo])
                np.maximum.at(box_max[d], seg[redo], hi[d, redo])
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

    All rays walk the tree together, one node per round. At an interior node a ray tests
    both children, goes on to the nearer child it hits and pushes the farther onto its own
    stack; after a leaf, or when it misses both children, it pops. ``stop_at_first`` ends a
    ray at its first hit (any-hit queries). Rays are traced in batches of ``batch_size`` to
    bound the memory of the stacks."""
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
    left = bvh.left.astype(np.intp)  # node numbers are indices: np.take converts any other type
    # What is gathered per ray and per node, axis-major: origin and 1/d of each ray (6 rows),
    # and the boxes of both children of each node (min of left, min of right, max of left,
    # max of right: 12 rows). np.take is much faster than a[index], and gathered this way
    # each coordinate of a batch is contiguous, which the slab test runs faster on. A leaf
    # gets two empty boxes (min +inf, max -inf), which every ray misses: a ray at a leaf
    # needs no case of its own, it pops like a ray that missed both children.
    ray_cols = np.concatenate([origins, inv], axis=1).T.copy()
    inner = np.flatnonzero(~is_leaf)
    child_cols = np.full((12, len(left)), np.inf, dtype=bvh.bounds_min.dtype)
    child_cols[6:] = -np.inf
    child_cols[:, inner] = np.concatenate([bvh.bounds_min[left[inner]], bvh.bounds_min[left[inner] + 1],
                                           bvh.bounds_max[left[inner]], bvh.bounds_max[left[inner] + 1]], axis=1).T

    def test_children(ray, node, t_max):
        """Slab test of each ray against both children of its node: hit, t_enter (2, k)."""
        r = np.take(ray_cols, ray, axis=1)
        b = np.take(child_cols, node, axis=1)
        # (2 children, k rays, 3 axes) views of the boxes; the ray broadcasts
        hit, t_enter, _ = intersect_aabb(r[:3].T, r[3:].T, b[:6].reshape(2, 3, -1).transpose(0, 2, 1),
                                         b[6:].reshape(2, 3, -1).transpose(0, 2, 1), t_min, t_max)
        return hit, t_enter

    # The stacks of all rays are one flat array, level-major: entry h of ray slot s is at
    # h * batch + s. Entry 0 is a sentinel (node -1, never skipped): a ray that pops it is
    # done. Each ray keeps `top`, the position of its next free entry. A stack never holds
    # more than one node per level, plus the sentinel, plus one entry written above the top.
    width, level = 2, np.array([0])
    while level.size:
        width += 1
        level = bvh.left[level[~is_leaf[level]]]
        level = np.concatenate([level, level + 1])
    batch = min(n_rays, batch_size)
    stack = np.empty(batch * width, dtype=np.intp)
    stack_t = np.empty(batch * width, dtype=best_t.dtype)
    stack[:batch], stack_t[:batch] = -1, -np.inf
    chunk = 1 << 15  # rays per slab test call: its many temporaries then stay in the cache

    for start in range(0, n_rays, batch_size):
        rays = np.arange(start, min(n_rays, start + batch_size))
        r = ray_cols[:, start:start + batch]
        hit, _, _ = intersect_aabb(r[:3].T, r[3:].T, bvh.bounds_min[0], bvh.bounds_max[0], t_min,
                                   best_t[start:start + batch])
        stats.nodes_visited[rays] += 1
        ray = rays[hit]  # the rays still walking, the node each one is at, its stack top
        node = np.zeros(ray.size, dtype=np.intp)
        top = ray - start + batch
        rounds = 0
        while ray.size:
            rounds += 1
            first_child = np.take(left, node)
            at = np.flatnonzero(first_child < 0)
            # Leaves: test the ray against each primitive of its leaf, keep the nearest hit.
            if at.size:
                r_leaf, node_l = ray[at], node[at]
                count, first = np.take(bvh.count, node_l), np.take(bvh.first, node_l)
                column = np.arange(max(1, count.max()))
                valid = column < count[:, None]
                slots = (first[:, None] + column)[valid]
                t, u, v = intersect(np.broadcast_to(r_leaf[:, None], valid.shape)[valid], np.take(bvh.order, slots))
                stats.prims_tested[r_leaf] += count
                stats.nodes_visited[r_leaf] -= 2  # no box is tested in a leaf's round (see below)
                t_all = np.full(valid.shape, np.inf, dtype=best_t.dtype)
                t_all[valid] = np.where(t > t_min, t, np.inf)
                rows, j = np.arange(len(r_leaf)), np.argmin(t_all, axis=1)
                closer = np.flatnonzero(t_all[rows, j] < best_t[r_leaf])
                r_hit, rows, j = r_leaf[closer], rows[closer], j[closer]
                pair = (np.cumsum(count) - count)[rows] + j  # position in t, u, v
                best_t[r_hit] = t_all[rows, j]
                best_prim[r_hit] = bvh.order[first[rows] + j]
                best_u[r_hit], best_v[r_hit] = u[pair], v[pair]
                if stop_at_first:
                    top[at[closer]] = r_hit - start + batch  # empty the stack

            # Test both children; step to the nearer one hit and push the farther if both
            # are hit. A ray that hits neither pops.
            bt = np.take(best_t, ray)
            parts = [test_children(ray[s:s + chunk], node[s:s + chunk], bt[s:s + chunk])
                     for s in range(0, ray.size, chunk)]
            hit, t_enter = (np.concatenate(p, axis=1) for p in zip(*parts))
            # Right if its box is entered first, a missed box counting as entered at +inf: the
            # same as comparing np.where(hit, t_enter, np.inf), without its cost. (A box hit
            # at +inf, possible when 1/d overflows, then ties with a miss, as it would there.)
            right_nearer = hit[1] & (t_enter[1] < np.inf) & (~hit[0] | (t_enter[1] < t_enter[0]))
            node = first_child + right_nearer
            # Written above the top of every stack, kept (top moved up) where both are hit.
            stack[top] = first_child + ~right_nearer
            stack_t[top] = np.maximum(t_enter[0], t_enter[1])
            top += batch * (hit[0] & hit[1])

            # Pop, skipping nodes farther than a hit found since they were pushed.
            pop = np.flatnonzero(~(hit[0] | hit[1]))
            while pop.size:
                below = top[pop] - batch
                top[pop] = below
                node[pop] = np.take(stack, below)
                pop = pop[np.take(stack_t, below) > bt[pop]]
            done = node < 0  # popped the sentinel
            if done.any():
                # Every round tests two boxes but a leaf's (leaves took theirs back above).
                stats.nodes_visited[ray[done]] += 2 * rounds
                keep = ~done
                ray, node, top = ray[keep], node[keep], top[keep]
    best_t[best_prim < 0] = np.inf  # it still holds t_max where nothing was hit
    return best_t, best_prim, best_u, best_v, stats


def any_hit(bvh: BVH, origins: Array, directions: Array, intersect: PairIntersector,
            t_min: float = 0.0, t_max: float | Array = np.inf) -> tuple[NDArray[np.bool_], TraversalStats]:
    """Is anything hit in ``(t_min, t_max)``? For shadow rays: each ray stops at its first hit."""
    _, prim, _, _, stats = closest_hit(bvh, origins, directions, intersect, t_min, t_max,
                                       stop_at_first=True)
    return prim >= 0, stats
