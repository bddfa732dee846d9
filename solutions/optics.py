"""Mirror reflection, Snell refraction and Fresnel reflectance (exact and Schlick).

Conventions: ``d`` is the incoming unit direction (pointing toward the surface), ``n`` the
unit normal on the side the ray comes from (``dot(d, n) <= 0``), ``cos_i = -dot(d, n)``.
Refractive indices and ``eta`` broadcast against the leading axes. Computation is in the
dtype of ``d`` (or of ``cos_i``).

Total internal reflection starts *at* the critical angle: there the transmitted wave would
graze the surface and carries no energy (the exact reflectance is 1), so :func:`refract`
flags it and :func:`fresnel_dielectric` and :func:`schlick` return exactly 1. All three
test the same quantity, ``1 - (n1/n2)^2 (1 - cos_i^2) <= 0``, so they agree ray by ray.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validate import as_directions, as_scalars
from .vec import dot, normalize

Array = NDArray[np.floating]


def reflect(d: Array, n: Array) -> Array:
    """Mirror direction ``d - 2 (d.n) n``, shape ``(..., 3)``. ``n`` must be unit length."""
    d = as_directions("d", d)
    n = as_directions("n", n, d.dtype)
    return d - 2 * dot(d, n)[..., None] * n


def refract(d: Array, n: Array, eta: float | Array) -> tuple[Array, NDArray[np.bool_]]:
    """Snell refraction with ``eta = n1 / n2``. Returns ``(directions, tir)``: unit
    transmitted directions, and a mask of total internal reflection (where the direction is
    undefined and returned as the mirror direction instead).

    ``d`` and ``n`` are normalised here; ``n`` must face the incoming ray (``d.n <= 0``).
    """
    d = normalize(as_directions("d", d))
    n = normalize(as_directions("n", n, d.dtype))
    eta = as_scalars("eta", eta, d.dtype, positive=True)[..., None]
    cos_i = -dot(d, n)[..., None]
    k = 1 - eta * eta * (1 - cos_i * cos_i)          # cos^2 of the transmitted angle
    t = eta * d + (eta * cos_i - np.sqrt(np.maximum(k, 0))) * n
    tir = k <= 0
    return np.where(tir, reflect(d, n), t), tir[..., 0]


def fresnel_dielectric(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """Exact unpolarised Fresnel reflectance of a dielectric interface; 1 under total
    internal reflection. ``cos_i`` is clipped to ``[0, 1]`` (dot products round past 1)."""
    cos_i = np.clip(as_scalars("cos_i", cos_i), 0, 1)
    n1 = as_scalars("n1", n1, cos_i.dtype, positive=True)
    n2 = as_scalars("n2", n2, cos_i.dtype, positive=True)
    eta = n1 / n2
    k = 1 - eta * eta * (1 - cos_i * cos_i)
    cos_t = np.sqrt(np.maximum(k, 0))
    with np.errstate(invalid="ignore"):              # 0/0 at grazing TIR, replaced by 1 below
        rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
        rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
    return np.where(k <= 0, 1, (rs * rs + rp * rp) / 2)


def schlick(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """Schlick's approximation, done right: when leaving the denser medium (``n1 > n2``) it
    uses the cosine of the transmitted angle, and returns 1 under total internal reflection."""
    cos_i = np.clip(as_scalars("cos_i", cos_i), 0, 1)
    n1 = as_scalars("n1", n1, cos_i.dtype, positive=True)
    n2 = as_scalars("n2", n2, cos_i.dtype, positive=True)
    eta = n1 / n2
    k = 1 - eta * eta * (1 - cos_i * cos_i)
    cos = np.where(n1 > n2, np.sqrt(np.maximum(k, 0)), cos_i)
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    return np.where(k <= 0, 1, r0 + (1 - r0) * (1 - cos) ** 5)


def schlick_naive(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """The article's Schlick: always the incident cosine. Wrong inside glass (it stays
    below 1 past the critical angle). Kept to show where it breaks."""
    cos_i = np.clip(as_scalars("cos_i", cos_i), 0, 1)
    n1 = as_scalars("n1", n1, cos_i.dtype, positive=True)
    n2 = as_scalars("n2", n2, cos_i.dtype, positive=True)
    r0 = ((n1 - n2) / (n1 + n2)) ** 2
    return r0 + (1 - r0) * (1 - cos_i) ** 5
