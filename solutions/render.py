"""Whitted ray tracing of a :class:`~solutions.scene.Scene`, vectorised over all rays of a bounce.

Each bounce is one batch: find the nearest hit of every live ray, shade it (ambient plus each
light whose shadow ray is clear), then spawn the reflected / refracted rays of the hits whose
material asks for them. A path stops at ``max_depth`` or once its weight can no longer change
an 8-bit pixel. :class:`RenderStats` counts the rays of each kind, and the work saved.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .scene import Scene


@dataclass
class RenderStats:
    primary_rays: int = 0
    shadow_rays: int = 0
    shadow_rays_skipped: int = 0     # lights behind the surface: no ray needed
    secondary_rays: int = 0          # reflected and refracted
    paths_cut_by_weight: int = 0     # stopped because they could not change an 8-bit pixel
    accel: dict = field(default_factory=dict)  # per mesh: "brute" or "bvh"


def trace(scene: Scene, origins: NDArray, directions: NDArray) -> tuple[NDArray, RenderStats]:
    """Colour (N, 3) float64 seen along each ray."""
    raise NotImplementedError


def render(scene: Scene, width: int | None = None, height: int | None = None,
           spp: int | None = None) -> tuple[NDArray, RenderStats]:
    """Render to a float image (H, W, 3) in linear [0, inf); ``None`` takes the scene's setting."""
    raise NotImplementedError
