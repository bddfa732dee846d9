"""Independent ground truth for the cases: closed forms evaluated with mpmath at high precision.

Nothing here imports ``solutions``: expected values must not come from the code they check.
Every function takes the (float32 or float64) inputs a case will pass, converts each value
exactly to an mpmath number, and returns float64 answers plus a *margin* (how far the exact
answer is from a decision boundary), so random cases can reject near-ties.
"""
from __future__ import annotations

import math

import mpmath as mp
import numpy as np

from .pairs import triangles_hit_np  # noqa: F401  (re-exported: expected values use it too)

DPS = 50
mp.mp.dps = DPS


def precision():
    """A context with :data:`DPS` digits: case values must not depend on what another module
    (a test, a notebook) set mpmath's global precision to."""
    return mp.workdps(DPS)
INF = float("inf")


def _m(x) -> mp.mpf:
    return mp.mpf(float(x))


def _v(a) -> list:
    return [_m(x) for x in np.asarray(a, dtype=np.float64).reshape(3)]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _unit(a):
    n = mp.sqrt(_dot(a, a))
    return [x / n for x in a] if n != 0 else [mp.mpf(0)] * 3


def _f(a) -> list[float]:
    return [float(x) for x in a]


# ---------------------------------------------------------------- camera

def pixel_centre_grid(width: int, height: int, spp: int) -> np.ndarray:
    """Grid sample positions, row by row, then sample by sample (sub-grid row-major in y)."""
    n = int(round(spp ** 0.5))
    out = []
    for y in range(height):
        for x in range(width):
            for j in range(n):
                for i in range(n):
                    out.append((x + (i + 0.5) / n, y + (j + 0.5) / n))
    return np.array(out, dtype=np.float64)


def camera_direction(cam: dict, width: int, height: int, sx: float, sy: float) -> list[float]:
    """Unit direction through the sample ``(sx, sy)`` (pixel units), by the article's mapping."""
    aspect = cam.get("aspect") or mp.mpf(width) / height
    th = _m(cam["tan_half_fov"])
    px = (2 * _m(sx) / width - 1) * th * _m(aspect)
    py = (1 - 2 * _m(sy) / height) * th
    f, r, u = _unit(_v(cam["forward"])), _v(cam["right"]), _v(cam["up"])
    return _f(_unit([px * r[i] + py * u[i] + f[i] for i in range(3)]))


# ---------------------------------------------------------------- spheres

def _sphere_quadratic(o, d, c, r):
    """a, b' (= b / 2), b'^2 - a c and the scale a r^2 of |o + t d - c|^2 = r^2."""
    o, d, c, r = _v(o), _v(d), _v(c), _m(r)
    oc = _sub(o, c)
    a, b, cc = _dot(d, d), _dot(oc, d), _dot(oc, oc) - r * r
    return a, b, b * b - a * cc, a * r * r


def sphere_half_b(o, d, c) -> float:
    """b' = (o - c).d, exactly (its sign decides which stable root is the near one)."""
    return float(_dot(_sub(_v(o), _v(c)), _v(d)))


def sphere_roots(o, d, c, r) -> tuple[float, float]:
    """Both roots (near, far) of |o + t d - c|^2 = r^2, whatever their sign; (inf, inf) if none."""
    a, b, disc, _ = _sphere_quadratic(o, d, c, r)
    if disc < 0:
        return INF, INF
    s = mp.sqrt(disc)
    return float((-b - s) / a), float((-b + s) / a)


def sphere_hit(o, d, c, r, t_min, t_max):
    """Nearest root in (t_min, t_max) of |o + t d - c|^2 = r^2; (t or inf, margin)."""
    a, b, disc, scale = _sphere_quadratic(o, d, c, r)
    if disc < 0:
        return INF, float(-disc / scale)
    s = mp.sqrt(disc)
    roots = [(-b - s) / a, (-b + s) / a]
    margin = float(disc / scale) if disc > 0 else 0.0
    for t in roots:
        if _m(t_min) < t < _m(t_max):
            gap = min(abs(t - _m(t_min)), abs(t - _m(t_max)) if t_max != INF else mp.inf)
            return float(t), min(margin, float(gap / (1 + abs(t))))
    gaps = [abs(t - _m(t_min)) for t in roots]
    return INF, min(margin, float(min(gaps) / (1 + abs(roots[1]))))


def sphere_variant(o, d, c, r, t_min, t_max, variant):
    """The t that a typical mistake gives (exactly), for the mistake models of the cases.

    Variants: ``oc_reversed`` (oc = c - o), ``unit_a`` (a = 1), ``unit_a_perp`` (a = 1 in the
    perpendicular-distance discriminant), ``perp_no_a`` (that discriminant without its factor
    a), ``r_linear`` (c = oc.oc - r), ``r_times_two`` (c = oc.oc - 2r), ``c_r_linear`` (only the
    c of t1 = c/q unsquared), ``copysign_swapped`` (q = -(b' + |b'|)), ``double`` / ``half``
    (roots times 2 or 1/2), ``abs_near`` (|near root|), ``t_ge_0`` / ``t_gt_0`` (t >= 0 or t > 0
    instead of t > t_min), ``no_t_max``, ``no_disc_mask`` / ``no_disc_mask_stable`` (a negative
    discriminant clamped to 0 and not masked: the textbook double root -b'/a, or the stable pair),
    ``abs_disc`` / ``abs_disc_stable`` (the square root of |disc| and the miss not masked)."""
    o, d, c, r = _v(o), _v(d), _v(c), _m(r)
    oc = _sub(c, o) if variant == "oc_reversed" else _sub(o, c)
    a = mp.mpf(1) if variant in ("unit_a", "unit_a_perp") else _dot(d, d)
    b = _dot(oc, d)
    rr = {"r_linear": r, "r_times_two": 2 * r}.get(variant, r * r)
    cc = _dot(oc, oc) - rr
    if variant in ("unit_a_perp", "perp_no_a"):
        perp = [oc[i] - b / a * d[i] for i in range(3)]
        disc = r * r - _dot(perp, perp)
    else:
        disc = b * b - a * cc
    if variant == "c_r_linear":
        cc = _dot(oc, oc) - r
    if disc < 0 and variant in ("abs_disc", "abs_disc_stable"):  # sqrt(|disc|), the miss not masked
        s = mp.sqrt(-disc)
        if variant == "abs_disc":  # the textbook pair (-b' -+ s) / a
            near, far = sorted(((-b - s) / a, (-b + s) / a))
        else:
            q = -(b + (s if b >= 0 else -s))
            if q == 0:
                return INF
            near, far = sorted((q / a, cc / q))
        for t in (near, far):
            if t > _m(t_min) and t < _m(t_max):
                return float(t)
        return INF
    if disc < 0 and variant not in ("no_disc_mask", "no_disc_mask_stable"):
        return INF
    if disc < 0:  # no_disc_mask(_stable): the discriminant clamped to 0 and the miss not masked
        disc = mp.mpf(0)
        if variant == "no_disc_mask":  # the textbook roots (-b' -+ 0) / a: the double root
            t = -b / a
            return float(t) if t > _m(t_min) and t < _m(t_max) else INF
    s = mp.sqrt(disc)
    q = -(b + abs(b)) if variant == "copysign_swapped" else -(b + (s if b >= 0 else -s))
    if q == 0:
        return INF  # t0 = 0 and t1 = c/0: neither is a hit in (t_min, t_max)
    near, far = sorted((q / a, cc / q))
    k = {"double": 2, "half": mp.mpf(1) / 2}.get(variant, 1)
    near, far = near * k, far * k
    if variant == "abs_near":
        near = abs(near)
    lo = {"t_ge_0": lambda t: t >= 0, "t_gt_0": lambda t: t > 0}.get(variant, lambda t: t > _m(t_min))
    hi = INF if variant == "no_t_max" else t_max
    for t in (near, far):
        if lo(t) and t < _m(hi):
            return float(t)
    return INF


def sphere_normal(p, c, r):
    p, c, r = _v(p), _v(c), _m(r)
    return _f([(p[i] - c[i]) / r for i in range(3)])


def unit_rows(rows, axis=-1):
    """Rows of 3-vectors divided by their lengths (``axis=-1``), or each component divided by
    the length of its column over all rows (``axis=0``: a norm over the wrong axis), exactly."""
    m = [_v(r) for r in np.asarray(rows, np.float64).reshape(-1, 3)]
    if axis == 0:
        cols = [mp.sqrt(sum(r[k] * r[k] for r in m)) for k in range(3)]
        return np.array([[float(r[k] / cols[k]) if cols[k] != 0 else float("nan") for k in range(3)] for r in m])
    return np.array([_f(_unit(r)) for r in m])


# ---------------------------------------------------------------- triangles

def triangle_hit(o, d, v0, v1, v2, t_min, t_max):
    """Exact (t, u, v) by Cramer's rule on o + t d = (1-u-v) v0 + u v1 + v v2; t = inf on a miss.

    Returns ``(t, u, v, margin)``; the margin is the smallest distance (in barycentric /
    relative-t units) to an edge, the t range or parallelism."""
    o, d, v0, v1, v2 = _v(o), _v(d), _v(v0), _v(v1), _v(v2)
    e1, e2, s = _sub(v1, v0), _sub(v2, v0), _sub(o, v0)
    p = _cross(d, e2)
    det = _dot(e1, p)
    area = mp.sqrt(_dot(_cross(e1, e2), _cross(e1, e2)))
    dn = mp.sqrt(_dot(d, d))
    if area == 0 or det == 0:
        return INF, 0.0, 0.0, 0.0 if area != 0 else 1.0
    u = _dot(s, p) / det
    q = _cross(s, e1)
    v = _dot(d, q) / det
    t = _dot(e2, q) / det
    par = abs(det) / (area * dn)
    bary = min(u, v, 1 - u - v)
    tm = min(abs(t - _m(t_min)), abs(t - _m(t_max)) if t_max != INF else mp.inf) / (1 + abs(t))
    margin = float(min(abs(bary), tm, par))
    if bary >= 0 and _m(t_min) < t < _m(t_max):
        return float(t), float(u), float(v), margin
    return INF, float(u), float(v), margin


def triangle_variant(o, d, v0, v1, v2, t_min, t_max, variant):
    """(t, u, v) that a typical mistake gives (exactly; t = inf and u = v = 0 on a miss).

    Variants: ``abs_t``, ``no_t_max``, ``t_gt_0`` / ``t_ge_0`` (instead of t > t_min),
    ``no_u_plus_v``, ``front_only`` / ``back_only`` (one sign of det), ``s_reversed`` (s = v0 - o),
    ``wrong_edge`` (e2 = v2 - v1), ``u_is_w`` (u returned as 1 - u - v), ``no_sz`` (t times the
    direction's largest component), ``eps`` (|det| < 1e-5 taken as parallel)."""
    o, d, v0, v1, v2 = _v(o), _v(d), _v(v0), _v(v1), _v(v2)
    e1, e2, s = _sub(v1, v0), _sub(v2, v0), _sub(o, v0)
    p = _cross(d, e2)
    det = _dot(e1, p)
    area = _dot(_cross(e1, e2), _cross(e1, e2))
    miss = (INF, 0.0, 0.0)
    if area == 0 or det == 0 or (variant == "eps" and abs(det) < mp.mpf("1e-5")):
        return miss
    if (variant == "front_only" and det < 0) or (variant == "back_only" and det > 0):
        return miss
    u, v, t = _dot(s, p) / det, _dot(d, _cross(s, e1)) / det, _dot(e2, _cross(s, e1)) / det
    if variant == "s_reversed":
        u, v, t = -u, -v, -t
    if variant == "wrong_edge":
        u = u + v  # o + t d = v0 + u' e1 + v (v2 - v1): u' = u + v
    if variant == "abs_t":
        t = abs(t)
    if variant == "no_sz":
        k = max(range(3), key=lambda i: (abs(d[i]), -i))
        t = t * d[k]
    inside = u >= 0 and v >= 0 and (variant == "no_u_plus_v" or u + v <= 1)
    lo = {"t_gt_0": t > 0, "t_ge_0": t >= 0}.get(variant, t > _m(t_min))
    if inside and lo and (variant == "no_t_max" or t < _m(t_max)):
        return float(t), float(1 - u - v if variant == "u_is_w" else u), float(v)
    return miss


def triangle_normal(v0, v1, v2):
    v0, v1, v2 = _v(v0), _v(v1), _v(v2)
    return _f(_unit(_cross(_sub(v1, v0), _sub(v2, v0))))


def interpolate_normal(n0, n1, n2, u, v):
    n0, n1, n2, u, v = _v(n0), _v(n1), _v(n2), _m(u), _m(v)
    w = 1 - u - v
    return _f(_unit([w * n0[i] + u * n1[i] + v * n2[i] for i in range(3)]))


# ---------------------------------------------------------------- shading

def phong(n, v, l, light, albedo, kd, ks, shininess, variant=None):
    """kd max(N.L, 0) albedo light + ks max(R.V, 0)^shininess light, R = 2 (N.L) N - L.

    ``variant`` gives what a typical mistake computes instead: ``"pow_first"`` clamps after
    the power (max((R.V)^s, 0): NaN for a negative base and a fractional power),
    ``"back_zeroed"`` drops the specular term where N.L < 0."""
    n, v, l, light, albedo = _v(n), _v(v), _v(l), _v(light), _v(albedo)
    kd, ks, sh = _m(kd), _m(ks), _m(shininess)
    nl = _dot(n, l)
    rr = [2 * nl * n[i] - l[i] for i in range(3)]
    rv = _dot(rr, v)
    diff = kd * max(nl, 0)
    spec = ks * (max(rv, 0) ** sh) if rv > 0 else mp.mpf(0)
    if variant == "pow_first" and rv < 0:
        spec = ks * max(rv ** int(sh), 0) if sh == int(sh) else mp.nan
    if variant == "back_zeroed" and nl < 0:
        spec = mp.mpf(0)
    return _f([diff * albedo[i] * light[i] + spec * light[i] for i in range(3)])


def blinn_phong(n, v, l, light, albedo, kd, ks, shininess):
    """Blinn-Phong (a typical mistake in a Phong exercise): N.H, H = normalize(L + V)."""
    n, v, l, light, albedo = _v(n), _v(v), _v(l), _v(light), _v(albedo)
    kd, ks, sh = _m(kd), _m(ks), _m(shininess)
    h = _unit([l[i] + v[i] for i in range(3)])
    nh = _dot(n, h)
    spec = ks * nh ** sh if nh > 0 else mp.mpf(0)
    diff = kd * max(_dot(n, l), 0)
    return _f([diff * albedo[i] * light[i] + spec * light[i] for i in range(3)])


def phong_mistake(n, v, l, light, albedo, kd, ks, shininess, variant):
    """What Phong with one typical mistake gives: ``"n_dot_v"`` (N.V in place of R.V),
    ``"no_kd"``, ``"no_ks"``, ``"no_light_spec"`` (the specular term not times the light),
    ``"times_shininess"`` (ks (R.V) shininess, no power), ``"kd_ks_swapped"``."""
    n, v, l, light, albedo = _v(n), _v(v), _v(l), _v(light), _v(albedo)
    kd, ks, sh = _m(kd), _m(ks), _m(shininess)
    if variant == "kd_ks_swapped":
        kd, ks = ks, kd
    nl = _dot(n, l)
    rv = _dot([2 * (max(nl, 0) if variant == "r_clamped" else nl) * n[i] - l[i] for i in range(3)], v)
    base = _dot(n, v) if variant == "n_dot_v" else rv
    p = max(base, 0)
    spec = p * sh if variant == "times_shininess" else (p ** sh if p > 0 else mp.mpf(0))
    spec *= 1 if variant == "no_ks" else ks
    diff = (1 if variant == "no_kd" else kd) * max(nl, 0)
    lit = [1] * 3 if variant == "no_light_spec" else light
    return _f([diff * albedo[i] * light[i] + spec * lit[i] for i in range(3)])


# ---------------------------------------------------------------- optics

def incidence_dir(angle_deg):
    """Unit direction (sin a, -cos a, 0) hitting the plane y = 0 at ``angle_deg`` from its normal."""
    a = mp.radians(_m(angle_deg))
    return [float(mp.sin(a)), float(-mp.cos(a)), 0.0]


def critical_angle_deg(eta):
    """The critical angle (degrees) leaving a medium of relative index ``eta`` = n1 / n2 > 1."""
    return float(mp.degrees(mp.asin(1 / _m(eta))))


def angle_deg(a, b) -> float:
    """Degrees between the 3-vectors a and b."""
    a, b = _v(a), _v(b)
    c = _dot(a, b) / mp.sqrt(_dot(a, a) * _dot(b, b))
    return float(mp.degrees(mp.acos(max(-1, min(1, c)))))

def reflect(d, n):
    d, n = _v(d), _v(n)
    k = 2 * _dot(d, n)
    return _f([d[i] - k * n[i] for i in range(3)])


def refract(d, n, eta):
    """(direction, tir, margin) for unit d, n with dot(d, n) <= 0 and eta = n1 / n2."""
    du, nu, eta = _v(d), _v(n), _m(eta)
    cos_i = -_dot(du, nu)
    k = 1 - eta * eta * (1 - cos_i * cos_i)
    if k < 0:
        return reflect(d, n), True, float(-k)
    t = [eta * du[i] + (eta * cos_i - mp.sqrt(k)) * nu[i] for i in range(3)]
    return _f(_unit(t)), False, float(k)


def refract_mistake(d, n, eta, variant, normalised=False):
    """(direction, tir) of the refraction formula with one typical mistake: ``"cos_sign"``
    (cos_i = d.n), ``"k_no_square"`` (k = 1 - eta (1 - cos_i^2)), ``"no_eta_on_d"`` (t = d + ...),
    ``"plus_sqrt"`` (+ sqrt(k)), ``"negated"`` (-t), ``"reflect_swapped"`` (reflect(n, d) under
    total internal reflection), ``"no_tir"`` (NaN under total internal reflection, tir False).
    ``normalised``: the refracted direction divided by its length, as some learners do."""
    du, nu, eta = _v(d), _v(n), _m(eta)
    c = -_dot(du, nu)
    k = 1 - (eta if variant == "k_no_square" else eta * eta) * (1 - c * c)
    if k < 0:
        if variant == "no_tir":
            return [math.nan] * 3, False
        if variant == "reflect_swapped":
            kk = 2 * _dot(nu, du)
            return _f([nu[i] - kk * du[i] for i in range(3)]), True
        return reflect(d, n), True
    ci = -c if variant == "cos_sign" else c
    a = 1 if variant == "no_eta_on_d" else eta
    b = eta * ci + (mp.sqrt(k) if variant == "plus_sqrt" else -mp.sqrt(k))
    t = [a * du[i] + b * nu[i] for i in range(3)]
    if variant == "negated":
        t = [-x for x in t]
    return _f(_unit(t) if normalised else t), False


def fresnel_mistake(cos_i, n1, n2, variant):
    """Exact Fresnel with one typical mistake: ``"cos_t_is_cos_i"`` (no Snell), ``"eta_not_squared"``,
    ``"no_square"`` (|rs| + |rp| averaged), ``"rs_plus_rp"`` / ``"rs_minus_rp"`` (the amplitude ratios
    averaged, rp with either sign convention), ``"no_tir"`` (NaN past the critical angle),
    ``"rs_only"``, ``"rp_only"``, ``"sum"`` (Rs + Rp), ``"tir_zero"``. NaN where it divides 0 by 0."""
    ci, n1, n2 = _m(cos_i), _m(n1), _m(n2)
    s2 = (n1 / n2 if variant == "eta_not_squared" else (n1 / n2) ** 2) * (ci * ci if variant == "sin_is_cos" else 1 - ci * ci)
    if s2 >= 1:
        if variant == "clamp_only":  # cos_t clamped to 0, no mask: rs = 1, rp = -1, but 0 / 0 at cos_i = 0
            return math.nan if ci == 0 else 1.0
        return {"no_tir": math.nan, "tir_zero": 0.0}.get(variant, 1.0)
    ct = ci if variant == "cos_t_is_cos_i" else mp.sqrt(1 - s2)
    ds, dp = n1 * ci + n2 * ct, n1 * ct + n2 * ci
    if ds == 0 or dp == 0:
        return math.nan
    rs, rp = (n1 * ci - n2 * ct) / ds, (n1 * ct - n2 * ci) / dp
    if variant == "rp_numerator_copied":
        rp = (n1 * ci - n2 * ct) / dp
    return float({"no_square": (abs(rs) + abs(rp)) / 2, "rs_plus_rp": (rs + rp) / 2, "rs_minus_rp": (rs - rp) / 2,
                  "rs_only": rs * rs, "rp_only": rp * rp, "sum": rs * rs + rp * rp}.get(variant, (rs * rs + rp * rp) / 2))


def schlick_mistake(cos_i, n1, n2, variant):
    """Schlick with one typical mistake: ``"cos_not_complemented"`` (cos^5), ``"cos_t_eta_inverted"``
    (the transmitted cosine with n2 / n1, 1 where that has none), ``"incident_tir"`` (the incident
    cosine, 1 under total internal reflection), ``"power_four"``, ``"r0_not_squared"`` (|n1 - n2| /
    (n1 + n2)), ``"r0_signed"`` ((n1 - n2) / (n1 + n2)), ``"r0_times"`` (r0 + r0 (1 - c)^5),
    ``"transmitted_always"`` (the transmitted cosine entering glass too)."""
    ci, n1, n2 = _m(cos_i), _m(n1), _m(n2)
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    if variant == "r0_not_squared":
        r0 = abs(n1 - n2) / (n1 + n2)
    elif variant == "r0_signed":
        r0 = (n1 - n2) / (n1 + n2)
    eta = n2 / n1 if variant == "cos_t_eta_inverted" else n1 / n2
    s2 = eta * eta * (ci * ci if variant == "sin_is_cos" else 1 - ci * ci)
    if variant == "no_tir" and s2 > 1:
        return math.nan
    if s2 >= 1:
        return 1.0
    c = mp.sqrt(1 - s2) if n1 > n2 or variant == "transmitted_always" else ci
    if variant == "cos_t_no_sqrt" and n1 > n2:
        c = 1 - s2
    if variant == "incident_tir":
        c = ci
    x = c if variant == "cos_not_complemented" else 1 - c
    return float(r0 + (r0 if variant == "r0_times" else 1 - r0) * x ** (4 if variant == "power_four" else 5))

def fresnel(cos_i, n1, n2):
    ci, n1, n2 = _m(cos_i), _m(n1), _m(n2)
    s2 = (n1 / n2) ** 2 * (1 - ci * ci)
    if s2 >= 1:
        return 1.0, float(s2 - 1)
    ct = mp.sqrt(1 - s2)
    rs = ((n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)) ** 2
    rp = ((n1 * ct - n2 * ci) / (n1 * ct + n2 * ci)) ** 2
    return float((rs + rp) / 2), float(1 - s2)


def schlick(cos_i, n1, n2):
    ci, n1, n2 = _m(cos_i), _m(n1), _m(n2)
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    c = ci
    if n1 > n2:
        s2 = (n1 / n2) ** 2 * (1 - ci * ci)
        if s2 >= 1:
            return 1.0, float(s2 - 1)
        c = mp.sqrt(1 - s2)
        return float(r0 + (1 - r0) * (1 - c) ** 5), float(1 - s2)
    return float(r0 + (1 - r0) * (1 - c) ** 5), 1.0


def schlick_incident(cos_i, n1, n2):
    """Schlick with the incident cosine whatever the side (a typical mistake leaving glass)."""
    ci, n1, n2 = _m(cos_i), _m(n1), _m(n2)
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    return float(r0 + (1 - r0) * (1 - ci) ** 5)


# ---------------------------------------------------------------- boxes

def slab(o, d, bmin, bmax, t_min, t_max):
    """Exact slab test: (hit, t_enter, t_exit) with t_enter/t_exit the unclipped slab
    distances (+-inf when a ray parallel to a slab lies inside it), boundaries inclusive."""
    o, d, lo, hi = _v(o), _v(d), _v(bmin), _v(bmax)
    enter, exit_ = -mp.inf, mp.inf
    for i in range(3):
        if d[i] == 0:
            if not (lo[i] <= o[i] <= hi[i]):
                return False, INF, -INF
            continue
        a, b = (lo[i] - o[i]) / d[i], (hi[i] - o[i]) / d[i]
        enter, exit_ = max(enter, min(a, b)), min(exit_, max(a, b))
    hit = max(enter, _m(t_min)) <= min(exit_, _m(t_max) if t_max != INF else mp.inf)
    return bool(hit), float(enter), float(exit_)


def inverse(x: float, dtype) -> float:
    """Correctly rounded 1/x in ``dtype``, signed infinity for a signed zero."""
    if x == 0:
        return float(np.copysign(np.inf, x))
    return float(np.asarray(float(1 / _m(x)), dtype=np.float64).astype(dtype))


# ---------------------------------------------------------------- BVH helpers (data only)

def median_bvh(prim_min, prim_max, leaf_size=4):
    """A plain median-split BVH in the course's flat layout; the yardstick for traversal
    counts when nothing better is available."""
    pmin, pmax = np.asarray(prim_min, float), np.asarray(prim_max, float)
    cent = (pmin + pmax) / 2
    nodes = []  # [bmin, bmax, left, first, count]
    order: list[int] = []

    def build(idx, slot):
        nodes[slot] = [pmin[idx].min(0), pmax[idx].max(0), -1, 0, 0]
        span = np.ptp(cent[idx], axis=0) if len(idx) else np.zeros(3)
        if len(idx) <= leaf_size or span.max() == 0:
            nodes[slot][3:] = [len(order), len(idx)]
            order.extend(int(i) for i in idx)
            return
        ax = int(np.argmax(span))
        idx = idx[np.argsort(cent[idx, ax], kind="stable")]
        half = len(idx) // 2
        left = len(nodes)
        nodes.extend([None, None])
        nodes[slot][2] = left
        build(idx[:half], left)
        build(idx[half:], left + 1)

    nodes.append(None)
    if len(pmin) == 0:
        nodes[0] = [np.zeros(3), np.zeros(3), -1, 0, 0]
    else:
        build(np.arange(len(pmin)), 0)
    return {
        "bounds_min": np.array([n[0] for n in nodes], float),
        "bounds_max": np.array([n[1] for n in nodes], float),
        "left": np.array([n[2] for n in nodes], np.int32),
        "first": np.array([n[3] for n in nodes], np.int32),
        "count": np.array([n[4] for n in nodes], np.int32),
        "order": np.array(order, np.int64),
    }


def _box_enter(o, inv, lo, hi, t_max):
    """Entry distance (clipped at 0) of a ray into a box, or None; plain floats, NaN-safe."""
    a, b = 0.0, math.inf
    for i in range(3):
        if inv[i] == math.inf or inv[i] == -math.inf:
            if not (lo[i] <= o[i] <= hi[i]):
                return None
            continue
        t0, t1 = (lo[i] - o[i]) * inv[i], (hi[i] - o[i]) * inv[i]
        if t0 > t1:
            t0, t1 = t1, t0
        a, b = max(a, t0), min(b, t1)
    return a if a <= b * (1 + 1e-12) and a < t_max else None


def _as_lists(bvh):
    return np.asarray(bvh["bounds_min"], float).tolist(), np.asarray(bvh["bounds_max"], float).tolist()


def traverse(bvh: dict, o, d, intersect_one, any_hit=False, t_max=math.inf):
    """Ordered traversal of one ray (near child first, prune by the current t, which starts
    at ``t_max``). Returns (t, prim, nodes_visited, prims_tested)."""
    o = [float(x) for x in o]
    inv = [math.copysign(math.inf, x) if x == 0 else 1.0 / x for x in map(float, d)]
    lo, hi = _as_lists(bvh)
    left, first, count, order = (bvh[k].tolist() for k in ("left", "first", "count", "order"))
    t_best, prim, nodes, tested = float(t_max), -1, 0, 0
    stack = [0] if len(order) else []
    while stack:
        k = stack.pop()
        nodes += 1
        if _box_enter(o, inv, lo[k], hi[k], t_best) is None:
            continue
        if count[k] > 0:
            for p in order[first[k]:first[k] + count[k]]:
                tested += 1
                t = intersect_one(int(p))
                if t < t_best:
                    t_best, prim = t, int(p)
                    if any_hit:
                        return t_best, prim, nodes, tested
            continue
        c = [int(left[k]), int(left[k]) + 1]
        ent = [_box_enter(o, inv, lo[j], hi[j], t_best) for j in c]
        ent = [np.inf if e is None else e for e in ent]
        near, far = (c[0], c[1]) if ent[0] <= ent[1] else (c[1], c[0])
        stack.extend([far, near])
    return t_best, prim, nodes, tested


def _box_range(o, inv, lo, hi, t0, t1):
    """Entry distance of a ray into a box within [t0, t1], or None; plain floats, NaN-safe."""
    a, b = t0, t1
    for i in range(3):
        if inv[i] == math.inf or inv[i] == -math.inf:
            if not (lo[i] <= o[i] <= hi[i]):
                return None
            continue
        s0, s1 = (lo[i] - o[i]) * inv[i], (hi[i] - o[i]) * inv[i]
        a, b = max(a, min(s0, s1)), min(b, max(s0, s1))
    return a if a <= b * (1 + 1e-12) else None


def _slab_enter(o, inv, lo, hi):
    """The unclipped entry t of a slab test (NaN from 0 * inf ignored), hit or not."""
    e = -math.inf
    for i in range(3):
        s0, s1 = (lo[i] - o[i]) * inv[i], (hi[i] - o[i]) * inv[i]
        near = s1 if math.copysign(1.0, inv[i]) < 0 else s0
        e = e if near != near else max(e, near)
    return e


def walk(bvh: dict, o, d, hits, t_min=0.0, t_max=math.inf, prune=True, ordered=True, near_only=False,
         first_prim_only=False, stop=None, raw_order=False, accept_min=None):
    """A BVH walk of one ray with typical traversal mistakes as switches (boxes tested in
    [t_min, best t], or [t_min, t_max] without ``prune``; children left first without
    ``ordered``; only the nearer child with ``near_only``; only a leaf's first primitive).
    ``raw_order``: the nearer child by its unclipped slab entry; ``accept_min``: hits counted from
    there, not from t_min. ``hits(p)`` is primitive p's t. ``stop``: None (the nearest hit), ``"hit"`` (the first
    primitive hit), ``"leaf_hit"`` (the first leaf with a hit), ``"leaf"`` (the first leaf whose
    box is hit, whatever its primitives give), ``"leaf_box"`` (that leaf's box taken for a hit: t = 0).
    Returns (t, prim, nodes_visited, prims_tested)."""
    o = [float(x) for x in o]
    inv = [math.copysign(math.inf, x) if x == 0 else 1.0 / x for x in map(float, d)]
    lo, hi = _as_lists(bvh)
    left, first, count, order = (np.asarray(bvh[k]).tolist() for k in ("left", "first", "count", "order"))
    t_best, prim, nodes, tested = float(t_max), -1, 0, 0
    stack = [0] if len(order) else []
    while stack:
        k = stack.pop()
        nodes += 1
        limit = t_best if prune else float(t_max)
        if _box_range(o, inv, lo[k], hi[k], t_min, limit) is None:
            continue
        if count[k] > 0 or left[k] < 0:
            if stop == "leaf_box":
                return 0.0, -1, nodes, tested
            ps = order[first[k]:first[k] + count[k]]
            for p in ps[:1] if first_prim_only else ps:
                tested += 1
                t = hits(int(p))
                if (t_min if accept_min is None else accept_min) < t < t_best:
                    t_best, prim = t, int(p)
                    if stop == "hit":
                        return t_best, prim, nodes, tested
            if stop == "leaf" or (stop == "leaf_hit" and prim >= 0):
                return t_best, prim, nodes, tested
            continue
        c = [int(left[k]), int(left[k]) + 1]
        if ordered and raw_order:  # nearer by the slab entry, whether the box is hit or not
            ent = [_slab_enter(o, inv, lo[j], hi[j]) for j in c]
            c = c if ent[0] <= ent[1] else c[::-1]
        elif ordered:
            ent = [_box_range(o, inv, lo[j], hi[j], t_min, limit) for j in c]
            ent = [math.inf if e is None else e for e in ent]
            c = c if ent[0] <= ent[1] else c[::-1]
        stack.extend([c[0]] if near_only else [c[1], c[0]])
    return t_best, prim, nodes, tested


def refract_normalising(d, n, eta, raw=False, unit_result=True):
    """(direction, tir) of refraction for a ``d`` and ``n`` that need not be unit length:
    normalised first (the exercise's spec), or with ``raw`` the formula on them as given (a
    typical mistake; ``unit_result``: its result divided by its length, as some learners do)."""
    du, nu, eta = _v(d), _v(n), _m(eta)
    if raw is not True:  # raw "d" / "n": only that one left as given
        du, nu = (du if raw == "d" else _unit(du)), (nu if raw == "n" else _unit(nu))
    cos_i = -_dot(du, nu)
    k = 1 - eta * eta * (1 - cos_i * cos_i)
    if k < 0:
        kk = 2 * _dot(du, nu)
        return _f([du[i] - kk * nu[i] for i in range(3)]), True
    t = [eta * du[i] + (eta * cos_i - mp.sqrt(k)) * nu[i] for i in range(3)]
    return _f(_unit(t) if unit_result else t), False
