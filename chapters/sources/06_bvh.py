# %% [markdown]
# # 06 · A bounding volume hierarchy: a hundred thousand triangles, forty tests a ray
#
# **What you will build.** The ray-box test, a tree of boxes over a mesh (split at the median,
# or by the surface area heuristic), and the traversal that walks every ray through it at once:
# nearest hit for camera rays, any hit for shadow rays.
#
# **What you will learn.**
# - The slab test, and the three ways the textbook version fails: NaN from `0 · ∞`, `-0.0`,
#   and rays that graze an edge and slip through a rounding gap.
# - How a tree turns O(N) tests per ray into O(log N), measured: nodes visited and triangles
#   tested per ray, not just seconds.
# - When a tree is not worth building: below a measured crossover, brute force wins.
#
# **What you need.** Chapter 03 (triangles: `intersect_triangle`) and 04 (shading); both come
# from `solutions` here. Meshes are made by the project (`solutions.mesh.make_mesh`).
#
# | you write | in `solutions` |
# |---|---|
# | `safe_inverse`, `intersect_aabb` | `aabb` |
# | `build_bvh`, `closest_hit`, `any_hit` | `bvh` |

# %% [reminder]

# %% [setup]
import time
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

import solutions
from solutions import accel
from solutions.aabb import intersect_aabb_naive
from solutions.bvh import build_bvh as reference_build_bvh, sah_cost
from solutions.camera import look_at, primary_rays
from solutions.image import to_uint8
from solutions.mesh import Mesh, make_mesh, transform
from solutions.offset import offset_robust
from solutions.shading import ambient, phong
from solutions.triangle import triangle_normals
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# **Slabs.** A box is the intersection of three slabs, `min_x ≤ x ≤ max_x` and so on. A ray
# `o + t d` is inside the x slab for `t` between $t_0 = (\text{min}_x - o_x)/d_x$ and
# $t_1 = (\text{max}_x - o_x)/d_x$. Inside the box means inside all three at once:
#
# $$ t_\text{enter} = \max_{a}\, \min(t_{0a}, t_{1a}), \qquad
#    t_\text{exit} = \min_{a}\, \max(t_{0a}, t_{1a}), \qquad
#    \text{hit} \iff t_\text{enter} \le t_\text{exit} \text{ and the interval meets } [t_\text{min}, t_\text{max}]. $$
#
# Compute `1/d` once per ray (`safe_inverse`); a zero component gives `±∞`, which is right:
# the ray never leaves that slab, or never enters it.
#
# **The tree.** Every node stores the box around its triangles; leaves hold a few triangles.
# A ray that misses a node's box skips everything below it. How to split a node: the article
# sorts along the widest axis and cuts at the **median**. The **surface area heuristic** picks
# the cut that minimises the expected cost of a random ray, because the chance that a ray
# hitting the parent also hits a child is the ratio of their surface areas:
#
# $$ C(\text{split}) = C_\text{trav} + \frac{A_L}{A_P} N_L\, C_\text{isect} + \frac{A_R}{A_P} N_R\, C_\text{isect}. $$
#
# **Traversal.** Each ray keeps a stack of nodes still to visit. Pop a node; if it is a leaf,
# test its triangles and keep the nearest hit; if not, test both children and push the ones
# hit, the nearer on top. A node whose box starts beyond the nearest hit found so far is
# skipped. Below: slabs in 2D, and the top of a tree (the library's build, the one you will
# write in exercise 3) over a 2D cloud of little boxes.

# %%
def _slab_and_tree_diagram():
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    ax = axes[0]
    ax.add_patch(Rectangle((1, 1), 2, 1.2, fill=False, lw=2))
    ax.axvspan(1, 3, color="tab:blue", alpha=0.12); ax.axhspan(1, 2.2, color="tab:orange", alpha=0.12)
    o, d = np.array([-0.3, 0.2]), np.array([1.0, 0.45])
    ts = np.array([(1 - o[0]) / d[0], (3 - o[0]) / d[0], (1 - o[1]) / d[1], (2.2 - o[1]) / d[1]])
    ax.plot(*np.array([o + t * d for t in (0, 4.2)]).T, "k-")
    ax.annotate("", xy=o + 0.5 * d, xytext=o, arrowprops=dict(arrowstyle="->", lw=2))
    for t, col, lab in zip(ts, ["tab:blue", "tab:blue", "tab:orange", "tab:orange"], ["t₀ₓ", "t₁ₓ", "t₀ᵧ", "t₁ᵧ"]):
        p = o + t * d
        ax.plot(*p, "o", color=col); ax.text(p[0], p[1] + 0.12, lab, color=col, ha="center")
    ax.text(0.2, 2.55, "enter = max(t₀ₓ, t₀ᵧ), exit = min(t₁ₓ, t₁ᵧ)", fontsize=8)
    ax.set_xlim(-0.5, 4.5); ax.set_ylim(0, 2.8); ax.set_aspect("equal"); ax.axis("off"); ax.set_title("slab test")
    ax = axes[1]
    rng = np.random.default_rng(1)
    centres = np.concatenate([rng.normal([0.3, 0.4], 0.12, (60, 2)), rng.normal([0.75, 0.7], 0.08, (40, 2)), rng.random((20, 2))])
    lo2 = np.c_[centres - 0.015, np.zeros(len(centres))]
    hi2 = np.c_[centres + 0.015, np.zeros(len(centres))]
    tree = reference_build_bvh(lo2, hi2, method="sah", leaf_size=4)
    ax.plot(*centres.T, ".", color="0.4", ms=4)
    level, colours = [0], ["k", "tab:red", "tab:blue", "tab:green"]
    for depth, col in enumerate(colours):
        for node in level:
            lo, hi = tree.bounds_min[node], tree.bounds_max[node]
            ax.add_patch(Rectangle(lo[:2], *(hi - lo)[:2], fill=False, ec=col, lw=2.2 - 0.4 * depth))
        level = [c for node in level if tree.count[node] == 0 for c in (tree.left[node], tree.left[node] + 1)]
    ax.set_aspect("equal"); ax.axis("off"); ax.set_title("SAH tree, levels 0-3 (black, red, blue, green)")
    plt.show()

_slab_and_tree_diagram()

# %% [markdown]
# ## Exercise 1: a safe inverse
#
# `1 / directions`, without a `RuntimeWarning` for zero components (`np.errstate`), and with
# the sign of zero kept: `1 / -0.0` is `-inf`, which tells the slab test that the ray moves
# (infinitely slowly) toward smaller x.

# %% [exercise] aabb.safe_inverse

# %%
# SELF-CHECK
safe_inverse = check("safe_inverse", safe_inverse)

# %% [markdown]
# ## Exercise 2: a robust slab test
#
# Three things make the textbook test robust; the self-check has a case for each.
# 1. **Which plane is near** comes from the sign bit of `1/d` (`np.signbit`: true for `-0.0`
#    and `-inf` too), not from `np.minimum(t0, t1)`.
# 2. **NaN.** A zero component with the origin exactly on that slab's plane gives `0 · ∞ = NaN`.
#    The ray lies in the plane, inside the closed slab, so that axis must not limit anything:
#    `np.fmax` / `np.fmin` ignore NaN, which does exactly that.
# 3. **Grazing rays.** Every `t` carries three roundings. Scale `t_exit` by `1 + 2γ₃` with
#    `γ₃ = 3u / (1 - 3u)` and `u = eps / 2` of the dtype (Ize 2013), so a ray that touches an
#    edge is never lost in a rounding gap.

# %% [exercise] aabb.intersect_aabb

# %%
# SELF-CHECK
intersect_aabb = check("intersect_aabb", intersect_aabb)

# %% [markdown]
# ## Where it breaks: the textbook slab test
#
# The unit box, and rays that lie in one of its faces or run along an edge. Every one of them
# touches the box. The textbook test (`1/d`, `np.minimum`, `np.maximum`) drops some of them.

# %%
box_lo, box_hi = np.zeros(3), np.ones(3)
cases = {
    "in the face y = 0, d = (1, 0, 0)": ([-1.0, 0.0, 0.5], [1.0, 0.0, 0.0]),
    "in the face y = 0, d = (1, -0.0, 0)": ([-1.0, 0.0, 0.5], [1.0, -0.0, 0.0]),
    "in the face y = 1, d = (1, 0, 0)": ([-1.0, 1.0, 0.5], [1.0, 0.0, 0.0]),
    "along the edge y = 0, z = 0": ([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    "through the middle (control)": ([-1.0, 0.5, 0.5], [1.0, 0.0, 0.0]),
    "parallel, outside (must miss)": ([-1.0, 1.5, 0.5], [1.0, 0.0, 0.0]),
}
print(f"{'ray':38s} {'textbook':>9s} {'robust':>7s}")
for name, (o, d) in cases.items():
    o, d = np.array(o), np.array(d)
    naive, *_ = intersect_aabb_naive(o, d, box_lo, box_hi)
    robust, *_ = intersect_aabb(o, safe_inverse(d), box_lo, box_hi)
    print(f"{name:38s} {'hit' if naive else 'MISS':>9s} {'hit' if robust else 'MISS':>7s}")

# %% [output]
# ray                                     textbook  robust
# in the face y = 0, d = (1, 0, 0)            MISS     hit
# in the face y = 0, d = (1, -0.0, 0)         MISS     hit
# in the face y = 1, d = (1, 0, 0)            MISS     hit
# along the edge y = 0, z = 0                 MISS     hit
# through the middle (control)                 hit     hit
# parallel, outside (must miss)               MISS    MISS

# %% [markdown]
# **Grazing rays.** Now rays that cross an *edge* of a box diagonally, inward along one axis
# and outward along the other: each touches the box in one point, where `t_enter` equals
# `t_exit` and rounding decides. Building the rays in float32 rounds them too, so whether a
# given ray really touches is settled exactly, with Python's `fractions.Fraction` (rational
# arithmetic, no rounding at all): that is the trusted reference. A box test may say "hit"
# to a ray that misses by a hair (the traversal then just tests a few more triangles), but it
# must never say "miss" to a ray that touches: that is a hole in the mesh.

# %%
from fractions import Fraction


def touches_exactly(o, d, lo, hi):
    """Does the ray o + t d, t >= 0, meet the closed box? Exact rational arithmetic."""
    enter, leave = Fraction(0), None
    for a in range(3):
        oa, da, la, ha = (Fraction(float(x)) for x in (o[a], d[a], lo[a], hi[a]))
        if da == 0:
            if not la <= oa <= ha:
                return False
            continue
        t0, t1 = (la - oa) / da, (ha - oa) / da
        enter = max(enter, min(t0, t1))
        leave = max(t0, t1) if leave is None else min(leave, max(t0, t1))
    return leave is None or enter <= leave


def edge_rays(dtype, n=2000, seed=6):
    """``n`` rays built in ``dtype`` that cross an edge of a box diagonally: (o, d, box_lo, box_hi)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-1.3, 0.2, 0.7], dtype), np.array([0.9, 1.7, 2.1], dtype)
    along = rng.integers(0, 3, n)                       # the edge runs along this axis
    at_lo = rng.random((n, 3)) < 0.5
    target = np.where(at_lo, lo, hi)                    # a corner, slid along the edge:
    target[np.arange(n), along] = rng.uniform(lo[along], hi[along])
    outward = np.where(at_lo, -1.0, 1.0)
    outward[np.arange(n), along] = 0
    inward_axis = (along + rng.integers(1, 3, n)) % 3   # cross inward on one axis, outward on the other
    sign = outward.copy()
    sign[np.arange(n), inward_axis] *= -1
    d = (sign * rng.uniform(0.2, 1, (n, 3)) + (outward == 0) * rng.normal(0, 0.5, (n, 3))).astype(dtype)
    o = (target - d * rng.uniform(2, 40, (n, 1))).astype(dtype)
    return o, d, lo, hi


n = 2000
o, d, lo32, hi32 = edge_rays(np.float32, n)
truth = np.array([touches_exactly(o[i], d[i], lo32, hi32) for i in range(n)])
naive_hit, *_ = intersect_aabb_naive(o, d, lo32, hi32)
robust_hit, *_ = intersect_aabb(o, safe_inverse(d), lo32, hi32)

# %%
print(f"{n} float32 rays across box edges; {truth.sum()} really touch the box (exact arithmetic)")
print(f"  textbook test: misses {np.sum(truth & ~naive_hit)} of those (holes), hits {np.sum(~truth & naive_hit)} that do not")
print(f"  robust test:   misses {np.sum(truth & ~robust_hit)} of those, hits {np.sum(~truth & robust_hit)} that do not (harmless: a few more tests)")

# %% [output]
# 2000 float32 rays across box edges; 1006 really touch the box (exact arithmetic)
#   textbook test: misses 152 of those (holes), hits 552 that do not
#   robust test:   misses 0 of those, hits 994 that do not (harmless: a few more tests)

# %% [markdown]
# **What robustness costs.** The same recipe in float32 and float64, the truth again from
# `touches_exactly`, and each test timed on 100 000 ray-box pairs (the edge rays, repeated;
# one box per pair, as in a traversal), median of 7 runs. Both start from the raw direction:
# the robust test's time includes `safe_inverse`.

# %%
def ns_per_test(test, *args, repeat=7):
    """Median over ``repeat`` runs of one call of ``test(*args)``, in ns per ray (row of args[0])."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter(); test(*args); runs.append(time.perf_counter() - t0)
    return np.median(runs) / len(args[0]) * 1e9


def robust_from_d(o, d, lo, hi):
    return intersect_aabb(o, safe_inverse(d), lo, hi)


slab_tradeoff = {}
for dt in (np.float32, np.float64):
    o_e, d_e, lo_e, hi_e = edge_rays(dt)
    touch = np.array([touches_exactly(o_e[i], d_e[i], lo_e, hi_e) for i in range(len(o_e))])
    O, D = np.tile(o_e, (50, 1)), np.tile(d_e, (50, 1))
    LO, HI = np.tile(lo_e, (len(O), 1)), np.tile(hi_e, (len(O), 1))
    for name, test in [("textbook", intersect_aabb_naive), ("robust", robust_from_d)]:
        hit, *_ = test(o_e, d_e, lo_e, hi_e)
        slab_tradeoff[name, np.dtype(dt).name] = (ns_per_test(test, O, D, LO, HI), np.mean(~hit[touch]))
fig, ax = plt.subplots(figsize=(5, 3))
for (name, dt), (ns, holes) in slab_tradeoff.items():
    ax.plot(ns, 100 * holes, "o" if name == "robust" else "s", color="tab:blue" if dt == "float32" else "tab:orange", ms=8)
    ax.annotate(f"{name} {dt}", (ns, 100 * holes), xytext=(6, 4), textcoords="offset points", fontsize=8)
    print(f"{name:8s} {dt}: {ns:5.0f} ns per ray-box test, holes in {holes:.1%} of the rays that touch")
ax.set_xlabel("ns per ray-box test (100 000 pairs)"); ax.set_ylabel("holes (% of touching rays)")
ax.set_title("slab test: time against holes"); ax.set_xlim(0, 1.5 * ax.get_xlim()[1]); ax.margins(y=0.15)
plt.tight_layout(); plt.show()
print("robust faster than textbook here: " + ", ".join(
      f"{dt} {'yes' if slab_tradeoff['robust', dt][0] < slab_tradeoff['textbook', dt][0] else 'no'}"
      f" ({slab_tradeoff['robust', dt][0] / slab_tradeoff['textbook', dt][0]:.2f} of its time)"
      for dt in ("float32", "float64")))

# %% [markdown]
# No trade-off to make: the robust test has no holes in either precision, and in the times
# printed above (medians of 7 runs) it is also the faster one, on the machines we ran it on by
# a third or more. Not because robustness is free but because of numpy: it takes the max and min
# over the three slabs as chained `np.fmax` / `np.fmin` of columns, while the textbook's
# `np.max(..., axis=-1)` over an axis of length 3 is a slow reduction. float64 does not close
# the holes (a tenth of the touching rays still slip through): its rays are rounded in
# float64 too and graze just as closely, so more bits shrink the gap, not the rays lost in it.

# %% [markdown]
# ## Exercise 3: build the tree
#
# The input is one box per primitive (`prim_min`, `prim_max`, `(P, 3)`), so the tree knows
# nothing about triangles. The output is the flat `BVH` dataclass, one row per node in each
# array: `bounds_min`, `bounds_max` `(K, 3)`; `left`, `first`, `count` `(K,)`; `order` `(P,)`;
# and the `method` and `leaf_size` used. Node 0 is the root; an interior node has
# `count == 0` and children `left` and `left + 1`; a leaf has `left == -1` and holds the
# primitives `order[first:first + count]`, at most `leaf_size` of them.
# Both methods sort the centroids into bins (up to 16) along the widest axis of the node's box
# and cut at a bin boundary: `method="median"` at the one that comes nearest to halving the
# count (a binned median: close enough, and no sort), `method="sah"` at the one of least
# cost $C$ (above). (Sorting, or trying all three axes, is fine too; it is slower.) A bad `method` or `leaf_size < 1` is a `ValueError`.
#
# The reference builds breadth first, one level at a time, with all nodes of a level split
# in the same few array passes (binning centroids with `np.bincount`, `np.minimum.at`).
# A recursive build in Python (one function call per node) is fine too and much easier to
# write: it passes the self-check, it is just slower on big meshes. Whatever you do, make sure
# a node whose centroids are all equal still splits (in half, by count): the self-check
# builds over a thousand identical triangles.

# %% [exercise] bvh.build_bvh

# %%
# SELF-CHECK
build_bvh = check("build_bvh", build_bvh)

# %% [markdown]
# ## Exercises 4 and 5: walk the tree
#
# `closest_hit` gets the rays, the tree, and an `intersect(ray_index, prim_index)` function
# that tests pairs, `(t, u, v) = intersect(ray_index, prim_index)` for two index arrays of
# the same length (so the tree code never sees a triangle). Return `(t, prim, u, v, stats)`:
# per ray the nearest `t` in `(t_min, t_max)` (`inf` on a miss), the primitive hit (`-1` on a
# miss), its barycentrics, and a `TraversalStats` of per-ray counts.
#
# Every ray walks at once. Each active ray is *at* one node, and has a stack of nodes still
# to visit: an array of stacks, one row per ray, and a stack size per ray. Each round tests
# the primitives of the rays at a leaf in one batch, and the two children of the rays at an
# interior node in another: a ray goes on to the nearer child it hits and pushes the farther
# one if it hits both. Rays that were at a leaf, or missed both children, pop their next
# node, skipping nodes whose box starts beyond a hit found since they were pushed (so store
# that entry distance next to the node); a ray with an empty stack is done. A stack holds at
# most one node per tree level, so find the tree's depth first (walk it level by level from
# the root) and make the rows that wide. Stepping straight to the nearer child, rather than
# pushing it and popping it again, saves a push and a pop per level: measured 10–30 % of the
# whole walk. Count `nodes_visited` (boxes tested) and `prims_tested` per ray.
#
# `any_hit` returns `(hit, stats)`, a boolean per ray: the same walk with `stop_at_first`,
# since a shadow ray needs *a* hit in `(t_min, t_max)`, not the nearest.

# %% [exercise] bvh.closest_hit

# %%
# SELF-CHECK
closest_hit = check("closest_hit", closest_hit)

# %% [exercise] bvh.any_hit

# %%
# SELF-CHECK
any_hit = check("any_hit", any_hit)

# %% [markdown]
# ## Where it breaks: all-equal centroids
#
# A median or SAH split sorts or bins the centroids. When they are all equal (a mesh with a
# thousand copies of one triangle, or many tiny triangles at one point) there is no plane that
# separates them, and a naive builder recurses forever or makes one giant leaf. Yours must
# split by count instead; the tree below stays shallow and every leaf is small.

# %%
tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
same_lo = np.tile(tri.min(0), (1000, 1)); same_hi = np.tile(tri.max(0), (1000, 1))
t_same = build_bvh(same_lo, same_hi, method="sah", leaf_size=4)
leaves = t_same.count[t_same.count > 0]
print(f"1000 identical triangles: {len(t_same.count)} nodes, {len(leaves)} leaves, largest leaf {leaves.max()},"
      f" every triangle once: {np.array_equal(np.sort(t_same.order), np.arange(1000))}")
one = build_bvh(tri.min(0)[None], tri.max(0)[None])
print(f"one triangle: {len(one.count)} node; zero triangles: {len(build_bvh(np.zeros((0, 3)), np.zeros((0, 3))).count)} node")

# %% [output]
# 1000 identical triangles: 511 nodes, 256 leaves, largest leaf 4, every triangle once: True
# one triangle: 1 node; zero triangles: 1 node

# %% [markdown]
# **The textbook split, shown failing.** Below, the split as textbooks write it: 16 bins along
# the widest axis of the node's box, the cheapest cut that leaves both sides non-empty, and no
# fallback. When every centroid lands in one bin there is no such cut, so the node becomes a
# leaf (a builder that takes the cheapest cut anyway makes a child equal to its parent and
# recurses forever). Three inputs: identical triangles; duplicates; and a small model on a
# two-triangle ground plane, where every centroid falls in one bin of the plane's box.

# %%
def textbook_sah_split(lo, hi, bins=16):
    """Left-side mask of the cheapest binned SAH cut of one node, or None if no cut splits it."""
    c = (lo + hi) / 2
    node_lo, node_hi = lo.min(0), hi.max(0)
    axis = np.argmax(node_hi - node_lo)
    b = ((c[:, axis] - node_lo[axis]) / (node_hi[axis] - node_lo[axis]) * bins).astype(int).clip(0, bins - 1)
    half_area = lambda l, h: np.dot(h - l, np.roll(h - l, 1))
    best, best_left = np.inf, None
    for cut in range(1, bins):
        left = b < cut
        if left.all() or not left.any():
            continue                                    # one side empty: not a split
        cost = (half_area(lo[left].min(0), hi[left].max(0)) * left.sum()
                + half_area(lo[~left].min(0), hi[~left].max(0)) * (~left).sum())
        if cost < best:
            best, best_left = cost, left
    return best_left


def textbook_build(lo, hi, leaf_size=4, depth=0):
    """Recursive build with textbook_sah_split: (largest leaf, depth)."""
    left = textbook_sah_split(lo, hi) if len(lo) > leaf_size else None
    if left is None:
        return len(lo), depth                           # cannot split: all of it is one leaf
    a, b = (textbook_build(lo[side], hi[side], leaf_size, depth + 1) for side in (left, ~left))
    return max(a[0], b[0]), max(a[1], b[1])


def tree_depth(tree):
    depth, level = 0, np.array([0])
    while (inner := level[tree.count[level] == 0]).size:
        level, depth = np.concatenate([tree.left[inner], tree.left[inner] + 1]), depth + 1
    return depth


rng = np.random.default_rng(7)
few = np.repeat(rng.random((10, 3, 3)), 100, axis=0)
ground = np.array([[[-100, 0, -100], [100, 0, -100], [100, 0, 100]], [[-100, 0, -100], [100, 0, 100], [-100, 0, 100]]])
on_ground = np.concatenate([np.array([5.0, 1, 5]) + rng.uniform(-1, 1, (998, 3, 3)), ground])
degenerate = {"1000 copies of one triangle": (same_lo, same_hi),
              "10 triangles, 100 copies each": (few.min(1), few.max(1)),
              "998 small ones on a ground plane": (on_ground.min(1), on_ground.max(1))}
print(f"{'input (1000 triangles)':34s} {'textbook: largest leaf, depth':>30s} {'library: largest leaf, depth':>30s}")
for name, (lo_d, hi_d) in degenerate.items():
    leaf, depth = textbook_build(lo_d, hi_d)
    lib = reference_build_bvh(lo_d, hi_d, method="sah", leaf_size=4)
    print(f"{name:34s} {leaf:24d}, {depth:4d} {lib.count.max():24d}, {tree_depth(lib):4d}")

# %% [output]
# input (1000 triangles)              textbook: largest leaf, depth   library: largest leaf, depth
# 1000 copies of one triangle                            1000,    0                        4,    8
# 10 triangles, 100 copies each                           200,    5                        4,   10
# 998 small ones on a ground plane                       1000,    0                        4,   14

# %% [markdown]
# ## Putting it on a mesh
#
# A mesh's triangles give the boxes (`accel.triangle_boxes`); the pair intersector
# (`accel.pair_intersector`, read it with `pair_intersector??`) is chapter 03's watertight
# test on the rays and triangles named by two index arrays. Brute force (the library's
# `MeshIntersector(mesh, accel="brute")`) tests every ray against every triangle, in chunks.

# %%
from solutions.accel import pair_intersector, triangle_boxes, triangle_corners

_per_mesh = {}


def mesh_arrays(mesh, dtype=np.float64):
    """What tracing a mesh needs that no camera move changes, computed once per mesh and dtype:
    the corners of every triangle axis-major, ``(9, F)`` (``triangle_corners``: rows v0 xyz,
    v1 xyz, v2 xyz, the layout ``pair_intersector`` gathers from), and the unit face normals
    ``(F, 3)``."""
    key = (id(mesh), np.dtype(dtype))
    if key not in _per_mesh:
        normals = triangle_normals(*(v.astype(dtype) for v in mesh.triangles()))
        _per_mesh[key] = (mesh, triangle_corners(mesh, dtype), normals)  # keeps mesh alive: its id stays unique
    return _per_mesh[key][1:]


def mesh_pairs(mesh, origins, directions):
    """``intersect(ray, prim)`` for closest_hit on ``mesh``: chapter 03's watertight test."""
    return pair_intersector(mesh_arrays(mesh, directions.dtype)[0], origins, directions)


def brute_force(mesh, origins, directions):
    """Nearest hit of every ray against every triangle: (t, prim). The library's brute force."""
    t, prim, _, _ = accel.MeshIntersector(mesh, accel="brute").closest(origins, directions)
    return t, prim


def orbit_camera(angle_deg, elevation_deg=20.0, distance=3.2, target=(0.0, 0.0, 0.0)):
    a, e = np.radians(angle_deg), np.radians(elevation_deg)
    eye = np.array(target) + distance * np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
    return look_at(eye, target, vfov_deg=40)

# %% [markdown]
# ## Speed against work: brute force, median and SAH over mesh size
#
# Bumpy spheres from 1 000 to 100 000 triangles, rays from a camera that sees the whole mesh.
# For each: build time, the nodes visited and triangles tested per ray, and the time per ray.
# Brute force is timed on a handful of rays (it is slow by design). Every method must find the
# same nearest hits; the first line printed checks that. The trees are built and walked by
# *your* `build_bvh` and `closest_hit`: if yours is a recursive Python build, the big sizes take
# a while; shorten `SIZES` while you work on it.

# %%
SIZES = [1000, 4000, 16000, 40000, 100000]
o_bench, d_bench = primary_rays(orbit_camera(30), 32, 24)
bench = {}
for faces in SIZES:
    mesh = make_mesh("bumpy_sphere", faces=faces)
    lo, hi = triangle_boxes(mesh)
    isect = mesh_pairs(mesh, o_bench, d_bench)
    row = {"faces": len(mesh.faces)}
    for method in ("median", "sah"):
        runs = []
        for _ in range(3):
            t0 = time.perf_counter(); tree = build_bvh(lo, hi, method=method); runs.append(time.perf_counter() - t0)
        row[method + " build"] = np.median(runs), min(runs), max(runs)
        runs = []
        for _ in range(5):
            t0 = time.perf_counter(); t, prim, _, _, st = closest_hit(tree, o_bench, d_bench, isect)
            runs.append((time.perf_counter() - t0) / len(o_bench))
        row[method + " trace"] = np.median(runs), min(runs), max(runs)
        row[method + " nodes"], row[method + " tris"] = st.nodes_visited.mean(), st.prims_tested.mean()
        row[method + " prim"], row[method + " sah_cost"] = prim, sah_cost(tree)
    few = np.linspace(0, len(o_bench) - 1, 6 if faces > 20000 else 24).astype(int)
    runs = []
    for _ in range(3):
        t0 = time.perf_counter(); _, prim_b = brute_force(mesh, o_bench[few], d_bench[few])
        runs.append((time.perf_counter() - t0) / len(few))
    row["brute trace"], row["brute tris"] = (np.median(runs), min(runs), max(runs)), len(mesh.faces)
    row["agree"] = bool(np.array_equal(prim_b, row["sah prim"][few]) and np.array_equal(row["median prim"], row["sah prim"]))
    bench[faces] = row

# %%
print("all methods find the same nearest triangle:", all(r["agree"] for r in bench.values()))
print(f"{'triangles':>10s} {'tests/ray brute':>16s} {'median: nodes, tris':>20s} {'SAH: nodes, tris':>17s}")
for r in bench.values():
    print(f"{r['faces']:10d} {r['brute tris']:16d} {r['median nodes']:11.0f}, {r['median tris']:6.1f} {r['sah nodes']:8.0f}, {r['sah tris']:6.1f}")

# %% [output]
# all methods find the same nearest triangle: True
#  triangles  tests/ray brute  median: nodes, tris  SAH: nodes, tris
#        980              980          20,    5.7       20,    5.2
#       3920             3920          24,    5.3       24,    4.9
#      15680            15680          28,    4.9       28,    4.5
#      40500            40500          31,    4.4       30,    4.3
#     100820           100820          34,    4.2       33,    4.2

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
F = [r["faces"] for r in bench.values()]


def spread_plot(ax, key, scale, col, label):
    """Median of repeated runs, with a bar from the fastest to the slowest."""
    med, lo, hi = (np.array(v) * scale for v in zip(*[r[key] for r in bench.values()]))
    ax.errorbar(F, med, yerr=[med - lo, hi - med], fmt="o-", color=col, capsize=3, label=label)
    ax.set(xscale="log", yscale="log")


ax = axes[0]
for key, col in [("brute", "k"), ("median", "tab:orange"), ("sah", "tab:blue")]:
    spread_plot(ax, key + " trace", 1e6, col, key)
ax.set_xlabel("triangles"); ax.set_ylabel("µs per ray (median of 5; 3 for brute)"); ax.set_title("time per ray"); ax.legend()
ax = axes[1]
for key, col in [("median", "tab:orange"), ("sah", "tab:blue")]:
    ax.semilogx(F, [r[key + " nodes"] for r in bench.values()], "o-", color=col, label=key + ": nodes visited")
    ax.semilogx(F, [r[key + " tris"] for r in bench.values()], "s--", color=col, label=key + ": triangles tested")
ax.set_xlabel("triangles"); ax.set_ylabel("per ray"); ax.set_title("work per ray (brute force: all of them)"); ax.legend(fontsize=7)
ax = axes[2]
for key, col in [("median", "tab:orange"), ("sah", "tab:blue")]:
    spread_plot(ax, key + " build", 1e3, col, key)
ax.set_xlabel("triangles"); ax.set_ylabel("ms (median of 3)"); ax.set_title("build time"); ax.legend()
plt.tight_layout(); plt.show()
big = bench[SIZES[-1]]
print(f"{big['faces']} triangles: brute force takes {big['brute trace'][0] / big['sah trace'][0]:.0f} times as long"
      f" per ray as the SAH tree here (medians)")

# %% [markdown]
# The tests per ray (middle) grow with the logarithm of the mesh size, a straight line on the
# log axis: the article's "10 000 triangles in 25 to 40 tests" holds (nodes plus triangles,
# the 15 680 row of the table; the cell below checks it). The counts are the work, the same on
# every machine; the times (left, right) are medians of repeated runs with their spread, and
# only their scale depends on the machine. The time per ray stays far below brute force's
# (the printed ratio) and grows slowly: with 768 rays, numpy's fixed cost per traversal
# round weighs as much as the tests themselves.

# %%
tests_16k = bench[16000]["sah nodes"] + bench[16000]["sah tris"]
print(f"{bench[16000]['faces']} triangles: {tests_16k:.0f} tests per ray (SAH, nodes + triangles)")
assert 25 <= tests_16k <= 40, "the article's 25 to 40 tests do not hold here"

# %% [output]
# 15680 triangles: 32 tests per ray (SAH, nodes + triangles)

# %%
import contextlib
import io

CROSS_SIZES = (1, 2, 4, 8, 16, 32, 64, 256)
cross_runs = []
for _ in range(5):
    with contextlib.redirect_stdout(io.StringIO()):        # it prints a table per call
        cross_runs.append(accel.measure_crossover(sizes=CROSS_SIZES, width=40, height=30, repeat=1))
cross = {k: np.array([[row[k] * 1e3 for row in run] for run in cross_runs]) for k in ("brute", "bvh")}
fig, ax = plt.subplots(figsize=(6, 3.4))
for key, style, label in (("brute", "ko-", "brute force"), ("bvh", "o-", "SAH BVH, build + trace")):
    med = np.median(cross[key], axis=0)
    ax.errorbar(CROSS_SIZES, med, yerr=[med - cross[key].min(0), cross[key].max(0) - med], fmt=style,
                capsize=3, label=label)
ax.set(xscale="log", yscale="log")
ax.axvline(accel.BRUTE_FORCE_MAX_TRIANGLES, color="0.5", ls=":", label="BRUTE_FORCE_MAX_TRIANGLES")
ax.set_xlabel("triangles"); ax.set_ylabel("ms for 1 200 rays (median of 5)")
ax.legend(fontsize=8, loc="upper left"); ax.set_title("where a tree starts to pay")
plt.tight_layout(); plt.show()
tree_wins = np.median(cross["bvh"], axis=0) < np.median(cross["brute"], axis=0)
last_brute = max([n for n, w in zip(CROSS_SIZES, tree_wins) if not w], default=0)
print(f"here (1 200 rays), brute force was faster up to {last_brute} triangles"
      f" (medians); the tree was faster for {[n for n, w in zip(CROSS_SIZES, tree_wins) if w]}")

# %%
for mesh in [make_mesh("box"), make_mesh("icosphere", frequency=1)]:
    print(f"{len(mesh.faces):3d} triangles: MeshIntersector picks {accel.MeshIntersector(mesh).accel!r}"
          f" (brute force up to {accel.BRUTE_FORCE_MAX_TRIANGLES})")
tiny = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
print(f"  1 triangles: MeshIntersector picks {accel.MeshIntersector(tiny).accel!r}")

# %% [output]
#  12 triangles: MeshIntersector picks 'bvh' (brute force up to 1)
#  20 triangles: MeshIntersector picks 'bvh' (brute force up to 1)
#   1 triangles: MeshIntersector picks 'brute'

# %% [markdown]
# ## Live preview
#
# Orbit the camera around a project-made mesh; change the leaf size and the build method, and
# switch *show* to **nodes visited** or **triangles tested**: the cost view, a heat map of the
# work each pixel's ray did in the tree (the colour bar beside it gives the scale, fixed so
# that two settings compare; the line under it the mean). Small leaves mean more nodes and
# fewer triangles per ray, large leaves the other way round; the shaded picture is the same
# for every tree, which is the point of a tree. It traces a ray per pixel, and renders
# smaller when a frame takes longer than its 300 ms budget (the line under the picture says
# so). It does no more work than the scene needs: a camera move changes only the rays,
# so the tree (rebuilt only when its settings change), the triangles in the layout the pair
# intersector gathers from and their normals are made once per mesh (`tree_for`,
# `mesh_arrays`). The root box covers most of the screen, so `pixels_to_trace` projects every
# *leaf* box to the screen instead: only pixels inside one walk the tree, the rest are sky.
# Rays are float32 (the cell compares the image with float64's). Shading is chapter 04's
# Phong with a shadow ray (`any_hit`) toward one light, cast only from hits that face it. The
# cell prints what that saves.

# %%
import ipywidgets as widgets
from solutions.widgets import heat_map, live_preview

PREVIEW_MESH = make_mesh("bumpy_sphere", faces=5000)
LIGHT = np.array([3.0, 4.0, 2.0])
_trees = {}


def tree_for(mesh, method, leaf_size):
    key = (id(mesh), method, leaf_size)
    if key not in _trees:
        _trees[key] = build_bvh(*triangle_boxes(mesh), method=method, leaf_size=leaf_size)
    return _trees[key]


def pixels_to_trace(tree, camera, width, height):
    """``(H, W)`` bool: the pixels whose camera ray can hit a leaf box of ``tree``.

    A ray that meets no leaf box meets no triangle, so only these pixels need to walk the tree.
    Each leaf box is projected to the screen (its 8 corners, through the camera's own pixel
    mapping inverted) and the pixels whose centres fall in the rectangle around it are marked;
    a box reaching behind the camera marks the whole screen."""
    leaves = np.flatnonzero(tree.count > 0)
    lo, hi = tree.bounds_min[leaves, None], tree.bounds_max[leaves, None]
    pick_hi = (np.arange(8)[:, None] >> np.arange(3)) & 1 == 1          # (8, 3): the 8 corners
    corners = np.where(pick_hi, hi, lo)                                   # (leaves, 8, 3)
    # A ray's direction is s_x right + s_y up + forward: solve for (z s_x, z s_y, z).
    frame = np.stack([camera.right, camera.up, camera.forward], axis=1)
    local = np.linalg.solve(frame, (corners - camera.position).reshape(-1, 3).T).T.reshape(corners.shape)
    z = local[..., 2]
    aspect = camera.aspect if camera.aspect is not None else width / height
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (local[..., 0] / z / (camera.tan_half_fov * aspect) + 1) * width / 2
        y = (1 - local[..., 1] / z / camera.tan_half_fov) * height / 2
    # Pixel i's ray passes through x = i + 0.5; widen by a tenth of a pixel, far more than
    # rounding (float32 rays, the slab test's inflated boxes) can move a ray.
    in_front = (z > 0).all(axis=1)
    x0 = np.where(in_front, np.ceil(x.min(axis=1) - 0.6), 0).clip(0, width).astype(int)
    x1 = np.where(in_front, np.floor(x.max(axis=1) - 0.4) + 1, width).clip(0, width).astype(int)
    y0 = np.where(in_front, np.ceil(y.min(axis=1) - 0.6), 0).clip(0, height).astype(int)
    y1 = np.where(in_front, np.floor(y.max(axis=1) - 0.4) + 1, height).clip(0, height).astype(int)
    mask = np.zeros((height, width), dtype=bool)
    for a, b, c, e in zip(y0, y1, x0, x1):   # one rectangle per leaf, not per pixel
        mask[a:b, c:e] = True
    return mask


def camera_hits(mesh, camera, width, height, tree, dtype=np.float64):
    """The camera rays of the pixels that can hit a leaf box (``traced``, pixel numbers), and
    their closest hits: ``(origins, directions, traced, t, prim, stats)``."""
    o_all, d_all = primary_rays(camera, width, height, dtype=dtype)
    traced = np.flatnonzero(pixels_to_trace(tree, camera, width, height))
    o, d = o_all[traced], d_all[traced]
    t, prim, _, _, stats = closest_hit(tree, o, d, mesh_pairs(mesh, o, d))
    return o, d, traced, t, prim, stats


def per_pixel(stats, traced, n_pixels):
    """``TraversalStats`` for every pixel: a pixel that did not walk the tree did no work."""
    out = TraversalStats(np.zeros(n_pixels, np.int64), np.zeros(n_pixels, np.int64))
    out.nodes_visited[traced], out.prims_tested[traced] = stats.nodes_visited, stats.prims_tested
    return out


def render_mesh(mesh, camera, width, height, method="sah", leaf_size=4, dtype=np.float64, tree=None,
                return_hits=False):
    """Phong-shaded image of one mesh with one light and a shadow ray per lit pixel (and, with
    ``return_hits``, the primary rays' ``(t, prim, stats)`` per pixel and a count of the work).

    No more work than the scene needs: only the pixels whose ray can hit a leaf box walk the
    tree (``pixels_to_trace``), the rest see the sky; shadow rays leave only hits that face
    the light. The tree, the triangles and their normals are made
    once per mesh; a camera move only makes rays."""
    tree = tree if tree is not None else tree_for(mesh, method, leaf_size)
    corners, normals = mesh_arrays(mesh, dtype)
    n_pixels = width * height
    o, d, traced, t, prim, stats = camera_hits(mesh, camera, width, height, tree, dtype)

    hit = np.flatnonzero(prim >= 0)
    f = prim[hit]
    n = normals[f]
    n = np.where(dot(n, d[hit])[:, None] > 0, -n, n)        # face the viewer (the mesh is closed)
    p = o[hit] + t[hit, None] * d[hit]
    to_l = (LIGHT - p).astype(dtype)
    dist = norm(to_l)
    L = to_l / dist[:, None]
    facing = np.flatnonzero(dot(n, L) > 0)
    start = offset_robust(p[facing], n[facing], L[facing], np.abs(corners[0:3]).max())
    blocked, _ = any_hit(tree, start, L[facing], mesh_pairs(mesh, start, L[facing]), t_max=dist[facing])
    albedo = np.broadcast_to([0.85, 0.6, 0.3], (len(hit), 3))
    colour = ambient(albedo, 0.08)
    lit = facing[~blocked]
    colour[lit] += phong(n[lit], -d[hit][lit], L[lit], np.ones(3), albedo[lit], 0.8, 0.3, 30.0)
    image = np.broadcast_to(np.array([0.05, 0.08, 0.13]), (n_pixels, 3)).copy()
    image[traced[hit]] = colour
    image = image.reshape(height, width, 3)
    if not return_hits:
        return image
    # Per pixel; a ray culled by pixels_to_trace tested no node and no triangle.
    t_px = np.full(n_pixels, np.inf, dtype=t.dtype); t_px[traced] = t
    prim_px = np.full(n_pixels, -1, dtype=prim.dtype); prim_px[traced] = prim
    stats_px = per_pixel(stats, traced, n_pixels)
    work = dict(pixels=n_pixels, traced=len(traced), hits=len(hit), shadow=len(facing))
    return image, (t_px, prim_px, stats_px, work)


COST_VIEWS = {   # what the cost view can show: the TraversalStats field, and the top of its colour bar
    "nodes visited": ("nodes_visited", 64),
    "triangles tested": ("prims_tested", 32),
}


def preview(angle=30.0, leaf_size=4, method="sah", show="shaded", width=320, height=240):
    camera, tree = orbit_camera(angle), tree_for(PREVIEW_MESH, method, int(leaf_size))
    if show == "shaded":
        return render_mesh(PREVIEW_MESH, camera, width, height, tree=tree, dtype=np.float32)
    field, vmax = COST_VIEWS[show]
    _, _, traced, _, _, stats = camera_hits(PREVIEW_MESH, camera, width, height, tree, np.float32)
    per_ray = getattr(stats, field)
    values = getattr(per_pixel(stats, traced, width * height), field).reshape(height, width)
    return heat_map(values, f"{show} per pixel", vmax=vmax, cmap="magma",
                    note=f"{method} tree, leaf size {int(leaf_size)}: mean {per_ray.mean():.1f} {show}"
                         f" per ray that walks the tree, {tree.count.size} nodes")


controls = dict(angle=widgets.FloatSlider(value=30, min=0, max=360, step=5, description="orbit (°)"),
                leaf_size=widgets.IntSlider(value=4, min=1, max=16, description="leaf size"),
                method=widgets.Dropdown(options=["sah", "median"], value="sah", description="build"),
                show=widgets.ToggleButtons(options=["shaded", *COST_VIEWS], value="shaded", description="show"))
view = live_preview(preview, controls, budget_ms=300)
ms_orbit = view.measure("angle", [35.0, 40.0, 45.0, 50.0, 55.0, 60.0, 30.0])
controls["show"].value = "nodes visited"
ms_cost = view.measure("leaf_size", [1, 2, 8, 16, 4])
cost_by_leaf = {}
for leaf in (1, 4, 16):                 # the work the cost view shows, for three leaf sizes
    _, _, _, _, _, st = camera_hits(PREVIEW_MESH, orbit_camera(30.0), 320, 240, tree_for(PREVIEW_MESH, "sah", leaf))
    cost_by_leaf[leaf] = st.nodes_visited.mean(), st.prims_tested.mean()
controls["show"].value = "shaded"
o_30, d_30 = primary_rays(orbit_camera(30.0), 320, 240)
root = tree_for(PREVIEW_MESH, "sah", 4)
in_root_box, _, _ = intersect_aabb(o_30, safe_inverse(d_30), root.bounds_min[0], root.bounds_max[0])
image64, (_, _, _, work) = render_mesh(PREVIEW_MESH, orbit_camera(30.0), 320, 240, return_hits=True)
levels = np.abs(to_uint8(preview(30.0)).astype(int) - to_uint8(image64)).max(axis=-1)
print(f"{len(PREVIEW_MESH.faces)} triangles; per slider move, in the kernel (target 300 ms to the screen):")
print(f"  orbit, shaded:         {view.report(ms_orbit)}")
print(f"  leaf size, cost view:  {view.report(ms_cost)}")
print(f"  {work['pixels']} pixels; {in_root_box.sum()} rays hit the root box, {work['traced']} can hit a leaf box"
      f" and walk the tree ({work['traced'] / work['pixels']:.0%}); {work['hits']} hit the mesh;"
      f" {work['shadow']} shadow rays, from hits facing the light")
print(f"  float32 rays against float64: {np.count_nonzero(levels)} of {levels.size} pixels differ,"
      f" by at most {levels.max()} of 255")
print("  per ray that walks the tree: " + "; ".join(f"leaf size {k}: {n:.1f} nodes, {t:.1f} triangles"
                                                   for k, (n, t) in cost_by_leaf.items()))
view

# %% [markdown]
# ## Closing render, and two independent checks
#
# A torus and a bumpy sphere (about 18 000 triangles) rendered with your traversal at 320×240
# in float64, against `assets/reference/06_bvh.png`. That reference does not use the library's
# intersection code: `python -m tools.references 06` takes the hits from Embree (or trimesh's
# own ray tracer without `embreex`), casts the shadow rays with it too, and shades them with its
# own transcription of `render_mesh` above. Then:
#
# 1. **brute force** gives the same primary hits, triangle for triangle (on a sample of rays;
#    all of them would take a while), and
# 2. **trimesh**'s own ray tracer (a different algorithm, written by other people) agrees on
#    which rays hit and where; with `embreex` installed, Intel Embree does too.

# %%
scene_mesh = make_mesh("bumpy_sphere", faces=12000, seed=2)
torus = transform(make_mesh("torus", major_radius=1.0, minor_radius=0.25, major_segments=96, minor_segments=32),
                  scale=1.1, rotate_deg=(70, 0, 20))
both = Mesh(np.concatenate([transform(scene_mesh, scale=0.6).vertices, torus.vertices]),
                           np.concatenate([scene_mesh.faces, torus.faces + len(scene_mesh.vertices)]))
final_cam = orbit_camera(25, elevation_deg=25, distance=4.8)
final, (t_b, prim_b, stats_b, work_b) = render_mesh(both, final_cam, 320, 240, return_hits=True)
result = check_image(final, "06_bvh.png", tolerance=1)

# %%
import trimesh

o_f, d_f = primary_rays(final_cam, 320, 240)
sample = np.random.default_rng(0).choice(len(o_f), 60, replace=False)
t_bf, prim_bf = brute_force(both, o_f[sample], d_f[sample])
print(f"{len(both.faces)} triangles; BVH and brute force agree on {np.mean(prim_bf == prim_b[sample]):.0%} of 60 sampled rays"
      f" (max |Δt| {np.max(np.abs(t_bf[np.isfinite(t_bf)] - t_b[sample][np.isfinite(t_bf)])):.0e})")
tm = trimesh.Trimesh(both.vertices, both.faces, process=False)
check_rays = np.random.default_rng(1).choice(len(o_f), 1500, replace=False)
loc, ray_idx, tri_idx = trimesh.ray.ray_triangle.RayMeshIntersector(tm).intersects_location(
    o_f[check_rays], d_f[check_rays], multiple_hits=False)
tm_hit = np.zeros(len(check_rays), bool); tm_hit[ray_idx] = True
agree = np.mean(tm_hit == (prim_b[check_rays] >= 0))
print(f"trimesh (pure numpy) and the BVH agree on hit/miss for {agree:.2%} of 1500 sampled rays")
ray_idx = check_rays[ray_idx]
ours = o_f[ray_idx] + t_b[ray_idx, None] * d_f[ray_idx]
print(f"  where both hit, hit points agree within 1e-6: {np.mean(norm(ours - loc) < 1e-6):.2%}")
print(f"  per pixel: {stats_b.nodes_visited.mean():.1f} nodes visited, {stats_b.prims_tested.mean():.1f} triangles tested"
      f" ({work_b['traced']} of {work_b['pixels']} rays walk the tree)")

# %% [output]
# 17664 triangles; BVH and brute force agree on 100% of 60 sampled rays (max |Δt| 0e+00)
# trimesh (pure numpy) and the BVH agree on hit/miss for 100.00% of 1500 sampled rays
#   where both hit, hit points agree within 1e-6: 100.00%
#   per pixel: 14.1 nodes visited, 2.7 triangles tested (27137 of 76800 rays walk the tree)

# %%
try:
    from trimesh.ray.ray_pyembree import RayMeshIntersector as EmbreeIntersector
    e_tri = EmbreeIntersector(tm).intersects_first(o_f, d_f)
    print(f"Embree and the BVH agree on hit/miss for {np.mean((e_tri >= 0) == (prim_b >= 0)):.2%} of rays,"
          f" on the triangle for {np.mean(e_tri[prim_b >= 0] == prim_b[prim_b >= 0]):.2%} of hits")
except ImportError:
    print("embreex not installed: pip install embreex for the Embree check")

# %% [markdown]
# ## Wider and flatter: a 4-wide tree, walked as a wave
#
# Your tree is the one to learn from; the library's `MeshIntersector` (what the renderer uses)
# walks a different shape of the same tree, for speed in numpy. Two ideas:
#
# **Widen the tree.** `accel.widen` collapses the binary SAH tree into one whose nodes have up
# to four children: each wide node starts as one binary node and opens, three times, its
# interior child of largest surface area (replacing it by its two children). Every box is one
# of the binary tree's boxes, so nothing is lost, and the tree is half as deep. A node keeps
# its four children's boxes in one row of 24 numbers, axis-major (min x of the four children,
# min y, min z, max x, max y, max z), stored in float32, with the camera's position subtracted
# once per frame when every ray starts there (then a plane's distance is `box * (1/d)`, one
# multiply). One gather fetches all four boxes of every ray's node, and the slab test runs on
# `(4, K)` arrays.
#
# **No stacks: a wave.** In a numpy traversal most of the time is bookkeeping, and per-ray
# stacks are much of it. Instead, every round each walking ray steps to the *nearest* child box
# it hits; the other children it hits go into one pool shared by all rays. A ray whose step
# lands in a leaf tests the leaf's triangles and stops. When no ray walks any more, the pool,
# less the entries that start beyond their ray's best hit so far, is the next wave. Picking the
# nearest of four children is one integer minimum: the entry distance is a non-negative
# float32, whose bits, read as an int32, sort like the number, so the child's slot (0–3)
# fits in the two lowest bits (the cell below shows it).
#
# **Float32, decided exactly.** The boxes are rounded outwards, so no box a ray touches is
# missed. Triangles are first tested in float32 (Möller–Trumbore), which alone would leave
# cracks at shared edges; a pair goes on to chapter 03's watertight test in the rays' own
# precision unless float32 says it misses by more than a margin (1e-4 in barycentrics plus a
# bound on float32's error for that pair). So the hits are exactly those of the watertight
# test, and it stays watertight (the library's tests aim rays at every shared edge and vertex
# of closed meshes). Read it with `accel.wide_hits??` and `accel.widen??`.

# %%
keys_demo = np.array([[2.5], [0.75], [np.nan], [0.7501]], dtype=np.float32)   # entry t of 4 children, one ray
slots = np.arange(4, dtype=np.int32)[:, None]
keys = np.where(keys_demo <= np.float32(10), (keys_demo.view(np.int32) & np.int32(-4)) | slots, np.iinfo(np.int32).max)
print("keys:", keys.ravel(), "-> nearest child: slot", keys.min(axis=0)[0] & 3)

# %% [output]
# keys: [1075838976 1061158913 2147483647 1061160591] -> nearest child: slot 1

# %% [markdown]
# The cell below times your binary traversal (`closest_hit` on `build_bvh`'s tree, with the
# pair intersector of this chapter) and the library's wave on the same 320×240 camera rays at
# an 80 000-triangle mesh, one thread each, interleaved, five times, and draws the medians
# with their spread. It also counts the work per ray from both traversals' counters (for the
# wide tree, `nodes_visited` counts the four child boxes of each node visited) and checks that
# both find the same triangles.

# %%
import statistics

wave_mesh = make_mesh("bumpy_sphere", faces=80000)
wave_cam = orbit_camera(30.0)
o_w, d_w = primary_rays(wave_cam, 320, 240)
binary_tree = build_bvh(*triangle_boxes(wave_mesh))
wide_isect = accel.MeshIntersector(wave_mesh, accel="bvh", threads=1)
wide = wide_isect.wide
runs = {"binary tree, stacks (yours)": [], "4-wide tree, a wave (library)": []}
for _ in range(5):
    start = time.perf_counter()
    t_bin, prim_bin, _, _, st_bin = closest_hit(binary_tree, o_w, d_w, mesh_pairs(wave_mesh, o_w, d_w))
    runs["binary tree, stacks (yours)"].append(time.perf_counter() - start)
    start = time.perf_counter()
    t_wide, prim_wide, _, _ = wide_isect.closest(o_w, d_w)
    runs["4-wide tree, a wave (library)"].append(time.perf_counter() - start)
st_wide = wide_isect.last_stats
gains = [b / w for b, w in zip(*runs.values())]
both_hit = (prim_bin >= 0) & (prim_wide >= 0)
print(f"{len(wave_mesh.faces)} triangles: {len(binary_tree.count)} binary nodes -> {len(wide.child)} wide nodes"
      f" ({np.mean(~np.isnan(wide.boxes[:, :4])) * 4:.2f} children each on average), {len(wide.count)} leaves")
for name, secs in runs.items():
    print(f"  {name}: {1e3 * statistics.median(secs):.0f} ms median ({1e3 * min(secs):.0f}-{1e3 * max(secs):.0f}),"
          f" {len(o_w) / statistics.median(secs) / 1e3:.0f}k rays/s")
print(f"  the wave is {statistics.median(gains):.2f}x faster (median of 5 paired runs; {min(gains):.2f}-{max(gains):.2f})")
print(f"  boxes tested per ray: {st_bin.nodes_visited.mean():.1f} binary, {st_wide.nodes_visited.mean():.1f} wide;"
      f" triangles per ray: {st_bin.prims_tested.mean():.1f} and {st_wide.prims_tested.mean():.1f}")
print(f"  same hit or miss on {np.mean((prim_bin >= 0) == (prim_wide >= 0)):.2%} of rays, same triangle on"
      f" {np.mean(prim_bin[both_hit] == prim_wide[both_hit]):.2%} of hits, max |dt| {np.max(np.abs(t_bin[both_hit] - t_wide[both_hit]), initial=0):.0e}")
fig, (ax_t, ax_w) = plt.subplots(1, 2, figsize=(10, 3))
names = list(runs)
med = [1e3 * statistics.median(runs[k]) for k in names]
err = [[m - 1e3 * min(runs[k]) for m, k in zip(med, names)], [1e3 * max(runs[k]) - m for m, k in zip(med, names)]]
ax_t.barh(names, med, xerr=err, color=["tab:gray", "tab:blue"], capsize=4)
ax_t.set_xlabel("ms per 320x240 frame (median, bars: min-max of 5)")
work = {"boxes tested": (st_bin.nodes_visited.mean(), st_wide.nodes_visited.mean()),
        "triangles tested": (st_bin.prims_tested.mean(), st_wide.prims_tested.mean())}
x = np.arange(len(work))
ax_w.bar(x - 0.2, [v[0] for v in work.values()], 0.4, color="tab:gray", label="binary")
ax_w.bar(x + 0.2, [v[1] for v in work.values()], 0.4, color="tab:blue", label="4-wide")
ax_w.set_xticks(x, list(work)); ax_w.set_ylabel("per ray (mean)"); ax_w.legend()
plt.tight_layout(); plt.show()

# %% [markdown]
# ## How fast is this, next to what you would use instead?
#
# Your traversal is the library's: the project's benchmarks (`python -m benchmarks`, see the
# README) time it against Intel Embree (through `embreex`), Mitsuba 3 and trimesh on meshes of
# 260 000 and a million triangles, and write `benchmarks/REPORT.md`. The cell shows the
# figures of its last run and draws the ratios to Embree (Embree, C++ with SIMD, is many times
# faster: the project set out to reach a third of it). `sah` is the library's 4-wide wave;
# `sah, binary stacks (old)` walks the binary tree with a stack per ray, as your `closest_hit`
# does, on the same tree and rays. Most of a numpy traversal's time is the
# bookkeeping of walking every ray at once (stacks, gathers, compaction), which Embree does in
# registers; the "kernels-only ceiling" is what numpy would reach with no bookkeeping at all,
# from the same counts of nodes and triangles per ray. Even that stays well below Embree, so a
# faster numpy tracer needs less work per ray (fewer nodes, fewer triangles), not only less
# overhead. (`benchmarks/REPORT.md` has the full charts, with the time split by stage.)

# %%
bench = ROOT / "benchmarks"
if (bench / "REPORT.md").exists():
    wanted = ("vs Embree,", "SAH build", "ceiling", "differ")   # of the report's summary table
    ratios = {}
    for line in (bench / "REPORT.md").read_text().split("## 1.")[0].splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 5 and any(w in cells[1] for w in wanted):
            print(f"{cells[1]}: {cells[2]}")
            if "vs Embree" in cells[1] and cells[2].endswith("×"):
                ratios[cells[1].replace(" vs Embree", "")] = float(cells[2].rstrip("×"))
    fig, ax = plt.subplots(figsize=(9, 0.32 * len(ratios) + 1.2))
    names = list(ratios)
    ax.barh(range(len(names)), [ratios[k] for k in names], color="tab:blue", label="this library (numpy)")
    ax.axvline(1 / 3, color="tab:red", ls="--", label="the project's target: 1/3 of Embree")
    ax.axvline(1.0, color="k", lw=1, label="Embree")
    ax.set_yticks(range(len(names)), names, fontsize=9)
    ax.invert_yaxis()
    ax.set_xlabel("speed relative to Embree (rays per second; Embree = 1)", fontsize=10)
    ax.set_title("the last benchmark run: the numpy BVH against Intel Embree", fontsize=11)
    ax.legend(fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    plt.tight_layout(); plt.show()
else:
    print("benchmarks/REPORT.md is not here (an installed copy of the library): see the project's README")

# %% [markdown]
# ## What you have now
#
# - `safe_inverse` and a slab test that keeps rays in a face, on an edge, or grazing a corner.
# - `build_bvh`, median or SAH, that survives degenerate input, and `closest_hit` / `any_hit`
#   that count their work.
# - Measured: where a tree starts to pay (the crossover chart), and that it cuts a hundred
#   thousand tests per ray to under forty.
# - The cost view: the work per pixel, which the leaf size and the build method trade between
#   nodes and triangles while the picture stays the same.
# - The library's fast path: the same tree widened to four children and walked as a wave in
#   float32, with the watertight test deciding every pair float32 cannot rule out, and its
#   measured gain over the binary walk.
