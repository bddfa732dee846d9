"""The learner's side of grading: one process per (submission, exercise), started by the grader.

    python -I -B -m autograder.child TASKDIR     (the grader runs its own checkout's copy)

``TASKDIR/task.json`` holds the exercise cells' sources and the case *inputs* (never the
expected values); it is read and deleted before any learner code runs. This process limits
itself (address space, file size, no core dumps), blocks the graded ``solutions`` modules (an
import hook plus an audit hook refusing to open their files), reads only the Python
installation, the library and ``TASKDIR``, writes only in ``TASKDIR``, refuses process
spawning, signalling other processes and ``ctypes``, runs the cells with the exercise prelude,
then calls the function on each case and writes ``out_NNN.npz`` (plain arrays; the grader
reads them with ``allow_pickle=False``) and ``out_NNN.json`` (status, notes, captured output).
``progress`` tells the grader where it was if the process dies.

Audit hooks are not a security boundary: they stop what a learner's code does by mistake or
out of curiosity through Python, not a determined attack through native code. So the grader
keeps secrets out of the process where feedback is produced: hidden cases run in a process of
their own, whose printed output and errors are never shown (see ``grade.grade_exercise``).
"""
from __future__ import annotations

import _posixsubprocess  # imported before the import blocker: _disarm patches it
import ast
import inspect
import io
import json
import linecache
import os
import resource
import signal
import sys
import types


# Native escape hatches: foreign function calls, subinterpreters (which the audit hook does not
# reach), CPython's test modules, and POSIX shared memory (no audit event, outlives the process).
UNSAFE_MODULES = ("ctypes", "_ctypes", "cffi", "_cffi_backend", "_xxsubinterpreters", "_xxinterpchannels",
                  "_interpreters", "_interpchannels", "_interpqueues", "_testcapi", "_testinternalcapi",
                  "_testmultiphase", "_testsinglephase", "_testbuffer", "_testimportmultiple", "_testclinic",
                  "_xxtestfuzz", "_posixshmem",
                  # ... and modules that open files in C, past the open audit event
                  "_sqlite3", "sqlite3", "_dbm", "_gdbm", "dbm", "readline", "_curses", "_curses_panel", "_tkinter",
                  "_ssl")
# Patched by _disarm; a fresh import (after deleting them from sys.modules) would undo that.
RESEALED_MODULES = ("_posixsubprocess", "posix", "_signal", "_imp")


def _unsafe_name(name: str) -> bool:
    """A module of :data:`UNSAFE_MODULES` or :data:`RESEALED_MODULES`, under any package name
    (an extension module is found by the last part of its name)."""
    return any(part in UNSAFE_MODULES + RESEALED_MODULES for part in str(name).split("."))


class _Blocker:
    """Meta-path finder that refuses the graded modules and :data:`UNSAFE_MODULES`."""

    def __init__(self, blocked: list[str], exercise: str):
        self.blocked, self.exercise = set(blocked), exercise

    def find_spec(self, fullname, path=None, target=None):
        if fullname in self.blocked or any(fullname.startswith(b + ".") for b in self.blocked):
            raise ImportError(f"{fullname} is not available while {self.exercise} is graded: "
                              f"write the function yourself")
        if _unsafe_name(fullname):
            raise ImportError(f"{fullname} is not available while grading")
        return None

    def find_module(self, fullname, path=None):  # pragma: no cover - legacy protocol
        return None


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
    grader_timeout = True


def _alarm(_sig, _frame):
    raise _Timeout()


def _own_proc() -> tuple[str, ...]:
    """The ``/proc`` prefixes of this process (every other ``/proc/<pid>`` is off limits)."""
    return (f"/proc/{os.getpid()}/", "/proc/self/", "/proc/thread-self/")


def _readable_roots(taskdir: str, library: str) -> tuple[str, ...]:
    """Where learner code may read: the Python installation, the library (but the graded
    modules, see ``blocked_files``), the task directory. Not the grader (its case generators
    and reference answers), not the assets (reference images): what the child needs of them is
    loaded before any learner code runs."""
    import site
    import sysconfig
    real = os.path.realpath
    roots = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix, taskdir, library}
    roots.update(p for p in sysconfig.get_paths().values())
    roots.update(site.getsitepackages() + [site.getusersitepackages()])
    roots.update(p for p in sys.path if "site-packages" in p or "dist-packages" in p)
    return tuple(sorted({real(r) + os.sep for r in roots if r}))


def _install_audit(taskdir: str, blocked_files: frozenset[str], readable: tuple[str, ...]):
    import os as _os
    real = _os.path.realpath
    allowed = real(taskdir) + _os.sep
    own_proc = _own_proc()
    devices = ("/dev/null", "/dev/zero", "/dev/urandom", "/dev/random")
    deny_events = {"os.system", "os.exec", "os.posix_spawn", "os.spawn", "os.fork", "os.forkpty", "os.chdir",
                   "os.symlink", "os.link", "os.utime",
                   "subprocess.Popen", "pty.spawn", "socket.__new__", "socket.connect", "socket.bind",
                   "socket.sendto", "socket.sendmsg", "os.startfile",
                   "sys.settrace", "sys.setprofile", "gc.get_objects", "gc.get_referrers", "gc.get_referents"}
    write_events = {"os.remove", "os.rename", "os.rmdir", "os.mkdir", "os.chmod", "os.truncate",
                    "shutil.rmtree", "shutil.move", "os.chown"}
    list_events = {"os.listdir", "os.scandir", "glob.glob"}
    mypid, mygroup = _os.getpid(), _os.getpgid(0)

    def may_read(p: str) -> bool:
        q = p + _os.sep
        return (q.startswith(readable) or p in devices or p.startswith(own_proc)) and p not in blocked_files

    def hook(event, args):
        if event == "open":
            path, mode, flags = (tuple(args) + (None, None))[:3]
            if isinstance(path, int):
                return
            p = real(_os.fsdecode(path)) if isinstance(path, (str, bytes, _os.PathLike)) else ""
            if p in blocked_files or any(p.startswith(b) for b in blocked_files if b.endswith(_os.sep)):
                raise PermissionError(f"{path}: the solutions of this chapter and later ones are not readable while grading")
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or \
                      (isinstance(flags, int) and flags & (_os.O_WRONLY | _os.O_RDWR | _os.O_CREAT | _os.O_TRUNC))
            if writing and not (p + _os.sep).startswith(allowed):
                raise PermissionError(f"{path}: writing files outside your working directory is not allowed while grading")
            if not writing and not may_read(p):
                raise PermissionError(f"{path}: reading files outside your working directory is not allowed while grading")
            # A folder handle outside the working folder would let a relative path (dir_fd)
            # reach what the checks above resolve inside it.
            if not (p + _os.sep).startswith(allowed) and _os.path.isdir(p):
                raise PermissionError(f"{path}: opening folders outside your working directory is not allowed while grading")
        elif event in deny_events or event.startswith("ctypes."):
            raise PermissionError(f"{event} is not allowed while grading")
        elif event == "import" and args and _unsafe_name(args[0]):
            raise ImportError(f"{args[0]} is not available while grading")   # also through a loader
        elif event in write_events:
            # By file descriptor or folder handle the path cannot be checked: refused.
            if any(isinstance(a, int) and not isinstance(a, bool) for a in args[:1]) or \
                    (event in ("os.chmod", "os.chown") and args and args[-1] not in (None, -1)):
                raise PermissionError(f"{event} by file descriptor is not allowed while grading")
            for a in args[:2]:
                if isinstance(a, (str, bytes, _os.PathLike)) and not (real(_os.fsdecode(a)) + _os.sep).startswith(allowed):
                    raise PermissionError(f"{event} outside your working directory is not allowed while grading")
        elif event in list_events:
            a = args[0] if args and args[0] is not None else "."
            if isinstance(a, (str, bytes, _os.PathLike)) and not may_read(real(_os.fsdecode(a) or ".")):
                raise PermissionError(f"{event}: listing folders outside your working directory is not allowed while grading")
        elif event == "os.kill":
            if args[0] not in (mypid, 0):
                raise PermissionError("signalling other processes is not allowed while grading")
        elif event == "os.killpg":
            if args[0] not in (mygroup, 0):
                raise PermissionError("signalling other processes is not allowed while grading")
        elif event == "resource.prlimit":
            if args[0] not in (mypid, 0):
                raise PermissionError("changing other processes' limits is not allowed while grading")
    sys.addaudithook(hook)


def _disarm() -> None:
    """Take away what the audit hook cannot see: spawning through ``_posixsubprocess`` (which
    ``subprocess`` audits, but which can be called directly), folder handles, stat and
    readlink of other processes and task folders, functions with no audit event (device
    nodes, FIFOs, extended attributes, process-fd signals, other pids' scheduling), a way to
    make built-in modules anew, and the native modules (numpy keeps its own reference to
    ctypes; learner code gets an ImportError)."""
    import posix

    def refuse(*_args, **_kwargs):
        raise PermissionError("starting processes is not allowed while grading")
    _posixsubprocess.fork_exec = refuse

    # A path relative to a folder handle (dir_fd) is resolved by the kernel from that folder,
    # but the audit hook sees only the path and resolves it from the working folder: refuse
    # folder handles, and listing a folder by its handle.
    def no_folder_handle(fn):
        def checked(*args, **kwargs):
            if any(kwargs.get(k) is not None for k in ("dir_fd", "src_dir_fd", "dst_dir_fd")):
                raise PermissionError(f"{fn.__name__} with dir_fd is not allowed while grading")
            if fn.__name__ in ("listdir", "scandir") and args and isinstance(args[0], int):
                raise PermissionError(f"{fn.__name__} of a file descriptor is not allowed while grading")
            return fn(*args, **kwargs)
        checked.__name__ = fn.__name__
        return checked
    swapped = {fn: no_folder_handle(fn) for fn in set(os.supports_dir_fd) | {os.listdir, os.scandir}}
    # No audit event for stat and readlink: keep them off other processes and other learners'
    # task folders (whose timestamps could otherwise carry data from one child to another).
    import tempfile
    here = os.path.realpath(os.getcwd()) + os.sep
    others = os.path.join(os.path.realpath(tempfile.gettempdir()), "grade-")
    mine = _own_proc()

    def private(fn):
        def checked(path, *args, **kwargs):
            if isinstance(path, (str, bytes, os.PathLike)):   # (no realpath: it calls lstat)
                r = os.path.abspath(os.fsdecode(path))
                if (r.startswith("/proc/") and r[6:7].isdigit() and not (r + os.sep).startswith(mine)) or \
                        (r.startswith(others) and not (r + os.sep).startswith(here)):
                    raise PermissionError(f"{fn.__name__} of {path}: not allowed while grading")
            return fn(path, *args, **kwargs)
        checked.__name__ = fn.__name__
        return checked
    for fn in (os.stat, os.lstat, os.readlink):
        swapped[fn] = private(swapped.get(fn, fn))
    for fn, new in swapped.items():
        for mod in (os, posix):
            if getattr(mod, fn.__name__, None) is fn:
                setattr(mod, fn.__name__, new)

    # Gone altogether: device nodes and FIFOs (no audit event), process-fd signals.
    gone = set()
    for mod in (os, posix, signal, sys.modules.get("_signal")):
        for name in ("pidfd_open", "pidfd_send_signal", "mknod", "mkfifo", "fwalk",
                     "setxattr", "removexattr", "getxattr", "listxattr",      # no path checks there
                     "sched_setaffinity", "sched_setscheduler", "sched_setparam", "setpriority"):  # other pids
            if mod is not None and hasattr(mod, name):
                gone.add(getattr(mod, name))
                delattr(mod, name)
    # The capability sets hold the functions themselves: keep no original there.
    for name in ("supports_dir_fd", "supports_fd", "supports_effective_ids", "supports_follow_symlinks"):
        old = getattr(os, name, None)
        if isinstance(old, set):
            setattr(os, name, {new for f in old if (new := swapped.get(f, f)) not in gone})
    # A built-in module made anew (_imp.create_builtin, no audit event) would come without
    # these patches: load every built-in module now (they are compiled in, and cheap), then
    # take the way to make one away.
    import _imp
    import importlib
    for name in sys.builtin_module_names:
        if name not in sys.modules:
            importlib.import_module(name)
    if hasattr(_imp, "create_builtin"):
        del _imp.create_builtin
    for k in list(sys.modules):   # the patched ones stay: an import then finds them
        if any(part in UNSAFE_MODULES for part in k.split(".")):
            del sys.modules[k]


def _limits(task):
    mb = int(task["limits"]["memory_mb"])
    resource.setrlimit(resource.RLIMIT_AS, (mb * 2**20, mb * 2**20))
    fs = int(task["limits"]["file_bytes"])
    resource.setrlimit(resource.RLIMIT_FSIZE, (fs, fs))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def _dataclasses(module_file: str, names: list[str]) -> dict[str, type]:
    """The module's dataclasses, rebuilt from its source without any of its functions (so their
    globals hold no reference implementation)."""
    if not names:
        return {}
    tree = ast.parse(open(module_file).read())
    keep = [n for n in tree.body if (isinstance(n, ast.ClassDef) and n.name in names) or
            (isinstance(n, ast.ImportFrom) and n.level == 0) or isinstance(n, ast.Import)]
    mod = types.ModuleType("solutions_dataclasses")
    sys.modules[mod.__name__] = mod  # dataclasses looks the module up
    exec(compile(ast.Module(body=keep, type_ignores=[]), "<dataclasses>", "exec"), mod.__dict__)
    return {k: getattr(mod, k) for k in names if hasattr(mod, k)}


_MISSING = object()


def _snapshot() -> list:
    """Every loaded module's namespace, so monkeypatching numpy or the grader can be undone."""
    return [(m, dict(m.__dict__)) for m in list(sys.modules.values()) if isinstance(m, types.ModuleType)]


def _restore(snap: list) -> None:
    for m, d in snap:
        cur = m.__dict__  # (keys added since are kept: lazily imported submodules live there)
        for k, v in d.items():
            if cur.get(k, _MISSING) is not v:
                cur[k] = v


def _placeholder(name):
    def blocked(*_a, **_k):
        raise NotImplementedError(f"{name} is not defined in the notebook")
    blocked.__name__ = name
    return blocked


def _replace_everywhere(name: str, module: str, new) -> None:
    """Point every ``solutions.*`` module's ``name`` (the reference, imported by name) at ``new``."""
    for mname, mod in list(sys.modules.items()):
        if not (mname == "solutions" or mname.startswith("solutions.")) or mod is None:
            continue
        cur = getattr(mod, name, None)
        if callable(cur) and (getattr(cur, "__module__", "") == "solutions." + module or
                              getattr(cur, "__name__", "") == name):
            setattr(mod, name, new)


def _render(task, scene, ns, taskdir, prog, capture):
    import numpy as np
    from solutions.render import render
    missing = []
    for name in task["exercises"]:
        fn = ns.get(name)
        if callable(fn):
            _replace_everywhere(name, task["exercise_modules"][name], fn)
        else:
            missing.append(name)
    _progress(prog, "case 0")
    meta = {"status": "ok", "missing": missing, "error": None}
    signal.setitimer(signal.ITIMER_REAL, float(task["limits"]["case_timeout_s"]))
    try:
        image, _ = render(scene, *task["size"])
        np.savez(os.path.join(taskdir, "out_000.npz"), image=np.asarray(image, dtype=np.float64))
    except _Timeout:
        meta.update(status="timeout", error="time limit: the render with your functions took too long (is one "
                                            "of them far slower than it should be? e.g. a BVH whose leaves are too big)")
    except NotImplementedError as exc:
        meta.update(status="not_implemented", error=str(exc) or "not implemented yet")
    except BaseException as exc:  # noqa: BLE001
        from autograder.runcase import short_error
        meta.update(status="error", error=short_error(exc, "<cell"))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    meta["output"] = capture.take()
    with open(os.path.join(taskdir, "out_000.json"), "w") as f:
        json.dump(meta, f)


def _progress(fd, text):
    os.write(fd, (text + "\n").encode())


def main(taskdir: str) -> None:
    with open(os.path.join(taskdir, "task.json")) as f:
        task = json.load(f)
    os.remove(os.path.join(taskdir, "task.json"))  # the grader writes it anew for a restart
    os.chdir(taskdir)
    _limits(task)
    prog = os.open(os.path.join(taskdir, "progress"), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    # fd-level output (C code, os.write) goes to files in the task dir; Python-level output is captured per case
    for fd, name in ((1, "fd1.txt"), (2, "fd2.txt")):
        out = os.open(os.path.join(taskdir, name), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(out, fd)
        os.close(out)
    os.environ.pop("PYTHONSTARTUP", None)

    import numpy as np
    from autograder.codec import decode
    from autograder.compare import flatten
    from autograder.runcase import call_case

    root = task["solutions_dir"]
    image_mode = task.get("mode") == "image"
    blocked = ["solutions." + m for m in task["blocked"]]
    if image_mode:
        # The reference pipeline needs the real package; the chapter's reference functions are
        # replaced everywhere by a placeholder before any learner code runs.
        import importlib
        for f in sorted(os.listdir(root)):
            if f.endswith(".py") and f not in ("__init__.py", "widgets.py"):
                importlib.import_module("solutions." + f[:-3])
        for name in task["exercises"]:
            _replace_everywhere(name, task["exercise_modules"][name], _placeholder(name))
        import solutions.validate as validate
        import solutions.vec as vec
        classes = {}
        for ex_mod, names in task["prelude_by_module"].items():
            mod = sys.modules.get("solutions." + ex_mod) or __import__("solutions." + ex_mod, fromlist=["x"])
            classes.update({n: getattr(mod, n) for n in names})
    else:
        pkg = types.ModuleType("solutions")  # the package without its __init__ (which imports everything)
        pkg.__path__ = [root]
        pkg.__package__ = "solutions"
        sys.modules["solutions"] = pkg
        import solutions.validate as validate
        import solutions.vec as vec
        classes = _dataclasses(os.path.join(root, task["module"] + ".py"), task["prelude"])

    blocked_files = set()
    for m in task["blocked"]:
        src = os.path.realpath(os.path.join(root, m + ".py"))
        blocked_files.add(src)
        pyc = os.path.join(root, "__pycache__")
        if os.path.isdir(pyc):
            blocked_files.update(os.path.realpath(os.path.join(pyc, f)) for f in os.listdir(pyc) if f.startswith(m + "."))
    sys.meta_path.insert(0, _Blocker(blocked, task["exercise"]))
    if not image_mode:
        for k in list(sys.modules):
            if k in blocked:
                del sys.modules[k]
    scene = None
    if image_mode:  # read now: learner code may not read the assets
        from solutions.scene import load_scene
        scene = load_scene(task["scene"])
        for k, v in task["settings"]:
            setattr(scene.settings, k, v)
    _disarm()
    _install_audit(taskdir, frozenset(blocked_files), _readable_roots(taskdir, os.path.realpath(root)))

    prelude = {"np": np, "numpy": np, "dot": vec.dot, "norm": vec.norm, "normalize": vec.normalize,
               "cross": vec.cross, "as_vectors": validate.as_vectors, "as_directions": validate.as_directions,
               "as_scalars": validate.as_scalars, "__name__": "__main__", "__builtins__": __builtins__}
    prelude.update(classes)
    ns = dict(prelude)

    snap = _snapshot()
    capture = CappedWriter(int(task["limits"]["output_bytes"]))
    sys.stdout = sys.stderr = capture
    signal.signal(signal.SIGALRM, _alarm)
    cell_errors = {}
    skip = set(task.get("skip_cells", []))
    slow: list[int] = []
    for k, cell in enumerate(task["cells"]):
        if k in skip:
            continue
        _progress(prog, f"cell {k}")
        signal.setitimer(signal.ITIMER_REAL, float(task["limits"]["cell_timeout_s"]))
        fname = f"<cell {cell['name'] or 'helper'}>"
        linecache.cache[fname] = (len(cell["source"]), None, cell["source"].splitlines(True), fname)
        try:
            exec(compile(cell["source"], fname, "exec"), ns)
        except _Timeout:
            cell_errors[cell["name"]] = "the cell did not finish defining its function in time (top-level loop?)"
            slow.append(k)
        except BaseException as exc:  # noqa: BLE001 - the learner's code may raise anything
            from autograder.runcase import short_error
            cell_errors[cell["name"]] = short_error(exc, "<cell")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    _restore(snap)
    sys.stdout = sys.stderr = capture
    cell_output = capture.take()
    fn = ns.get(task["exercise"])
    head = {"cell_errors": cell_errors, "cell_output": cell_output, "slow_cells": slow,
            "defined": callable(fn)}
    if callable(fn):
        try:
            head["signature"] = str(inspect.signature(fn))
        except (TypeError, ValueError):
            head["signature"] = "?"
    with open(os.path.join(taskdir, "head.json"), "w") as f:
        json.dump(head, f)
    if image_mode:
        _render(task, scene, ns, taskdir, prog, capture)
        _progress(prog, "done")
        os._exit(0)
    if not callable(fn):
        _progress(prog, "done")
        os._exit(0)

    cases = task["cases"]
    deadline_each = float(task["limits"]["case_timeout_s"])
    for i in range(int(task.get("start", 0)), len(cases)):
        _progress(prog, f"case {i}")
        case = decode(cases[i])
        signal.setitimer(signal.ITIMER_REAL, deadline_each)
        status, notes, error, ni = "ok", [], None, False
        fields = None
        try:
            try:
                inspect.signature(fn).bind(*case["args"], **case["kwargs"])
            except TypeError as exc:
                error = f"wrong signature: {task['exercise']}{head.get('signature', '')} cannot be called as documented ({exc})"
            except ValueError:
                pass
            if error is None:
                fields, notes, error, ni = call_case(fn, case, classes, "<cell")
        except _Timeout:
            error, status = f"time limit: a single case took more than {deadline_each:g} s (endless loop?)", "timeout"
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            _restore(snap)
            sys.stdout = sys.stderr = capture
            signal.signal(signal.SIGALRM, _alarm)
        if ni:
            status = "not_implemented"
        elif error is not None and status == "ok":
            status = "error"
        meta = {"status": status, "error": error, "notes": notes, "output": capture.take()}
        if fields is not None:
            try:
                flat = {k: np.ascontiguousarray(v) for k, v in flatten(fields).items()}
                big = sum(a.nbytes for a in flat.values())
                if big > 256 * 2**20:
                    raise MemoryError(f"outputs of {big / 2**20:.0f} MB are far larger than expected")
                np.savez(os.path.join(taskdir, f"out_{i:03d}.npz"), **{k.replace(".", "__"): v for k, v in flat.items()})
                meta["fields"] = sorted(flat)
            except BaseException as exc:  # noqa: BLE001
                meta.update(status="error", error=f"could not return the results ({type(exc).__name__}: {exc})")
        with open(os.path.join(taskdir, f"out_{i:03d}.json"), "w") as f:
            json.dump(meta, f)
    _progress(prog, "done")
    os._exit(0)


if __name__ == "__main__":
    try:
        main(sys.argv[1])
    except BaseException:  # a grader-side failure: leave the traceback for the grader
        import traceback
        with open(os.path.join(sys.argv[1], "boot_error.txt"), "w") as f:
            f.write(traceback.format_exc())
        os._exit(3)
