"""Phong shading as the article writes it, checked against hand-worked cases."""
import numpy as np
import pytest

from solutions.shading import ambient, phong

DTYPES = [np.float32, np.float64]
UP = np.array([[0.0, 1.0, 0.0]])


def unit(theta):
    """Unit vector in the xy plane at angle ``theta`` from the normal ``+y``."""
    return np.array([[np.sin(theta), np.cos(theta), 0.0]])


@pytest.mark.parametrize("dtype", DTYPES)
def test_ambient(dtype):
    albedo = np.array([[1.0, 0.5, 0.25], [0.2, 0.4, 0.8]], dtype)
    out = ambient(albedo, 0.1)
    assert out.dtype == dtype
    np.testing.assert_allclose(out, 0.1 * albedo, rtol=1e-7)
    np.testing.assert_allclose(ambient(albedo, [0.5, 2.0]), [[0.5, 0.25, 0.125], [0.4, 0.8, 1.6]], rtol=1e-7)


@pytest.mark.parametrize("dtype", DTYPES)
def test_phong_hand_worked_cases(dtype):
    albedo, light = np.array([[0.8, 0.4, 0.2]]), np.array([1.0, 0.5, 2.0])
    kd, ks, n = 0.7, 0.3, 10.0

    def shade(view, to_light):
        out = phong(UP.astype(dtype), view, to_light, light, albedo, kd, ks, n)
        assert out.dtype == dtype and out.shape == (1, 3)
        return out.astype(np.float64)

    rtol = 10 * np.finfo(dtype).eps
    # light and viewer along the normal: full diffuse, full specular
    np.testing.assert_allclose(shade(UP, UP), kd * albedo * light + ks * light, rtol=rtol)
    # light at 60 deg, viewer on the mirror direction: N.L = 1/2, R.V = 1
    np.testing.assert_allclose(shade(unit(-np.pi / 3), unit(np.pi / 3)),
                               kd * 0.5 * albedo * light + ks * light, rtol=rtol)
    # viewer 20 deg off the mirror direction: specular cos(20 deg)^n
    np.testing.assert_allclose(shade(unit(-np.pi / 3 + np.radians(20)), unit(np.pi / 3)),
                               kd * 0.5 * albedo * light + ks * np.cos(np.radians(20)) ** n * light,
                               rtol=100 * rtol)
    # viewer more than 90 deg from R: no specular at all
    np.testing.assert_allclose(shade(unit(np.pi / 2.5), unit(np.pi / 3)), kd * 0.5 * albedo * light, rtol=rtol)


def test_phong_keeps_the_articles_specular_for_lights_behind_the_surface():
    # L below the surface (N.L = -cos 60 deg): no diffuse, but R = 2(N.L)N - L still meets V.
    to_light = np.array([[np.sin(np.pi / 3), -np.cos(np.pi / 3), 0.0]])
    r = 2 * (-0.5) * UP - to_light
    view = np.array([[-1.0, 0.05, 0.0]]) / np.hypot(1, 0.05)
    out = phong(UP, view, to_light, [1, 1, 1], [[1, 1, 1]], 0.7, 0.3, 4)
    np.testing.assert_allclose(out, 0.3 * np.sum(r * view) ** 4 * np.ones((1, 3)), rtol=1e-12)
    assert out[0, 0] > 0.1


def test_phong_broadcasts_per_point_materials():
    rng = np.random.default_rng(0)
    nrm, view = np.tile(UP, (5, 1)), np.tile(unit(-0.4), (5, 1))
    to_light = np.concatenate([unit(a) for a in rng.uniform(-1.2, 1.2, 5)])
    albedo, kd, ks, shine = rng.random((5, 3)), rng.random(5), rng.random(5), rng.random(5) * 50
    light = np.array([1.0, 0.9, 0.8])
    out = phong(nrm, view, to_light, light, albedo, kd, ks, shine)
    for i in range(5):   # the article's formula, one point at a time
        nl = float(nrm[i] @ to_light[i])
        rv = max(float((2 * nl * nrm[i] - to_light[i]) @ view[i]), 0.0)
        ref = kd[i] * max(nl, 0.0) * albedo[i] * light + ks[i] * rv ** shine[i] * light
        np.testing.assert_allclose(out[i], ref, rtol=1e-12)


@pytest.mark.parametrize("call, name", [
    (lambda: ambient([[1, 1]], 0.1), "albedo"),
    (lambda: ambient([[1, 1, 1]], np.nan), "ka"),
    (lambda: phong([[0, 0, 0]], UP, UP, [1, 1, 1], [[1, 1, 1]], 1, 1, 1), "normals"),
    (lambda: phong(UP, [[0, np.nan, 1]], UP, [1, 1, 1], [[1, 1, 1]], 1, 1, 1), "view"),
    (lambda: phong(UP, UP, [[0, 0, 0]], [1, 1, 1], [[1, 1, 1]], 1, 1, 1), "to_light"),
    (lambda: phong(UP, UP, UP, [1, 1], [[1, 1, 1]], 1, 1, 1), "light_colour"),
    (lambda: phong(UP, UP, UP, [1, 1, 1], [[1, 1, np.inf]], 1, 1, 1), "albedo"),
    (lambda: phong(UP, UP, UP, [1, 1, 1], [[1, 1, 1]], np.nan, 1, 1), "kd"),
    (lambda: phong(UP, UP, UP, [1, 1, 1], [[1, 1, 1]], 1, np.inf, 1), "ks"),
    (lambda: phong(UP, UP, UP, [1, 1, 1], [[1, 1, 1]], 1, 1, -2), "shininess"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


def test_shininess_zero_is_allowed_and_negative_is_not():
    """x ** 0 = 1: with shininess 0 the specular term is ks * light wherever R.V >= 0 (0 ** 0 = 1
    too). One negative shininess among several is refused."""
    normals = np.array([[0.0, 1, 0]] * 2)
    view = np.array([[0.0, 1, 0], [1.0, 0, 0]])            # on R, and 90 degrees from it
    to_light = np.array([[0.0, 1, 0]] * 2)
    out = phong(normals, view, to_light, [1.0, 1, 1], [[0.5, 0.5, 0.5]] * 2, 0.0, 0.25, [0.0, 0.0])
    np.testing.assert_array_equal(out, [[0.25] * 3, [0.25] * 3])
    with pytest.raises(ValueError, match="shininess"):
        phong(normals, view, to_light, [1.0, 1, 1], [[0.5, 0.5, 0.5]] * 2, 0.5, 0.25, [10.0, -1.0])
