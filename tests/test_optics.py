"""Reflection, refraction and Fresnel: closed forms, Snell's law in mpmath, and where Schlick breaks."""
from fractions import Fraction

import mpmath as mp
import numpy as np
import pytest

from solutions.optics import fresnel_dielectric, reflect, refract, schlick, schlick_naive

DTYPES = [np.float32, np.float64]
UP = np.array([0.0, 1.0, 0.0])


def incoming(theta):
    """Unit directions hitting the plane y = 0 from above at angles ``theta`` to the normal."""
    theta = np.asarray(theta, dtype=np.float64)
    return np.stack([np.sin(theta), -np.cos(theta), np.zeros_like(theta)], -1)


def random_incoming(n, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d[:, 1] = -np.abs(d[:, 1])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("dtype", DTYPES)
def test_reflect(dtype):
    r = reflect(np.array([1, -1, 0], dtype), UP)
    assert r.dtype == dtype
    np.testing.assert_array_equal(r, [1, 1, 0])
    d = random_incoming(100).astype(dtype)
    r = reflect(d, UP)
    np.testing.assert_allclose(r[:, 1], -d[:, 1], rtol=1e-6)
    np.testing.assert_allclose(r[:, [0, 2]], d[:, [0, 2]])


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-13), (np.float32, 1e-6)])
@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.5, 1.0), (1.33, 2.4)])
def test_snell_by_sine_ratio_in_mpmath(dtype, tol, n1, n2):
    d = random_incoming(300, seed=1).astype(dtype)
    n = np.broadcast_to(UP, d.shape).astype(dtype)
    t, tir = refract(d, n, n1 / n2)
    assert t.dtype == dtype
    mp.mp.dps = 50
    for di, ti, flag in zip(d, t, tir):
        cos_i = -mp.mpf(float(di[1]))
        sin_i = mp.sqrt(1 - cos_i ** 2)
        assert flag == (n1 * sin_i >= n2)
        if flag:
            continue
        tm = [mp.mpf(float(x)) for x in ti]
        sin_t = mp.sqrt(tm[0] ** 2 + tm[2] ** 2) / mp.sqrt(mp.fsum(x * x for x in tm))
        assert abs(n1 * sin_i - n2 * sin_t) < tol * 4                   # Snell
        assert tm[1] < 0 and abs(mp.fsum(x * x for x in tm) - 1) < tol   # through, unit length
        assert abs(tm[0] * mp.mpf(float(di[2])) - tm[2] * mp.mpf(float(di[0]))) < tol  # in plane of incidence


def test_tir_at_and_beyond_the_critical_angle():
    n1, n2 = 1.5, 1.0
    crit = np.arcsin(n2 / n1)
    d = incoming([crit * (1 - 1e-6), crit, crit * (1 + 1e-9), 1.2, np.pi / 2 - 1e-9])
    t, tir = refract(d, UP, n1 / n2)
    np.testing.assert_array_equal(tir[2:], True)
    assert not tir[0]
    # exactly at the critical angle (as rounded) the transmitted ray grazes the surface or is TIR
    assert tir[1] or abs(t[1, 1]) < 1e-7
    np.testing.assert_allclose(t[2:], mirror_mp(d[2:], UP), rtol=0, atol=1e-15)   # TIR gives the mirror ray
    cos_i = -d[:, 1]
    r = fresnel_dielectric(cos_i, n1, n2)
    np.testing.assert_array_equal(r[2:], 1)
    assert r[1] > 1 - 1e-6 and r[0] < 1
    np.testing.assert_array_equal(schlick(cos_i, n1, n2)[2:], 1)


def mirror_mp(d, n):
    """The mirror direction d - 2 (d.n) n of the normalised d, in 50-digit mpmath."""
    mp.mp.dps = 50
    out = []
    for di in d:
        dm = [mp.mpf(float(x)) for x in di]
        norm = mp.sqrt(mp.fsum(x * x for x in dm))
        dm = [x / norm for x in dm]
        nm = [mp.mpf(float(x)) for x in n]
        dn = mp.fsum(a * b for a, b in zip(dm, nm))
        out.append([float(a - 2 * dn * b) for a, b in zip(dm, nm)])
    return np.array(out)


def exact_tir(d, eta):
    """Total internal reflection in exact rationals on the float inputs (normal +y, n2 = 1,
    n1 = eta): n1 sin(theta_i) >= n2, i.e. eta^2 (dx^2 + dz^2) >= |d|^2. Also returns the
    relative gap eta^2 (dx^2 + dz^2) / |d|^2 - 1, to spot inputs within rounding of the
    critical angle."""
    e2 = Fraction(float(eta)) ** 2
    tir, gap = [], []
    for x, y, z in d:
        x, y, z = Fraction(float(x)), Fraction(float(y)), Fraction(float(z))
        side, total = x * x + z * z, x * x + y * y + z * z
        tir.append(e2 * side >= total)
        gap.append(float(e2 * side / total - 1))
    return np.array(tir), np.array(gap)


def test_tir_mask_and_fresnel_agree_with_the_exact_criterion():
    theta = np.linspace(0, np.pi / 2, 20001)[::4]
    for eta in (1.5, 1.33, 2.4, 1 / 1.5):
        d = incoming(theta)
        want, gap = exact_tir(d, eta)
        assert want.any() == (eta > 1) and not want.all()
        sure = np.abs(gap) > 1e-12            # away from the critical angle by more than rounding
        assert sure.sum() >= len(d) - 2
        _, tir = refract(d, UP, eta)
        np.testing.assert_array_equal(tir[sure], want[sure])
        r = fresnel_dielectric(-d[:, 1], eta, 1.0)
        np.testing.assert_array_equal(r[sure & want], 1)
        assert np.all(r[sure & ~want & (-d[:, 1] > 1e-6)] < 1)
    # Exactly at the critical angle, on inputs that are exact: d = (4, -3, 0), sin = 4/5, and
    # eta = 5/4, so n1 sin = n2. TIR starts there (">=": the transmitted ray would graze and
    # carries no energy). In float64 1 - eta^2 (1 - cos^2) happens to round to exactly 0 here,
    # so a "k < 0" test says "transmitted" and returns a grazing direction.
    d = np.array([[4.0, -3.0, 0.0]])
    assert exact_tir(d, 1.25)[0][0] and exact_tir(d, 1.25)[1][0] == 0
    t, tir = refract(d, UP, 1.25)
    assert tir[0]
    np.testing.assert_allclose(t, mirror_mp(d, UP), rtol=0, atol=1e-15)
    assert fresnel_dielectric(np.array([0.6]), 1.25, 1.0)[0] == 1 == schlick(np.array([0.6]), 1.25, 1.0)[0]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.5, 1.0), (1.0, 2.4)])
def test_fresnel_closed_forms(dtype, n1, n2):
    tol = 10 * np.finfo(dtype).eps
    r = fresnel_dielectric(np.array([1.0], dtype), n1, n2)
    assert r.dtype == dtype
    np.testing.assert_allclose(r, ((n1 - n2) / (n1 + n2)) ** 2, rtol=tol)   # normal incidence
    mp.mp.dps = 50
    brewster = mp.atan(mp.mpf(n2) / n1)           # there R_p = 0, so R = R_s / 2
    theta_t = mp.asin(n1 * mp.sin(brewster) / n2)
    rs = (mp.sin(brewster - theta_t) / mp.sin(brewster + theta_t)) ** 2
    r = fresnel_dielectric(np.array([float(mp.cos(brewster))], dtype), n1, n2)
    np.testing.assert_allclose(r, float(rs / 2), rtol=100 * tol)
    np.testing.assert_array_equal(fresnel_dielectric(np.array([0.0], dtype), n1, n2), 1)  # grazing
    assert fresnel_dielectric(np.array([1e-4], dtype), n1, n2) > 0.999


@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.5, 1.0), (1.33, 1.0)])
def test_fresnel_against_mpmath_angle_form(n1, n2):
    cos_i = np.random.default_rng(2).random(300)
    r = fresnel_dielectric(cos_i, n1, n2)
    mp.mp.dps = 50
    for c, ri in zip(cos_i, r):
        ti = mp.acos(mp.mpf(float(c)))
        s = n1 * mp.sin(ti) / n2
        if s >= 1:
            assert ri == 1
            continue
        tt = mp.asin(s)   # Fresnel's sine and tangent laws, independent of the cosine form
        ref = ((mp.sin(ti - tt) / mp.sin(ti + tt)) ** 2 + (mp.tan(ti - tt) / mp.tan(ti + tt)) ** 2) / 2
        assert abs(ri - float(ref)) < 1e-13


def fresnel_mp(c, n1, n2):
    """Exact unpolarised Fresnel reflectance in mpmath (the textbook rs, rp formulas)."""
    c = mp.mpf(c)
    s = n1 * mp.sqrt(1 - c * c) / n2
    if s >= 1:
        return mp.mpf(1)
    ct = mp.sqrt(1 - s * s)
    rs = (n1 * c - n2 * ct) / (n1 * c + n2 * ct)
    rp = (n2 * c - n1 * ct) / (n2 * c + n1 * ct)
    return (rs * rs + rp * rp) / 2


def schlick_mp(c, n1, n2):
    """Schlick in mpmath: R0 + (1 - R0)(1 - cos)^5 with the cosine on the less dense side
    (the transmitted one when n1 > n2), 1 under total internal reflection."""
    c = mp.mpf(c)
    r0 = ((mp.mpf(n1) - n2) / (mp.mpf(n1) + n2)) ** 2
    if n1 > n2:
        s = n1 * mp.sqrt(1 - c * c) / n2
        if s >= 1:
            return mp.mpf(1)
        c = mp.sqrt(1 - s * s)
    return r0 + (1 - r0) * (1 - c) ** 5


@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.5, 1.0), (1.0, 1.33), (2.4, 1.0)])
def test_schlick_max_error_against_exact(n1, n2):
    # Reference in mpmath, not from the code under test. With e(c) = |Schlick - Fresnel| and
    # G_m = {i / m}: G_1000 is a subset of the test's grid G_100000, itself inside [0, 1], so
    #     max over G_1000 of e  <=  max over G_100000 of e  <=  max over [0, 1] of e.
    # The left end is evaluated in mpmath directly; the right end by a golden-section search
    # around the best G_1000 point (e is smooth and has a single peak there). The library
    # must land between them, up to its own rounding (1e-12). Values: 0.0357, 0.0357, 0.0599,
    # 0.0740; the article's Schlick (incident cosine) gets 0.96 and 0.83 for n1 > n2.
    mp.mp.dps = 30
    e = lambda c: abs(schlick_mp(c, n1, n2) - fresnel_mp(c, n1, n2))
    coarse = [e(mp.mpf(i) / 1000) for i in range(1001)]
    lower = max(coarse)
    i = coarse.index(lower)
    a, b = mp.mpf(max(i - 1, 0)) / 1000, mp.mpf(min(i + 1, 1000)) / 1000
    g = (mp.sqrt(5) - 1) / 2
    for _ in range(60):
        c1, c2 = b - g * (b - a), a + g * (b - a)
        if e(c1) > e(c2):
            b = c2
        else:
            a = c1
    upper = max(e((a + b) / 2), lower)
    assert upper - lower < 1e-3
    cos_i = np.linspace(0, 1, 100001)
    err = np.abs(schlick(cos_i, n1, n2) - fresnel_dielectric(cos_i, n1, n2))
    assert float(lower) - 1e-12 <= err.max() <= float(upper) + 1e-12
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    np.testing.assert_allclose(schlick(np.array([1.0]), n1, n2), r0)


def test_naive_schlick_stays_below_one_inside_glass_beyond_critical():
    crit_cos = np.sqrt(1 - (1 / 1.5) ** 2)
    cos_i = np.linspace(0.01, crit_cos * 0.999, 1000)        # past the critical angle
    exact = fresnel_dielectric(cos_i, 1.5, 1.0)
    naive = schlick_naive(cos_i, 1.5, 1.0)
    np.testing.assert_array_equal(exact, 1)
    assert naive.max() < 1 and naive.min() < 0.05          # the article lets 96% of the light through
    assert np.abs(naive - exact).max() > 0.95
    np.testing.assert_array_equal(schlick(cos_i, 1.5, 1.0), 1)
    # going into glass the two Schlicks agree
    c = np.linspace(0, 1, 101)
    np.testing.assert_array_equal(schlick(c, 1.0, 1.5), schlick_naive(c, 1.0, 1.5))


def test_float32_stays_float32():
    c = np.linspace(0, 1, 5, dtype=np.float32)
    for fn in (fresnel_dielectric, schlick, schlick_naive):
        assert fn(c, 1.0, 1.5).dtype == np.float32
    t, tir = refract(incoming([0.3]).astype(np.float32), UP, 1 / 1.5)
    assert t.dtype == np.float32 and tir.dtype == bool and tir.shape == (1,)


@pytest.mark.parametrize("call, name", [
    (lambda: reflect([0, 0, 0], UP), "d"),
    (lambda: reflect([1, -1, 0], [0, 1]), "n"),
    (lambda: refract([1, -1, np.nan], UP, 1.5), "d"),
    (lambda: refract([1, -1, 0], [0, 0, 0], 1.5), "n"),
    (lambda: refract([1, -1, 0], UP, -1.5), "eta"),
    (lambda: fresnel_dielectric([np.nan], 1, 1.5), "cos_i"),
    (lambda: fresnel_dielectric([0.5], 0, 1.5), "n1"),
    (lambda: schlick([0.5], 1, np.inf), "n2"),
    (lambda: schlick_naive([0.5], 1, -2), "n2"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-12), (np.float32, 2e-6)])
@pytest.mark.parametrize("n_scale, d_scale", [(0.25, 1.0), (3.0, 1.0), (1.0, 0.2), (7.0, 5.0)])
def test_refract_normalises_d_and_n(dtype, tol, n_scale, d_scale):
    """Closed form in the plane of incidence: for d at angle theta to n, the transmitted
    direction is (eta sin theta, -sqrt(1 - eta^2 sin^2 theta)) for any lengths of d and n."""
    theta = np.array([0.0, 0.3, 0.7, 1.2])
    eta = np.array([1 / 1.5, 1 / 1.5, 1.2, 1.05])[:, None]
    d = incoming(theta)
    t, tir = refract((d_scale * d).astype(dtype), (n_scale * UP).astype(dtype), eta[:, 0])
    sin_t = eta[:, 0] * np.sin(theta)
    expected = np.stack([sin_t, -np.sqrt(1 - sin_t ** 2), np.zeros_like(theta)], -1)
    assert not tir.any() and t.dtype == dtype
    np.testing.assert_allclose(t, expected, atol=tol)
    # under total internal reflection the mirror direction of the unit d
    t, tir = refract((d_scale * incoming(1.2)).astype(dtype), (n_scale * UP).astype(dtype), 1.5)
    assert tir and np.allclose(t, incoming(1.2) * [1, -1, 1], atol=tol)


@pytest.mark.parametrize("fn", [fresnel_dielectric, schlick, schlick_naive])
@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.5, 1.0)])
def test_cosines_past_0_and_1_are_clipped(fn, n1, n2):
    """Dot products round past 1 (and a grazing one below 0): cos_i is clipped to [0, 1], so
    1.5 gives the normal-incidence reflectance ((n1 - n2) / (n1 + n2))^2 and -0.3 grazing, 1."""
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    np.testing.assert_allclose(fn(np.array([1.5, 1 + 1e-7, 1.0, -0.3, -0.0]), n1, n2), [r0, r0, r0, 1, 1],
                               rtol=1e-12)


def test_fresnel_never_nan_at_grazing_incidence_between_equal_media():
    """n1 = n2 and cos_i = 0 (or clipped to 0): k = 0, the formula is 0/0; TIR's 1 is returned."""
    np.testing.assert_array_equal(fresnel_dielectric(np.array([0.0, -0.2]), 1.5, 1.5), [1, 1])
    np.testing.assert_array_equal(schlick(np.array([0.0, -0.2]), 1.5, 1.5), [1, 1])
