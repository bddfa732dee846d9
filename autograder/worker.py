"""The learner's side of grading: run a submission's cells, then answer calls of its functions.

Runs inside the sandbox (:mod:`autograder.sandbox`) from the folder the grader staged (this
module, :mod:`wire` and :mod:`errors` as the package ``agworker``, and the library modules learner code may use). It reads framed messages on
stdin and answers on the descriptor stdout had; stdout and stderr themselves go to /dev/null
(what learner code prints through Python is captured per cell and per call). Messages::

    grader -> worker  {"op": "init", "cells": [{"name", "source"}], "classes": src, "limits": {...}}
    worker -> grader  {"op": "cell", "k": k} before each cell, then
                      {"op": "ready", "errors": {k: text}, "slow": [k], "output": text, "defined": [names]}
    grader -> worker  {"op": "call", "fn": name, "args": [...], "kwargs": {...}, "bind": {name: handle}, "timeout": s}
    worker -> grader  {"op": "callback", "cb": handle, "args", "kwargs"}  (answered by "return" / "raise")
                      {"op": "result", "kind": "ok" | "error" | "not_implemented" | "timeout", "value", "error", "output"}

Everything here can be undone by the learner's code, which runs in this process: the grader
trusts none of it. The limits it sets on itself back up the sandbox's where it has none.
"""
from __future__ import annotations

import inspect
import io
import linecache
import os
import resource
import signal
import sys
import types

from .errors import short_error

IN = 0
OUT = -1   # set in main(): a copy of the original stdout


class CappedWriter(io.TextIOBase):
    """A text stream that keeps the first ``limit`` characters and counts the rest."""

    def __init__(self, limit: int):
        self.limit, self.parts, self.size, self.dropped = limit, [], 0, 0

    def writable(self):
        return True

    def write(self, s):
        s = str(s)
        room = self.limit - self.size
        if room > 0:
            self.parts.append(s[:room])
            self.size += min(len(s), room)
        self.dropped += max(0, len(s) - max(room, 0))
        return len(s)

    def take(self) -> str:
        text = "".join(self.parts)
        if self.dropped:
            text += f"\n... [{self.dropped} more characters not shown]"
        self.parts, self.size, self.dropped = [], 0, 0
        return text


class _Timeout(BaseException):
    """Raised by the alarm; a BaseException so ``except Exception`` in learner code cannot swallow it."""


def _alarm(_sig, _frame):
    raise _Timeout()


_MISSING = object()


def _snapshot() -> list:
    """Every loaded module's namespace, so monkeypatching numpy in one call can be undone."""
    return [(m, dict(m.__dict__)) for m in list(sys.modules.values()) if isinstance(m, types.ModuleType)]


def _restore(snap: list) -> None:
    for m, d in snap:
        cur = m.__dict__
        for k, v in d.items():
            if cur.get(k, _MISSING) is not v:
                cur[k] = v


def _limits(limits: dict) -> None:
    mb = int(limits["memory_mb"]) * 2**20
    for res, value in ((resource.RLIMIT_AS, mb), (resource.RLIMIT_FSIZE, int(limits["file_bytes"])),
                       (resource.RLIMIT_CORE, 0), (resource.RLIMIT_CPU, int(limits["cpu_s"])),
                       (resource.RLIMIT_NPROC, int(limits["max_tasks"]))):
        try:
            resource.setrlimit(res, (value, value))
        except (ValueError, OSError):
            pass
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def main() -> None:
    global OUT
    OUT = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    import numpy as np
    from solutions import validate, vec

    from . import wire

    init = wire.receive(IN)
    _limits(init["limits"])
    classes_ns: dict = {}
    if init.get("classes"):
        sys.modules["solutions_dataclasses"] = mod = types.ModuleType("solutions_dataclasses")
        exec(compile(init["classes"], "<dataclasses>", "exec"), mod.__dict__)
        classes_ns = {k: v for k, v in mod.__dict__.items() if isinstance(v, type) and v.__module__ == mod.__name__}

    def record(name, fields):
        cls = classes_ns.get(name)
        return cls(**fields) if cls else fields

    def stub(handle):
        def call_grader(*args, **kwargs):
            wire.send(OUT, {"op": "callback", "cb": handle, "args": list(args), "kwargs": kwargs})
            reply = wire.receive(IN, records=record, callback=stub)
            if reply.get("op") == "return":
                return reply.get("value")
            raise RuntimeError(str(reply.get("error", "the grader refused the call"))[:500])
        call_grader.wire_handle = handle
        return call_grader

    prelude = {"np": np, "numpy": np, "dot": vec.dot, "norm": vec.norm, "normalize": vec.normalize,
               "cross": vec.cross, "as_vectors": validate.as_vectors, "as_directions": validate.as_directions,
               "as_scalars": validate.as_scalars, "__name__": "__main__", "__builtins__": __builtins__}
    prelude.update(classes_ns)
    ns = dict(prelude)
    limits = init["limits"]
    capture = CappedWriter(int(limits["output_bytes"]))
    signal.signal(signal.SIGALRM, _alarm)
    snap = _snapshot()
    sys.stdout = sys.stderr = capture

    errors, slow = {}, []
    for k, cell in enumerate(init["cells"]):
        wire.send(OUT, {"op": "cell", "k": k})
        fname = f"<cell {cell['name']}>"
        linecache.cache[fname] = (len(cell["source"]), None, cell["source"].splitlines(True), fname)
        signal.setitimer(signal.ITIMER_REAL, float(limits["cell_timeout_s"]))
        try:
            exec(compile(cell["source"], fname, "exec"), ns)
        except _Timeout:
            errors[str(k)] = "the cell did not finish in time (a long loop at the top level?)"
            slow.append(k)
        except BaseException as exc:  # noqa: BLE001 - the learner's code may raise anything
            errors[str(k)] = short_error(exc)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        _restore(snap)
        sys.stdout = sys.stderr = capture
        signal.signal(signal.SIGALRM, _alarm)
    wire.send(OUT, {"op": "ready", "errors": errors, "slow": slow, "output": capture.take(),
                    "defined": sorted(k for k, v in ns.items() if callable(v) and k not in prelude)})

    while True:
        msg = wire.receive(IN, records=record, callback=stub)
        if not isinstance(msg, dict) or msg.get("op") != "call":
            break
        name = str(msg.get("fn"))
        reply = {"op": "result", "kind": "ok", "value": None, "error": None}
        fn = ns.get(name)
        saved = {}
        try:
            if not callable(fn):
                raise NameError(f"{name} is not defined")
            for other, handle in (msg.get("bind") or {}).items():
                saved[other] = ns.get(other, _MISSING)
                ns[other] = handle
            args, kwargs = list(msg.get("args") or []), dict(msg.get("kwargs") or {})
            try:
                inspect.signature(fn).bind(*args, **kwargs)
            except TypeError as exc:
                raise TypeError(f"wrong signature: {name}{inspect.signature(fn)} cannot be called as documented ({exc})") from None
            except ValueError:
                pass
            signal.setitimer(signal.ITIMER_REAL, max(float(msg.get("timeout", 10.0)), 0.01))
            try:
                reply["value"] = fn(*args, **kwargs)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
        except NotImplementedError:
            reply.update(kind="not_implemented", error="not implemented yet")
        except _Timeout:
            reply.update(kind="timeout", error="time limit")
        except SystemExit as exc:
            reply.update(kind="error", error=f"called sys.exit({exc.code!r}) / exit(): return a value instead")
        except RecursionError:
            reply.update(kind="error", error="RecursionError: maximum recursion depth exceeded (endless recursion?)")
        except MemoryError:
            reply.update(kind="error", error="MemoryError: ran out of memory")
        except BaseException as exc:  # noqa: BLE001 - KeyboardInterrupt or a bare BaseException fail this call only
            reply.update(kind="error", error=short_error(exc))
        finally:
            for other, old in saved.items():
                if old is _MISSING:
                    ns.pop(other, None)
                else:
                    ns[other] = old
            _restore(snap)
            sys.stdout = sys.stderr = capture
            signal.signal(signal.SIGALRM, _alarm)
        reply["output"] = capture.take()
        try:
            wire.send(OUT, reply)
        except BaseException as exc:  # noqa: BLE001 - a value that cannot be sent fails this call
            wire.send(OUT, {"op": "result", "kind": "error", "value": None, "output": reply["output"],
                            "error": f"could not return the results ({type(exc).__name__}: {str(exc)[:200]})"})
    os._exit(0)


if __name__ == "__main__":
    main()
