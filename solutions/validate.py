"""Input checks shared by every stage: clear errors that name the bad argument.

Every public function of the library that takes arrays of points or vectors runs them
through :func:`as_vectors` first, so that a wrong shape, a non-finite value or a
zero-length direction fails at once with a message naming the argument, instead of
turning into NaN pixels three stages later.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

def float_dtype(*arrays: ArrayLike) -> np.dtype:
    """The dtype to compute in: float32 only if every floating input is float32."""
    floats = [k for k in (np.asarray(a).dtype for a in arrays) if k.kind == "f"]
    if floats and all(k == np.float32 for k in floats):
        return np.dtype(np.float32)
    return np.dtype(np.float64)


def as_vectors(name: str, a: ArrayLike, dtype: np.dtype | type | None = None,
               allow_nonfinite: bool = False) -> NDArray[np.floating]:
    """Return ``a`` as a float array of shape ``(..., 3)``.

    Raises ``ValueError`` naming ``name`` if the last axis is not 3 or a value is NaN or
    infinite (unless ``allow_nonfinite``), and ``TypeError`` if it is not numeric.
    """
    try:
        arr = np.asarray(a)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"{name}: cannot be read as an array of 3-vectors ({exc})") from None
    if arr.dtype.kind not in "fiub":
        raise TypeError(f"{name}: expected numbers, got dtype {arr.dtype}")
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3), got {arr.shape}")
    arr = arr.astype(dtype if dtype is not None else float_dtype(arr), copy=False)
    if not allow_nonfinite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0][:-1]
        raise ValueError(f"{name}: contains NaN or infinity (first at index {tuple(int(i) for i in bad)})")
    return arr


def as_scalars(name: str, a: ArrayLike, dtype: np.dtype | type | None = None,
               positive: bool = False) -> NDArray[np.floating]:
    """Return ``a`` as a finite float array (any shape), optionally strictly positive."""
    try:
        arr = np.asarray(a, dtype=dtype)
    except Exception as exc:
        raise TypeError(f"{name}: cannot be read as numbers ({exc})") from None
    if arr.dtype.kind not in "fiub":
        raise TypeError(f"{name}: expected numbers, got dtype {arr.dtype}")
    arr = arr.astype(dtype if dtype is not None else float_dtype(arr), copy=False)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinity")
    if positive and not np.all(arr > 0):
        raise ValueError(f"{name}: must be > 0, got min {arr.min()}")
    return arr


def as_limit(name: str, a: ArrayLike, dtype: np.dtype | type | None = None) -> NDArray[np.floating]:
    """A ray-interval bound (``t_min`` or ``t_max``): any float, infinity allowed, NaN not."""
    try:
        arr = np.asarray(a, dtype=dtype if dtype is not None else np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a number or an array of numbers, got {type(a).__name__}") from None
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name}: contains NaN")
    return arr


def as_directions(name: str, a: ArrayLike, dtype: np.dtype | type | None = None) -> NDArray[np.floating]:
    """Like :func:`as_vectors`, and also reject zero-length vectors (a ray needs a direction)."""
    arr = as_vectors(name, a, dtype)
    zero = (arr[..., 0] == 0) & (arr[..., 1] == 0) & (arr[..., 2] == 0)
    if np.any(zero):
        first = tuple(int(i) for i in np.argwhere(zero)[0])
        raise ValueError(f"{name}: zero-length direction (first at index {first})")
    return arr
