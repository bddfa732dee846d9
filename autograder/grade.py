"""Grade submissions: run each exercise in a sandboxed child, compare here, write results.

Per submission: ``results.json`` (Gradescope format) and ``feedback.md`` (+ diff images);
per batch: ``gradebook.csv``. Every file is written atomically (temp file + rename), so an
interrupted batch can be resumed: submissions with a ``results.json`` are skipped unless
``regrade``.
"""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import cases as C
from .compare import compare_case, unflatten
from .config import CHAPTERS, EXERCISES, LIMITS, REFERENCE_DIR, ROOT, SCENES_DIR, Limits, chapter_key
from .extract import Cell, extract

SOLUTIONS_DIR = str(ROOT / "solutions")
GENERIC_HIDDEN_HINT = ("Hidden cases are like the public ones with other random rays, scales and dtypes "
                       "(float32 and float64); check the edge cases in the hints above and compute in the input dtype.")
SIGNALS = {signal.SIGSEGV: "a segmentation fault (SIGSEGV)", signal.SIGKILL: "being killed (SIGKILL: time or memory limit)",
           signal.SIGABRT: "an abort (SIGABRT)", signal.SIGBUS: "a bus error (SIGBUS)", signal.SIGFPE: "SIGFPE",
           signal.SIGXFSZ: "too much written to disk (the limit is on all its files and folders together)"}
# The child of *this* checkout of the grader (not whichever copy is installed): -I keeps the
# environment out, so the checkout is put on the path by hand.
_CHILD = "import runpy, sys; sys.path.insert(0, sys.argv.pop()); runpy.run_module('autograder.child', run_name='__main__')"


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` via a temp file and a rename, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


# ---------------------------------------------------------------- running one exercise

@dataclass
class RunOutcome:
    case_results: list[dict]
    cell_errors: dict = field(default_factory=dict)
    cell_output: str = ""
    defined: bool = True
    not_implemented: bool = False
    problems: list[str] = field(default_factory=list)   # crashes, timeouts
    seconds: float = 0.0


def _strip(case: dict) -> dict:
    """Only what the learner's code needs: never the expectations."""
    return C.encode({k: case[k] for k in ("exercise", "name", "args", "kwargs", "repeat")})


def _child_env(taskdir: str) -> dict:
    env = {"PATH": "/usr/bin:/bin", "HOME": taskdir, "TMPDIR": taskdir, "LANG": "C.UTF-8",
           "PYTHONHASHSEED": "0", "MPLBACKEND": "Agg"}
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
        env[k] = "1"
    return env


def _graded_modules(chapter: str) -> list[str]:
    """The ``solutions`` modules a learner of ``chapter`` may neither import nor read: those
    with exercises in this chapter or a later one (earlier chapters' are the course's library)."""
    later = list(CHAPTERS)[list(CHAPTERS).index(chapter):]
    return sorted({EXERCISES[e].module for ch in later for e in CHAPTERS[ch].exercises})


def _runnable(cells: list[Cell]) -> list[dict]:
    """The cells the child runs (those that parse), with their index in the submission."""
    return [{"name": c.name, "source": c.source, "index": i} for i, c in enumerate(cells) if not c.error]


def _child_limits(limits: Limits) -> dict:
    """The limits the child process applies to itself."""
    return {"memory_mb": limits.memory_mb, "file_bytes": limits.file_bytes, "output_bytes": limits.output_bytes,
            "cell_timeout_s": limits.cell_timeout_s, "case_timeout_s": limits.timeout_s}


def _exit_reason(rc: int | None) -> str:
    if rc is None:
        return "ran past the time limit"
    if rc < 0:
        return f"ended with {SIGNALS.get(-rc, f'signal {-rc}')}"
    return f"exited (exit code {rc}: sys.exit or os._exit?)"


def run_exercise(cells: list[Cell], exercise: str, cases: list[dict], limits: Limits = LIMITS,
                 blocked: list[str] | None = None, bad_cells: dict | None = None) -> RunOutcome:
    """Run ``exercise`` on ``cases`` in a child process (restarted after a crash). ``bad_cells``
    (cell index -> error) persists across the exercises of one submission: a cell that hung or
    crashed the process once is skipped afterwards."""
    bad_cells = {} if bad_cells is None else bad_cells
    ex = EXERCISES[exercise]
    blocked = blocked or _graded_modules(ex.chapter)
    good = _runnable(cells)
    out = RunOutcome([None] * len(cases))
    for i, err in bad_cells.items():
        out.cell_errors[cells[i].name] = err
    t0 = time.monotonic()
    budget = limits.timeout_s
    taskdir = tempfile.mkdtemp(prefix=f"grade-{exercise}-")
    try:
        task = {"exercise": exercise, "module": ex.module, "prelude": list(ex.prelude), "blocked": blocked,
                "solutions_dir": SOLUTIONS_DIR, "cells": good, "cases": [_strip(c) for c in cases],
                "limits": _child_limits(limits),
                "start": 0, "skip_cells": [k for k, c in enumerate(good) if c["index"] in bad_cells]}
        restarts = 0
        while True:
            for f in os.listdir(taskdir):
                if f in ("progress", "head.json") or f.startswith("fd"):
                    os.remove(os.path.join(taskdir, f))
            atomic_write(os.path.join(taskdir, "task.json"), json.dumps(task))
            remaining = budget - (time.monotonic() - t0)
            rc = _spawn(taskdir, max(remaining, 0.5) + 3.0, limits.disk_bytes)  # + interpreter and numpy start-up
            lines = _read(os.path.join(taskdir, "progress")).splitlines()
            last = _progress_line(lines[-1] if lines else "", len(good), len(cases))
            head = _head(os.path.join(taskdir, "head.json"), len(good))
            if head:
                out.cell_errors.update(head["cell_errors"])
                out.cell_output = out.cell_output or head["cell_output"]
                out.defined = head["defined"]
                for k in head["slow_cells"]:
                    bad_cells[good[k]["index"]] = out.cell_errors.get(good[k]["name"], "timed out")
            for i in range(len(cases)):
                if out.case_results[i] is None and os.path.exists(os.path.join(taskdir, f"out_{i:03d}.json")):
                    out.case_results[i] = _collect(taskdir, i, cases[i])
            if last == ["done"] or (head and not out.defined):
                break
            reason = _exit_reason(rc)
            if last and last[0] == "cell":
                k = int(last[1])
                name = task["cells"][k]["name"] or "helper"
                out.cell_errors[name] = f"running this cell {reason}; it was skipped"
                bad_cells[good[k]["index"]] = out.cell_errors[name]
                task["skip_cells"].append(k)
            elif last and last[0] == "case":
                i = int(last[1])
                msg = (f"time limit ({limits.timeout_s:g} s for the exercise) exceeded: endless loop?" if rc is None
                       else f"the Python process {reason} during this case")
                if rc is not None and rc < 0 and -rc == signal.SIGKILL:
                    msg = "the process was killed (memory limit or time limit)"
                out.case_results[i] = {"score": 0.0, "ok": False, "messages": [msg], "info": [], "status": "crash"}
                out.problems.append(f"case {cases[i]['name'] if cases[i]['public'] else '(hidden)'}: {msg}")
                task["start"] = i + 1
                if rc is None:
                    break
            else:
                boot = (_read(os.path.join(taskdir, "boot_error.txt")) or
                        _read(os.path.join(taskdir, "boot.txt"))).strip().splitlines()
                out.problems.append(f"the grading process {reason} before running your code"
                                    + (f" [{boot[-1][:300]}]" if boot else ""))
                break
            restarts += 1
            if restarts > limits.max_restarts or task["start"] >= len(cases) and last[:1] == ["case"]:
                break
            if time.monotonic() - t0 > budget:
                break
    finally:
        _remove(taskdir)
    for i, r in enumerate(out.case_results):
        if r is None:
            why = ("not run: " + out.problems[-1]) if out.problems else (
                "not defined" if not out.defined else "not run")
            out.case_results[i] = {"score": 0.0, "ok": False, "messages": [why], "info": [], "status": "not_run"}
    out.not_implemented = any(r.get("status") == "not_implemented" for r in out.case_results)
    out.seconds = time.monotonic() - t0
    return out


MAX_FOLDER_ENTRIES = 100_000


def _folder_bytes(folder: str) -> float:
    """Bytes in all files below ``folder`` (an explicit stack: folders can nest thousands deep);
    ``inf`` past MAX_FOLDER_ENTRIES entries, which is as much a flood as too many bytes."""
    total, entries, stack = 0, 0, [folder]
    while stack:
        try:
            with os.scandir(stack.pop()) as it:
                for e in it:
                    entries += 1
                    if entries > MAX_FOLDER_ENTRIES:
                        return float("inf")
                    if e.is_dir(follow_symlinks=False):
                        stack.append(e.path)
                    else:
                        total += e.stat(follow_symlinks=False).st_size
        except OSError:
            pass
    return total


def _progress_line(line: str, n_cells: int, n_cases: int) -> list[str]:
    """The child's last progress line, ``[]`` unless well formed (the learner can write it)."""
    word = line.split()
    if word == ["done"]:
        return word
    if len(word) == 2 and word[1].isdigit() and int(word[1]) < {"cell": n_cells, "case": n_cases}.get(word[0], 0):
        return word
    return []


def _head(path: str, n_cells: int) -> dict | None:
    """The child's report on defining the cells, with every field checked (the learner can write it)."""
    head = _json(path)
    if not isinstance(head, dict):
        return None
    errors = head.get("cell_errors")
    slow = head.get("slow_cells")
    return {"cell_errors": {str(k): str(v)[:2000] for k, v in errors.items()} if isinstance(errors, dict) else {},
            "cell_output": str(head.get("cell_output", ""))[:20000], "defined": head.get("defined") is True,
            "slow_cells": [k for k in slow if type(k) is int and 0 <= k < n_cells] if isinstance(slow, list) else []}


def _remove(taskdir: str) -> None:
    """Delete a task folder, including folders the learner made unreadable."""
    def unlock(_func, path, _exc):
        for p in (os.path.dirname(path), path):
            try:
                os.chmod(p, 0o700, follow_symlinks=False)
            except (OSError, NotImplementedError):
                pass
    try:
        shutil.rmtree(taskdir, onerror=unlock)   # retries once per entry after unlocking
    except RecursionError:                       # folders nested thousands deep
        pass
    if os.path.exists(taskdir):
        subprocess.run(["rm", "-rf", "--", taskdir], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _spawn(taskdir: str, timeout: float, disk_bytes: int = LIMITS.disk_bytes) -> int | None:
    """Run the child on ``taskdir``: its exit code, ``None`` past ``timeout``, ``-SIGXFSZ`` if
    its files together grew past ``disk_bytes``."""
    with open(os.path.join(taskdir, "boot.txt"), "wb") as err:
        p = subprocess.Popen([sys.executable, "-I", "-B", "-c", _CHILD, taskdir, str(ROOT)],
                             cwd=taskdir, env=_child_env(taskdir), stdin=subprocess.DEVNULL,
                             stdout=err, stderr=err, start_new_session=True)
        deadline = time.monotonic() + timeout
        try:
            while True:
                try:
                    rc = p.wait(min(0.25, max(deadline - time.monotonic(), 0.01)))
                    break
                except subprocess.TimeoutExpired:
                    if time.monotonic() >= deadline:
                        rc = None
                        break
                    if _folder_bytes(taskdir) > disk_bytes:
                        rc = -signal.SIGXFSZ
                        break
        finally:  # whatever happened here, the child's session goes, and whatever it left running
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            p.wait()
        return rc


# Files the child wrote are the learner's: read only regular files (a FIFO would block the
# grader forever, a symlink could point anywhere), and only so much of them.
MAX_RESULT_BYTES = 256 * 2**20


def _open_regular(path: str):
    """A binary file object for ``path`` if it is a regular file, else ``None``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:
        return None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        return None
    return os.fdopen(fd, "rb")


def _read(path: str, limit: int = 1 << 16) -> str:
    f = _open_regular(path)
    if f is None:
        return ""
    with f:
        return f.read(limit).decode("utf-8", "replace")


def _json(path: str):
    f = _open_regular(path)
    if f is None:
        return None
    try:
        with f:
            return json.loads(f.read(1 << 22))
    except (OSError, ValueError, RecursionError):
        return None


def _load_npz(path: str) -> dict:
    """The arrays of a result file: plain arrays only, at most MAX_RESULT_BYTES uncompressed (a
    small compressed file can hold gigabytes of zeros)."""
    f = _open_regular(path)
    if f is None:
        raise ValueError("not a regular file")
    with f:
        with zipfile.ZipFile(f) as z:
            if sum(i.file_size for i in z.infolist()) > MAX_RESULT_BYTES:
                raise ValueError("results too large")
        f.seek(0)
        with np.load(f, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def _meta(path: str) -> dict:
    """A case's report from the child, with every field checked (the learner can write it)."""
    meta = _json(path)
    if not isinstance(meta, dict):
        return {"status": "error", "error": "unreadable result", "notes": [], "output": ""}
    notes = meta.get("notes")
    return {"status": str(meta.get("status")), "error": None if meta.get("error") is None else str(meta["error"])[:2000],
            "notes": [str(n)[:500] for n in notes[:50]] if isinstance(notes, list) else [],
            "output": str(meta.get("output", ""))[:20000]}


def _collect(taskdir: str, i: int, case: dict) -> dict:
    meta = _meta(os.path.join(taskdir, f"out_{i:03d}.json"))
    status = meta.get("status")
    if status == "not_implemented":
        return {"score": 0.0, "ok": False, "messages": ["not implemented yet"], "info": [], "status": status}
    if status != "ok":
        r = compare_case(case, None, meta.get("error") or status)
        r.update(status=status, output=meta.get("output", ""))
        return r
    try:
        flat = {k.replace("__", "."): v for k, v in _load_npz(os.path.join(taskdir, f"out_{i:03d}.npz")).items()}
    except Exception as exc:  # noqa: BLE001 - a forged or broken file is the learner's problem
        return {"score": 0.0, "ok": False, "messages": [f"results unreadable ({type(exc).__name__})"], "info": [], "status": "error"}
    r = compare_case(case, unflatten(flat), None, meta.get("notes"))
    r.update(status="ok", output=meta.get("output", ""))
    return r


# ---------------------------------------------------------------- image checks

REFERENCE_CACHE = Path(tempfile.gettempdir()) / "autograder-reference-cache"
_ref_lock = threading.Lock()


def reference_image(check) -> np.ndarray:
    """``assets/reference/grade_<name>.png`` if committed, else the reference pipeline's render
    (made once, in this trusted process, and cached)."""
    from .selfcheck import load_reference
    if (REFERENCE_DIR / check.reference).exists():
        return load_reference(check.reference)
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


def run_image(cells: list[Cell], chapter: str, check, limits: Limits = LIMITS, bad_cells: dict | None = None) -> dict:
    """Render the check's scene in a child with the learner's functions; compare here."""
    from .compare import compare_images, to_uint8
    exs = list(CHAPTERS[chapter].exercises)
    good = _runnable(cells)
    prelude: dict[str, list[str]] = {}
    for e in exs:
        m = EXERCISES[e].module
        prelude[m] = sorted(set(prelude.get(m, ())) | set(EXERCISES[e].prelude))
    task = {"mode": "image", "exercise": check.name, "exercises": exs, "module": EXERCISES[exs[0]].module,
            "exercise_modules": {e: EXERCISES[e].module for e in exs}, "prelude": [], "prelude_by_module": prelude,
            "blocked": _graded_modules(chapter), "solutions_dir": SOLUTIONS_DIR, "cells": good,
            "cases": [], "scene": str(SCENES_DIR / check.scene), "settings": [list(kv) for kv in check.settings],
            "size": list(check.size), "skip_cells": [k for k, c in enumerate(good) if c["index"] in (bad_cells or {})],
            "limits": _child_limits(limits)}
    res = {"name": check.name, "max_score": check.points, "score": 0.0, "fraction_ok": 0.0, "message": "", "diff": None,
           "got": None}
    taskdir = tempfile.mkdtemp(prefix=f"grade-image-{check.name}-")
    try:
        atomic_write(os.path.join(taskdir, "task.json"), json.dumps(task))
        rc = _spawn(taskdir, limits.timeout_s + limits.cell_timeout_s * max(1, len(good)) + 3.0)
        meta = _json(os.path.join(taskdir, "out_000.json"))
        if meta is None:
            res["message"] = f"the render {_exit_reason(rc)}"
            return res
        if meta.get("missing"):
            res["message"] = "not rendered: " + ", ".join(f"`{m}`" for m in meta["missing"]) + " not defined"
            return res
        if meta["status"] != "ok":
            res["message"] = ("not rendered: an exercise is not implemented yet" if meta["status"] == "not_implemented"
                              else f"the render failed: {meta.get('error')}")
            return res
        try:
            got = to_uint8(_load_npz(os.path.join(taskdir, "out_000.npz"))["image"])
        except Exception as exc:  # noqa: BLE001
            res["message"] = f"render result unreadable ({type(exc).__name__})"
            return res
    finally:
        _remove(taskdir)
    exp = reference_image(check)
    cmp = compare_images(got, exp, check.tolerance)
    if cmp.get("error"):
        res["message"] = cmp["error"]
        return res
    f = cmp["fraction_ok"]
    res.update(fraction_ok=f, diff=cmp["diff"], got=got, expected=exp)
    res["score"] = check.points if f >= check.min_fraction_ok else 0.0
    res["message"] = (f"{1 - f:.2%} of pixels differ by more than {check.tolerance} levels "
                      f"(max difference {cmp['max_diff']}, PSNR {cmp['psnr']:.1f} dB; at most "
                      f"{1 - check.min_fraction_ok:.1%} may differ)")
    return res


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


def _weighted(results: list[dict], cases: list[dict], pts: float) -> float:
    w = sum(c["weight"] for c in cases)
    return pts * sum(r["score"] * c["weight"] for r, c in zip(results, cases)) / w if w else 0.0


def grade_submission(path: str | Path, chapter: str | None = None, hidden_seed: int | None = None,
                     limits: Limits = LIMITS, exercises: list[str] | None = None, images: bool = True) -> dict:
    """Grade one notebook or .py file; returns the report (see :func:`results_json`)."""
    path = Path(path)
    t0 = time.monotonic()
    report = {"submission": str(path), "tests": [], "notes": [], "exercises": {}}
    try:
        cells, _meta = extract(path)
        chapter = chapter_key(chapter) if chapter else detect_chapter(path, cells)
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
    bad_cells: dict = {}
    for ex in exercises or CHAPTERS[chapter].exercises:
        report["exercises"][ex] = grade_exercise(cells, ex, chapter, hidden_seed, limits, bad_cells)
    report["images"] = {}
    if images:
        for check in CHAPTERS[chapter].images:
            if (SCENES_DIR / check.scene).exists():
                report["images"][check.name] = run_image(cells, chapter, check, limits, bad_cells)
    parts = list(report["exercises"].values()) + list(report["images"].values())
    report["score"] = sum(e["score"] for e in parts)
    report["max_score"] = sum(e["max_score"] for e in parts)
    report["seconds"] = time.monotonic() - t0
    return report


def grade_exercise(cells: list[Cell], ex: str, chapter: str, hidden_seed: int | None, limits: Limits,
                   bad_cells: dict | None = None) -> dict:
    """Grade one exercise on its public (and, with a seed, hidden) cases: score, per-case results, feedback."""
    public = C.public_cases(ex)
    hidden = C.hidden_cases(ex, hidden_seed) if hidden_seed is not None else []
    pub_pts, hid_pts = _points(chapter, ex, hidden)
    mine = [c for c in cells if c.name == ex]
    syntax = [c.error for c in mine if c.error]
    res = {"name": ex, "max_score": pub_pts + hid_pts, "score": 0.0, "public": [], "hidden_passed": 0,
           "hidden_total": len(hidden), "feedback": [], "status": "graded"}
    if not mine:
        res.update(status="missing", feedback=[f"no exercise cell for `{ex}` was found (its first line must be "
                                               f"`# EXERCISE: {ex}`)"])
        return res
    if syntax and all(c.error for c in mine):
        res.update(status="syntax", feedback=[syntax[-1] + " — fix it and run the cell; nothing else was graded for this exercise"])
        return res
    # Hidden cases run in a process of their own. Nothing learner code prints or raises there
    # is shown, only which cases pass, so code that finds the hidden inputs (its own arguments,
    # or anything in its process) has no way to put them into the feedback.
    run = run_exercise(cells, ex, public, limits, bad_cells=bad_cells)
    hres = []
    if hidden and run.defined and not run.not_implemented:
        secret = run_exercise(cells, ex, hidden, limits, bad_cells=dict(bad_cells))  # its findings are not shown
        hres = secret.case_results
        if secret.problems:
            run.problems.append("case (hidden): crashed or ran out of time")
    pres = run.case_results
    if run.cell_errors.get(ex):
        res["feedback"].append(f"running the `{ex}` cell failed: {run.cell_errors[ex]}")
    others = {k: v for k, v in run.cell_errors.items() if k != ex}
    for k, v in others.items():
        res["feedback"].append(f"note: the `{k or 'helper'}` cell failed: {v}")
    if not run.defined:
        res.update(status="undefined")
        res["feedback"].append(f"`{ex}` is not defined after running the exercise cells")
        return res
    if run.not_implemented:
        res.update(status="not_implemented", score=0.0)
        res["feedback"] = [f"`{ex}`: not implemented yet (the cell still raises NotImplementedError)"]
        return res
    score = _weighted(pres, public, pub_pts) + (_weighted(hres, hidden, hid_pts) if hidden else 0.0)
    res["score"] = round(score, 4)
    res["public"] = [{"name": c["name"], "score": r["score"], "ok": r["ok"], "messages": r["messages"],
                      "hint": c["hint"], "info": r["info"], "output": r.get("output", "")} for c, r in zip(public, pres)]
    res["hidden_passed"] = sum(r["ok"] for r in hres)
    res["problems"] = [p for p in run.problems if "(hidden)" not in p]
    if any("(hidden)" in p for p in run.problems):
        res["problems"].append("a hidden case crashed or ran out of time")
    res["seconds"] = run.seconds
    notes = sorted({n for r in pres for n in r.get("info", []) if "converted" in n})
    res["feedback"] += notes
    if run.cell_output.strip():
        res["feedback"].append("output while defining the cells:\n" + run.cell_output[:2000])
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
        if e["hidden_total"] and e["hidden_passed"] < e["hidden_total"]:
            lines.append(f"hidden: {e['hidden_total'] - e['hidden_passed']} case(s) fail. {GENERIC_HIDDEN_HINT}")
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
            out += ["", f"| yours | expected | difference |", "|---|---|---|",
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

def find_submissions(paths: list[str]) -> list[tuple[str, Path]]:
    """``(id, file)`` for every submission in ``paths`` (files, or folders of files or of per-learner folders).

    Ids name the output folders: made safe (no path separators, never ``.``, ``..`` or hidden) and
    unique (case-insensitively) against every other id and the batch's own files: each id keeps its
    plain name if it is the first with it, later ones get ``-2``, ``-3``... skipping taken names."""
    subs = []
    for p in map(Path, paths):
        if p.is_dir():
            for q in sorted(p.iterdir()):
                if q.name.startswith("."):
                    continue
                if q.is_file() and q.suffix in (".ipynb", ".py"):
                    subs.append((q.stem, q))
                elif q.is_dir():
                    nbs = sorted(x for x in q.rglob("*") if x.suffix in (".ipynb", ".py") and ".ipynb_checkpoints" not in x.parts)
                    if nbs:
                        nbp = [x for x in nbs if x.suffix == ".ipynb"] or nbs
                        subs.append((q.name, nbp[0]))
        elif p.suffix in (".ipynb", ".py"):
            subs.append((p.stem, p))
        else:
            raise SystemExit(f"{p}: not a notebook, .py file or folder")
    files, unique = set(), []
    for sid, p in subs:   # the same file named twice (a folder and a file in it) is graded once
        key = os.path.realpath(p)
        if key not in files:
            files.add(key)
            unique.append((_safe_id(sid), p))
    taken = {n.casefold() for n in BATCH_FILES}
    ids: list[str | None] = []
    for sid, _ in unique:
        keep = sid.casefold() not in taken
        ids.append(sid if keep else None)
        taken.add(sid.casefold())
    out = []
    for (sid, p), got in zip(unique, ids):
        if got is None:
            n = 2
            while f"{sid}-{n}".casefold() in taken:
                n += 1
            got = f"{sid}-{n}"
            taken.add(got.casefold())
        out.append((got, p))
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
                 case_version: str) -> str:
    """What a submission's results depend on; a resumed batch grades again when it changes."""
    import dataclasses
    import hashlib
    data = {"file": p.name, "sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "hidden_seed": hidden_seed,
            "chapter": chapter_key(chapter) if chapter else None, "limits": dataclasses.asdict(limits),
            "images": bool(images), "cases": case_version}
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


def grade_batch(paths: list[str], out: str, chapter: str | None = None, jobs: int = 1,
                hidden_seed: int | None = None, limits: Limits = LIMITS, regrade: bool = False,
                progress: bool = True, images: bool = True) -> list[dict]:
    """Grade every submission in ``paths`` into ``out``; returns one gradebook row each.

    Resumes unless ``regrade``: a submission with a ``results.json`` is not graded again if its
    fingerprint (file, hidden seed, chapter, limits, images, case set) is the one it was graded with."""
    subs = find_submissions(paths)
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
        try:
            fp = _fingerprint(p, chapter, hidden_seed, limits, images, version)
        except (OSError, ValueError):
            fp = None
        old = state.get(sid) if isinstance(state.get(sid), dict) else {}
        if done.exists() and not regrade and fp is not None and old.get("fingerprint") == fp:
            prog.step(f"already graded: {sid}")
            return {"id": sid, "path": str(p), **_summary_from(done, old)}
        changed = done.exists() and not regrade
        try:
            rep = grade_submission(p, chapter, hidden_seed, limits, images=images)
            if done.exists():   # no stale diff images from an earlier grading
                for f in d.glob("image_*.png"):
                    if f.stem.rsplit("_", 1)[-1] in ("got", "expected", "diff"):
                        f.unlink()
            write_outputs(rep, d)
            row = {"id": sid, "path": str(p), "chapter": rep.get("chapter"), "score": rep.get("score", 0.0),
                   "max_score": rep.get("max_score", 0.0), "status": batch_status(rep),
                   "seconds": round(rep.get("seconds", 0.0), 2),
                   **{k: round(v["score"], 3) for k, v in rep["exercises"].items()}}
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
    status = (state or {}).get("status") or "ok"
    row = {"score": r.get("score", 0.0), "max_score": r.get("max_score", 0.0),
           "status": _short(status, 199 - len(" (resumed)")) + " (resumed)",
           "chapter": (r.get("extra_data") or {}).get("chapter"), "seconds": (state or {}).get("seconds")}
    for t in r.get("tests", []):
        row[t["name"].split(": ", 1)[-1]] = t["score"]
    return row


def write_gradebook(rows: list[dict], path: Path) -> None:
    """One CSV row per submission: totals and the score of every exercise."""
    fixed = ["id", "path", "chapter", "score", "max_score", "status", "seconds"]
    extra = [e for e in EXERCISES if any(e in r for r in rows)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fixed + extra, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    atomic_write(path, buf.getvalue())


def limits_with(timeout: float | None = None) -> Limits:
    """The default limits, with ``timeout`` seconds per exercise if given."""
    return replace(LIMITS, timeout_s=timeout) if timeout else LIMITS
