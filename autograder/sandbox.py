"""The operating-system boundary around every process that runs learner code (Linux, as root).

:func:`start` runs a command inside
- **bubblewrap** (``bwrap``): new pid, network, IPC, UTS and cgroup namespaces, and a new root
  that holds only, read-only, ``/usr`` and the Python prefixes (the interpreter and its
  installed packages, with any installed copy of this course masked) and the folder the grader
  staged (the worker and the library modules learner code may use); a size-limited tmpfs as
  ``/tmp`` (the working folder), and ``/dev`` and ``/proc`` of its own. The grader's code, its
  cases, the reference images, other learners' files and the grader's environment (the hidden
  seed) are simply not there. ``--die-with-parent``: when the grader ends it, or ends itself,
  the pid namespace and everything in it die, and its tmpfs mounts (semaphores, shared memory,
  files) go with it;
- **setpriv**: a uid and gid of its own (one per running sandbox, no supplementary groups),
  no capabilities (bounding and inheritable sets cleared), ``no_new_privs``;
- a **cgroup**: memory (tmpfs pages and memfds included, no swap) and processes plus threads.

:func:`problem` says what is missing where this cannot be had (not Linux, not root, no
bubblewrap, no writable memory and pids cgroups); the grader then refuses to grade unless told
the work is trusted. Nothing here relies on checks inside the learner's interpreter.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import signal
import stat
import subprocess
import sys
import threading
import time
from functools import lru_cache
from pathlib import Path

CGROUP_ROOT = Path("/sys/fs/cgroup")
UID_BASE = 62000          # sandbox uids: UID_BASE + slot, one per running sandbox
STAGE_MOUNT = "/course"   # where the staged folder appears inside


# ---------------------------------------------------------------- cgroups (v1 controllers or v2)

def _own_cgroups() -> dict[str, Path]:
    """The folder of this process's cgroup for ``memory`` and ``pids``, v1 or v2."""
    found: dict[str, Path] = {}
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return found
    for line in lines:
        _, ctrls, path = line.split(":", 2)
        rel = path.lstrip("/")
        if ctrls == "" and (CGROUP_ROOT / "cgroup.controllers").exists():
            base = CGROUP_ROOT / rel
            for c in ("memory", "pids"):
                found.setdefault(c, base)
        for c in ctrls.split(","):
            if c in ("memory", "pids") and (CGROUP_ROOT / c).is_dir():
                found[c] = CGROUP_ROOT / c / rel
    return found


def _cgroup_parents() -> dict[str, Path]:
    """Where a sandbox's cgroups go: this process's own cgroup, or, where that is not writable
    (another process manager's), the root of the controller's hierarchy."""
    out = {}
    for ctrl, own in _own_cgroups().items():
        top = CGROUP_ROOT / ctrl if (CGROUP_ROOT / ctrl).is_dir() else CGROUP_ROOT
        for cand in (own, top):
            if cand.is_dir() and os.access(cand, os.W_OK):
                out[ctrl] = cand
                break
    return out


def _v2(folder: Path) -> bool:
    return (folder / "cgroup.controllers").exists()


class Cgroup:
    """A memory + pids cgroup of its own for one sandbox."""

    def __init__(self, name: str, memory_bytes: int, max_tasks: int):
        self.dirs: list[Path] = []
        for ctrl, parent in sorted(_cgroup_parents().items()):
            d = parent / name
            if d in self.dirs:
                continue
            d.mkdir(exist_ok=True)
            self.dirs.append(d)
            if _v2(d):
                (d / "memory.max").write_text(str(memory_bytes))
                if (d / "memory.swap.max").exists():
                    (d / "memory.swap.max").write_text("0")
                (d / "pids.max").write_text(str(max_tasks))
            elif ctrl == "memory":
                (d / "memory.limit_in_bytes").write_text(str(memory_bytes))
                if (d / "memory.memsw.limit_in_bytes").exists():
                    (d / "memory.memsw.limit_in_bytes").write_text(str(memory_bytes))
            else:
                (d / "pids.max").write_text(str(max_tasks))

    @property
    def procs(self) -> list[str]:
        return [str(d / "cgroup.procs") for d in self.dirs]

    def out_of_memory(self) -> bool:
        for d in self.dirs:
            for f, key in (("memory.events", "oom_kill"), ("memory.oom_control", "oom_kill")):
                try:
                    for line in (d / f).read_text().splitlines():
                        k, _, v = line.partition(" ")
                        if k == key and int(v) > 0:
                            return True
                except (OSError, ValueError):
                    pass
            try:
                if int((d / "memory.failcnt").read_text()) > 0:
                    return True
            except (OSError, ValueError):
                pass
        return False

    def _pids(self) -> set[int]:
        pids = set()
        for p in self.procs:
            try:
                pids.update(int(x) for x in Path(p).read_text().split())
            except (OSError, ValueError):
                pass
        return pids

    def remove(self) -> None:
        """Kill whatever is left in it, then remove it."""
        for d in self.dirs:
            if (d / "cgroup.kill").exists():
                try:
                    (d / "cgroup.kill").write_text("1")
                except OSError:
                    pass
        end = time.monotonic() + 5
        while (pids := self._pids()) and time.monotonic() < end:
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            time.sleep(0.02)
        for d in self.dirs:
            for _ in range(50):
                try:
                    d.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    time.sleep(0.02)


# ---------------------------------------------------------------- the sandbox

# A slot (and so a sandbox uid) belongs to one sandbox on the whole machine, not only in this
# process: two grading batches running at once must never give two learners the same uid (in
# "uid" mode closing one sandbox kills every process of its uid). A slot is held by an
# exclusive flock on its file in a root-only folder, released when the file is closed, also by
# the kernel when a grader dies.
SLOT_DIR = "/run/autograder-slots"
MAX_SLOTS = 4096
_slots: dict[int, int] = {}       # slot -> the fd that holds its lock
_slot_lock = threading.Lock()


def _slot_dir() -> str:
    os.makedirs(SLOT_DIR, mode=0o700, exist_ok=True)
    st = os.lstat(SLOT_DIR)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o077:
        raise OSError(f"{SLOT_DIR}: must be a folder of this user's, closed to others (mode 0700)")
    return SLOT_DIR


def _take_slot() -> int:
    """The lowest slot no sandbox on this machine holds."""
    with _slot_lock:
        folder = _slot_dir()
        for k in range(MAX_SLOTS):
            if k in _slots:
                continue
            fd = os.open(os.path.join(folder, f"{k}.lock"), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            _slots[k] = fd
            return k
        raise RuntimeError(f"all {MAX_SLOTS} sandbox slots are in use on this machine")


def _free_slot(k: int) -> None:
    with _slot_lock:
        fd = _slots.pop(k, None)
        if fd is not None:
            os.close(fd)


def _prefixes() -> list[str]:
    """The Python installation and environment (outside ``/usr``, which is mounted whole)."""
    ps = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix)}
    return sorted(p for p in ps if not (p + "/").startswith("/usr/"))


def _masked(mounted: list[str], hidden: list[str]) -> list[str]:
    """Those of ``hidden`` that lie inside a mounted folder (they get an empty tmpfs on top)."""
    out = []
    for h in hidden:
        h = os.path.realpath(h)
        if os.path.isdir(h) and any((h + "/").startswith(m.rstrip("/") + "/") for m in mounted):
            out.append(h)
    return out


@lru_cache(maxsize=None)
def installed_copies() -> tuple[str, ...]:
    """Copies of this course's packages in the mounted prefixes (a non-editable install)."""
    out = []
    for p in _prefixes() + ["/usr"]:
        for sp in Path(p).glob("lib*/python3*/*-packages"):
            for pkg in ("solutions", "autograder"):
                if (sp / pkg).is_dir():
                    out.append(str(sp / pkg))
    return tuple(out)


def bwrap_args(stage: str, tmp_bytes: int, uid: int, hide: list[str], env: dict[str, str]) -> list[str]:
    """The bubblewrap + setpriv command line (up to the command to run)."""
    a = ["bwrap", "--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts", "--unshare-cgroup-try",
         "--die-with-parent", "--new-session", "--hostname", "sandbox", "--clearenv"]
    for k, v in env.items():
        a += ["--setenv", k, v]
    # the working folder first: a Python installation under /tmp is mounted on top of it
    a += ["--perms", "1777", "--size", str(int(tmp_bytes)), "--tmpfs", "/tmp"]
    a += ["--ro-bind", "/usr", "/usr"]
    for d in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(d):
            a += ["--symlink", os.readlink(d), d]
        elif os.path.isdir(d):
            a += ["--ro-bind", d, d]
    a += ["--ro-bind-try", "/etc/ld.so.cache", "/etc/ld.so.cache"]
    mounted = ["/usr"] + _prefixes()
    made = set()
    for p in _prefixes():   # the folders above a mount point: traversable by the sandbox's uid
        for up in list(reversed(Path(p).parents))[1:]:
            if str(up) not in made:
                made.add(str(up))
                a += ["--perms", "0755", "--dir", str(up)]
        a += ["--ro-bind", p, p]
    for h in _masked(mounted, hide):
        a += ["--tmpfs", h]
    a += ["--ro-bind", stage, STAGE_MOUNT, "--proc", "/proc", "--dev", "/dev", "--chdir", "/tmp"]
    a += ["setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups", "--inh-caps=-all",
          "--bounding-set=-all", "--no-new-privs", "--"]
    return a


def _kill_uid(uid: int) -> None:
    """SIGKILL every process of ``uid`` (the uid mode has no pid namespace to end them)."""
    for _ in range(20):
        found = False
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    if d.stat().st_uid == uid:
                        os.kill(int(d.name), signal.SIGKILL)
                        found = True
                except OSError:
                    pass
        if not found:
            return
        time.sleep(0.02)


def _remove_owned(uid: int, folders=("/tmp", "/var/tmp", "/dev/shm")) -> None:
    """Delete what ``uid`` left in the shared temporary folders (uid mode)."""
    for top in folders:
        try:
            entries = list(os.scandir(top))
        except OSError:
            continue
        for e in entries:
            try:
                if e.stat(follow_symlinks=False).st_uid == uid:
                    if e.is_dir(follow_symlinks=False):
                        shutil.rmtree(e.path, ignore_errors=True)
                    else:
                        os.unlink(e.path)
            except OSError:
                pass


class Sandboxed:
    """A running sandboxed process: ``proc`` (its pipes), ``cgroup``; :meth:`close` ends it all."""

    def __init__(self, proc: subprocess.Popen, cgroup: Cgroup | None, slot: int | None,
                 uid: int | None = None, work: str | None = None):
        self.proc, self.cgroup, self.slot, self.uid, self.work = proc, cgroup, slot, uid, work
        for f in (proc.stdin, proc.stdout):   # arrays go through these: 1 MB pipes, not 64 kB
            try:
                import fcntl
                fcntl.fcntl(f.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
            except (OSError, ValueError, AttributeError):
                pass

    def out_of_memory(self) -> bool:
        return bool(self.cgroup and self.cgroup.out_of_memory())

    def close(self) -> None:
        try:
            self.proc.kill()
        except OSError:
            pass
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f and f.close()
            except OSError:
                pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass
        if self.cgroup:
            self.cgroup.remove()
        if self.uid is not None:   # uid mode: no namespace ends its processes or takes its files away
            _kill_uid(self.uid)
            if self.work:
                shutil.rmtree(self.work, ignore_errors=True)
            _remove_owned(self.uid)
            self.uid = None
        if self.slot is not None:
            _free_slot(self.slot)
            self.slot = None


MODES = ("namespaces", "uid", "none")
# The shell that starts a sandbox joins its cgroups first, so nothing runs outside them.
JOIN_CGROUPS = 'for f in $AG_CGROUP_PROCS; do echo $$ > "$f" || exit 125; done; unset AG_CGROUP_PROCS; exec "$@"'


def start(command, stage: str, memory_bytes: int, tmp_bytes: int, max_tasks: int,
          env: dict[str, str], hide: list[str], mode: str = "namespaces") -> Sandboxed:
    """Start ``command(stage_path)`` (the argv, given where the staged folder is as the process
    sees it) with pipes on its stdin and stdout; stderr is discarded.

    ``mode``: ``"namespaces"`` (the full sandbox), ``"uid"`` (only setpriv and, where there are
    some, cgroups: for a container of its own per submission, such as Gradescope's, where
    namespaces are not available; the grader's files must be unreadable to other users there),
    ``"none"`` (a plain child: trusted work only, with the grader's permissions)."""
    if mode not in MODES:
        raise ValueError(f"unknown isolation mode {mode!r}; one of {', '.join(MODES)}")
    if mode == "uid":
        return _start_uid(command, stage, memory_bytes, max_tasks, env)
    if mode == "none":
        tmp = os.path.join(os.path.dirname(stage), "work")
        os.makedirs(tmp, exist_ok=True)
        proc = subprocess.Popen(command(stage), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                cwd=tmp, env={**env, "HOME": tmp, "TMPDIR": tmp}, start_new_session=True)
        return Sandboxed(proc, None, None)
    slot = _take_slot()
    try:
        cg = Cgroup(f"autograder-{os.getpid()}-{slot}", memory_bytes, max_tasks)
    except BaseException:
        _free_slot(slot)
        raise
    argv = ["/bin/sh", "-c", JOIN_CGROUPS, "sh"] + bwrap_args(stage, tmp_bytes, UID_BASE + slot, hide, env) + command(STAGE_MOUNT)
    try:
        proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                env={"PATH": "/usr/bin:/bin", "AG_CGROUP_PROCS": " ".join(cg.procs)},
                                start_new_session=True)
    except BaseException:
        cg.remove()
        _free_slot(slot)
        raise
    return Sandboxed(proc, cg, slot)


def _start_uid(command, stage: str, memory_bytes: int, max_tasks: int, env: dict[str, str]) -> Sandboxed:
    import tempfile
    slot = _take_slot()
    uid = UID_BASE + slot
    _kill_uid(uid)              # left by a grader that died while it held this slot
    _remove_owned(uid)
    work = tempfile.mkdtemp(prefix="autograder-work-")
    os.chown(work, uid, uid)
    try:
        cg = Cgroup(f"autograder-{os.getpid()}-{slot}", memory_bytes, max_tasks) if _cgroups_ok() else None
    except OSError:
        cg = None
    argv = ["/bin/sh", "-c", JOIN_CGROUPS, "sh", "setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups",
            "--inh-caps=-all", "--bounding-set=-all", "--no-new-privs", "--"] + command(stage)
    proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=work,
                            env={**env, "HOME": work, "TMPDIR": work,
                                 "AG_CGROUP_PROCS": " ".join(cg.procs) if cg else ""},
                            start_new_session=True)
    return Sandboxed(proc, cg, slot, uid, work)


def _cgroups_ok() -> bool:
    return {"memory", "pids"} <= set(_cgroup_parents())


def uid_problem() -> str | None:
    """What keeps this machine from the uid mode (``None``: nothing)."""
    if not sys.platform.startswith("linux"):
        return f"the uid mode needs Linux; this is {sys.platform}"
    if os.geteuid() != 0:
        return "the uid mode must be started as root (it runs learner code under a uid of its own)"
    if shutil.which("setpriv") is None:
        return "`setpriv` is not installed (Debian/Ubuntu: apt-get install util-linux)"
    return None


def problem_for(mode: str) -> str | None:
    """What keeps this machine from isolation ``mode`` (``None``: nothing)."""
    return problem() if mode == "namespaces" else uid_problem() if mode == "uid" else None


@lru_cache(maxsize=None)
def problem() -> str | None:
    """What keeps this machine from isolating learner code (``None``: nothing)."""
    if not sys.platform.startswith("linux"):
        return f"the sandbox needs Linux (namespaces and cgroups); this is {sys.platform}"
    if os.geteuid() != 0:
        return ("the sandbox must be started as root (it runs learner code under a uid of its own and "
                "sets cgroup limits): run the grader as root, e.g. in a container or with sudo")
    for tool, pkg in (("bwrap", "bubblewrap"), ("setpriv", "util-linux")):
        if shutil.which(tool) is None:
            return f"`{tool}` is not installed (Debian/Ubuntu: apt-get install {pkg})"
    if not _cgroups_ok():
        return "no writable memory and pids cgroups for this process (needed to limit memory, tmpfs and processes)"
    stage = Path(__file__).resolve().parent
    try:
        sb = start(lambda _: ["/bin/true"], str(stage), 64 * 2**20, 2**20, 8, {}, [])
        rc = sb.proc.wait(30)
        sb.close()
    except (OSError, subprocess.SubprocessError) as exc:
        return f"bubblewrap could not start a sandbox ({exc})"
    if rc != 0:
        r = subprocess.run(["bwrap", "--unshare-pid", "--unshare-net", "--ro-bind", "/", "/", "/bin/true"],
                           capture_output=True, text=True)
        return ("bubblewrap could not start a sandbox here (namespaces unavailable?): "
                + (r.stderr.strip()[:300] or f"exit code {rc}"))
    return None
