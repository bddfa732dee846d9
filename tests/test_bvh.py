"""BVH build and traversal against an independent brute force over all triangles."""
import numpy as np
import pytest

from solutions.bvh import BVH, any_hit, build_bvh, closest_hit, sah_cost
from solutions.mesh import make_mesh
from solutions.triangle import intersect_triangle


def soup(n, seed=0, spread=1.0, size=0.08):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-spread, spread, (n, 1, 3))
    return c + rng.normal(0, size, (n, 3, 3))


def sphere(subdivisions=2):
    m = make_mesh("icosphere", subdivisions=subdivisions)
    return m.vertices[m.faces]


def rays(n, seed=1, target=0.0):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-3, 3, (n, 3))
    aim = rng.uniform(-1, 1, (n, 3)) * 1.2 + target
    return o, aim - o


def brute(tri, o, d, t_max=np.inf):
    """(t, index) of the nearest triangle for every ray, numpy over all triangles."""
    t, _, _ = intersect_triangle(o[:, None], d[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])
    t = np.where(t < np.broadcast_to(np.asarray(t_max), (len(o),))[:, None], t, np.inf)
    return t.min(axis=1), np.where(np.isfinite(t.min(axis=1)), t.argmin(axis=1), -1), t


def pair_intersector(tri, o, d, counter=None):
    def intersect(ray, prim):
        if counter is not None:
            np.add.at(counter, ray, 1)
        return intersect_triangle(o[ray], d[ray], tri[prim, 0], tri[prim, 1], tri[prim, 2])
    return intersect


def build(tri, method, leaf_size=4):
    return build_bvh(tri.min(axis=1), tri.max(axis=1), method=method, leaf_size=leaf_size)


def check_structure(bvh: BVH, tri):
    n_prims = len(tri)
    leaves = np.flatnonzero(bvh.left < 0)
    assert np.all(bvh.count[bvh.left >= 0] == 0)
    assert np.all(bvh.count[leaves] <= bvh.leaf_size)
    slots = np.concatenate([np.arange(f, f + c) for f, c in zip(bvh.first[leaves], bvh.count[leaves])] + [[]])
    assert np.array_equal(np.sort(bvh.order[slots.astype(int)]), np.arange(n_prims))  # once each
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    for leaf in leaves:
        prims = bvh.order[bvh.first[leaf]:bvh.first[leaf] + bvh.count[leaf]]
        assert np.all(lo[prims] >= bvh.bounds_min[leaf]) and np.all(hi[prims] <= bvh.bounds_max[leaf])
    inner = np.flatnonzero(bvh.left >= 0)
    for child in (bvh.left[inner], bvh.left[inner] + 1):
        assert np.all(bvh.bounds_min[child] >= bvh.bounds_min[inner])
        assert np.all(bvh.bounds_max[child] <= bvh.bounds_max[inner])
    # every node but the root is the child of exactly one interior node
    children = np.concatenate([bvh.left[inner], bvh.left[inner] + 1])
    assert np.array_equal(np.sort(children), np.arange(1, len(bvh.left)))


def check_traversal(bvh, tri, o, d, t_max=np.inf):
    t_ref, i_ref, t_all = brute(tri, o, d, t_max)
    counter = np.zeros(len(o), dtype=np.int64)
    t, prim, u, v, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d, counter), t_max=t_max)
    assert np.array_equal(t, t_ref)
    hit = prim >= 0
    assert np.array_equal(hit, i_ref >= 0)
    assert np.array_equal(t_all[np.flatnonzero(hit), prim[hit]], t_ref[hit])  # a nearest one
    assert np.array_equal(stats.prims_tested, counter)
    assert np.all(stats.nodes_visited >= 1)
    occluded, stats_any = any_hit(bvh, o, d, pair_intersector(tri, o, d), t_max=t_max)
    assert np.array_equal(occluded, np.isfinite(t_ref))
    assert np.all(stats_any.nodes_visited >= 1)
    return stats


@pytest.mark.parametrize("method", ["sah", "median"])
@pytest.mark.parametrize("leaf_size", [1, 4, 8])
def test_random_soup_matches_brute_force(method, leaf_size):
    tri = soup(600, seed=leaf_size)
    o, d = rays(700, seed=leaf_size)
    bvh = build(tri, method, leaf_size)
    check_structure(bvh, tri)
    check_traversal(bvh, tri, o, d)


@pytest.mark.parametrize("method", ["sah", "median"])
def test_closed_mesh_matches_brute_force(method):
    tri = sphere(2)
    rng = np.random.default_rng(3)
    o, d = rays(600, seed=4)
    o[:100] = rng.uniform(-0.3, 0.3, (100, 3))  # rays starting inside the sphere
    bvh = build(tri, method)
    check_structure(bvh, tri)
    stats = check_traversal(bvh, tri, o, d)
    assert np.all(stats.nodes_visited[:100] > 1)


def test_per_ray_t_max_float32_and_any_hit_stops_early():
    tri = soup(400, seed=5, spread=1.0)
    o, d = rays(500, seed=6)
    t_max = np.random.default_rng(7).uniform(0.2, 2.0, len(o))
    bvh = build(tri, "sah")
    check_traversal(bvh, tri, o, d, t_max=t_max)
    t, prim, *_ , stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d))
    _, stats_any = any_hit(bvh, o, d, pair_intersector(tri, o, d))
    assert stats_any.prims_tested.sum() < stats.prims_tested.sum()
    t32, *_ = closest_hit(bvh, o.astype(np.float32), d.astype(np.float32), pair_intersector(
        tri.astype(np.float32), o.astype(np.float32), d.astype(np.float32)))
    assert t32.dtype == np.float32
    assert np.array_equal(np.isfinite(t32), np.isfinite(t)) or np.mean(np.isfinite(t32) == np.isfinite(t)) > 0.99


def test_rays_missing_root_visit_one_node():
    tri = soup(100)
    bvh = build(tri, "sah")
    o = np.array([[10.0, 10.0, 10.0], [0.0, 0.0, 5.0]])
    d = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    *_, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d))
    assert stats.nodes_visited[0] == 1 and stats.prims_tested[0] == 0
    assert stats.nodes_visited[1] >= 1


def degenerate_cases():
    rng = np.random.default_rng(8)
    one = soup(1)
    same_centroid = np.array([[[-a, 0, 0], [a, 0, 0], [0, a, 0.1]] for a in np.linspace(0.1, 1, 40)])
    same_centroid = same_centroid - same_centroid.mean(axis=1, keepdims=True)
    duplicates = np.repeat(soup(3, seed=9), 30, axis=0)
    thin = np.stack([np.array([[x, 0, 0], [x + 0.5, 0.01, 0], [x, 0, 0.01]]) for x in
                     np.sort(rng.uniform(0, 1000, 300)) * np.geomspace(1e-3, 1, 300)])
    return {"one": one, "same_centroid": same_centroid, "duplicates": duplicates, "thin": thin}


@pytest.mark.parametrize("case", ["one", "same_centroid", "duplicates", "thin"])
@pytest.mark.parametrize("method", ["sah", "median"])
def test_degenerate_inputs(case, method):
    tri = degenerate_cases()[case]
    bvh = build(tri, method, leaf_size=4)
    check_structure(bvh, tri)
    lo, hi = tri.min(axis=(0, 1)), tri.max(axis=(0, 1))
    rng = np.random.default_rng(10)
    target = rng.uniform(lo, hi, (300, 3))
    o = target + rng.normal(0, 1, (300, 3)) * (hi - lo + 0.1)
    check_traversal(bvh, tri, o, target - o)


def test_zero_primitives():
    bvh = build_bvh(np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(bvh.order) == 0
    assert np.all(bvh.bounds_min[0] > bvh.bounds_max[0])   # the union of no boxes is empty
    o, d = rays(10)
    t, prim, u, v, stats = closest_hit(bvh, o, d, lambda r, p: (np.full(len(r), np.inf),) * 3)
    assert np.all(np.isinf(t)) and np.all(prim == -1) and np.all(stats.prims_tested == 0)
    assert not any_hit(bvh, o, d, lambda r, p: (np.full(len(r), np.inf),) * 3)[0].any()


def test_sah_beats_median_on_skewed_mesh():
    rng = np.random.default_rng(11)
    dense = soup(900, seed=12, spread=0.05, size=0.005)
    sparse = soup(100, seed=13, spread=5.0, size=0.2) + [6.0, 0, 0]
    tri = np.concatenate([dense, sparse])[rng.permutation(1000)]
    sah, median = build(tri, "sah"), build(tri, "median")
    check_structure(sah, tri)
    assert sah_cost(sah) < sah_cost(median)


def test_bad_arguments():
    with pytest.raises(ValueError, match="method"):
        build_bvh(np.zeros((2, 3)), np.ones((2, 3)), method="octree")
    with pytest.raises(ValueError, match="prim_max"):
        build_bvh(np.zeros((2, 3)), np.ones((3, 3)))


def test_embree_agrees():
    embree = pytest.importorskip("embreex.rtcore_scene")
    mesh_construction = pytest.importorskip("embreex.mesh_construction")
    tri = sphere(3)
    rng = np.random.default_rng(14)
    o = rng.uniform(-3, 3, (2000, 3))
    d = rng.uniform(-0.8, 0.8, (2000, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scene = embree.EmbreeScene()
    mesh_construction.TriangleMesh(scene, tri.astype(np.float32))
    res = scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
    e_hit = res["primID"] >= 0
    bvh = build(tri, "sah")
    t, prim, *_ = closest_hit(bvh, o, d, pair_intersector(tri, o, d))
    assert np.mean(e_hit == (prim >= 0)) > 0.999
    both = e_hit & (prim >= 0)
    assert np.allclose(t[both], res["tfar"][both], rtol=1e-4, atol=1e-5)
    assert np.mean(prim[both] == res["primID"][both]) > 0.99


# --- behaviour against independent counts ---------------------------------------------------
# Everything below is checked against quantities computed here from the geometry alone: a
# float64 slab test of the tree's boxes, the primitives of each subtree, the surface areas of
# boxes rebuilt from the primitives. Nothing depends on how the traversal is written, only on
# what the module documents: the flat layout, ordered traversal that skips boxes beyond the
# nearest hit so far, and the counters (box tests per ray, primitive tests per ray).

import signal  # noqa: E402
from contextlib import contextmanager  # noqa: E402


@contextmanager
def deadline(seconds):
    """Fail (instead of hanging) if the block takes longer than ``seconds``."""
    def expired(signum, frame):
        raise TimeoutError(f"took more than {seconds} s")
    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(autouse=True)
def bounded_work():
    """Every test here takes well under a second; a build or a traversal that does not make
    progress fails after 20 s instead of hanging."""
    with deadline(20):
        yield


def subtree_prims(bvh):
    """The primitives under every node, from the leaves up (the layout of the module docstring)."""
    prims = [None] * len(bvh.left)
    for node in range(len(bvh.left) - 1, -1, -1):
        if bvh.left[node] < 0:
            prims[node] = bvh.order[bvh.first[node]:bvh.first[node] + bvh.count[node]]
        else:
            prims[node] = np.concatenate([prims[bvh.left[node]], prims[bvh.left[node] + 1]])
    return prims


def half_area(lo, hi):
    e = np.maximum(hi - lo, 0)
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]


def check_tight(bvh, tri):
    """Every node's box is exactly the union of the boxes of the primitives under it, and
    interior nodes come before their children."""
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    inner = np.flatnonzero(bvh.left >= 0)
    assert np.all(bvh.left[inner] > inner)
    assert np.all(bvh.left[bvh.left < 0] == -1)   # the layout marks leaves with -1
    assert bvh.left.dtype == bvh.first.dtype == bvh.count.dtype == np.int32 and bvh.order.dtype == np.int64
    for node, p in enumerate(subtree_prims(bvh)):
        assert len(p) > 0
        np.testing.assert_array_equal(bvh.bounds_min[node], lo[p].min(axis=0))
        np.testing.assert_array_equal(bvh.bounds_max[node], hi[p].max(axis=0))


def sah_brute(bvh, tri, traversal_cost=1.0, intersect_cost=1.0):
    """SAH cost of the tree from boxes rebuilt from its primitives."""
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    areas, counts, inner = [], [], []
    for node, p in enumerate(subtree_prims(bvh)):
        areas.append(half_area(lo[p].min(axis=0), hi[p].max(axis=0)))
        counts.append(len(p) if bvh.left[node] < 0 else 0)
        inner.append(bvh.left[node] >= 0)
    areas, counts, inner = np.array(areas), np.array(counts), np.array(inner)
    if areas[0] == 0:
        areas = np.ones_like(areas)
    return (traversal_cost * areas[inner].sum() + intersect_cost * (areas * counts).sum()) / areas[0]


def split_quality(bvh, tri):
    """(sum of the SAH costs of the splits the build chose, sum of the best costs of a full
    sweep over all three axes of centroid-sorted partitions), over the interior nodes."""
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    centroid = (lo + hi) / 2
    prims = subtree_prims(bvh)
    chosen = best = 0.0
    for node in np.flatnonzero(bvh.left >= 0):
        a, b = prims[bvh.left[node]], prims[bvh.left[node] + 1]
        chosen += half_area(lo[a].min(0), hi[a].max(0)) * len(a) + half_area(lo[b].min(0), hi[b].max(0)) * len(b)
        p = prims[node]
        n = len(p)
        costs = []
        for axis in range(3):
            s = p[np.argsort(centroid[p, axis], kind="stable")]
            left = half_area(np.minimum.accumulate(lo[s]), np.maximum.accumulate(hi[s]))[:-1]
            right = half_area(np.minimum.accumulate(lo[s][::-1]), np.maximum.accumulate(hi[s][::-1]))[::-1][1:]
            costs.append(np.min(left * np.arange(1, n) + right * np.arange(n - 1, 0, -1)))
        best += min(costs)
    return chosen, best


def slab(o, d, lo, hi):
    """Entry and exit distances of every ray through every box, (N, K) each, plain float64."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1 / d[:, None]
        t0, t1 = (lo[None] - o[:, None]) * inv, (hi[None] - o[:, None]) * inv
    return np.nanmax(np.minimum(t0, t1), axis=-1), np.nanmin(np.maximum(t0, t1), axis=-1)


def work_bounds(bvh, o, d, t_hit, t_min=0.0, t_max=np.inf):
    """Per ray, (fewest, most) box tests and primitive tests of any correct ordered traversal.

    Fewest: every node whose box is entered before the nearest hit (before t_max if none)
    must be opened, and every primitive of such a leaf tested. Most: only nodes whose box the
    ray meets at all in (t_min, t_max) can be. The root's box test counts once; an opened
    interior node tests its two children. A 1e-9 margin covers rounding in the boxes' tests."""
    enter, leave = slab(o, d, bvh.bounds_min, bvh.bounds_max)
    enter = np.maximum(enter, t_min)
    leave = np.minimum(leave, np.broadcast_to(t_max, (len(o),))[:, None])
    tol = 1e-9 * (1 + np.abs(enter))
    until = np.where(np.isfinite(t_hit), t_hit, np.broadcast_to(t_max, (len(o),)))[:, None]
    surely = (enter < leave - tol) & (enter < until - tol)
    maybe = enter <= leave + tol
    inner = bvh.left >= 0
    # a node can be opened only if its parent was
    parent = np.full(len(bvh.left), -1)
    parent[bvh.left[inner]], parent[bvh.left[inner] + 1] = np.flatnonzero(inner), np.flatnonzero(inner)
    for node in range(1, len(bvh.left)):
        surely[:, node] &= surely[:, parent[node]]
        maybe[:, node] &= maybe[:, parent[node]]
    count = bvh.count.astype(np.int64)
    return (1 + 2 * (surely & inner).sum(1), 1 + 2 * (maybe & inner).sum(1),
            (surely * count).sum(1), (maybe * count).sum(1))


def brute_all(tri, o, d, t_min=0.0, t_max=np.inf):
    """Nearest hit (t, prim, u, v) of each ray over all triangles, and whether any is hit."""
    t, u, v = intersect_triangle(o[:, None], d[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2],
                                 t_min=t_min)
    t = np.where(t < np.broadcast_to(np.asarray(t_max), (len(o),))[:, None], t, np.inf)
    j = np.argmin(t, axis=1)
    rows = np.arange(len(o))
    best = t[rows, j]
    return best, np.where(np.isfinite(best), j, -1), u[rows, j], v[rows, j]


@pytest.fixture(scope="module")
def scene():
    tri = soup(500, seed=21, spread=1.5, size=0.12)
    o, d = rays(600, seed=22)
    d *= np.random.default_rng(23).uniform(0.3, 3.0, (len(d), 1))   # directions of any length
    return tri, o, d


@pytest.mark.parametrize("method", ["sah", "median"])
@pytest.mark.parametrize("batch_size", [1 << 18, 600, 599, 64, 7, 1])
def test_results_and_counters_in_batches(scene, method, batch_size):
    """t, prim, u and v equal the brute force's for every batch size (several batches, a last
    batch that is short); the primitive counter equals the intersector's calls; the box
    counter lies within the bounds of any correct traversal."""
    tri, o, d = scene
    if batch_size < 64:   # many small batches: fewer rays keep it quick
        o, d = o[:25 * batch_size + 3], d[:25 * batch_size + 3]
    bvh = build(tri, method)
    t_ref, i_ref, u_ref, v_ref = brute_all(tri, o, d)
    counter = np.zeros(len(o), dtype=np.int64)
    t, prim, u, v, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d, counter), batch_size=batch_size)
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(prim, i_ref)      # no ties in a random soup
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_array_equal(v, v_ref)
    assert 0.2 < np.mean(prim >= 0) < 0.95
    np.testing.assert_array_equal(stats.prims_tested, counter)
    nodes_lo, nodes_hi, prims_lo, prims_hi = work_bounds(bvh, o, d, t_ref)
    assert np.all(nodes_lo <= stats.nodes_visited) and np.all(stats.nodes_visited <= nodes_hi)
    assert np.all(prims_lo <= stats.prims_tested) and np.all(stats.prims_tested <= prims_hi)
    assert np.all(stats.nodes_visited % 2 == 1)
    # any-hit in the same batches: the same rays are hit, each stopping at its first hit
    counter_any = np.zeros(len(o), dtype=np.int64)
    _, prim_any, _, _, stats_any = closest_hit(bvh, o, d, pair_intersector(tri, o, d, counter_any),
                                               stop_at_first=True, batch_size=batch_size)
    np.testing.assert_array_equal(prim_any >= 0, i_ref >= 0)
    np.testing.assert_array_equal(stats_any.prims_tested, counter_any)
    assert np.all(stats_any.prims_tested <= stats.prims_tested)
    assert np.all(stats_any.nodes_visited <= stats.nodes_visited) and np.all(stats_any.nodes_visited % 2 == 1)


def test_ordered_traversal_does_little_more_than_it_must(scene):
    """Front to back with pruning: the work is close to the least any correct traversal does
    (measured: 1.011x the primitive tests, 1.006x the box tests, where testing every box
    the ray meets would be 1.4x and 1.3x); visiting the farther child first costs more."""
    tri, o, d = scene
    bvh = build(tri, "sah")
    t_ref = brute_all(tri, o, d)[0]
    *_, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d))
    nodes_lo, _, prims_lo, _ = work_bounds(bvh, o, d, t_ref)
    assert stats.prims_tested.sum() <= 1.08 * prims_lo.sum()
    assert stats.nodes_visited.sum() <= 1.05 * nodes_lo.sum()


@pytest.mark.parametrize("method", ["sah", "median"])
def test_windows_and_any_hit_against_brute_force(scene, method):
    """t_min > 0, a per-ray t_max (some exactly on a hit), and any-hit: the same answers as
    the brute force, any-hit doing no more work than closest-hit."""
    tri, o, d = scene
    bvh = build(tri, method)
    t_all = brute_all(tri, o, d)[0]
    rng = np.random.default_rng(24)
    t_max = rng.uniform(0.5, 3.0, len(o))
    t_max[::5] = np.where(np.isfinite(t_all[::5]), t_all[::5], 2.0)   # exactly on the nearest hit: excluded
    t_min = 0.05
    t_ref, i_ref, u_ref, v_ref = brute_all(tri, o, d, t_min=t_min, t_max=t_max)
    counter = np.zeros(len(o), dtype=np.int64)
    t, prim, u, v, stats = closest_hit(bvh, o, d, pair_intersector_limits(tri, o, d, counter, t_min),
                                       t_min=t_min, t_max=t_max, batch_size=128)
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(prim, i_ref)
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_array_equal(v, v_ref)
    np.testing.assert_array_equal(stats.prims_tested, counter)
    nodes_lo, nodes_hi, prims_lo, prims_hi = work_bounds(bvh, o, d, t_ref, t_min, t_max)
    assert np.all(nodes_lo <= stats.nodes_visited) and np.all(stats.nodes_visited <= nodes_hi)
    assert np.all(prims_lo <= stats.prims_tested) and np.all(stats.prims_tested <= prims_hi)
    counter_any = np.zeros(len(o), dtype=np.int64)
    occluded, stats_any = any_hit(bvh, o, d, pair_intersector_limits(tri, o, d, counter_any, t_min),
                                  t_min=t_min, t_max=t_max)
    np.testing.assert_array_equal(occluded, np.isfinite(t_ref))
    np.testing.assert_array_equal(stats_any.prims_tested, counter_any)
    assert np.all(stats_any.prims_tested <= stats.prims_tested)
    assert np.all(stats_any.nodes_visited <= stats.nodes_visited)
    assert np.all(stats_any.nodes_visited % 2 == 1) and np.all(stats_any.nodes_visited <= nodes_hi)
    assert stats_any.prims_tested[occluded].sum() < stats.prims_tested[occluded].sum()


def pair_intersector_limits(tri, o, d, counter, t_min):
    def intersect(ray, prim):
        np.add.at(counter, ray, 1)
        return intersect_triangle(o[ray], d[ray], tri[prim, 0], tri[prim, 1], tri[prim, 2], t_min=t_min)
    return intersect


def hand_tree():
    """Root over two leaves along x: leaf 1 holds triangles 0, 1 (x in [0, 1]), leaf 2 holds
    triangle 2 (x in [4, 5]). The triangles stand across the x axis, facing it."""
    tri = np.array([[[0.5, -1, -1], [0.5, 1, -1], [0.5, 0, 1]],
                    [[1.0, -1, -1], [1.0, 1, -1], [1.0, 0, 1]],
                    [[4.5, -1, -1], [4.5, 1, -1], [4.5, 0, 1]]])
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    bvh = BVH(bounds_min=np.array([lo.min(0), lo[:2].min(0), lo[2]]),
              bounds_max=np.array([hi.max(0), hi[:2].max(0), hi[2]]),
              left=np.array([1, -1, -1], np.int32), first=np.array([0, 0, 2], np.int32),
              count=np.array([0, 2, 1], np.int32), order=np.array([0, 1, 2]))
    return bvh, tri


@pytest.mark.parametrize("batch_size", [1 << 18, 1])
def test_hand_built_tree_exact_counts(batch_size):
    """Counts any ordered traversal gives on a tree of three nodes: the root box, then both
    children's boxes (3 box tests); the near leaf's primitives; the far leaf only if its box
    starts before the hit."""
    bvh, tri = hand_tree()
    o = np.array([[-5, 0, 0], [10, 0, 0], [2.5, -5, 0], [-5, 5, 0], [2.5, 0, 0], [2.5, 0, 0], [0.75, 0, 0]], float)
    d = np.array([[1, 0, 0], [-2, 0, 0], [0, 1, 0], [1, 0, 0], [1, 0, 0], [-0.5, 0, 0], [1, 0, 0]], float)
    # from -x: hits triangle 0 at t = 5.5, the far leaf (entered at 9.5) is skipped
    # from +x (|d| = 2): hits triangle 2 at t = 2.75; leaf 1 (entered at 4.5) is skipped
    # a ray through the root's box between the leaves' boxes, along y: it misses both children
    # a ray missing the root: one box test
    # from between the leaves, towards +x: leaf 2 only; towards -x: leaf 1 only (t = 3 to x = 1)
    # from inside leaf 1 at x = 0.75 towards +x: triangle 1 at t = 0.25 (triangle 0 is behind)
    counter = np.zeros(len(o), dtype=np.int64)
    t, prim, u, v, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d, counter), batch_size=batch_size)
    np.testing.assert_array_equal(prim, [0, 2, -1, -1, 2, 1, 1])
    np.testing.assert_array_equal(t, [5.5, 2.75, np.inf, np.inf, 2.0, 3.0, 0.25])
    np.testing.assert_array_equal(stats.nodes_visited, [3, 3, 3, 1, 3, 3, 3])
    np.testing.assert_array_equal(stats.prims_tested, [2, 1, 0, 0, 1, 2, 2])
    np.testing.assert_array_equal(stats.prims_tested, counter)
    np.testing.assert_allclose(u[prim >= 0], brute_all(tri, o, d)[2][prim >= 0], atol=1e-15)
    # t_min between the two triangles of leaf 1 (t = 5.5 and 6): the second one is hit, the
    # far leaf (entered at 9.5) skipped; t_min past leaf 1's box (t <= 6): only the far leaf
    o2, d2 = np.array([[-5, 0, 0.0]]), np.array([[1, 0, 0.0]])
    # (the intersector ignores t_min: closest_hit itself must leave out a hit exactly at t_min)
    for t_min, hit, t_hit, prims in [(5.5, 1, 6.0, 2), (5.75, 1, 6.0, 2), (6.5, 2, 9.5, 1)]:
        t, prim, _, _, stats = closest_hit(bvh, o2, d2, pair_intersector(tri, o2, d2), t_min=t_min)
        assert (prim[0], t[0], stats.nodes_visited[0], stats.prims_tested[0]) == (hit, t_hit, 3, prims)
    # a hit exactly at t_max is left out too; any-hit sees triangle 0 (index 0 counts as a hit)
    t, prim, _, _, _ = closest_hit(bvh, o2, d2, pair_intersector(tri, o2, d2), t_max=5.5)
    assert prim[0] == -1 and t[0] == np.inf
    t, prim, _, _, _ = closest_hit(bvh, o2, d2, pair_intersector(tri, o2, d2), t_max=np.array([6.0]))
    assert prim[0] == 0 and t[0] == 5.5
    occluded, stats = any_hit(bvh, o2, d2, pair_intersector(tri, o2, d2), t_max=5.75)
    assert occluded[0] and stats.prims_tested[0] == 2 and stats.nodes_visited[0] == 3
    occluded, _ = any_hit(bvh, o2, d2, pair_intersector(tri, o2, d2), t_max=5.5)
    assert not occluded[0]


def test_hand_built_tree_deeper_exact_counts():
    """Root -> (A, B), A -> (leaf a0, leaf a1), B a leaf: a ray along +x through all of them
    opens the root and A (1 + 2 + 2 box tests) and skips B once a0 is hit."""
    tri = np.array([[[x, -1, -1], [x, 1, -1], [x, 0, 1]] for x in (0.5, 2.5, 8.5)])
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    box = lambda p: (lo[p].min(0), hi[p].max(0))  # noqa: E731
    nodes = [box([0, 1, 2]), box([0, 1]), box([2]), box([0]), box([1])]
    bvh = BVH(bounds_min=np.array([b[0] for b in nodes]), bounds_max=np.array([b[1] for b in nodes]),
              left=np.array([1, 3, -1, -1, -1], np.int32), first=np.array([0, 0, 2, 0, 1], np.int32),
              count=np.array([0, 0, 1, 1, 1], np.int32), order=np.array([0, 1, 2]))
    o = np.array([[-5, 0, 0], [20, 0, 0], [1.5, 0, 0]], float)
    d = np.array([[1, 0, 0], [-1, 0, 0], [1, 0, 0]], float)
    t, prim, _, _, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d))
    np.testing.assert_array_equal(prim, [0, 2, 1])
    np.testing.assert_array_equal(t, [5.5, 11.5, 1.0])
    # from +x: root (1), its children (2); B (the leaf) is nearer and hit: A is skipped
    np.testing.assert_array_equal(stats.nodes_visited, [5, 3, 5])
    np.testing.assert_array_equal(stats.prims_tested, [1, 1, 1])


@pytest.mark.parametrize("method", ["sah", "median"])
@pytest.mark.parametrize("leaf_size", [1, 3, 4])
def test_tree_is_tight_and_sah_cost_is_the_trees(method, leaf_size):
    tri = soup(300, seed=25, spread=2.0)
    bvh = build(tri, method, leaf_size)
    check_structure(bvh, tri)
    check_tight(bvh, tri)
    assert bvh.method == method and bvh.leaf_size == leaf_size
    assert np.all(bvh.count[bvh.left < 0] >= 1) and np.all(bvh.count[bvh.left < 0] <= leaf_size)
    assert len(bvh.left) <= 2 * len(tri) - 1
    for costs in [(1.0, 1.0), (1.5, 0.25), (0.1, 2.0)]:
        np.testing.assert_allclose(sah_cost(bvh, *costs), sah_brute(bvh, tri, *costs), rtol=1e-12)
    np.testing.assert_allclose(sah_cost(bvh), sah_brute(bvh, tri, 1.0, 1.0), rtol=1e-12)   # the defaults


def test_sah_cost_of_a_flat_or_point_tree():
    """Primitives in a plane (zero volume, area > 0) and all at one point (area 0)."""
    rng = np.random.default_rng(26)
    flat = rng.uniform(-1, 1, (50, 3, 3)) * [1, 1, 0]
    bvh = build(flat, "sah")
    check_tight(bvh, flat)
    np.testing.assert_allclose(sah_cost(bvh), sah_brute(bvh, flat), rtol=1e-12)
    point = np.zeros((9, 3, 3)) + [1.0, -2.0, 3.0]
    bvh = build(point, "sah", leaf_size=2)
    check_structure(bvh, point)
    n_inner = np.sum(bvh.left >= 0)
    assert sah_cost(bvh) == n_inner + 9 == sah_brute(bvh, point)   # every node counts in full


@pytest.mark.parametrize("tri", [soup(1500, seed=27, spread=2.0, size=0.05) * [3, 1, 0.3], sphere(3)],
                         ids=["flattened soup", "sphere"])
def test_sah_build_quality(tri):
    """The binned SAH build's splits cost at most a little more than the best full-sweep split
    of each node (measured 1.02 to 1.03); a build on the narrowest axis, or at the most
    expensive bin boundary, costs far more. The tree's SAH cost is below the median build's."""
    bvh = build(tri, "sah")
    check_tight(bvh, tri)
    chosen, best = split_quality(bvh, tri)
    assert chosen <= 1.1 * best
    median = build(tri, "median")
    assert sah_cost(bvh) < sah_cost(median)
    chosen_median, best_median = split_quality(median, tri)
    assert chosen_median <= 1.5 * best_median


def test_median_build_halves_the_count():
    """Each split of the (binned) median build puts close to half the primitives on each side,
    and the leaves are all at nearly the same depth."""
    tri = soup(1024, seed=28, spread=2.0, size=0.02)
    bvh = build(tri, "median", leaf_size=4)
    check_tight(bvh, tri)
    prims = subtree_prims(bvh)
    inner = np.flatnonzero(bvh.left >= 0)
    big = inner[[len(prims[i]) >= 32 for i in inner]]
    share = np.array([len(prims[bvh.left[i]]) / len(prims[i]) for i in big])
    assert np.all((share > 0.2) & (share < 0.8)) and np.mean(np.abs(share - 0.5)) < 0.06
    depth = np.zeros(len(bvh.left), int)
    for i in inner:
        depth[bvh.left[i]] = depth[bvh.left[i] + 1] = depth[i] + 1
    leaves = bvh.left < 0
    assert depth[leaves].max() <= 10 and depth[leaves].min() >= 7   # 1024 / 4 = 2^8 leaves


def test_default_build_is_sah_with_leaves_of_four_and_sixteen_bins():
    tri = soup(400, seed=29)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    a, b = build_bvh(lo, hi), build_bvh(lo, hi, method="sah", leaf_size=4, bins=16)
    for field in ("bounds_min", "bounds_max", "left", "first", "count", "order"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.method == "sah" and a.leaf_size == 4
    c = build_bvh(lo, hi, bins=2)
    check_tight(c, tri)
    assert not np.array_equal(c.left, a.left) or not np.array_equal(c.order, a.order)


def test_build_work_is_bounded():
    """Builds finish quickly (a few levels per doubling) on awkward inputs: all primitives
    at one point, many duplicates, one huge primitive among small ones, a line of them."""
    rng = np.random.default_rng(30)
    cases = [np.zeros((300, 3, 3)), np.repeat(soup(2, seed=31), 200, axis=0),
             np.concatenate([soup(200, seed=32), [[[-50, -50, -50], [50, 50, 50], [50, -50, 0]]]]),
             np.stack([np.array([[x, 0, 0], [x + 1e-3, 0, 0], [x, 1e-3, 0]]) for x in rng.uniform(0, 1, 500)]),
             # points: the last centroid lies on the box's far face (the last bin, not one past it)
             np.repeat(rng.uniform(-1, 1, (400, 1, 3)) * [5, 1, 0.5], 3, axis=1)]
    for tri in cases:
        with deadline(5):
            for method in ("sah", "median"):
                bvh = build(tri, method, leaf_size=2)
                check_structure(bvh, tri)
                check_tight(bvh, tri)
                depth = np.zeros(len(bvh.left), int)
                for i in np.flatnonzero(bvh.left >= 0):
                    depth[bvh.left[i]] = depth[bvh.left[i] + 1] = depth[i] + 1
                assert depth.max() <= 4 * np.log2(len(tri)) and len(bvh.left) <= 2 * len(tri) - 1


def test_bad_leaf_size_and_bins():
    for kw in ({"leaf_size": 0}, {"bins": 1}):
        with pytest.raises(ValueError, match="leaf_size"):
            build_bvh(np.zeros((2, 3)), np.ones((2, 3)), **kw)
    build_bvh(np.zeros((2, 3)), np.ones((2, 3)), leaf_size=1, bins=2)   # the smallest allowed
    with pytest.raises(ValueError, match="directions"):
        bvh = build_bvh(np.zeros((2, 3)), np.ones((2, 3)))
        closest_hit(bvh, np.zeros((3, 3)), np.ones((2, 3)), lambda r, p: (np.full(len(r), np.inf),) * 3)


def test_deep_unbalanced_tree_needs_a_deep_stack():
    """A right spine of 12 interior nodes, each with a leaf on its left; the leaves stand
    across the x axis at x = 12, 11, ..., 0, so a ray along +x enters each node's right child
    first and pushes the left leaf: 12 entries on its stack. Any correct traversal opens every
    interior node (1 + 2 * 12 box tests), hits the last leaf's triangle at x = 0 and skips
    every pushed leaf (one primitive test)."""
    k = 12
    xs = np.arange(k, -1, -1.0)                                   # leaf j at x = k - j, last leaf at 0
    tri = np.array([[[x, -1, -1], [x, 1, -1], [x, 0, 1]] for x in xs])
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    n_nodes = 2 * k + 1
    left = np.full(n_nodes, -1, np.int32)
    first = np.zeros(n_nodes, np.int32)
    count = np.zeros(n_nodes, np.int32)
    prims = {}
    for j in range(k):                                            # interior node 2j: children 2j+1, 2j+2
        left[2 * j] = 2 * j + 1
        prims[2 * j + 1] = [j]
    prims[2 * k] = [k]
    order = np.arange(k + 1)
    for node, p in prims.items():
        first[node], count[node] = p[0], 1
    under = {}
    for node in range(n_nodes - 1, -1, -1):
        under[node] = prims[node] if left[node] < 0 else under[left[node]] + under[left[node] + 1]
    bvh = BVH(bounds_min=np.array([lo[under[i]].min(0) for i in range(n_nodes)]),
              bounds_max=np.array([hi[under[i]].max(0) for i in range(n_nodes)]),
              left=left, first=first, count=count, order=order)
    o, d = np.array([[-1.0, 0, 0], [-1.0, 0.25, 0.125]]), np.array([[1.0, 0, 0], [2.0, 0, 0]])
    for batch_size in (1 << 18, 1):
        t, prim, _, _, stats = closest_hit(bvh, o, d, pair_intersector(tri, o, d), batch_size=batch_size)
        np.testing.assert_array_equal(prim, [k, k])
        np.testing.assert_array_equal(t, [1.0, 0.5])
        np.testing.assert_array_equal(stats.nodes_visited, [1 + 2 * k] * 2)
        np.testing.assert_array_equal(stats.prims_tested, [1, 1])
    # from the other side (+x towards -x) the first leaf is nearest: no stack at all
    o2, d2 = np.array([[20.0, 0, 0]]), np.array([[-1.0, 0, 0]])
    t, prim, _, _, stats = closest_hit(bvh, o2, d2, pair_intersector(tri, o2, d2))
    assert prim[0] == 0 and t[0] == 8.0
