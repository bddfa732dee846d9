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
