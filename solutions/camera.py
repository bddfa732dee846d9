"""A pinhole camera and the primary rays through every pixel.

A camera is a position and an orthogonal-ish frame (forward, right, up) plus the tangent of
half the vertical field of view. Pixel ``(x, y)`` (``x`` to the right, ``y`` down, in pixel
units, ``(0.5, 0.5)`` the centre of the top-left pixel) maps to the screen point

    s_x = (2 x / W - 1) tan(fov/2) aspect,   s_y = (1 - 2 y / H) tan(fov/2)

and the ray direction is ``normalize(s_x right + s_y up + forward)``. This is the article's
mapping; :func:`look_at` builds an orthonormal frame, :func:`from_basis` keeps the frame
as given (the article's scene tilts ``forward`` but not ``up``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validate import as_vectors
from .vec import cross, normalize

SAMPLING_PATTERNS = ("grid", "jittered", "random")  # the values pixel_samples accepts


@dataclass(frozen=True)
class Camera:
    """Pinhole camera. Vectors are float64 arrays of shape (3,).

    ``aspect`` is width / height; ``None`` takes it from the image size at render time.
    """
    position: NDArray[np.float64]
    forward: NDArray[np.float64]
    right: NDArray[np.float64]
    up: NDArray[np.float64]
    tan_half_fov: float
    aspect: float | None = None


def _vec3(name: str, v: ArrayLike) -> NDArray[np.float64]:
    arr = as_vectors(name, v, np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected a single 3-vector, got shape {arr.shape}")
    return arr


def look_at(position: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0),
            vfov_deg: float = 60.0, aspect: float | None = None) -> Camera:
    """Camera at ``position`` looking at ``target`` with an orthonormal frame.

    ``up`` need only be roughly up; ``vfov_deg`` is the full vertical field of view.
    """
    position = _vec3("position", position)
    forward = _vec3("target", target) - position
    if not np.any(forward):
        raise ValueError("target: must differ from position")
    forward = normalize(forward)
    right = cross(forward, _vec3("up", up))
    if np.linalg.norm(right) < 1e-12:
        raise ValueError("up: must not be parallel to the viewing direction")
    right = normalize(right)
    if not 0.0 < vfov_deg < 180.0:
        raise ValueError(f"vfov_deg: must be in (0, 180), got {vfov_deg}")
    return Camera(position, forward, right, cross(right, forward),
                  float(np.tan(np.radians(vfov_deg) / 2)), aspect)


def from_basis(position: ArrayLike, forward: ArrayLike, right: ArrayLike, up: ArrayLike,
               tan_half_fov: float, aspect: float | None = None) -> Camera:
    """Camera from an explicit frame, as the article writes it. ``forward`` is normalised;
    ``right`` and ``up`` are used as given."""
    f = _vec3("forward", forward)
    if not np.any(f):
        raise ValueError("forward: zero-length direction")
    if not (np.isfinite(tan_half_fov) and tan_half_fov > 0):
        raise ValueError(f"tan_half_fov: must be a positive number, got {tan_half_fov}")
    return Camera(_vec3("position", position), normalize(f), _vec3("right", right),
                  _vec3("up", up), float(tan_half_fov), aspect)


def pixel_samples(width: int, height: int, spp: int = 1, pattern: str = "grid",
                  seed: int = 0) -> NDArray[np.float64]:
    """Sample positions in pixel units, shape ``(height * width * spp, 2)`` as ``(x, y)``.

    Ordered row by row, then sample by sample within a pixel. ``grid`` puts ``spp`` points on
    a regular sub-grid (``spp`` must be a square; 1 gives the pixel centre), ``jittered``
    moves each of them randomly inside its cell (stratified), ``random`` draws them
    uniformly over the pixel. Random patterns are seeded, so the same call gives the same rays.
    """
    if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer))) or width < 1 or height < 1:
        raise ValueError(f"width, height: must be positive integers, got {width}x{height}")
    if not isinstance(spp, (int, np.integer)) or spp < 1:
        raise ValueError(f"spp: must be a positive integer, got {spp}")
    if pattern not in ("grid", "jittered", "random"):
        raise ValueError(f"pattern: must be 'grid', 'jittered' or 'random', got {pattern!r}")
    rng = np.random.default_rng(seed)
    n = int(round(np.sqrt(spp)))
    if pattern == "random":
        offsets = rng.random((height, width, spp, 2))
    else:
        if n * n != spp:
            raise ValueError(f"spp: pattern {pattern!r} needs a square number of samples, got {spp}")
        cell = (np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="xy"), -1).reshape(spp, 2))
        jitter = rng.random((height, width, spp, 2)) if pattern == "jittered" else 0.5
        offsets = (cell + jitter) / n
    x = np.arange(width, dtype=np.float64)[None, :, None] + offsets[..., 0]
    y = np.arange(height, dtype=np.float64)[:, None, None] + offsets[..., 1]
    x, y = np.broadcast_arrays(x, y)   # (height, width, spp) each; grid offsets broadcast
    return np.stack([x, y], axis=-1).reshape(-1, 2)


def primary_rays(camera: Camera, width: int, height: int, spp: int = 1, pattern: str = "grid",
                 seed: int = 0, dtype: type = np.float64) -> tuple[NDArray, NDArray]:
    """Rays from the camera through every pixel sample.

    Returns ``(origins, directions)``, both of shape ``(height * width * spp, 3)`` and the
    given dtype, directions of unit length, in the order of :func:`pixel_samples`. Every ray
    starts at the camera, so ``origins`` is a read-only broadcast view of its position.
    """
    xy = pixel_samples(width, height, spp, pattern, seed)
    aspect = camera.aspect if camera.aspect is not None else width / height
    sx = (2.0 * xy[:, 0] / width - 1.0) * camera.tan_half_fov * aspect
    sy = (1.0 - 2.0 * xy[:, 1] / height) * camera.tan_half_fov
    # One coordinate at a time: numpy runs long rows much faster than (N, 3) broadcasts.
    dx, dy, dz = (sx * camera.right[k] + sy * camera.up[k] + camera.forward[k] for k in range(3))
    length = np.sqrt(dx * dx + dy * dy + dz * dz)
    length[length == 0] = 1
    directions = np.stack([dx / length, dy / length, dz / length], axis=-1).astype(dtype, copy=False)
    origins = np.broadcast_to(camera.position.astype(dtype), directions.shape)
    return origins, directions
