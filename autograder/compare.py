"""Comparison of an exercise's outputs with a case's expectations: one code path for the
learner's self-checks (in their kernel) and for grading (in the grader's process).

:func:`normalise` turns whatever a function returned into named fields of plain arrays
(tuples field by field, dataclasses like ``BVH`` attribute by attribute); :func:`compare_case`
scores them and says what is wrong.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import re
from typing import Any

import numpy as np

from .config import EXERCISES

class OutputError(Exception):
    """The returned value cannot be graded at all (wrong arity, not numbers ...)."""


def _as_numeric(name: str, x: Any, notes: list[str]) -> np.ndarray:
    if isinstance(x, (list, tuple)):
        notes.append(f"{name}: returned a {type(x).__name__}; numpy arrays are expected (converted for grading)")
    try:
        a = np.asarray(x)
    except Exception as exc:  # ragged lists
        raise OutputError(f"{name}: cannot be read as an array ({type(exc).__name__}: {exc})") from None
    if a.dtype.kind not in "biuf":
        raise OutputError(f"{name}: expected an array of numbers, got dtype {a.dtype} "
                          f"(a {type(x).__name__})")
    return a


def _record(name: str, x: Any, notes: list[str]) -> dict[str, np.ndarray]:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        items = {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}
    elif isinstance(x, dict):
        items = dict(x)
    else:
        raise OutputError(f"{name}: expected a {name} object, got {type(x).__name__}")
    out = {}
    for k, v in items.items():
        if isinstance(v, (str, int, float, bool)):
            continue  # settings such as method, leaf_size
        out[str(k)] = _as_numeric(f"{name}.{k}", v, notes)
    return out


RECORD_FIELDS = {"bvh", "stats"}


def normalise(exercise: str, ret: Any) -> tuple[dict[str, Any], list[str]]:
    """Named output fields of one call; raises :class:`OutputError` when ungradable."""
    names = EXERCISES[exercise].outputs
    notes: list[str] = []
    if len(names) > 1:
        if not isinstance(ret, (tuple, list)) or len(ret) != len(names):
            got = (f"a {type(ret).__name__} of length {len(ret)}" if isinstance(ret, (tuple, list))
                   else f"a single {type(ret).__name__}" + (f" of shape {np.shape(ret)}" if isinstance(ret, np.ndarray) else ""))
            raise OutputError(f"expected a tuple of {len(names)} values ({', '.join(names)}), got {got}")
        values = list(ret)
    else:
        values = [ret]
    fields = {}
    for name, v in zip(names, values):
        fields[name] = _record(name, v, notes) if name in RECORD_FIELDS else _as_numeric(name, v, notes)
    return fields, notes


def flatten(fields: dict[str, Any]) -> dict[str, np.ndarray]:
    flat = {}
    for k, v in fields.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                flat[f"{k}.{kk}"] = vv
        else:
            flat[k] = v
    return flat


def unflatten(flat: dict[str, np.ndarray]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in flat.items():
        if "." in k:
            a, b = k.split(".", 1)
            out.setdefault(a, {})[b] = v
        else:
            out[k] = v
    return out


# ---------------------------------------------------------------- formatting

def fmt(x) -> str:
    a = np.asarray(x)
    if a.size == 1:
        v = a.reshape(()).item()
        return repr(v) if not isinstance(v, float) else f"{v:.9g}"
    with np.printoptions(precision=6, threshold=12, edgeitems=3, suppress=False):
        return np.array2string(a, separator=", ").replace("\n", " ")


def _where(idx) -> str:
    return "" if idx == () else f" at index {tuple(int(i) for i in idx)}" if len(idx) > 1 else f" at [{int(idx[0])}]"


# ---------------------------------------------------------------- field checks

def _check_shape(name, got, exp):
    if got.shape != exp.shape:
        return f"{name}: shape {got.shape}, expected {exp.shape}"
    return None


def _compared(spec, expected_all) -> np.ndarray:
    """Where a close field is compared: everywhere, or where its ``where`` field's expected
    value is a hit (finite t, hit True): decided from the expected values alone, never from
    the learner's answer."""
    mask = np.ones(np.shape(spec["value"]), bool)
    ew = expected_all.get(spec.get("where"))
    if ew is not None:
        mask &= np.isfinite(ew) if ew.dtype.kind == "f" else ew.astype(bool)
    return mask


def check_close(spec, got, fields, expected_all) -> tuple[bool, str]:
    name, exp = spec["field"], np.asarray(spec["value"], np.float64)
    if exp.shape == () and got.shape == (1,):
        got = got.reshape(())  # a single ray given as (3,): () and (1,) are both fine
    if got.dtype.kind == "b":
        return False, f"{name}: got booleans, expected numbers"
    msg = _check_shape(name, got, exp)
    if msg:
        return False, msg
    if spec.get("dtype") and got.dtype != np.dtype(spec["dtype"]):
        return False, f"{name}: dtype {got.dtype}, expected {spec['dtype']} (compute in the input dtype)"
    g = got.astype(np.float64)
    mask = _compared(spec, expected_all)
    if "where_not" in spec:
        wn = np.asarray(spec["where_not"], bool)
        mask &= ~wn.reshape(wn.shape + (1,) * (exp.ndim - wn.ndim))
    if np.any(np.isnan(g) & mask):
        idx = np.argwhere(np.isnan(g) & mask)[0]
        return False, f"{name}: NaN{_where(tuple(idx))}, expected {fmt(exp[tuple(idx)])}"
    cands = [exp] + [np.asarray(a, np.float64) for a in spec.get("any_of", [])]
    ok = np.zeros(exp.shape, bool)
    for e in cands:
        ok |= _close_to(g, e, spec)
    either = np.asarray(spec.get("either", np.zeros(exp.shape, bool)), bool)
    ok |= either & np.isposinf(g)
    bad = mask & ~ok
    if not np.any(bad):
        return True, ""
    idx = tuple(np.argwhere(bad)[0])
    n, m = int(bad.sum()), int(mask.sum())
    lead = f"{name}: {n} of {m} values wrong" if m > 1 else f"{name}: wrong"
    return False, f"{lead}{_where(idx)}: expected {fmt(exp[idx])}, got {fmt(g[idx])}" + _said(diagnose_close(spec, g, exp, bad, mask))


DIAGNOSIS_SEP = " — "


def _said(diagnosis: str) -> str:
    return f"{DIAGNOSIS_SEP}{diagnosis}" if diagnosis else ""


def diagnoses(messages: list[str]) -> set[str]:
    """The diagnoses (named causes) in a case's messages: the text after each separator."""
    return {part.strip() for m in messages for part in m.split(DIAGNOSIS_SEP)[1:] if part.strip()}


def hidden_feedback(hidden_cases: list[dict], hidden_results: list[dict]) -> str:
    """What a learner may read about the hidden cases: how many fail and of which kinds (the
    case names without their numbers). Neutral on purpose: no cause is guessed, no input shown."""
    bad = [c for c, r in zip(hidden_cases, hidden_results) if not r["ok"]]
    if not bad:
        return f"hidden cases: all {len(hidden_cases)} pass" if hidden_cases else ""
    kinds = sorted({re.sub(r"(?<!float)(?<![\d.])\d[\d.e+-]*", "N", c["name"]) for c in bad})
    return (f"hidden cases: {len(bad)} of {len(hidden_cases)} fail ({'; '.join(kinds)}); they are like the "
            "public cases, with other inputs")


def _close_to(g, e, spec) -> np.ndarray:
    """Elementwise: ``g`` within the field's tolerance of ``e`` (an infinity must match exactly)."""
    e = np.asarray(e, np.float64)
    fin = np.isfinite(e)
    with np.errstate(invalid="ignore", over="ignore"):
        close = np.abs(g - np.where(fin, e, 0)) <= spec["atol"] + spec["rtol"] * np.abs(np.where(fin, e, 0))
    return np.where(fin, np.isfinite(g) & close, g == e)


# ---------------------------------------------------------------- naming the mistake

def _safe(fn):
    """Naming a mistake is a courtesy: it must never turn a wrong answer into a crash."""
    def wrapped(*a):
        try:
            return fn(*a)
        except Exception:
            return ""
    wrapped.__doc__, wrapped.__name__ = fn.__doc__, fn.__name__
    return wrapped


def _matches_mistake(spec, g, compared, close) -> str:
    """The ``says`` of the first of the case's ``mistakes`` (the whole answer a typical mistake
    gives) that the answer equals wherever it is compared: right and wrong values alike, so a
    wrong value that happens to equal a mistake's is not taken for it (NaN matches NaN)."""
    for m in spec.get("mistakes", ()):
        v = np.asarray(m["value"])
        if v.shape == g.shape:
            with np.errstate(invalid="ignore"):
                same = close(g, v) | (np.isnan(g.astype(float)) & np.isnan(v.astype(float)))
            if np.all(same[compared]):
                return m["says"]
    return ""


@_safe
def diagnose_close(spec, g, exp, bad, compared=None) -> str:
    """Name the mistake behind the wrong values ``g[bad]`` from how they differ from ``exp``:
    a known wrong answer of the case, the expected value negated, or a unit vector that points
    the right way with the wrong length. '' when nothing fits."""
    compared = np.ones(exp.shape, bool) if compared is None else compared
    said = _matches_mistake(spec, g, compared, lambda a, b: _close_to(a, b, spec))
    if said:
        return said
    with np.errstate(invalid="ignore", over="ignore"):
        if np.all(exp[bad] != 0) and np.all(_close_to(g, -exp, spec)[compared]):  # the whole answer, not just the wrong values
            return spec.get("negated", "every wrong value is the expected one with its sign flipped")
        if exp.ndim >= 1 and exp.shape[-1] == 3:
            rows = bad.any(axis=-1)
            er, gr = exp[rows], g[rows]
            en, gn = np.linalg.norm(er, axis=-1), np.linalg.norm(gr, axis=-1)
            if (np.all(np.isfinite(gr)) and np.all(np.abs(en - 1) < 1e-6) and np.all(gn > 0)
                    and np.all(np.sum(gr * er, axis=-1) / gn > 1 - 1e-6)):
                return (f"it points the right way but has length {gn[0]:.6g}, not 1: "
                        + spec.get("unnormalised", "normalise it"))
    return ""


@_safe
def diagnose_equal(spec, g, exp, bad) -> str:
    said = _matches_mistake(spec, g, np.ones(exp.shape, bool) if "either" not in spec else ~np.asarray(spec["either"], bool),
                            lambda a, b: a == b)
    if said:
        return said
    if exp.dtype.kind == "b" and exp.size >= 4 and np.all(bad) and exp.any() and not exp.all():
        return "every answer is the opposite of the expected one (the test is inverted)"
    return ""


@_safe
def diagnose_swap(case, fields, failed) -> str:
    """Two failing fields of the same shape whose values are each other's expected ones (u and
    v swapped ...); the words are the field's ``swapped``."""
    specs = {s["field"]: s for s in case["expect"] if s["kind"] == "close" and s["field"] in failed}
    expected = {s["field"]: np.asarray(s["value"]) for s in case["expect"] if "value" in s}
    names = list(specs)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ea, eb = (np.asarray(specs[k]["value"], np.float64) for k in (a, b))
            ga, gb = (np.asarray(fields.get(k), np.float64) for k in (a, b))
            if not (ea.shape == eb.shape == ga.shape == gb.shape) or np.allclose(ea, eb):
                continue
            fin = np.isfinite(ea) & np.isfinite(eb) & _compared(specs[a], expected) & _compared(specs[b], expected)
            if not fin.any():
                continue
            if np.all((_close_to(ga, eb, specs[a]) & _close_to(gb, ea, specs[b]))[fin]):
                return specs[a].get("swapped") or specs[b].get("swapped") or f"{a} and {b} are swapped"
    return ""


def check_equal(spec, got, fields, expected_all) -> tuple[bool, str]:
    name, exp = spec["field"], np.asarray(spec["value"])
    msg = _check_shape(name, got, exp)
    if msg:
        return False, msg
    if exp.dtype.kind == "b":
        if got.dtype.kind != "b" and not np.all(np.isin(got, (0, 1))):
            return False, f"{name}: expected booleans, got dtype {got.dtype}"
        g = got.astype(bool)
    else:
        if got.dtype.kind == "f" and not np.all(np.isfinite(got) & (got == np.round(got))):
            return False, f"{name}: expected integers, got dtype {got.dtype} with non-integer values"
        g = got.astype(np.int64)
    bad = g != exp
    if "either" in spec:
        bad &= ~np.asarray(spec["either"], bool)
    if not np.any(bad):
        return True, ""
    idx = tuple(np.argwhere(bad)[0])
    n, m = int(bad.sum()), bad.size
    lead = f"{name}: {n} of {m} values wrong" if m > 1 else f"{name}: wrong"
    return False, f"{lead}{_where(idx)}: expected {fmt(exp[idx])}, got {fmt(g[idx])}" + _said(diagnose_equal(spec, g, exp, bad))


# ---------------------------------------------------------------- property checks

def prop_per_pixel_set(got, p, fields, case):
    exp, spp = np.asarray(p["value"], float), int(p["spp"])
    if got.shape != exp.shape:
        return False, f"shape {got.shape}, expected {exp.shape}"
    g = got.astype(float).reshape(-1, spp, exp.shape[-1])
    e = exp.reshape(-1, spp, exp.shape[-1])
    for k in range(len(g)):
        gs = g[k][np.lexsort(g[k].T[::-1])]
        es = e[k][np.lexsort(e[k].T[::-1])]
        if not np.allclose(gs, es, rtol=0, atol=1e-6):
            return False, f"pixel {k}: expected the samples {fmt(es)}, got {fmt(gs)}"
    return True, ""


def _samples_common(got, p, fields):
    w, h, spp = int(p["width"]), int(p["height"]), int(p["spp"])
    if got.shape != (w * h * spp, 2):
        return None, f"shape {got.shape}, expected {(w * h * spp, 2)}"
    pix = np.arange(w * h * spp) // spp
    base = np.stack([pix % w, pix // w], -1).astype(float)
    off = got.astype(float) - base
    if not np.all((off >= 0) & (off <= 1)):
        k = int(np.argwhere(~np.all((off >= 0) & (off <= 1), axis=1))[0, 0])
        return None, f"sample {k} = {fmt(got[k])} is outside its pixel {tuple(int(b) for b in base[k])}"
    again = fields.get("samples#2")
    if again is not None and not (np.shape(again) == got.shape and np.array_equal(again, got)):
        return None, "two calls with the same seed gave different samples: draw with np.random.default_rng(seed)"
    return off, ""


def prop_samples_jittered(got, p, fields, case):
    off, msg = _samples_common(got, p, fields)
    if off is None:
        return False, msg
    spp = int(p["spp"])
    n = int(round(spp ** 0.5))
    cells = np.minimum((off * n).astype(int), n - 1)
    idx = (cells[:, 1] * n + cells[:, 0]).reshape(-1, spp)
    for k, row in enumerate(idx):
        if sorted(row.tolist()) != list(range(spp)):
            return False, f"pixel {k}: its samples are not one per cell of the {n}x{n} sub-grid (cells {sorted(row.tolist())})"
    centres = (cells + 0.5) / n
    if np.allclose(off, centres):
        return False, "every sample sits at its cell centre: jitter it randomly inside the cell"
    jitter = (off * n - cells).reshape(-1, spp, 2)  # where each sample sits inside its cell
    if spp > 1:
        same = np.flatnonzero(np.all(np.abs(jitter - jitter[:, :1]) < 1e-12, axis=(1, 2)))
        if len(same):
            return False, (f"pixel {same[0]}: all its samples sit at the same place in their cells: draw a new "
                           "jitter for every sample")
    return _independent_pixels(jitter)


def _independent_pixels(offsets):
    """Pixels must not repeat each other's sample offsets (a pattern drawn once and reused)."""
    flat = np.round(offsets.reshape(len(offsets), -1), 12)
    _, first, counts = np.unique(flat, axis=0, return_index=True, return_counts=True)
    if len(offsets) > 1 and np.any(counts > 1):
        k = int(first[np.argmax(counts)])
        twin = int(next(j for j in range(len(flat)) if j != k and np.array_equal(flat[j], flat[k])))
        return False, (f"pixels {k} and {twin} have exactly the same sample offsets: draw new random numbers "
                       "for every pixel, not one pattern for all")
    return True, ""


def prop_samples_random(got, p, fields, case):
    off, msg = _samples_common(got, p, fields)
    if off is None:
        return False, msg
    if len(np.unique(np.round(off, 9), axis=0)) < max(2, len(off) // 2):
        return False, "samples repeat the same offsets in every pixel: draw each one at random"
    return _independent_pixels(off.reshape(-1, int(p["spp"]), 2))


def prop_no_nan(fields, p, case):
    for k, v in flatten(fields).items():
        if np.asarray(v).dtype.kind == "f" and np.any(np.isnan(v)):
            return False, f"{k} contains NaN"
    return True, ""


def prop_shared_edge(got, p, fields, case):
    te = np.asarray(p["t_edge"], float)
    if got.shape != (len(te), 2):
        return False, f"shape {got.shape}, expected {(len(te), 2)}"
    g = got.astype(float)
    if np.any(np.isnan(g)):
        return False, "t contains NaN"
    fin = np.isfinite(g)
    wrong = fin & ~(np.abs(g - te[:, None]) <= 1e-4 * (1 + np.abs(te[:, None])))
    if np.any(wrong):
        i, j = np.argwhere(wrong)[0]
        return False, f"ray {i}, triangle {j}: expected t {te[i]:.7g} at the edge, got {g[i, j]:.7g}"
    leaks = int(np.sum(~fin.any(axis=1)))
    if p["watertight"] and leaks:
        return False, f"{leaks} of {len(te)} rays through the shared edge miss both triangles (a crack)"
    if leaks > len(te) // 4:  # far beyond Moller-Trumbore's rounding leak
        return False, f"{leaks} of {len(te)} rays through the shared edge miss both triangles"
    return True, (f"{leaks} of {len(te)} rays leak through the edge (expected of Moller-Trumbore)" if leaks else "")


def prop_offset_robust(got, p, fields, case):
    pts, n, d = (np.asarray(a) for a in case["args"][:3])
    if got.shape != pts.shape:
        return False, f"shape {got.shape}, expected {pts.shape}"
    dt = pts.dtype
    if got.dtype != dt:
        return False, f"dtype {got.dtype}, expected {dt} (compute in the input dtype)"
    u = float(np.finfo(dt).eps) / 2
    mag = np.maximum(np.abs(pts.astype(float)).max(axis=-1), float(p.get("scale") or 0.0))
    delta = got.astype(float) - pts.astype(float)
    along = np.sum(delta * n.astype(float), axis=-1)
    side = np.sign(np.sum(d.astype(float) * n.astype(float), axis=-1))
    for i in range(len(pts)):
        if np.all(got[i] == pts[i]):
            return False, f"point {i}: the offset point equals the hit point in {dt} (the move was rounded away)"
        if np.sign(along[i]) != side[i]:
            return False, (f"point {i}: moved to the {'front' if along[i] > 0 else 'back'} of the surface, but the ray "
                           f"leaves on the {'front' if side[i] > 0 else 'back'} (use the sign of dot(directions, normals))")
        if abs(along[i]) < u * mag[i]:
            return False, f"point {i}: moved by {abs(along[i]):.3g}, less than the rounding error bound {u * mag[i]:.3g} of the hit point"
        if np.linalg.norm(delta[i]) > 4096 * u * mag[i]:
            return False, (f"point {i}: moved by {np.linalg.norm(delta[i]):.3g}, far more than a few ulps of "
                           f"max(|p|, scale) = {mag[i]:.3g}; thin objects would leak light")
    return True, ""


def _bvh_arrays(b):
    need = ["bounds_min", "bounds_max", "left", "first", "count", "order"]
    missing = [k for k in need if k not in b]
    if missing:
        return None, f"BVH is missing {', '.join(missing)}"
    return {k: np.asarray(b[k]) for k in need}, ""


def validate_bvh(b, pmin, pmax, leaf_size, method):
    """Structural checks of a flat BVH; returns an error message or ''."""
    P = len(pmin)
    lo, hi, left, first, count, order = (b[k] for k in ("bounds_min", "bounds_max", "left", "first", "count", "order"))
    K = len(left)
    for k in ("left", "first", "count", "order"):
        if b[k].dtype.kind not in "iu":
            return f"{k}: expected integers, got dtype {b[k].dtype}"
    if lo.shape != (K, 3) or hi.shape != (K, 3) or first.shape != (K,) or count.shape != (K,):
        return f"node arrays disagree in length: bounds {lo.shape}/{hi.shape}, left {left.shape}, first {first.shape}, count {count.shape}"
    if K == 0:
        return "no nodes: even an empty BVH has a root"
    if sorted(order.tolist()) != list(range(P)):
        lost = sorted(set(range(P)) - set(order.tolist()))
        return (f"order is not a permutation of the {P} primitives" +
                (f" (missing {lost[:5]})" if lost else f" (length {len(order)}, with repeats)"))
    seen = np.zeros(K, int)
    slots = np.zeros(len(order), int)
    stack, visited = [0], []
    while stack:
        k = stack.pop()
        visited.append(k)
        seen[k] += 1
        if seen[k] > 1:
            return f"node {k} is reached twice: not a tree"
        if count[k] > 0 or left[k] < 0:
            if not (0 <= first[k] and first[k] + count[k] <= len(order)):
                return f"leaf {k}: slots {first[k]}..{first[k] + count[k]} outside order (length {len(order)})"
            prims = order[first[k]:first[k] + count[k]]
            slots[first[k]:first[k] + count[k]] += 1
            if count[k] > leaf_size:
                return (f"leaf {k} holds {count[k]} primitives, more than leaf_size = {leaf_size} (when their "
                        "centroids are all equal, split them by count)")
            if len(prims) and (np.any(lo[k] > pmin[prims].min(0)) or np.any(hi[k] < pmax[prims].max(0))):
                return f"leaf {k}: its box does not contain its primitives"
            continue
        c = int(left[k])
        if not (0 < c and c + 1 < K):
            return f"node {k}: children {c}, {c + 1} out of range (K = {K})"
        for j in (c, c + 1):
            if np.any(lo[k] > lo[j]) or np.any(hi[k] < hi[j]):
                return f"node {k}: its box does not contain its child {j}'s box"
        stack.extend([c, c + 1])
    if P and np.any(slots != 1):
        return f"{int(np.sum(slots == 0))} primitive slots are in no leaf, {int(np.sum(slots > 1))} in several"
    size = np.where(count > 0, count, 0).astype(np.int64)  # primitives under each node, leaves up
    for k in reversed(visited):
        if not (count[k] > 0 or left[k] < 0):
            size[k] = size[left[k]] + size[left[k] + 1]
            if size[k] <= leaf_size:
                return (f"node {k} holds {size[k]} primitives, at most leaf_size = {leaf_size}, yet it is split: "
                        "a node with at most leaf_size primitives is a leaf")
    return ""


def bvh_cost(b, pmin, pmax, o, d) -> float:
    """Mean (boxes + primitives) tested per ray by an ordered closest-hit walk."""
    from . import truth
    tot = 0
    lo, hi = np.asarray(pmin, float).tolist(), np.asarray(pmax, float).tolist()
    for i in range(len(o)):
        oi = [float(x) for x in o[i]]
        inv = [np.copysign(np.inf, x) if x == 0 else 1.0 / x for x in map(float, d[i])]

        def one(p, oi=oi, inv=inv):
            e = truth._box_enter(oi, inv, lo[p], hi[p], np.inf)
            return np.inf if e is None else e
        _, _, nodes, prims = truth.traverse(b, o[i], d[i], one)
        tot += nodes + prims
    return tot / max(len(o), 1)


def _reference_bvh(pmin, pmax, method, leaf_size):
    try:
        from solutions.bvh import build_bvh
        r = build_bvh(pmin, pmax, method=method, leaf_size=leaf_size)
        ref = {k: np.asarray(getattr(r, k)) for k in ("bounds_min", "bounds_max", "left", "first", "count", "order")}
        if not validate_bvh(ref, pmin, pmax, leaf_size, method):
            return ref, "the reference BVH"
    except Exception:
        pass
    from . import truth
    return truth.median_bvh(pmin, pmax, leaf_size), "a median-split BVH"


_REFERENCE_COSTS: dict[str, tuple[float, str]] = {}


def _reference_cost(pmin, pmax, method, leaf_size, o, d) -> tuple[float, str]:
    """The yardstick tree's traversal cost on these rays, computed once per case."""
    import hashlib
    key = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in (pmin, pmax, o, d))
                         + f"{method}/{leaf_size}".encode()).hexdigest()
    if key not in _REFERENCE_COSTS:
        ref, what = _reference_bvh(pmin, pmax, method, leaf_size)
        _REFERENCE_COSTS[key] = (bvh_cost(ref, pmin, pmax, o, d), what)
    return _REFERENCE_COSTS[key]


def prop_bvh_valid(got, p, fields, case):
    b, msg = _bvh_arrays(got)
    if b is None:
        return False, msg
    pmin, pmax = np.asarray(p["prim_min"], float), np.asarray(p["prim_max"], float)
    msg = validate_bvh(b, pmin, pmax, int(p["leaf_size"]), p["method"])
    if msg:
        return False, msg
    if "rays_o" not in p:
        return True, ""
    if importlib.util.find_spec(f"{__package__}.truth") is None:    # a learner release has no ground truth
        return True, "the tree is valid; how fast it is to traverse is checked when it is graded"
    o, d = np.asarray(p["rays_o"], float), np.asarray(p["rays_d"], float)
    theirs, what = _reference_cost(pmin, pmax, p["method"], int(p["leaf_size"]), o, d)
    mine = bvh_cost(b, pmin, pmax, o, d)
    info = f"{mine:.1f} boxes + primitives tested per ray (brute force {len(pmin)}, {what} {theirs:.1f})"
    if mine > 1.5 * theirs + 2:
        return False, f"the tree is slow to traverse: {info}; split along the widest axis and keep boxes tight"
    return True, info


def prop_traversal_counts(got, p, fields, case):
    if not isinstance(got, dict) or not {"nodes_visited", "prims_tested"} <= set(got):
        return False, "stats must be a TraversalStats(nodes_visited, prims_tested)"
    n = int(p["n_rays"])
    nv, pt = np.asarray(got["nodes_visited"]), np.asarray(got["prims_tested"])
    for name, a in (("nodes_visited", nv), ("prims_tested", pt)):
        if a.shape != (n,):
            return False, f"stats.{name}: shape {a.shape}, expected ({n},) (one count per ray)"
        if a.dtype.kind not in "iu" or np.any(a < 0):
            return False, f"stats.{name}: expected non-negative integer counts, got dtype {a.dtype}"
    mp, mn = float(pt.mean()), float(nv.mean())
    info = (f"per ray: {mn:.1f} nodes, {mp:.1f} primitives (brute force {p['n_prims']} primitives; "
            f"reference walk {p['ref_nodes']:.1f} nodes, {p['ref_prims']:.1f} primitives)")
    if mn < 1:
        return False, f"stats.nodes_visited: count every node whose box is tested ({info})"
    # limits from the reference walk's counts on the same mesh and rays (ordered, pruned): 1.5
    # times its primitives (twice its nodes: ways of counting them differ) leave room for ties
    # and other counting, none for a walk that does not prune or does not go nearer child first
    if mp > 0.5 * p["n_prims"] or mp > p.get("factor", 1.5) * p["ref_prims"] + 2:
        return False, f"too many primitives tested: {info}; visit the nearer child first and skip subtrees the ray misses or that start beyond the closest t"
    if mn > 0.75 * p["n_nodes"] or mn > 2 * p["ref_nodes"] + 4:
        return False, f"too many nodes visited: {info}; prune subtrees beyond the closest hit"
    return True, info


PROPS = {
    "per_pixel_set": prop_per_pixel_set,
    "samples_jittered": prop_samples_jittered,
    "samples_random": prop_samples_random,
    "shared_edge": prop_shared_edge,
    "offset_robust": prop_offset_robust,
    "bvh_valid": prop_bvh_valid,
    "traversal_counts": prop_traversal_counts,
}


# ---------------------------------------------------------------- one case

def compare_case(case: dict, fields: dict[str, Any] | None, error: str | None = None,
                 notes: list[str] | None = None) -> dict:
    """Score one case: ``{"score": 0..1, "ok": bool, "messages": [...], "info": [...]}``."""
    if error is not None:
        return {"score": 0.0, "ok": False, "messages": [error], "info": []}
    partial = EXERCISES[case["exercise"]].partial
    expected_all = {s["field"]: np.asarray(s["value"]) for s in case["expect"] if "value" in s}
    results, checked, messages, info, gate_failed = [], [], [], list(notes or []), []
    failed = set()
    for spec in case["expect"]:
        kind, name = spec["kind"], spec["field"]
        if kind == "ignore":
            got = fields.get(name) if fields else None
            if "shape" in spec and (isinstance(got, dict) or np.shape(got) != tuple(spec["shape"])):
                gate_failed.append(f"{name}: shape {np.shape(got) if got is not None else None}, expected {tuple(spec['shape'])}")
            continue
        checked.append(spec)
        try:
            if name == "*":
                ok, msg = prop_no_nan(fields, spec.get("params", {}), case)
            elif kind == "prop":
                got = fields.get(name)
                if got is None:
                    ok, msg = False, f"{name}: missing"
                else:
                    ok, msg = PROPS[spec["check"]](got, spec["params"], fields, case)
                    if ok and msg:
                        info.append(f"{name}: {msg}")
                        msg = ""
                    elif msg and not ok:
                        msg = f"{name}: {msg}"
            else:
                got = fields.get(name)
                if isinstance(got, dict) or got is None:
                    ok, msg = False, f"{name}: missing or not an array"
                else:
                    ok, msg = (check_close if kind == "close" else check_equal)(spec, np.asarray(got), fields, expected_all)
        except Exception as exc:  # a malformed output must never crash grading
            ok, msg = False, f"{name}: could not be checked ({type(exc).__name__}: {exc})"
        results.append(ok)
        if not ok:
            failed.add(name)
        if msg:
            messages.append(msg)
    decisive_ok = all(ok for spec, ok in zip(checked, results) if spec.get("decisive"))
    if len(failed) > 1 and decisive_ok:  # a swap is named only when the hits and misses are right
        swap = diagnose_swap(case, fields, failed)
        if swap:  # said once, after the first of the two fields' messages
            k = next((i for i, m in enumerate(messages) if m.split(":")[0] in failed), None)
            if k is not None:
                messages[k] += f"{DIAGNOSIS_SEP}{swap}"
    # decisive fields (t, hit) and whole-output checks ("*": no NaN anywhere) gate the case: a
    # wrong hit / miss answer earns nothing for it, whatever else is right; "*" checks earn nothing
    gates = [ok for spec, ok in zip(checked, results) if spec.get("decisive") or spec["field"] == "*"]
    credit = [ok for spec, ok in zip(checked, results) if spec["field"] != "*"]
    messages += gate_failed
    if gate_failed:
        score = 0.0
    elif not results:
        score = 1.0
    elif not all(gates):
        score = 0.0
    elif partial:
        score = sum(credit) / len(credit) if credit else 1.0
    else:
        score = float(all(results))
    return {"score": score, "ok": all(results) and not gate_failed, "messages": messages, "info": info}


def weighted(results: list[dict], cases: list[dict], points: float) -> float:
    """``points`` spread over ``cases`` by their weight, each earning its result's score."""
    w = sum(c["weight"] for c in cases)
    return points * sum(r["score"] * c["weight"] for r, c in zip(results, cases)) / w if w else 0.0


def exercise_score(public_results: list[dict], public_cases: list[dict], hidden_results: list[dict],
                   hidden_cases: list[dict], points: float, hidden_share: float) -> float:
    """An exercise's score: ``points * (1 - hidden_share)`` on the public cases and
    ``points * hidden_share`` on the hidden ones (all on the public ones without hidden cases)."""
    share = hidden_share if hidden_cases else 0.0
    score = weighted(public_results, public_cases, points * (1 - share))
    if hidden_cases:
        score += weighted(hidden_results, hidden_cases, points * share)
    return score


# ---------------------------------------------------------------- images

def compare_images(got: np.ndarray, expected: np.ndarray, tolerance: int = 1) -> dict:
    """Per-pixel comparison of uint8 images: fraction of pixels within ``tolerance`` on every
    channel, max and mean absolute difference, PSNR, and a diff image (grey = equal, red = off)."""
    g, e = np.asarray(got), np.asarray(expected)
    if g.shape != e.shape:
        return {"fraction_ok": 0.0, "max_diff": 255, "mean_abs": 255.0, "psnr": 0.0, "diff": None,
                "error": f"image shape {g.shape}, expected {e.shape}"}
    diff = np.abs(g.astype(np.int16) - e.astype(np.int16))
    off = diff.max(axis=-1) > tolerance
    mse = float(np.mean(diff.astype(float) ** 2))
    vis = (0.3 * e.astype(float).mean(axis=-1, keepdims=True)).repeat(3, -1).astype(np.uint8)
    vis[off] = np.array([255, 0, 0], np.uint8) * np.clip(0.4 + diff.max(-1)[off, None] / 64, 0, 1)
    return {"fraction_ok": float(1 - off.mean()), "max_diff": int(diff.max()), "mean_abs": float(diff.mean()),
            "psnr": float("inf") if mse == 0 else float(10 * np.log10(255 ** 2 / mse)), "diff": vis}


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Float image in [0, 1] (NaN as 0) to uint8; uint8 input is returned unchanged."""
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a
    return np.round(np.clip(np.nan_to_num(a.astype(float)), 0, 1) * 255).astype(np.uint8)
