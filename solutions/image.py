"""Images: to 8-bit, PNG in and out, and comparison with a reference."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def to_uint8(image: NDArray) -> NDArray[np.uint8]:
    """Float image in [0, 1] to uint8 as a canvas does: clamp, then round half to even."""
    raise NotImplementedError


def encode_png(image: NDArray) -> bytes:
    """PNG file bytes of an (H, W, 3) uint8 image (or float, via :func:`to_uint8`); fast
    enough for live previews (low zlib level)."""
    raise NotImplementedError


def save_png(path: str, image: NDArray) -> None:
    """Write an (H, W, 3) uint8 image (or float, via :func:`to_uint8`) as PNG."""
    raise NotImplementedError


def load_png(path: str) -> NDArray[np.uint8]:
    """Read a PNG as (H, W, 3) uint8."""
    raise NotImplementedError


def compare_images(got: NDArray, expected: NDArray, tolerance: int = 1) -> dict:
    """Per-pixel comparison of two uint8 images: ``{"fraction_ok", "max_diff", "mean_abs",
    "psnr", "diff"}`` where a pixel is ok if every channel is within ``tolerance`` and
    ``diff`` is an (H, W, 3) uint8 image that shows where they differ."""
    raise NotImplementedError
