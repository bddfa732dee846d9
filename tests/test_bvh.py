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
