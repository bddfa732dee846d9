"""Ray-sphere intersection: the textbook quadratic and a numerically robust form.

All functions broadcast: ``origins``/``directions`` of shape ``(..., 3)`` against
``centers`` ``(..., 3)`` and ``radii`` ``(...)``. For N rays against M spheres pass
``origins[:, None]``, ``directions[:, None]`` and get ``(N, M)``. Misses are ``np.inf``.
Computation happens in the rays' dtype (float32 only if origins and directions both are;
centres and radii are cast to it), so the two forms can be compared in single precision.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validate import as_directions, as_scalars, as_vectors
from .vec import dot, normalize

Array = NDArray[np.floating]


def intersect_sphere_naive(origins: Array, directions: Array, centers: Array, radii: Array,
                           t_min: float = 1e-3, t_max: float = np.inf) -> Array:
    """Nearest root in ``(t_min, t_max)`` of the quadratic ``|o + t d - c|^2 = r^2``,
    solved as the article does: ``b^2 - 4ac`` and ``(-b -+ sqrt(D)) / 2a``.

    Loses hits (and precision) once the sphere is far away compared with its radius,
    because ``b^2`` and ``4ac`` are nearly equal and cancel. Kept to show where it breaks.
    """
    o = as_vectors("origins", origins)
    d = as_directions("directions", directions)
    dt = np.result_type(o, d)
    oc = o - as_vectors("centers", centers, dt)
    r = as_scalars("radii", radii, dt, positive=True)
    a = dot(d, d)
    b = 2 * dot(oc, d)
    c = dot(oc, oc) - r * r
    disc = b * b - 4 * a * c
    sqrt_disc = np.sqrt(np.maximum(disc, 0))
    t1 = (-b - sqrt_disc) / (2 * a)
    t2 = (-b + sqrt_disc) / (2 * a)
    t = np.where((t1 > t_min) & (t1 < t_max), t1, np.where((t2 > t_min) & (t2 < t_max), t2, np.inf))
    return np.where(disc >= 0, t, np.inf)


def intersect_sphere(origins: Array, directions: Array, centers: Array, radii: Array,
                     t_min: float = 1e-3, t_max: float = np.inf) -> Array:
    """Nearest root in ``(t_min, t_max)``, robustly.

    Discriminant from the perpendicular distance of the centre to the ray
    (``r^2 - |oc - (oc.d/d.d) d|^2``), and the stable root pair: ``q = -(b' + sign(b') sqrt)``,
    ``t0 = q/a``, ``t1 = c/q``. Rays starting inside the sphere return the exit distance.
    Directions need not be unit length.
    """
    o = as_vectors("origins", origins)
    d = as_directions("directions", directions)
    dt = np.result_type(o, d)
    oc = o - as_vectors("centers", centers, dt)
    r = as_scalars("radii", radii, dt, positive=True)
    a = dot(d, d)
    b = dot(oc, d)                                   # b' = b / 2
    perp = oc - (b / a)[..., None] * d               # centre-to-ray offset, no cancellation
    disc = a * (r * r - dot(perp, perp))             # = b'^2 - a c
    c = dot(oc, oc) - r * r
    q = -(b + np.copysign(np.sqrt(np.maximum(disc, 0)), b))
    with np.errstate(divide="ignore", invalid="ignore"):   # q = 0 only for degenerate rays
        t0, t1 = q / a, c / q
    near, far = np.minimum(t0, t1), np.maximum(t0, t1)
    t = np.where((near > t_min) & (near < t_max), near,
                 np.where((far > t_min) & (far < t_max), far, np.inf))
    return np.where(disc >= 0, t, np.inf)


def nearest_sphere(origins: Array, directions: Array, centers: Array, radii: Array,
                   t_min: float = 1e-3, t_max: float | Array = np.inf,
                   method: str = "robust") -> tuple[Array, NDArray[np.intp]]:
    """Closest hit of N rays ``(N, 3)`` against M spheres ``(M, 3), (M,)``.

    Returns ``(t, index)``: ``t`` of shape ``(N,)`` (``inf`` on a miss) and the index of the
    sphere hit (``-1`` on a miss). ``t_max`` may be per ray, shape ``(N,)``.
    ``method`` is ``"robust"`` or ``"naive"``. Rays may have any leading shape ``(..., 3)``;
    ``t`` and ``index`` then have shape ``(...)``.
    """
    intersect = {"robust": intersect_sphere, "naive": intersect_sphere_naive}.get(method)
    if intersect is None:
        raise ValueError(f"method: must be 'robust' or 'naive', got {method!r}")
    centers, radii = np.asarray(centers), np.asarray(radii)
    if centers.ndim != 2 or centers.shape[-1] != 3:
        raise ValueError(f"centers: expected shape (M, 3), got {centers.shape}")
    if radii.shape not in ((), centers.shape[:1]):
        raise ValueError(f"radii: expected shape ({len(centers)},), got {radii.shape}")
    t_max = np.asarray(t_max)
    if np.any(np.isnan(t_max)):
        raise ValueError("t_max: contains NaN")
    t = intersect(np.asarray(origins)[..., None, :], np.asarray(directions)[..., None, :],
                  centers, radii, t_min, t_max[..., None])
    if t.shape[-1] == 0:
        return np.full(t.shape[:-1], np.inf, t.dtype), np.full(t.shape[:-1], -1, np.intp)
    index = np.argmin(t, axis=-1)
    t = np.take_along_axis(t, index[..., None], axis=-1)[..., 0]
    return t, np.where(np.isinf(t), -1, index)


def sphere_normals(points: Array, centers: Array, radii: Array) -> Array:
    """Outward unit normals ``(p - c) / r`` at points on the spheres, shape ``(..., 3)``.

    Normalised again after dividing by ``r``, because a computed hit point lies only
    approximately on the sphere (``|p - c| / r`` can be off by far more than an ulp when the
    sphere is small and far from the origin); dividing first keeps ``|p - c|^2`` from
    overflowing or underflowing in float32.
    """
    p = as_vectors("points", points)
    c = as_vectors("centers", centers, p.dtype)
    r = as_scalars("radii", radii, p.dtype, positive=True)
    return normalize((p - c) / r[..., None])
