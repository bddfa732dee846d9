"""Calling an exercise function on a case: build its arguments, call, name the outputs.

Used in the learner's kernel (self-checks) and in the grader's sandboxed child process, so a
case means the same thing in both. Only numpy is needed here.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

import hashlib
import json

from .compare import OutputError, normalise
from .config import CASES_DIR
from .errors import short_error

# In a learner release graded on chapter 03 the trusted intersector (:mod:`autograder.pairs`, a
# float64 Moller-Trumbore) is left out; this file holds its hits on the public cases' triangles.
PAIR_HITS = CASES_DIR / "pair_hits.json"


def pair_key(v0, v1, v2, origins, directions) -> str:
    """A name for the triangles and rays of a pair intersector (float64 bytes, hashed)."""
    return hashlib.sha256(b"".join(np.ascontiguousarray(a, np.float64).tobytes()
                                   for a in (v0, v1, v2, origins, directions))).hexdigest()


def _recorded(v0, v1, v2, o, d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, v)`` of every (ray, triangle) pair, ``(N, P)``, from :data:`PAIR_HITS`."""
    key = pair_key(v0, v1, v2, o, d)
    with open(PAIR_HITS) as f:
        rec = json.load(f).get(key)
    if rec is None:
        raise ValueError(f"no recorded pair hits for these {len(v0)} triangles in {PAIR_HITS}")
    t = np.full((len(o), len(v0)), np.inf)
    u, v = np.zeros_like(t), np.zeros_like(t)
    for r, p, *tuv in rec:
        t[r, p], u[r, p], v[r, p] = tuv
    return t, u, v


def pair_intersector(v0, v1, v2, origins, directions) -> Callable:
    """``intersect(ray_index, prim_index) -> (t, u, v)`` over triangles (trusted float64 Cramer,
    or its recorded hits where a release has no :mod:`autograder.pairs`)."""
    v0, v1, v2 = (np.asarray(a, np.float64) for a in (v0, v1, v2))
    o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
    try:
        from .pairs import triangles_hit_np
        table = None
    except ImportError:
        table = _recorded(v0, v1, v2, o, d)

    def intersect(ray_index, prim_index):
        r = np.asarray(ray_index).astype(np.intp, copy=False)
        p = np.asarray(prim_index).astype(np.intp, copy=False)
        if table is not None:
            return tuple(a[r, p] for a in table)
        return triangles_hit_np(o[r], d[r], v0[p], v1[p], v2[p])
    return intersect


def build_args(case: dict, classes: dict[str, type]) -> tuple[list, dict]:
    """The case's ``(args, kwargs)``, special arguments built with ``classes`` and arrays copied."""
    args = list(case["args"])

    def one(x):
        if isinstance(x, dict):
            if "__camera__" in x:
                c = x["__camera__"]
                return classes["Camera"](np.asarray(c["position"], float), np.asarray(c["forward"], float),
                                         np.asarray(c["right"], float), np.asarray(c["up"], float),
                                         float(c["tan_half_fov"]), c.get("aspect"))
            if "__bvh__" in x:
                b = x["__bvh__"]
                return classes["BVH"](*(np.array(b[k]) for k in ("bounds_min", "bounds_max", "left", "first", "count", "order")))
            if "__tri_intersector__" in x:
                t = x["__tri_intersector__"]
                return pair_intersector(t["v0"], t["v1"], t["v2"], args[1], args[2])
            if "__dtype__" in x:
                return np.dtype(x["__dtype__"]).type
        if isinstance(x, np.ndarray):
            return x.copy()  # a function that writes into its inputs must not change the case
        return x
    return [one(a) for a in args], {k: one(v) for k, v in case["kwargs"].items()}


def call_case(fn: Callable, case: dict, classes: dict[str, type], filename_hint: str | None = None
              ) -> tuple[dict[str, Any] | None, list[str], str | None, bool]:
    """Run one case. Returns ``(fields, notes, error, not_implemented)``."""
    try:
        args, kwargs = build_args(case, classes)
        ret = fn(*args, **kwargs)
        fields, notes = normalise(case["exercise"], ret)
        if case.get("repeat"):
            args, kwargs = build_args(case, classes)
            again, _ = normalise(case["exercise"], fn(*args, **kwargs))
            for k, v in again.items():
                fields[k + "#2"] = v
        return fields, notes, None, False
    except NotImplementedError:
        return None, [], "not implemented yet", True
    except OutputError as exc:
        return None, [], str(exc), False
    except RecursionError:
        return None, [], "RecursionError: maximum recursion depth exceeded (endless recursion?)", False
    except MemoryError:
        return None, [], "MemoryError: ran out of memory", False
    except SystemExit as exc:
        return None, [], f"called sys.exit({exc.code!r}) / exit(): return a value instead", False
    except BaseException as exc:  # also KeyboardInterrupt or a bare BaseException: this case fails, the next runs
        if getattr(exc, "grader_timeout", False):  # the child's alarm: it handles that itself
            raise
        return None, [], short_error(exc, filename_hint), False
