"""Phong shading: ambient, diffuse and specular light from point lights.

Vectorised over hit points: ``normals``, ``view`` and ``to_light`` are unit vectors of shape
``(N, 3)``; material parameters broadcast against ``(N,)`` (or ``(N, 3)`` for colours).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]


def ambient(albedo: Array, ka: Array) -> Array:
    """``ka * albedo``, shape ``(N, 3)``."""
    raise NotImplementedError


def phong(normals: Array, view: Array, to_light: Array, light_colour: Array, albedo: Array,
          kd: Array, ks: Array, shininess: Array) -> Array:
    """One light's diffuse plus specular term, ``(N, 3)``:
    ``kd max(N.L, 0) albedo * light + ks max(R.V, 0)^shininess light`` with
    ``R = 2 (N.L) N - L`` and ``V`` the unit direction toward the viewer."""
    raise NotImplementedError
