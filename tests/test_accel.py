"""MeshIntersector: brute force, BVH and auto agree with an independent brute force."""
import numpy as np
import pytest

from solutions import accel
from solutions.accel import MeshIntersector
from solutions.mesh import Mesh, make_mesh
from solutions.triangle import intersect_triangle, intersect_triangle_mt


def rays(n, seed=0):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-3, 3, (n, 3))
    return o, rng.uniform(-1, 1, (n, 3)) - o


def reference(mesh, o, d, fn=intersect_triangle, t_min=0.0, t_max=np.inf):
    v = mesh.vertices[mesh.faces]
    t, u, w = fn(o[:, None], d[:, None], v[None, :, 0], v[None, :, 1], v[None, :, 2], t_min=t_min)
    t = np.where(t < np.broadcast_to(np.asarray(t_max), (len(o),))[:, None], t, np.inf)
    return t.min(axis=1), t


@pytest.mark.parametrize("method,fn", [("watertight", intersect_triangle), ("mt", intersect_triangle_mt)])
@pytest.mark.parametrize("kind", ["brute", "bvh", "auto"])
def test_closest_and_occluded_match_reference(kind, method, fn):
    mesh = make_mesh("icosphere", subdivisions=2)
    o, d = rays(500)
    t_max = np.random.default_rng(1).uniform(0.5, 5, len(o))
    mi = MeshIntersector(mesh, accel=kind, method=method)
    assert mi.accel == ("bvh" if kind == "auto" else kind)
    t_ref, t_all = reference(mesh, o, d, fn, t_min=1e-3)
    t, face, u, v = mi.closest(o, d, t_min=1e-3)
    assert np.array_equal(t, t_ref)
    hit = face >= 0
    assert np.array_equal(hit, np.isfinite(t_ref))
    assert np.array_equal(t_all[np.flatnonzero(hit), face[hit]], t[hit])
    assert np.all((u[hit] >= 0) & (v[hit] >= 0) & (u[hit] + v[hit] <= 1 + 1e-12))
    assert mi.last_stats is not None and len(mi.last_stats.prims_tested) == len(o)
    t_ref_max, _ = reference(mesh, o, d, fn, t_min=1e-3, t_max=t_max)
    assert np.array_equal(mi.occluded(o, d, t_min=1e-3, t_max=t_max), np.isfinite(t_ref_max))
    t2, face2, _, _ = mi.closest(o, d, t_min=1e-3, t_max=t_max)
    assert np.array_equal(t2, t_ref_max) and np.all(face2[~np.isfinite(t2)] == -1)


def test_auto_uses_brute_force_for_tiny_meshes():
    tiny = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    assert accel.BRUTE_FORCE_MAX_TRIANGLES >= 1
    mi = MeshIntersector(tiny)
    assert mi.accel == "brute" and mi.bvh is None
    t, face, u, v = mi.closest(np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0.0, -1.0]]))
    assert t[0] == pytest.approx(1.0) and face[0] == 0 and u[0] == pytest.approx(0.2)
    assert mi.last_stats.prims_tested[0] == 1


def test_bad_arguments():
    mesh = make_mesh("icosphere", subdivisions=1)
    with pytest.raises(ValueError, match="accel"):
        MeshIntersector(mesh, accel="kdtree")
    with pytest.raises(ValueError, match="method"):
        MeshIntersector(mesh, method="plucker")


def test_broadcast_origins_match_copies():
    """Primary rays share one origin, often as a read-only broadcast view (stride 0)."""
    mesh = make_mesh("icosphere", subdivisions=2)
    rng = np.random.default_rng(2)
    d = rng.uniform(-0.3, 0.3, (400, 3)) - [0.0, 0.0, 3.0]
    o = np.broadcast_to(np.array([0.0, 0.0, 3.0]), d.shape)
    mi = MeshIntersector(mesh, accel="bvh")
    t, face, u, v = mi.closest(o, d)
    t2, face2, u2, v2 = mi.closest(o.copy(), d)
    assert np.isfinite(t).sum() > 100
    assert np.array_equal(t, t2) and np.array_equal(face, face2) and np.array_equal(u, u2)
    assert np.array_equal(mi.occluded(o, d, t_max=2.5), mi.occluded(o.copy(), d, t_max=2.5))


@pytest.mark.parametrize("kind", ["closest", "occluded"])
def test_threads_match_single_thread(kind, monkeypatch):
    """Slicing the rays over threads changes nothing: results and per-ray stats are identical."""
    monkeypatch.setattr(accel, "THREADED_MIN_RAYS", 500)
    mesh = make_mesh("icosphere", subdivisions=3)
    o, d = rays(3001, seed=3)
    t_max = np.random.default_rng(4).uniform(0.5, 5, len(o))
    out = {}
    for threads in (1, 2):
        mi = MeshIntersector(mesh, accel="bvh", threads=threads)
        res = mi.closest(o, d, t_min=1e-3) if kind == "closest" else (mi.occluded(o, d, 1e-3, t_max),)
        out[threads] = (*res, mi.last_stats.nodes_visited, mi.last_stats.prims_tested)
    assert np.isfinite(out[1][0]).sum() > 500 if kind == "closest" else out[1][0].sum() > 500
    for a, b in zip(out[1], out[2]):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def _one_triangle():
    return MeshIntersector(Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]))


@pytest.mark.parametrize("accel_kind", ["brute", "bvh"])
def test_ray_counts_must_match_or_share_one_origin(accel_kind):
    mi = MeshIntersector(Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), accel=accel_kind)
    with pytest.raises(ValueError, match="directions: 3 rays but 2 origins"):
        mi.closest([[0.2, 0.2, 1]] * 2, [[0, 0, -1]] * 3)
    t, face, _, _ = mi.closest([[0.2, 0.2, 1]], [[0, 0, -1], [0, 0, -2], [0, 0, 1]])   # one camera point
    assert t.tolist() == [1.0, 0.5, np.inf] and face.tolist() == [0, 0, -1]


@pytest.mark.parametrize("limits, words", [
    ({"t_min": np.nan}, "t_min: contains NaN"),
    ({"t_max": np.nan}, "t_max: contains NaN"),
    ({"t_max": [1.0, 2.0]}, r"t_max: expected one value or one per ray \(3\)"),
])
def test_bad_ray_limits_are_named(limits, words):
    with pytest.raises(ValueError, match=words):
        _one_triangle().closest([[0.2, 0.2, 1]] * 3, [[0, 0, -1]] * 3, **limits)


def reference_uv(mesh, o, d, fn=intersect_triangle, t_min=0.0, t_max=np.inf):
    """(t, face, u, v) of the nearest hit over all faces, from the kernel alone."""
    v = mesh.vertices[mesh.faces]
    t, uu, vv = fn(o[:, None], d[:, None], v[None, :, 0], v[None, :, 1], v[None, :, 2], t_min=t_min)
    t = np.where(t < np.broadcast_to(np.asarray(t_max), (len(o),))[:, None], t, np.inf)
    j = np.argmin(t, axis=1)
    rows = np.arange(len(o))
    best = t[rows, j]
    hit = np.isfinite(best)
    return best, np.where(hit, j, -1), np.where(hit, uu[rows, j], 0), np.where(hit, vv[rows, j], 0)


@pytest.mark.parametrize("method,fn", [("watertight", intersect_triangle), ("mt", intersect_triangle_mt)])
@pytest.mark.parametrize("kind", ["brute", "bvh"])
def test_faces_u_v_and_counters_match_reference(kind, method, fn, monkeypatch):
    """Face, u and v of every hit, in several chunks of rays (brute force) and one or two
    threads (BVH); the brute force tests every face for every ray and opens no box."""
    monkeypatch.setattr(accel, "_PAIRS_PER_CHUNK", 80 * 37)        # 37 rays a chunk: several chunks
    monkeypatch.setattr(accel, "THREADED_MIN_RAYS", 100)
    mesh = make_mesh("icosphere", subdivisions=1)                  # 80 faces
    o, d = rays(301, seed=5)
    d *= np.random.default_rng(6).uniform(0.2, 4, (len(d), 1))
    t_max = np.random.default_rng(7).uniform(0.5, 3, len(o))
    for threads in (1, 2):
        mi = MeshIntersector(mesh, accel=kind, method=method, threads=threads)
        for limits in ({"t_min": 1e-3}, {"t_min": 0.05, "t_max": t_max}):
            t_ref, f_ref, u_ref, v_ref = reference_uv(mesh, o, d, fn, **limits)
            t, face, u, v = mi.closest(o, d, **limits)
            np.testing.assert_array_equal(t, t_ref)
            np.testing.assert_array_equal(face, f_ref)
            np.testing.assert_array_equal(u, u_ref)
            np.testing.assert_array_equal(v, v_ref)
            assert 0.2 < np.mean(face >= 0) < 0.95
            stats = mi.last_stats
            if kind == "brute":
                assert np.all(stats.prims_tested == 80) and np.all(stats.nodes_visited == 0)
            else:
                # the four child boxes of every wide node a ray visits, the root's at least
                assert np.all(stats.nodes_visited % accel.WIDTH == 0) and np.all(stats.nodes_visited >= accel.WIDTH)
                assert np.all(stats.prims_tested <= 80)
                assert stats.prims_tested.sum() < 0.3 * 80 * len(o)
            np.testing.assert_array_equal(mi.occluded(o, d, **limits), np.isfinite(t_ref))
            assert len(mi.last_stats.prims_tested) == len(o)


def test_bvh_options_reach_the_build():
    mesh = make_mesh("icosphere", subdivisions=2)
    mi = MeshIntersector(mesh, accel="bvh", bvh_method="median", leaf_size=2)
    assert mi.bvh.method == "median" and mi.bvh.leaf_size == 2 and mi.bvh.count.max() <= 2
    default = MeshIntersector(mesh, accel="bvh")
    assert default.bvh.method == "sah" and default.bvh.leaf_size == 4 and default.method == "watertight"
    assert MeshIntersector(mesh).accel == "bvh"        # 320 faces: above the crossover
    boxes = accel.triangle_boxes(mesh)
    v = mesh.vertices[mesh.faces]
    np.testing.assert_array_equal(boxes[0], v.min(axis=1))
    np.testing.assert_array_equal(boxes[1], v.max(axis=1))


@pytest.mark.parametrize("kind", ["brute", "bvh"])
def test_no_rays(kind):
    mi = MeshIntersector(make_mesh("icosphere", subdivisions=1), accel=kind)
    t, face, u, v = mi.closest(np.zeros((0, 3)), np.zeros((0, 3)) + 1)
    assert t.shape == face.shape == u.shape == v.shape == (0,)
    assert mi.occluded(np.zeros((0, 3)), np.ones((0, 3))).shape == (0,)


def test_threads_default_and_use(monkeypatch):
    """threads defaults to os.cpu_count() (1 if unknown); with 2 threads a batch of at least
    two slices of THREADED_MIN_RAYS rays is split over a pool of 2, a smaller one is not."""
    mesh = make_mesh("icosphere", subdivisions=1)
    monkeypatch.setattr(accel.os, "cpu_count", lambda: None)
    assert MeshIntersector(mesh).threads == 1
    monkeypatch.setattr(accel.os, "cpu_count", lambda: 3)
    assert MeshIntersector(mesh).threads == 3
    pools = []

    class Pool(accel.ThreadPoolExecutor):
        def __init__(self, n):
            pools.append(n)
            super().__init__(n)
    monkeypatch.setattr(accel, "ThreadPoolExecutor", Pool)
    monkeypatch.setattr(accel, "THREADED_MIN_RAYS", 100)
    mi = MeshIntersector(mesh, accel="bvh", threads=2)
    o, d = rays(250, seed=8)
    t, *_ = mi.closest(o, d)
    assert pools == [2]
    np.testing.assert_array_equal(t, reference(mesh, o, d)[0])
    mi.closest(o[:150], d[:150])        # one slice's worth: no pool
    assert pools == [2]


@pytest.mark.parametrize("kind", ["brute", "bvh"])
def test_edges_of_the_ray_arguments(kind):
    """A hit exactly at t_max is left out; one origin may serve 0, 1 or 10 directions; t_max per
    ray may come as a column; a mesh without faces hits nothing (face -1, t inf)."""
    mi = MeshIntersector(Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), accel=kind)
    o, d = np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0, -1]])
    assert mi.closest(o, d, t_max=1.0)[1][0] == -1 and mi.closest(o, d, t_max=1.0 + 1e-12)[1][0] == 0
    assert not mi.occluded(o, d, t_max=1.0)[0]
    for n in (0, 1, 10):
        t, face, _, _ = mi.closest(o, np.repeat(d, n, axis=0))
        assert t.shape == (n,) and np.all(face == 0) and np.all(t == 1.0)
    t, face, _, _ = mi.closest(np.repeat(o, 4, axis=0), np.repeat(d, 4, axis=0), t_max=np.array([[2.0], [0.5], [1.5], [1.0]]))
    assert face.tolist() == [0, -1, 0, -1]
    t, face, u, v = mi.closest(np.repeat(o, 3, axis=0), np.repeat(d, 3, axis=0), t_max=np.array([0.5]))
    assert face.tolist() == [-1] * 3 and np.all(u == 0) and np.all(v == 0)


def test_mesh_without_faces_and_one_thread(monkeypatch):
    empty = Mesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    o, d = rays(5, seed=9)
    for kind in ("brute", "bvh"):
        t, face, u, v = MeshIntersector(empty, accel=kind).closest(o, d)
        assert np.all(face == -1) and np.all(np.isinf(t)) and np.all(u == 0) and np.all(v == 0)
    pools = []

    class Pool(accel.ThreadPoolExecutor):
        def __init__(self, n):
            pools.append(n)
            super().__init__(n)
    monkeypatch.setattr(accel, "ThreadPoolExecutor", Pool)
    monkeypatch.setattr(accel, "THREADED_MIN_RAYS", 10)
    mi = MeshIntersector(make_mesh("icosphere", subdivisions=1), accel="bvh", threads=1)
    o, d = rays(200, seed=10)
    t, *_ = mi.closest(o, d)
    assert pools == []                        # one thread asked for: no pool
    np.testing.assert_array_equal(t, reference(mi.mesh, o, d)[0])


def test_brute_force_with_fewer_pairs_per_chunk_than_faces(monkeypatch):
    """A mesh with more faces than pairs per chunk: one ray per chunk, not none."""
    monkeypatch.setattr(accel, "_PAIRS_PER_CHUNK", 10)
    mesh = make_mesh("icosphere", subdivisions=1)
    o, d = rays(7, seed=11)
    t, *_ = MeshIntersector(mesh, accel="brute").closest(o, d)
    np.testing.assert_array_equal(t, reference(mesh, o, d)[0])


# --- the wide tree and its wave traversal ------------------------------------------------------

def _leaf_faces(wide, leaf):
    return wide.order[wide.first[leaf]:wide.first[leaf] + wide.count[leaf]]


@pytest.mark.parametrize("mesh", [make_mesh("bumpy_sphere", subdivisions=3), make_mesh("icosphere", subdivisions=0),
                                  Mesh(np.tile(np.eye(3), (7, 1)), np.arange(21).reshape(7, 3))],
                         ids=["bumpy sphere", "icosahedron", "7 equal triangles"])
def test_widen_keeps_every_face_once_and_every_box_holds_what_is_below(mesh):
    """The 4-wide collapse: each face in exactly one leaf, each node and leaf reached from
    exactly one slot, and each slot's box (float64 and the float32 frame's) holds the boxes of
    the children below it, or the corners of its leaf's faces; an empty slot is NaN."""
    mi = MeshIntersector(mesh, accel="bvh")
    wide, v = mi.wide, mesh.vertices[mesh.faces]
    assert wide.boxes.shape == (len(wide.child), 6 * accel.WIDTH) and wide.child.shape == (len(wide.boxes), accel.WIDTH)
    faces = np.concatenate([_leaf_faces(wide, leaf) for leaf in range(len(wide.count))])
    np.testing.assert_array_equal(np.sort(faces), np.arange(len(mesh.faces)))
    lo = wide.boxes[:, :12].reshape(-1, 3, 4).transpose(0, 2, 1)      # (M, slot, axis)
    hi = wide.boxes[:, 12:].reshape(-1, 3, 4).transpose(0, 2, 1)
    frame = mi._frame(np.array([[0.3, -2.0, 5.0]]))                   # float32, shifted by a camera
    lo32 = frame.boxes[:12].T.reshape(-1, 3, 4).transpose(0, 2, 1) + frame.centre
    hi32 = frame.boxes[12:].T.reshape(-1, 3, 4).transpose(0, 2, 1) + frame.centre
    reached_nodes, reached_leaves = [0], []
    for m in range(len(wide.child)):
        for j in range(accel.WIDTH):
            c = wide.child[m, j]
            if np.isnan(lo[m, j]).any():                              # an empty slot
                assert np.isnan(hi[m, j]).all() and np.isnan(lo32[m, j]).all()
                continue
            if c >= 0:
                reached_nodes.append(c)
                below_lo, below_hi = np.nanmin(lo[c], axis=0), np.nanmax(hi[c], axis=0)
            else:
                reached_leaves.append(~c)
                below = v[_leaf_faces(wide, ~c)].reshape(-1, 3)
                below_lo, below_hi = below.min(axis=0), below.max(axis=0)
            assert np.all(lo[m, j] <= below_lo) and np.all(below_hi <= hi[m, j])
            assert np.all(lo32[m, j] <= lo[m, j]) and np.all(hi[m, j] <= hi32[m, j])   # rounded outwards
    np.testing.assert_array_equal(np.sort(reached_nodes), np.arange(len(wide.child)))
    np.testing.assert_array_equal(np.sort(reached_leaves), np.arange(len(wide.count)))
    assert len(mesh.faces) < 100 or np.mean(~np.isnan(lo[:, :, 0])) > 0.6   # mostly full nodes


def test_widen_refuses_what_is_not_a_tree():
    with pytest.raises(TypeError, match="bvh: expected a BVH"):
        accel.widen(np.zeros((3, 3)))


def _oracle(mesh, o, d, t_min=0.0, t_max=np.inf):
    """Nearest t over all faces in float64 with the watertight kernel: (t, hit)."""
    t, _ = reference(mesh, o.astype(np.float64), d.astype(np.float64), t_min=t_min, t_max=t_max)
    return t, np.isfinite(t)


def _adversarial_rays():
    """Rays on a 2x2x2-segment box mesh (flat, axis-aligned leaf boxes): from points on the
    planes x, y = -0.5, 0, 0.5 straight down z (two zero components: NaN slabs in a naive test)
    through vertices and edges, the same with -0.0 components, and rays lying in a face's
    plane; with an exact expected t for the ones that must hit."""
    g = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])          # the box spans [-0.5, 0.5]^3
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    o = np.stack([x, y, np.full_like(x, 3.0)], axis=1)
    down = np.tile([0.0, 0.0, -1.0], (len(o), 1))
    neg_zero = np.tile([-0.0, -0.0, -2.0], (len(o), 1))
    o_in_plane = np.array([[-3.0, 0.125, 0.5], [-3.0, 0.5, 0.125], [0.0, -3.0, -0.5]])
    d_in_plane = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, -0.0], [0.0, 1.0, 0.0]])
    return (np.concatenate([o, o, o_in_plane]), np.concatenate([down, neg_zero, d_in_plane]),
            np.concatenate([np.full(len(o), 2.5), np.full(len(o), 1.25), [np.nan] * 3]))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_wave_closest_hit_matches_a_float64_oracle(dtype):
    """Random rays, rays along axes through shared vertices and edges of flat leaf boxes
    (-0.0 and zero direction components), rays in a face's plane, and per-ray t_max cut-offs
    below, at and above the hit: hit or miss as the float64 brute force, t within 1e-12
    (float64 rays) or 1e-6 (float32 rays) relative, and any hit = closest hit's mask."""
    box = make_mesh("box", segments=2)
    o, d, t_exact = _adversarial_rays()
    mi = MeshIntersector(box, accel="bvh")
    t, face, _, _ = mi.closest(o.astype(dtype), d.astype(dtype))
    must = np.isfinite(t_exact)
    assert np.all(face[must] >= 0)
    np.testing.assert_allclose(t[must], t_exact[must], rtol=1e-6)
    tol = 1e-12 if dtype == np.float64 else 1e-6
    for mesh, (o, d) in ((box, (o, d)), (make_mesh("bumpy_sphere", subdivisions=2), rays(1500, seed=12))):
        o, d = o.astype(dtype), d.astype(dtype)
        mi = MeshIntersector(mesh, accel="bvh")
        t_ref, hit_ref = _oracle(mesh, o, d)
        t, face, _, _ = mi.closest(o, d)
        assert np.array_equal(face >= 0, hit_ref) and np.isfinite(t).sum() > 20
        np.testing.assert_allclose(t[hit_ref], t_ref[hit_ref], rtol=tol)
        # t_max: half the hit distance (miss), at it (miss: the interval is open), just above (hit)
        rng = np.random.default_rng(13)
        t_max = np.where(hit_ref, t_ref, 1.0) * rng.choice([0.5, 1.0, 1.0 + 1e-4], len(o))
        t_max = t_max.astype(dtype)
        t_cut, hit_cut = _oracle(mesh, o, d, t_max=t_max.astype(np.float64))
        t2, face2, _, _ = mi.closest(o, d, t_max=t_max)
        assert np.array_equal(face2 >= 0, hit_cut) and 0 < hit_cut.sum() < hit_ref.sum()
        np.testing.assert_array_equal(mi.occluded(o, d, t_max=t_max), face2 >= 0)
        np.testing.assert_array_equal(mi.occluded(o, d), face >= 0)


def _leak_rays(kind, **params):
    from test_triangle import rays_into_mesh_through_edges_and_vertices
    mesh = make_mesh(kind, **params)
    o, d, t_end, _ = rays_into_mesh_through_edges_and_vertices(mesh, kind)
    return mesh, o, d, t_end


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("kind,params", [("icosphere", dict(subdivisions=1)), ("box", dict(segments=2)),
                                         ("torus", dict(major_segments=16, minor_segments=8))],
                         ids=["icosphere", "box", "torus"])
def test_wave_traversal_does_not_leak_through_shared_edges_and_vertices(kind, params, dtype):
    """Rays aimed exactly at shared edges and vertices of closed meshes, from inside them to
    outside: each must hit before ``t_end``, closest and any hit alike, from one origin each
    or (for the first hundred) from one shared camera point."""
    mesh, o, d, t_end = _leak_rays(kind, **params)
    mi = MeshIntersector(mesh, accel="bvh")
    o, d, t_end = o.astype(dtype), d.astype(dtype), t_end.astype(dtype)
    t, face, _, _ = mi.closest(o, d, t_max=t_end)
    assert np.all(face >= 0), f"{np.sum(face < 0)} of {len(o)} rays leaked"
    assert np.all(mi.occluded(o, d, t_max=t_end))
    p = o[:100] + t_end[:100, None] * d[:100]                 # the same points seen from one camera
    cam = np.array([0.1, 0.2, 4.0], dtype=dtype)
    to = (p - cam).astype(dtype)
    _, hit_ref = _oracle(mesh, np.broadcast_to(cam, to.shape), to, t_max=1.0)
    assert np.all(hit_ref)
    assert np.all(mi.closest(cam, to, t_max=np.ones(len(to), dtype))[1] >= 0)


def test_float64_re_decision_fixes_float32_cracks(monkeypatch):
    """Without the margins around the float32 pre-test (so float32 alone drops pairs near an
    edge), rays through shared edges leak; with them, the exact test decides those pairs: none."""
    mesh, o, d, t_end = _leak_rays("icosphere", subdivisions=1)
    monkeypatch.setattr(accel, "_BARY_MARGIN", 0.0)
    monkeypatch.setattr(accel, "_ERROR_FACTOR", 0.0)
    leaks = np.sum(MeshIntersector(mesh, accel="bvh").closest(o, d, t_max=t_end)[1] < 0)
    assert leaks > 0.01 * len(o)
    monkeypatch.undo()
    assert np.all(MeshIntersector(mesh, accel="bvh").closest(o, d, t_max=t_end)[1] >= 0)


def test_far_origins_find_every_hit_of_the_oracle():
    """Rays from far away (their float32 origins off by far more than a box's rounding) still
    find every hit of the float64 oracle: the float32 boxes are grown by the origins' reach
    and the pre-test's margin by float32's error at that distance."""
    mesh = make_mesh("icosphere", subdivisions=2)
    rng = np.random.default_rng(14)
    aim = rng.uniform(-1, 1, (2000, 3))
    o = aim + rng.normal(0, 1, (2000, 3)) * 1e4
    d = aim - o
    t_ref, hit_ref = _oracle(mesh, o, d)
    mi = MeshIntersector(mesh, accel="bvh")
    t, face, _, _ = mi.closest(o, d)
    assert mi._last_frame.pad > 0 and np.array_equal(face >= 0, hit_ref) and hit_ref.mean() > 0.4
    np.testing.assert_allclose(t[hit_ref], t_ref[hit_ref], rtol=1e-12)
