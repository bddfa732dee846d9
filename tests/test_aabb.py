"""Slab tests: closed-form boxes, an exact (rational) slab computation, zero / -0.0
direction components, and rays grazing edges."""
from fractions import Fraction

import numpy as np
import pytest

from solutions.aabb import intersect_aabb, intersect_aabb_naive, safe_inverse

BOX_MIN = np.array([0.0, 0.0, 0.0])
BOX_MAX = np.array([1.0, 1.0, 1.0])


def exact_slab(o, d, lo, hi, t_min=0.0, t_max=None):
    """Exact slab interval with rationals; a zero component inside its closed slab does not
    limit the interval. Returns (hit, t_enter, t_exit) as Fractions (None if unbounded)."""
    enter, exit_ = Fraction(t_min), None if t_max is None else Fraction(t_max)
    for a in range(3):
        oa, da, l, h = (Fraction(float(x)) for x in (o[a], d[a], lo[a], hi[a]))
        if da == 0:
            if not l <= oa <= h:
                return False, None, None
            continue
        t0, t1 = (l - oa) / da, (h - oa) / da
        t0, t1 = min(t0, t1), max(t0, t1)
        enter = max(enter, t0)
        exit_ = t1 if exit_ is None else min(exit_, t1)
    return exit_ is None or enter <= exit_, enter, exit_


def test_safe_inverse_signed_infinities_without_warnings():
    d = np.array([[0.0, -0.0, 2.0], [-4.0, 1.0, 0.5]])
    with np.errstate(all="raise"):
        inv = safe_inverse(d)
    assert np.array_equal(inv, [[np.inf, -np.inf, 0.5], [-0.25, 1.0, 2.0]])


def test_closed_form_box():
    o = np.array([[-1.0, 0.5, 0.5], [0.5, 0.5, 0.5], [-1.0, 2.0, 0.5], [2.0, 0.5, 0.5]])
    d = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    for hit, t_enter, t_exit in (intersect_aabb(o, safe_inverse(d), BOX_MIN, BOX_MAX),
                                 intersect_aabb_naive(o, d, BOX_MIN, BOX_MAX)):
        assert hit.tolist() == [True, True, False, False]
        assert t_enter[:2].tolist() == [1.0, 0.0]          # outside; inside starts at t_min
        assert np.allclose(t_exit[:2], [2.0, 0.5], rtol=1e-15)


def test_per_ray_interval_and_float32():
    o = np.array([[-1.0, 0.5, 0.5]] * 3)
    d = np.array([[1.0, 0.0, 0.0]] * 3)
    hit, _, _ = intersect_aabb(o, safe_inverse(d), BOX_MIN, BOX_MAX,
                               t_min=np.array([0.0, 2.5, 0.0]), t_max=np.array([5.0, 5.0, 0.5]))
    assert hit.tolist() == [True, False, False]
    hit, t_enter, t_exit = intersect_aabb(o.astype(np.float32), safe_inverse(d.astype(np.float32)),
                                          BOX_MIN.astype(np.float32), BOX_MAX.astype(np.float32))
    assert hit.all() and t_enter.dtype == np.float32 and t_exit.dtype == np.float32


def test_against_exact_slabs_random():
    rng = np.random.default_rng(0)
    n = 400
    o = rng.uniform(-3, 3, (n, 3))
    d = rng.normal(size=(n, 3))
    d[rng.random((n, 3)) < 0.15] = 0.0       # some axis-parallel rays
    d[np.all(d == 0, axis=1), 0] = 1.0
    lo = rng.uniform(-2, 1, (n, 3))
    hi = lo + rng.uniform(0.1, 2, (n, 3))
    hit, t_enter, t_exit = intersect_aabb(o, safe_inverse(d), lo, hi)
    assert not np.isnan(t_enter).any() and not np.isnan(t_exit).any()
    for i in range(n):
        h, e, x = exact_slab(o[i], d[i], lo[i], hi[i])
        if h:
            assert hit[i]
            assert t_enter[i] == pytest.approx(float(e), rel=1e-14, abs=1e-300)
        else:
            assert not hit[i] or float(e - x) <= 1e-12 * float(abs(e))  # only a rounding-size gap


@pytest.mark.parametrize("zero", [0.0, -0.0])
@pytest.mark.parametrize("plane", [0.0, 1.0])
def test_zero_component_with_origin_on_slab_plane(zero, plane):
    # Ray in the plane y = 0 (or y = 1), a face of the box: it touches the closed box.
    o = np.array([[-1.0, plane, 0.5]])
    d = np.array([[1.0, zero, 0.0]])
    naive_hit, naive_enter, naive_exit = intersect_aabb_naive(o, d, BOX_MIN, BOX_MAX)
    assert not naive_hit[0]                                   # 0 * inf = NaN drops the box
    assert np.isnan(naive_enter[0]) or np.isnan(naive_exit[0])
    with np.errstate(all="raise"):
        inv = safe_inverse(d)
    hit, t_enter, t_exit = intersect_aabb(o, inv, BOX_MIN, BOX_MAX)
    assert hit[0] and t_enter[0] == 1.0 and t_exit[0] == pytest.approx(2.0)


def test_zero_components_outside_slab_miss():
    o = np.array([[-1.0, 1.5, 0.5], [-1.0, -0.0, 2.0]])
    d = np.array([[1.0, -0.0, 0.0], [1.0, 0.0, 0.0]])
    hit, t_enter, t_exit = intersect_aabb(o, safe_inverse(d), BOX_MIN, BOX_MAX)
    assert not hit.any() and not np.isnan(t_enter).any() and not np.isnan(t_exit).any()


def test_rays_along_edges_and_faces_hit():
    # Exactly along the 12 edges, and along face diagonals, from outside.
    starts, dirs = [], []
    for axis in range(3):
        for a in (0.0, 1.0):
            for b in (0.0, 1.0):
                p = np.zeros(3)
                p[(axis + 1) % 3], p[(axis + 2) % 3] = a, b
                p[axis] = -2.0
                d = np.zeros(3)
                d[axis] = 1.0
                starts.append(p), dirs.append(d)
    starts.append([-1.0, -1.0, 0.0]), dirs.append([1.0, 1.0, 0.0])     # face diagonal z = 0
    starts.append([-1.0, 2.0, 1.0]), dirs.append([1.0, -1.0, 0.0])     # face diagonal z = 1
    hit, _, _ = intersect_aabb(np.array(starts), safe_inverse(np.array(dirs)), BOX_MIN, BOX_MAX)
    assert hit.all()
    assert all(exact_slab(o, d, BOX_MIN, BOX_MAX)[0] for o, d in zip(starts, dirs))
    # The textbook test misses every one of them: each ray has a zero direction component
    # with its origin on that slab's plane, 0 * inf = NaN, and the comparison drops the box.
    naive_hit, naive_enter, naive_exit = intersect_aabb_naive(np.array(starts), np.array(dirs),
                                                              BOX_MIN, BOX_MAX)
    assert not naive_hit.any()
    assert np.all(np.isnan(naive_enter) | np.isnan(naive_exit))


def test_grazing_rays_never_missed():
    # Rays through a point of an edge of a non-trivial box, from random directions: whenever
    # the exact slab interval is non-empty the robust test must report a hit.
    rng = np.random.default_rng(1)
    lo, hi = np.array([0.1, -0.3, 0.7]), np.array([1.3, 0.9, 2.2])
    n = 300
    d = rng.normal(size=(n, 3))
    point = rng.uniform(lo, hi, (n, 3))
    edge = rng.integers(0, 3, n)
    for i in range(n):  # move the point onto an edge parallel to axis edge[i]
        for a in range(3):
            if a != edge[i]:
                point[i, a] = lo[a] if rng.random() < 0.5 else hi[a]
    o = point - rng.uniform(1, 50, (n, 1)) * d
    hit, _, _ = intersect_aabb(o, safe_inverse(d), lo, hi)
    exact = np.array([exact_slab(o[i], d[i], lo, hi)[0] for i in range(n)])
    assert exact.sum() > n // 4  # the test has teeth: many grazing rays truly touch
    assert np.all(hit[exact])
    naive, _, _ = intersect_aabb_naive(o, d, lo, hi)
    assert np.all(hit[naive])  # the widened exit only adds hits
    # The textbook test (no widening) does miss some: a ray that only touches the edge has
    # t_enter == t_exit exactly, and the roundings of the two can put them either way round.
    # Measured: 12 of the 223 touching rays missed (none with a NaN: no zero components);
    # asking for a quarter of that leaves room for other rounding. The robust test hits
    # all of them (asserted above).
    assert (exact & ~naive).sum() >= 3


# --- windows closed at both ends, and "not too wide" ----------------------------------------

@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_interval_of_one_point_is_a_hit(dtype):
    """t_enter == t_exit exactly: a box entered exactly at t_max, a ray starting on an edge and
    leaving (interval [0, 0]), and a ray that only touches an edge. Boxes are closed."""
    lo, hi = np.array([1.0, -2.0, -4.0], dtype), np.array([3.0, 2.0, 4.0], dtype)
    o = np.array([[-1.0, 0.0, 0.0], [3.0, -2.0, 0.5], [2.0, -3.0, 0.5]], dtype)
    d = np.array([[2.0, 0.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0]], dtype)
    t_max = np.array([1.0, np.inf, np.inf], dtype)
    hit, t_enter, _ = intersect_aabb(o, safe_inverse(d), lo, hi, 0.0, t_max)
    assert hit.all() and t_enter.tolist() == [1.0, 0.0, 1.0]
    hit, t_enter, t_exit = intersect_aabb_naive(o, d, lo, hi, 0.0, t_max)
    assert hit[[0, 2]].all() and t_enter[[0, 2]].tolist() == t_exit[[0, 2]].tolist() == [1.0, 1.0]
    # the same rays starting after the point, or stopping before it, miss
    assert not intersect_aabb(o[:1], safe_inverse(d[:1]), lo, hi, 0.0, 0.999)[0][0]
    assert not intersect_aabb(o[2:], safe_inverse(d[2:]), lo, hi, 1.001)[0][0]
    assert not intersect_aabb_naive(o[:1], d[:1], lo, hi, 0.0, 0.999)[0][0]


def _near_edge_rays(dtype, n, seed):
    """Rays through points just outside an edge of a box (offsets of a few ulps to a few
    thousand), with the exact relative gap (t_enter - t_exit) / t_exit of each."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-1.5, 0.25, 2.0]), np.array([0.75, 1.5, 3.5])
    edge = rng.integers(0, 3, n)
    point = rng.uniform(lo, hi, (n, 3))
    side = rng.integers(0, 2, (n, 3))
    ulps = np.finfo(dtype).eps * 10 ** rng.uniform(0, 3, (n, 3)) * 4
    for i in range(n):
        for a in range(3):
            if a != edge[i]:
                point[i, a] = hi[a] * (1 + ulps[i, a]) + ulps[i, a] if side[i, a] else lo[a] - ulps[i, a] * (1 + abs(lo[a]))
    d = rng.normal(size=(n, 3))
    o = (point - rng.uniform(1, 20, (n, 1)) * d).astype(dtype)
    d = d.astype(dtype)
    gap = np.full(n, -np.inf)
    for i in range(n):
        hit, e, x = exact_slab(o[i], d[i], lo.astype(dtype), hi.astype(dtype))
        if not hit and x is not None and x > 0:
            gap[i] = float((e - x) / x)
    return o, d, lo.astype(dtype), hi.astype(dtype), gap


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_near_misses_stay_misses(dtype):
    """The exit is widened by 1 + 2 gamma(3), about 4 eps: a ray whose exact interval is empty
    by more than 12 eps (relative) is a miss, and one that touches the box is a hit. A wider
    widening (x4) calls near misses hits; a narrower one misses touching rays."""
    eps = np.finfo(dtype).eps
    o, d, lo, hi, gap = _near_edge_rays(dtype, 3000, seed=4)
    near = (gap > 12 * eps) & (gap < 40 * eps)
    far = gap >= 40 * eps
    assert near.sum() > 100 and far.sum() > 100
    hit, _, _ = intersect_aabb(o, safe_inverse(d), lo, hi)
    assert not hit[near | far].any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_touching_rays_never_missed_many(dtype):
    """Rays through random points of the edges of a box (so the exact interval is a point or
    more): every one is a hit, in float32 and float64 (the textbook test misses some)."""
    rng = np.random.default_rng(8)
    lo, hi = np.array([-0.7, 0.1, 1.9]), np.array([0.3, 1.7, 2.6])
    n = 4000
    edge = rng.integers(0, 3, n)
    point = rng.uniform(lo, hi, (n, 3))
    pick = rng.integers(0, 2, (n, 3)).astype(bool)
    for a in range(3):
        on = edge != a
        point[on, a] = np.where(pick[on, a], hi[a], lo[a])
    d = rng.normal(size=(n, 3))
    o = (point - rng.uniform(0.5, 30, (n, 1)) * d).astype(dtype)
    d = d.astype(dtype)
    lo, hi = lo.astype(dtype), hi.astype(dtype)
    hit, _, _ = intersect_aabb(o, safe_inverse(d), lo, hi)
    exact = np.array([exact_slab(o[i], d[i], lo, hi)[0] for i in range(n)])
    assert exact.sum() > n // 4
    assert np.all(hit[exact])
    naive, _, _ = intersect_aabb_naive(o, d, lo, hi)
    assert (exact & ~naive).sum() > 0
