"""The trusted pair intersector handed to BVH traversal exercises (numpy only: it is
imported in the learner's process, which must start fast)."""
from __future__ import annotations

import numpy as np


def triangles_hit_np(o, d, v0, v1, v2):
    """Plain float64 Cramer for many (ray, triangle) pairs: the trusted pair intersector given
    to BVH traversal exercises (a two-sided test, t in (0, inf))."""
    o, d, v0, v1, v2 = (np.asarray(a, np.float64) for a in (o, d, v0, v1, v2))
    e1, e2, s = v1 - v0, v2 - v0, o - v0
    p = np.cross(d, e2)
    det = np.einsum("...i,...i->...", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        u = np.einsum("...i,...i->...", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("...i,...i->...", d, q) * inv
        t = np.einsum("...i,...i->...", e2, q) * inv
    ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & np.isfinite(t)
    return np.where(ok, t, np.inf), np.where(ok, u, 0.0), np.where(ok, v, 0.0)
