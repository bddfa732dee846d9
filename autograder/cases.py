"""Intersection cases of every exercise, with expected values from :mod:`autograder.truth`.

A case is a plain dict::

    {"exercise": "intersect_sphere", "name": "tangent ray", "args": [...], "kwargs": {...},
     "expect": [field, ...], "hint": "...", "weight": 1, "repeat": False}

and a field (one per returned value, in order) is one of

    {"field": "t", "kind": "close", "value": arr, "rtol": .., "atol": .., "either": mask,
     "where": "t", "any_of": [arr, ...]}   # inf must match inf; either: a miss is also fine
    {"field": "tir", "kind": "equal", "value": arr, "either": mask}
    {"field": "bvh", "kind": "prop", "check": "bvh_valid", "params": {...}}
    {"field": "stats", "kind": "ignore"}

A close or equal field may also name typical mistakes, so a wrong answer is told *which*
mistake it looks like (see :func:`autograder.compare.diagnose_close`)::

    "mistakes": [{"value": arr, "says": "you returned the farther of the two roots; ..."}],
    "negated": "...", "unnormalised": "...", "swapped": "..."   # words for the generic signatures

``value`` is what the mistaken code returns for this case (the whole answer: it is named only
when the learner's answer equals it wherever the field is compared, and only where it is told
apart from the expected answer, constant answers and the other mistakes); only public messages
are shown.

A field with ``"decisive": True`` (t, hit) gates its case: when it is wrong the case scores 0
whatever else is right. Which values are compared (``where``) follows from the expected values
alone. Every edge case carries control rays, one hit and one miss, so no constant answer
passes a case; hidden cases repeat the edge cases moved by an :func:`exact_transform`, so they
keep their edge property but never a public case's arguments.

Special arguments are built where the function runs: ``{"__camera__": {...}}`` (a
``Camera``), ``{"__bvh__": {...}}`` (a ``BVH``), ``{"__tri_intersector__": {"v0", "v1",
"v2"}}`` (a pair intersector over triangles), ``{"__dtype__": "float32"}``.

``python -m autograder.cases build`` writes the public cases to ``assets/cases/NN_name.json``;
hidden cases come from :func:`hidden_cases` with the instructor's seed, at grading time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from functools import lru_cache

import numpy as np

from . import compare, truth
from .codec import decode, encode
from .config import CASES_DIR, CHAPTERS, EXERCISES, LIMITS, PUBLIC_SEED
from .public import case_file, stored_cases  # noqa: F401  (C.case_file: grade.py and the tests use it)

F64, F32 = np.float64, np.float32
INF = np.inf


# ---------------------------------------------------------------- helpers

def _case(ex, name, args, expect, hint, kwargs=None, weight=1.0, repeat=False):
    return {"exercise": ex, "name": name, "args": list(args), "kwargs": kwargs or {},
            "expect": expect, "hint": hint, "weight": weight, "repeat": repeat}


def _named(f, mistakes, says):
    """Attach typical mistakes (``[(value, says)]``) and the words for generic signatures.

    A mistake is named only where its answer tells it apart: not when it equals the expected
    answer, a constant answer (all misses, all zeros) or another mistake's answer."""
    if mistakes:
        exp = np.asarray(f["value"])
        same = lambda a, b: np.shape(a) == np.shape(b) and np.array_equal(np.asarray(a, F64), np.asarray(b, F64), equal_nan=True)
        consts = [exp, np.full(exp.shape, INF), np.zeros(exp.shape), np.full(exp.shape, -1.0)]
        if exp.dtype.kind == "b":
            consts += [~exp, np.ones(exp.shape)]  # what an inverted test or a constant answer gives
        # (value, says, extra): extra {"constant": True} keeps a mistake that is itself a constant
        # answer (origins all zero); {"given": {"field", "value", "rtol", "atol"}} names it only
        # when that other field of the answer is this (see compare.check_equal)
        extra = lambda m: m[2] if len(m) > 2 else {}
        mistakes = [(m[0], m[1], {k: v for k, v in extra(m).items() if k != "constant"}) for m in mistakes
                    if (extra(m).get("constant") or not any(same(m[0], c) for c in consts)) and not same(m[0], exp)
                    and not any(same(m[0], w[0]) and m[1] != w[1] for w in mistakes)]
        f["mistakes"] = [{"value": np.asarray(v, F64 if f["kind"] == "close" else None), "says": t, **x} for v, t, x in mistakes]
    f.update({k: v for k, v in says.items() if v})
    return f


def close(field, value, rtol=1e-5, atol=1e-6, either=None, where=None, any_of=None, dtype=None,
          mistakes=None, decisive=False, **says):
    f = {"field": field, "kind": "close", "value": np.asarray(value, F64), "rtol": rtol, "atol": atol}
    _named(f, mistakes, says)
    if decisive:
        f["decisive"] = True
    if either is not None and np.any(either):
        f["either"] = np.asarray(either, bool)
    if where:
        f["where"] = where
    if any_of:
        f["any_of"] = [np.asarray(a, F64) for a in any_of]
    if dtype:
        f["dtype"] = dtype
    return f


def equal(field, value, either=None, mistakes=None, decisive=False, **says):
    f = {"field": field, "kind": "equal", "value": np.asarray(value)}
    _named(f, mistakes, says)
    if decisive:
        f["decisive"] = True
    if either is not None and np.any(either):
        f["either"] = np.asarray(either, bool)
    return f


def prop(field, check, decisive=False, **params):
    f = {"field": field, "kind": "prop", "check": check, "params": params}
    if decisive:
        f["decisive"] = True
    return f


def ignore(field, shape=None):
    """A field not compared; with ``shape`` it must still be an array of that shape (no credit)."""
    f = {"field": field, "kind": "ignore"}
    if shape is not None:
        f["shape"] = list(shape)
    return f


# Case inputs must be bit-identical on every CPU: numpy's reductions (sum, norm, einsum, @) and
# transcendental functions take SIMD- and BLAS-dependent paths, so they are never used on case
# data. Draws are rounded to dyadic numbers (exact, machine-independent), derived values use
# correctly rounded elementwise operations only (+ - * / sqrt on columns), and anything
# transcendental comes from mpmath (:mod:`autograder.truth`).
DYADIC_BITS = 40


def dyadic(x, bits=DYADIC_BITS):
    """``x`` rounded to ``bits`` significant bits (frexp, round, ldexp: all exact)."""
    m, e = np.frexp(np.asarray(x, F64))
    out = np.ldexp(np.round(np.ldexp(m, bits)), e - bits)
    return out if np.ndim(x) else float(out)


class Draws:
    """A seeded generator whose float draws are :func:`dyadic`: the same numbers whatever libm
    or SIMD path produced the underlying variates."""

    def __init__(self, rng: np.random.Generator):
        self._rng = rng

    def __getattr__(self, name):
        return getattr(self._rng, name)

    def normal(self, *a, **k):
        return dyadic(self._rng.normal(*a, **k))

    def uniform(self, *a, **k):
        return dyadic(self._rng.uniform(*a, **k))

    def random(self, *a, **k):
        return dyadic(self._rng.random(*a, **k))

    def dirichlet(self, *a, **k):
        return dyadic(self._rng.dirichlet(*a, **k))


def dot3(a, b):
    """Dot product over the last axis (length 3) in a fixed order of elementwise operations."""
    a, b = np.asarray(a, F64), np.asarray(b, F64)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def normalised(v):
    v = np.asarray(v, F64)
    return v / np.sqrt(dot3(v, v))[..., None]


def unit(rng, n):
    return normalised(rng.normal(size=(n, 3)))


IDENTITY = (np.arange(3), np.ones(3), 1.0, np.zeros(3))


def exact_transform(rng, scales=(0.5, 1.0, 2.0, 4.0), offset=True):
    """A random axis permutation, sign flips, power-of-two scale and dyadic offset: applied to
    an edge case every input stays exact, so the case keeps its edge property (a ray through a
    vertex still goes through it) while its inputs differ from the public case's."""
    perm, sign = rng.permutation(3), rng.choice([-1.0, 1.0], 3)
    scale = float(rng.choice(scales))
    if np.all(perm == np.arange(3)) and np.all(sign > 0) and scale == 1:
        sign[0] = -1.0  # never the identity, whatever the offset
    return perm, sign, scale, rng.integers(-16, 17, 3) / 8 * offset


def t_point(p, T):
    perm, sign, scale, off = T
    return scale * (np.asarray(p, F64)[..., perm] * sign) + off


def t_dir(d, T):
    perm, sign, _, _ = T
    return np.asarray(d, F64)[..., perm] * sign


def pow2(rng, lo, hi):
    """A random power of two in [2**lo, 2**hi]: scales that keep every input exact."""
    return 2.0 ** int(rng.integers(lo, hi + 1))


def arr(x, dtype=F64):
    return np.asarray(x, dtype=dtype)


# ---------------------------------------------------------------- 01 rays

_GRID_SAYS = {
    "column_major": "the pixels are ordered column by column: order them row by row, x varying fastest "
                    "(pixel k is at x = k % W, y = k // W)",
    "bottom_up": "the rows are ordered from the bottom of the image up: row 0 is the top row (y grows downwards)",
    "corner": "the samples sit at the corners of their cells, not at the centres: add 0.5, pixel (x, y) has its "
              "centre at (x + 0.5, y + 0.5) and sub-grid point (i, j) is at (x + (i + 0.5)/n, y + (j + 0.5)/n)",
    "by_spp": "the sub-grid cells are 1/spp wide instead of 1/n: divide by n = sqrt(spp), (x + (i + 0.5)/n, ...)",
    "xy_swapped": "the two columns are swapped: each sample is (x, y), x (to the right) first and y (down) second",
    "sample_major": "the samples are ordered sample by sample over the image: order them pixel by pixel, a "
                    "pixel's spp samples one after another",
}


def _grid_mistakes(w, h, spp):
    """Grid samples as typical mistakes give them (see :data:`_GRID_SAYS`)."""
    n = int(round(spp ** 0.5))

    def grid(order="rows", at=0.5, cell=None, flip=False):
        cell = cell or n
        pix = [(x, y) for y in range(h) for x in range(w)] if order == "rows" else [(x, y) for x in range(w) for y in range(h)]
        return np.array([(x + (i + at) / cell, (h - 1 - y if flip else y) + (j + at) / cell)
                         for x, y in pix for j in range(n) for i in range(n)], F64)

    exp = grid()
    return [(grid(order="columns"), _GRID_SAYS["column_major"]), (grid(flip=True), _GRID_SAYS["bottom_up"]),
            (grid(at=0.0), _GRID_SAYS["corner"]), (grid(cell=spp), _GRID_SAYS["by_spp"]),
            (exp[:, ::-1].copy(), _GRID_SAYS["xy_swapped"]),
            (exp.reshape(h * w, spp, 2).transpose(1, 0, 2).reshape(-1, 2).copy(), _GRID_SAYS["sample_major"])]


def _pixel_samples(rng, public):
    ex = "pixel_samples"
    out = []
    sizes = [(4, 3, 1), (3, 2, 4), (2, 1, 9)] if public else [
        (int(rng.integers(5, 8)), int(rng.integers(2, 6)), spp) for spp in (1, int(rng.choice([4, 9])))]  # wider than public
    for w, h, spp in sizes:
        exp = truth.pixel_centre_grid(w, h, spp)
        mis = _grid_mistakes(w, h, spp) if public else []
        if spp > 1:  # named only where its pixels' sets tell it apart from the answer and the other mistakes
            same = lambda a, b: compare.same_pixel_sets(a, b, spp)
            mis = [(v, t) for v, t in mis if not same(v, exp) and not any(same(v, w) and t != u for w, u in mis)]
        f = (close("samples", exp, 0, 1e-9, mistakes=mis, dtype="float64",
                   dtype_says="the samples are one float64 array: build them in float64 (np.arange(...) + offsets)")
             if spp == 1 else
             prop("samples", "per_pixel_set", value=exp, spp=spp,
                  mistakes=[{"value": v, "says": t} for v, t in mis]))
        out.append(_case(ex, f"grid {w}x{h}, spp={spp}", [w, h, spp, "grid"], [f],
                         "Pixel (x, y) has its centre at (x + 0.5, y + 0.5); rows top to bottom, "
                         "x varies fastest, and a pixel's spp samples sit on an n x n sub-grid."))
    for w, h, spp, pattern in ([(3, 2, 4, "jittered"), (2, 2, 3, "random")] if public else
                               [(int(rng.integers(2, 6)), 3, 4, "jittered"), (3, int(rng.integers(2, 5)), 5, "random")]):
        seed = int(rng.integers(0, 1000)) + (0 if public else 1000)  # hidden seeds differ from public ones
        out.append(_case(ex, f"{pattern} {w}x{h}, spp={spp}, seed={seed}", [w, h, spp, pattern, seed],
                         [prop("samples", "samples_" + pattern, width=w, height=h, spp=spp)],
                         "jittered: one sample in each cell of the n x n sub-grid of its pixel; random: "
                         "uniform over the pixel; both seeded so the same call gives the same samples.",
                         repeat=True))
    return out


def _camera(pos, fwd, right, up, thf, aspect=None):
    f = normalised(fwd)
    return {"position": list(map(float, pos)), "forward": f.tolist(), "right": list(map(float, right)),
            "up": list(map(float, up)), "tan_half_fov": float(thf), "aspect": aspect}


_RAYS_SAYS = {
    "flip": "the image is upside down: pixel rows go top to bottom (y grows downwards, row 0 first), so "
            "s_y = (1 - 2y/H) tan(fov/2)",
    "no_aspect": "the image is stretched sideways: multiply s_x by the aspect ratio (camera.aspect, or W / H when "
                 "it is None)",
    "aspect_on_y": "the aspect ratio multiplies s_y instead of s_x: s_x = (2x/W - 1) tan(fov/2) aspect, "
                   "s_y = (1 - 2y/H) tan(fov/2)",
    "aspect_inverted": "the aspect ratio is H / W: it is width / height, W / H (when camera.aspect is None)",
    "full_fov": "the field of view is twice too wide: tan_half_fov is already the half-width of the screen at "
                "distance 1, s = (2x/W - 1) tan(fov/2), not 2 tan(fov/2)",
    "half_fov": "the field of view is half as wide as it should be: the screen spans [-tan(fov/2), tan(fov/2)], so "
                "s_x = (2x/W - 1) tan(fov/2) aspect, with the factor 2",
    "no_forward": "the rays lie in the screen plane: add the forward vector, normalize(s_x right + s_y up + forward)",
    "corners": "the rays go through the pixels' corners (integer x, y), not their centres (x + 0.5, y + 0.5), the "
               "positions pixel_samples gives",
    "mirror_x": "the image is mirrored left to right: x grows to the right, so s_x = (2x/W - 1) tan(fov/2) aspect",
    "origins": "every ray starts at the world origin: the rays start at the camera, origins = camera.position for each ray",
    "dtype": "return the requested dtype: cast origins and directions with .astype(dtype)",
    "one_per_pixel": "one ray per pixel came back, not spp per pixel: pass spp (and pattern and seed) on to "
                     "pixel_samples, each of its samples gives one ray",
    "aspect_ignored": "camera.aspect was not used: when it is set it is the aspect ratio (W / H only when "
                      "camera.aspect is None)",
}


def _primary_rays(rng, public):
    ex = "primary_rays"
    out = []
    cams = [("article camera, 4x3", _camera((0, 1, 1), (0, -0.1, -1), (1, 0, 0), (0, 1, 0), 1.0), 4, 3, "float64"),
            ("look-at camera, 5x2, aspect set", _camera((1, 2, 3), (-1, -2, -3),
                                                        normalised(np.cross((-1, -2, -3), (0, 1, 0))),
                                                        (0, 1, 0), 0.5, 2.0), 5, 2, "float64"),
            ("article camera, float32", _camera((0, 1, 1), (0, -0.1, -1), (1, 0, 0), (0, 1, 0), 1.0), 3, 3, "float32")]
    if not public:
        cams = []
        for i in range(2):
            f = unit(rng, 1)[0]
            r = normalised(np.cross(f, (0, 1, 0)))
            w, h = int(rng.integers(2, 7)), int(rng.integers(2, 6))
            # the second camera has its aspect set (never W / H): camera.aspect must be used
            aspect = None if i == 0 else float(w / h * rng.choice([0.5, 0.75, 1.5, 2.0]))
            cams.append((f"random camera {i}", _camera(rng.normal(size=3), f, r, np.cross(r, f),
                                                       float(rng.uniform(0.3, 1.5)), aspect),
                         w, h, ["float64", "float32"][i]))
    for name, cam, w, h, dt in cams:
        xy = truth.pixel_centre_grid(w, h, 1)
        ray = lambda c, f=lambda x, y: (x, y): np.array([truth.camera_direction(c, w, h, *f(x, y)) for x, y in xy])
        dirs = ray(cam)
        org = np.broadcast_to(cam["position"], dirs.shape)
        tol = 1e-6 if dt == "float64" else 2e-6
        aspect, th = cam["aspect"] or w / h, cam["tan_half_fov"]
        mis = [(ray(cam, lambda x, y: (x, h - y)), _RAYS_SAYS["flip"]),
               (ray({**cam, "aspect": 1.0}), _RAYS_SAYS["no_aspect"]),
               (ray({**cam, "tan_half_fov": th * aspect, "aspect": 1 / aspect}), _RAYS_SAYS["aspect_on_y"]),
               (ray({**cam, "tan_half_fov": 2 * th}), _RAYS_SAYS["full_fov"]),
               (ray({**cam, "tan_half_fov": th / 2}), _RAYS_SAYS["half_fov"]),
               (ray({**cam, "forward": [0.0, 0.0, 0.0]}), _RAYS_SAYS["no_forward"]),
               (ray(cam, lambda x, y: (x - 0.5, y - 0.5)), _RAYS_SAYS["corners"]),
               (ray(cam, lambda x, y: (w - x, y)), _RAYS_SAYS["mirror_x"])]
        if cam["aspect"] is None:
            mis.append((ray({**cam, "aspect": h / w}), _RAYS_SAYS["aspect_inverted"]))
        else:
            mis.append((ray({**cam, "aspect": w / h}), _RAYS_SAYS["aspect_ignored"]))
        out.append(_case(ex, name, [{"__camera__": cam}, w, h], [
            close("origins", org, 0, tol, dtype=dt, mistakes=[(np.zeros(org.shape), _RAYS_SAYS["origins"], {"constant": True})],
                  dtype_says=_RAYS_SAYS["dtype"]),
            close("directions", dirs, 0, tol, dtype=dt, decisive=True, mistakes=mis, dtype_says=_RAYS_SAYS["dtype"],
                  unnormalised="return normalize(s_x right + s_y up + forward)")],
            "s_x = (2x/W - 1) tan(fov/2) aspect, s_y = (1 - 2y/H) tan(fov/2) at pixel centres "
            "(x + 0.5, y + 0.5); direction = normalize(s_x right + s_y up + forward); "
            "y grows downwards; return the requested dtype.",
            kwargs={"dtype": {"__dtype__": dt}}))
    cam = cams[0][1]
    w, h, spp = 2, 2, 4
    xy = truth.pixel_centre_grid(w, h, spp)
    dirs = np.array([truth.camera_direction(cam, w, h, x, y) for x, y in xy])
    one = [{"shape": [w * h, 3], "says": _RAYS_SAYS["one_per_pixel"]}]
    out.append(_case(ex, "grid spp=4", [{"__camera__": cam}, w, h, spp, "grid"], [
        close("origins", np.broadcast_to(cam["position"], dirs.shape), 0, 1e-6, shape_says=one),
        prop("directions", "per_pixel_set", value=dirs, spp=spp, decisive=True)],
        "Each pixel's spp rays go through its n x n sub-grid points, ordered pixel by pixel."))
    # pattern (and seed) are passed on to pixel_samples: the rays go through jittered samples (the
    # learner's own pixel_samples may be graded with it, so a property, not the reference's draws)
    seed = 7 if public else int(rng.integers(1000, 2000))
    out.append(_case(ex, f"jittered spp=4, seed={seed}", [{"__camera__": cam}, w, h, spp, "jittered", seed], [
        close("origins", np.broadcast_to(cam["position"], (w * h * spp, 3)), 0, 1e-6, shape_says=one),
        prop("directions", "rays_jittered", camera=cam, width=w, height=h, spp=spp, decisive=True)],
        "Pass spp, pattern and seed on to pixel_samples: the rays go through its samples, in its order.",
        repeat=True))
    return out


# ---------------------------------------------------------------- 02 spheres

def _sphere_batch(rng, n, scale=1.0, dtype=F64, t_min=1e-3):
    o, d, c, r, t = [], [], [], [], []
    while len(t) < n:
        oo = rng.normal(size=3) * scale
        rr = float(rng.uniform(0.2, 2.0)) * scale
        cc = oo + unit(rng, 1)[0] * rng.uniform(0.5, 8) * scale
        aim = cc + rng.normal(size=3) * rr * 0.9
        dd = (aim - oo) * rng.uniform(0.3, 3)
        if rng.random() < 0.2:
            dd = -dd
        vals = [arr(v, dtype) for v in (oo, dd, cc)]
        rr = dtype(rr)
        tt, margin = truth.sphere_hit(*vals, rr, t_min, INF)
        if margin < 1e-4 or np.isfinite(tt) != (len(t) % 2 == 0):
            continue  # near-ties are rejected; rows alternate hit, miss
        for lst, v in zip((o, d, c, r, t), (*vals, rr, tt)):
            lst.append(v)
    return [arr(o, dtype), arr(d, dtype), arr(c, dtype), arr(r, dtype)], arr(t)


SPHERE_EDGES = [
    # name, origin, direction, centre, radius, kwargs, expected t, either, hint
    ("head-on hit", (0, 0, 0), (0, 0, -1), (0, 0, -5), 1, {}, 4.0, False,
     ("The nearer root (-b - sqrt(D)) / 2a is the visible hit.",
      "The nearer root is the visible hit: the smaller of q/a and c/q, q = -(b' + sign(b') sqrt(b'^2 - a c)).")),
    ("clear miss", (0, 0, 0), (0, 0, -1), (0, 3, -5), 1, {}, INF, False,
     "D < 0 means no intersection: return inf."),
    ("tangent ray", (0, 0, 0), (0, 0, -1), (0, 1, -5), 1, {}, 5.0, False,
     "D = 0 (exactly, here) touches the sphere once: a hit (only D < 0 is a miss)."),
    ("origin inside (at the centre, and off it)", ((0, 0, -5), (0.3, 0, -4.5)), ((0, 0, -1), (0, 0, -1)), (0, 0, -5), 1, {},
     (1.0, None), False,
     "Inside the sphere the near root is negative: the hit is the far root (the exit)."),
    ("sphere behind the origin", (0, 0, 0), (0, 0, -1), (0, 0, 5), 1, {}, INF, False,
     "Both roots negative: the sphere is behind the ray, a miss."),
    ("unnormalised direction", (0, 0, 0), (0, 0, -2), (0, 0, -5), 1, {}, 2.0, False,
     "Keep a = d.d; t is in units of the direction's length."),
    ("starts on the surface", (0, 0, -4), (0, 0, -1), (0, 0, -5), 1, {}, 2.0, False,
     "A root at t = 0 is the surface the ray leaves: only roots with t > t_min count."),
    ("t_max before the sphere", (0, 0, 0), (0, 0, -1), (0, 0, -5), 1, {"t_max": 3.0}, INF, False,
     "Roots beyond t_max are misses."),
    ("oblique hit", (0.5, -0.25, 1), (0.1, 0.2, -1), (1, 1, -6), 1.5, {}, None, False,
     "Solve |o + t d - c|^2 = r^2 for the smallest t > t_min."),
    ("a root at t = 2^-11, default t_min", (0, 0, -4 + 2 ** -11), (0, 0, -1), (0, 0, -5), 1, {}, 2 + 2 ** -11, False,
     "t_min defaults to 1e-3: a root closer than that is the surface the ray starts on, not a hit."),
    ("near root exactly at t_min", (0, 0, -3.5), (0, 0, -1), (0, 0, -5), 1, {"t_min": 0.5}, 2.5, False,
     "t_min < t < t_max, both strict: a root exactly at t_min is not a hit (the far one is)."),
    ("near root exactly at t_max", (0, 0, 0), (0, 0, -1), (0, 0, -5), 1, {"t_max": 4.0}, INF, False,
     "t_min < t < t_max, both strict: a root exactly at t_max is not a hit."),
]
# the answer of every mistake that counts a root exactly at the limit (an inclusive test, or no test of
# that limit at all): the words must hold for all of them
_AT_LIMIT = {"t_min": "the root at t = t_min counted: only t > t_min is a hit (t_min, not 0), strictly",
             "t_max": "the root at t = t_max counted: only t < t_max is a hit, a root at or beyond t_max is a miss",
             "default": "a root closer than 1e-3 counted, but t_min defaults to 1e-3: only t > t_min is a hit "
                        "(t_min, not 0)"}

_FAR_ROOT = ("you returned the farther of the two roots; the nearest root ahead of t_min is ",
             "(-b - sqrt(D)) / 2a when it is > t_min (else the far root (-b + sqrt(D)) / 2a, the exit)",
             "the smaller of t0 = q/a and t1 = c/q, with q = -(b' + sign(b') sqrt(b'^2 - a c)), b' = oc.d, "
             "c = oc.oc - r^2, when it is > t_min (else the larger one, the exit); which of q/a and c/q is "
             "nearer depends on the sign of b', so take np.minimum / np.maximum of the pair")
_NEAR_ONLY = ("you returned a miss where the near root is not > t_min: a ray that starts inside (or on) the sphere "
              "hits the far root, the exit; fall back to the far root when the near one is behind t_min")


_SIGN_ZERO = ("you returned a miss where b' = oc.d is 0 (a ray from inside, through the point nearest the centre): "
              "np.sign(0) = 0 makes q = 0 there; take the sign with np.copysign(sqrt(D), b'), which is never 0")


def _sphere_mistakes(o, d, c, r, t_min, t_max, robust):
    """Wrong answers of two typical mistakes for broadcast rays and spheres: always the far
    root, and only the near root."""
    shape = np.broadcast_shapes(np.shape(o), np.shape(c))[:-1]
    ob, db, cb = (np.broadcast_to(x, shape + (3,)).reshape(-1, 3) for x in (o, d, c))
    rb = np.broadcast_to(r, shape).reshape(-1)
    tmax = np.broadcast_to(t_max, shape).reshape(-1)
    roots = np.array([truth.sphere_roots(ob[i], db[i], cb[i], rb[i]) for i in range(len(ob))]).reshape(-1, 2)
    inside = lambda t: np.where((t > t_min) & (t < tmax), t, INF).reshape(shape)
    out = [(inside(roots[:, 1]), _FAR_ROOT[0] + _FAR_ROOT[2 if robust else 1]), (inside(roots[:, 0]), _NEAR_ONLY)]
    flat = np.array([truth.sphere_hit(ob[i], db[i], cb[i], rb[i], t_min, tmax[i])[0] for i in range(len(ob))])
    b_zero = np.array([truth.sphere_half_b(ob[i], db[i], cb[i]) == 0 for i in range(len(ob))])
    if robust and b_zero.any():
        out.append((np.where(b_zero, INF, flat).reshape(shape), _SIGN_ZERO))
    for variant in _SPHERE_VARIANTS[robust]:
        out.append((np.array([truth.sphere_variant(ob[i], db[i], cb[i], rb[i], t_min, tmax[i], variant)
                              for i in range(len(ob))]).reshape(shape), _SPHERE_SAYS[variant]))
    return out


_SPHERE_SAYS = {
    "oc_reversed": "the roots have their signs flipped: oc = o - c (from the centre to the ray's origin); "
                   "with c - o the sign of b changes",
    "unit_a": "t is wrong for directions that are not unit length: keep a = d.d (the directions are not normalised)",
    "r_linear": "the radius is not squared: c = oc.oc - r^2",
    "r_times_two": "c = oc.oc - 2r: the radius must be squared, c = oc.oc - r^2 (r ** 2 or r * r, not r * 2)",
    "double": "every t is twice too large: the roots are (-b +- sqrt(b^2 - 4ac)) / 2a, with b = 2 oc.d",
    "half": "every t is half what it should be: with b' = oc.d the roots are (-b' +- sqrt(b'^2 - a c)) / a, not / 2a",
    "abs_near": "a root behind the ray counts as a hit: |t| turns a negative root positive; keep its sign, only "
                "t > t_min is a hit",
    "t_ge_0": "a root at or just after the ray's origin counts as a hit: only t > t_min is a hit (t_min, not 0)",
    "no_t_max": "a hit beyond t_max was returned: only roots with t < t_max are hits",
    "copysign_swapped": "np.copysign's arguments are swapped: np.copysign(sqrt(D), b') has the size of sqrt(D) and "
                        "the sign of b'; np.copysign(b', sqrt(D)) is |b'|",
    "perp_no_a": "the discriminant is missing its factor a: b'^2 - a c = a (r^2 - |perp|^2), right without a only "
                 "for unit directions",
    "c_r_linear": "t1 = c / q uses c = oc.oc - r: the radius must be squared, c = oc.oc - r^2",
}
_SPHERE_SAYS["no_disc_mask"] = ("a ray that misses (discriminant < 0) got a hit: np.sqrt(np.maximum(disc, 0)) is 0 "
                                 "there, so the roots are numbers; mask those rays, np.where(disc >= 0, t, inf)")
_SPHERE_SAYS["no_disc_mask_stable"] = _SPHERE_SAYS["no_disc_mask"]
_SPHERE_SAYS["abs_disc"] = ("a ray that misses (discriminant < 0) got a hit: the square root of |disc| (np.abs, or -disc) "
                            "makes roots for it; take np.sqrt(np.maximum(disc, 0)) and mask those rays, "
                            "np.where(disc >= 0, t, inf)")
_SPHERE_SAYS["abs_disc_stable"] = _SPHERE_SAYS["abs_disc"]
_TANGENT = ("the tangent ray (discriminant exactly 0) got a miss: D = 0 touches the sphere once and is a hit; only "
            "D < 0 is a miss (disc >= 0, not disc > 0)")
_SPHERE_SAYS["t_gt_0"] = _SPHERE_SAYS["t_ge_0"]
_SPHERE_SAYS["unit_a_perp"] = _SPHERE_SAYS["unit_a"]
_SPHERE_VARIANTS = {
    False: ("oc_reversed", "unit_a", "r_linear", "r_times_two", "double", "half", "abs_near", "t_ge_0", "t_gt_0", "no_t_max",
            "no_disc_mask", "abs_disc"),
    True: ("oc_reversed", "unit_a", "unit_a_perp", "perp_no_a", "c_r_linear", "copysign_swapped", "abs_near",
           "t_ge_0", "t_gt_0", "no_t_max", "no_disc_mask_stable", "abs_disc_stable"),
}


_NAIVE_DISC = ("b'^2 and a c cancel for this far, small sphere in float32 (the discriminant comes out 0): take it "
               "from the perpendicular distance, a (r^2 - |oc - (b'/a) d|^2)")


def _naive_disc_f32(o, d, c, r):
    """t with the discriminant b'^2 - a c in float32 (elementwise, correctly rounded: the same on any CPU)."""
    dot = lambda x, y: x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]
    oc = o - c
    a, b, cc = dot(d, d), dot(oc, d), dot(oc, oc) - r * r
    disc = b * b - a * cc
    q = -(b + np.copysign(np.sqrt(np.maximum(disc, F32(0))), b))
    near, far = np.minimum(q / a, cc / q), np.maximum(q / a, cc / q)
    t = np.where(near > 1e-3, near, np.where(far > 1e-3, far, INF))
    return np.where(disc >= 0, t, INF).astype(F64)


_SPHERE_DTYPE = ("float32 inputs give a float32 t: compute in the input dtype, without converting the inputs "
                 "(or the result) to float64")


def _spheres_common(ex, rng, public, robust):
    out = []
    for name, o, d, c, r, kw, t, either, hint in SPHERE_EDGES:
        # public as written; hidden moved by an exact transform (same edge, other inputs)
        # (a root below the default t_min stays below it: scales of at most 1)
        T = IDENTITY if public else exact_transform(rng, scales=(0.5, 1.0) if "default t_min" in name else (0.5, 1.0, 2.0, 4.0))
        os_, ds = (o, d) if isinstance(o[0], tuple) else ((o,), (d,))
        hint = hint[robust] if isinstance(hint, tuple) else hint
        # control rays, one hit and one miss: a constant answer never passes a case, and a
        # mistake's answer is not the same as "everything misses"
        rays = [*zip(os_, ds), (arr(c) + (0, 0, r + 1.5), (0, 0, -1)), (arr(c) + (0, r + 3, 2), (0, 0, -1))]
        k = len(rays)
        args = [t_point([x[0] for x in rays], T), t_dir([x[1] for x in rays], T), t_point([c] * k, T), arr([r * T[2]] * k)]
        kw = {key: v * T[2] for key, v in kw.items()}  # t_min, t_max: distances scale with the scene
        t_min, t_max = kw.get("t_min", 1e-3), kw.get("t_max", INF)
        ts = [truth.sphere_hit(*(a[i] for a in args), t_min, t_max)[0] for i in range(k)]
        assert np.isfinite(ts[-2]) and ts[-1] == INF
        mis = _sphere_mistakes(*args, t_min, t_max, robust)
        if "exactly at" in name:  # the root at the limit counted: what each such mistake returns
            lim = "t_min" if "t_min" in name else "t_max"
            mis = [(np.where(np.arange(k) == 0, kw[lim], ts), _AT_LIMIT[lim])]
        if name == "tangent ray":  # exactly tangent (exact inputs, exact transform): D = 0 is a hit
            assert np.isfinite(ts[0]), ts
            mis = mis + [(np.where(np.arange(k) == 0, INF, ts), _TANGENT)]
        if "default t_min" in name:  # the near root counted: t_min 0 (a default of 0, or t > 0)
            near = truth.sphere_hit(*(a[0] for a in args), 0.0, t_max)[0]
            mis = [(np.where(np.arange(k) == 0, near, ts), _AT_LIMIT["default"])]
        out.append(_case(ex, name, args, [close("t", ts, either=[either] * (k - 2) + [False] * 2, mistakes=mis)],
                         hint, kwargs=kw, weight=2 if public else 1))
    if public:
        args = [arr((0, 0, 0)), arr((0, 0, -1)), arr((0, 0, -5)), arr(1.0)]
        out.append(_case(ex, "one ray, shape (3,)", args, [close("t", 4.0, mistakes=_sphere_mistakes(*args, 1e-3, INF, robust))],
                         "Broadcast over leading axes: (3,) inputs give a scalar (shape ()) t."))
    if robust:
        # public as written; hidden moved by an axis permutation and sign flips (exact in float32)
        for _ in range(50):  # a transform under which the textbook discriminant is off by more than 3 rtol
            T = IDENTITY if public else exact_transform(rng, scales=(1.0,), offset=False)
            o, d, c, r = (arr(t_point([(0.8, 0, 0)], T), F32), arr(t_dir([(0, 0, -1)], T), F32),
                          arr(t_point([(0, 0, -1e4)], T), F32), arr([1.0], F32))
            t_far = truth.sphere_hit(o[0], d[0], c[0], r[0], 1e-3, INF)[0]
            if abs(_naive_disc_f32(o, d, c, r)[0] - t_far) > 3e-5 * t_far:
                break
        else:
            raise AssertionError("no transform keeps the far small sphere's cancellation")
        out.append(_case(ex, "far small sphere, float32", [o, d, c, r],
                         [close("t", [t_far], 1e-5, 1e-6, dtype="float32",
                                mistakes=[(_naive_disc_f32(o, d, c, r), _NAIVE_DISC)] if public else None,
                                dtype_says=_SPHERE_DTYPE)],
                         "b^2 and 4ac cancel for a far sphere: take the discriminant from the "
                         "perpendicular distance and use the stable root pair; compute in float32.",
                         weight=2 if public else 1))
    if public:
        # N rays x M spheres
        args, _ = _sphere_batch(rng, 4)
        o, d = args[0], args[1]
        cs, rs = args[2][:3], args[3][:3]
        t = np.array([[truth.sphere_hit(o[i], d[i], cs[j], rs[j], 1e-3, INF)[0] for j in range(3)] for i in range(4)])
        args = [o[:, None], d[:, None], cs[None], rs[None]]
        out.append(_case(ex, "4 rays x 3 spheres (broadcast)", args,
                         [close("t", t, mistakes=_sphere_mistakes(*args, 1e-3, INF, robust))],
                         "Use broadcasting only ((N,1,3) against (1,M,3)); no Python loops."))
    batches = [(1.0, F64), (1.0, F32)] if public else [(pow2(rng, -6, 10), [F64, F32][i % 2]) for i in range(LIMITS.hidden_cases)]
    for scale, dt in batches:
        args, t = _sphere_batch(rng, 24, scale, dt)
        rtol = 1e-4 if dt == F32 else 1e-5
        out.append(_case(ex, f"random rays, scale {scale:.3g}, {np.dtype(dt).name}", args,
                         [close("t", t, rtol, 1e-6 * scale, mistakes=_sphere_mistakes(*args, 1e-3, INF, robust),
                                dtype=np.dtype(dt).name if dt == F32 else None, dtype_says=_SPHERE_DTYPE)],
                         "Random rays and spheres; the nearest root in (t_min, t_max), inf on a miss; "
                         "float32 inputs give a float32 t."))
    return out


def _intersect_sphere_naive(rng, public):
    return _spheres_common("intersect_sphere_naive", rng, public, robust=False)


def _intersect_sphere(rng, public):
    return _spheres_common("intersect_sphere", rng, public, robust=True)


_NEAREST_SAYS = {
    "first": "that is the first sphere in index order that the ray hits, not the nearest one: take the "
             "smallest t over all spheres (np.min / np.argmin along the sphere axis)",
    "last": "that is the last sphere in index order that the ray hits, not the nearest one: keep a hit only when it "
            "is nearer than the best so far (t < best)",
    "farthest": "that is the farthest sphere the ray hits, not the nearest: take the smallest t (np.min / np.argmin)",
    "no_t_max": "hits beyond t_max are kept: t_max[i] is ray i's limit (or one for all rays): compare t[i, :] "
                "with it (t_max[:, None]) or pass it to intersect_sphere",
    "no_t_min": "a hit closer than t_min counts: pass t_min on to intersect_sphere (its default is not your t_min)",
    "over_rays": "every ray got the same t, the smallest over all rays and spheres: give rays and spheres their "
                 "own axes ((N, 1, 3) against (1, M, 3)) and take the minimum along the sphere axis only (axis=1)",
    "miss_zero": "a ray that hits nothing has index -1: np.argmin gives 0 where every t is inf, so set -1 where t is inf",
    "tmax_axis": "an array of one value per ray, shape (N,), met the (N, M) ray-sphere array: t_max here is one "
                 "per ray, give it the sphere axis too (t_max[:, None], or np.asarray(t_max)[..., None] passed on "
                 "to intersect_sphere)",
    "tmax_scalar": "t_max here is an array, one value per ray (shape (N,)), not one number: compare it elementwise, "
                   "with the sphere axis, t_max[:, None]",
    "axis0": "the nearest hit was taken over the rays (axis 0), one value per sphere: take np.min / np.argmin over "
             "the spheres, axis=1 (axis=-1), one value per ray",
    "zero_is_miss": "index 0 (the first sphere) is marked as a miss: mark misses by t = inf (np.isfinite(t)), not "
                    "by index > 0",
}


def _nearest_of(tt, pick):
    """(t, index) per ray of the hits ``tt`` (rays x spheres) by a rule: the nearest, or the
    first, last or farthest hit (what typical mistakes take); (inf, -1) where none."""
    n, m = tt.shape
    fin = np.isfinite(tt)
    if m == 0:
        return np.full(n, INF), np.full(n, -1)
    j = {"nearest": np.argmin(tt, axis=1), "first": np.argmax(fin, axis=1),
         "last": m - 1 - np.argmax(fin[:, ::-1], axis=1),
         "farthest": np.argmax(np.where(fin, tt, -1.0), axis=1)}[pick]
    t = tt[np.arange(n), j]
    return t, np.where(np.isfinite(t), j, -1)


def _nearest_sphere(rng, public):
    ex = "nearest_sphere"
    out = []
    hint = "For every ray, the smallest t over all spheres and that sphere's index; (inf, -1) on a miss."

    def mk(name, o, d, c, r, kw=None, weight=1.0, dtype=None):
        tm = (kw or {}).get("t_max", INF)
        tmax = np.broadcast_to(arr(tm), (len(o),))
        t_min = (kw or {}).get("t_min", 1e-3)
        hits = lambda t_min, limit: np.array([[truth.sphere_hit(o[i], d[i], c[j], r[j], t_min, limit(i, j))[0]
                                               for j in range(len(c))] for i in range(len(o))]).reshape(len(o), len(c))
        tt = hits(t_min, lambda i, j: tmax[i])
        t, idx = _nearest_of(tt, "nearest")
        tmis, imis = [], []
        for pick, tt_, key in [("first", tt, "first"), ("last", tt, "last"), ("farthest", tt, "farthest"),
                               ("nearest", hits(t_min, lambda i, j: INF), "no_t_max"),
                               ("nearest", hits(0.0, lambda i, j: tmax[i]), "no_t_min")] + (
                [("nearest", hits(t_min, lambda i, j: tmax[j]), "no_t_max")] if len(c) <= len(o) else []) + (
                [("nearest", hits(1e-3, lambda i, j: tmax[i]), "no_t_min")] if t_min > 1e-3 else []):
            tv, iv = _nearest_of(tt_, pick)
            tmis.append((tv, _NEAREST_SAYS[key]))
            imis.append((iv, _NEAREST_SAYS[key]))
        if len(c):
            tmis.append((np.full(len(o), tt.min()), _NEAREST_SAYS["over_rays"]))
        if len(c) == len(o):  # the reduction over the rays (axis 0) gives the right shape, wrong values
            t0 = tt.min(axis=0)
            tmis.append((t0, _NEAREST_SAYS["axis0"]))
            imis.append((np.where(np.isfinite(t0), np.argmin(tt, axis=0), -1), _NEAREST_SAYS["axis0"]))
        given = {"given": {"field": "t", "value": t, "rtol": 1e-5, "atol": 1e-6}}  # index mistakes with t right
        imis += [(np.where(np.isfinite(t), idx, 0), _NEAREST_SAYS["miss_zero"], given),
                 (np.where(idx == 0, -1, idx), _NEAREST_SAYS["zero_is_miss"], given)]
        case = _case(ex, name, [o, d, c, r], [close("t", t, mistakes=tmis, decisive=True, dtype=dtype, dtype_says=(
            "float32 rays and spheres give a float32 t: keep intersect_sphere's dtype (np.full(..., np.inf) and "
            "np.empty are float64 unless given dtype=t.dtype)") if dtype else None), equal("index", idx, mistakes=imis)],
                     hint, kwargs=kw, weight=weight)
        if len(c) != len(o):  # the reduction over the rays (axis 0): one value per sphere
            case["expect"][0]["shape_says"] = [{"shape": [len(c)], "says": _NEAREST_SAYS["axis0"]}]
        if np.ndim(tm) == 1:  # a per-ray t_max met the (N, M) hits without its own axis, or was taken for one number
            n, m = len(o), len(c)
            case["crash_says"] = [{"match": [f"shapes ({n},{m}) ({n},)", "t_max"], "says": _NEAREST_SAYS["tmax_axis"]},
                                  {"match": [f"shapes ({n},) ({n},{m})", "t_max"], "says": _NEAREST_SAYS["tmax_axis"]},
                                  {"match": ["converted to Python scalars", "t_max"], "says": _NEAREST_SAYS["tmax_scalar"]},
                                  {"match": ["truth value of an array", "t_max"], "says": _NEAREST_SAYS["tmax_scalar"]}]
        return case

    # the deterministic scenes, public as written and hidden moved by an exact transform
    T = IDENTITY if public else exact_transform(rng)
    place = lambda o, d, c, r, kw=None: (t_point(o, T), t_dir(d, T), t_point(c, T), arr(r) * T[2],
                                         {k: v * T[2] for k, v in (kw or {}).items()} or None)
    if True:
        c = arr([(0, 0, -5), (0, 0, -8), (0, 0.5, -3), (4, 0, -5)])
        r = arr([1, 2, 0.5, 1])
        o = arr([(0, 0, 0), (0, 0.5, 0), (4, 0, 0), (0, 5, 0), (0, 0, -5), (0, 0, 0), (4, 0, -3.9995), (0, 0.3, 0)])
        d = arr([(0, 0, -1), (0, 0, -1), (0, 0, -1), (0, 0, -1), (0, 0, -1), (0, 0, 1), (0, 0, -1), (0, 0, -1)])
        w = 1 if public else 0.5
        out.append(mk("overlapping spheres in a row", *place(o, d, c, r), weight=3 * w))
        out.append(mk("t_max per ray", *place(o, d, c, r, {"t_max": arr([4.5, 2.0, 10, 10, 0.5, 10, 10, 10])}), weight=2 * w))
        out.append(mk("every ray but one misses", *place(arr([(0, 0, 0), (0, 0, 0), (0, -0.25, 0)]),
                                                         arr([(0, 1, 0), (0, 0, 1), (0, 0, -1)]), c, r), weight=2 * w))
        out.append(mk("a single sphere", *place(o[:3], d[:3], c[:1], r[:1]), weight=w))
        # t_min passed on: hits closer than t_min = 0.5 (but farther than the default 1e-3) do not count
        out.append(mk("t_min = 0.5", *place(arr([(4, 0, -3.8), (0, -0.5, 0), (4, 0, -5.8)]), arr([(0, 0, -1)] * 3), c, r,
                                            {"t_min": 0.5}), weight=w))
    if not public:  # the chapter promises a ValueError for an unknown method (hidden: a public case's answer is a result)
        o, d = arr([(0, 0, 0), (0, 0.5, 0)]), arr([(0, 0, -1), (0, 0, -1)])
        bad = str(rng.choice(["fast", "stable", "textbook", "exact"]))
        out.append(_raises(_case(ex, "an unknown method", [o, d, arr([(0, 0, -5)]), arr([1.0])], [],
                                 "method='naive' uses intersect_sphere_naive, 'robust' intersect_sphere; anything else "
                                 "is a ValueError.", kwargs={"method": bad}, weight=0.5), "ValueError",
                           "the method was not checked: raise ValueError for a method other than 'robust' or 'naive'",
                           match=["method", bad]))
    for k in range(1 if public else LIMITS.hidden_cases):
        dt = F64 if k % 2 == 0 else F32
        args, _ = _sphere_batch(rng, 10, 1.0, dt)
        cs, rs = args[2], args[3]
        out.append(mk(f"random scene {k}, {np.dtype(dt).name}", args[0], args[1], cs, rs))
    return out


_SN_OFF = ("these points are only near their spheres (|p - c| is not exactly r, as for a computed hit point), so "
           "(p - c) / r is not unit length: normalise the result, normalize((p - c) / r)")


def _normals_field(exp, p, c, r, rtol=1e-5, atol=1e-6, dtype=None):
    dt = np.asarray(p).dtype
    p, c = np.broadcast_arrays(np.asarray(p, F64), np.asarray(c, F64))
    r = np.broadcast_to(np.asarray(r, F64), p.shape[:-1])[..., None]
    pc = p - c  # correctly rounded elementwise: the same on any CPU
    dtype = dtype or ("float32" if dt == F32 else None)  # float32 points give float32 normals
    return close("normals", exp, rtol, atol, dtype=dtype, dtype_says=_dtype_says("points") if dtype else None,
                 dtype_last=bool(dtype),
                 mistakes=[(pc / r, _SN_OFF),
                           (p / r, "the centre was not subtracted: the normal is (p - c) / r, not p / r"),
                           (truth.unit_rows(p), "the centre was not subtracted: the normal is (p - c) / r, not normalize(p)"),
                           ((p + c) / r, "the centre was added: the normal is (p - c) / r, not (p + c) / r"),
                           (truth.unit_rows(pc, axis=0), "each component was divided by the length of that column over "
                                                         "all points (axis 0): divide each p - c by its own length, r")],
                 negated="the normals point inward: the outward normal is (p - c) / r, not (c - p) / r",
                 unnormalised="divide by the radius once (|p - c| is about r) and normalise the result")


def _sphere_normals(rng, public):
    ex = "sphere_normals"
    out = []
    hint = "The outward unit normal is (p - c) / r: subtract the centre, divide by the radius."
    n = 12
    for k in range(2 if public else LIMITS.hidden_cases):
        dt = F64 if k % 2 == 0 else F32
        c = rng.normal(size=(n, 3)) * 3
        r = rng.uniform(0.3, 3, size=n)
        p = (c + unit(rng, n) * r[:, None]).astype(dt)
        c, r = c.astype(dt), r.astype(dt)
        exp = np.array([truth.sphere_normal(p[i], c[i], r[i]) for i in range(n)])
        out.append(_case(ex, f"points on {n} spheres, {np.dtype(dt).name}", [p, c, r],
                         [_normals_field(exp, p, c, r, 1e-5, 1e-5)], hint))
    # small spheres far from the origin, points rounded to float32: |p - c| / r is off by ~1e-3
    c = (rng.normal(size=(8, 3)) * 1024).astype(F32)
    r = np.array([pow2(rng, -6, -4) for _ in range(8)], F32)
    p = (c.astype(F64) + unit(rng, 8) * r[:, None].astype(F64)).astype(F32)
    pc = p.astype(F64) - c.astype(F64)  # exact: p and c are float32 of the same magnitude
    off = np.abs(np.sqrt(dot3(pc, pc)) / r.astype(F64) - 1)
    assert off.max() > 1e-4, off  # (p - c) / r is visibly not unit length
    out.append(_case(ex, "points near small far spheres, float32", [p, c, r],
                     [_normals_field(truth.unit_rows(pc), p, c, r, 1e-5, 1e-5)],
                     "A computed hit point is only close to its sphere: |p - c| is not exactly r, so normalise "
                     "(p - c) / r.", weight=2 if public else 1))
    if public:
        c = arr((1, 2, 3)); p = arr([(1, 2, 5), (1, 0, 3), (3, 2, 3)])
        out.append(_case(ex, "one sphere of radius 2, many points", [p, c, arr(2.0)],
                         [_normals_field([(0, 0, 1), (0, -1, 0), (1, 0, 0)], p, c, arr(2.0))],
                         hint + " Broadcast (3,) and () against (N, 3).", weight=2))
    return out


# ---------------------------------------------------------------- 03 triangles

def _tri_batch(rng, n, scale=1.0, dtype=F64, t_min=1e-3):
    rows = []
    while len(rows) < n:
        v = (rng.normal(size=(3, 3)) * scale).astype(dtype)
        o = (rng.normal(size=3) * 3 * scale).astype(dtype)
        w = rng.dirichlet([1, 1, 1]) * 1.4 - 0.2  # ~half inside
        v64 = v.astype(F64)
        aim = w[0] * v64[0] + w[1] * v64[1] + w[2] * v64[2]
        d = (aim - o).astype(dtype)
        if rng.random() < 0.15:
            d = -d
        t, u, vv, m = truth.triangle_hit(o, d, v[0], v[1], v[2], t_min, INF)
        if m < 1e-5 or np.isfinite(t) != (len(rows) % 2 == 0):
            continue  # near-ties are rejected; rows alternate hit, miss
        rows.append((o, d, v[0], v[1], v[2], t, u, vv))
    cols = list(zip(*rows))
    args = [arr(cols[i], dtype) for i in range(5)]
    return args, arr(cols[5]), arr(cols[6]), arr(cols[7])


_TRI_SAYS = {
    "abs_t": "a triangle behind the ray counts as a hit: |t| turns a negative t positive; keep its sign, only "
             "t > t_min is a hit",
    "no_t_max": "a hit beyond t_max was returned: only t < t_max is a hit",
    "t_gt_0": "a hit closer than t_min counts (the surface the ray starts on): only t > t_min is a hit (t_min, not 0)",
    "no_u_plus_v": "hits beyond the edge v1-v2 count: a hit also needs u + v <= 1",
    "front_only": "only one side of the triangle is hit: the test is two-sided, a hit from behind (the other sign of "
                  "det) counts too",
    "s_reversed": "s = v0 - o reverses u, v and t: s = o - v0 (from v0 to the ray's origin)",
    "wrong_edge": "u comes out as u + v: both edges start at v0, e1 = v1 - v0 and e2 = v2 - v0",
    "u_is_w": "that u is the weight of v0 (1 - u - v): u weighs v1 and v weighs v2 (hit = (1-u-v) v0 + u v1 + v v2)",
    "no_sz": "t is off by the factor d_z: scale the z components by S_z = 1 / d_z (t = S_z T / det)",
    "eps": "the small and thin triangles are missed: their det (and their area) is tiny but not zero, and an epsilon "
           "that large (on det, or on the area) deletes them; treat only |det| < 1e-7 (or det = 0) as parallel and "
           "only a zero cross product as degenerate",
}
_TRI_SAYS.update(t_ge_0=_TRI_SAYS["t_gt_0"], back_only=_TRI_SAYS["front_only"])
_TRI_SAYS["eps_arg"] = ("this small triangle (|det| = 5e-7) was hit although the call passes eps = 1e-6: rays with "
                        "|det| < eps (the eps argument, not a constant) are parallel, a miss")
_TRI_DEFAULT_T_MIN = {
    True: "the hit at t = 0.0005 was missed: intersect_triangle's t_min defaults to 0.0 (not 1e-3), any t > 0 counts",
    False: "a hit at t = 0.0005 counted, but intersect_triangle_mt's t_min defaults to 1e-3: only t > t_min is a hit "
           "(t_min, not 0)",
}
_TRI_VARIANTS = {False: ("abs_t", "no_t_max", "t_gt_0", "t_ge_0", "no_u_plus_v", "front_only", "back_only",
                         "s_reversed", "wrong_edge", "eps"),
                 True: ("abs_t", "no_t_max", "t_gt_0", "t_ge_0", "no_u_plus_v", "front_only", "back_only",
                        "u_is_w", "no_sz", "eps")}
_TRI_UV_NAN = {k: ("u and v must be numbers where there is no hit: a degenerate triangle has det = 0, so dividing by "
                "it gives NaN; a zero-area triangle is a miss, return u = v = 0 there") for k in ("u", "v")}


def _tri_mistakes(args, t_min, t_max, watertight):
    """(t, u, v) of each typical mistake (:data:`_TRI_VARIANTS`) for broadcast rays and triangles."""
    shape = np.broadcast_shapes(*(np.shape(a) for a in args))[:-1]
    flat = [np.broadcast_to(a, shape + (3,)).reshape(-1, 3) for a in args]
    tmax = np.broadcast_to(np.asarray(t_max, F64), shape).reshape(-1)  # t_max may be one per ray
    out = []
    for variant in _TRI_VARIANTS[watertight]:
        tuv = np.array([truth.triangle_variant(*(x[i] for x in flat), t_min, tmax[i], variant)
                        for i in range(len(flat[0]))]).reshape(shape + (3,))
        out.append((tuv[..., 0], tuv[..., 1], tuv[..., 2], _TRI_SAYS[variant]))
    return out


_TRI_DTYPE = "float32 inputs give float32 t, u and v: compute in the inputs' dtype (or cast the results back)"
_TRI_MISS_ZERO = "a miss returned t = 0: a miss is t = inf (and u = v = 0), np.where(hit, t, np.inf)"
_TRI_EDGE_STRICT = {False: "the ray through an edge (u = 0 exactly) missed: the tests are inclusive, u >= 0, v >= 0, "
                           "u + v <= 1 (a strict > or < loses the edges)",
                    True: "a watertight test needs inclusive edge tests: the ray through an edge (an edge function "
                          "exactly 0) missed; U, V, W all >= 0 or all <= 0 (a strict > or < loses the edges)"}
_TRI_RANGE_UNSCALED = ("t_min < t < t_max was tested on T before dividing by det (T = t det): compare T with t_min det "
                       "and t_max det (det made positive), or divide first")
_TRI_ZERO_UV = ("on a miss u = v = 0 as well as t = inf: mask u and v with the hit test too, np.where(hit, u, 0)")


def _tri_fields(t, u, v, either=None, rtol=1e-5, atol=1e-6, dtype=None, mistakes=()):
    dts = dict(dtype=dtype, dtype_says=_TRI_DTYPE if dtype else None)
    return [close("t", t, rtol, atol, either=either, decisive=True, mistakes=[(m[0], m[3]) for m in mistakes],
                  miss_zero=_TRI_MISS_ZERO, **dts),
            close("u", u, 1e-4, 1e-5, where="t", mistakes=[(m[1], m[3]) for m in mistakes],
                  swapped="u and v are swapped: u is the weight of v1 and v the weight of v2 "
                          "(hit = (1-u-v) v0 + u v1 + v v2)", zero_on_miss=_TRI_ZERO_UV, **dts),
            close("v", v, 1e-4, 1e-5, where="t", mistakes=[(m[2], m[3]) for m in mistakes], zero_on_miss=_TRI_ZERO_UV, **dts)]


_ROUNDED_ZERO = ("a watertight test needs, in float32, the float64 fallback where an edge function is exactly 0: this "
                 "ray passes just outside an edge (by about 1e-8 of the triangle), but that edge function rounds to 0 "
                 "in float32, so recompute it in float64 (the product of two float32 numbers is exact there)")
# a float32 triangle (ray along -z from the origin) whose edge function U rounds to exactly 0 in
# float32 while the exact one has the other sign than V and W: a miss, by ~1e-8 in barycentrics
_ROUNDED_ZERO_TRI = [(-1.8662109375, 3.5517578125, -5.0), (1.77587890625, 0.93310546875, -5.0),
                     (-5.32763671875, -2.799316167831421, -5.0)]


def _edges_f32(o, d, v0, v1, v2):
    """U, V, W of the watertight test for one pair, in float32 as the chapter writes them (elementwise)."""
    o, d, v0, v1, v2 = (np.asarray(x, F32) for x in (o, d, v0, v1, v2))
    kz = int(np.argmax(np.abs(d)))
    kx, ky = (kz + 1) % 3, (kz + 2) % 3
    if d[kz] < 0:
        kx, ky = ky, kx
    sx, sy = d[kx] / d[kz], d[ky] / d[kz]
    (ax, ay), (bx, by), (cx, cy) = ((r[kx] - sx * r[kz], r[ky] - sy * r[kz]) for r in (v - o for v in (v0, v1, v2)))
    return cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax


def _rounded_zero_case(ex, rng, public):
    rays = [((0, 0, 0), (0, 0, -1)), ((0.2, 0.3, -2), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))]
    tris = [_ROUNDED_ZERO_TRI, TRI, TRI]
    for _ in range(50):  # the property: exactly a miss, yet one edge function is 0 in float32, the others agree in sign
        T = IDENTITY if public else exact_transform(rng, scales=(0.5, 1.0, 2.0), offset=False)
        o, d = arr(t_point([r[0] for r in rays], T), F32), arr(t_dir([r[1] for r in rays], T), F32)
        v0, v1, v2 = (arr(t_point([tr[j] for tr in tris], T), F32) for j in range(3))
        tuv = np.array([truth.triangle_hit(o[i], d[i], v0[i], v1[i], v2[i], 0.0, INF)[:3] for i in range(3)])
        tuv[np.isinf(tuv[:, 0]), 1:] = 0
        e = [float(x) for x in _edges_f32(o[0], d[0], v0[0], v1[0], v2[0])]
        if np.isinf(tuv[0, 0]) and min(abs(x) for x in e) == 0 and (min(e) >= 0 or max(e) <= 0) and any(e):
            break
    else:
        raise AssertionError("no transform keeps the rounded zero")
    rel = v0[0].astype(F64) - o[0]
    t_plane = dot3(rel, d[0]) / dot3(d[0], d[0])  # exact: the triangle lies in a plane across d
    mis = [(arr([t_plane, tuv[1, 0], INF]), tuv[:, 1], tuv[:, 2], _ROUNDED_ZERO)] if public else ()
    return _case(ex, "a rounded zero edge function, float32", [o, d, v0, v1, v2],
                 _tri_fields(tuv[:, 0], tuv[:, 1], tuv[:, 2], dtype="float32", mistakes=mis),
                 "In float32 an edge function can round to exactly 0 while its exact sign says miss: recompute "
                 "those in float64 before the sign test.", weight=2 if public else 1)


TRI = arr([(0, 0, -5), (1, 0, -5), (0, 1, -5)])
TRI_EDGES = [
    ("hit inside", (0.25, 0.25, 0), (0, 0, -1), {}, (5, 0.25, 0.25), False,
     "t, u, v from Cramer's rule / Moller-Trumbore; the hit is (1-u-v) v0 + u v1 + v v2."),
    ("barycentric order", (0.6, 0.1, 0), (0, 0, -1), {}, (5, 0.6, 0.1), False,
     "u is the weight of v1 and v the weight of v2 (hit = (1-u-v) v0 + u v1 + v v2)."),
    ("outside the edge v1-v2", (0.8, 0.8, 0), (0, 0, -1), {}, (INF, 0, 0), False,
     "A hit needs u >= 0, v >= 0 and u + v <= 1."),
    ("parallel ray", (0.2, 0.2, -4), (1, 0, 0), {}, (INF, 0, 0), False,
     "det = 0 (ray parallel to the plane) is a miss; do not divide by zero."),
    ("triangle behind the origin", (0.25, 0.25, 0), (0, 0, 1), {}, (INF, 0, 0), False,
     "A negative t is behind the ray: a miss."),
    ("back face", (0.25, 0.25, -10), (0, 0, 1), {}, (5, 0.25, 0.25), False,
     "The test is two-sided: a negative det is a valid hit from behind."),
    ("through a vertex", (0, 0, 0), (0, 0, -1), {}, (5, 0, 0), True,
     "Rays through a vertex or an edge may hit (a miss is accepted)."),
    ("origin on the triangle", (0.25, 0.25, -5), (0, 0, -1), {"t_min": 1e-4}, (INF, 0, 0), False,
     "A hit at t = 0 is the surface the ray starts on: only t > t_min counts."),
    ("starts just off the triangle (t < t_min)", (0.25, 0.25, -4.9995), (0, 0, -1), {"t_min": 1e-3}, (INF, 0, 0), False,
     "A hit closer than t_min is the surface the ray left (self-intersection): only t > t_min counts."),
    ("t_max before the triangle", (0.25, 0.25, 0), (0, 0, -1), {"t_max": 4.0}, (INF, 0, 0), False,
     "Hits beyond t_max are misses."),
    ("unnormalised direction", (0.25, 0.25, 0), (0, 0, -0.5), {}, (10, 0.25, 0.25), False,
     "t is in units of the direction's length; do not normalise d."),
    ("hit exactly at t_min", (0.25, 0.25, 0), (0, 0, -1), {"t_min": 5.0}, (INF, 0, 0), False,
     "t_min < t < t_max, both strict: a hit exactly at t_min is not a hit."),
    ("hit exactly at t_max", (0.25, 0.25, 0), (0, 0, -1), {"t_max": 5.0}, (INF, 0, 0), False,
     "t_min < t < t_max, both strict: a hit exactly at t_max is not a hit."),
]
_TRI_AT_LIMIT = {"t_min": "the hit at t = t_min counted: only t > t_min is a hit (t_min, not 0), strictly",
                 "t_max": "the hit at t = t_max counted: only t < t_max is a hit, a hit at or beyond t_max is a miss"}


def _triangles_common(ex, rng, public, watertight):
    out = []
    default_t_min = 0.0 if watertight else 1e-3

    row0 = lambda tuv, t, u, v: tuple(np.where(np.arange(len(tuv)) == 0, x, tuv[:, k]) for k, x in enumerate((t, u, v)))

    def tri_case(name, rays, tris, kw, either, hint, T, weight, extra=()):
        """Rays paired with triangles, moved by the exact transform ``T``; truth from mpmath."""
        o, d = t_point([r[0] for r in rays], T), t_dir([r[1] for r in rays], T)
        v0, v1, v2 = (t_point(arr(tris)[:, j] if len(tris) > 1 else arr(tris)[:1, j], T) for j in range(3))
        kw = {key: v * T[2] for key, v in kw.items()}
        t_min, t_max = kw.get("t_min", default_t_min), kw.get("t_max", INF)
        tri = lambda i: [x[i if len(x) > 1 else 0] for x in (v0, v1, v2)]
        tmax = np.broadcast_to(np.asarray(t_max, F64), (len(o),))  # t_max may be one per ray
        tuv = np.array([truth.triangle_hit(o[i], d[i], *tri(i), t_min, tmax[i])[:3] for i in range(len(o))])
        tuv[np.isinf(tuv[:, 0]), 1:] = 0  # u = v = 0 on a miss
        # typical mistakes: the variants, or (extra) the case's own [(tuv -> (t, u, v), says)]
        mis = _tri_mistakes([o, d, v0, v1, v2], t_min, t_max, watertight) if public and not extra else ()
        if public and extra:
            mis = [(*f(tuv), says) for f, says in extra]
        return _case(ex, name, [o, d, v0, v1, v2], _tri_fields(tuv[:, 0], tuv[:, 1], tuv[:, 2], either, mistakes=mis), hint,
                     kwargs=kw, weight=weight)

    for name, o, d, kw, _, either, hint in TRI_EDGES:
        T = IDENTITY if public else exact_transform(rng)
        # control rays, one hit and one miss: a constant answer never passes a case (the hit beyond t_min)
        control = ((0.2, 0.3, 2), (0, 0, -1)) if "t_min" in kw and kw["t_min"] > 3 else ((0.2, 0.3, -2), (0, 0, -1))
        extra = ()
        if "exactly at" in name:  # the hit at the limit counted: what each such mistake returns
            lim = "t_min" if "t_min" in name else "t_max"
            extra = [((lambda tuv, at=kw[lim] * T[2]: row0(tuv, at, 0.25, 0.25)), _TRI_AT_LIMIT[lim])]
        out.append(tri_case(name, [(o, d), control, ((1, 1, 0), (0, 0, -1))], [TRI], kw,
                            [either, False, False], hint, T, 2 if public else 1, extra=extra))
    # through an edge, exactly (u = 0 and v = 0 are exact for these inputs, in every exact transform): the
    # inclusive tests of the chapter hit it
    T = IDENTITY if public else exact_transform(rng)
    edge = np.arange(4) < 2
    c = tri_case("through the edges v0-v2 and v0-v1", [((0, 0.5, 0), (0, 0, -1)), ((0.5, 0, 0), (0, 0, -1)),
                                                       ((0.2, 0.3, -2), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))],
                 [TRI], {}, None, "u >= 0, v >= 0, u + v <= 1, inclusive: a ray through an edge hits.", T, 2 if public else 1,
                 extra=[(lambda tuv: (np.where(edge, INF, tuv[:, 0]), np.where(edge, 0, tuv[:, 1]),
                                      np.where(edge, 0, tuv[:, 2])), _TRI_EDGE_STRICT[watertight])])
    assert np.all(np.isfinite(c["expect"][0]["value"][:2])), c["expect"][0]["value"]
    out.append(c)
    # the range test on T = t det (watertight): a big triangle (det 16) hit before t_max, a small one (det 1/16) beyond it
    T = IDENTITY if public else exact_transform(rng)
    big, small = [(0, 0, -5), (4, 0, -5), (0, 4, -5)], [(0, 0, -5), (0.25, 0, -5), (0, 0.25, -5)]
    out.append(c := tri_case("t_max with a big and a small triangle", [((0.25, 0.25, 0), (0, 0, -2)), ((0.05, 0.05, 0), (0, 0, -2)),
                                                                   ((1, 1, 0), (0, 0, -2))],
                        [big, small, TRI], {"t_max": arr([10.0, 2.0, 10.0])}, None,
                        "Only t_min < t < t_max is a hit, with t = T / det: for a big triangle T is much larger than t, "
                        "for a small one much smaller.", T, 1,
                        extra=[((lambda tuv: (np.array([INF, 2.5 * T[2], INF]), np.array([0, 0.2, 0]), np.array([0, 0.2, 0]))),
                                _TRI_RANGE_UNSCALED)] if watertight else ()))
    for f in c["expect"][1:] if watertight else ():  # u and v are compared on row 0 only, where any miss gives 0: t names it
        f.pop("mistakes", None)
    T = IDENTITY if public else exact_transform(rng)
    dv = [(0, 0, -5), (1, 1, -5), (2, 2, -5)]
    out.append(tri_case("degenerate triangle", [((0.5, 0.5, 0), (0, 0, -1)), ((0.2, 0.3, 0), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))],
                        [dv, TRI, TRI], {}, None, "A zero-area triangle never hits and must not give NaN.", T, 2 if public else 1))
    out[-1]["expect"].append(prop("*", "no_nan", says=_TRI_UV_NAN))
    # small and thin triangles (|det| a few times 1e-7 for unit directions): an epsilon on the
    # determinant much larger than the default deletes them
    # (no offset: the slivers stay representable in float32; no scaling: their det stays as small)
    T = IDENTITY if public else exact_transform(rng, scales=(1.0,), offset=False)
    small = [(0, 0, -2), (1e-3, 0, -2), (0, 5e-4, -2)]
    sliver = [(0, 0, -3), (1, 0, -3), (0.5, 5e-7, -3)]
    out.append(tri_case("small and thin triangles", [((2.5e-4, 1e-4, 0), (0, 0, -1)), ((0.5, 2e-7, 0), (0, 0, -1)),
                                                      ((0.2, 0.3, 0), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))],
                        [small, sliver, TRI, TRI], {}, None,
                        "Tiny and sliver triangles have a tiny det: treat only det = 0 (or |det| below eps = 1e-7, "
                        "the default) as parallel.", T, 2 if public else 1))
    # the default t_min: 0.0 for the watertight test, 1e-3 for Moller-Trumbore (a hit at t = 5e-4, no kwargs)
    T = IDENTITY if public else exact_transform(rng, scales=(0.5, 1.0))
    t_near = truth.triangle_hit(t_point((0.25, 0.25, -4.9995), T), t_dir((0, 0, -1), T), *(t_point(x, T) for x in TRI), 0.0, INF)
    out.append(tri_case("a hit at t = 0.0005, default t_min",
                        [((0.25, 0.25, -4.9995), (0, 0, -1)), ((0.2, 0.3, -2), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))], [TRI], {},
                        None, "intersect_triangle's t_min defaults to 0.0, intersect_triangle_mt's to 1e-3: keep the "
                              "defaults of the signature.", T, 1,
                        extra=[((lambda tuv: row0(tuv, INF, 0.0, 0.0)) if watertight else
                                (lambda tuv: row0(tuv, *t_near[:3])), _TRI_DEFAULT_T_MIN[watertight])]))
    # t_max one per ray (it may be an array broadcasting with the result)
    T = IDENTITY if public else exact_transform(rng)
    out.append(tri_case("t_max per ray", [((0.25, 0.25, 0), (0, 0, -1)), ((0.25, 0.25, 0), (0, 0, -1)),
                                          ((0.2, 0.3, -2), (0, 0, -1)), ((1, 1, 0), (0, 0, -1))], [TRI],
                        {"t_max": arr([4.0, 10.0, 10.0, 10.0])}, None,
                        "t_max may be one number per ray (an array broadcasting with t): compare t < t_max elementwise.",
                        T, 1))
    if not watertight:  # the eps argument: with eps = 1e-6 the small triangle (|det| = 5e-7) is parallel, a miss
        T = IDENTITY if public else exact_transform(rng, scales=(1.0,), offset=False)
        c = tri_case("eps given: a small triangle below it", [((2.5e-4, 1e-4, 0), (0, 0, -1)), ((0.2, 0.3, 0), (0, 0, -1)),
                                                              ((1, 1, 0), (0, 0, -1))], [small, TRI, TRI], {}, None,
                     "|det| < eps (the eps argument, 1e-7 by default) counts as parallel: a miss.", T, 1,
                     extra=[(lambda tuv: (tuv[:, 0], tuv[:, 1], tuv[:, 2]), "")])
        hit = [np.asarray(f["value"]).copy() for f in c["expect"][:3]]  # (t, u, v) with the default eps: row 0 hits
        assert np.isfinite(hit[0][0])
        for f, x in zip(c["expect"], hit):
            f["value"] = np.where(np.arange(3) == 0, INF if f["field"] == "t" else 0.0, x)
            f.pop("mistakes", None)
            if public:  # the answer with the default eps (row 0 a hit)
                f["mistakes"] = [{"value": np.asarray(x, F64), "says": _TRI_SAYS["eps_arg"]}]
        c["kwargs"]["eps"] = 1e-6
        out.append(c)
    if public:
        args, t, u, v = _tri_batch(rng, 5)
        o, d, v0, v1, v2 = args
        tt = np.array([[truth.triangle_hit(o[i], d[i], v0[j], v1[j], v2[j], 1e-3, INF)[:3] for j in range(4)] for i in range(5)])
        bargs = [o[:, None], d[:, None], v0[None, :4], v1[None, :4], v2[None, :4]]
        out.append(_case(ex, "5 rays x 4 triangles (broadcast)", bargs,
                         _tri_fields(tt[..., 0], tt[..., 1], tt[..., 2], mistakes=_tri_mistakes(bargs, default_t_min, INF, watertight)),
                         "Broadcast (N,1,3) rays against (1,M,3) vertices."))
        out.append(_shared_edge_case(ex, rng, watertight, F32))
        sargs = [arr((0.25, 0.25, 0)), arr((0, 0, -1)), *TRI]
        out.append(_case(ex, "one ray, shape (3,)", sargs, _tri_fields(5.0, 0.25, 0.25),
                         "Broadcast over leading axes: (3,) inputs give scalars (shape ()) t, u, v."))
    if watertight:
        out.append(_rounded_zero_case(ex, rng, public))
    batches = [(1.0, F64), (1.0, F32)] if public else [(pow2(rng, -6, 10), [F64, F32][i % 2]) for i in range(LIMITS.hidden_cases)]
    for scale, dt in batches:
        args, t, u, v = _tri_batch(rng, 24, scale, dt)
        out.append(_case(ex, f"random rays, scale {scale:.3g}, {np.dtype(dt).name}", args,
                         _tri_fields(t, u, v, rtol=1e-4 if dt == F32 else 1e-5, atol=1e-6 * scale,
                                     dtype="float32" if dt == F32 else None,
                                     mistakes=_tri_mistakes(args, default_t_min, INF, watertight) if public else ()),
                         "Random rays and triangles; t = inf on a miss."))
    if not public:
        out.append(_shared_edge_case(ex, rng, watertight, F64, n=128))
    return out


def _shared_edge_case(ex, rng, watertight, dtype, n=256):
    """Rays through the shared edge of two triangles (not a silhouette edge from the ray's
    origin): a watertight test hits at least one of them."""
    a, b = rng.normal(size=3), rng.normal(size=3)
    p, q = a + np.cross(b - a, (0.3, 0.9, 0.2)), a - np.cross(b - a, (0.7, -0.2, 0.5))
    v0 = arr([a, b], dtype); v1 = arr([b, a], dtype); v2 = arr([p, q], dtype)
    A, B, P, Q = (x.astype(F64) for x in (v0[0], v0[1], v2[0], v2[1]))
    o_list, d_list, t_list = [], [], []
    while len(o_list) < n:
        s = rng.uniform(0.05, 0.95)
        o = (A + rng.normal(size=3) * 4).astype(dtype)
        e = A + s * (B - A)
        m = np.cross(B - A, e - o.astype(F64))
        if np.sign(dot3(P - A, m)) * np.sign(dot3(Q - A, m)) >= 0:
            continue  # silhouette edge from here: a ray beside it may rightly miss both
        d = ((e - o) * rng.uniform(0.25, 4)).astype(dtype)  # t at the edge is not always 1
        t = [truth.triangle_hit(o, d, v0[j], v1[j], v2[j], 1e-3, INF)[0] for j in range(2)]
        if not np.isfinite(min(t)):
            continue
        o_list.append(o); d_list.append(d); t_list.append(min(t))
    o, d = arr(o_list, dtype), arr(d_list, dtype)
    fields = [prop("t", "shared_edge", t_edge=arr(t_list), watertight=watertight), ignore("u", (n, 2)), ignore("v", (n, 2))]
    hint = ("Rays through an edge shared by two triangles must hit at least one of them (watertight test: "
            "shear into ray space, inclusive edge tests, float64 fallback on exact zeros)." if watertight else
            "Rays through a shared edge hit one of the triangles at the edge's t (a miss of both is the known leak of Moller-Trumbore).")
    return _case(ex, f"{n} rays through a shared edge, {np.dtype(dtype).name}",
                 [o[:, None], d[:, None], v0[None], v1[None], v2[None]], fields, hint, weight=3 if watertight else 1)


def _intersect_triangle_mt(rng, public):
    return _triangles_common("intersect_triangle_mt", rng, public, watertight=False)


def _intersect_triangle(rng, public):
    return _triangles_common("intersect_triangle", rng, public, watertight=True)


_TRI_FLIPPED = "the normals point the other way: take the cross product in that order, (v1 - v0) x (v2 - v0)"
_TRI_UNNORM = "normalize the cross product (its length is twice the triangle's area)"
_TRI_NAN = ("a degenerate triangle has a zero cross product: dividing by its zero length gives NaN; give it a zero "
            "normal (divide only where the length is > 0)")


def _cross_rows(a, b, y_sign=1.0):
    """a x b per row in elementwise float64 (correctly rounded); ``y_sign=-1`` flips the y component
    (a typical slip when writing the cross product out)."""
    a, b = np.asarray(a, F64), np.asarray(b, F64)
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], y_sign * (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]),
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], -1)


def _tri_normals_field(exp, v0, v1, v2, rtol, atol, dtype=None):
    dtype = dtype or ("float32" if np.asarray(v0).dtype == F32 else None)  # float32 vertices, float32 normals
    e1, e2 = np.asarray(v1, F64) - v0, np.asarray(v2, F64) - v0
    mis = [(truth.unit_rows(e1), "that is the direction of the edge v1 - v0, not the normal: take the cross product "
                                 "of the two edges, normalize((v1 - v0) x (v2 - v0))"),
           (np.array([truth.triangle_normal((0, 0, 0), a, b) for a, b in zip(v1, v2)]),
            "the vertices were crossed, not the edges: subtract v0 first, (v1 - v0) x (v2 - v0)"),
           (truth.unit_rows(_cross_rows(e1, e2), axis=0), "each component was divided by the length of that column "
                                                           "over all triangles (axis 0): normalise each normal by its own "
                                                           "length (axis=-1)"),
           (truth.unit_rows(_cross_rows(e1, e2, -1.0)), "the y component of the cross product has its sign flipped: "
                                                        "(a x b)_y = a_z b_x - a_x b_z")]
    return close("normals", exp, rtol, atol, mistakes=mis, negated=_TRI_FLIPPED, unnormalised=_TRI_UNNORM,
                 nan_where_zero=_TRI_NAN, dtype=dtype, dtype_last=bool(dtype),
                 dtype_says=_dtype_says("vertices") if dtype else None)


def _triangle_normals(rng, public):
    ex = "triangle_normals"
    out = []
    hint = "normalize((v1 - v0) x (v2 - v0)): that order (counter-clockwise seen from the front), unit length."
    for k in range(2 if public else LIMITS.hidden_cases):
        dt = [F64, F32][k % 2]
        v = (rng.normal(size=(3, 10, 3)) * pow2(rng, -3, 6)).astype(dt)
        exp = np.array([truth.triangle_normal(v[0, i], v[1, i], v[2, i]) for i in range(10)])
        out.append(_case(ex, f"10 triangles, {np.dtype(dt).name}", list(v),
                         [_tri_normals_field(exp, *v, 1e-4, 1e-5)], hint))
    # public as written; hidden moved by an exact transform (still degenerate, other inputs)
    T = IDENTITY if public else exact_transform(rng)
    v0, v1, v2 = (t_point(x, T) for x in ([(0, 0, 0), (0, 0, 0), (1, 1, 1)], [(1, 0, 0), (2, 0, 0), (1, 1, 1)],
                                          [(0, 1, 0), (4, 0, 0), (1, 1, 1)]))
    exp = np.array([truth.triangle_normal(v0[i], v1[i], v2[i]) for i in range(3)])
    out.append(_case(ex, "xy triangle and two degenerate ones", [v0, v1, v2],
                     [_tri_normals_field(exp, v0, v1, v2, 1e-5, 1e-6), prop("*", "no_nan")],
                     "Degenerate triangles (collinear or repeated vertices) get a zero normal, not NaN.",
                     weight=2 if public else 1))
    return out


_INTERP_SAYS = {
    "perm": "the weights sit on the wrong normals: 1 - u - v weighs n0, u weighs n1, v weighs n2",
    "equal": "the three normals got equal weights: weigh them by the barycentrics, (1 - u - v) n0 + u n1 + v n2",
    "forgets_v": "the weight of n0 is 1 - u - v, not 1 - u: the three weights sum to 1",
    "w_sign_v": "the weight of n0 is 1 - u - v, not 1 - u + v (a sign slip): the three weights sum to 1",
    "w_sign_u": "the weight of n0 is 1 - u - v, not 1 + u - v (a sign slip): the three weights sum to 1",
    "nearest": "that is the normal of the vertex with the largest weight: blend all three, "
               "normalize((1 - u - v) n0 + u n1 + v n2)",
    "axis0": "each component was divided by the length of that column over all hits (axis 0): normalise each blend "
             "by its own length (axis=-1)",
}


def _interp_field(exp, n0, n1, n2, u, v, rtol=1e-5, atol=1e-6, dtype=None):
    """Typical mistakes: the weights on the wrong normals (any other order), equal weights, n0
    weighed 1 - u, the nearest vertex's normal, the norm over axis 0."""
    dtype = dtype or ("float32" if all(np.asarray(x).dtype == F32 for x in (n0, n1, n2, u, v)) else None)
    n0, n1, n2, u, v = (np.asarray(x, F64) for x in (n0, n1, n2, u, v))
    rows = range(len(u))
    blend = lambda a, b, c, uu, vv: np.array([truth.interpolate_normal(a[i], b[i], c[i], uu[i], vv[i]) for i in rows])
    mis = [(blend(a, b, c, u, v), _INTERP_SAYS["perm"])
           for a, b, c in ((n1, n0, n2), (n2, n0, n1), (n0, n2, n1), (n1, n2, n0), (n2, n1, n0))]
    third = np.full(len(u), 1 / 3)
    mis.append((blend(n0, n1, n2, third, third), _INTERP_SAYS["equal"]))
    w = 1 - u - v
    mis.append((truth.unit_rows((1 - u)[:, None] * n0 + u[:, None] * n1 + v[:, None] * n2), _INTERP_SAYS["forgets_v"]))
    mis.append((truth.unit_rows((1 - u + v)[:, None] * n0 + u[:, None] * n1 + v[:, None] * n2), _INTERP_SAYS["w_sign_v"]))
    mis.append((truth.unit_rows((1 + u - v)[:, None] * n0 + u[:, None] * n1 + v[:, None] * n2), _INTERP_SAYS["w_sign_u"]))
    k = np.argmax(np.stack([w, u, v], -1), axis=-1)
    mis.append((np.stack([n0, n1, n2])[k, np.arange(len(k))], _INTERP_SAYS["nearest"]))
    mis.append((truth.unit_rows(w[:, None] * n0 + u[:, None] * n1 + v[:, None] * n2, axis=0), _INTERP_SAYS["axis0"]))
    return close("normals", exp, rtol, atol, mistakes=mis, dtype=dtype, dtype_last=bool(dtype),
                 dtype_says=_dtype_says("normals and barycentrics") if dtype else None,
                 unnormalised="normalise the blend: a mix of unit vectors is shorter than 1")


def _interpolate_normals(rng, public):
    ex = "interpolate_normals"
    out = []
    for k in range(2 if public else LIMITS.hidden_cases):
        dt = [F64, F32][k % 2]
        n0, n1, n2 = (unit(rng, 10).astype(dt) for _ in range(3))
        n1 = (n0 + 0.8 * n1); n2 = (n0 + 0.8 * n2)  # keep the blend away from zero
        n1, n2 = normalised(n1).astype(dt), normalised(n2).astype(dt)
        w = rng.dirichlet([1, 1, 1], size=10)
        u, v = w[:, 1].astype(dt), w[:, 2].astype(dt)
        exp = np.array([truth.interpolate_normal(n0[i], n1[i], n2[i], u[i], v[i]) for i in range(10)])
        out.append(_case(ex, f"10 hits, {np.dtype(dt).name}", [n0, n1, n2, u, v],
                         [_interp_field(exp, n0, n1, n2, u, v, 1e-4, 1e-5)],
                         "normalize((1 - u - v) n0 + u n1 + v n2): u weighs n1, v weighs n2; unit length."))
    if public:
        n0, n1, n2 = arr([(1, 0, 0)] * 3), arr([(0, 1, 0)] * 3), arr([(0, 0, 1)] * 3)
        u, v = arr([0, 1, 0.5]), arr([0, 0, 0.5])
        out.append(_case(ex, "at the corners and an edge midpoint", [n0, n1, n2, u, v],
                         [_interp_field([(1, 0, 0), (0, 1, 0), (0, 0.5 ** 0.5, 0.5 ** 0.5)], n0, n1, n2, u, v)],
                         "At u = v = 0 the normal is n0, at u = 1 it is n1; normalise the blend.", weight=2))
    return out


# ---------------------------------------------------------------- 04 phong, offsets

_AMBIENT_AXIS = ("ka went to the colour channels (ka[j] times channel j): ka holds one value per hit, shape (N,); "
                 "put the new axis on the channel side, ka[..., None] * albedo")


def _ambient_mistakes(albedo, ka):
    """Colours that typical mistakes give for ``albedo`` (N, 3) and ``ka`` (scalar or (N,))."""
    k = np.broadcast_to(arr(ka), albedo.shape[:-1])[..., None]
    grey = ((albedo[..., 0] + albedo[..., 1] + albedo[..., 2]) / 3)[..., None]
    out = [(albedo, "you returned the albedo: the ambient term is ka * albedo"),
           (k * grey + 0 * albedo, "the colour turned grey (ka times the mean of the channels): ka * albedo keeps "
                                  "every channel of the albedo"),
           (k + 0 * albedo, "you returned ka in every channel: multiply it by the albedo, ka * albedo"),
           ((1 - k) * albedo, "that is (1 - ka) * albedo: the ambient term is ka * albedo"),
           (k + albedo, "ka was added to the albedo: the ambient term is the product ka * albedo"),
           (k * k * albedo, "ka is squared: the ambient term is ka * albedo, with ka once")]
    if np.ndim(ka) == 1 and len(albedo) >= 3:
        out.append((arr(ka)[:3][None, :] * albedo, _AMBIENT_AXIS))
    if np.ndim(ka) == 1 and len(ka) > 1:
        kk = arr(ka)
        mean = kk[0]
        for x in kk[1:]:
            mean = mean + x
        out.append((mean / len(kk) * albedo, "every hit got the same ka, the mean of ka over the hits: ka holds one "
                                             "value per hit, so hit i is ka[i] * albedo[i], ka[..., None] * albedo"))
    return out


def _dtype_says(what):
    """Words for a float64 answer to float32 inputs (a field's ``dtype_says``): true of every
    answer with that dtype, whatever made it float64."""
    return (f"the result is float64 for float32 {what}: compute in the input dtype (a float64 array, np.zeros "
            "without dtype= or .astype(np.float64) in the arithmetic promotes it; np.empty_like or "
            ".astype(input.dtype) keeps it)")


def _ambient(rng, public):
    ex = "ambient"
    out = []

    def mk(albedo, ka):
        dt = albedo.dtype.name if albedo.dtype == F32 else None
        a64, k64 = albedo.astype(F64), arr(ka)
        return close("colour", k64[..., None] * a64 if np.ndim(ka) else ka * a64, 1e-6, 1e-7,
                     mistakes=_ambient_mistakes(a64, k64 if np.ndim(ka) else ka), dtype=dt,
                     dtype_says=_dtype_says("albedo") if dt else None)
    n = 4
    for k in range(1 if public else LIMITS.hidden_cases):
        albedo = rng.uniform(0, 1, size=(n, 3)); ka = rng.uniform(0, 0.3, size=n)
        if not public and k == 1:  # a float32 batch: the colours keep the input dtype
            albedo, ka = albedo.astype(F32), ka.astype(F32)
        out.append(_case(ex, "per-hit ka (N,)" + (", float32" if albedo.dtype == F32 else ""), [albedo, ka],
                         [mk(albedo, ka)], "ka has shape (N,): broadcast it against albedo (N, 3) with ka[..., None]."))
    if public:
        albedo = rng.uniform(0, 1, size=(n, 3)).astype(F32); ka = rng.uniform(0, 0.3, size=n).astype(F32)
        out.append(_case(ex, "float32 albedo and ka", [albedo, ka], [mk(albedo, ka)],
                         "float32 inputs give float32 colours: compute in the input dtype (the course's rule, so "
                         "float32 and float64 renders can be compared)."))
    if public:
        albedo = arr([(0.9, 0.2, 0.2), (0.1, 0.5, 1.0)])
        out.append(_case(ex, "scalar ka", [albedo, 0.1], [mk(albedo, 0.1)], "ka * albedo."))
        # as many hits as channels: albedo * ka broadcasts without an error, along the wrong axis
        albedo = arr([(0.9, 0.2, 0.2), (0.1, 0.5, 1.0), (0.5, 0.75, 0.25)]); ka = arr([0.05, 0.1, 0.25])
        out.append(_case(ex, "per-hit ka, 3 hits (as many as colour channels)", [albedo, ka], [mk(albedo, ka)],
                         "ka[i] scales every channel of hit i: ka[..., None] * albedo."))
    return out


def _phong_row(n, v, l, light, albedo, kd, ks, sh):
    return truth.phong(n, v, l, light, albedo, kd, ks, sh)


_PHONG_MORE = [
    ("n_dot_v", "the specular term uses N.V in place of R.V: the highlight follows the mirror direction "
                "R = 2 (N.L) N - L, so use max(R.V, 0)^shininess"),
    ("no_kd", "the diffuse term is missing kd: kd max(N.L, 0) albedo light"),
    ("no_ks", "the specular term is missing ks: ks max(R.V, 0)^shininess light"),
    ("no_light_spec", "the specular term is not multiplied by the light colour: ks max(R.V, 0)^shininess light"),
    ("times_shininess", "the specular term is multiplied by shininess, not raised to its power: "
                        "max(R.V, 0) ** shininess"),
    ("kd_ks_swapped", "kd and ks are swapped: kd weighs the diffuse term, ks the specular one"),
    ("r_clamped", "R was built from the clamped max(N.L, 0), so R = -L for a light behind the surface: "
                  "R = 2 (N.L) N - L takes N.L itself (clamp it only in the diffuse term)")]


def _phong_mistakes(n, v, l, light, albedo, kd, ks, sh):
    """Colours that typical mistakes give, per row: R with its sign flipped, Blinn-Phong's half
    vector, albedo on the specular term, no clamp on N.L."""
    rows = range(len(n))
    flipped = [_phong_row(n[i], -v[i], l[i], light[i], albedo[i], kd[i], ks[i], sh[i]) for i in rows]  # (-R).V = R.(-V)
    diff = np.array([_phong_row(n[i], v[i], l[i], light[i], albedo[i], kd[i], 0, sh[i]) for i in rows])
    spec = np.array([_phong_row(n[i], v[i], l[i], light[i], albedo[i], 0, ks[i], sh[i]) for i in rows])
    nl = dot3(n, l)[:, None]
    blinn = np.array([truth.blinn_phong(n[i], v[i], l[i], light[i], albedo[i], kd[i], ks[i], sh[i]) for i in rows])
    pow_first, back_zeroed = (np.array([truth.phong(n[i], v[i], l[i], light[i], albedo[i], kd[i], ks[i], sh[i], variant)
                                        for i in rows]) for variant in ("pow_first", "back_zeroed"))
    return [(flipped, "the specular term is that of R = L - 2 (N.L) N: your reflection vector has its sign flipped "
                      "(it points into the surface, away from the mirror direction of L), so the highlight "
                      "lands in the wrong place; use R = 2 (N.L) N - L, the mirror image of L about N "
                      "(R = V when the viewer sits in the mirror direction)"),
            (diff + spec * albedo, "the highlight is tinted by the albedo: albedo colours only the diffuse term, "
                                   "the specular term is ks max(R.V, 0)^shininess light"),
            (blinn, "that is Blinn-Phong (N.H with the half vector H = normalize(L + V)); this exercise is Phong: "
                    "max(R.V, 0)^shininess with R = 2 (N.L) N - L"),
            (kd[:, None] * nl * albedo * light + spec, "the diffuse term goes negative where the light is behind "
                                                          "the surface: clamp it, kd max(N.L, 0)"),
            (pow_first, "R.V was raised to the power without being clamped first: a negative R.V raised to an even "
                        "power turns positive (and to a fractional one gives NaN); clamp first, max(R.V, 0)^shininess"),
            (back_zeroed, "the specular term is missing where N.L < 0: the formula keeps ks max(R.V, 0)^shininess "
                          "light whatever the side of the light (skipping lights behind the surface is the renderer's "
                          "job, not this function's)"),
            *((np.array([truth.phong_mistake(n[i], v[i], l[i], light[i], albedo[i], kd[i], ks[i], sh[i], variant)
                         for i in rows]), says) for variant, says in _PHONG_MORE)]


def _phong(rng, public):
    ex = "phong"
    out = []
    hint = ("kd max(N.L, 0) albedo light + ks max(R.V, 0)^shininess light, R = 2 (N.L) N - L "
            "(L and V point away from the surface); albedo colours only the diffuse term.")

    def mk(name, n, v, l, light, albedo, kd, ks, sh, weight=1.0, hint=hint):
        rows = len(n)
        b = lambda x, s: np.broadcast_to(arr(x), s)
        lc, al = b(light, (rows, 3)), b(albedo, (rows, 3))
        kd_, ks_, sh_ = b(kd, (rows,)), b(ks, (rows,)), b(sh, (rows,))
        exp = np.array([_phong_row(n[i], v[i], l[i], lc[i], al[i], kd_[i], ks_[i], sh_[i]) for i in range(rows)])
        f32 = np.asarray(n).dtype == F32  # float32 inputs: float32 colours (checked once the values are right)
        c64 = lambda x: np.asarray(x, F64)
        return _case(ex, name, [n, v, l, light, albedo, kd, ks, sh],
                     [close("colour", exp, 1e-4, 1e-6, dtype="float32" if f32 else None, dtype_last=f32,
                            dtype_says=_dtype_says("inputs") if f32 else None,
                            mistakes=_phong_mistakes(*(c64(x) for x in (n, v, l, lc, al, kd_, ks_, sh_))))],
                     hint, weight=weight)

    if public:
        N = arr([(0, 0, 1)] * 4)
        V = arr([(0, 0, 1), (0.6, 0, 0.8), (0, 0, 1), (-0.6, 0, 0.8)])
        L = arr([(0, 0, 1), (-0.6, 0, 0.8), (0.8, 0, 0.6), (0.6, 0, -0.8)])
        out.append(mk("head-on, mirror direction, oblique, light behind", N, V, L, (1, 0.9, 0.8),
                      arr([(0.9, 0.2, 0.2)] * 4), 0.7, 0.4, 20, weight=3))
        out.append(mk("light behind the surface (and a lit control)", arr([(0, 1, 0)] * 2), arr([(0, 0.6, 0.8)] * 2),
                      arr([(0, -0.6, 0.8), (0, 0.6, -0.8)]),
                      (1, 1, 1), (0.5, 0.5, 0.5), 0.8, 0.5, 10, weight=2,
                      hint="N.L < 0: the light is behind the surface, so the diffuse term kd max(N.L, 0) is 0; and "
                           "here R = 2 (N.L) N - L points away from V, so the specular max(R.V, 0)^shininess is 0 too."))
        out.append(mk("the specular term: clamp R.V, then the power", arr([(0, 0, 1)] * 4),
                      arr([(-0.96, 0, 0.28), (0.96, 0, 0.28), (0.96, 0, 0.28), (0.6, 0, 0.8)]),
                      arr([(0.6, 0, -0.8), (0.6, 0, 0.8), (0.6, 0, 0.8), (-0.6, 0, 0.8)]), (1, 1, 1), (0.5, 0.4, 0.3),
                      0.6, 0.5, arr([2, 2, 2.5, 3]), weight=2,
                      hint="max(R.V, 0)^shininess: clamp first (a negative R.V to an even power is positive, to a "
                           "fractional one NaN). The formula keeps the specular term where N.L < 0 (row 0: the light "
                           "is behind, R.V > 0)."))
    for k in range(1 if public else LIMITS.hidden_cases):
        n = unit(rng, 12)
        v = unit(rng, 12); v = np.where((dot3(v, n) < 0)[:, None], -v, v)
        l = unit(rng, 12)
        args = [n, v, l, rng.uniform(0.2, 1, size=(12, 3)), rng.uniform(0, 1, size=(12, 3)),
                rng.uniform(0.2, 0.9, 12), rng.uniform(0, 0.6, 12), rng.uniform(2, 60, 12)]
        if not public and k == 1:  # a hidden float32 batch
            args = [a.astype(F32) for a in args]
        out.append(mk(f"random hits {k}" + (", float32" if args[0].dtype == F32 else ""), *args))
    if public:  # after the other draws: float32 inputs give float32 colours
        n = unit(rng, 8); v = unit(rng, 8); v = np.where((dot3(v, n) < 0)[:, None], -v, v); l = unit(rng, 8)
        args = [n, v, l, rng.uniform(0.2, 1, size=(8, 3)), rng.uniform(0, 1, size=(8, 3)),
                rng.uniform(0.2, 0.9, 8), rng.uniform(0, 0.6, 8), rng.uniform(2, 60, 8)]
        out.append(mk("random hits, float32", *(a.astype(F32) for a in args),
                      hint="float32 inputs give float32 colours: compute in the input dtype."))
    return out


def _offset_fixed_mistakes(p, n, eps):
    """Points that typical mistakes give for ``points + eps * normals``."""
    out = [(p - eps * n, "the points moved against the normal: points + eps * normals"),
           (p + 0 * n, "the points did not move: return points + eps * normals"),
           (p + n, "the points moved by the whole normal: scale it by eps, points + eps * normals"),
           (eps * n + 0 * p, "you returned only the move eps * normals: add it to the points, points + eps * normals"),
           (p + eps, "eps was added to every coordinate: move along the normal, points + eps * normals"),
           (p * (1 + eps), "the points were scaled by 1 + eps: move along the normal, points + eps * normals"),
           (p + 10 * eps * n, "the points moved 10 eps along the normal: move by eps itself, points + eps * normals")]
    if eps != 1e-3:
        out.append((p + 1e-3 * n, "the eps argument was ignored (you moved by 0.001): use eps, points + eps * normals"))
    return out


def _F32_SAYS(what):
    """Words for a float32 answer to float64 inputs (a field's ``dtype_says``)."""
    return (f"the result is float32 for float64 {what}: keep the input dtype (a float64 scene stays float64); a cast "
            "to float32 (.astype(np.float32), np.float32(...)) loses precision")


_OUTER_SAYS = ("the result has an extra axis: an (N, 1, 3) array (x[:, None]) or an (N, 1) one met an (N, 3) one and "
               "broadcast every row against every row; keep (N, 3) arrays (N, 3) and give only per-point numbers "
               "the trailing axis, [..., None]")


def _offset_fixed(rng, public):
    ex = "offset_fixed"
    out = []
    for k in range(2 if public else LIMITS.hidden_cases):
        p = rng.normal(size=(6, 3)); n = unit(rng, 6)
        if k == 1:  # a float32 scene stays float32 (the chapter: keep the dtype of points)
            p, n = p.astype(F32), n.astype(F32)
            p64, n64 = p.astype(F64), n.astype(F64)
            out.append(_case(ex, "default eps, float32", [p, n],
                             [close("points", p64 + 1e-3 * n64, 1e-6, 1e-7, dtype="float32", outer_says=_OUTER_SAYS,
                                    mistakes=_offset_fixed_mistakes(p64, n64, 1e-3), dtype_says=_dtype_says("points"))],
                             "Keep the dtype of points: a float32 scene stays float32."))
            continue
        out.append(_case(ex, f"default eps {k}", [p, n], [close("points", p + 1e-3 * n, 1e-9, 1e-12, dtype="float64",
                                                                mistakes=_offset_fixed_mistakes(p, n, 1e-3),
                                                                dtype_says=_F32_SAYS("points"), outer_says=_OUTER_SAYS)],
                         "points + eps * normals, eps = 0.001 by default."))
    if public:
        p = arr([(0, 0, 0), (1, 2, 3)]); n = arr([(0, 1, 0), (0, 0, -1)])
        out.append(_case(ex, "eps given", [p, n], [close("points", p + 0.5 * n, 1e-9, 1e-12, outer_says=_OUTER_SAYS,
                                                         mistakes=_offset_fixed_mistakes(p, n, 0.5))],
                         "Use the eps argument.", kwargs={"eps": 0.5}))
    return out


def _offset_robust(rng, public):
    ex = "offset_robust"
    out = []
    hint = ("Move by a bound on the hit point's rounding error, c * eps(dtype) * max(|p|, scale), along "
            "+n when the new ray leaves on the normal's side and -n when it goes through; the moved point "
            "must differ from p in its dtype.")
    scales = [(1.0, F64, None), (1e-4, F64, None), (1e6, F32, None), (1e-3, F64, 1e4)] if public else \
        [(pow2(rng, -13, 20), [F64, F32][i % 2], None) for i in range(LIMITS.hidden_cases)]
    for scale, dt, obj in scales:
        p = (rng.normal(size=(8, 3)) * scale).astype(dt)
        n = unit(rng, 8).astype(dt)
        d = unit(rng, 8).astype(dt)
        kw = {} if obj is None else {"scale": obj}
        name = f"scene scale {scale:.3g}, {np.dtype(dt).name}" + (f", object scale {obj:g}" if obj else "")
        out.append(_case(ex, name, [p, n, d], [prop("points", "offset_robust", scale=obj or 0.0)], hint,
                         kwargs=kw, weight=2 if public else 1))
    # grazing rays (|d.n| = 0.01, both sides): the move must be along the normal, not the ray
    p = rng.normal(size=(8, 3)) * 4
    n = unit(rng, 8)
    tangent = normalised(np.cross(n, rng.normal(size=(8, 3))))
    d = normalised(tangent + (0.01 * np.where(np.arange(8) % 2, -1.0, 1.0))[:, None] * n)
    out.append(_case(ex, "grazing rays, float64", [p, n, d], [prop("points", "offset_robust", scale=0.0)],
                     hint + " Move along the normal: a ray that grazes the surface barely leaves it.", weight=2 if public else 1))
    # directions exactly perpendicular to the normal: d = (n_y, -n_x, 0) and the like, so d.n
    # is a*b - b*a + 0 = 0 in any order of summation; normals with no zero component; a control
    # leaving on each side; axes permuted and flipped
    T = IDENTITY if public else exact_transform(rng)
    n0 = arr([(0.48, 0.64, 0.6), (0.36, -0.48, 0.8), (-0.6, 0.48, 0.64), (0.8, 0.36, -0.48), (0.48, 0.64, 0.6),
              (0.36, -0.48, 0.8)])
    d0 = np.stack([n0[:, 1], -n0[:, 0], 0 * n0[:, 0]], -1)
    d0[2], d0[3] = (0, n0[2, 2], -n0[2, 1]), (n0[3, 2], 0, -n0[3, 0])
    d0[4], d0[5] = n0[4], -n0[5]  # controls: straight out, straight in
    n, d = t_dir(n0, T), t_dir(d0, T)
    for dt in ((F64, F32) if public else ([F64, F32][int(rng.integers(2))],)):
        p = (rng.uniform(0.5, 2, size=(6, 3)) * (1.0 if public else pow2(rng, -8, 8))).astype(dt)
        out.append(_case(ex, f"directions perpendicular to the normal, {np.dtype(dt).name}",
                         [p, n.astype(dt), d.astype(dt)], [prop("points", "offset_robust", scale=0.0)],
                         hint + " dot(normals, directions) = 0 counts as the normal's side: move along +n.",
                         weight=2 if public else 1))
    # points with every coordinate negative (the size of the move is a magnitude)
    p = -rng.uniform(0.5, 4, size=(8, 3)) * (1.0 if public else pow2(rng, -8, 8))
    p[::2] *= arr([-1, 1, 1])  # and control points with one positive coordinate
    n = unit(rng, 8); d = unit(rng, 8)
    out.append(_case(ex, "points with every coordinate negative, float64", [p, n, d],
                     [prop("points", "offset_robust", scale=0.0)], hint + " The size is max(|p|), a magnitude.",
                     weight=2 if public else 1))
    # normals along the axes, points whose largest coordinate is a power of two and whose coordinate
    # along the normal is a quarter of it (so p + k eps m n is exact: the move is k eps m, nothing
    # rounded) or tiny (2^-30 m: a move of a few float64 eps survives in float32): a bound of a
    # single eps (k = 1) is told apart from a few, and float64's eps on float32 points shows
    T = IDENTITY if public else exact_transform(rng, offset=False)
    m = 1.0 if public else pow2(rng, -8, 8)
    p0 = arr([(1, 0.5, 0.25), (-1, 0.5, -0.25), (0.5, 1, 2 ** -30), (0.75, -1, -(2 ** -30)), (1, -0.5, 0.25),
              (-0.5, 0.75, 1)]) * m
    n0 = arr([(0, 0, 1), (0, 0, -1), (0, 0, 1), (0, 0, -1), (0, 0, 1), (1, 0, 0)])
    d0 = arr([(0.6, 0, 0.8), (0, 0.6, 0.8), (0, 0.8, -0.6), (0.8, 0, 0.6), (0, -0.8, -0.6), (-0.6, 0.8, 0)])
    n, d = t_dir(n0, T), t_dir(d0, T)
    pe = t_dir(p0, T)
    for dt in ((F64, F32) if public else ([F64, F32][int(rng.integers(2))], F32)):
        out.append(_case(ex, f"axis-aligned normals, exact moves, {np.dtype(dt).name}",
                         [pe.astype(dt), n.astype(dt), d.astype(dt)],
                         [prop("points", "offset_robust", scale=0.0, min_eps=1.5)],
                         hint + " A single eps of max(|p|, scale) is not enough: take k around 8 to 64.",
                         weight=2 if public else 1))
    if not public:  # the scale argument, as in the public case: a small point on a big object
        s = pow2(rng, 10, 16)
        p = rng.normal(size=(8, 3)) * (s / 2 ** 20); n = unit(rng, 8); d = unit(rng, 8)
        out.append(_case(ex, f"scene scale {s / 2 ** 20:.3g}, float64, object scale {s:g}", [p, n, d],
                         [prop("points", "offset_robust", scale=s)], hint, kwargs={"scale": s}))
    return out


# ---------------------------------------------------------------- 05 optics

def _optics_dirs(rng, n, dt=F64):
    nn = unit(rng, n)
    d = unit(rng, n)
    d = np.where((dot3(d, nn) > 0)[:, None], -d, d)
    keep = -dot3(d, nn) > 1e-3
    return d[keep].astype(dt), nn[keep].astype(dt)


def _reflect_mistakes(d, n):
    """Directions that typical mistakes give for r = d - 2 (d.n) n (rows of d, n)."""
    d, n = arr(d), arr(n)
    dn = dot3(d, n)[..., None]
    cr = np.stack([d[..., 1] * n[..., 2] - d[..., 2] * n[..., 1], d[..., 2] * n[..., 0] - d[..., 0] * n[..., 2],
                   d[..., 0] * n[..., 1] - d[..., 1] * n[..., 0]], -1)
    col = d[0] * n[0]
    for i in range(1, len(d)):
        col = col + d[i] * n[i]  # d.n summed over the rays, one number per coordinate
    return [(d + 2 * dn * n, "the component along n doubled instead of flipping: subtract it twice, r = d - 2 (d.n) n"),
            (n - 2 * dn * d, "that is n - 2 (d.n) d: the roles of d and n are swapped; reflect d about n, "
                             "r = d - 2 (d.n) n"),
            (d - 2 * cr, "that is d - 2 (d x n): the reflection takes the dot product d.n, a number, r = d - 2 (d.n) n"),
            (-d, "you returned -d, straight back along the ray: only the component along n flips, r = d - 2 (d.n) n"),
            (d - dn * n, "only the component along n was removed (d - (d.n) n lies in the surface): subtract it "
                         "twice, r = d - 2 (d.n) n"),
            (d - 4 * dn * n, "that is d - 4 (d.n) n: subtract the component along n twice, not four times"),
            (d - 2 * col[None] * n, "the dot product was summed over the rays (axis 0), not over x, y, z: d.n is a sum "
                                    "over the last axis, np.sum(d * n, axis=-1, keepdims=True)"),
            (d - 2 * (col[0] + col[1] + col[2]) * n,
             "one number, d.n summed over every ray, was used for all rays (np.sum without axis): d.n is one "
             "number per ray, np.sum(d * n, axis=-1, keepdims=True)")]


def _reflect_field(exp, d, n, rtol=1e-5, atol=1e-6):
    f32 = np.asarray(d).dtype == F32
    return close("directions", exp, rtol, atol, mistakes=_reflect_mistakes(d, n),
                 dtype="float32" if f32 else None, dtype_says=_dtype_says("directions") if f32 else None,
                 negated="you returned -r = 2 (d.n) n - d, which heads back into the surface; r = d - 2 (d.n) n "
                         "(the component along n flips, the rest stays)")


def _reflect(rng, public):
    ex = "reflect"
    out = []
    hint = "r = d - 2 (d.n) n: the component along n flips, the rest stays."
    for k in range(2 if public else LIMITS.hidden_cases):
        dt = [F64, F32][k % 2]
        d, n = _optics_dirs(rng, 12, dt)
        out.append(_case(ex, f"random directions, {np.dtype(dt).name}", [d, n],
                         [_reflect_field([truth.reflect(d[i], n[i]) for i in range(len(d))], d, n, 1e-5, 1e-6)], hint))
    if public:
        d = arr([(0, 0, -1), (0.6, -0.8, 0)]); n = arr([(0, 0, 1), (0, 1, 0)])
        out.append(_case(ex, "head-on and 45-ish degrees", [d, n], [_reflect_field([(0, 0, 1), (0.6, 0.8, 0)], d, n)], hint, weight=2))
    return out


def _refract_case(name, d, n, eta, hint, weight=1.0, either_margin=0.0):
    etas = np.broadcast_to(eta, (len(d),))
    rows = [truth.refract(d[i], n[i], etas[i]) for i in range(len(d))]
    dirs = np.array([r[0] for r in rows]); tir = np.array([r[1] for r in rows])
    either = np.array([r[2] <= either_margin for r in rows])
    mis = _refract_mistakes(d, n, etas, dirs, tir)
    inv_tir = np.array([truth.refract(d[i], n[i], 1 / F64(etas[i]))[1] for i in range(len(d))])
    f32 = np.asarray(d).dtype == F32
    fd = close("directions", dirs, 1e-4, 1e-5, mistakes=mis, negated=_REFRACT_NEG, dtype="float32" if f32 else None,
               dtype_says=_dtype_says("directions") if f32 else None)
    if np.any(either):
        fd["where_not"] = either
    fd["decisive"] = True
    k_tir = np.array([truth.refract_mistake(d[i], n[i], etas[i], "k_no_square")[1] for i in range(len(d))])
    return _case("refract", name, [d, n, eta], [fd, equal("tir", tir, either, decisive=True,
                                                          mistakes=[(inv_tir, mis[0][1]), (k_tir, _REFRACT_MORE["k_no_square"])])],
                 hint, weight=weight)


_REFRACT_NEG = ("the wrong components have the opposite sign: the refracted ray must go on through the surface, "
                "against n; n faces the incoming ray (d.n < 0), so cos_i = -d.n > 0")
_REFRACT_MORE = {
    "cos_sign": "cos_i has the wrong sign: n faces the incoming ray (d.n < 0), so cos_i = -d.n > 0",
    "k_no_square": "k is missing the square on eta: k = 1 - eta^2 (1 - cos_i^2)",
    "no_eta_on_d": "the d term is missing its eta: t = eta d + (eta cos_i - sqrt(k)) n",
    "plus_sqrt": "sqrt(k) has the wrong sign: t = eta d + (eta cos_i - sqrt(k)) n, which goes on through the surface",
    "negated": _REFRACT_NEG,
    "reflect_swapped": "under total internal reflection you returned reflect(n, d): the mirror direction is "
                       "reflect(d, n) = d - 2 (d.n) n",
    "no_tir": "NaN under total internal reflection (the square root of a negative k): where k < 0 return the mirror "
              "direction reflect(d, n), with tir = True"}


_REFRACT_CRIT = ("at the critical angle itself (k = 0 exactly, sin^2 theta_t = 1) there is no transmitted ray: "
                 "flag total internal reflection where k <= 0 (sin^2 theta_t >= 1), not only where k < 0")


def _refract_critical_case(rng, public):
    """Exactly at the critical angle: grazing rays (d.n = 0) with eta = 1 give k = 1 - 1 (1 - 0) = 0
    and sin^2 theta_t = 1 exactly in any order of operations, which the chapter counts as total
    internal reflection ("at and past the critical angle"); the direction is d either way. Controls:
    head-on with eta = 1, grazing with eta 1.5 (k < 0) and 1 / 1.5 (k > 0), 30 degrees into glass."""
    T = IDENTITY if public else exact_transform(rng)
    d0 = arr([(1, 0, 0), (0, 0, -1), (0, -1, 0), (-1, 0, 0), (0, 0, 1), truth.incidence_dir(30)])
    n0 = arr([(0, 1, 0)] * 6)
    etas = arr([1.0, 1.0, 1.0, 1.5, 1 / 1.5, 1 / 1.5])
    d, n = t_dir(d0, T), t_dir(n0, T)
    rows = [truth.refract(d[i], n[i], etas[i]) for i in range(len(d))]
    dirs = np.array([r[0] for r in rows])
    strict = np.array([r[1] for r in rows])
    k_zero = np.array([True, True, False, False, False, False])
    tir = strict | k_zero
    return _case("refract", "exactly at the critical angle: grazing rays with eta = 1 (k = 0)", [d, n, etas],
                 [close("directions", dirs, 1e-4, 1e-5, decisive=True),
                  equal("tir", tir, decisive=True, mistakes=[(strict, _REFRACT_CRIT)])],
                 "At and past the critical angle (sin^2 theta_t >= 1, k <= 0) there is no transmitted ray: tir is True.")


def _angle(a, b):
    """Degrees between a and b."""
    return truth.angle_deg(a, b)


def _refract_mistakes(d, n, etas, dirs, tir):
    """Directions of typical mistakes: eta inverted (n2 / n1), and the incoming direction
    passed through under total internal reflection."""
    d64, n64 = d.astype(F64), n.astype(F64)
    rows = [truth.refract(d[i], n[i], 1 / F64(etas[i])) for i in range(len(d))]
    inv, inv_tir = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    differ = np.flatnonzero((np.abs(inv - dirs).max(axis=-1) > 1e-6) & ~tir & ~inv_tir)
    if np.all(etas < 1):
        way = "entering the denser medium (eta = n1 / n2 < 1) the ray must bend toward the normal; yours bends away from it"
    elif np.all(etas > 1):
        way = "leaving the denser medium (eta = n1 / n2 > 1) the ray must bend away from the normal; yours bends toward it"
    else:
        way = "entering glass it must bend toward the normal and leaving glass away from it"
    if len(differ):
        i = differ[0]
        way += (f" (at {_angle(-d64[i], n64[i]):.1f} degrees of incidence: expected {_angle(dirs[i], -n64[i]):.1f} "
                f"degrees from -n, got {_angle(inv[i], -n64[i]):.1f})")
    eta_text = ("the ray bends the wrong way, as with eta inverted (n2 / n1): " + way +
                "; eta = n1 / n2 is the index of the medium the ray comes from over the one it enters (air to glass 1 / 1.5)")
    more = [(np.array([truth.refract_mistake(d[i], n[i], etas[i], v, unit_)[0] for i in range(len(d))]), says)
            for v, says in _REFRACT_MORE.items() for unit_ in (False, True)]
    return [(inv, eta_text),
            (np.where(tir[:, None], 0.0, dirs), "under total internal reflection you returned a zero direction: "
                                                "return the mirror direction reflect(d, n) there (and tir = True)"),
            (np.where(tir[:, None], d64, dirs), "under total internal reflection you returned the incoming direction d: "
                                                 "return the mirror direction reflect(d, n) there (and tir = True)"),
            *more]


def _refract(rng, public):
    out = []
    hint = ("cos_i = -d.n, k = 1 - eta^2 (1 - cos_i^2); k < 0 is total internal reflection (return the mirror "
            "direction); else t = eta d + (eta cos_i - sqrt(k)) n, eta = n1 / n2.")
    if public:
        d = arr([truth.incidence_dir(a) for a in (0, 30, 60, 80)]); n = arr([(0, 1, 0)] * 4)
        out.append(_refract_case("air to glass at 0, 30, 60, 80 degrees", d, n, 1 / 1.5, hint, weight=2))
        out.append(_refract_case("glass to air below the critical angle", d[:2], n[:2], 1.5, hint, weight=2))
        crit = truth.critical_angle_deg(1.5)
        d = arr([truth.incidence_dir(a) for a in (crit, crit + math.degrees(0.05), 60, 85)]); n = arr([(0, 1, 0)] * 4)
        out.append(_refract_case("glass to air at and beyond the critical angle", d, n, 1.5,
                                 "Past the critical angle k < 0: tir is True and the direction is the mirror one "
                                 "(exactly at the critical angle either answer is accepted).", weight=3, either_margin=1e-9))
        out.append(_refract_case("eta per ray", d[2:], n[2:], arr([1 / 1.33, 1.1]), hint))
        d = arr([truth.incidence_dir(a) for a in (0, 30, 60, 80)]); n = arr([(0, 1, 0)] * 4)
        out.append(_refract_case("glass to air on both sides of the critical angle", d, n, 1.5,
                                 "Below the critical angle (41.8 degrees for glass to air) the ray refracts, tir False; "
                                 "beyond it k < 0: tir True and the mirror direction."))
    # d and n only nearly unit length (the function normalises them): lengths 1 +- 2^-7, exact
    T = IDENTITY if public else exact_transform(rng)
    d0 = arr([truth.incidence_dir(a) for a in (0, 30, 60, 30, 60)]); n0 = arr([(0, 1, 0)] * 5)
    dl, nl = arr([1 + 2 ** -7, 1 - 2 ** -7, 1 + 2 ** -7, 1, 1 - 2 ** -7]), arr([1 - 2 ** -7, 1, 1 + 2 ** -7, 1 + 2 ** -7, 1])
    d, n = t_dir(d0, T) * dl[:, None], t_dir(n0, T) * nl[:, None]
    etas = arr([1 / 1.5, 1 / 1.5, 1 / 1.5, 1.5, 1.5])
    rows = [truth.refract_normalising(d[i], n[i], etas[i]) for i in range(5)]
    dirs, tir = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    says = ("d or n is not unit length here, and the answer is the formula's with d, n or both as given: normalise "
            "both d and n first (a computed normal is only nearly unit length)")
    raw = [np.array([truth.refract_normalising(d[i], n[i], etas[i], r, u)[0] for i in range(5)])
           for r in (True, "d", "n") for u in (False, True)]
    out.append(_case("refract", "d and n only nearly unit length", [d, n, etas],
                     [close("directions", dirs, 1e-4, 1e-5, decisive=True, mistakes=[(m, says) for m in raw]),
                      equal("tir", tir, decisive=True)],
                     "refract normalises d and n itself: a caller may pass vectors that are only close to unit length."))
    out.append(_refract_critical_case(rng, public))
    for k in range(1 if public else LIMITS.hidden_cases):
        dt = [F64, F32][k % 2]
        d, n = _optics_dirs(rng, 16, dt)
        eta = float(rng.choice([1 / 1.5, 1.5, 1 / 1.33, 1.33, 2.4]))
        rows = [truth.refract(d[i], n[i], eta) for i in range(len(d))]
        keep = np.array([r[2] > 1e-3 for r in rows])
        out.append(_refract_case(f"random directions, eta {eta:.3g}, {np.dtype(dt).name}", d[keep], n[keep], eta, hint))
    return out


_FRESNEL_UNSQUARED = "the amplitude ratios were averaged without squaring them: R = (rs^2 + rp^2) / 2"
_FRESNEL_ONE = ("the answer is that of only one polarisation (Rs alone or Rp alone): either the other was left out, "
                "or its formula was written so that it equals this one (check how n1, n2 and the two cosines pair up); "
                "R = (Rs + Rp) / 2 with r_s = (n1 cos_i - n2 cos_t) / (n1 cos_i + n2 cos_t) and "
                "r_p = (n1 cos_t - n2 cos_i) / (n1 cos_t + n2 cos_i)")
_FRESNEL_MORE = [
    ("cos_t_is_cos_i", "cos_t = cos_i: the transmitted angle comes from Snell's law, "
                       "cos_t = sqrt(1 - (n1 / n2)^2 (1 - cos_i^2))"),
    ("eta_not_squared", "n1 / n2 is not squared in Snell's law: sin_t^2 = (n1 / n2)^2 (1 - cos_i^2)"),
    ("no_square", _FRESNEL_UNSQUARED), ("rs_plus_rp", _FRESNEL_UNSQUARED), ("rs_minus_rp", _FRESNEL_UNSQUARED),
    ("no_tir", "NaN past the critical angle (the square root of a negative 1 - sin_t^2): there the light is "
               "totally reflected, R = 1"),
    ("rs_only", _FRESNEL_ONE), ("rp_only", _FRESNEL_ONE),
    ("rp_numerator_copied", "r_p's numerator is r_s's (n1 cos_i - n2 cos_t): r_p = (n1 cos_t - n2 cos_i) / "
                            "(n1 cos_t + n2 cos_i), the cosines swapped against r_s"),
    ("sum", "Rs + Rp is twice the reflectance: R = (Rs + Rp) / 2"),
    ("tir_zero", "0 under total internal reflection: all the light is reflected there, R = 1"),
    ("sin_is_cos", "sin_t^2 was computed from cos_i^2: Snell's law gives sin_t^2 = (n1 / n2)^2 sin_i^2 = "
                   "(n1 / n2)^2 (1 - cos_i^2)"),
    ("clamp_only", "NaN at grazing incidence past the critical angle (cos_i = cos_t = 0 gives 0 / 0): mask total "
                   "internal reflection, R = 1 where sin_t^2 >= 1, rather than rely on clamping cos_t to 0")]
_SCHLICK_R0 = "R0 is not squared: R0 = ((n1 - n2) / (n1 + n2))^2"
_SCHLICK_MORE = [
    ("cos_not_complemented", "cos^5 in place of (1 - cos)^5: R = R0 + (1 - R0) (1 - cos)^5"),
    ("cos_t_eta_inverted", "the transmitted cosine was computed with n2 / n1: sin_t = (n1 / n2) sin_i, so "
                           "cos_t = sqrt(1 - (n1 / n2)^2 (1 - cos_i^2))"),
    ("incident_tir", None),
    ("power_four", "(1 - cos)^4: Schlick's power is 5, R = R0 + (1 - R0) (1 - cos)^5"),
    ("cos_t_no_sqrt", "leaving glass you used cos^2 of the transmitted angle, 1 - sin_t^2, as its cosine: "
                      "cos_t = sqrt(1 - sin_t^2)"),
    ("no_tir", "NaN past the critical angle (the square root of a negative 1 - sin_t^2): under total internal "
               "reflection there is no transmitted ray and R = 1"),
    ("r0_not_squared", _SCHLICK_R0), ("r0_signed", _SCHLICK_R0),
    ("r0_times", "that is R0 + R0 (1 - cos)^5: the weight is 1 - R0, R = R0 + (1 - R0) (1 - cos)^5"),
    ("transmitted_always", "the transmitted cosine was used entering glass too: use it only leaving glass "
                           "(n1 > n2); entering, use cos_i"),
    ("sin_is_cos", "sin_t^2 was computed from cos_i^2: Snell's law gives sin_t^2 = (n1 / n2)^2 sin_i^2 = "
                   "(n1 / n2)^2 (1 - cos_i^2)")]


def _fresnel_like(ex, fn, rng, public):
    out = []
    hint = ("Exact Fresnel: cos_t from Snell, Rs = ((n1 cos_i - n2 cos_t)/(n1 cos_i + n2 cos_t))^2, "
            "Rp = ((n1 cos_t - n2 cos_i)/(n1 cos_t + n2 cos_i))^2, R = (Rs + Rp)/2, and 1 under total internal reflection."
            if ex == "fresnel_dielectric" else
            "R0 + (1 - R0)(1 - cos)^5 with R0 = ((n1 - n2)/(n1 + n2))^2; leaving glass (n1 > n2) use cos of the "
            "transmitted angle, and return 1 under total internal reflection.")

    def mk(name, cos_i, n1, n2, weight=1.0):
        if np.ndim(n1) or np.ndim(n2):  # per-element indices (fresnel_dielectric: arrays that broadcast)
            rows = list(zip(*(np.broadcast_to(x, np.shape(cos_i)).tolist() for x in (cos_i, n1, n2))))
            exp = [fn(c, a, b)[0] for c, a, b in rows]
            mis = [([fn(c, b, a)[0] for c, a, b in rows], "that is the reflectance with n1 and n2 swapped: n1 is the "
                                                         "medium the ray comes from, n2 the one it enters")]
            mis += [([truth.fresnel_mistake(c, a, b, v) for c, a, b in rows], says) for v, says in _FRESNEL_MORE]
            return _case(ex, name, [arr(cos_i), arr(n1), arr(n2)], [close("reflectance", exp, 1e-5, 1e-6, mistakes=mis)],
                         hint + " n1 and n2 may be arrays (one per element): compute elementwise, no Python if.",
                         weight=weight)
        exp = [fn(c, n1, n2)[0] for c in cos_i]
        mis = [([fn(c, n2, n1)[0] for c in cos_i], "that is the reflectance with n1 and n2 swapped: n1 is the "
                                                  "medium the ray comes from, n2 the one it enters")]
        if ex == "schlick" and n1 > n2:  # here swapping n1 and n2 gives the incident-cosine formula
            mis = [([truth.schlick_incident(c, n1, n2) for c in cos_i],
                    "that is Schlick with the incident cosine (which is also what n1 and n2 swapped gives): leaving "
                    "glass (n1 > n2) use cos of the transmitted angle, with n1 the medium the ray comes from, and 1 "
                    "under total internal reflection")]
        elif ex == "schlick":
            mis.insert(0, ([truth.schlick_incident(c, n1, n2) for c in cos_i], "that is Schlick with the incident cosine; leaving "
                                                                   "glass (n1 > n2) use cos of the transmitted angle, "
                                                                   "and 1 under total internal reflection"))
        more = _FRESNEL_MORE if ex == "fresnel_dielectric" else _SCHLICK_MORE
        fm = truth.fresnel_mistake if ex == "fresnel_dielectric" else truth.schlick_mistake
        # the incident cosine with 1 under total internal reflection: told as the plain incident cosine
        mis += [([fm(c, n1, n2, v) for c in cos_i], mis[0][1] if v == "incident_tir" else says) for v, says in more]
        return _case(ex, name, [arr(cos_i), n1, n2], [close("reflectance", exp, 1e-5, 1e-6, mistakes=mis)], hint, weight=weight)

    if public:
        crit_cos = math.sqrt(1 - (1 / 1.5) ** 2)
        out.append(mk("air to glass", [1.0, 0.8, 0.5, 0.1, 0.0], 1.0, 1.5, weight=2))
        out.append(mk("inside glass, below the critical angle", [1.0, 0.95, 0.85, crit_cos + 0.01], 1.5, 1.0, weight=3))
        out.append(mk("inside glass, beyond the critical angle", [crit_cos - 0.01, 0.5, 0.2, 0.0, 1.0], 1.5, 1.0, weight=3))
    for k in range(1 if public else LIMITS.hidden_cases):
        # hidden: the first batch leaves the denser medium (the transmitted cosine, total internal reflection)
        pairs = [(1.0, 1.5), (1.33, 1.0), (1.0, 2.4), (1.5, 1.33)] if public or k else [(1.33, 1.0), (1.5, 1.33)]
        n1, n2 = pairs[int(rng.integers(len(pairs)))]
        cos_i = rng.uniform(0, 1, 12)
        crit = math.sqrt(max(0.0, 1 - (n2 / n1) ** 2)) if n1 > n2 else -1
        cos_i = cos_i[np.abs(cos_i - crit) > 1e-3]
        if not public and n1 > n2:
            cos_i = np.r_[cos_i, 0.0]  # and grazing incidence, beyond the critical angle
        out.append(mk(f"random angles, n1={n1}, n2={n2}", cos_i, n1, n2))
    if ex == "fresnel_dielectric":  # the spec: n1 and n2 are numbers or arrays that broadcast
        pairs = arr([(1.0, 1.5), (1.5, 1.0), (1.0, 2.4), (1.33, 1.0), (1.5, 1.33), (1.5, 1.0)])
        if not public:
            pairs = pairs[rng.permutation(len(pairs))]
        cos_i = arr([0.9, 0.95, 0.5, 0.3, 0.7, 0.0]) if public else rng.uniform(0.05, 1, 6)
        crit = np.sqrt(np.maximum(0.0, 1 - (pairs[:, 1] / pairs[:, 0]) ** 2))
        cos_i = np.where(np.abs(cos_i - crit) > 1e-3, cos_i, cos_i + 0.01)
        out.append(mk("n1 and n2 per element (arrays)", cos_i, pairs[:, 0], pairs[:, 1]))
    return out


def _fresnel_dielectric(rng, public):
    return _fresnel_like("fresnel_dielectric", truth.fresnel, rng, public)


def _schlick(rng, public):
    return _fresnel_like("schlick", truth.schlick, rng, public)


# ---------------------------------------------------------------- 06 boxes and BVH

_INVERSE_SIGNED = ("the sign of zero was lost: 1 / -0.0 is -inf (plain 1 / d under np.errstate keeps it; "
                   "np.where(d == 0, inf, ...) does not)")
_INVERSE_NEGATED = "every value has the wrong sign: the inverse is 1 / d"
_INVERSE_DTYPE = ("the result is float64 for float32 directions: compute in the input dtype (a float64 array or "
                  ".astype(np.float64) in the arithmetic promotes it)")


def _inverse_mistakes(d, exp, dt):
    """Inverses that typical mistakes give for directions ``d`` (expected ``exp``, dtype ``dt``)."""
    d = arr(d)
    zero = d == 0
    fix = "1 / 0.0 is +inf and 1 / -0.0 is -inf: use plain 1 / d under np.errstate(divide='ignore')"
    out = [(np.where(exp == -INF, INF, exp), _INVERSE_SIGNED),
           (np.abs(exp), "the sign was lost: 1 / |d| is positive everywhere; the inverse is 1 / d, and 1 / -0.0 is -inf"),
           (np.where(zero, 0.0, exp), "the zeros got an inverse of 0: " + fix + " (with np.divide(..., where=d != 0), "
                                      "start out at out=np.copysign(np.inf, d))"),
           (d, "you returned d itself: the inverse is 1 / d"),
           (np.where(zero, np.nan, exp), "the zeros got NaN (0 * inf is NaN, and np.sign(0) is 0): " + fix)]
    for big in (1e6, 1e8, 1e10, 1e12, 1e15, 1e20, 1e30, float(np.finfo(dt).max)):
        says = f"the zeros got a finite inverse ({big:.3g}): a ray parallel to a slab needs an infinite one; " + fix
        out += [(np.where(zero, big, exp), says), (np.where(zero, np.copysign(big, d), exp), says)]
        if big <= 1e30:
            with np.errstate(divide="ignore"):
                out.append((1 / (d + 1 / big), says))  # 1 / (d + a tiny number)
    return out


def _safe_inverse(rng, public):
    ex = "safe_inverse"
    out = []
    hint = "1 / d, with +inf for 0.0 and -inf for -0.0 (np.divide with where=, or np.errstate); keep the dtype."
    if public:
        d = arr([(0.0, -0.0, 2.0), (-4.0, 0.5, -0.0), (1e-3, -1e-3, 3.0)])
        for dt in (F64, F32):
            dd = d.astype(dt)
            exp = np.array([[truth.inverse(x, dt) for x in row] for row in dd])
            out.append(_case(ex, f"zeros of both signs, {np.dtype(dt).name}", [dd],
                             [close("inverse", exp, 1e-6, 0, dtype=np.dtype(dt).name, mistakes=_inverse_mistakes(dd, exp, dt),
                                    negated=_INVERSE_NEGATED, dtype_says=_INVERSE_DTYPE if dt == F32 else _F32_SAYS("directions"))],
                             hint, weight=2))
    for k in range(1 if public else LIMITS.hidden_cases):
        dd = unit(rng, 8)
        dd[rng.random((8, 3)) < 0.3] = 0.0
        dd[rng.random((8, 3)) < 0.15] = -0.0
        dt = F32 if not public and k == 1 else F64  # a hidden float32 batch: the dtype is kept there too
        dd = dd.astype(dt)
        exp = np.array([[truth.inverse(x, dt) for x in row] for row in dd])
        extra = ({"dtype": "float32", "dtype_says": _INVERSE_DTYPE} if dt == F32 else
                 {"dtype": "float64", "dtype_says": _F32_SAYS("directions")})
        out.append(_case(ex, f"random directions with zeros {k}" + (", float32" if dt == F32 else ""), [dd],
                         [close("inverse", exp, 1e-6, 0, mistakes=_inverse_mistakes(dd, exp, dt),
                                negated=_INVERSE_NEGATED, **extra)], hint))
    return out


def _aabb_case(name, o, d, lo, hi, hint, kw=None, weight=1.0, dtype=F64):
    o, d, lo, hi = (arr(x, dtype) for x in (o, d, lo, hi))
    inv = np.array([[truth.inverse(x, dtype) for x in row] for row in d.reshape(-1, 3)]).reshape(d.shape).astype(dtype)
    t_min, t_max = (kw or {}).get("t_min", 0.0), (kw or {}).get("t_max", INF)
    shape = np.broadcast_shapes(o.shape, lo.shape)[:-1]
    ob, db, lb, hb = (np.broadcast_to(x, shape + (3,)).reshape(-1, 3) for x in (o, d, lo, hi))
    rows = [truth.slab(ob[i], db[i], lb[i], hb[i], t_min, t_max) for i in range(len(ob))]
    hit = np.array([r[0] for r in rows]).reshape(shape)
    te = np.array([r[1] for r in rows]).reshape(shape); tx = np.array([r[2] for r in rows]).reshape(shape)
    te_c, tx_c = np.maximum(te, t_min), np.minimum(tx, t_max)
    mh, me, mx = _aabb_mistakes(o, inv, lo, hi, t_min, t_max, dtype)
    # a t_enter that is the expected t_exit (or the other way round) is told as a swap, not named
    me = [m for m in me if not np.allclose(m[0][hit], tx[hit])]
    mx = [m for m in mx if not np.allclose(m[0][hit], te[hit])]
    fields = [equal("hit", hit, decisive=True, mistakes=mh),
              close("t_enter", np.where(hit, te, INF), 1e-5, 1e-6, where="hit", any_of=[np.where(hit, te_c, INF)], mistakes=me),
              close("t_exit", np.where(hit, tx, INF), 1e-5, 1e-6, where="hit", any_of=[np.where(hit, tx_c, INF)], mistakes=mx)]
    return _case("intersect_aabb", name, [o, inv, lo, hi], fields, hint, kwargs=kw, weight=weight)


_AABB = {
    "swapped_planes": "the near and far planes of each slab are swapped (enter came from the far planes, exit from the "
                      "near ones): for inv_d >= 0 the near plane is box_min, for inv_d < 0 it is box_max",
    "no_swap": "the near and far planes were not swapped for negative direction components: per axis near = "
               "min(t0, t1) and far = max(t0, t1)",
    "divides": "t was computed as (box - o) / inv_d: inv_directions is already 1 / d, so multiply, t = (box - o) * inv_d",
    "exit_max": "exit is the largest far-plane t: the ray leaves the box at the first slab it leaves, exit = the "
                "minimum over the axes of the far planes",
    "nan": "0 * inf = NaN (an origin on a slab plane with a zero direction component), and np.maximum / np.minimum "
           "pass NaN on, so the box is missed: use np.fmax / np.fmin, which ignore NaN (or replace the NaN)",
    "range": "t_min and t_max were ignored: hit = max(enter, t_min) <= min(exit, t_max)",
    "no_t_max": "t_max was ignored (a box beyond t_max is no hit): hit = max(enter, t_min) <= min(exit, t_max)",
    "no_t_min": "t_min was ignored (enter is not clamped to it, so a box behind t_min counts): "
                "hit = max(enter, t_min) <= min(exit, t_max)",
    "strict": "a ray that starts inside the box (enter < t_min) was missed: clamp enter first, "
              "hit = max(enter, t_min) <= min(exit, t_max)",
    "lt": "a ray that only touches the box (max(enter, t_min) equal to min(exit, t_max)) was missed: boundaries "
          "count, hit = max(enter, t_min) <= min(exit, t_max), with <=",
    "no_ize": "these rays graze the box edge and rounding makes exit a hair smaller than enter: scale exit by "
              "1 + 2 gamma(3) (Ize 2013) so they are not missed"}


def _aabb_mistakes(o, inv, lo, hi, t_min, t_max, dtype):
    """(hit, t_enter, t_exit) mistakes of typical slab tests, each computed as the mistaken code
    does, in the case's dtype (elementwise, correctly rounded: the same on every CPU)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        t0, t1 = (lo - o) * inv, (hi - o) * inv
        sb = np.signbit(inv)
        near, far = np.where(sb, t1, t0), np.where(sb, t0, t1)
        eps = np.finfo(dtype).eps / 2
        ize = dtype(1 + 2 * (3 * eps / (1 - 3 * eps)))
        tmin, tmax = dtype(t_min), dtype(t_max)

        def run(nr, fr, enter=np.fmax, leave=np.fmin, scale=True, rule="ref"):
            te = enter(enter(nr[..., 0], nr[..., 1]), nr[..., 2])
            tx = leave(leave(fr[..., 0], fr[..., 1]), fr[..., 2])
            tx = tx * ize if scale else tx
            hit = {"ref": np.maximum(te, tmin) <= np.minimum(tx, tmax), "range": te <= tx,
                   "no_t_max": np.maximum(te, tmin) <= tx, "no_t_min": te <= np.minimum(tx, tmax),
                   "strict": (te > tmin) & (te <= np.minimum(tx, tmax)),
                   "strict_eq": (te >= tmin) & (te <= np.minimum(tx, tmax)),
                   "lt": np.maximum(te, tmin) < np.minimum(tx, tmax)}[rule]
            return hit, te.astype(F64), tx.astype(F64)

        d0, d1 = (lo - o) / inv, (hi - o) / inv
        runs = [("swapped_planes", run(far, near)), ("no_swap", run(t0, t1)),
                ("divides", run(np.where(sb, d1, d0), np.where(sb, d0, d1))),
                ("exit_max", run(near, far, leave=np.fmax)), ("exit_max", run(near, far, leave=np.maximum)),
                ("nan", run(near, far, np.maximum, np.minimum)), ("range", run(near, far, rule="range")),
                ("no_t_max", run(near, far, rule="no_t_max")), ("no_t_min", run(near, far, rule="no_t_min")),
                ("strict", run(near, far, rule="strict")), ("strict", run(near, far, rule="strict_eq")),
                ("no_ize", run(near, far, scale=False)), ("lt", run(near, far, rule="lt"))]
    return ([(r[0], _AABB[k]) for k, r in runs], [(r[1], _AABB[k]) for k, r in runs], [(r[2], _AABB[k]) for k, r in runs])


def _graze_rays(rng, n, dtype):
    """Rays that touch a box edge in exact arithmetic but whose naive float slab test says miss."""
    found = []
    lo, hi = arr((0.1, 0.2, 0.3), dtype), arr((0.7, 1.1, 0.9), dtype)
    tries = 0
    while len(found) < n and tries < 20000:
        tries += 1
        z = rng.uniform(0.35, 0.85)
        e = np.array([float(lo[0]), float(lo[1]), z])
        dd = np.array([rng.uniform(0.2, 1), -rng.uniform(0.2, 1), rng.uniform(-0.1, 0.1)])
        o = (e - dd * rng.uniform(1, 50)).astype(dtype)
        d = dd.astype(dtype)
        hit, te, tx = truth.slab(o, d, lo, hi, 0.0, INF)
        if not hit:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = (dtype(1) / d)
            t0, t1 = (lo - o) * inv, (hi - o) * inv
        if np.minimum(t0, t1).max() <= np.maximum(t0, t1).min():
            continue  # naive test already hits: not interesting
        g3 = 3 * np.finfo(dtype).eps / 2 / (1 - 3 * np.finfo(dtype).eps / 2)
        if np.minimum(t0, t1).max() > np.maximum(t0, t1).min() * (1 + 2 * g3):
            continue  # beyond what the documented scaling guarantees
        found.append((o, d))
    return found, lo, hi


def _intersect_aabb(rng, public):
    out = []
    hint = ("Slab test: t0 = (min - o) * inv_d, t1 = (max - o) * inv_d per axis; enter = max(min(t0, t1)), "
            "exit = min(max(t0, t1)); hit if max(enter, t_min) <= min(exit, t_max). Avoid NaN from 0 * inf.")
    lo, hi = arr([(-1, -1, -6)]), arr([(1, 1, -4)])
    edges = [
        ("hit from outside", (0, 0, 0), (0, 0, -1), {}, hint),
        ("miss", (0, 3, 0), (0, 0, -1), {}, hint),
        ("origin inside the box", (0, 0, -5), (0.3, 0.1, -1), {}, "Inside the box enter < 0 <= exit: still a hit."),
        ("box behind the origin", (0, 0, 0), (0, 0, 1), {}, "exit < t_min: a miss."),
        ("zero direction component inside the slab", (0.5, 0, 0), (0, 0, -1), {}, "inv_d = inf: the slab covers all t when o is inside it."),
        ("zero direction component outside the slab", (3, 0, 0), (0, 0, -1), {}, "inv_d = inf and o outside the slab: no t works, a miss."),
        ("origin on a slab plane, zero component (NaN trap)", (1, 0, 0), (0, 0, -1), {},
         "(max - o) * inv_d = 0 * inf = NaN; treat it so the box is still hit (e.g. replace NaN, or compare so NaN is ignored)."),
        ("origin on a slab plane, -0.0 component", (0, -1, 0), (0, -0.0, -1), {},
         "-0.0 gives inv_d = -inf; 0 * -inf = NaN again; the box is still hit."),
        ("t_max before the box", (0, 0, 0), (0, 0, -1), {"t_max": 3.0}, "enter > t_max: a miss."),
        ("t_min beyond the box", (0, 0, 0), (0, 0, -1), {"t_min": 7.0}, "exit < t_min: a miss."),
        # touching rays: max(enter, t_min) == min(exit, t_max) exactly, so only <= counts them
        ("leaving from a face of the box (enter = exit = 0)", (1, 0, -5), (1, 0, 0), {},
         "The ray starts on the box's face and leaves at once: max(enter, t_min) = exit = 0, still a hit (<=)."),
        ("t_max exactly at the entry", (0, 0, 0), (0, 0, -1), {"t_max": 4.0},
         "enter = t_max: the box is touched at t_max, a hit (boundaries count, <=)."),
    ]
    for name, o, d, kw, h in edges:
        # control rays, one hit and one miss: a constant answer never passes a case
        ctrl = {3.0: ((0, 0, -3), (0, 0, -1)), 4.0: ((0, 0, -3), (0, 0, -1)), 7.0: ((0, 0, 5), (0, 0, -1))}.get(
            kw.get("t_max", kw.get("t_min")), ((0, 0, 0), (0, 0, -1))), ((0, 3, 0), (0, 0, -1))
        assert [truth.slab(*c, lo[0], hi[0], kw.get("t_min", 0.0), kw.get("t_max", INF))[0] for c in ctrl] == [True, False]
        if "t_max" in kw:  # and a box behind the ray: a test that ignores t_min as well as t_max is told apart
            ctrl += (((0, 0, -8), (0, 0, -1)),)
        # hidden: the same edge moved by an exact transform (axes permuted and flipped, scaled, shifted)
        T = IDENTITY if public else exact_transform(rng)
        a, b = t_point(lo, T), t_point(hi, T)
        rays_o, rays_d = t_point([o, *(c[0] for c in ctrl)], T), t_dir([d, *(c[1] for c in ctrl)], T)
        kw = {key: v * T[2] for key, v in kw.items()}
        out.append(_aabb_case(name, rays_o, rays_d, np.minimum(a, b), np.maximum(a, b), h, kw, weight=2 if public else 1))
    for dt in ((F64, F32) if public else (F32,)):  # hidden too: grazing rays are the chapter's point
        if True:
            found, glo, ghi = _graze_rays(rng, 8, dt)
            if found:
                found.append((arr((5, 5, 5), dt), arr((1, 0, 0), dt)))  # and a miss
                found.append((arr((-1, 0.875, 0.625), dt), arr((1, -0.25, 0), dt)))  # and a clear hit
                o, d = arr([f[0] for f in found], dt), arr([f[1] for f in found], dt)
                out.append(_aabb_case(f"{len(found)} rays grazing an edge, {np.dtype(dt).name}", o, d, glo[None], ghi[None],
                                      "These rays touch the box edge exactly; rounding makes exit a hair smaller than "
                                      "enter. Scale exit by 1 + 2 gamma(3) (Ize 2013) so they are not missed.",
                                      weight=3 if public else 1, dtype=dt))
    if public:
        o = arr([(0, 0, 0), (0.5, 0.5, 0)]); d = arr([(0, 0, -1), (0.1, -0.2, -1)])
        blo = arr([(-1, -1, -6), (0, 0, -3), (5, 5, -5)]); bhi = blo + 1.5
        out.append(_aabb_case("2 rays x 3 boxes (broadcast)", o[:, None], d[:, None], blo[None], bhi[None],
                              "Broadcast (N,1,3) rays against (1,M,3) boxes."))
    for k in range(1 if public else LIMITS.hidden_cases):
        n = 16
        rows = []
        while len(rows) < n:
            c = rng.normal(size=3) * 3; ext = rng.uniform(0.2, 2, 3)
            o = rng.normal(size=3) * 4
            dd = c + rng.normal(size=3) * ext - o
            if rng.random() < 0.2:
                dd[int(rng.integers(3))] = 0.0
            hit, te, tx = truth.slab(o, dd, c - ext, c + ext, 0.0, INF)
            if hit and (tx - max(te, 0)) < 1e-6 * (1 + abs(tx)) or hit != (len(rows) % 2 == 0):
                continue  # near-grazes are rejected; rows alternate hit, miss
            rows.append((o, dd, c - ext, c + ext))
        cols = [arr([r[i] for r in rows]) for i in range(4)]
        out.append(_aabb_case(f"random rays and boxes {k}", *cols, hint))
    return out


def _boxes(rng, n, spread=4.0, size=0.3):
    c = rng.uniform(-spread, spread, size=(n, 3))
    e = rng.uniform(0.02, size, size=(n, 3))
    return c - e, c + e


def _bvh_rays(rng, n, pmin, pmax):
    cent = (pmin + pmax) / 2
    tgt = cent[rng.integers(len(cent), size=n)] + rng.normal(size=(n, 3)) * 0.2
    o = rng.normal(size=(n, 3)) * 2 + np.array([0, 0, 12])
    return o, tgt - o


def _build_bvh(rng, public):
    ex = "build_bvh"
    out = []
    hint = ("Every primitive exactly once in `order`; children at left and left + 1; leaves hold at most "
            "leaf_size primitives (unless their centroids are all equal); each node's box contains its primitives; "
            "split the widest centroid axis.")
    cfg = [("200 boxes, sah", 200, "sah", 4), ("200 boxes, median", 200, "median", 4), ("100 boxes, leaf_size 1", 100, "sah", 1)] \
        if public else [(f"{n} boxes, {m}", n, m, int(rng.integers(1, 6)))
                        for n, m in [(int(rng.integers(50, 300)), "sah"), (int(rng.integers(50, 300)), "median"), (int(rng.integers(20, 90)), "sah")]]
    for name, n, method, leaf in cfg:
        pmin, pmax = _boxes(rng, n)
        o, d = _bvh_rays(rng, 64, pmin, pmax)
        out.append(_case(ex, name, [pmin, pmax], [prop("bvh", "bvh_valid", prim_min=pmin, prim_max=pmax, leaf_size=leaf,
                                                       method=method, rays_o=o, rays_d=d)],
                         hint + " Its traversal cost is compared with the reference BVH's.", kwargs={"method": method, "leaf_size": leaf}))
    if public:
        pmin = np.zeros((0, 3)); pmax = np.zeros((0, 3))
        specials = [("no primitives", pmin, pmax), ("one primitive", arr([(0, 0, 0)]), arr([(1, 1, 1)])),
                    ("10 identical boxes (all centroids equal)", np.zeros((10, 3)), np.ones((10, 3))),
                    ("boxes in a plane, duplicates", *(lambda a: (a, a + arr((0.1, 0.1, 0))))(
                        np.repeat(np.c_[rng.uniform(-1, 1, (12, 2)), np.zeros(12)], 2, axis=0)))]
        for name, a, b in specials:
            out.append(_case(ex, name, [a, b], [prop("bvh", "bvh_valid", prim_min=a, prim_max=b, leaf_size=4, method="sah")],
                             "Zero or one primitive, all-equal centroids and duplicates must all build (no endless recursion).",
                             weight=2))
        # a node below the root whose centroids are all equal (a tree that never splits looks different)
        others = arr([(5 + i, (i % 3) * 0.5, (i % 2) * 0.5) for i in range(10)])
        a, b = np.r_[np.zeros((10, 3)), others], np.r_[np.ones((10, 3)), others + 1]
        out.append(_case(ex, "10 identical boxes beside 10 others", [a, b],
                         [prop("bvh", "bvh_valid", prim_min=a, prim_max=b, leaf_size=4, method="median")],
                         "The identical boxes end up in one node: split it by count, its centroids are all equal.",
                         kwargs={"method": "median", "leaf_size": 4}, weight=2))
    # method="sah" by design: 150 small boxes in one unit cluster and 50 in another nine units away
    # along one axis: every surface-area cut is in the gap, while a cut at the median count goes
    # through the big cluster and leaves a child box that spans the gap (over 3 times the cost)
    ax = 0 if public else int(rng.integers(3))
    c = rng.uniform(0, 1, size=(200, 3))
    c[150:, ax] += 9
    e = rng.uniform(0.01, 0.04, size=(200, 3))
    a, b = c - e, c + e
    gap = _sah_cost(a[:150], b[:150]) + _sah_cost(a[150:], b[150:])
    out.append(_case(ex, "two clusters of 150 and 50 boxes, sah", [a, b],
                     [prop("bvh", "bvh_valid", prim_min=a, prim_max=b, leaf_size=4, method="sah", sah_root=1.5 * gap)],
                     "method='sah' cuts where the surface area heuristic is least: here between the two clusters, "
                     "not at the median count.", kwargs={"method": "sah", "leaf_size": 4}, weight=2))
    # the leaf rule at its boundary, by design: leaf_size boxes make one leaf, leaf_size + 1 must
    # split, and identical boxes are split by count
    leaf = 3 if public else int(rng.integers(1, 6))
    for n, what in ((leaf, "exactly leaf_size boxes: one leaf"), (leaf + 1, "leaf_size + 1 boxes: split"),
                    (2 * leaf + 3, "identical boxes, leaf_size given: split by count")):
        a, b = _boxes(rng, n)
        if "identical" in what:
            a, b = np.repeat(a[:1], n, axis=0), np.repeat(b[:1], n, axis=0)
        out.append(_case(ex, f"{what} ({n} boxes, leaf_size {leaf})", [a, b],
                         [prop("bvh", "bvh_valid", prim_min=a, prim_max=b, leaf_size=leaf, method="median")],
                         "A node with at most leaf_size primitives is a leaf; a node with more is split, by count when "
                         "its centroids are all equal.", kwargs={"method": "median", "leaf_size": leaf}, weight=2))
    # a bad argument: the chapter promises a ValueError for an unknown method. Hidden only (a
    # public case's reference answer is its return value), and the error must name the method
    # or its value (so that any ValueError, "not in my table" say, does not pass). leaf_size < 1
    # is not graded: a builder that does not check it splits forever, and its time-out would
    # cost the learner every case after it.
    if not public:
        a, b = _boxes(rng, 8)
        bad = str(rng.choice(["middle", "surface", "sweep", "object"]))
        out.append(_raises(_case(ex, "an unknown method", [a, b], [],
                                 "A method other than 'sah' or 'median' is a ValueError (check it before building).",
                                 kwargs={"method": bad, "leaf_size": 4}), "ValueError",
                           "the method was not checked: raise ValueError for a method other than 'sah' or 'median', "
                           "before building", match=["method", bad]))
    return out


def _sah_cost(pmin, pmax):
    """Surface area of the boxes' bounding box times their count (elementwise, exact order)."""
    lo, hi = pmin.min(axis=0), pmax.max(axis=0)
    w = hi - lo
    return float(2 * (w[0] * w[1] + w[1] * w[2] + w[2] * w[0]) * len(pmin))


def _raises(case, exc, says, match=None):
    """``case`` expecting the call to raise ``exc`` whose message has one of the words ``match``
    (see :func:`autograder.compare.compare_raises`)."""
    case["raises"], case["raises_says"] = exc, says
    if match:
        case["raises_match"] = list(match)
    return case


def _layers(rng, per_layer=30, layers=10):
    """Ten nearly opaque layers of triangles along -z, deeper than wide: the tree splits them
    by depth, so a walk that prunes by the closest hit so far skips the layers behind the first
    one and a walk that does not visits all of them (several times the work)."""
    tris = []
    for k in range(layers):
        z = -3.0 - 2.0 * k
        for _ in range(per_layer):
            c = np.r_[rng.uniform(-3, 3, 2), z + rng.uniform(-0.1, 0.1)]
            tris.append(c + rng.normal(size=(3, 3)) * [1.2, 1.2, 0.05])
    t = np.array(tris)
    return t[:, 0], t[:, 1], t[:, 2]


def _traversal_setup(rng, n_rays=30):
    v0, v1, v2 = _layers(rng)
    pmin = np.minimum(np.minimum(v0, v1), v2); pmax = np.maximum(np.maximum(v0, v1), v2)
    bvh = truth.median_bvh(pmin, pmax, 4)
    o = np.c_[rng.uniform(-2.5, 2.5, (n_rays, 2)), np.full(n_rays, 1.0)]
    aim = rng.uniform(-2.5, 2.5, (n_rays, 2))
    aim[::6] = np.sign(aim[::6]) * 40  # every sixth ray passes beside the mesh: some misses in every case
    d = np.c_[aim, np.full(n_rays, -6.0)] - o
    tt, uu, vv = truth.triangles_hit_np(o[:, None], d[:, None], v0[None], v1[None], v2[None])
    return bvh, (v0, v1, v2), o, d, tt, uu, vv


def _short_t_max(rng, n):
    """Per-ray t_max for shadow-like queries: t_min = 0.65 skips the first layer (t about 0.57)
    and every fourth ray stops at 0.75, before the second layer (t about 0.86)."""
    t = rng.uniform(0.7, 1.4, n)
    t[::4] = 0.75
    return t


def _ref_counts(bvh, tris, o, d, any_hit=False, t_min=0.0, t_max=None):
    v0, v1, v2 = tris
    all_t = truth.triangles_hit_np(o[:, None], d[:, None], v0[None], v1[None], v2[None])[0].tolist()
    res = []
    for i in range(len(o)):
        tm = INF if t_max is None else float(np.broadcast_to(t_max, (len(o),))[i])

        ti = all_t[i]

        def one(p, ti=ti, tm=tm):
            t = ti[p]
            return float(t) if t_min < t < tm else INF
        res.append(truth.traverse(bvh, o[i], d[i], one, any_hit, tm)[2:])
    return np.array(res, float)


def _walks(bvh, o, d, tt, t_min=0.0, t_max=None, **kw):
    """(t, prim, nodes, prims) per ray of :func:`truth.walk` with the switches ``kw``, from the
    rays' t against every triangle ``tt`` (inf on a miss)."""
    tm = np.broadcast_to(INF if t_max is None else t_max, (len(o),))
    rows = [truth.walk(bvh, o[i], d[i], lambda p, r=tt[i].tolist(): r[p], t_min, float(tm[i]), **kw) for i in range(len(o))]
    return tuple(np.array([r[j] for r in rows]) for j in range(4))


_NO_PRUNE = ("the counts are those of a walk that never prunes by the best t: test each box against the closest t "
             "found so far, not t_max, so the subtrees behind a hit are skipped")
_WALK_COUNTS = {
    "closest_hit": {
        "no_prune": ({"prune": False}, _NO_PRUNE),
        "unordered": ({"ordered": False}, "the counts are those of a walk that does not visit the nearer child first "
                                          "(always the left one first, or the farther one, cost about the same): "
                                          "visit the nearer child first, so the best t shrinks early and prunes the rest"),
        "no_prune_unordered": ({"prune": False, "ordered": False}, _NO_PRUNE)},
    "any_hit": {
        "no_stop": ({"prune": False, "ordered": False}, "the counts are those of a walk that does not stop at the first "
                                                        "hit: a shadow ray is done as soon as one primitive is hit in "
                                                        "(t_min, t_max), leave the loop there"),
        "no_stop_ordered": ({"prune": False}, "the counts are those of a walk that does not stop at the first hit: a "
                                              "shadow ray is done as soon as one primitive is hit in (t_min, t_max), "
                                              "leave the loop there"),
        "no_stop_pruned": ({}, "the counts are those of a walk that does not stop at the first hit: a "
                               "shadow ray is done as soon as one primitive is hit in (t_min, t_max), "
                               "leave the loop there")}}


def _walk_counts(ex, bvh, o, d, tt, t_min, t_max):
    """Mean (nodes, prims) per ray of walks with a typical mistake, and its words: the stats
    check names that mistake only when a learner's counts match them."""
    out = {}
    for name, (kw, says) in _WALK_COUNTS[ex].items():
        for tm in ((t_max, None) if t_max is not None and not kw.get("prune", True) else (t_max,)):
            _, _, nv, pt = _walks(bvh, o, d, tt, t_min, tm, **kw)  # without pruning, boxes against t_max or inf
            out[name + ("" if tm is t_max else "_inf")] = [float(nv.mean()), float(pt.mean()), says]
    return out


_CLOSEST = {
    "first_hit": "that is the first hit the walk finds, not the nearest: keep walking until the stack is empty, "
                 "skipping boxes that start beyond the best t so far",
    "first_prim": "only the first primitive of each leaf was tested: test all of order[first:first + count]",
    "near_only": "only the nearer child was visited: push both children (the nearer one last, so it is popped first)",
    "range": "t_min and t_max were ignored: keep only hits with t_min < t < t_max",
    "keeps_t_max": "a ray that hits nothing in (t_min, t_max) must return t = inf, not t_max",
    "no_t_min": "hits at t <= t_min were kept: keep only hits with t_min < t < t_max",
    "no_t_max": "hits at t >= t_max were kept: start each ray's search from its own t_max, keep only hits with "
                "t_min < t < t_max",
    "slot": "prim is the slot in order, not the primitive: report bvh.order[slot]"}


def _closest_mistakes(bvh, tris, o, d, tt, t_min, t_max, t, prim):
    """(t mistakes, prim mistakes) of typical closest-hit walks; each t exact (mpmath) for the
    triangle the walk picks (the float64 pair test only picks it)."""
    tm = np.broadcast_to(INF if t_max is None else t_max, (len(o),))
    ts, ps = [], []

    def add(_, pv, key):
        tv = [truth.triangle_hit(o[i], d[i], tris[0][q], tris[1][q], tris[2][q], 0, INF)[0] if q >= 0 else INF
              for i, q in enumerate(pv)]
        ts.append((arr(tv), _CLOSEST[key])); ps.append((pv, _CLOSEST[key]))
    for key, kw in (("first_hit", {"stop": "leaf_hit"}), ("first_hit", {"stop": "hit"}),
                    ("first_prim", {"first_prim_only": True}), ("near_only", {"near_only": True}),
                    ("near_only", {"near_only": True, "raw_order": True})):
        tv, pv, _, _ = _walks(bvh, o, d, tt, t_min, t_max, **kw)
        add(np.where(pv >= 0, tv, INF), pv, key)
    if t_min > 0 or t_max is not None:
        near = np.where(tt > 0, tt, INF)
        pv = np.where(np.isfinite(near.min(axis=1)), np.argmin(near, axis=1), -1)
        add(near.min(axis=1), pv, "range")
        tmc = tm[:, None]
        for key, ok in (("no_t_min", (tt > 0) & (tt < tmc)), ("no_t_max", tt > t_min)):
            sel = np.where(ok, tt, INF)
            pv = np.where(np.isfinite(sel.min(axis=1)), np.argmin(sel, axis=1), -1)
            add(sel.min(axis=1), pv, key)
        tv, pv, _, _ = _walks(bvh, o, d, tt, t_min, t_max, accept_min=0.0)  # boxes from t_min, hits from 0
        add(np.where(pv >= 0, tv, INF), pv, "no_t_min")
        tv, pv, _, _ = _walks(bvh, o, d, tt, t_min, None)  # the search from inf
        add(np.where(pv >= 0, tv, INF), pv, "no_t_max")
        ts.append((np.where(prim >= 0, t, tm), _CLOSEST["keeps_t_max"]))
    slot = np.argsort(np.asarray(bvh["order"]))
    ps.append((np.where(prim >= 0, slot[np.maximum(prim, 0)], -1), _CLOSEST["slot"]))
    return ts, ps


def _closest_hit(rng, public):
    ex = "closest_hit"
    out = []
    hint = ("Walk the tree with a per-ray stack, nearer child first: skip nodes whose box the ray misses or enters "
            "beyond the current closest t, test the primitives order[first:first + count] of leaves, keep the nearest t in (t_min, t_max); "
            "report prim = order[...] (the primitive index), and count the work.")
    for k in (0, 1):  # hidden too: the full-range case tells a farther-first walk by its counts
        bvh, tris, o, d, tt, uu, vv = _traversal_setup(rng)
        tt_all = tt
        kw = {} if k == 0 else {"t_min": 0.65, "t_max": _short_t_max(rng, len(o))}
        t_min, t_max = kw.get("t_min", 0.0), kw.get("t_max", INF)
        tt = np.where((tt > t_min) & (tt < np.broadcast_to(t_max, (len(o),))[:, None]), tt, INF)
        prim = np.argmin(tt, axis=1)
        prim = np.where(np.isfinite(tt[np.arange(len(o)), prim]), prim, -1)
        # the float64 pair test picks the triangle; its t, u, v come exact from mpmath
        exact = [truth.triangle_hit(o[i], d[i], tris[0][p], tris[1][p], tris[2][p], 0, INF)[:3] if p >= 0 else (INF, 0.0, 0.0)
                 for i, p in enumerate(prim)]
        t, u, v = (arr([e[j] for e in exact]) for j in range(3))
        ref = _ref_counts(bvh, tris, o, d, False, t_min, None if k == 0 else t_max)
        name = f"{len(tris[0])} triangles in layers, {len(o)} rays" + ("" if k == 0 else ", t_min and per-ray t_max")
        tmx = None if k == 0 else t_max
        mt, mp = _closest_mistakes(bvh, tris, o, d, tt_all, t_min, tmx, t, prim) if public else ([], [])
        walks = _walk_counts(ex, bvh, o, d, tt_all, t_min, tmx) if public else {}
        out.append(_case(ex, name, [{"__bvh__": bvh}, o, d, {"__tri_intersector__": {"v0": tris[0], "v1": tris[1], "v2": tris[2]}}],
                         [close("t", t, 1e-9, 1e-12, decisive=True, mistakes=mt), equal("prim", prim, mistakes=mp),
                          close("u", u, 1e-9, 1e-12, where="t"), close("v", v, 1e-9, 1e-12, where="t"),
                          prop("stats", "traversal_counts", ref_nodes=float(ref[:, 0].mean()), ref_prims=float(ref[:, 1].mean()),
                               n_prims=len(tris[0]), n_nodes=len(bvh["left"]), n_rays=len(o), walks=walks)],
                         hint, kwargs=kw, weight=3))
    return out


_ANY_NONE = ("every ray was reported as a miss, though some hit in (t_min, t_max): no hit was accepted at all, as "
             "when the range is empty for every ray (t_max passed where t_min goes, or one t_max for all rays) or a "
             "box test never passes; check that t_min and each ray's own t_max reach the tests in their places")
_ANY = {
    "leaf_box": "a leaf whose box the ray hits was taken for a hit: test its primitives, a hit is a primitive hit "
                "in (t_min, t_max)",
    "leaf": "the walk stopped after the first leaf it reached: go on with the other subtrees until a primitive is "
            "hit (or the stack is empty)",
    "t_max": "t_max was ignored: a hit beyond t_max (past the light) does not count; count only t_min < t < t_max",
    "t_min": "hits at t <= t_min were counted: count only t_min < t < t_max",
    "t_max_min": "every ray used the smallest t_max: t_max is per ray, compare each ray's hits with its own t_max[i]"}


_ANY_INDEX = ("hit holds integers that are -1 exactly where the rays miss, primitive indices: return a boolean mask, "
              "True where a ray is blocked (prim >= 0)")


def _any_mistakes(bvh, o, d, tt, t_min, t_max):
    """Hit answers of typical any-hit mistakes (walks that stop too early, ranges mishandled)."""
    out = []
    for key, kw in (("leaf_box", {"stop": "leaf_box"}), ("leaf", {"stop": "leaf"}), ("leaf", {"stop": "leaf", "ordered": False})):
        _, pv, _, _ = _walks(bvh, o, d, tt, t_min, t_max, **kw)
        tv = _walks(bvh, o, d, tt, t_min, t_max, **kw)[0]
        out.append(((pv >= 0) | (tv == 0) if key == "leaf_box" else pv >= 0, _ANY[key]))
    if t_max is not None:
        tm = np.broadcast_to(t_max, (len(o),))[:, None]
        out += [(np.any(np.isfinite(tt) & (tt > t_min), axis=1), _ANY["t_max"]),
                (np.any((tt > t_min) & (tt < np.min(t_max)), axis=1), _ANY["t_max_min"])]
        if t_min > 0:  # hits from 0 on, with boxes tested from 0 or from t_min
            out += [(np.any((tt > 0) & (tt < tm), axis=1), _ANY["t_min"]),
                    (_walks(bvh, o, d, tt, t_min, t_max, stop="hit", accept_min=0.0)[1] >= 0, _ANY["t_min"])]
    return out


def _overlapping(rng, n_tris=64, n_rays=16):
    """Big triangles at random depths and tilts that every ray (but a few misses beside them)
    crosses, their boxes all overlapping in depth: a closest-hit walk cannot prune (every box
    starts before the nearest hit), an any-hit walk is done at its first leaf."""
    z = rng.uniform(-14, -2, size=(n_tris, 3))
    xy = arr([(-6, -6), (6, -6), (0, 6)]) + rng.uniform(-0.5, 0.5, size=(n_tris, 3, 2))
    t = np.concatenate([xy, z[..., None]], axis=-1)
    v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
    pmin = np.minimum(np.minimum(v0, v1), v2); pmax = np.maximum(np.maximum(v0, v1), v2)
    bvh = truth.median_bvh(pmin, pmax, 4)
    o = np.c_[rng.uniform(-1, 1, (n_rays, 2)), np.full(n_rays, 1.0)]
    o[::7, :2] = 20.0  # beside the triangles: misses
    d = np.c_[rng.uniform(-0.05, 0.05, (n_rays, 2)), np.full(n_rays, -1.0)]
    tt = truth.triangles_hit_np(o[:, None], d[:, None], v0[None], v1[None], v2[None])[0]
    return bvh, (v0, v1, v2), o, d, tt


def _any_hit(rng, public):
    ex = "any_hit"
    out = []
    hint = ("Like closest_hit, but a ray is done at its first hit in (t_min, t_max): shadow rays need a yes or no, "
            "not the nearest surface.")
    for k in ((0, 1) if public else (1,)):
        bvh, tris, o, d, tt, _, _ = _traversal_setup(rng)
        kw = {} if k == 0 else {"t_min": 0.65, "t_max": _short_t_max(rng, len(o))}
        t_min, t_max = kw.get("t_min", 0.0), kw.get("t_max", INF)
        hit = np.any((tt > t_min) & (tt < np.broadcast_to(t_max, (len(o),))[:, None]), axis=1)
        ref = _ref_counts(bvh, tris, o, d, True, t_min, None if k == 0 else t_max)
        name = f"{len(tris[0])} triangles in layers, {len(o)} rays" + ("" if k == 0 else ", t_min and per-ray t_max")
        tmx = None if k == 0 else t_max
        mis = _any_mistakes(bvh, o, d, tt, t_min, tmx) if public else []
        walks = _walk_counts(ex, bvh, o, d, tt, t_min, tmx) if public else {}
        out.append(_case(ex, name, [{"__bvh__": bvh}, o, d, {"__tri_intersector__": {"v0": tris[0], "v1": tris[1], "v2": tris[2]}}],
                         [equal("hit", hit, decisive=True, mistakes=mis, none_says=_ANY_NONE, index_says=_ANY_INDEX),  # any hit may be found first: a looser limit
                          prop("stats", "traversal_counts", factor=3.0, ref_nodes=float(ref[:, 0].mean()), ref_prims=float(ref[:, 1].mean()),
                               n_prims=len(tris[0]), n_nodes=len(bvh["left"]), n_rays=len(o), walks=walks)],
                         hint, kwargs=kw, weight=3))
    # after the layered cases (their draws stay those of the public cases)
    bvh, tris, o, d, tt = _overlapping(rng)
    hit = np.any(np.isfinite(tt) & (tt > 0), axis=1)
    ref = _ref_counts(bvh, tris, o, d, True)
    # a walk may test a leaf's primitives all at once: the limits allow a whole leaf per ray
    _, _, lnv, lpt = _walks(bvh, o, d, tt, 0.0, None, stop="leaf_hit")
    ref = np.maximum(ref, np.c_[lnv, lpt])
    walks = _walk_counts(ex, bvh, o, d, tt, 0.0, None) if public else {}
    out.append(_case(ex, f"{len(tris[0])} overlapping triangles, {len(o)} rays (stop at the first hit)",
                     [{"__bvh__": bvh}, o, d, {"__tri_intersector__": {"v0": tris[0], "v1": tris[1], "v2": tris[2]}}],
                     [equal("hit", hit, decisive=True, none_says=_ANY_NONE, index_says=_ANY_INDEX),
                      prop("stats", "traversal_counts", factor=3.0, ref_nodes=float(ref[:, 0].mean()),
                           ref_prims=float(ref[:, 1].mean()), n_prims=len(tris[0]), n_nodes=len(bvh["left"]),
                           n_rays=len(o), walks=walks)],
                     hint + " Here every box overlaps the others in depth: only stopping at the first hit saves work.",
                     weight=2))
    return out


GENERATORS = {name: globals()["_" + name] for name in EXERCISES}


# ---------------------------------------------------------------- public / hidden API

def _seed_for(seed: int, name: str) -> np.random.Generator:
    return Draws(np.random.default_rng([seed, *name.encode()]))


def generate(name: str, public: bool, seed: int) -> list[dict]:
    with truth.precision():   # the same digits whatever a caller set mpmath to
        cases = GENERATORS[name](_seed_for(seed, name), public)
    for i, c in enumerate(cases):
        c["id"] = f"{'public' if public else 'hidden'}-{i:02d}"
        c["public"] = public
    return cases


def build(out_dir: str | None = None) -> dict[str, int]:
    """Write every chapter's public cases; returns case counts per chapter."""
    out_dir = out_dir or str(CASES_DIR)
    os.makedirs(out_dir, exist_ok=True)
    counts = {}
    for ch, chapter in CHAPTERS.items():
        data = {"chapter": ch, "generated_by": "python -m autograder.cases build", "seed": PUBLIC_SEED,
                "exercises": {ex: encode(generate(ex, True, PUBLIC_SEED)) for ex in chapter.exercises}}
        path = os.path.join(out_dir, f"{ch}.json")
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1)
        os.replace(tmp, path)
        counts[ch] = sum(len(v) for v in data["exercises"].values())
    return counts


def public_cases(name: str) -> list[dict]:
    """The public cases of an exercise, from ``assets/cases`` (generated on the fly if missing)."""
    found = stored_cases(name)
    return found if found is not None else generate(name, True, PUBLIC_SEED)


@lru_cache(maxsize=None)
def _hidden(name: str, seed: int) -> str:
    return json.dumps(encode(generate(name, False, seed)))


def hidden_cases(name: str, seed: int) -> list[dict]:
    """Hidden cases for the instructor's seed (never written where learners can see them)."""
    return decode(json.loads(_hidden(name, seed)))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m autograder.cases")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="write the public cases to assets/cases/")
    b.add_argument("--out", default=None)
    c = sub.add_parser("count", help="count public and hidden cases")
    c.add_argument("--hidden-seed", type=int, default=1)
    a = p.parse_args(argv)
    if a.cmd == "build":
        for ch, n in build(a.out).items():
            print(f"{ch}: {n} public cases")
    else:
        for ch, chapter in CHAPTERS.items():
            pub = sum(len(generate(e, True, PUBLIC_SEED)) for e in chapter.exercises)
            hid = sum(len(generate(e, False, a.hidden_seed)) for e in chapter.exercises)
            print(f"{ch}: {pub} public, {hid} hidden")
    return 0


if __name__ == "__main__":
    sys.exit(main())
