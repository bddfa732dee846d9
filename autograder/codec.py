"""Case arguments as JSON: arrays keep dtype, shape, inf and -0.0."""
from __future__ import annotations

import numpy as np


def encode(x):
    """``x`` as JSON-ready data: arrays become ``{"__nd__", "dtype", "shape"}``, numpy scalars Python ones."""
    if isinstance(x, np.ndarray):
        return {"__nd__": x.tolist(), "dtype": str(x.dtype), "shape": list(x.shape)}
    if isinstance(x, dict):
        return {k: encode(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [encode(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def decode(x):
    """The inverse of :func:`encode`."""
    if isinstance(x, dict):
        if "__nd__" in x:
            return np.array(x["__nd__"], dtype=x["dtype"]).reshape(x["shape"])
        return {k: decode(v) for k, v in x.items()}
    if isinstance(x, list):
        return [decode(v) for v in x]
    return x
