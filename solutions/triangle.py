"""Ray-triangle intersection: Moller-Trumbore and a watertight test.

Both take rays ``(..., 3)`` and triangle vertices ``v0, v1, v2`` of shape ``(..., 3)`` that
broadcast together (N rays x M triangles: ``origins[:, None]`` against ``v0[None]``; or K rays
paired with K gathered triangles), and return ``(t, u, v)`` of the broadcast shape, with
``t = inf`` and ``u = v = 0`` on a miss. Barycentrics follow the article: the hit point is
``(1 - u - v) v0 + u v1 + v v2``. A hit needs ``t_min < t < t_max`` (``t_max`` may be an array
broadcasting with the result, e.g. the nearest hit so far per ray). Both are two-sided and
compute in the inputs' dtype (float32 stays float32). Directions need not be unit length.
Degenerate (zero-area) triangles never hit and never give NaN.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validate import as_directions, as_scalars, as_vectors
from .vec import cross, dot, normalize

Array = NDArray[np.floating]


def intersect_triangle_mt(origins: Array, directions: Array, v0: Array, v1: Array, v2: Array,
                          t_min: float = 1e-3, t_max: float = np.inf,
                          eps: float = 1e-7) -> tuple[Array, Array, Array]:
    """Moller-Trumbore (1997) as the article writes it, vectorised.

    Rays with ``|det| < eps`` count as parallel. Rays through an edge shared by two
    triangles can miss both (a leak), because each triangle computes the edge test with
    its own rounding. Kept to show where it breaks.
    """
    o, d = as_vectors("origins", origins), as_directions("directions", directions)
    v0, v1, v2 = as_vectors("v0", v0), as_vectors("v1", v1), as_vectors("v2", v2)
    dtype = np.result_type(o, d, v0, v1, v2)
    o, d, v0, v1, v2 = (a.astype(dtype, copy=False) for a in (o, d, v0, v1, v2))

    e1, e2 = v1 - v0, v2 - v0
    h = cross(d, e2)
    a = dot(e1, h)                                   # the determinant
    parallel = np.abs(a) < eps
    parallel |= ~np.any(cross(e1, e2) != 0, axis=-1)   # zero-area triangles never hit
    f = 1 / np.where(parallel, 1, a)                 # 1 in place of a: no division by zero
    s = o - v0
    u = f * dot(s, h)
    q = cross(s, e1)
    v = f * dot(d, q)
    t = f * dot(e2, q)
    hit = ~parallel & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1)
    hit &= (t > t_min) & (t < np.asarray(t_max, dtype))
    return np.where(hit, t, np.inf).astype(dtype), np.where(hit, u, 0), np.where(hit, v, 0)


def intersect_triangle(origins: Array, directions: Array, v0: Array, v1: Array, v2: Array,
                       t_min: float = 0.0, t_max: float = np.inf) -> tuple[Array, Array, Array]:
    """Watertight ray-triangle test (Woop, Benthin and Wald 2013).

    Shear the vertices into ray space (the ray along +z), evaluate the three 2D edge functions
    and fall back to float64 when one is exactly zero, so a ray through a shared edge or vertex
    of a closed mesh hits at least one of the triangles around it: no cracks.
    """
    o, d = as_vectors("origins", origins), as_directions("directions", directions)
    v0, v1, v2 = as_vectors("v0", v0), as_vectors("v1", v1), as_vectors("v2", v2)
    dtype = np.result_type(o, d, v0, v1, v2)
    o, d, v0, v1, v2 = (a.astype(dtype, copy=False) for a in (o, d, v0, v1, v2))
    shape = np.broadcast_shapes(o.shape, d.shape, v0.shape, v1.shape, v2.shape)

    # Ray space: z is the axis where |d| is largest; swap x and y when d_z < 0 (keeps winding).
    def component(p, k):
        """``p[..., k]`` with an axis ``k`` per ray (np.where: faster than np.take_along_axis)."""
        return np.where(k == 0, p[..., 0], np.where(k == 1, p[..., 1], p[..., 2]))

    kz = np.argmax(np.abs(d), axis=-1)
    kx, ky = (kz + 1) % 3, (kz + 2) % 3
    dz = component(d, kz)
    kx, ky = np.where(dz < 0, ky, kx), np.where(dz < 0, kx, ky)
    sx, sy, sz = component(d, kx) / dz, component(d, ky) / dz, 1 / dz

    # Vertices relative to the origin, permuted, then sheared so the ray becomes +z.
    a, b, c = ([component(np.broadcast_to(p - o, shape), k) for k in (kx, ky, kz)] for p in (v0, v1, v2))
    ax, ay = a[0] - sx * a[2], a[1] - sy * a[2]
    bx, by = b[0] - sx * b[2], b[1] - sy * b[2]
    cx, cy = c[0] - sx * c[2], c[1] - sy * c[2]

    # Edge functions; U, V, W weigh v0, v1, v2. The same edge seen from the triangle on its
    # other side gives exactly -U, so the two never disagree. (asarray: writable even if 0-d.)
    U = np.asarray(cx * by - cy * bx)
    V = np.asarray(ax * cy - ay * cx)
    W = np.asarray(bx * ay - by * ax)
    if dtype == np.float32:
        # A float32 zero may hide a sign; products of float32 are exact in float64.
        redo = (U == 0) | (V == 0) | (W == 0)
        if np.any(redo):
            ax, ay, bx, by, cx, cy = (k[redo].astype(np.float64) for k in (ax, ay, bx, by, cx, cy))
            U[redo], V[redo], W[redo] = cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax

    det = U + V + W
    hit = (((U >= 0) & (V >= 0) & (W >= 0)) | ((U <= 0) & (V <= 0) & (W <= 0))) & (det != 0)
    (ex, ey, ez), (fx, fy, fz) = np.moveaxis(v1 - v0, -1, 0), np.moveaxis(v2 - v0, -1, 0)
    hit &= (ey * fz - ez * fy != 0) | (ez * fx - ex * fz != 0) | (ex * fy - ey * fx != 0)  # zero area: no hit
    T = U * (sz * a[2]) + V * (sz * b[2]) + W * (sz * c[2])

    # t = T / det; test t_min < t < t_max as T * sign(det) against t_min |det| and t_max |det|.
    sign = np.sign(det)
    T = T * sign
    det = np.where(hit, det * sign, 1)               # |det|, and 1 on a miss: nothing is 0/0
    hit &= (T > t_min * det) & (T < np.asarray(t_max, dtype) * det)
    t = np.where(hit, T / det, np.inf).astype(dtype)
    return t, np.where(hit, V * sign / det, 0), np.where(hit, W * sign / det, 0)


def triangle_normals(v0: Array, v1: Array, v2: Array) -> Array:
    """Unit geometric normals ``normalize((v1 - v0) x (v2 - v0))``; zero for degenerate triangles."""
    v0, v1, v2 = as_vectors("v0", v0), as_vectors("v1", v1), as_vectors("v2", v2)
    return normalize(cross(v1 - v0, v2 - v0))


def interpolate_normals(n0: Array, n1: Array, n2: Array, u: Array, v: Array) -> Array:
    """Smooth shading normals ``normalize((1 - u - v) n0 + u n1 + v n2)``, shape ``(..., 3)``."""
    n0, n1, n2 = as_vectors("n0", n0), as_vectors("n1", n1), as_vectors("n2", n2)
    u, v = as_scalars("u", u)[..., None], as_scalars("v", v)[..., None]
    return normalize((1 - u - v) * n0 + u * n1 + v * n2)
