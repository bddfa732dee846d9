"""Grade submissions: run the learner's code in a sandboxed worker, call its functions on the
cases from here, compare here, write results.

Per submission: ``results.json`` (Gradescope format) and ``feedback.md`` (+ diff images);
per batch: ``gradebook.csv``. Every file is written atomically (temp file + rename), so an
interrupted batch can be resumed: submissions with a ``results.json`` are skipped unless
``regrade``. Learner code runs only inside :mod:`autograder.sandbox`; everything it returns
is checked here (:mod:`autograder.compare`), and image checks are rendered here by the course's
pipeline, which calls the learner's functions in the sandbox.
"""
from __future__ import annotations

import csv
import io
import json
import importlib
import importlib.util
import itertools
import os
import sys
import tempfile
import threading
import time
import types
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import cases as C
from . import sandbox, wire
from .compare import OutputError, compare_case, hidden_feedback, normalise, weighted
from .config import CHAPTERS, EXERCISES, LIMITS, REFERENCE_DIR, ROOT, SCENES_DIR, Limits, chapter_key
from .extract import Cell, extract, graded_cells
from .runcase import build_args, call_case
from .session import NoSandbox, Reply, Session

SOLUTIONS_DIR = str(ROOT / "solutions")
def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` via a temp file and a rename, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


# ---------------------------------------------------------------- reference functions and times

def reference(name: str):
    """The course's version of exercise ``name`` (runs on the grader's side only)."""
    return getattr(importlib.import_module("solutions." + EXERCISES[name].module), name)


def _classes() -> dict[str, type]:
    from solutions.bvh import BVH, TraversalStats
    from solutions.camera import Camera
    return {"Camera": Camera, "BVH": BVH, "TraversalStats": TraversalStats}


def _record(name: str, fields: dict):
    """A record the worker sent as the course's dataclass of that name; its fields if they do not fit."""
    cls = _classes().get(name)
    try:
        return cls(**fields) if cls else fields
    except TypeError:
        return fields


_ref_seconds: dict = {}
_ref_seconds_lock = threading.Lock()


def reference_seconds(key: str, run) -> float:
    """How long the reference takes for ``key`` on this machine (the best of three runs of ``run``),
    measured once per process: time limits are multiples of it."""
    with _ref_seconds_lock:
        if key not in _ref_seconds:
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                run()
                best = min(best, time.perf_counter() - t0)
            _ref_seconds[key] = best
        return _ref_seconds[key]


def exercise_limit(ex: str, cases: list[dict], limits: Limits) -> tuple[float, float]:
    """``(limit, reference seconds)`` for all of ``cases`` of ``ex``."""
    def run():
        for c in cases:
            call_case(reference(ex), c, _classes())
    ref = reference_seconds(f"exercise {ex} {len(cases)}", run)
    return max(limits.timeout_s, limits.relative_limit * ref), ref


def _limit_text(what: str, took: float, limit: float, ref: float, floor: float, factor: float) -> str:
    return (f"time limit: {what} took more than {took:.1f} s; the limit is {limit:.1f} s "
            f"({factor:g}x the course's version, {ref:.3f} s on this machine, and at least {floor:g} s)")


# ---------------------------------------------------------------- running an exercise's cases

def _counted(fn, calls: dict, name: str):
    def counted(*a, **k):
        calls[name] = calls.get(name, 0) + 1
        return fn(*a, **k)
    return counted


def run_cases(session: Session, ex: str, cases: list[dict], limits: Limits, visible: bool = True) -> dict:
    """Call the learner's ``ex`` on ``cases`` in ``session``: per-case results, problems, whether it
    is implemented, and which reference functions it called (its ``uses``)."""
    limit, ref = exercise_limit(ex, cases, limits)
    used: dict[str, int] = {}
    bind = {u: _counted(reference(u), used, u) for u in EXERCISES[ex].uses}
    results, problems, spent, crashes = [], [], 0.0, 0
    not_implemented, stop = False, ""
    for case in cases:
        if stop:
            results.append({"score": 0.0, "ok": False, "messages": [stop], "info": [], "status": "not_run"})
            continue
        fields, notes, error, status, output = None, [], None, "ok", ""
        for attempt in range(2 if case.get("repeat") else 1):
            args, kwargs = build_args(case, _classes())
            rep = session.call(ex, args, kwargs, max(limit - spent, 0.05), bind, records=_record)
            spent += rep.seconds
            output += rep.output
            if rep.kind != "ok":
                break
            try:
                got, n = normalise(ex, rep.value)
            except OutputError as exc:
                rep = Reply("error", error=str(exc))
                break
            if attempt == 0:
                fields, notes = got, n
            else:
                fields.update({k + "#2": v for k, v in got.items()})
        if rep.kind == "not_implemented":
            not_implemented = True
            results.append({"score": 0.0, "ok": False, "messages": ["not implemented yet"], "info": [],
                            "status": "not_implemented"})
            continue
        if rep.kind == "timeout":
            error, status = _limit_text(f"`{ex}` on its {len(cases)} cases", spent, limit, ref,
                                        limits.timeout_s, limits.relative_limit), "timeout"
            stop = "not run: the exercise's time limit was reached"
        elif rep.kind == "crash":
            error, status = rep.error, "crash"
            crashes += 1
            if crashes > limits.max_restarts:
                stop = f"not run: the Python process crashed {crashes} times"
        elif rep.kind == "error":
            error, status = rep.error, "error"
        if error is not None:
            fields = None
        r = compare_case(case, fields, error, notes)
        r.update(status=status, output=output if visible else "")
        if status in ("timeout", "crash"):
            problems.append(f"case {case['name'] if visible else '(hidden)'}: {error}")
        results.append(r)
    return {"results": results, "problems": problems, "not_implemented": not_implemented, "used": used,
            "seconds": spent}


# ---------------------------------------------------------------- image checks

REFERENCE_CACHE = Path(tempfile.gettempdir()) / "autograder-reference-cache"
_ref_lock = threading.Lock()


_ref_images: dict[str, np.ndarray] = {}


def reference_image(check) -> np.ndarray:
    """``assets/reference/grade_<name>.png`` if committed, else the reference pipeline's render
    (made once, in this trusted process, and cached)."""
    from .selfcheck import load_reference
    if check.reference in _ref_images:
        return _ref_images[check.reference]
    if (REFERENCE_DIR / check.reference).exists():
        return _ref_images.setdefault(check.reference, load_reference(check.reference))
    with _ref_lock:
        scene = SCENES_DIR / check.scene
        key = f"{check.reference[:-4]}_{int(scene.stat().st_mtime)}_{check.size[0]}x{check.size[1]}.npy"
        path = REFERENCE_CACHE / key
        if path.exists():
            return np.load(path, allow_pickle=False)
        img = render_reference(check)
        REFERENCE_CACHE.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        np.save(buf, img, allow_pickle=False)
        atomic_write(path, buf.getvalue())
        return img


def render_reference(check) -> np.ndarray:
    from solutions.render import render
    from solutions.scene import load_scene
    from .compare import to_uint8
    scene = load_scene(str(SCENES_DIR / check.scene))
    for k, v in check.settings:
        setattr(scene.settings, k, v)
    return to_uint8(render(scene, *check.size)[0])


_copies = itertools.count()


def _library_copy() -> str:
    """A fresh copy of the ``solutions`` package under a name of its own, whose functions can be
    swapped for one render without touching the package other threads use."""
    name = f"_solutions_render_{next(_copies)}"
    spec = importlib.util.spec_from_file_location(name, SOLUTIONS_DIR + "/__init__.py",
                                                  submodule_search_locations=[SOLUTIONS_DIR])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    for f in sorted(os.listdir(SOLUTIONS_DIR)):
        if f.endswith(".py") and f not in ("__init__.py", "__main__.py", "widgets.py"):
            importlib.import_module(f"{name}.{f[:-3]}")
    return name


def _drop_copy(name: str) -> None:
    for k in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
        del sys.modules[k]


def _swap(pkg: str, name: str, new) -> None:
    """Every use of exercise ``name`` in the copy ``pkg`` (module globals, default arguments) -> ``new``."""
    mods = [m for k, m in sys.modules.items() if k.startswith(pkg + ".")]
    old = getattr(sys.modules[f"{pkg}.{EXERCISES[name].module}"], name)
    for m in mods:
        for k, v in list(vars(m).items()):
            if v is old:
                setattr(m, k, new)
            elif isinstance(v, types.FunctionType):
                if v.__defaults__ and any(d is old for d in v.__defaults__):
                    v.__defaults__ = tuple(new if d is old else d for d in v.__defaults__)
                if v.__kwdefaults__ and any(d is old for d in v.__kwdefaults__.values()):
                    v.__kwdefaults__ = {k2: new if d is old else d for k2, d in v.__kwdefaults__.items()}


class _RenderStop(Exception):
    """A learner function failed inside a render: the render stops with this message."""


def _proxy(session: Session, ex: str, pkg: str, state: dict, bind: dict):
    """A stand-in for exercise ``ex`` in the copy ``pkg`` that calls the learner's version."""
    classes = {}
    for m in ("bvh", "camera"):
        mod = sys.modules[f"{pkg}.{m}"]
        classes.update({n: getattr(mod, n) for n in ("BVH", "TraversalStats", "Camera") if hasattr(mod, n)})

    def record(name, fields):
        if name not in classes:
            raise wire.WireError(f"returned a {name}")
        return classes[name](**fields)

    def call(*args, **kwargs):
        left = state["deadline"] - time.monotonic()
        if left <= 0:
            raise _RenderStop("timeout")
        state["calls"][ex] = state["calls"].get(ex, 0) + 1
        rep = session.call(ex, list(args), kwargs, left, bind, records=record)
        if rep.kind == "timeout":
            raise _RenderStop("timeout")
        if rep.kind != "ok":
            state["error"] = (ex, rep.kind, rep.error or rep.kind)
            raise _RenderStop(rep.kind)
        # The pipeline computes on with what came back: a wrong shape would broadcast into
        # arrays far larger than any render needs. The course's version says what to expect.
        try:
            want = reference(ex)(*args, **kwargs)
        except Exception:  # noqa: BLE001 - nothing to compare with
            want = None
        wrong = _shape_mismatch(rep.value, want)
        if wrong:
            state["error"] = (ex, "error", wrong)
            raise _RenderStop("error")
        return rep.value
    call.__name__ = ex
    return call


def _shape_mismatch(got, want, where: str = "the result") -> str:
    """How ``got`` differs in structure or array shape from ``want`` ('' if it does not)."""
    if isinstance(want, tuple):
        if not isinstance(got, (tuple, list)) or len(got) != len(want):
            return f"{where} is not a tuple of {len(want)} values"
        for k, (g, w) in enumerate(zip(got, want)):
            msg = _shape_mismatch(g, w, f"value {k + 1} of the result")
            if msg:
                return msg
        return ""
    if isinstance(want, np.ndarray) and np.shape(got) != want.shape:
        return f"{where} has shape {np.shape(got)}, expected {want.shape}"
    return ""


def render_with(session: Session, chapter: str, check, learner: set[str], limit: float, solo: bool = False) -> dict:
    """Render ``check`` with the course's pipeline on this side, the exercises in ``learner`` being
    the learner's (called in the sandbox) and the rest the course's. ``solo``: the learner's
    functions call the course's versions of the exercises they use. Returns ``{"image" | "error",
    "calls", "seconds"}``."""
    from .compare import to_uint8
    pkg = _library_copy()
    state = {"deadline": time.monotonic() + limit, "calls": {}, "error": None}
    t0 = time.monotonic()
    try:
        for ex in learner:
            bind = {u: reference(u) for u in EXERCISES[ex].uses} if solo else {}
            _swap(pkg, ex, _proxy(session, ex, pkg, state, bind))
        scene = sys.modules[f"{pkg}.scene"].load_scene(str(SCENES_DIR / check.scene))
        for k, v in check.settings:
            setattr(scene.settings, k, v)
        with np.errstate(all="ignore"):
            image = to_uint8(sys.modules[f"{pkg}.render"].render(scene, *check.size)[0])
        out = {"image": image}
    except _RenderStop as exc:
        if str(exc) == "timeout":
            out = {"error": "timeout"}
        else:
            ex, kind, err = state["error"]
            out = {"error": kind, "exercise": ex, "message": err}
    except MemoryError:
        out = {"error": "error", "message": "the render ran out of memory with your functions"}
    except Exception as exc:  # noqa: BLE001 - what the learner's functions returned broke the pipeline
        out = {"error": "error", "message": f"with what your functions returned, the render failed: "
                                            f"{type(exc).__name__}: {str(exc)[:300]}"}
    finally:
        _drop_copy(pkg)
    out.update(calls=state["calls"], seconds=time.monotonic() - t0)
    return out


def image_limit(check, limits: Limits) -> tuple[float, float]:
    ref = reference_seconds(f"image {check.name}", lambda: render_reference(check))
    return max(limits.image_timeout_s, limits.image_relative_limit * ref), ref


_involved: dict[str, list[str]] = {}


def involved(check, chapter: str) -> list[str]:
    """The chapter's exercises the course's render of ``check`` calls, and those they use."""
    with _ref_lock:
        if check.name not in _involved:
            pkg = _library_copy()
            calls: dict[str, int] = {}
            try:
                for ex in CHAPTERS[chapter].exercises:
                    mod = sys.modules[f"{pkg}.{EXERCISES[ex].module}"]
                    _swap(pkg, ex, _counted(getattr(mod, ex), calls, ex))
                scene = sys.modules[f"{pkg}.scene"].load_scene(str(SCENES_DIR / check.scene))
                for k, v in check.settings:
                    setattr(scene.settings, k, v)
                sys.modules[f"{pkg}.render"].render(scene, *check.size)
            finally:
                _drop_copy(pkg)
            found = [e for e in CHAPTERS[chapter].exercises if e in calls]
            found += [u for e in list(found) for u in EXERCISES[e].uses if u not in found]
            _involved[check.name] = found
        return _involved[check.name]


def _passes(r: dict, exp, check) -> tuple[bool, dict | None]:
    from .compare import compare_images
    if "image" not in r:
        return False, None
    cmp = compare_images(r["image"], exp, check.tolerance)
    return (not cmp.get("error") and cmp["fraction_ok"] >= check.min_fraction_ok), cmp


def run_image(session: Session, chapter: str, check, limits: Limits = LIMITS) -> dict:
    """Render the check's scene with the learner's functions and compare it here. The points are
    shared by the exercises the render involves: each keeps its share when the image is right
    with it (with all the learner's functions, or, if that fails, with that one the learner's and
    the others the course's), so one broken exercise costs its share and the feedback names it."""
    exp = reference_image(check)
    limit, ref = image_limit(check, limits)
    inv = involved(check, chapter)
    mine = [e for e in inv if e in session.defined]
    missing = [e for e in inv if e not in session.defined]
    res = {"name": check.name, "max_score": check.points, "score": 0.0, "fraction_ok": 0.0, "message": "",
           "diff": None, "got": None, "broken": []}
    names = lambda es: ", ".join(f"`{e}`" for e in es)  # noqa: E731
    if not mine:
        res["message"] = f"not rendered: {names(missing)} not defined"
        return res
    r = render_with(session, chapter, check, set(mine), limit)
    if r.get("error") == "timeout":
        res["message"] = "the render " + _limit_text("with your functions", r["seconds"], limit, ref,
                                                     limits.image_timeout_s, limits.image_relative_limit)
        return res
    ok, cmp = _passes(r, exp, check)
    if cmp and not cmp.get("error"):
        res.update(fraction_ok=cmp["fraction_ok"], diff=cmp["diff"], got=r["image"], expected=exp)
    if "image" not in r:
        first = f"`{r['exercise']}`: {r['message']}" if "exercise" in r else r.get("message", "")
        first = ("not rendered: `%s` is not implemented yet" % r["exercise"] if r.get("error") == "not_implemented"
                 else f"the render failed: {first}")
    else:
        first = cmp["error"] if cmp.get("error") else _image_text(cmp, check)
    if ok:
        good, bad = mine, []
    else:
        good, bad = [], []
        for e in mine:
            s = render_with(session, chapter, check, {e}, limit, solo=True)
            (good if _passes(s, exp, check)[0] else bad).append(e)
    res["broken"] = bad
    share = check.points / len(inv)
    res["score"] = round(share * len(good), 4) if (ok or bad) else round(share * len(good) / 2, 4)
    why = []
    if bad:
        why.append(f"with the course's versions of the others, the image goes wrong with your {names(bad)}")
    elif not ok:
        why.append("each of your functions renders it right with the course's others, but not all of them together "
                   "(half their share)")
    if missing:
        why.append(f"rendered with the course's {names(missing)}, which you have not written: "
                   f"{len(missing)} of {len(inv)} shares of the points lost")
    res["message"] = first + "".join(f" — {w}" for w in why)
    return res


def _image_text(cmp: dict, check) -> str:
    f = cmp["fraction_ok"]
    return (f"{1 - f:.2%} of pixels differ by more than {check.tolerance} levels (max difference {cmp['max_diff']}, "
            f"PSNR {cmp['psnr']:.1f} dB; at most {1 - check.min_fraction_ok:.1%} may differ)")


# ---------------------------------------------------------------- one submission

def detect_chapter(path: Path, cells: list[Cell]) -> str:
    """The chapter from the file name (``02_...``), else the one most of the exercise cells belong to."""
    for ch in CHAPTERS:
        if path.name.startswith(ch) or path.name.startswith(ch[:3]):
            return ch
    names = [c.name for c in cells if c.name]
    votes = {ch: sum(EXERCISES[n].chapter == ch for n in names) for ch in CHAPTERS}
    best = max(votes, key=votes.get)
    if votes[best] == 0:
        raise ValueError(f"{path.name}: no exercise cells found (first line '# EXERCISE: name'); pass --chapter")
    return best


def _points(chapter: str, exercise: str, hidden: list[dict]) -> tuple[float, float]:
    p = EXERCISES[exercise].points
    share = CHAPTERS[chapter].hidden_share if hidden else 0.0
    return p * (1 - share), p * share


def isolation_mode(isolate: bool | str) -> str:
    """``True`` -> the full sandbox, ``False`` -> none, or a mode of :data:`autograder.sandbox.MODES`."""
    return "namespaces" if isolate is True else "none" if isolate is False else isolate


def isolation_problem(isolate: bool | str) -> str | None:
    """Why learner code cannot be isolated here (``None`` if it can, or if isolation is off)."""
    return sandbox.problem_for(isolation_mode(isolate))


def grade_submission(path: str | Path, chapter: str | None = None, hidden_seed: int | None = None,
                     limits: Limits = LIMITS, exercises: list[str] | None = None, images: bool = True,
                     isolate: bool | str = True) -> dict:
    """Grade one notebook or .py file; returns the report (see :func:`results_json`).

    ``isolate``: see :func:`isolation_mode`; ``False`` runs learner code without the sandbox, for
    trusted work only."""
    path = Path(path)
    t0 = time.monotonic()
    report = {"submission": str(path), "tests": [], "notes": [], "exercises": {}, "images": {}}
    problem = isolation_problem(isolate)
    if problem:
        raise NoSandbox(problem)
    try:
        found, _meta = extract(path)
        chapter = chapter_key(chapter) if chapter else detect_chapter(path, found)
        cells = graded_cells(path, chapter)
    except (ValueError, OSError) as exc:
        chapter = chapter_key(chapter) if chapter else None
        report["notes"].append(str(exc))
        cells = []
        if chapter is None:
            report.update(chapter=None, score=0.0, max_score=0.0, seconds=time.monotonic() - t0)
            return report
    report["chapter"] = chapter
    for c in cells:
        if c.error:
            report["notes"].append(c.error)
        if c.note:
            report["notes"].append(c.note)
    runnable = [{"name": c.name or c.label or "top-level code", "source": c.source} for c in cells if not c.error]
    run_index = [i for i, c in enumerate(cells) if not c.error]
    mode = isolation_mode(isolate)
    public = Session(runnable, chapter, limits, mode)
    hidden = Session(runnable, chapter, limits, mode) if hidden_seed is not None else None
    try:
        for ex in exercises or CHAPTERS[chapter].exercises:
            report["exercises"][ex] = grade_public(cells, ex, chapter, hidden_seed, limits, public, hidden is not None)
        if images and not exercises:
            for check in CHAPTERS[chapter].images:
                if (SCENES_DIR / check.scene).exists():
                    try:
                        public.ensure()
                    except RuntimeError as exc:
                        report["images"][check.name] = {"name": check.name, "max_score": check.points,
                                                        "score": 0.0, "message": str(exc), "diff": None}
                        continue
                    report["images"][check.name] = run_image(public, chapter, check, limits)
        public.close()   # before any hidden run starts
        for ex, res in report["exercises"].items():
            finish_exercise(res, hidden, limits)
    finally:
        public.close()
        if hidden:
            hidden.close()
    failed = {runnable[k]["name"]: v for k, v in public.cell_errors.items() if cells[run_index[k]].name == ""}
    report["failed_cells"] = list(failed)
    for name, err in failed.items():
        report["notes"].append(f"{name} failed: {err}")
    if public.cell_output.strip():
        report["notes"].append("output while running your cells:\n" + public.cell_output[:2000])
    parts = list(report["exercises"].values()) + list(report["images"].values())
    report["score"] = sum(e["score"] for e in parts)
    report["max_score"] = sum(e["max_score"] for e in parts)
    report["seconds"] = time.monotonic() - t0
    return report


def grade_exercise(cells: list[Cell], ex: str, chapter: str, hidden_seed: int | None, limits: Limits,
                   public: Session, hidden: Session | None = None) -> dict:
    """Grade one exercise on its public (and, with a seed, hidden) cases: score, per-case results, feedback."""
    return finish_exercise(grade_public(cells, ex, chapter, hidden_seed, limits, public, hidden is not None),
                           hidden, limits)


def grade_public(cells: list[Cell], ex: str, chapter: str, hidden_seed: int | None, limits: Limits,
                 public: Session, with_hidden: bool = True) -> dict:
    """The public half of :func:`grade_exercise`; :func:`finish_exercise` runs the hidden cases.
    The two halves are apart so that no public run follows a hidden one: learner code in a
    hidden run has nobody to pass what it saw to."""
    pub_cases = C.public_cases(ex)
    hid_cases = C.hidden_cases(ex, hidden_seed) if hidden_seed is not None and with_hidden else []
    pub_pts, hid_pts = _points(chapter, ex, hid_cases)
    mine = [c for c in cells if c.name == ex]
    res = {"name": ex, "max_score": pub_pts + hid_pts, "score": 0.0, "public": [], "hidden_passed": 0,
           "hidden_total": len(hid_cases), "feedback": [], "status": "graded"}
    if mine and all(c.error for c in mine):
        res.update(status="syntax", feedback=[mine[-1].error + " — fix it and run the cell; nothing else was graded for this exercise"])
        return res
    try:
        public.ensure()
    except RuntimeError as exc:
        res.update(status="crash", feedback=[str(exc)])
        return res
    labels = {k: c["name"] for k, c in enumerate(public.cells)}
    own = [labels[k] for k in public.cell_errors if labels.get(k) == ex]
    if own:
        res["feedback"].append(f"running the `{ex}` cell failed: " +
                               next(v for k, v in public.cell_errors.items() if labels.get(k) == ex))
    if ex not in public.defined:
        if not mine:
            res.update(status="missing", feedback=[f"no exercise cell for `{ex}` was found (its first line must be "
                                                   f"`# EXERCISE: {ex}`)"])
        else:
            res.update(status="undefined")
            res["feedback"].append(f"`{ex}` is not defined after running your cells")
        return res
    run = run_cases(public, ex, pub_cases, limits, visible=True)
    if run["not_implemented"]:
        res.update(status="not_implemented", score=0.0,
                   feedback=[f"`{ex}`: not implemented yet (the cell still raises NotImplementedError)"])
        return res
    pres = run["results"]
    res["score"] = round(weighted(pres, pub_cases, pub_pts), 4)
    res["public"] = [{"name": c["name"], "score": r["score"], "ok": r["ok"], "messages": r["messages"],
                      "hint": c["hint"], "info": r["info"], "output": r.get("output", "")} for c, r in zip(pub_cases, pres)]
    res["problems"] = run["problems"]
    res["seconds"] = run["seconds"]
    if run["used"]:
        res["feedback"].append(f"graded with the course's {', '.join(f'`{u}`' for u in sorted(run['used']))} "
                               f"where your `{ex}` calls it, so a mistake there costs points in that exercise only")
    res["feedback"] += sorted({n for r in pres for n in r.get("info", []) if "converted" in n})
    if hid_cases:
        res["_hidden"] = (hid_cases, hid_pts)
    return res


def finish_exercise(res: dict, hidden: Session | None, limits: Limits) -> dict:
    """Run the hidden cases of an exercise graded by :func:`grade_public` in ``hidden``, a process of
    their own: nothing learner code prints, raises or returns there is shown, only how many pass."""
    pending = res.pop("_hidden", None)
    if pending is None or hidden is None:
        return res
    hid_cases, hid_pts = pending
    secret = run_cases(hidden, res["name"], hid_cases, limits, visible=False)
    res["score"] = round(res["score"] + weighted(secret["results"], hid_cases, hid_pts), 4)
    res["hidden_passed"] = sum(r["ok"] for r in secret["results"])
    res["hidden_text"] = hidden_feedback(hid_cases, secret["results"])
    if secret["problems"]:
        res["problems"].append("a hidden case crashed or ran out of time")
    return res


# ---------------------------------------------------------------- writing results

def exercise_text(e: dict) -> str:
    """The plain-text feedback of one graded exercise (as in ``feedback.md`` and ``results.json``)."""
    lines = list(e["feedback"])
    if e["status"] == "graded":
        ok = sum(c["ok"] for c in e["public"])
        lines.insert(0, f"public cases: {ok} of {len(e['public'])} pass" +
                     (f"; hidden cases: {e['hidden_passed']} of {e['hidden_total']} pass" if e["hidden_total"] else ""))
        for c in e["public"]:
            if not c["ok"]:
                lines.append(f"✗ {c['name']}: " + "; ".join(c["messages"]))
                lines.append(f"  hint: {c['hint']}")
                if c.get("output", "").strip():
                    lines.append("  your output: " + c["output"][:500].replace("\n", "\n    "))
            for i in c["info"]:
                if "converted" not in i:
                    lines.append(f"· {c['name']}: {i}")
        for p in e.get("problems", []):
            lines.append(f"! {p}")
        if e["hidden_total"] and e["hidden_passed"] < e["hidden_total"] and e.get("hidden_text"):
            lines.append(e["hidden_text"])
    return "\n".join(lines)


def results_json(report: dict) -> dict:
    """The report in Gradescope's ``results.json`` format."""
    tests = []
    for name, e in report["exercises"].items():
        tests.append({"name": f"{report['chapter']}: {name}", "score": round(e["score"], 3),
                      "max_score": round(e["max_score"], 3), "output": exercise_text(e), "visibility": "visible"})
    for name, im in report.get("images", {}).items():
        tests.append({"name": f"{report['chapter']}: image {name}", "score": round(im["score"], 3),
                      "max_score": round(im["max_score"], 3), "output": im["message"] +
                      ("\nsee image_" + name + "_diff.png in the feedback (red: pixels off)" if im.get("diff") is not None else ""),
                      "visibility": "visible"})
    return {"score": round(report.get("score", 0.0), 3), "max_score": round(report.get("max_score", 0.0), 3),
            "output": "\n".join(report["notes"]) or f"{report.get('chapter')}: graded",   # no time: it would tell how the hidden run went
            "visibility": "visible", "stdout_visibility": "hidden", "tests": tests,
            "extra_data": {"chapter": report.get("chapter"), "submission": Path(report["submission"]).name}}


def feedback_md(report: dict) -> str:
    """The report as Markdown for the learner."""
    out = [f"# Feedback: {Path(report['submission']).name}", "",
           f"**Chapter {report.get('chapter')}: {report.get('score', 0):.1f} / {report.get('max_score', 0):.1f} points**", ""]
    for n in report["notes"]:
        out.append(f"> {n}")
    out += ["", "| exercise | points | status |", "|---|---|---|"]
    for name, e in report["exercises"].items():
        status = {"graded": "✓" if e["score"] >= e["max_score"] - 1e-9 else "partly",
                  "not_implemented": "not implemented yet", "missing": "missing", "syntax": "syntax error",
                  "undefined": "not defined"}.get(e["status"], e["status"])
        out.append(f"| `{name}` | {e['score']:.1f} / {e['max_score']:.1f} | {status} |")
    for name, im in report.get("images", {}).items():
        out.append(f"| image `{name}` | {im['score']:.1f} / {im['max_score']:.1f} | {im['message'][:60]} |")
    for name, im in report.get("images", {}).items():
        out += ["", f"## image `{name}`", "", im["message"]]
        if im.get("diff") is not None:
            out += ["", "| yours | expected | difference |", "|---|---|---|",
                    f"| ![yours](image_{name}_got.png) | ![expected](image_{name}_expected.png) | ![diff](image_{name}_diff.png) |"]
    for name, e in report["exercises"].items():
        text = exercise_text(e)
        if text:
            out += ["", f"## `{name}`", "", "```text", text.replace("```", "'''"), "```"]
    return "\n".join(out) + "\n"


def write_outputs(report: dict, out_dir: Path) -> None:
    """Write the image checks' PNGs, ``feedback.md`` and, last, ``results.json`` into ``out_dir``."""
    from .selfcheck import _png
    for name, im in report.get("images", {}).items():
        if im.get("diff") is not None:
            for k in ("got", "expected", "diff"):
                atomic_write(out_dir / f"image_{name}_{k}.png", _png(im[k]))
    atomic_write(out_dir / "feedback.md", feedback_md(report))
    atomic_write(out_dir / "results.json", json.dumps(results_json(report), indent=1))  # last: marks it done


# ---------------------------------------------------------------- batches

def _refusal(p: Path, inside: Path | None) -> str:
    """Why submission ``p`` is refused ('' if it is not): a symbolic link, or a file outside its folder."""
    if p.is_symlink():
        return f"{p.name} is a symbolic link: hand in the notebook itself"
    if inside is not None and not (os.path.realpath(p) + os.sep).startswith(os.path.realpath(inside) + os.sep):
        return f"{p.name} resolves outside the submission folder"
    if not p.is_file():
        return f"{p.name} is not a regular file"
    return ""


def _learner_files(folder: Path) -> list[Path]:
    """Notebooks and .py files below a learner's folder, without following symbolic links to folders."""
    out = []
    for top, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = sorted(d for d in dirs if d != ".ipynb_checkpoints" and not d.startswith("."))
        out += [Path(top) / f for f in sorted(files) if f.endswith((".ipynb", ".py"))]
    return out


def find_submissions(paths: list[str], refused: dict | None = None) -> list[tuple[str, Path]]:
    """``(id, file)`` for every submission in ``paths`` (files, or folders of files or of per-learner folders).

    Ids name the output folders: made safe (no path separators, never ``.``, ``..`` or hidden) and
    unique (case-insensitively) against every other id and the batch's own files: each id keeps its
    plain name if it is the first with it, later ones get ``-2``, ``-3``... skipping taken names.
    Submissions that are symbolic links or resolve outside their folder are refused: their id
    maps to the reason in ``refused`` (they keep a row in the gradebook)."""
    subs = []
    for p in map(Path, paths):
        if p.is_dir() and not p.is_symlink():
            for q in sorted(p.iterdir()):
                if q.name.startswith("."):
                    continue
                if q.suffix in (".ipynb", ".py") and (q.is_file() or q.is_symlink()):
                    subs.append((q.stem, q, _refusal(q, p)))
                elif q.is_dir() and not q.is_symlink():
                    nbs = _learner_files(q)
                    if nbs:
                        nbp = [x for x in nbs if x.suffix == ".ipynb"] or nbs
                        subs.append((q.name, nbp[0], _refusal(nbp[0], q)))
                elif q.is_symlink():
                    subs.append((q.name, q, f"{q.name} is a symbolic link: hand in the notebook itself"))
        elif p.suffix in (".ipynb", ".py"):
            subs.append((p.stem, p, _refusal(p, None)))
        else:
            raise SystemExit(f"{p}: not a notebook, .py file or folder")
    files, unique = set(), []
    for sid, p, why in subs:   # the same file named twice (a folder and a file in it) is graded once
        key = str(p.absolute()) if why else os.path.realpath(p)
        if key not in files:
            files.add(key)
            unique.append((_safe_id(sid), p, why))
    taken = {n.casefold() for n in BATCH_FILES}
    ids: list[str | None] = []
    for sid, _, _ in unique:
        keep = sid.casefold() not in taken
        ids.append(sid if keep else None)
        taken.add(sid.casefold())
    out = []
    for (sid, p, why), got in zip(unique, ids):
        if got is None:
            n = 2
            while f"{sid}-{n}".casefold() in taken:
                n += 1
            got = f"{sid}-{n}"
            taken.add(got.casefold())
        out.append((got, p))
        if why and refused is not None:
            refused[got] = why
    return out


BATCH_FILES = ("gradebook.csv",)   # what a batch writes into its output folder, besides hidden (".") names
STATE_FILE = ".fingerprints.json"  # in the output folder: per id, the fingerprint and status it was graded with


def _safe_id(name: str) -> str:
    """``name`` as a folder name: no path separators or control characters, not hidden, never ``.`` or ``..``."""
    s = "".join("_" if c in "/\\" or ord(c) < 32 else c for c in name).strip()
    n = len(s) - len(s.lstrip("."))
    return "_" * n + s[n:] or "_"


def _case_version() -> str:
    """A digest of the case set: the public case files and the code that makes cases, expectations and points."""
    import hashlib
    h = hashlib.sha256()
    here = Path(C.__file__).parent
    for f in [Path(C.case_file(ch)) for ch in CHAPTERS] + [here / "cases.py", here / "truth.py", here / "config.py"]:
        h.update(f.name.encode() + b"\0")
        h.update(f.read_bytes() if f.exists() else b"-")
    return h.hexdigest()


def _fingerprint(p: Path, chapter: str | None, hidden_seed: int | None, limits: Limits, images: bool,
                 case_version: str, isolate: bool | str = True) -> str:
    """What a submission's results depend on; a resumed batch grades again when it changes."""
    import dataclasses
    import hashlib
    data = {"file": p.name, "sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "hidden_seed": hidden_seed,
            "chapter": chapter_key(chapter) if chapter else None, "limits": dataclasses.asdict(limits),
            "images": bool(images), "cases": case_version, "isolate": isolation_mode(isolate)}
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


STATUS_KINDS = ("timeout", "killed", "memory", "crash", "hidden crash/timeout", "not_run", "cell_error", "syntax",
                "undefined", "missing", "not_implemented")


def _problem_kind(msg: str, status: str | None = None) -> str | None:
    """The kind of trouble a case message, problem or cell error reports (None: an ordinary wrong answer)."""
    m = msg.lower()
    if status == "not_run" or m.startswith("not run"):
        return "not_run"
    if "hidden" in m and ("crash" in m or "out of time" in m):
        return "hidden crash/timeout"
    if "killed" in m:
        return "killed"
    if status == "timeout" or "time limit" in m:
        return "timeout"
    if "memoryerror" in m or "memory limit" in m:
        return "memory"
    if status == "crash" or any(w in m for w in ("during this case", "segmentation fault", "ended with",
                                                 "exited (exit code", "before running your code")):
        return "crash"
    return None


def _short(text: str, n: int = 199) -> str:
    return text if len(text) <= n else text[:n - 3].rstrip() + "..."


def batch_status(report: dict) -> str:
    """The gradebook's status: ``ok`` when every exercise was graded normally, else a short summary such as
    ``timeout: pixel_samples; crash: primary_rays; missing: ...`` followed by the report's notes."""
    found: dict[str, list[str]] = {}
    for name, e in report.get("exercises", {}).items():
        kinds = set()
        if e.get("status", "graded") != "graded":
            kinds.add(e["status"])
        else:
            for c in e.get("public", []):
                for m in c.get("messages", []) or [""]:
                    kinds.add(_problem_kind(m, c.get("status")))
            for m in e.get("problems", []):
                kinds.add(_problem_kind(m))
            for m in e.get("feedback", []):
                if m.startswith(f"running the `{name}` cell failed"):
                    kinds.add(_problem_kind(m) or "cell_error")
        kinds.discard(None)
        if len(kinds) > 1:
            kinds.discard("not_run")   # what a timeout or crash left over
        for k in kinds:
            found.setdefault(k, []).append(name)
    for label in report.get("failed_cells", []):
        found.setdefault("cell_error", []).append(label.split(" (")[0])
    for name, im in report.get("images", {}).items():
        msg = im.get("message", "")
        k = _problem_kind(msg) if msg.startswith("the render ") else None
        if k:
            found.setdefault(k, []).append(f"image {name}")
    order = [k for k in STATUS_KINDS if k in found] + sorted(k for k in found if k not in STATUS_KINDS)
    parts = [f"{k}: {', '.join(found[k])}" for k in order]
    notes = [n.strip().splitlines()[0] for n in report.get("notes", []) if n.strip()]
    return _short("; ".join(parts + list(dict.fromkeys(notes)))) or "ok"


class Progress:
    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.done, self.stream, self.t0 = total, 0, stream, time.monotonic()
        self.lock = threading.Lock()

    def step(self, label: str):
        with self.lock:
            self.done += 1
            w = 30
            fill = int(w * self.done / max(self.total, 1))
            el = time.monotonic() - self.t0
            line = f"[{'#' * fill}{'.' * (w - fill)}] {self.done}/{self.total} {el:5.1f}s {label[:60]}"
            if self.stream.isatty():
                self.stream.write("\r" + line.ljust(100) + ("\n" if self.done == self.total else ""))
            else:
                self.stream.write(line + "\n")
            self.stream.flush()


def _json(path: str):
    """A JSON file the grader wrote itself (``None`` if missing or unreadable)."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def grade_batch(paths: list[str], out: str, chapter: str | None = None, jobs: int = 1,
                hidden_seed: int | None = None, limits: Limits = LIMITS, regrade: bool = False,
                progress: bool = True, images: bool = True, isolate: bool | str = True) -> list[dict]:
    """Grade every submission in ``paths`` into ``out``; returns one gradebook row each.

    Resumes unless ``regrade``: a submission with a ``results.json`` is not graded again if its
    fingerprint (file, hidden seed, chapter, limits, images, case set) is the one it was graded with.
    Raises :class:`NoSandbox` if learner code cannot be isolated here and ``isolate`` is on."""
    problem = isolation_problem(isolate)
    if problem:
        raise NoSandbox(problem)
    refused: dict[str, str] = {}
    subs = find_submissions(paths, refused)
    out_dir = Path(out)
    single = len(subs) == 1 and not Path(paths[0]).is_dir()
    prog = Progress(len(subs), sys.stderr if progress else io.StringIO())
    if hidden_seed is not None:  # generate hidden cases once, before the threads start
        for ch in ([chapter_key(chapter)] if chapter else CHAPTERS):
            for ex in CHAPTERS[ch].exercises:
                C.hidden_cases(ex, hidden_seed)
    version = _case_version()
    state_path = out_dir / STATE_FILE
    state = _json(str(state_path)) or {}
    state_lock = threading.Lock()

    def one(item):
        sid, p = item
        d = out_dir if single else out_dir / sid
        done = d / "results.json"
        if sid in refused:
            rep = {"submission": str(p), "chapter": None, "notes": [f"not graded: {refused[sid]}"], "exercises": {},
                   "images": {}, "score": 0.0, "max_score": 0.0}
            write_outputs(rep, d)
            prog.step(f"refused: {sid}")
            return {"id": sid, "path": str(p), "score": 0.0, "max_score": 0.0, "status": f"refused: {refused[sid]}"}
        try:
            fp = _fingerprint(p, chapter, hidden_seed, limits, images, version, isolate)
        except (OSError, ValueError):
            fp = None
        old = state.get(sid) if isinstance(state.get(sid), dict) else {}
        if done.exists() and not regrade and fp is not None and old.get("fingerprint") == fp:
            prog.step(f"already graded: {sid}")
            return {"id": sid, "path": str(p), **_summary_from(done, old)}
        changed = done.exists() and not regrade
        try:
            rep = grade_submission(p, chapter, hidden_seed, limits, images=images, isolate=isolate)
            if done.exists():   # no stale diff images from an earlier grading
                for f in d.glob("image_*.png"):
                    if f.stem.rsplit("_", 1)[-1] in ("got", "expected", "diff"):
                        f.unlink()
            write_outputs(rep, d)
            row = {"id": sid, "path": str(p), "status": batch_status(rep), "seconds": round(rep.get("seconds", 0.0), 2),
                   **_summary_from(done)}
            row["status"] = batch_status(rep)
            if fp is not None:
                with state_lock:
                    state[sid] = {"fingerprint": fp, "status": row["status"], "seconds": row["seconds"]}
                    atomic_write(state_path, json.dumps(state, indent=0, sort_keys=True))
        except Exception as exc:  # noqa: BLE001 - one broken submission must not stop a batch
            row = {"id": sid, "path": str(p), "score": 0.0, "max_score": 0.0,
                   "status": _short(f"grader error: {type(exc).__name__}: {exc}")}
        prog.step(sid + (" (changed since it was graded: graded again)" if changed else ""))
        return row

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        rows = list(pool.map(one, subs))
    if not single or len(rows) > 1:
        write_gradebook(rows, out_dir / "gradebook.csv")
    return rows


def _summary_from(path: Path, state: dict | None = None) -> dict:
    """A gradebook row from a ``results.json`` (and the status it was graded with, from ``state``)."""
    r = _json(str(path)) or {}
    row = {"score": r.get("score", 0.0), "max_score": r.get("max_score", 0.0),
           "chapter": (r.get("extra_data") or {}).get("chapter")}
    if state is not None:
        row.update(status=_short(state.get("status") or "ok", 199 - len(" (resumed)")) + " (resumed)",
                   seconds=state.get("seconds"))
    for t in r.get("tests", []):
        row[t["name"].split(": ", 1)[-1]] = t["score"]
    return row


def write_gradebook(rows: list[dict], path: Path) -> None:
    """One CSV row per submission: totals, and the score of every exercise and image check (as
    rounded in ``results.json``, so a resumed row reads the same as a fresh one)."""
    fixed = ["id", "path", "chapter", "score", "max_score", "status", "seconds"]
    images = [f"image {c.name}" for ch in CHAPTERS.values() for c in ch.images]
    extra = [e for e in list(EXERCISES) + images if any(e in r for r in rows)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fixed + extra, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    atomic_write(path, buf.getvalue())


def limits_with(timeout: float | None = None) -> Limits:
    """The default limits, with ``timeout`` seconds per exercise if given."""
    return replace(LIMITS, timeout_s=timeout) if timeout else LIMITS
