"""Phong shading: ambient, diffuse and specular light from point lights.

Vectorised over hit points: ``normals``, ``view`` and ``to_light`` are unit vectors of shape
``(N, 3)``; material parameters broadcast against ``(N,)`` (or ``(N, 3)`` for colours).
Computation is in the dtype of ``normals`` (of ``albedo`` for :func:`ambient`).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .validate import as_directions, as_scalars, as_vectors
from .vec import dot

Array = NDArray[np.floating]


def ambient(albedo: Array, ka: Array) -> Array:
    """``ka * albedo``, shape ``(N, 3)``; ``ka`` is a scalar or ``(N,)``."""
    albedo = as_vectors("albedo", albedo)
    return as_scalars("ka", ka, albedo.dtype)[..., None] * albedo


def phong(normals: Array, view: Array, to_light: Array, light_colour: Array, albedo: Array,
          kd: Array, ks: Array, shininess: Array) -> Array:
    """One light's diffuse plus specular term, ``(N, 3)``:
    ``kd max(N.L, 0) albedo * light + ks max(R.V, 0)^shininess light`` with
    ``R = 2 (N.L) N - L`` and ``V`` the unit direction toward the viewer.

    Exactly the article's formula: the specular term is *not* zeroed when ``N.L < 0``
    (``R.V`` can still be positive for a light behind the surface). Deciding that such a
    light does not shine is the renderer's job: it skips lights with ``N.L <= 0``, which also
    saves their shadow rays.
    """
    normals = as_directions("normals", normals)
    dt = normals.dtype
    view = as_directions("view", view, dt)
    to_light = as_directions("to_light", to_light, dt)
    light = as_vectors("light_colour", light_colour, dt)
    albedo = as_vectors("albedo", albedo, dt)
    kd, ks = as_scalars("kd", kd, dt)[..., None], as_scalars("ks", ks, dt)[..., None]
    shininess = as_scalars("shininess", shininess, dt)[..., None]
    if np.any(shininess < 0):
        raise ValueError("shininess: must be >= 0")
    n_dot_l = dot(normals, to_light)[..., None]
    r = 2 * n_dot_l * normals - to_light
    r_dot_v = np.maximum(dot(r, view), 0)[..., None]
    return kd * np.maximum(n_dot_l, 0) * albedo * light + ks * r_dot_v ** shininess * light
