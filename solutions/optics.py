"""Mirror reflection, Snell refraction and Fresnel reflectance (exact and Schlick).

Conventions: ``d`` is the incoming unit direction (pointing toward the surface), ``n`` the
unit normal on the side the ray comes from (``dot(d, n) <= 0``), ``cos_i = -dot(d, n)``.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def reflect(d: Array, n: Array) -> Array:
    """Mirror direction ``d - 2 (d.n) n``, shape ``(..., 3)``."""
    raise NotImplementedError


def refract(d: Array, n: Array, eta: float | Array) -> tuple[Array, NDArray[np.bool_]]:
    """Snell refraction with ``eta = n1 / n2``. Returns ``(directions, tir)``: unit
    transmitted directions, and a mask of total internal reflection (where the direction is
    undefined and returned as the mirror direction instead)."""
    raise NotImplementedError


def fresnel_dielectric(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """Exact unpolarised Fresnel reflectance of a dielectric interface; 1 under total
    internal reflection."""
    raise NotImplementedError


def schlick(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """Schlick's approximation, done right: when leaving the denser medium (``n1 > n2``) it
    uses the cosine of the transmitted angle, and returns 1 under total internal reflection."""
    raise NotImplementedError


def schlick_naive(cos_i: Array, n1: float | Array, n2: float | Array) -> Array:
    """The article's Schlick: always the incident cosine. Wrong inside glass (it stays
    below 1 past the critical angle). Kept to show where it breaks."""
    raise NotImplementedError
