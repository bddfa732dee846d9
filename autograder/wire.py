"""Messages between the grader and the sandboxed worker: framed JSON plus raw array bytes.

Both ends treat what they read as untrusted data: a frame is size-capped and read with a
deadline, and only plain values decode — numbers, strings, lists, tuples, dicts, numpy arrays
of plain dtypes, records (dataclass fields), numpy dtypes and callback handles. No pickles, no
code. numpy only: the worker imports this module inside the sandbox.
"""
from __future__ import annotations

import dataclasses
import json
import os
import select
import struct
import time
from typing import Any, Callable

import numpy as np

MAGIC = b"RTW1"
HEAD = struct.Struct("<4sQQ")            # magic, JSON bytes, array bytes
DTYPES = frozenset(np.dtype(t).str for t in (bool, np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16,
                                             np.uint32, np.uint64, np.float16, np.float32, np.float64))
MAX_JSON = 32 * 2**20


class WireError(Exception):
    """A frame that is malformed, too large or late, or a closed pipe."""


class Closed(WireError):
    """The other end closed its pipe (for the worker: it exited)."""


class Late(WireError):
    """No complete frame before the deadline."""


def encode(value: Any, callbacks: list[Callable] | None = None) -> tuple[bytes, bytes]:
    """``value`` as (JSON bytes, array bytes). Callables become handles into ``callbacks``
    (refused without it), except those made from the other end's handles."""
    blobs: list[bytes] = []
    size = [0]

    def enc(x, depth=0):
        if depth > 20:
            raise WireError("value nested too deeply")
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            return x
        if isinstance(x, np.generic) and np.dtype(x.dtype).str in DTYPES:
            return {"__sc__": enc(np.asarray(x), depth + 1)}
        if isinstance(x, np.ndarray):
            if x.dtype.str not in DTYPES:
                raise WireError(f"arrays of dtype {x.dtype} cannot be sent")
            b = np.ascontiguousarray(x).tobytes()
            blobs.append(b)
            size[0] += len(b)
            return {"__nd__": len(blobs) - 1, "dtype": x.dtype.str, "shape": list(x.shape)}
        if isinstance(x, tuple):
            return {"__tuple__": [enc(v, depth + 1) for v in x]}
        if isinstance(x, list):
            return [enc(v, depth + 1) for v in x]
        if isinstance(x, dict):
            return {"__dict__": [[str(k), enc(v, depth + 1)] for k, v in x.items()]}
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return {"__rec__": type(x).__name__,
                    "fields": [[f.name, enc(getattr(x, f.name), depth + 1)] for f in dataclasses.fields(x)]}
        if isinstance(x, type) and issubclass(x, np.generic):
            return {"__dtype__": np.dtype(x).name}
        if isinstance(x, np.dtype):
            return {"__dtype__": x.name}
        if callable(x) and type(getattr(x, "wire_handle", None)) is int:   # a handle the other end gave
            return {"__cb__": x.wire_handle}
        if callable(x) and callbacks is not None:
            callbacks.append(x)
            return {"__cb__": len(callbacks) - 1}
        raise WireError(f"a {type(x).__name__} cannot be sent (numbers, arrays, tuples, lists, dicts only)")
    doc = json.dumps(enc(value)).encode()
    return doc, b"".join(blobs)


def decode(doc: bytes, blob: bytes, records: Callable[[str, dict], Any] | None = None,
           callback: Callable[[int], Callable] | None = None) -> Any:
    """The inverse of :func:`encode`. ``records(name, fields)`` builds a record (default: the
    dict of its fields); ``callback(i)`` turns handle ``i`` into a callable (default: refused)."""
    try:
        tree = json.loads(doc)
    except (ValueError, RecursionError) as exc:
        raise WireError(f"unreadable message ({type(exc).__name__})") from None
    offsets = [0]

    def arr(spec):
        dt, shape = spec.get("dtype"), spec.get("shape")
        if dt not in DTYPES or not isinstance(shape, list) or not all(type(s) is int and s >= 0 for s in shape):
            raise WireError("malformed array")
        n = int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize
        start = offsets[0]
        if start + n > len(blob):
            raise WireError("array data missing")
        offsets[0] += n
        return np.frombuffer(blob, dtype=dt, count=n // np.dtype(dt).itemsize, offset=start).reshape(shape).copy()

    def dec(x, depth=0):
        if depth > 22:
            raise WireError("value nested too deeply")
        if x is None or isinstance(x, (bool, int, float, str)):
            return x
        if isinstance(x, list):
            return [dec(v, depth + 1) for v in x]
        if not isinstance(x, dict) or len(x) > 3:
            raise WireError("malformed value")
        if "__nd__" in x:
            return arr(x)
        if "__sc__" in x:
            a = dec(x["__sc__"], depth + 1)
            if not isinstance(a, np.ndarray) or a.shape != ():
                raise WireError("malformed scalar")
            return a[()]
        if "__tuple__" in x and isinstance(x["__tuple__"], list):
            return tuple(dec(v, depth + 1) for v in x["__tuple__"])
        if "__dict__" in x and isinstance(x["__dict__"], list):
            return {str(k): dec(v, depth + 1) for k, v in _pairs(x["__dict__"])}
        if "__rec__" in x and isinstance(x.get("fields"), list):
            fields = {str(k): dec(v, depth + 1) for k, v in _pairs(x["fields"])}
            return records(str(x["__rec__"]), fields) if records else fields
        if "__dtype__" in x:
            try:
                dt = np.dtype(str(x["__dtype__"]))
            except TypeError:
                raise WireError("malformed dtype") from None
            if dt.str not in DTYPES:
                raise WireError("malformed dtype")
            return dt.type
        if "__cb__" in x and type(x["__cb__"]) is int and callback is not None:
            return callback(x["__cb__"])
        raise WireError("malformed value")
    return dec(tree)


def _pairs(items):
    for kv in items:
        if not (isinstance(kv, list) and len(kv) == 2):
            raise WireError("malformed mapping")
        yield kv


def send(fd: int, value: Any, callbacks: list[Callable] | None = None) -> None:
    doc, blob = encode(value, callbacks)
    data = HEAD.pack(MAGIC, len(doc), len(blob)) + doc + blob
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    parts, got = [], 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise Late("no answer in time")
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            raise Closed("the other end closed the pipe")
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def receive(fd: int, deadline: float | None = None, limit: int = 256 * 2**20, **decode_kw) -> Any:
    """One value from ``fd``: :class:`Late` past ``deadline`` (``time.monotonic()``), :class:`WireError`
    if malformed or larger than ``limit`` bytes."""
    magic, n_doc, n_blob = HEAD.unpack(_read_exact(fd, HEAD.size, deadline))
    if magic != MAGIC or n_doc > MAX_JSON or n_doc + n_blob > limit:
        raise WireError("malformed or oversized message")
    doc = _read_exact(fd, n_doc, deadline)
    blob = _read_exact(fd, n_blob, deadline)
    return decode(doc, blob, **decode_kw)
