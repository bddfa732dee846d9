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


class Listed(np.ndarray):
    """An answer returned as a list or tuple, converted for grading: it has no dtype of its own,
    so a field's dtype is not checked on it (the note about lists says what to return)."""


def _as_numeric(name: str, x: Any, notes: list[str]) -> np.ndarray:
    listed = isinstance(x, (list, tuple))
    if listed:
        notes.append(f"{name}: returned a {type(x).__name__}; numpy arrays are expected (converted for grading)")
    try:
        a = np.asarray(x)
    except Exception as exc:  # ragged lists
        raise OutputError(f"{name}: cannot be read as an array ({type(exc).__name__}: {exc})") from None
    if a.dtype.kind not in "biuf":
        raise OutputError(f"{name}: expected an array of numbers, got dtype {a.dtype} "
                          f"(a {type(x).__name__})")
    return a.view(Listed) if listed else a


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


def _check_shape_said(spec, name, got, exp):
    """:func:`_check_shape`, with the words of ``shape_says`` (``[{"shape": [...], "says": ...}]``)
    where the answer has that wrong shape (a mistake's signature, e.g. a reduction over the wrong axis)."""
    msg = _check_shape(name, got, exp)
    if msg:
        for entry in spec.get("shape_says", ()):
            if list(got.shape) == list(entry["shape"]):
                return msg + _said(entry["says"])
    return msg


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
    msg = _check_shape_said(spec, name, got, exp)
    if msg:
        if spec.get("outer_says") and exp.ndim >= 1 and exp.shape[0] > 1 and got.shape == exp.shape[:1] + exp.shape:
            msg += _said(spec["outer_says"])  # (N, N, 3) for (N, 3): rows broadcast against rows
        return False, msg
    if spec.get("dtype") and not spec.get("dtype_last") and got.dtype != np.dtype(spec["dtype"]):
        return False, _dtype_message(spec, got)
    g = got.astype(np.float64)
    mask = _compared(spec, expected_all)
    if "where_not" in spec:
        wn = np.asarray(spec["where_not"], bool)
        mask &= ~wn.reshape(wn.shape + (1,) * (exp.ndim - wn.ndim))
    if np.any(np.isnan(g) & mask):
        idx = np.argwhere(np.isnan(g) & mask)[0]
        return False, (f"{name}: NaN{_where(tuple(idx))}, expected {fmt(exp[tuple(idx)])}"
                       + _said(_nan_where_zero(spec, g, exp, mask) or diagnose_nan(spec, g, mask)))
    cands = [exp] + [np.asarray(a, np.float64) for a in spec.get("any_of", [])]
    ok = np.zeros(exp.shape, bool)
    for e in cands:
        ok |= _close_to(g, e, spec)
    either = np.asarray(spec.get("either", np.zeros(exp.shape, bool)), bool)
    ok |= either & np.isposinf(g)
    bad = mask & ~ok
    if not np.any(bad):
        if spec.get("dtype") and spec.get("dtype_last") and got.dtype != np.dtype(spec["dtype"]):
            return False, _dtype_message(spec, got)  # the values are right: only the dtype is wrong
        return _zero_on_miss(spec, g, fields, expected_all)
    idx = tuple(np.argwhere(bad)[0])
    n, m = int(bad.sum()), int(mask.sum())
    lead = f"{name}: {n} of {m} values wrong" if m > 1 else f"{name}: wrong"
    return False, f"{lead}{_where(idx)}: expected {fmt(exp[idx])}, got {fmt(g[idx])}" + _said(diagnose_close(spec, g, exp, bad, mask))


def _zero_on_miss(spec, g, fields, expected_all) -> tuple[bool, str]:
    """A field that must be 0 on a miss (``zero_on_miss``: u and v): checked where the expected t
    is inf and the answer's t is inf too (a wrong t is t's failure, NaN the no-NaN check's)."""
    if "zero_on_miss" not in spec or "t" not in expected_all or not fields or fields.get("t") is None:
        return True, ""
    te, tg = np.asarray(expected_all["t"], np.float64), np.asarray(fields["t"])
    if te.shape != g.shape or np.shape(tg) != g.shape or np.asarray(tg).dtype.kind not in "fiu":
        return True, ""
    miss = np.isposinf(te) & np.isposinf(np.asarray(tg, np.float64))
    bad = miss & (g != 0) & ~np.isnan(g)
    if not np.any(bad):
        return True, ""
    idx = tuple(np.argwhere(bad)[0])
    return False, (f"{spec['field']}: {int(bad.sum())} of {int(miss.sum())} misses have {spec['field']} != 0{_where(idx)}: "
                   f"got {fmt(g[idx])}, expected 0" + _said(spec["zero_on_miss"]))


def _dtype_message(spec, got) -> str:
    """A close field's wrong dtype, with its ``dtype_says`` (words about a float64 answer only for one).
    With ``dtype_last`` the dtype is checked after the values, so a wrong answer is told its values."""
    says = spec.get("dtype_says", "")
    if says.startswith("the result is float64") and got.dtype != np.float64:
        says = ""  # those words are about a float64 answer only
    if says.startswith("the result is float32") and got.dtype != np.float32:
        says = ""  # and those about a float32 one
    return f"{spec['field']}: dtype {got.dtype}, expected {spec['dtype']} (compute in the input dtype)" + _said(says)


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


def _nan_where_zero(spec, g, exp, mask) -> str:
    """The field's ``nan_where_zero`` words when every row with a NaN is one whose expected
    vector is zero (a degenerate input) and every other row is right."""
    said = spec.get("nan_where_zero", "")
    if not said or exp.ndim < 2:
        return ""
    nan_rows = np.any(np.isnan(g) & mask, axis=-1)
    ok_rows = np.all(_close_to(g, exp, spec) | ~mask, axis=-1)
    return said if np.all(exp[nan_rows] == 0) and np.all(ok_rows[~nan_rows]) else ""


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
def diagnose_nan(spec, g, compared) -> str:
    """A NaN answer is named only by a typical mistake whose answer has NaN in the same places."""
    return _matches_mistake(spec, g, compared, lambda a, b: _close_to(a, b, spec))


@_safe
def diagnose_close(spec, g, exp, bad, compared=None) -> str:
    """Name the mistake behind the wrong values ``g[bad]`` from how they differ from ``exp``:
    a known wrong answer of the case, the expected value negated, or a unit vector that points
    the right way with the wrong length. '' when nothing fits."""
    compared = np.ones(exp.shape, bool) if compared is None else compared
    said = _matches_mistake(spec, g, compared, lambda a, b: _close_to(a, b, spec))
    if said:
        return said
    if spec.get("miss_zero") and np.all(np.isposinf(exp[bad])) and np.all(g[bad] == 0):
        return spec["miss_zero"]  # every wrong value is a miss (inf) answered 0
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
    if exp.dtype.kind == "b" and spec.get("none_says") and exp.any() and not g.any():
        return spec["none_says"]  # the field's words for an answer with no True at all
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


@_safe
def diagnose_order(case, fields, checked, expected_all) -> str:
    """The outputs returned in another order: some reordering of the returned values passes every
    value check of the case (exercises of at most four plain array outputs)."""
    import itertools
    names = list(EXERCISES[case["exercise"]].outputs)
    if not fields or len(names) < 2 or len(names) > 4 or any(n in RECORD_FIELDS for n in names):
        return ""
    specs = [s for s in checked if s["kind"] in ("close", "equal") and s["field"] in names]
    if not specs or any(not isinstance(fields.get(n), np.ndarray) for n in names):
        return ""
    for perm in itertools.permutations(range(len(names))):
        if perm == tuple(range(len(names))):
            continue
        re_fields = {names[i]: fields[names[j]] for i, j in enumerate(perm)}  # output i read from slot j
        if all((check_close if s["kind"] == "close" else check_equal)(s, np.asarray(re_fields[s["field"]]), re_fields,
                                                                      expected_all)[0] for s in specs):
            got = [None] * len(names)
            for i, j in enumerate(perm):
                got[j] = names[i]
            return (f"the outputs are in the wrong order: yours are ({', '.join(got)}); return "
                    f"({', '.join(names)})")
    return ""


def check_equal(spec, got, fields, expected_all) -> tuple[bool, str]:
    name, exp = spec["field"], np.asarray(spec["value"])
    msg = _check_shape_said(spec, name, got, exp)
    if msg:
        return False, msg
    if exp.dtype.kind == "b":
        if got.dtype.kind != "b" and not np.all(np.isin(got, (0, 1))):
            said = ""
            if (spec.get("index_says") and got.dtype.kind in "iu" and np.all(got >= -1)
                    and np.array_equal(got == -1, ~exp.astype(bool))):
                said = spec["index_says"]  # -1 exactly on the misses: primitive indices
            return False, f"{name}: expected booleans, got dtype {got.dtype}" + _said(said)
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
    if any("given" in m for m in spec.get("mistakes", ())):
        spec = {**spec, "mistakes": [m for m in spec["mistakes"] if _given_holds(m.get("given"), fields)]}
    return False, f"{lead}{_where(idx)}: expected {fmt(exp[idx])}, got {fmt(g[idx])}" + _said(diagnose_equal(spec, g, exp, bad))


def _given_holds(given, fields) -> bool:
    """A mistake's condition on another field of the answer (``{"field", "value", "rtol", "atol"}``):
    that field's answer is this value (an index mistake is named only when t is right, say)."""
    if not given:
        return True
    got = fields.get(given["field"]) if fields else None
    if got is None or isinstance(got, dict) or np.shape(got) != np.shape(given["value"]):
        return False
    with np.errstate(invalid="ignore"):
        return bool(np.all(_close_to(np.asarray(got, np.float64), given["value"], given)))


# ---------------------------------------------------------------- property checks

def _pixel_sets(a, spp):
    """Each pixel's samples (rows of ``a``, ``spp`` per pixel) in sorted order."""
    g = np.asarray(a, float).reshape(-1, spp, np.shape(a)[-1])
    return np.array([p[np.lexsort(p.T[::-1])] for p in g])


def same_pixel_sets(a, b, spp) -> bool:
    """Every pixel has the same set of samples in ``a`` and ``b`` (in any order within it)."""
    return np.shape(a) == np.shape(b) and np.allclose(_pixel_sets(a, spp), _pixel_sets(b, spp), rtol=0, atol=1e-6)


def prop_per_pixel_set(got, p, fields, case):
    exp, spp = np.asarray(p["value"], float), int(p["spp"])
    if got.shape != exp.shape:
        return False, f"shape {got.shape}, expected {exp.shape}"
    gs, es = _pixel_sets(got, spp), _pixel_sets(exp, spp)
    for k in range(len(gs)):
        if not np.allclose(gs[k], es[k], rtol=0, atol=1e-6):
            said = next((m["says"] for m in p.get("mistakes", ()) if same_pixel_sets(got, m["value"], spp)), "")
            return False, f"pixel {k}: expected the samples {fmt(es[k])}, got {fmt(gs[k])}" + _said(said)
    return True, ""


def _samples_common(got, p, fields):
    w, h, spp = int(p["width"]), int(p["height"]), int(p["spp"])
    if got.shape != (w * h * spp, 2):
        n = int(round(spp ** 0.5))
        grid = (np.array([(x + (i + 0.5) / n, y + (j + 0.5) / n) for y in range(h) for x in range(w)
                          for j in range(n) for i in range(n)]) if n * n != spp else None)
        said = (f"that is the {n}x{n} grid ({n * n} samples per pixel); the random pattern draws spp = {spp} "
                "samples uniformly over each pixel" if grid is not None and got.shape == grid.shape
                and np.allclose(got, grid, rtol=0, atol=1e-9) else "")
        return None, f"shape {got.shape}, expected {(w * h * spp, 2)}" + _said(said)
    pix = np.arange(w * h * spp) // spp
    base = np.stack([pix % w, pix // w], -1).astype(float)
    off = got.astype(float) - base
    if not np.all((off >= 0) & (off <= 1)):
        k = int(np.argwhere(~np.all((off >= 0) & (off <= 1), axis=1))[0, 0])
        return None, f"sample {k} = {fmt(got[k])} is outside its pixel {tuple(int(b) for b in base[k])}"
    again = fields.get("samples#2")
    if again is not None and not (np.shape(again) == got.shape and np.array_equal(again, got)):
        return None, ("two calls with the same seed gave different samples" +
                      _said("make the generator from the seed in every call: rng = np.random.default_rng(seed)"))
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
            # spread over several cells yet not one per cell: not stratified (all in one cell has other causes)
            said = ("the samples are not stratified: keep sample (i, j) inside its own cell, at "
                    "(x + (i + u)/n, y + (j + v)/n) with u, v uniform in [0, 1)" if len(set(row.tolist())) > 1 else "")
            return False, (f"pixel {k}: its samples are not one per cell of the {n}x{n} sub-grid "
                           f"(cells {sorted(row.tolist())})" + _said(said))
    centres = (cells + 0.5) / n
    if np.allclose(off, centres):
        return False, "every sample sits at its cell centre" + _said("that is the grid: jitter each sample randomly inside its cell")
    jitter = (off * n - cells).reshape(-1, spp, 2)  # where each sample sits inside its cell
    if spp > 1:
        same = np.flatnonzero(np.all(np.abs(jitter - jitter[:, :1]) < 1e-12, axis=(1, 2)))
        if len(same):
            return False, (f"pixel {same[0]}: all its samples sit at the same place in their cells" +
                           _said("draw a new jitter for every sample, not one per pixel"))
    return _independent_pixels(jitter)


def _independent_pixels(offsets):
    """Pixels must not repeat each other's sample offsets (a pattern drawn once and reused)."""
    flat = np.round(offsets.reshape(len(offsets), -1), 12)
    _, first, counts = np.unique(flat, axis=0, return_index=True, return_counts=True)
    if len(offsets) > 1 and np.any(counts > 1):
        k = int(first[np.argmax(counts)])
        twin = int(next(j for j in range(len(flat)) if j != k and np.array_equal(flat[j], flat[k])))
        return False, (f"pixels {k} and {twin} have exactly the same sample offsets" +
                       _said("draw new random numbers for every pixel, not one pattern for all"))
    return True, ""


def prop_samples_random(got, p, fields, case):
    off, msg = _samples_common(got, p, fields)
    if off is None:
        return False, msg
    ok, msg = _independent_pixels(off.reshape(-1, int(p["spp"]), 2))
    if not ok:
        return ok, msg
    distinct = len(np.unique(np.round(off, 9), axis=0))
    if distinct < max(2, len(off) // 2):
        return False, f"only {distinct} distinct sample offsets among {len(off)} samples"
    return True, ""


_RAYS_GRID = ("these rays go through the grid points of their pixels, but the call asks for pattern='jittered': "
              "either the pattern does not reach pixel_samples (pass pattern and seed on, pixel_samples(width, height, "
              "spp, pattern, seed)) or pixel_samples' jittered pattern gives the grid")


def _ray_samples(d, cam, w, h):
    """The pixel positions (x, y) that unit directions ``d`` come from (solve d = k (s_x right + s_y up +
    forward) and undo s_x = (2x/W - 1) tan aspect, s_y = (1 - 2y/H) tan), and k (> 0: ahead)."""
    m = np.stack([np.asarray(cam[k], float) for k in ("right", "up", "forward")], -1)
    abc = np.linalg.solve(m, np.asarray(d, float).T).T
    sx, sy = abc[:, 0] / abc[:, 2], abc[:, 1] / abc[:, 2]
    th, aspect = float(cam["tan_half_fov"]), cam["aspect"] or w / h
    return np.stack([(sx / (th * aspect) + 1) * w / 2, (1 - sy / th) * h / 2], -1), abc[:, 2]


def prop_rays_jittered(got, p, fields, case):
    """Primary rays through jittered samples: unit length, ahead of the camera, and the pixel
    positions they come from are jittered samples (one per sub-cell of their pixel, not the grid)."""
    w, h, spp, cam = int(p["width"]), int(p["height"]), int(p["spp"]), p["camera"]
    if got.shape != (w * h * spp, 3):
        return False, f"shape {got.shape}, expected {(w * h * spp, 3)}"
    g = got.astype(float)
    if not np.all(np.isfinite(g)):
        return False, "contains NaN or infinity"
    length = np.sqrt(np.sum(g * g, axis=-1))
    if np.any(np.abs(length - 1) > 1e-5):
        k = int(np.argmax(np.abs(length - 1)))
        return False, f"ray {k} has length {length[k]:.6g}, not 1" + _said("return normalize(s_x right + s_y up + forward)")
    xy, ahead = _ray_samples(g, cam, w, h)
    if np.any(ahead <= 0):
        return False, f"ray {int(np.argmax(ahead <= 0))} points away from the camera's forward direction"
    again = fields.get("directions#2")
    if again is not None and not (np.shape(again) == got.shape and np.array_equal(again, got)):
        return False, "two calls with the same seed gave different rays"
    n = int(round(spp ** 0.5))
    grid = np.array([(x + (i + 0.5) / n, y + (j + 0.5) / n) for y in range(h) for x in range(w)
                     for j in range(n) for i in range(n)])
    if np.allclose(xy, grid, rtol=0, atol=1e-6):
        return False, "every ray goes through a grid point of its pixel" + _said(_RAYS_GRID)
    base = np.floor(grid)
    off = xy - base
    off = np.where((off < 0) & (off > -1e-9), 0.0, np.where((off > 1) & (off < 1 + 1e-9), 1.0, off))  # rounding at an edge
    ok, msg = prop_samples_jittered(base + off, p, {}, case)
    # the position's causes are pixel_samples' (not this function's): its words are not repeated here
    return ok, ("the pixel positions these rays come from are not jittered samples: " + msg.split(DIAGNOSIS_SEP)[0]
                if not ok else "")


def prop_no_nan(fields, p, case):
    for k, v in flatten(fields).items():
        if np.asarray(v).dtype.kind == "f" and np.any(np.isnan(v)):
            return False, f"{k} contains NaN" + _said(p.get("says", {}).get(k, ""))  # says: words per field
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
        return False, (f"{leaks} of {len(te)} rays through the shared edge miss both triangles (a crack)" +
                       _said("" if leaks > len(te) // 4 else  # far more than rounding leaks: another cause
                             "a watertight test needs the shear into ray space, inclusive edge tests (U, V, W all >= 0 "
                             "or all <= 0) and, in float32, the float64 fallback where one is exactly 0; "
                             "Moller-Trumbore is not watertight"))
    if leaks > len(te) // 4:  # far beyond Moller-Trumbore's rounding leak
        return False, f"{leaks} of {len(te)} rays through the shared edge miss both triangles"
    return True, (f"{leaks} of {len(te)} rays leak through the edge (expected of Moller-Trumbore)" if leaks else "")


def prop_offset_robust(got, p, fields, case):
    pts, n, d = (np.asarray(a) for a in case["args"][:3])
    if got.shape != pts.shape:
        return False, f"shape {got.shape}, expected {pts.shape}"
    dt = pts.dtype
    if got.dtype != dt:
        return False, f"dtype {got.dtype}, expected {dt}" + _said(_offset_dtype_cause(got, p, case))
    return _offset_points(got, p, case)


def _offset_points(got, p, case):
    """The checks of :func:`prop_offset_robust` on points of the right shape and dtype: the
    first failing point's facts, then (after the separator) the cause when every point of the
    case has that mistake's signature."""
    pts, n, d = (np.asarray(a) for a in case["args"][:3])
    dt = pts.dtype
    u = float(np.finfo(dt).eps) / 2
    mag = np.maximum(np.abs(pts.astype(float)).max(axis=-1), float(p.get("scale") or 0.0))
    delta = got.astype(float) - pts.astype(float)
    along = np.sum(delta * n.astype(float), axis=-1)
    dn = np.sum(d.astype(float) * n.astype(float), axis=-1)
    side = np.where(dn < 0, -1.0, 1.0)  # dot = 0 counts as the normal's side (the spec: outward when >= 0)
    dist = np.linalg.norm(delta, axis=-1)
    for i in range(len(pts)):
        if not np.all(np.isfinite(got[i])):
            return False, f"point {i}: {fmt(got[i])}, not a finite point"
        if np.all(got[i] == pts[i]):
            return False, (f"point {i}: the offset point equals the hit point in {dt} (the move was rounded away)"
                           + _said(_offset_perpendicular_cause(got, pts, dn, p, case) or _offset_f64_eps_cause(got, pts, mag)))
        if np.sign(along[i]) != side[i]:
            moved = np.sign(along)[dist > 0]
            wrong = (np.sign(along) != side) & (dist > 0)
            cause = ("every point moved along +n: move along -n where the ray goes through the surface "
                     "(dot(directions, normals) < 0)" if np.all(moved > 0) else
                     "every point moved to the side the ray does not leave on: the sign is reversed, move along "
                     "sign(dot(directions, normals)) * normals" if np.all(moved == -side[dist > 0]) else
                     _offset_negative_size_cause(wrong, pts, along, dist) or _offset_perpendicular_side_cause(wrong, dn, along, dist))
            return False, (f"point {i}: moved to the {'front' if along[i] > 0 else 'back'} of the surface, but the ray "
                           f"leaves on the {'front' if side[i] > 0 else 'back'}" + _said(cause))
        if abs(along[i]) < 2 * u * float(p.get("min_eps") or 0.0) * mag[i]:
            return False, (f"point {i}: moved by {abs(along[i]):.3g} = {abs(along[i]) / (2 * u * mag[i]):.3g} eps of "
                           f"max(|p|, scale) = {mag[i]:.3g}, less than the {p['min_eps']:g} eps this case asks for"
                           + _said(_offset_one_eps_cause(along, u, mag)))
        if abs(along[i]) < u * mag[i]:
            return False, (f"point {i}: moved by {abs(along[i]):.3g}, less than the rounding error bound {u * mag[i]:.3g} "
                           "of the hit point" + _said(_offset_small_cause(delta, along, dist, d, pts, u, mag, p)))
        if dist[i] > 4096 * u * mag[i]:
            return False, (f"point {i}: moved by {dist[i]:.3g}, far more than a few ulps of "
                           f"max(|p|, scale) = {mag[i]:.3g}; thin objects would leak light"
                           + _said(_offset_big_cause(dist, u, mag)))
    return True, ""


@_safe
def _offset_perpendicular_cause(got, pts, dn, p, case):
    """The points that did not move are exactly those whose direction is perpendicular to the
    normal (dot = 0), and every other point is right."""
    still = np.all(got == pts, axis=-1)
    if not np.array_equal(still, dn == 0):
        return ""
    rest = ~still
    if rest.any():
        sub = {**case, "args": [np.asarray(a)[rest] for a in case["args"][:3]] + list(case["args"][3:])}
        ok, _ = _offset_points(got[rest], p, sub)
        if not ok:
            return ""
    return ("the points whose direction is perpendicular to the normal (dot = 0) did not move, and only those: "
            "dot = 0 counts as the normal's side (outward when dot(normals, directions) >= 0); np.sign(0) is 0, "
            "np.where(dot < 0, -1, 1) is not")


@_safe
def _offset_one_eps_cause(along, u, mag):
    """Every point moved by one eps of max(|p|, scale), to within a tenth: a bound with k = 1."""
    ratio = np.abs(along) / (2 * u * mag)
    if np.all((ratio > 0.9) & (ratio < 1.1)):
        return ("every point moved by a single eps of max(|p|, scale) (k = 1): that does not cover the hit point's "
                "own rounding error; move by k eps with k around 8 to 64 (say 16)")
    return ""


def _f64_eps_moves(got, pts, mag):
    """Per point: it moved by a few float64 eps (0.5 to 4096) of ``mag``, the size of a move
    with eps taken from float64 instead of the points' dtype."""
    ratio = np.linalg.norm(got.astype(float) - pts.astype(float), axis=-1) / (np.finfo(np.float64).eps * mag)
    return (ratio >= 0.5) & (ratio <= 4096)


@_safe
def _offset_f64_eps_cause(got, pts, mag):
    """float32 points of which some did not move and every one that did moved by a few float64 eps
    of max(|p|, scale): eps taken from float64 (a move float32 rounds away where p is not tiny)."""
    if pts.dtype != np.float32:
        return ""
    moved = np.linalg.norm(got.astype(float) - pts.astype(float), axis=-1) > 0
    if moved.any() and not moved.all() and np.all(_f64_eps_moves(got, pts, mag)[moved]):
        return ("the points that moved moved by a few float64 eps, and float32 rounds such a move away elsewhere: "
                "take eps from the points' dtype, np.finfo(points.dtype).eps")
    return ""


@_safe
def _offset_perpendicular_side_cause(wrong, dn, along, dist):
    """The points moved to the wrong side are exactly those whose direction is perpendicular
    to the normal, and they moved along the normal (-n)."""
    if (dn == 0).any() and np.array_equal(wrong, dn == 0) and np.all(np.abs(along[wrong]) > 0.9 * dist[wrong]):
        return ("the points whose direction is perpendicular to the normal (dot = 0) moved along -n, and only those: "
                "dot = 0 counts as the normal's side (outward when dot(normals, directions) >= 0), so move along "
                "+n there: np.where(dot < 0, -1, 1)")
    return ""


@_safe
def _offset_negative_size_cause(wrong, pts, along, dist):
    """The points moved to the wrong side are exactly those whose coordinates are all negative,
    and they moved along the normal."""
    neg = np.all(pts.astype(float) < 0, axis=-1)
    if neg.any() and np.array_equal(wrong, neg) and np.all(np.abs(along[wrong]) > 0.9 * dist[wrong]):
        return ("the points that moved to the wrong side are exactly those whose coordinates are all negative: the "
                "size of the move went negative there; size it by the magnitude, np.max(np.abs(points), axis=-1)")
    return ""


@_safe
def _offset_small_cause(delta, along, dist, d, pts, u, mag, p):
    vis = dist > 0
    if not vis.any():
        return ""
    df = d.astype(float)
    cos_d = np.abs(np.sum(delta * df, axis=-1)) / (dist * np.linalg.norm(df, axis=-1) + 1e-300)
    if np.all(cos_d[vis] > 0.9) and np.all(np.abs(along[vis]) < 0.5 * dist[vis]):
        return ("the points moved along the ray direction, not the normal: a ray that grazes the surface barely "
                "leaves it that way; move along the normal, +n or -n")
    size = np.abs(pts.astype(float)).max(axis=-1)
    if float(p.get("scale") or 0) > 0 and np.all((np.abs(along) >= u * size) & (dist <= 4096 * u * size)):
        return "the move is sized by |p| alone: with scale given, size it by max(|p|, scale)"
    if np.all(np.abs(along) < u * mag):
        return ("every point moved less than its rounding error bound: move by a few eps (say 16 eps) of "
                "max(|p|, scale), np.finfo(points.dtype).eps")
    return ""


@_safe
def _offset_big_cause(dist, u, mag):
    if len(mag) < 2 or mag.max() < 1.5 * mag.min():
        return ""  # points of one size: a fixed move and a scaled one look alike
    if dist.max() <= dist.min() * (1 + 1e-6):
        return (f"every point moved by the same distance, {dist[0]:.3g}: a fixed offset fails at other scales; size "
                "the move by the point, a few eps of max(|p|, scale)")
    ratio = dist / (2 * u * mag)
    if ratio.max() < 2 * ratio.min():
        return (f"every point moved by about {np.median(ratio):.3g} eps of max(|p|, scale), far more than needed: "
                "a few eps (say 16) is enough")
    return ""


@_safe
def _offset_dtype_cause(got, p, case):
    pts = np.asarray(case["args"][0])
    ok, _ = _offset_points(got.astype(pts.dtype), p, case)
    if ok:
        return ("the move is right, but the result was promoted to float64: an integer or float64 array in the "
                "arithmetic (np.where(..., -1, 1) is int64) makes it so; keep every factor in points.dtype")
    mag = np.maximum(np.abs(pts.astype(float)).max(axis=-1), float(p.get("scale") or 0.0))
    if np.all(_f64_eps_moves(got, pts, mag)):
        return ("the move is a few float64 eps, which float32 rounds away: take eps from the points' dtype, "
                "np.finfo(points.dtype).eps, and return float32")
    return ""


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
                (f" (missing {lost[:5]})" if lost else f" (length {len(order)}, with repeats)")
                + _said(_bvh_repeat_cause(b)))
    seen = np.zeros(K, int)
    slots = np.zeros(len(order), int)
    stack, visited = [0], []
    while stack:
        k = stack.pop()
        visited.append(k)
        seen[k] += 1
        if seen[k] > 1:
            return f"node {k} is reached twice: not a tree" + _said(_bvh_preorder_cause(b, pmin, pmax, leaf_size, method))
        if count[k] > 0 or left[k] < 0:
            if not (0 <= first[k] and first[k] + count[k] <= len(order)):
                return f"leaf {k}: slots {first[k]}..{first[k] + count[k]} outside order (length {len(order)})"
            prims = order[first[k]:first[k] + count[k]]
            slots[first[k]:first[k] + count[k]] += 1
            if count[k] > leaf_size:
                return (f"leaf {k} holds {count[k]} primitives, more than leaf_size = {leaf_size}"
                        + _said(_bvh_big_leaf_cause(k, prims, pmin, pmax, leaf_size, b)))
            if len(prims) and (np.any(lo[k] > pmin[prims].min(0)) or np.any(hi[k] < pmax[prims].max(0))):
                return f"leaf {k}: its box does not contain its primitives" + _said(_bvh_box_cause(b, k, prims, pmin, pmax))
            continue
        c = int(left[k])
        if not (0 < c and c + 1 < K):
            return (f"node {k}: children {c}, {c + 1} out of range (K = {K})"
                    + _said(_bvh_preorder_cause(b, pmin, pmax, leaf_size, method)))
        for j in (c, c + 1):
            if np.any(lo[k] > lo[j]) or np.any(hi[k] < hi[j]):
                return f"node {k}: its box does not contain its child {j}'s box"
        stack.extend([c, c + 1])
    if P and np.any(slots != 1):
        return (f"{int(np.sum(slots == 0))} primitive slots are in no leaf, {int(np.sum(slots > 1))} in several"
                + _said(_bvh_first_cause(b)))
    size = np.where(count > 0, count, 0).astype(np.int64)  # primitives under each node, leaves up
    for k in reversed(visited):
        if not (count[k] > 0 or left[k] < 0):
            size[k] = size[left[k]] + size[left[k] + 1]
            if size[k] <= leaf_size:
                return (f"node {k} holds {size[k]} primitives, at most leaf_size = {leaf_size}, yet it is split"
                        + _said("a node with exactly leaf_size primitives is a leaf: split only when it holds more "
                                "than leaf_size (count > leaf_size, not >=)" if size[k] == leaf_size else ""))
    return ""


@_safe
def _bvh_preorder_cause(b, pmin, pmax, leaf_size, method):
    """Read with each right child right after its sibling's whole subtree (nodes numbered depth
    first, only the left child stored), the arrays are a valid tree: renumbered with the pair
    layout (right = left + 1) they pass :func:`validate_bvh`."""
    if b.get("_reread"):
        return ""
    left, count = np.asarray(b["left"]), np.asarray(b["count"])
    K = len(left)
    leaf = lambda j: count[j] > 0 or left[j] < 0
    size = {}
    def nodes_under(k, depth=0):  # nodes of k's subtree in the depth-first numbering
        if depth > 64 or not (0 <= k < K):
            raise ValueError("not a depth-first layout")
        if k not in size:
            if leaf(k):
                size[k] = 1
            else:
                c = int(left[k])
                size[k] = 1 + nodes_under(c, depth + 1) + nodes_under(c + nodes_under(c, depth + 1), depth + 1)
        return size[k]
    if nodes_under(0) != K:
        return ""
    new_of, queue, pairs = {0: 0}, [0], {}
    while queue:
        k = queue.pop(0)
        if leaf(k):
            continue
        c = int(left[k])
        kids = (c, c + nodes_under(c))
        base = len(new_of)
        for i, j in enumerate(kids):
            if j in new_of:
                return ""
            new_of[j] = base + i
        pairs[k] = base
        queue += list(kids)
    if len(new_of) != K:
        return ""
    perm = np.empty(K, int)
    for old, new in new_of.items():
        perm[new] = old
    nb = {key: np.asarray(b[key])[perm] for key in ("bounds_min", "bounds_max", "first", "count")}
    nb["left"] = np.array([pairs.get(int(o), -1) if not leaf(int(o)) else left[int(o)] for o in perm], dtype=left.dtype)
    nb["order"], nb["_reread"] = np.asarray(b["order"]), True
    if validate_bvh(nb, pmin, pmax, leaf_size, method):
        return ""
    return ("the right child is not at left + 1: your nodes are numbered depth first (each right child after its "
            "sibling's whole subtree), and read that way the tree is valid; store a node's two children next to "
            "each other (append them as a pair), so the right child is left + 1")


def _bvh_sah_root(b, pmin, pmax, limit):
    """The root's cut judged by the surface area heuristic: SA(child box) x primitives under it,
    summed over the two children, at most ``limit`` (1.5 times the cost of the case's designed cut)."""
    left, first, count, order = (np.asarray(b[k]) for k in ("left", "first", "count", "order"))
    if count[0] > 0 or left[0] < 0:
        return ""  # a root leaf is the leaf rule's failure, checked elsewhere
    sizes, cost = [], 0.0
    for j in (int(left[0]), int(left[0]) + 1):
        prims = np.concatenate([order[first[i]:first[i] + count[i]] for i in _subtree(left, count, j)
                                if count[i] > 0 or left[i] < 0] or [np.zeros(0, int)])
        sizes.append(len(prims))
        if len(prims):
            w = pmax[prims].max(0) - pmin[prims].min(0)
            cost += 2 * (w[0] * w[1] + w[1] * w[2] + w[2] * w[0]) * len(prims)
    if cost <= limit:
        return ""
    # no cause is named: a median cut, a tree with loose boxes or one split along the wrong axis
    # all cost this much here, and the builders that make one often make the others too
    return (f"the root's cut costs {cost:.3g} by the surface area heuristic (SA of each child's box times its "
            f"primitives: {sizes[0]} and {sizes[1]}), more than {limit:.3g}, 1.5 times that of the cut between the two "
            "clusters; method='sah' cuts where SA(left) N(left) + SA(right) N(right) is least")


def _bvh_leaves(b):
    return [k for k in range(len(b["left"])) if b["count"][k] > 0 or b["left"][k] < 0]


@_safe
def _bvh_repeat_cause(b):
    order, first, count = (np.asarray(b[k]) for k in ("order", "first", "count"))
    for k in _bvh_leaves(b):
        prims = order[first[k]:first[k] + count[k]].tolist()
        twice = sorted({p for p in prims if prims.count(p) > 1})
        if twice:
            return (f"leaf {k} lists primitive {twice[0]} more than once: write each of a leaf's primitives into "
                    "order once, all of them")
    return ""


def _bvh_sizes(b):
    """Primitives under each node (leaves' counts summed up the tree)."""
    left, count = np.asarray(b["left"]), np.asarray(b["count"])
    return {k: int(sum(count[j] for j in _subtree(left, count, k) if count[j] > 0 or left[j] < 0))
            for k in range(len(left))}


def _one_bin(cent, lo, hi, bins=16):
    """Whether centroids ``cent`` all fall in one of ``bins`` bins along the widest axis of the box."""
    ax = int(np.argmax(hi - lo))
    length = hi[ax] - lo[ax]
    if length <= 0:
        return True
    idx = np.minimum(((cent[:, ax] - lo[ax]) * (bins / length)).astype(int), bins - 1)
    return bool(np.all(idx == idx[0]))


@_safe
def _bvh_big_leaf_cause(k, prims, pmin, pmax, leaf_size, b=None):
    cent = (pmin[prims] + pmax[prims]) / 2
    equal = bool(np.all(cent == cent[:1]))
    plus1 = len(prims) == leaf_size + 1
    if k == 0 and len(prims) == len(pmin):  # one leaf of everything: a tree that never splits looks the same
        return "" if equal or plus1 else ("the root was never split: split every node with more than leaf_size "
                                          "primitives in two, along the widest centroid axis")
    if not equal and b is not None:
        sizes = _bvh_sizes(b)
        leaves = set(_bvh_leaves(b))
        big = [sizes[j] for j in leaves if sizes[j] > leaf_size]
        split_plus1 = any(sizes[j] == leaf_size + 1 for j in sizes if j not in leaves)
        # the leaf rule off by one: every leaf too big holds leaf_size + 1, and no node of leaf_size + 1 is split
        if plus1 and all(x == leaf_size + 1 for x in big) and not split_plus1:
            return ("a node with leaf_size + 1 primitives must be split: make a leaf only when it holds at most "
                    "leaf_size (count <= leaf_size)")
        box_lo, box_hi = pmin[prims].min(0), pmax[prims].max(0)
        if _one_bin(cent, box_lo, box_hi):
            return ("its centroids all fall in one of 16 bins along the widest axis, so no cut between bins "
                    "separates them, and it was made a leaf: split such a node by count (half and half)")
        return ""
    if equal and not plus1:
        return ("their centroids are all equal, so no axis separates them: split such a node by count (half and "
                "half), as the chapter says")
    return ""


@_safe
def _bvh_box_cause(b, k, prims, pmin, pmax):
    lo, hi = np.asarray(b["bounds_min"], float)[k], np.asarray(b["bounds_max"], float)[k]
    cent = (pmin[prims] + pmax[prims]) / 2
    if np.allclose(lo, cent.min(0)) and np.allclose(hi, cent.max(0)):
        return ("its box is that of its primitives' centroids: a node's box bounds its primitives' boxes, "
                "prim_min.min(axis=0) to prim_max.max(axis=0)")
    return _bvh_first_cause(b)


@_safe
def _bvh_first_cause(b):
    first = np.asarray(b["first"])[_bvh_leaves(b)]
    vals, counts = np.unique(first, return_counts=True)
    if len(first) > 2 and counts.max() > len(first) // 2:
        return (f"{counts.max()} of the {len(first)} leaves start at the same slot, first = {vals[np.argmax(counts)]}: "
                "a leaf's first is where its own primitives start in order (len(order) when the leaf is made)")
    return ""


@_safe
def _bvh_slow_cause(b, pmin, pmax):
    lo, hi = np.asarray(b["bounds_min"], float), np.asarray(b["bounds_max"], float)
    left, first, count, order = (np.asarray(b[k]) for k in ("left", "first", "count", "order"))
    if len(lo) > 1 and np.all(lo == lo[:1]) and np.all(hi == hi[:1]):
        return "every node has the root's box: keep boxes tight, each node's box bounds its own primitives"
    cent = (pmin + pmax) / 2
    leaf = lambda j: count[j] > 0 or left[j] < 0
    under = lambda j: np.concatenate([order[first[i]:first[i] + count[i]] for i in _subtree(left, count, j) if leaf(i)])
    axes, widest = [], []
    for k in range(len(left)):
        if leaf(k):
            continue
        c0, c1 = under(int(left[k])), under(int(left[k]) + 1)
        if not len(c0) or not len(c1):
            continue
        axes.append([ax for ax in range(3) if cent[c0, ax].max() <= cent[c1, ax].min() or cent[c1, ax].max() <= cent[c0, ax].min()])
        widest.append(int(np.argmax(np.ptp(cent[np.r_[c0, c1]], axis=0))))
    if len(axes) > 2 and all(0 in ax for ax in axes) and sum(w != 0 for w in widest) > len(widest) // 4:
        return "every node is split along x: split along the axis where its centroids spread widest"
    return ""


def _subtree(left, count, k):
    out, stack = [], [k]
    while stack:
        j = stack.pop()
        out.append(j)
        if not (count[j] > 0 or left[j] < 0):
            stack += [int(left[j]), int(left[j]) + 1]
    return out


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
    if "sah_root" in p:
        msg = _bvh_sah_root(b, pmin, pmax, float(p["sah_root"]))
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
        return False, f"the tree is slow to traverse: {info}" + _said(_bvh_slow_cause(b, pmin, pmax))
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
        return False, f"stats.nodes_visited: less than one node per ray ({info})" + _said(
            "nothing was counted: count every node whose box is tested in nodes_visited and every primitive tested "
            "in prims_tested" if not nv.any() and not pt.any() else
            "no node was counted: count every node whose box is tested" if not nv.any() else "")
    # limits from the reference walk's counts on the same mesh and rays (ordered, pruned): 1.5
    # times its primitives (twice its nodes: ways of counting them differ) leave room for ties
    # and other counting, none for a walk that does not prune or does not go nearer child first
    if mp > 0.5 * p["n_prims"] or mp > p.get("factor", 1.5) * p["ref_prims"] + 2:
        return False, f"too many primitives tested: {info}" + _said(_stats_swapped_cause(nv, pt, p, fields, case) or _walk_cause(nv, pt, p))
    if mn > 0.75 * p["n_nodes"] or mn > 2 * p["ref_nodes"] + 4:
        return False, f"too many nodes visited: {info}" + _said(_stats_swapped_cause(nv, pt, p, fields, case) or _walk_cause(nv, pt, p))
    return True, info


@_safe
def _stats_swapped_cause(nv, pt, p, fields, case):
    """The counts pass with nodes_visited and prims_tested exchanged, and not as given."""
    if np.array_equal(nv, pt):
        return ""
    ok, _ = prop_traversal_counts({"nodes_visited": pt, "prims_tested": nv}, p, fields, case)
    if ok:
        return ("nodes_visited and prims_tested are the other way round: exchanged, the counts pass; "
                "TraversalStats takes (nodes_visited, prims_tested), in that order")
    return ""


@_safe
def _walk_cause(nv, pt, p):
    """The typical walk whose counts (computed when the case was made) the learner's match."""
    mn, mp = float(nv.mean()), float(pt.mean())
    if np.all(pt == p["n_prims"]) and mn <= 1.5:
        return ("every primitive was tested for every ray: walk the tree and test only the leaves whose boxes the "
                "ray hits")
    for nodes, prims, says in p.get("walks", {}).values():
        if abs(mn - nodes) <= 0.1 * nodes + 1 and abs(mp - prims) <= 0.1 * prims + 1:
            return says
    return ""


PROPS = {
    "per_pixel_set": prop_per_pixel_set,
    "samples_jittered": prop_samples_jittered,
    "samples_random": prop_samples_random,
    "shared_edge": prop_shared_edge,
    "rays_jittered": prop_rays_jittered,
    "offset_robust": prop_offset_robust,
    "bvh_valid": prop_bvh_valid,
    "traversal_counts": prop_traversal_counts,
}


# ---------------------------------------------------------------- one case

def compare_raises(case: dict, fields: dict[str, Any] | None, error: str | None) -> dict | None:
    """A case that expects an exception (``"raises": "ValueError"``, the spec's promise for bad
    arguments, ``"raises_says"`` the words when none is raised, ``"raises_match"`` words of which
    the error must name one, case-insensitive): it passes when the call raised that exception
    type. None for any other case."""
    want = case.get("raises")
    if not want:
        return None
    words = [w.lower() for w in case.get("raises_match", ())]
    if error is not None and (error == want or error.startswith(want + ":") or error.startswith(want + " ")):
        if not words or any(w in error.lower() for w in words):
            return {"score": 1.0, "ok": True, "messages": [], "info": []}
        return {"score": 0.0, "ok": False, "info": [],
                "messages": [f"expected a {want} that names the bad argument, got {error}"]}
    if error is not None:
        msg = f"expected a {want}, got {error}"
    else:
        msg = f"expected a {want}, but the call returned a result" + _said(case.get("raises_says", ""))
    return {"score": 0.0, "ok": False, "messages": [msg], "info": []}


def compare_case(case: dict, fields: dict[str, Any] | None, error: str | None = None,
                 notes: list[str] | None = None) -> dict:
    """Score one case: ``{"score": 0..1, "ok": bool, "messages": [...], "info": [...]}``."""
    raised = compare_raises(case, fields, error)
    if raised is not None:
        return raised
    if error is not None:
        return {"score": 0.0, "ok": False, "messages": [error + _said(_crash_cause(case, error))], "info": []}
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
                    checked_spec = {k: v for k, v in spec.items() if k != "dtype"} if isinstance(got, Listed) else spec
                    ok, msg = (check_close if kind == "close" else check_equal)(checked_spec, np.asarray(got), fields, expected_all)
        except Exception as exc:  # a malformed output must never crash grading
            ok, msg = False, f"{name}: could not be checked ({type(exc).__name__}: {exc})"
        results.append(ok)
        if not ok:
            failed.add(name)
        if msg:
            messages.append(msg)
    decisive_ok = all(ok for spec, ok in zip(checked, results) if spec.get("decisive"))
    swap = diagnose_swap(case, fields, failed) if len(failed) > 1 and decisive_ok else ""  # only when the hits are right
    if swap:  # said once, after the first of the two fields' messages
        k = next((i for i, m in enumerate(messages) if m.split(":")[0] in failed), None)
        if k is not None:
            messages[k] += f"{DIAGNOSIS_SEP}{swap}"
    elif len(failed) > 1:
        order = diagnose_order(case, fields, checked, expected_all)
        if order and messages:
            messages[0] += f"{DIAGNOSIS_SEP}{order}"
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


def _crash_cause(case: dict, error: str) -> str:
    """The case's ``crash_says`` words whose ``match`` (a string, or strings that must all be there)
    is in the error (a broadcast error between the shapes only one mistake of this case makes, on
    the line that reads that argument), or ''."""
    has = lambda m: all(x in error for x in ([m] if isinstance(m, str) else m))
    return next((c["says"] for c in case.get("crash_says", ()) if has(c["match"])), "")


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
