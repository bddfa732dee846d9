"""The grader's side of a sandboxed worker: start it, define the cells, call learner functions.

A :class:`Session` holds one worker process (:mod:`autograder.worker`, inside
:mod:`autograder.sandbox`) in which a submission's cells have run. :meth:`Session.call` calls
one of its functions with plain arguments and answers the worker's callbacks (the reference
versions of the exercises an exercise may use, a trusted pair intersector) on this side, so
no reference code is ever inside the sandbox. A worker that crashes, hangs or runs out of
memory is ended and started again (without the cell that broke it) for the next call.

What comes back is untrusted data (size-capped, deadline, plain values only).
"""
from __future__ import annotations

import ast
import atexit
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from . import sandbox, wire
from .config import CHAPTERS, EXERCISES, ROOT, Limits

SOLUTIONS = ROOT / "solutions"
HERE = Path(__file__).resolve().parent
MAX_REPLY_BYTES = 256 * 2**20
MAX_CALLBACK_ELEMENTS = 1 << 22   # what a callback's arrays may broadcast to (the cases need far less)
START_S = 20.0   # interpreter and numpy start-up inside the sandbox, on a loaded machine

_stages: dict[str, str] = {}
_stage_lock = threading.Lock()
_stage_root: list[str] = []


class NoSandbox(RuntimeError):
    """The machine cannot isolate learner code, and trusted grading was not asked for."""


def _module_imports(path: Path) -> set[str]:
    """The ``solutions`` modules a module imports (relative imports, at any depth)."""
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            out.add((node.module or "").split(".")[0])
    return out - {""}


def library_modules(chapter: str) -> list[str]:
    """The ``solutions`` modules learner code of ``chapter`` may import: those with no exercise
    of this chapter or a later one, and importing only such modules."""
    order = list(CHAPTERS)
    graded = {EXERCISES[e].module for ch in order[order.index(chapter):] for e in CHAPTERS[ch].exercises}
    cands = {p.stem for p in SOLUTIONS.glob("*.py") if p.stem not in ("__init__", "__main__", "widgets")} - graded
    deps = {m: _module_imports(SOLUTIONS / f"{m}.py") for m in cands}
    ok = set(cands)
    while True:
        bad = {m for m in ok if not deps[m] <= ok}
        if not bad:
            return sorted(ok)
        ok -= bad


def stage(chapter: str) -> str:
    """A read-only folder for the sandbox of ``chapter``: the worker, :mod:`wire`, :mod:`errors`, the library
    modules of :func:`library_modules` under ``solutions/`` (made once per process)."""
    with _stage_lock:
        if chapter in _stages:
            return _stages[chapter]
        if not _stage_root:
            _stage_root.append(tempfile.mkdtemp(prefix="autograder-stage-"))
            os.chmod(_stage_root[0], 0o755)
            atexit.register(shutil.rmtree, _stage_root[0], True)
        d = Path(_stage_root[0]) / chapter / "lib"
        (d / "solutions").mkdir(parents=True)
        (d / "agworker").mkdir()
        (d / "agworker" / "__init__.py").write_text('"""The grading worker, as staged for the sandbox."""\n')
        for f in ("worker.py", "wire.py", "errors.py"):
            shutil.copyfile(HERE / f, d / "agworker" / f)
        (d / "solutions" / "__init__.py").write_text('"""The course library modules available while grading."""\n')
        for m in library_modules(chapter):
            shutil.copyfile(SOLUTIONS / f"{m}.py", d / "solutions" / f"{m}.py")
        for p in [d.parent, d, *d.rglob("*")]:
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        _stages[chapter] = str(d)
        return str(d)


@lru_cache(maxsize=None)
def dataclass_source(chapter: str) -> str:
    """The source of the dataclasses the chapter's exercises take or return, without any function
    of their modules (so nothing in the sandbox holds a reference implementation)."""
    parts = []
    for mod in sorted({EXERCISES[e].module for e in CHAPTERS[chapter].exercises if EXERCISES[e].prelude}):
        names = {n for e in CHAPTERS[chapter].exercises if EXERCISES[e].module == mod for n in EXERCISES[e].prelude}
        src = (SOLUTIONS / f"{mod}.py").read_text()
        tree = ast.parse(src)
        keep = [n for n in tree.body if (isinstance(n, ast.ClassDef) and n.name in names) or
                (isinstance(n, ast.ImportFrom) and n.level == 0) or isinstance(n, ast.Import)]
        parts.append(ast.unparse(ast.Module(body=keep, type_ignores=[])))
    return "\n\n".join(parts)


def child_env() -> dict[str, str]:
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp", "TMPDIR": "/tmp", "LANG": "C.UTF-8", "PYTHONHASHSEED": "0",
           "MPLBACKEND": "Agg"}
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
        env[k] = "1"
    for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):   # machine settings some CPUs need for correct results
        if k in os.environ:
            env[k] = os.environ[k]
    return env


SIGNALS = {signal.SIGSEGV: "a segmentation fault (SIGSEGV)", signal.SIGABRT: "an abort (SIGABRT)",
           signal.SIGBUS: "a bus error (SIGBUS)", signal.SIGFPE: "SIGFPE", signal.SIGXCPU: "its CPU time limit (SIGXCPU)",
           signal.SIGXFSZ: "too large a file (SIGXFSZ)"}


@dataclass
class Reply:
    kind: str                  # ok, error, not_implemented, timeout, crash
    value: object = None
    error: str | None = None
    output: str = ""
    seconds: float = 0.0


@dataclass
class Session:
    """A sandboxed worker with ``cells`` defined. ``cells``: ``[{"name", "source"}]`` in the
    order they run; ``mode``: the isolation of :func:`autograder.sandbox.start`."""
    cells: list[dict]
    chapter: str
    limits: Limits
    mode: str = "namespaces"
    cell_errors: dict[int, str] = field(default_factory=dict)
    cell_output: str = ""
    defined: set[str] = field(default_factory=set)
    bad: dict[int, str] = field(default_factory=dict)    # cells skipped from now on: index -> why
    starts: int = 0
    _sb: sandbox.Sandboxed | None = None

    # -------------------------------------------------------------- process

    def _command(self, stage_dir: str) -> list[str]:
        return [sys.executable, "-I", "-B", "-c",
                f"import sys; sys.path.insert(0, {stage_dir!r}); from agworker import worker; worker.main()"]

    def _start(self) -> None:
        lim = self.limits
        self.starts += 1
        self._sb = sandbox.start(self._command, stage(self.chapter), lim.memory_mb * 2**20, lim.disk_bytes,
                                 lim.max_tasks, child_env(), [str(ROOT), *sandbox.installed_copies()],
                                 mode=self.mode)

    def _fds(self) -> tuple[int, int]:
        return self._sb.proc.stdin.fileno(), self._sb.proc.stdout.fileno()

    def why_dead(self) -> str:
        """Why the worker ended, as a phrase (``"ended with a segmentation fault (SIGSEGV)"``)."""
        if self._sb is None:
            return "was not running"
        if self._sb.out_of_memory():
            return "ran out of memory (the limit is %d MB)" % self.limits.memory_mb
        try:
            rc = self._sb.proc.wait(2)
        except Exception:  # noqa: BLE001
            return "stopped answering"
        sig = -rc if rc < 0 else rc - 128 if rc > 128 else 0
        if sig == signal.SIGKILL:
            return "was killed (SIGKILL: memory, processes or CPU time limit)"
        if sig:
            return f"ended with {SIGNALS.get(sig, f'signal {sig}')}"
        return f"exited (exit code {rc}: sys.exit or os._exit?)"

    def close(self) -> None:
        if self._sb is not None:
            self._sb.close()
            self._sb = None

    def ensure(self) -> None:
        """A running worker with the cells defined (the cells that broke earlier ones skipped)."""
        while self._sb is None or self._sb.proc.poll() is not None:
            self.close()
            self._start()
            run = [k for k in range(len(self.cells)) if k not in self.bad]
            w, r = self._fds()
            lim = self.limits
            current = None
            try:
                wire.send(w, {"op": "init", "classes": dataclass_source(self.chapter),
                              "cells": [self.cells[k] for k in run],
                              "limits": {"memory_mb": lim.memory_mb, "file_bytes": lim.file_bytes,
                                         "output_bytes": lim.output_bytes, "cell_timeout_s": lim.cell_timeout_s,
                                         "cpu_s": lim.cpu_s, "max_tasks": lim.max_tasks}})
                deadline = time.monotonic() + START_S
                while True:
                    msg = wire.receive(r, deadline, MAX_REPLY_BYTES)
                    if not isinstance(msg, dict):
                        raise wire.WireError("unexpected message")
                    if msg.get("op") == "cell" and type(msg.get("k")) is int and 0 <= msg["k"] < len(run):
                        current = run[msg["k"]]
                        deadline = time.monotonic() + lim.cell_timeout_s + 5.0
                        continue
                    if msg.get("op") == "ready":
                        break
                    raise wire.WireError("unexpected message")
            except (wire.WireError, OSError) as exc:
                if current is None:
                    reason = self.why_dead() if not isinstance(exc, wire.Late) else "did not start in time"
                    self.close()
                    raise RuntimeError(f"the grading process {reason} before running your code") from None
                late = isinstance(exc, wire.Late)
                self.bad[current] = ("the cell did not finish in time (a long loop at the top level?)" if late
                                     else f"running this cell the Python process {self.why_dead()}; it was skipped")
                self.close()
                if self.starts > len(self.cells) + 3:
                    raise RuntimeError("the grading process kept failing while running your cells") from None
                continue
            errors = msg.get("errors") if isinstance(msg.get("errors"), dict) else {}
            self.cell_errors = {run[int(k)]: str(v)[:2000] for k, v in errors.items()
                                if str(k).isdigit() and int(k) < len(run)}
            for k in msg.get("slow") or []:
                if type(k) is int and 0 <= k < len(run):
                    self.bad[run[k]] = self.cell_errors.get(run[k], "the cell did not finish in time")
            self.cell_errors.update(self.bad)
            self.cell_output = str(msg.get("output", ""))[:20000]
            self.defined = {str(n) for n in msg.get("defined") or [] if isinstance(n, str)}

    # -------------------------------------------------------------- calls

    def call(self, fn: str, args: list, kwargs: dict, timeout: float, bind: dict | None = None,
             records=None) -> Reply:
        """Call the learner's ``fn(*args, **kwargs)`` with at most ``timeout`` seconds; ``bind``
        names other functions answered here (reference versions) for the call's duration."""
        t0 = time.monotonic()
        try:
            self.ensure()
        except RuntimeError as exc:
            return Reply("crash", error=str(exc), seconds=time.monotonic() - t0)
        table: list = []
        w, r = self._fds()
        deadline = time.monotonic() + timeout + 2.0   # the worker's own alarm fires first
        try:
            wire.send(w, {"op": "call", "fn": fn, "args": list(args), "kwargs": dict(kwargs),
                          "bind": dict(bind or {}), "timeout": timeout}, table)
            while True:
                msg = wire.receive(r, deadline, MAX_REPLY_BYTES, records=records,
                                   callback=lambda i: table[i] if 0 <= i < len(table) else None)
                if not isinstance(msg, dict):
                    raise wire.WireError("unexpected message")
                if msg.get("op") == "callback":
                    self._answer(w, msg, table)
                    continue
                if msg.get("op") != "result":
                    raise wire.WireError("unexpected message")
                kind = msg.get("kind") if msg.get("kind") in ("ok", "error", "not_implemented", "timeout") else "error"
                err = msg.get("error")
                return Reply(kind, msg.get("value") if kind == "ok" else None,
                             None if err is None else str(err)[:2000], str(msg.get("output", ""))[:20000],
                             time.monotonic() - t0)
        except wire.Late:
            self.close()
            return Reply("timeout", error="time limit", seconds=time.monotonic() - t0)
        except (wire.WireError, OSError) as exc:
            closed = isinstance(exc, (wire.Closed, BrokenPipeError))
            why = self.why_dead() if closed else f"sent something unreadable ({exc})"
            self.close()
            return Reply("crash", error=f"the Python process {why} during this call", seconds=time.monotonic() - t0)

    def _answer(self, w: int, msg: dict, table: list) -> None:
        """Run a callback the worker asked for (only handles this call gave it)."""
        h = msg.get("cb")
        if type(h) is not int or not 0 <= h < len(table):
            wire.send(w, {"op": "raise", "error": "no such function"})
            return
        try:
            args, kwargs = msg.get("args") or [], msg.get("kwargs") or {}
            if not isinstance(args, list) or not isinstance(kwargs, dict):
                raise TypeError("malformed call")
            _not_too_big(list(args) + list(kwargs.values()))
            value = table[h](*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - the learner's arguments may be anything
            wire.send(w, {"op": "raise", "error": f"{type(exc).__name__}: {str(exc)[:300]}"})
            return
        wire.send(w, {"op": "return", "value": value}, table)


def _not_too_big(values: list) -> None:
    """Refuse a callback whose arrays would broadcast into more than MAX_CALLBACK_ELEMENTS: the
    reference runs in the grader, and learner code must not make it allocate gigabytes."""
    import numpy as np
    shapes = [np.shape(v) for v in values if isinstance(v, np.ndarray)]
    total = sum(int(np.prod(s, dtype=np.int64)) for s in shapes)
    lead = [s[:-1] if len(s) > 1 else s for s in shapes]
    try:
        spread = int(np.prod(np.broadcast_shapes(*lead), dtype=np.int64)) if lead else 0
    except ValueError:
        spread = 0
    if max(total, spread) > MAX_CALLBACK_ELEMENTS:
        raise ValueError(f"arrays of {max(total, spread):,} elements: more than a callback may take "
                         f"({MAX_CALLBACK_ELEMENTS:,})")
