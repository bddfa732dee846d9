"""Shadow-ray origins: the article's fixed 0.001 breaks at both ends of the scale range, the
robust offset holds from 1e-4 to 1e6 in float32 and float64.

The scenes are spheres only (this module's own intersector), scaled as a whole by ``S``:
- acne: a convex sphere lit by one light, seen from a camera 4 radii away. A shadow ray from a
  lit point (N.L > 0) can only hit that sphere by mistake.
- leak: points on the top of a sphere under a smaller sphere that floats 1e-3 S above it, with
  the light straight above. Every one of them is in shadow.
"""
import numpy as np
import pytest

from solutions.offset import offset_fixed, offset_robust
from solutions.sphere import intersect_sphere, nearest_sphere, sphere_normals

DTYPES = [np.float32, np.float64]
SCALES = [1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6]


def unit_rows(a):
    return a / np.sqrt(np.sum(a * a, axis=-1, keepdims=True))


def lit_points(S, dtype, camera_distance=4.0, reproject=False, n=20000, seed=0):
    """Hit points ``o + t d`` of camera rays on a sphere of radius S, the lit ones only."""
    rng = np.random.default_rng(seed)
    c, r = np.array([1, 0.5, -2]) * S, S
    camera = c + np.array([0, 0, camera_distance]) * S
    rho, phi = 0.999 * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    target = c + r * np.stack([rho * np.cos(phi), rho * np.sin(phi), np.zeros(n)], -1)
    d = unit_rows(target - camera).astype(dtype)
    o = np.broadcast_to(camera, d.shape).astype(dtype)
    c, r, light = c.astype(dtype), dtype(r), (c + np.array([3.0, 5.0, 4.0]) * S).astype(dtype)
    t = intersect_sphere(o, d, c, r, t_min=0)
    assert np.all(np.isfinite(t))
    p = o + t[:, None] * d
    normals = sphere_normals(p, c, r)
    if reproject:
        p = c + r * normals
    to_light = light - p
    dist = np.sqrt(np.sum(to_light * to_light, axis=-1))
    to_light = to_light / dist[:, None]
    lit = np.sum(normals * to_light, axis=-1) > 0
    return p[lit], normals[lit], to_light[lit], dist[lit], c, r


def acne(S, dtype, how, **kw):
    p, n, L, dist, c, r = lit_points(S, dtype, **kw)
    if how == "fixed":   # the article: 0.001 along the normal, t_min 0.001
        t = intersect_sphere(offset_fixed(p, n), L, c, r, t_min=1e-3, t_max=dist)
    else:
        t = intersect_sphere(offset_robust(p, n, L, np.max(np.abs(c)) + r), L, c, r, t_min=0, t_max=dist)
    return np.mean(np.isfinite(t))


def leaks(S, dtype, how, gap=1e-3, n=5000, seed=0):
    rng = np.random.default_rng(seed)
    c, r = np.array([1, 0.5, -2]) * S, S
    centers = np.stack([c, c + np.array([0, r + gap * S + 0.5 * S, 0])]).astype(dtype)
    radii = np.array([r, 0.5 * S], dtype)
    rho, phi = 0.2 * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    up = np.stack([rho * np.cos(phi), np.sqrt(1 - rho ** 2), rho * np.sin(phi)], -1)
    normals = sphere_normals((c + r * up).astype(dtype), centers[0], radii[0])
    p = centers[0] + radii[0] * normals
    to_light = (c + np.array([0, 20.0, 0]) * S).astype(dtype) - p
    dist = np.sqrt(np.sum(to_light * to_light, axis=-1))
    to_light = to_light / dist[:, None]
    if how == "fixed":
        _, hit = nearest_sphere(offset_fixed(p, normals), to_light, centers, radii, t_min=1e-3, t_max=dist)
    else:
        origins = offset_robust(p, normals, to_light, np.max(np.abs(centers[0])) + radii[0])
        _, hit = nearest_sphere(origins, to_light, centers, radii, t_min=0, t_max=dist)
    assert not np.any(hit == 0)           # the receiver never shadows itself here
    return np.mean(hit != 1)              # light reaches a point that is in shadow


# ---------------------------------------------------------------- the functions themselves

@pytest.mark.parametrize("dtype", DTYPES)
def test_offset_fixed_is_p_plus_eps_n(dtype):
    p, n = np.array([[1, 2, 3]], dtype), np.array([[0, 0, 1]], dtype)
    out = offset_fixed(p, n)
    assert out.dtype == dtype
    np.testing.assert_array_equal(out, p + dtype(1e-3) * n)
    np.testing.assert_array_equal(offset_fixed(p, n, eps=0.5), [[1, 2, 3.5]])


@pytest.mark.parametrize("dtype", DTYPES)
def test_offset_robust_side_and_size(dtype):
    p = np.array([[1000, -3, 2], [1000, -3, 2], [1e-3, 0, 0]], dtype)
    n = np.array([[0, 0, 1]] * 3, dtype)
    d = np.array([[0.6, 0, 0.8], [0.6, 0, -0.8], [0, 1, 0]], dtype)   # out, in, tangent (outward)
    out = offset_robust(p, n, d)
    assert out.dtype == dtype
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(out[:, 2] - p[:, 2], [16 * eps * 1000, -16 * eps * 1000, 16 * eps * 1e-3], rtol=0.01)
    np.testing.assert_array_equal(out[:, :2], p[:, :2])
    big = offset_robust(p, n, d, scale=1e6)                             # scale bounds it from below
    np.testing.assert_allclose(np.abs(big[:, 2] - p[:, 2]), 16 * eps * 1e6, rtol=0.01)


# ---------------------------------------------------------------- where the fixed offset breaks

@pytest.mark.parametrize("S", [1e4, 1e5, 1e6])
def test_fixed_offset_acne_at_large_scale_float32(S):
    assert acne(S, np.float32, "fixed") > 0.02       # measured 10%, 16%, 60%


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("S", [1e-2, 1.0, 1e2, 1e3])
def test_fixed_offset_fine_at_moderate_scale(dtype, S):
    assert acne(S, dtype, "fixed") == 0
    assert leaks(S, dtype, "fixed") == 0


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("S", [1e-4, 1e-3])
def test_fixed_offset_leaks_light_at_small_scale(dtype, S):
    assert leaks(S, dtype, "fixed") == 1              # every shadowed point sees the light


# ---------------------------------------------------------------- the robust offset holds

@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("S", SCALES)
def test_robust_offset_no_acne_no_leaks(dtype, S):
    assert acne(S, dtype, "robust") == 0
    assert leaks(S, dtype, "robust") == 0
    assert leaks(S, dtype, "robust", gap=1e-5) == 0   # an occluder 1e-5 S away still shadows


@pytest.mark.parametrize("dtype", DTYPES)
def test_far_camera_needs_reprojected_hit_points(dtype):
    # o + t d from 1000 radii away carries the camera's rounding error, which no bound on |p|
    # covers: acne comes back. Reprojecting onto the sphere (c + r n) removes it.
    assert acne(1.0, dtype, "robust", camera_distance=1000) > 0.05
    for S in (1e-4, 1.0, 1e6):
        assert acne(S, dtype, "robust", camera_distance=1000, reproject=True) == 0


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("S", SCALES)
def test_robust_offset_inward_rays_cross_the_sphere(dtype, S):
    # refracted rays leave to the inside: they must reach the far side, not stop at their start
    p, n, _, _, c, r = lit_points(S, dtype, reproject=True, n=5000)
    rng = np.random.default_rng(1)
    d = unit_rows(-n.astype(np.float64) + 0.5 * rng.normal(size=n.shape))
    d = np.where(np.sum(d * n, axis=-1, keepdims=True) < -0.05, d, -n).astype(dtype)
    t = intersect_sphere(offset_robust(p, n, d, np.max(np.abs(c)) + r), d, c, r, t_min=0)
    chord = -2 * r * np.sum(d * n, axis=-1)
    assert np.all(np.abs(t - chord) < 1e-2 * chord)   # no self-hit near 0, no skipped exit


@pytest.mark.parametrize("call, name", [
    (lambda: offset_fixed([[1, 2]], [[0, 0, 1]]), "points"),
    (lambda: offset_fixed([[1, 2, 3]], [[0, 0, 0]]), "normals"),
    (lambda: offset_fixed([[1, 2, 3]], [[0, 0, 1]], eps=np.nan), "eps"),
    (lambda: offset_robust([[1, np.nan, 3]], [[0, 0, 1]], [[0, 0, 1]]), "points"),
    (lambda: offset_robust([[1, 2, 3]], [[0, 0, np.inf]], [[0, 0, 1]]), "normals"),
    (lambda: offset_robust([[1, 2, 3]], [[0, 0, 1]], [[0, 0, 0]]), "directions"),
    (lambda: offset_robust([[1, 2, 3]], [[0, 0, 1]], [[0, 0, 1]], scale=np.nan), "scale"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


@pytest.mark.parametrize("dtype", DTYPES)
def test_offset_robust_negative_coordinates(dtype):
    """The size is the largest |coordinate|: for points at negative coordinates too, and along
    non-axis normals, the offset is 16 eps max|p| to the side the direction leaves on."""
    p = np.array([[-1000, -3, 2], [-5, -2000, -1], [4, 3, -500], [-1e-3, 0, 0]], dtype)
    n = np.array([[0, 0, 1], [0.6, 0.8, 0], [0, -0.8, 0.6], [1, 0, 0]], dtype)
    d = np.array([[0, 0.6, 0.8], [-0.8, -0.6, 0], [0, -1, 0], [0, 1, 0]], dtype)  # out, in, out, tangent
    size = np.array([1000, 2000, 500, 1e-3])
    side = np.array([1, -1, 1, 1])
    eps = np.finfo(dtype).eps
    expected = p.astype(np.float64) + (side * 16 * eps * size)[:, None] * n.astype(np.float64)
    np.testing.assert_allclose(offset_robust(p, n, d), expected, rtol=0, atol=4 * eps * 2000)
    moved = np.linalg.norm(offset_robust(p, n, d).astype(np.float64) - p, axis=1)
    np.testing.assert_allclose(moved, 16 * eps * size, rtol=0.3)
