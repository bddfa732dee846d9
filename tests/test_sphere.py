"""Ray-sphere intersection: closed forms, an mpmath oracle, and where the textbook quadratic breaks.

Ground truth is either closed form or a 50-digit mpmath solve of the quadratic on the exact
values of the (float32 or float64) inputs, never the code under test.
"""
import mpmath as mp
import numpy as np
import pytest

from solutions.sphere import intersect_sphere, intersect_sphere_naive, nearest_sphere, sphere_normals

DTYPES = [np.float32, np.float64]
BOTH = [intersect_sphere, intersect_sphere_naive]


def oracle(o, d, c, r, t_min=1e-3):
    """Nearest root in (t_min, inf) with 50 digits, and h^2 = r^2 - (distance of centre to ray)^2."""
    mp.mp.dps = 50
    t, h2 = np.full(len(o), np.inf), np.empty(len(o))
    for i in range(len(o)):
        oc = [mp.mpf(float(x)) - mp.mpf(float(y)) for x, y in zip(o[i], c[i])]
        dd = [mp.mpf(float(x)) for x in d[i]]
        a = mp.fsum(x * x for x in dd)
        b = mp.fsum(x * y for x, y in zip(oc, dd))
        disc = b * b - a * (mp.fsum(x * x for x in oc) - mp.mpf(float(r[i])) ** 2)
        h2[i] = float(disc / a)
        if disc >= 0:
            roots = [x for x in ((-b - mp.sqrt(disc)) / a, (-b + mp.sqrt(disc)) / a) if x > t_min]
            t[i] = float(roots[0]) if roots else np.inf
    return t, h2


def bundle(distance, n, dtype, seed=0, spread=0.9):
    """n rays from the origin aimed at points within ``spread`` radii of the centre of a unit
    sphere ``distance`` away: every one of them hits it."""
    rng = np.random.default_rng(seed)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    u = np.cross(axis, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    rho, phi = spread * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    target = distance * axis + (rho * np.cos(phi))[:, None] * u + (rho * np.sin(phi))[:, None] * v
    d = target / np.linalg.norm(target, axis=1, keepdims=True)
    return np.zeros((n, 3), dtype), d.astype(dtype), (distance * axis).astype(dtype), dtype(1)


# ---------------------------------------------------------------- closed forms

@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("fn", BOTH)
def test_axis_aligned_closed_forms(fn, dtype):
    z = np.array([0, 0, 1.0])
    o = np.array([[0, 0, -5], [0, 1, -5], [0, 0.5, 0], [0, 0, 5], [0, 1.5, -5], [0, 0, -5]], dtype)
    d = np.array([z, z, z, z, z, 4 * z], dtype)
    t = fn(o, d, np.zeros(3, dtype), dtype(1))
    assert t.dtype == dtype
    # in front: dist - r; tangent: dist; inside: exit at sqrt(r^2 - y^2); behind; off to the side;
    # a direction of length 4 divides t by 4
    np.testing.assert_allclose(t, [4, 5, np.sqrt(0.75), np.inf, np.inf, 1], rtol=1e-6)


@pytest.mark.parametrize("fn", BOTH)
def test_t_min_and_t_max_window(fn):
    o, d, c = np.array([0, 0, -5.0]), np.array([0, 0, 1.0]), np.zeros(3)
    assert fn(o, d, c, 1.0, t_max=3.9) == np.inf        # hit at 4 beyond t_max
    assert fn(o, d, c, 1.0, t_max=4.1) == 4
    assert fn(o, d, c, 1.0, t_min=4.5) == 6             # near root skipped: the far one
    assert fn(o, d, c, 1.0, t_min=6.5) == np.inf
    # a ray starting on the surface does not re-hit it at t = 0 (t_min), but exits on the far side
    assert fn([0, 0, -1.0], d, c, 1.0) == 2


@pytest.mark.parametrize("dtype", DTYPES)
def test_broadcasting_n_rays_m_spheres(dtype):
    rng = np.random.default_rng(3)
    o, d = rng.normal(size=(7, 3)).astype(dtype), rng.normal(size=(7, 3)).astype(dtype)
    c, r = rng.normal(size=(4, 3)).astype(dtype) * 3, rng.uniform(0.5, 2, 4).astype(dtype)
    t = intersect_sphere(o[:, None], d[:, None], c, r)
    assert t.shape == (7, 4) and t.dtype == dtype
    for j in range(4):
        np.testing.assert_array_equal(t[:, j], intersect_sphere(o, d, c[j], r[j]))


# ---------------------------------------------------------------- mpmath oracle

@pytest.mark.parametrize("dtype", DTYPES)
def test_random_rays_against_mpmath(dtype):
    rng = np.random.default_rng(0)
    n = 1500
    o, c, r = rng.uniform(-10, 10, (n, 3)), rng.uniform(-10, 10, (n, 3)), rng.uniform(0.1, 5, n)
    o[:200] = c[:200] + rng.uniform(-0.5, 0.5, (200, 3)) * r[:200, None]  # rays starting inside
    aim = c + rng.normal(size=(n, 3)) * r[:, None] * 0.8 - o
    d = aim * rng.uniform(0.5, 2, (n, 1)) / np.linalg.norm(aim, axis=1, keepdims=True)
    o, d, c, r = (x.astype(dtype) for x in (o, d, c, r))
    t = intersect_sphere(o, d, c, r).astype(np.float64)
    t_true, h2 = oracle(o, d, c, r)
    eps = np.finfo(dtype).eps
    dist = np.linalg.norm(o.astype(np.float64) - c, axis=1) + r
    # hit or miss must agree except inside the rounding band of the tangent case
    band = np.abs(h2) < 8 * eps * dist * r
    assert np.mean(np.isfinite(t_true)) > 0.5
    np.testing.assert_array_equal(np.isinf(t)[~band], np.isinf(t_true)[~band])
    # forward error bound: eps (|oc| + r) (1 + r / h) / |d|, the conditioning of the root
    hit = np.isfinite(t) & np.isfinite(t_true)
    bound = eps * dist * (1 + r / np.sqrt(np.maximum(h2, 1e-300))) / np.linalg.norm(d.astype(float), axis=1)
    assert np.all(np.abs(t[hit] - t_true[hit]) <= 2 * bound[hit])   # measured max 0.77 bound


# ---------------------------------------------------------------- where the quadratic breaks

def test_naive_float32_loses_hits_beyond_about_1500_radii():
    for distance in [10, 100, 300, 1000]:           # close by: all 1000 rays hit
        o, d, c, r = bundle(distance, 1000, np.float32)
        assert np.all(np.isfinite(intersect_sphere_naive(o, d, c, r))), distance
    missed = []
    for distance in np.geomspace(1600, 1e5, 10):    # measured: 0.2% .. 72% missed, mean ~20%
        o, d, c, r = bundle(distance, 1000, np.float32)
        missed.append(np.mean(np.isinf(intersect_sphere_naive(o, d, c, r))))
    assert np.mean(missed) > 0.1 and max(missed) > 0.5, missed


def test_naive_float32_loses_precision_before_it_loses_hits():
    o, d, c, r = bundle(1000, 400, np.float32)
    t_true, _ = oracle(o, d, np.broadcast_to(c, o.shape), np.broadcast_to(r, (400,)))
    err = np.abs(intersect_sphere_naive(o, d, c, r) - t_true)
    assert np.mean(err > 0.01) > 0.5                 # hit point off the sphere by > 1% of r (85%)
    o, d, c, r = bundle(1e4, 400, np.float32)
    t_true, _ = oracle(o, d, np.broadcast_to(c, o.shape), np.broadcast_to(r, (400,)))
    t = intersect_sphere_naive(o, d, c, r)
    assert np.mean(~(np.abs(t - t_true) < 0.01)) > 0.95   # lost or > 1% of r off: all of them


@pytest.mark.parametrize("distance", [10, 1e3, 1e4, 1e5, 1e6])
def test_robust_float32_hits_them_all_to_a_few_ulps(distance):
    o, d, c, r = bundle(distance, 300, np.float32, seed=1)
    t = intersect_sphere(o, d, c, r)
    t_true, _ = oracle(o, d, np.broadcast_to(c, o.shape), np.broadcast_to(r, (300,)))
    assert np.all(np.isfinite(t))
    assert np.max(np.abs(t - t_true) / t_true) < 8 * np.finfo(np.float32).eps   # measured < 2


def test_naive_float64_still_fine_at_1e4_radii():
    o, d, c, r = bundle(1e4, 300, np.float64)
    t_true, _ = oracle(o, d, np.broadcast_to(c, o.shape), np.broadcast_to(r, (300,)))
    np.testing.assert_allclose(intersect_sphere_naive(o, d, c, r), t_true, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- nearest_sphere, normals

@pytest.mark.parametrize("method", ["robust", "naive"])
def test_nearest_sphere(method):
    c = np.array([[0, 0, 10.0], [0, 0, 5], [0, 5, 0]])
    r = np.array([1.0, 1, 1])
    o = np.zeros((4, 3))
    d = np.array([[0, 0, 1.0], [0, 1, 0], [1, 0, 0], [0, 0, 1]])
    t, i = nearest_sphere(o, d, c, r, t_max=np.array([np.inf, np.inf, np.inf, 3.0]), method=method)
    np.testing.assert_array_equal(t, [4, 4, np.inf, np.inf])
    np.testing.assert_array_equal(i, [1, 2, -1, -1])
    assert i.dtype == np.intp
    t32, _ = nearest_sphere(o.astype(np.float32), d.astype(np.float32), c, r, method=method)
    assert t32.dtype == np.float32
    t, i = nearest_sphere(o, d, np.zeros((0, 3)), np.zeros(0))
    assert np.all(np.isinf(t)) and np.all(i == -1) and t.shape == (4,)


@pytest.mark.parametrize("dtype", DTYPES)
def test_sphere_normals_unit_and_outward(dtype):
    rng = np.random.default_rng(5)
    c, r = np.array([1e4, -2, 3], dtype), dtype(0.5)
    u = rng.normal(size=(100, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = (c.astype(np.float64) + r * u).astype(dtype)
    n = sphere_normals(p, c, r)
    assert n.dtype == dtype
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=4 * np.finfo(dtype).eps)
    assert np.all(np.sum(n * u, axis=1) > 0.99)


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("fn", BOTH + [nearest_sphere])
@pytest.mark.parametrize("args, name", [
    (([0, 0], [0, 0, 1], [[0, 0, 5]], [1]), "origins"),
    (([[0, 0, np.nan]], [0, 0, 1], [[0, 0, 5]], [1]), "origins"),
    (([0, 0, 0], [0, 0, 0], [[0, 0, 5]], [1]), "directions"),
    (([0, 0, 0], [np.inf, 0, 1], [[0, 0, 5]], [1]), "directions"),
    (([0, 0, 0], [0, 0, 1], [[0, 5]], [1]), "centers"),
    (([0, 0, 0], [0, 0, 1], [[0, 0, 5]], [-1]), "radii"),
    (([0, 0, 0], [0, 0, 1], [[0, 0, 5]], [np.nan]), "radii"),
])
def test_bad_input_names_the_argument(fn, args, name):
    with pytest.raises(ValueError, match=name):
        fn(*args)


def test_bad_method_and_shapes_for_nearest():
    with pytest.raises(ValueError, match="method"):
        nearest_sphere([0, 0, 0], [0, 0, 1], [[0, 0, 5]], [1], method="fast")
    with pytest.raises(ValueError, match="radii"):
        nearest_sphere([0, 0, 0], [0, 0, 1], [[0, 0, 5]], [1, 2])
    with pytest.raises(ValueError, match="normals|points"):
        sphere_normals([[0, 0, np.nan]], [0, 0, 0], 1)


# ---------------------------------------------------------------- exact windows, any radius
# A sphere of radius 2.5 with its centre at negative coordinates, a ray of length 4 along +z
# offset 1.5 from the centre: the chord is 2 * sqrt(2.5^2 - 1.5^2) = 4 long, so the roots are
# t = (10 -+ 2) / 4 = 2 and 3. Every step of both methods is exact in float32 and float64.

CENTRE, RADIUS, OFFSET, DIRECTION = np.array([-3.0, -4, -20]), 2.5, np.array([1.5, 0, -10]), np.array([0, 0, 4.0])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("fn", BOTH)
@pytest.mark.parametrize("t_min, t_max, expected", [
    (None, None, 2), (0, np.inf, 2), (1.5, np.inf, 2), (1.999, np.inf, 2),
    (2, np.inf, 3),          # t = t_min exactly: not in the open window, the far root is
    (2.5, np.inf, 3), (2.999, np.inf, 3),
    (3, np.inf, np.inf),     # the far root exactly on t_min
    (0, 2, np.inf),          # the near root exactly on t_max, the far one beyond
    (0, 2.001, 2),
    (2, 3, np.inf),          # both roots exactly on the window's ends
    (2, 3.001, 3), (2.5, 3, np.inf), (1, 1.5, np.inf)])
def test_exact_roots_on_every_end_of_the_window(fn, dtype, t_min, t_max, expected):
    o = (CENTRE + OFFSET).astype(dtype)
    limits = {} if t_min is None else {"t_min": t_min, "t_max": t_max}
    t = fn(o, DIRECTION.astype(dtype), CENTRE.astype(dtype), dtype(RADIUS), **limits)
    assert t.dtype == dtype and t == expected
    # the same through nearest_sphere, with t_max per ray, among a sphere that is never hit
    method = "robust" if fn is intersect_sphere else "naive"
    tt, i = nearest_sphere(o[None], DIRECTION[None].astype(dtype), np.stack([CENTRE, -CENTRE]).astype(dtype),
                           np.array([RADIUS, 1.0], dtype), method=method,
                           **({} if t_min is None else {"t_min": t_min, "t_max": np.array([t_max])}))
    assert tt[0] == expected and i[0] == (0 if np.isfinite(expected) else -1)


@pytest.mark.parametrize("fn", BOTH + [nearest_sphere])
def test_default_t_min_is_one_thousandth(fn):
    """Roots at t = 0.005 (kept: > 1e-3) and t = 0.0005 (skipped: < 1e-3); rtol covers rounding."""
    for near, expected in [(0.005, 0.005), (0.0005, 1.0005)]:
        o = CENTRE + [1.5, 0, -2 - 4 * near]
        if fn is nearest_sphere:
            t, _ = fn(o[None], DIRECTION[None], CENTRE[None], np.array([RADIUS]))
        else:
            t = fn(o, DIRECTION, CENTRE, RADIUS)
        np.testing.assert_allclose(t, expected, rtol=1e-9)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("fn", BOTH)
@pytest.mark.parametrize("radius, length", [(0.5, 0.25), (3.0, 7.0), (40.0, 1.0)])
def test_non_unit_radius_and_direction_closed_form(fn, dtype, radius, length):
    """Ray at distance 0.6 r from the centre (chord 2 * 0.8 r), from 5 r away: t = (5 -+ 0.8) r / |d|."""
    c = np.array([-7.0, 2.0, -1.0])
    axis = np.array([2.0, -3.0, 6.0]) / 7                       # unit, exactly 7 long before scaling
    side = np.array([3.0, 6.0, 2.0]) / 7                        # unit and orthogonal to axis
    o = c - 5 * radius * axis + 0.6 * radius * side
    t = fn(o.astype(dtype), (length * axis).astype(dtype), c.astype(dtype), dtype(radius))
    np.testing.assert_allclose(t, 4.2 * radius / length, rtol=1e-5 if dtype == np.float32 else 1e-12)
    t = fn(o.astype(dtype), (length * axis).astype(dtype), c.astype(dtype), dtype(radius),
           t_min=4.3 * radius / length)
    np.testing.assert_allclose(t, 5.8 * radius / length, rtol=1e-5 if dtype == np.float32 else 1e-12)


@pytest.mark.parametrize("radius", [1e-25, 1e-3, 1e25])
def test_sphere_normals_of_tiny_and_huge_spheres_in_float32(radius):
    """|p - c|^2 under- or overflows float32 at these radii: the normal must still be unit."""
    c = np.array([-2.0, 3.0, -5.0]) * radius
    u = np.array([[0.6, 0.8, 0.0], [0.0, -0.6, 0.8], [-0.8, 0.0, -0.6]])
    p = (c + radius * u).astype(np.float32)
    n = sphere_normals(p, c.astype(np.float32), np.float32(radius))
    np.testing.assert_allclose(n, u, atol=1e-5)


def test_sphere_normals_several_spheres_and_radii():
    c = np.array([[1.0, -2, 3], [-4, -5, -6]])
    r = np.array([2.0, 0.5])
    u = np.array([[0.0, 0.6, -0.8], [-0.48, 0.6, 0.64]])
    np.testing.assert_allclose(sphere_normals(c + r[:, None] * u, c, r), u, atol=1e-15)


def test_nearest_sphere_rejects_one_centre_not_in_a_list():
    with pytest.raises(ValueError, match="centers"):
        nearest_sphere([0, 0, 0], [0, 0, 1], [0, 0, 5], [1])
    with pytest.raises(ValueError, match="centers"):
        nearest_sphere([0, 0, 0], [0, 0, 1], [[[0, 0, 5]]], [1])
    t, i = nearest_sphere([[0, 0, 0]], [[0, 0, 1]], [[0, 0, 5]], 1.0)   # one radius for all: fine
    assert t[0] == 4 and i[0] == 0
    with pytest.raises(ValueError, match="t_max"):
        nearest_sphere([[0, 0, 0]], [[0, 0, 1]], [[0, 0, 5]], [1.0], t_max=np.nan)
    with pytest.raises(ValueError, match="t_max"):   # one NaN among the rays' limits
        nearest_sphere(np.zeros((2, 3)), [[0, 0, 1]] * 2, [[0, 0, 5]], [1.0], t_max=np.array([9, np.nan]))
