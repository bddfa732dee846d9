"""Ray-triangle kernels: closed-form cases, an mpmath oracle, trimesh and Embree as independent
implementations, and "where it breaks": Moller-Trumbore leaks through shared edges and vertices
of closed meshes, the watertight test does not."""
from __future__ import annotations

import warnings

import mpmath
import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector

from solutions.mesh import make_mesh, transform
from solutions.triangle import (interpolate_normals, intersect_triangle, intersect_triangle_mt,
                                triangle_normals)

KERNELS = [intersect_triangle_mt, intersect_triangle]
DTYPES = [np.float32, np.float64]
TRI = (np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))


def tri(dtype, vertices=TRI):
    return tuple(np.asarray(p, dtype) for p in vertices)


def nearest(kernel, origins, directions, v0, v1, v2, **kw):
    """Brute-force closest hit of N rays against M triangles: (t, face, u, v)."""
    t, u, v = kernel(origins[:, None], directions[:, None], v0[None], v1[None], v2[None], **kw)
    face = np.argmin(t, axis=1)
    rows = np.arange(len(t))
    t_best = t[rows, face]
    return t_best, np.where(np.isfinite(t_best), face, -1), u[rows, face], v[rows, face]


# --- closed form -----------------------------------------------------------------------------

@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dtype", DTYPES)
def test_axis_ray_exact_t_and_barycentrics(kernel, dtype):
    v0, v1, v2 = tri(dtype)
    o = np.array([[0.25, 0.5, -2.0], [0.25, 0.5, -2.0], [0.125, 0.75, 3.0]], dtype)
    d = np.array([[0, 0, 1.0], [0, 0, 2.0], [0, 0, -0.5]], dtype)   # unit, scaled, from behind
    t, u, v = kernel(o, d, v0, v1, v2)
    assert t.dtype == u.dtype == v.dtype == dtype and t.shape == (3,)
    np.testing.assert_array_equal(t, [2.0, 1.0, 6.0])
    np.testing.assert_array_equal(u, [0.25, 0.25, 0.125])
    np.testing.assert_array_equal(v, [0.5, 0.5, 0.75])
    hit = o + t[:, None] * d
    np.testing.assert_array_equal(hit, (1 - u - v)[:, None] * v0 + u[:, None] * v1 + v[:, None] * v2)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dtype", DTYPES)
def test_two_sided_and_winding(kernel, dtype):
    v0, v1, v2 = tri(dtype)
    o, d = np.array([0.25, 0.5, -2.0], dtype), np.array([0, 0, 1.0], dtype)
    t, u, v = kernel(o, d, v0, v1, v2)
    t2, u2, v2_ = kernel(o, d, v0, v2, v1)          # reversed winding: the roles of u, v swap
    assert (t, u, v) == (t2, v2_, u2) == (2.0, 0.25, 0.5)
    t3, _, _ = kernel(o * [1, 1, -1], -d, v0, v1, v2)   # from the other side
    assert t3 == 2.0


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dtype", DTYPES)
def test_misses(kernel, dtype):
    v0, v1, v2 = tri(dtype)
    cases = [([0.25, 0.25, 2.0], [0, 0, 1.0]),      # triangle behind the origin
             ([0.25, 0.25, -1.0], [1.0, 0, 0]),     # parallel, off the plane
             ([-1.0, 0.25, 0.0], [1.0, 0, 0]),      # parallel, in the plane, through the triangle
             ([0.75, 0.75, -1.0], [0, 0, 1.0]),     # beyond the hypotenuse
             ([-0.1, 0.5, -1.0], [0, 0, 1.0]),      # left of the edge v0 v2
             ([0.5, -0.1, -1.0], [0, 0, 1.0])]      # below the edge v0 v1
    o, d = (np.array(c, dtype) for c in zip(*cases))
    with np.errstate(all="raise"):
        t, u, v = kernel(o, d, v0, v1, v2)
    assert np.all(np.isinf(t)) and np.all(u == 0) and np.all(v == 0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_t_min_t_max_open_interval(kernel):
    v0, v1, v2 = tri(np.float64)
    o, d = np.array([0.25, 0.5, -2.0]), np.array([0, 0, 1.0])
    assert kernel(o, d, v0, v1, v2, t_max=2.1)[0] == 2.0
    assert kernel(o, d, v0, v1, v2, t_max=2.0)[0] == np.inf
    assert kernel(o, d, v0, v1, v2, t_max=1.9)[0] == np.inf
    assert kernel(o, d, v0, v1, v2, t_min=1.9)[0] == 2.0
    assert kernel(o, d, v0, v1, v2, t_min=2.0)[0] == np.inf
    # per-ray t_max (the nearest hit so far, as a BVH passes it)
    t, _, _ = kernel(np.stack([o, o]), np.stack([d, d]), v0, v1, v2, t_max=np.array([3.0, 1.0]))
    np.testing.assert_array_equal(t, [2.0, np.inf])


@pytest.mark.parametrize("kernel", KERNELS)
def test_watertight_default_accepts_t_near_zero_mt_does_not(kernel):
    v0, v1, v2 = tri(np.float64)
    t, _, _ = kernel(np.array([0.25, 0.25, -1e-4]), np.array([0, 0, 1.0]), v0, v1, v2)
    assert (t == np.inf) if kernel is intersect_triangle_mt else np.isclose(t, 1e-4)


# --- shapes, dtypes, validation --------------------------------------------------------------

@pytest.mark.parametrize("kernel", KERNELS)
def test_broadcast_rays_by_triangles_matches_pairs(kernel):
    rng = np.random.default_rng(1)
    v0, v1, v2 = (rng.uniform(-1, 1, (7, 3)) for _ in range(3))
    o = rng.uniform(-3, 3, (11, 3))
    d = rng.uniform(-0.3, 0.3, (11, 3)) - o
    t, u, v = kernel(o[:, None], d[:, None], v0[None], v1[None], v2[None])
    assert t.shape == u.shape == v.shape == (11, 7)
    assert np.isfinite(t).sum() > 5
    i, j = (a.ravel() for a in np.meshgrid(np.arange(11), np.arange(7), indexing="ij"))
    tp, up, vp = kernel(o[i], d[i], v0[j], v1[j], v2[j])
    np.testing.assert_allclose(tp.reshape(11, 7), t, rtol=1e-12)
    np.testing.assert_allclose(up.reshape(11, 7), u, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(vp.reshape(11, 7), v, rtol=1e-12, atol=1e-15)
    # one ray against many triangles, and a single ray against a single triangle
    assert kernel(o[0], d[0], v0, v1, v2)[0].shape == (7,)
    assert kernel(o[0], d[0], v0[0], v1[0], v2[0])[0].shape == ()


@pytest.mark.parametrize("kernel", KERNELS)
def test_dtype_rules(kernel):
    v0, v1, v2 = tri(np.float32)
    o, d = np.array([0.25, 0.5, -2.0], np.float32), np.array([0, 0, 1.0], np.float32)
    assert all(a.dtype == np.float32 for a in kernel(o, d, v0, v1, v2))
    assert all(a.dtype == np.float32 for a in kernel(o, d, v0, v1, v2, t_max=np.float64(5)))
    assert all(a.dtype == np.float64 for a in kernel(o.astype(np.float64), d, v0, v1, v2))
    assert all(a.dtype == np.float64 for a in kernel([0.25, 0.5, -2], [0, 0, 1], *TRI))


@pytest.mark.parametrize("kernel", KERNELS)
def test_validation_names_the_argument(kernel):
    v0, v1, v2 = TRI
    o, d = np.array([0.25, 0.5, -2.0]), np.array([0, 0, 1.0])
    with pytest.raises(ValueError, match="directions"):
        kernel(o, np.zeros(3), v0, v1, v2)
    with pytest.raises(ValueError, match="origins"):
        kernel([0, np.nan, 0], d, v0, v1, v2)
    with pytest.raises(ValueError, match="v1"):
        kernel(o, d, v0, [1.0, 0.0], v2)
    with pytest.raises(ValueError, match="v2"):
        kernel(o, d, v0, v1, [np.inf, 0, 0])


def test_watertight_float32_redoes_zero_edge_functions_in_float64():
    """Ray along +z from the origin, so ray space is world space. For edge v1 v2 the float32
    products cx*by and cy*bx round to the same value, so U = 0 in float32, but exactly
    U = -2**-46: the origin is just outside that edge while V, W > 0. Without the float64 redo
    the float32 test would call it a hit."""
    e = 2.0 ** -23
    v1, v2 = [1, 1 + e, 1], [-(1 + e), -(1 + 2 * e), 1]
    o, d = np.zeros(3, np.float32), np.array([0, 0, 1], np.float32)
    outside = [np.array(p, np.float32) for p in ([-1, 1, 1], v1, v2)]
    inside = [np.array(p, np.float32) for p in ([1, -1, 1], v1, v2)]   # now U, V, W all < 0
    assert intersect_triangle(o, d, *outside)[0] == np.inf
    assert intersect_triangle(o.astype(np.float64), d, *outside)[0] == np.inf
    assert intersect_triangle(o, d, *inside)[0] == 1.0
    assert intersect_triangle_mt(o, d, *outside, t_min=0.0)[0] == 1.0    # float32 MT: wrong hit


# --- degenerate triangles --------------------------------------------------------------------

DEGENERATE = {
    "collinear": ([0, 0, 0], [1, 2, 3], [2, 4, 6]),
    "collinear, middle vertex last": ([0, 0, 0], [1, 2, 3], [0.5, 1, 1.5]),
    "collinear along an axis": ([0, 0, 0], [1, 0, 0], [0.25, 0, 0]),
    "repeated vertex": ([1, 2, 3], [1, 2, 3], [0, 1, 0]),
    "all vertices equal": ([1, 2, 3], [1, 2, 3], [1, 2, 3]),
}


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", DEGENERATE)
def test_degenerate_triangles_never_hit_never_nan(kernel, dtype, name):
    a, b, c = (np.array(p, dtype) for p in DEGENERATE[name])
    rng = np.random.default_rng(2)
    s = rng.uniform(-0.25, 1.25, (4000, 1))
    targets = np.concatenate([a + s * (c - a), np.stack([a, b, c])]).astype(dtype)
    d = rng.normal(size=targets.shape).astype(dtype)
    d[:6] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]]
    o = (targets - 3 * d).astype(dtype)
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        t, u, v = kernel(o, d, a, b, c)
    assert np.all(np.isinf(t))
    assert not np.any(np.isnan(u)) and not np.any(np.isnan(v))


# --- mpmath oracle on random float32 rays ----------------------------------------------------

def _exact(o, d, v0, v1, v2):
    """(t, u, v) of the ray's line with the triangle's plane, in 50-digit arithmetic (Cramer)."""
    mpmath.mp.dps = 50
    o, d, v0, v1, v2 = ([mpmath.mpf(float(x)) for x in p] for p in (o, d, v0, v1, v2))
    e1 = [b - a for a, b in zip(v0, v1)]
    e2 = [b - a for a, b in zip(v0, v2)]
    s = [b - a for a, b in zip(v0, o)]
    m = mpmath.matrix([[-d[k], e1[k], e2[k]] for k in range(3)])
    t, u, v = mpmath.lu_solve(m, mpmath.matrix(s))
    return float(t), float(u), float(v)


@pytest.fixture(scope="module")
def random_cases():
    """400 float32 rays at random triangles, aimed at random barycentric points, with the
    exact answer of each."""
    rng = np.random.default_rng(3)
    n = 400
    v0, v1, v2 = (rng.uniform(-1, 1, (n, 3)).astype(np.float32) for _ in range(3))
    bary = rng.uniform(-0.5, 1.5, (n, 2))
    bary[: n // 2] = rng.dirichlet([1, 1, 1], n // 2)[:, 1:]    # half of them inside
    target = v0 + bary[:, :1] * (v1 - v0) + bary[:, 1:] * (v2 - v0)
    o = rng.uniform(-4, 4, (n, 3)).astype(np.float32)
    d = (target - o).astype(np.float32)
    exact = np.array([_exact(*(a[i] for a in (o, d, v0, v1, v2))) for i in range(n)])
    normal = np.cross(v1 - v0, v2 - v0)
    cos = np.abs(np.sum(normal * d, 1)) / np.linalg.norm(normal, axis=1) / np.linalg.norm(d, axis=1)
    return o, d, v0, v1, v2, exact, cos


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dtype", DTYPES)
def test_random_rays_against_mpmath(kernel, dtype, random_cases):
    o, d, v0, v1, v2, exact, cos = random_cases
    t, u, v = kernel(*(a.astype(dtype) for a in (o, d, v0, v1, v2)), t_min=0.0)
    te, ue, ve = exact.T
    margin = np.minimum.reduce([ue, ve, 1 - ue - ve])
    ok = cos > 0.05                                 # not grazing: the problem is well conditioned
    inside, outside = ok & (margin > 1e-3), ok & (margin < -1e-3)
    assert inside.sum() > 150 and outside.sum() > 100
    assert np.all(np.isfinite(t[inside])) and np.all(np.isinf(t[outside]))
    tol = 2e-5 if dtype == np.float32 else 1e-12   # measured max: 5e-6, 1e-14
    np.testing.assert_allclose(t[inside], te[inside], rtol=tol)
    np.testing.assert_allclose(u[inside], ue[inside], atol=tol)
    np.testing.assert_allclose(v[inside], ve[inside], atol=tol)


# --- independent implementations: trimesh and Embree ----------------------------------------

@pytest.fixture(scope="module")
def oracle_scene():
    mesh = transform(make_mesh("bumpy_sphere", subdivisions=2, seed=5), scale=(1.0, 0.8, 1.2),
                     rotate_deg=(10, 20, 30), translate=(0.1, -0.2, 0.3))
    rng = np.random.default_rng(4)
    n = 1500
    o = rng.normal(size=(n, 3))
    o *= 4 / np.linalg.norm(o, axis=1, keepdims=True)
    aim = rng.uniform(-1.4, 1.4, (n, 3)) + [0.1, -0.2, 0.3]
    return mesh, o, aim - o


def test_agrees_with_trimesh_ray_engine(oracle_scene):
    mesh, o, d = oracle_scene
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    loc, ray, face = RayMeshIntersector(tm).intersects_location(o, d, multiple_hits=False)
    t_ref = np.full(len(o), np.inf)
    t_ref[ray] = np.linalg.norm(loc - o[ray], axis=1) / np.linalg.norm(d[ray], axis=1)
    face_ref = np.full(len(o), -1)
    face_ref[ray] = face
    for kernel in KERNELS:
        t, f, _, _ = nearest(kernel, o, d, *mesh.triangles(), t_min=0.0)
        assert 300 < np.isfinite(t).sum() < len(o) - 300
        np.testing.assert_array_equal(np.isfinite(t), np.isfinite(t_ref))
        hit = np.isfinite(t)
        np.testing.assert_allclose(t[hit], t_ref[hit], rtol=1e-9)
        assert np.mean(f[hit] == face_ref[hit]) > 0.99


def test_agrees_with_embree_in_float32(oracle_scene):
    embree_scene = pytest.importorskip("embreex.rtcore_scene")
    TriangleMesh = pytest.importorskip("embreex.mesh_construction").TriangleMesh
    mesh, o, d = oracle_scene
    o32, d32 = o.astype(np.float32), d.astype(np.float32)
    scene = embree_scene.EmbreeScene()
    TriangleMesh(scene, mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32))
    ref = scene.run(o32, d32, output=1)
    prim = np.where(ref["geomID"] >= 0, ref["primID"], -1)
    t_ref = np.where(prim >= 0, ref["tfar"], np.inf)
    v0, v1, v2 = (p.astype(np.float32) for p in mesh.triangles())
    t, f, u, v = nearest(intersect_triangle, o32, d32, v0, v1, v2)
    assert t.dtype == np.float32
    np.testing.assert_array_equal(np.isfinite(t), prim >= 0)
    hit = np.isfinite(t)
    np.testing.assert_allclose(t[hit], t_ref[hit], rtol=1e-5)
    same = hit & (f == prim)
    assert same.sum() > 0.99 * hit.sum()
    np.testing.assert_allclose(u[same], ref["u"][same], atol=1e-4)
    np.testing.assert_allclose(v[same], ref["v"][same], atol=1e-4)


# --- where it breaks: leaks through shared edges and vertices --------------------------------

def rays_into_mesh_through_edges_and_vertices(mesh, kind, per_target=6, seed=0):
    """Rays aimed exactly at points of shared edges (midpoints and three more points along
    each edge) and at shared vertices, from random directions. Each ray is a segment from
    outside the closed mesh to a point inside it, so it must cross the surface: a ray that
    hits no triangle before ``t_end`` has leaked through a crack."""
    rng = np.random.default_rng(seed)
    v = mesh.vertices
    edges = np.unique(np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    f = np.array([0.5, 0.25, 0.1, 0.7])[:, None, None]
    targets = np.concatenate([((1 - f) * v[edges[:, 0]] + f * v[edges[:, 1]]).reshape(-1, 3), v])
    p = np.repeat(targets, per_target, axis=0)
    if kind == "torus":                      # inside: near the core circle of the tube
        core = p * [1, 0, 1]
        inside = core / np.linalg.norm(core, axis=1, keepdims=True) + rng.uniform(-0.05, 0.05, p.shape)
        lead = 0.2
    else:                                    # convex: near the centre
        inside = rng.uniform(-0.2, 0.2, p.shape)
        lead = 2.0
    d = (inside - p) / np.linalg.norm(inside - p, axis=1, keepdims=True)
    return p - lead * d, d, lead + np.linalg.norm(inside - p, axis=1), len(edges)


def count_leaks(kernel, mesh, o, d, t_end, dtype, chunk=4096):
    v0, v1, v2 = (p.astype(dtype)[None] for p in mesh.triangles())
    o, d, t_end = o.astype(dtype), d.astype(dtype), t_end.astype(dtype)
    leaks = 0
    for s in range(0, len(o), chunk):
        sl = slice(s, s + chunk)
        t, _, _ = kernel(o[sl, None], d[sl, None], v0, v1, v2, t_min=0.0, t_max=t_end[sl, None])
        leaks += int(np.sum(np.all(np.isinf(t), axis=1)))
    return leaks


def moller_trumbore_by_hand(o, d, v0, v1, v2, t_min=0.0, t_max=np.inf):
    """Moller-Trumbore (1997) transcribed from the paper, with the article's eps = 1e-7 for
    parallel rays, every dot product summed x + y + z: in IEEE arithmetic (numpy rounds each
    elementwise operation correctly and never fuses them) it rounds exactly as any faithful
    implementation of the same formulas does, so it decides ray by ray which rays leak."""
    def dot(a, b):
        return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]

    def cross(a, b):
        return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                         a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                         a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)

    e1, e2 = v1 - v0, v2 - v0
    h = cross(d, e2)
    a = dot(e1, h)
    ok = np.abs(a) >= np.asarray(1e-7, a.dtype)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1 / a
        s = o - v0
        u = f * dot(s, h)
        q = cross(s, e1)
        v = f * dot(d, q)
        t = f * dot(e2, q)
    hit = ok & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < t_max)
    return np.where(hit, t, np.inf), None, None


LEAK_CASES = [("icosphere", dict(subdivisions=1)), ("box", dict(segments=2)),
              ("torus", dict(major_segments=16, minor_segments=8))]


@pytest.mark.parametrize("kind,params", LEAK_CASES, ids=[c[0] for c in LEAK_CASES])
def test_moller_trumbore_leaks_watertight_does_not(kind, params):
    # Why these bounds, not a measured count:
    # - watertight: exactly 0. Both triangles at a shared edge evaluate the same 2D edge
    #   function of the same sheared vertices, getting exactly opposite values (float64
    #   fallback when one is 0), so one of them always accepts the ray: no crack, any rounding.
    # - Moller-Trumbore: > 0. Each ray is aimed at an edge point computed in float64 and
    #   rounded to float32, so it passes within a few float32 ulps of the edge, and each
    #   triangle's edge test (u >= 0, v >= 0, u + v <= 1) rounds on its own: rounding alone
    #   decides, and both triangles can reject. How many do is a property of IEEE float32
    #   arithmetic on these inputs, so it is computed, not hard-coded: the library's count
    #   must equal that of the transcription above (measured 183 of 3132, 79 of 1884 and
    #   373 of 9984 rays, 4-6 %; a kernel with different rounding would fail here).
    mesh = make_mesh(kind, **params)
    assert trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).is_watertight
    o, d, t_end, _ = rays_into_mesh_through_edges_and_vertices(mesh, kind)
    mt = count_leaks(intersect_triangle_mt, mesh, o, d, t_end, np.float32)
    wt = count_leaks(intersect_triangle, mesh, o, d, t_end, np.float32)
    print(f"{kind}: {len(o)} rays, Moller-Trumbore leaks {mt}, watertight leaks {wt}")
    assert wt == 0
    assert mt == count_leaks(moller_trumbore_by_hand, mesh, o, d, t_end, np.float32)
    assert mt >= 0.01 * len(o)     # not a handful: rounding decides for every one of these rays


def test_watertight_does_not_leak_in_float64_either():
    mesh = make_mesh("icosphere", subdivisions=1)
    o, d, t_end, _ = rays_into_mesh_through_edges_and_vertices(mesh, "icosphere", seed=1)
    assert count_leaks(intersect_triangle, mesh, o, d, t_end, np.float64) == 0
    assert count_leaks(intersect_triangle_mt, mesh, o, d, t_end, np.float64) > 0


# --- normals ---------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", DTYPES)
def test_triangle_normals(dtype):
    v0, v1, v2 = tri(dtype)
    np.testing.assert_array_equal(triangle_normals(v0, v1, v2), [0, 0, 1])
    np.testing.assert_array_equal(triangle_normals(v0, v2, v1), [0, 0, -1])
    n = triangle_normals(np.stack([v0, v0]), np.stack([v1, v0]), np.stack([v2 * 5, v0]))
    assert n.dtype == dtype
    np.testing.assert_array_equal(n, [[0, 0, 1], [0, 0, 0]])    # degenerate: zero, not NaN
    with pytest.raises(ValueError, match="v1"):
        triangle_normals(v0, [1, 2], v2)


@pytest.mark.parametrize("dtype", DTYPES)
def test_interpolate_normals(dtype):
    n0, n1, n2 = (np.array(n, dtype) for n in ([1, 0, 0], [0, 1, 0], [0, 0, 1]))
    u = np.array([0, 1, 0, 1 / 3, 0.5], dtype)
    v = np.array([0, 0, 1, 1 / 3, 0.5], dtype)
    n = interpolate_normals(n0, n1, n2, u, v)
    assert n.shape == (5, 3) and n.dtype == dtype
    r3 = 1 / np.sqrt(3)
    r2 = 1 / np.sqrt(2)
    np.testing.assert_allclose(n, [[1, 0, 0], [0, 1, 0], [0, 0, 1], [r3, r3, r3], [0, r2, r2]],
                               atol=1e-6 if dtype == np.float32 else 1e-15)
    assert np.all(interpolate_normals(n0, -n0, n2, 0.5, 0.0) == 0)   # cancelling: zero, not NaN
    with pytest.raises(ValueError, match="u"):
        interpolate_normals(n0, n1, n2, np.nan, 0.0)


# --- the exercise contract -------------------------------------------------------------------

@pytest.mark.parametrize("fn", [intersect_triangle_mt, intersect_triangle, triangle_normals,
                                interpolate_normals])
def test_exercise_source_is_self_contained(fn):
    """The solved notebook pastes ``inspect.getsource(fn)`` after the exercise prelude."""
    import __future__
    import inspect

    from solutions import validate, vec
    prelude = {"np": np, **{k: getattr(vec, k) for k in ("dot", "norm", "normalize", "cross")},
               **{k: getattr(validate, k) for k in ("as_vectors", "as_directions", "as_scalars")}}
    exec(compile(inspect.getsource(fn), "<exercise>", "exec",
                 flags=__future__.annotations.compiler_flag, dont_inherit=True), prelude)
    pasted = prelude[fn.__name__]
    rng = np.random.default_rng(6)
    args = [rng.uniform(-1, 1, (50, 3)).astype(np.float32) for _ in range(5)]
    if fn is interpolate_normals:
        args = args[:3] + [rng.uniform(0, 0.5, 50).astype(np.float32)] * 2
    elif fn is triangle_normals:
        args = args[:3]
    mine, ref = pasted(*args), fn(*args)
    for a, b in zip(mine if isinstance(mine, tuple) else [mine], ref if isinstance(ref, tuple) else [ref]):
        np.testing.assert_array_equal(a, b)


# --- exact by construction: any size, orientation and place ----------------------------------
# Triangles with integer and half-integer vertices far from the origin, in both windings, hit
# by axis-aligned rays of lengths 1/2, 2 and 4 along every axis and sign, at barycentric
# points on a 1/8 grid (many exactly on an edge or a vertex) and at t on a 1/8 grid. The
# projected double area (the determinant, up to the ray's length) is a power of two from 2
# to 32, so in float64 every operation of both kernels is exact: the expected t, u, v are
# the ones the case was built from.

def exact_cases(n=120, seed=7):
    rng = np.random.default_rng(seed)
    cases = []
    while len(cases) < n:
        offset = rng.integers(-30, 31, 3).astype(float)
        v0, v1, v2 = (offset + rng.integers(-8, 9, 3) / 2 for _ in range(3))
        k, sign, length = rng.integers(3), rng.choice([-1.0, 1.0]), rng.choice([0.5, 2.0, 4.0])
        area2 = np.cross(v1 - v0, v2 - v0)[k]
        if abs(area2) not in (2, 4, 8, 16, 32):
            continue
        u, v = rng.integers(0, 9, 2) / 8
        if u + v > 1:
            u, v = 1 - u, 1 - v
        t = rng.integers(1, 40) / 8
        d = np.zeros(3)
        d[k] = sign * length
        point = (1 - u - v) * v0 + u * v1 + v * v2
        cases.append((point - t * d, d, v0, v1, v2, t, u, v))
    return [np.array(a) for a in zip(*cases)]


@pytest.fixture(scope="module")
def exact():
    o, d, v0, v1, v2, t, u, v = exact_cases()
    orientation = np.sign(np.sum(np.cross(v1 - v0, v2 - v0) * d, axis=1))
    on_edge = (u == 0) | (v == 0) | (u + v == 1)
    # the cases cover both orientations, all three axes, and edges seen from both sides
    assert min(np.sum(orientation > 0), np.sum(orientation < 0)) > 30
    assert all(np.sum(on_edge & (orientation == s)) > 10 for s in (-1, 1))
    assert all(np.sum(d[:, k] != 0) > 20 for k in range(3))
    return o, d, v0, v1, v2, t, u, v


@pytest.mark.parametrize("kernel", KERNELS)
def test_exact_cases_float64(kernel, exact):
    o, d, v0, v1, v2, t, u, v = exact
    tt, uu, vv = kernel(o, d, v0, v1, v2, t_min=0.0)
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(uu, u)
    np.testing.assert_array_equal(vv, v)
    tt, uu, vv = kernel(o, d, v0, v2, v1, t_min=0.0)          # other winding: u and v swap
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(uu, v)
    np.testing.assert_array_equal(vv, u)


@pytest.mark.parametrize("kernel", KERNELS)
def test_exact_cases_float32(kernel, exact):
    o, d, v0, v1, v2, t, u, v = exact
    inside = (u > 0) & (v > 0) & (u + v < 1)   # on an edge float32 rounding may go either way
    tt, uu, vv = kernel(*(a.astype(np.float32) for a in (o, d, v0, v1, v2)), t_min=0.0)
    assert np.all(np.isfinite(tt[inside]))
    np.testing.assert_allclose(tt[inside], t[inside], rtol=1e-5)
    np.testing.assert_allclose(uu[inside], u[inside], atol=1e-5)
    np.testing.assert_allclose(vv[inside], v[inside], atol=1e-5)


@pytest.mark.parametrize("kernel", KERNELS)
def test_exact_cases_on_and_near_every_end_of_the_window(kernel, exact):
    o, d, v0, v1, v2, t, u, v = exact
    inf = np.full_like(t, np.inf)
    for t_min, t_max, expected in [
            (t, np.inf, inf),                  # the hit exactly on t_min: not in the open window
            (t * (1 - 2 ** -10), np.inf, t),
            (t * (1 + 2 ** -10), np.inf, inf),
            (0.0, t, inf),                     # exactly on t_max
            (0.0, t * (1 + 2 ** -10), t),
            (0.0, t * (1 - 2 ** -10), inf),
            (t * (1 - 2 ** -10), t * (1 + 2 ** -10), t)]:
        # per-ray limits (arrays), and one ray at a time with scalar limits
        got, _, _ = kernel(o, d, v0, v1, v2, t_min=t_min, t_max=np.broadcast_to(t_max, t.shape))
        np.testing.assert_array_equal(got, expected)
        for i in range(0, len(t), 7):
            got, _, _ = kernel(o[i], d[i], v0[i], v1[i], v2[i], t_min=float(np.broadcast_to(t_min, t.shape)[i]),
                               t_max=float(np.broadcast_to(t_max, t.shape)[i]))
            assert got == expected[i]


@pytest.mark.parametrize("kernel", KERNELS)
def test_exact_cases_in_float32_near_the_window(kernel, exact):
    o, d, v0, v1, v2, t, u, v = (a.astype(np.float32) for a in exact)
    inside = (u > 0) & (v > 0) & (u + v < 1)
    for i in np.flatnonzero(inside)[:40]:
        args = (o[i], d[i], v0[i], v1[i], v2[i])
        assert np.isfinite(kernel(*args, t_min=t[i] * 0.99, t_max=t[i] * 1.01)[0])
        assert np.isinf(kernel(*args, t_min=t[i] * 1.01)[0])
        assert np.isinf(kernel(*args, t_min=0.0, t_max=t[i] * 0.99)[0])


@pytest.mark.parametrize("permutation", [(0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)])
def test_watertight_float32_redo_on_every_edge(permutation):
    """The case of test_watertight_float32_redoes_zero_edge_functions_in_float64 with the
    vertices in every order, so the edge function that is 0 in float32 is U, V or W."""
    e = 2.0 ** -23
    v1, v2 = [1, 1 + e, 1], [-(1 + e), -(1 + 2 * e), 1]
    o, d = np.zeros(3, np.float32), np.array([0, 0, 1], np.float32)
    for first, expected in [([-1, 1, 1], np.inf), ([1, -1, 1], 1.0)]:
        verts = [np.array(p, np.float32) for p in (first, v1, v2)]
        assert intersect_triangle(o, d, *(verts[j] for j in permutation))[0] == expected
        # several rays at once: the redo touches only the rays that need it
        t, _, _ = intersect_triangle(np.zeros((3, 3), np.float32), np.array([[0, 0, 1], [0, 0, 1], [0, 0, 2]], np.float32),
                                     *(verts[j] for j in permutation))
        np.testing.assert_array_equal(t, [expected, expected, expected / 2])


def test_moller_trumbore_eps_is_on_the_determinant():
    """A triangle whose determinant with a unit ray is 5e-7 hits (eps = 1e-7); 5e-8 does not."""
    for det, hit in [(5e-7, True), (5e-8, False), (5e-6, True)]:
        leg = np.sqrt(det)
        v0, v1, v2 = np.array([0, 0, 3.0]), np.array([leg, 0, 3.0]), np.array([0, leg, 3.0])
        t, u, v = intersect_triangle_mt(np.array([leg / 4, leg / 4, 0]), np.array([0, 0, 1.0]), v0, v1, v2)
        assert np.isfinite(t) == hit, det
        if hit:
            np.testing.assert_allclose([t, u, v], [3, 0.25, 0.25], rtol=1e-6)


def test_moller_trumbore_default_t_min_is_one_thousandth():
    v0, v1, v2 = tri(np.float64)
    d = np.array([0, 0, 1.0])
    np.testing.assert_allclose(intersect_triangle_mt(np.array([0.25, 0.25, -5e-3]), d, v0, v1, v2)[0], 5e-3)
    assert intersect_triangle_mt(np.array([0.25, 0.25, -5e-4]), d, v0, v1, v2)[0] == np.inf


@pytest.mark.parametrize("dtype", DTYPES)
def test_triangle_normals_away_from_the_origin(dtype):
    v0 = np.array([[10, -20, 30], [-3, -3, -3], [5, 5, 5]], dtype)
    e1 = np.array([[3, 0, 0], [0, 0, -2], [1, 2, 2]], dtype)
    e2 = np.array([[0, 4, 0], [0, 5, 0], [2, 1, -2]], dtype)
    expected = np.cross(e1.astype(float), e2.astype(float))
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    n = triangle_normals(v0, v0 + e1, v0 + e2)
    np.testing.assert_allclose(n, expected, atol=1e-6 if dtype == np.float32 else 1e-15)


@pytest.mark.parametrize("dtype", DTYPES)
def test_interpolate_normals_weights_each_corner(dtype):
    """Unequal, non-unit corner normals and weights: (1 - u - v) n0 + u n1 + v n2, normalised."""
    n0, n1, n2 = (np.array(n, dtype) for n in ([2, 0, 0], [0, 3, 0], [0, 0, 4]))
    u, v = np.array([0.25, 0.5, 0.125], dtype), np.array([0.125, 0.25, 0.5], dtype)
    m = (1 - u - v)[:, None].astype(float) * [2, 0, 0] + u[:, None] * [0, 3, 0] + v[:, None] * [0, 0, 4]
    np.testing.assert_allclose(interpolate_normals(n0, n1, n2, u, v), m / np.linalg.norm(m, axis=1, keepdims=True),
                               atol=1e-6 if dtype == np.float32 else 1e-15)


def test_moller_trumbore_eps_boundary_exactly():
    """|det| exactly eps (1e-7 = 1e-7 * 1) is not parallel: the test is |det| < eps."""
    v0, v1, v2 = np.array([0, 0, 3.0]), np.array([1e-7, 0, 3.0]), np.array([0, 1.0, 3.0])
    t, u, v = intersect_triangle_mt(np.array([2.5e-8, 0.25, 0]), np.array([0, 0, 1.0]), v0, v1, v2)
    assert t == 3.0
    np.testing.assert_allclose([u, v], [0.25, 0.25], rtol=1e-9)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("v1, v2", [([-1.0, 1, 0], [1.0, 1, 0]), ([1.0, 1, 0], [-1.0, 1, 0])])
def test_triangles_whose_vertex_sums_are_parallel_to_an_edge(kernel, v1, v2):
    """(v1 + v0) x (v2 - v0) = 0, or (v1 - v0) x (v2 + v0) = 0, though the triangle is not
    degenerate: a zero-area test written with a wrong edge would lose these hits (t = 2,
    u = v = 1/4)."""
    v0 = np.array([1.0, 0, 0])
    t, u, v = kernel(np.array([0.5, 0.5, -2]), np.array([0, 0, 1.0]), v0, np.array(v1), np.array(v2))
    assert (t, u, v) == (2.0, 0.25, 0.25)


def test_watertight_float32_redo_only_where_needed():
    """A batch where one ray needs the float64 redo and one does not: both are decided right
    (the float64 kernel on the same float32 inputs is exact here and is the reference)."""
    e = 2.0 ** -23
    v1, v2 = [1, 1 + e, 1], [-(1 + e), -(1 + 2 * e), 1]
    for first in ([-1, 1, 1], [1, -1, 1]):
        verts = [np.array(p, np.float32) for p in (first, v1, v2)]
        o = np.array([[0, 0, 0], [0.25, -0.125, 0]], np.float32)
        d = np.array([[0, 0, 1], [0, 0, 1]], np.float32)
        t32, _, _ = intersect_triangle(o, d, *verts)
        t64, _, _ = intersect_triangle(o.astype(np.float64), d.astype(np.float64), *(p.astype(np.float64) for p in verts))
        np.testing.assert_array_equal(np.isfinite(t32), np.isfinite(t64))
        np.testing.assert_allclose(t32[np.isfinite(t32)], t64[np.isfinite(t64)], rtol=1e-6)
        assert np.isinf(t64[0]) == (first[0] == -1)   # the case as designed: outside, inside
