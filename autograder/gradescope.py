"""A Gradescope autograder package: every submission graded in a container of its own.

    python -m autograder gradescope build [--out autograder.zip] [--config grading.json]
    python -m autograder gradescope run [--root /autograder]      # what run_autograder calls

The zip follows Gradescope's autograder layout: ``setup.sh`` and ``run_autograder`` at its top
(unpacked to ``/autograder/source``), the course under ``course/`` and the instructor's
``grading.json`` (the hidden seed). ``setup.sh`` installs Python, bubblewrap and the course into
``/autograder/venv``; ``run_autograder`` grades ``/autograder/submission/*.ipynb`` into
``/autograder/results/results.json`` with the same cases, limits and feedback as a local batch.

The container holds the hidden seed and the case generators, so learner code must not read
them there either: before grading, the course, its config and the results folder are made
readable by root only, and learner code runs in the full sandbox where the container allows
namespaces, else (Gradescope's usual case) under a uid of its own without capabilities
(:mod:`autograder.sandbox`, mode ``"uid"``), and every public run comes before any hidden one.
"""
from __future__ import annotations

import json
import os
import stat
import sys
import zipfile
from pathlib import Path

from .config import CHAPTERS, ROOT

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder's image.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
VENV="${AUTOGRADER_VENV:-/autograder/venv}"
if [ -z "${AUTOGRADER_SKIP_APT:-}" ] && command -v apt-get >/dev/null 2>&1; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3 python3-venv python3-pip bubblewrap util-linux >/dev/null
fi
python3 -m venv "$VENV"
# grading needs numpy and mpmath only (not JupyterLab and the other course dependencies)
"$VENV/bin/pip" install -q "numpy>=1.24" "mpmath>=1.3"
"$VENV/bin/pip" install -q --no-deps -e "$HERE/course"
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for every submission, in a fresh container.
ROOT="${AUTOGRADER_ROOT:-/autograder}"
exec "${AUTOGRADER_VENV:-$ROOT/venv}/bin/python" -m autograder gradescope run --root "$ROOT"
"""

COURSE_FILES = ["pyproject.toml", "README.md", "autograder/*.py", "solutions/*.py", "solutions/py.typed",
                "assets/cases/*.json", "assets/reference/*.png", "assets/scenes/*.json", "chapters/*/*.ipynb"]


def build(out: str | Path, hidden_seed: int | None) -> Path:
    """Write the autograder zip; ``hidden_seed`` goes into its ``grading.json``."""
    if hidden_seed is None:
        raise ValueError("a Gradescope package needs the hidden seed (AUTOGRADER_HIDDEN_SEED or --config)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, text in (("setup.sh", SETUP_SH), ("run_autograder", RUN_AUTOGRADER)):
            info = zipfile.ZipInfo(name)
            info.external_attr = (stat.S_IFREG | 0o755) << 16
            z.writestr(info, text)
        z.writestr("grading.json", json.dumps({"hidden_seed": int(hidden_seed)}))
        for pattern in COURSE_FILES:
            for f in sorted(ROOT.glob(pattern)):
                z.write(f, "course/" + f.relative_to(ROOT).as_posix())
    os.replace(tmp, out)
    return out


def _submission(folder: Path) -> Path | None:
    """The notebook to grade: one named after a chapter if there is one, else the first notebook
    (then the first .py file); never a symbolic link."""
    found = sorted(p for p in folder.rglob("*") if p.suffix in (".ipynb", ".py") and not p.is_symlink()
                   and ".ipynb_checkpoints" not in p.parts and p.is_file())
    nbs = [p for p in found if p.suffix == ".ipynb"] or found
    named = [p for p in nbs if any(p.name.startswith(ch[:3]) for ch in CHAPTERS)]
    return (named or nbs or [None])[0]


def _isolation() -> str:
    from . import sandbox
    want = os.environ.get("AUTOGRADER_ISOLATION")
    if want:
        return want
    return "namespaces" if sandbox.problem() is None else "uid"


def run(root: str | Path) -> dict:
    """Grade the submission under ``root`` (Gradescope's ``/autograder``) into ``results/results.json``."""
    from . import sandbox
    from .grade import atomic_write, grade_submission, results_json
    root = Path(root)
    results = root / "results"
    results.mkdir(parents=True, exist_ok=True)
    seed = json.loads((root / "source" / "grading.json").read_text()).get("hidden_seed")
    for p in [root / "source", results, *sandbox.installed_copies()]:
        os.chmod(p, 0o700)   # the seed, the case generators and answers: root only
    mode = _isolation()
    problem = sandbox.problem_for(mode)
    sub = _submission(root / "submission")
    if problem:
        res = {"score": 0.0, "output": f"the autograder cannot isolate learner code in this container: {problem}",
               "tests": []}
    elif sub is None:
        res = {"score": 0.0, "output": "no notebook (.ipynb) was found in your submission: upload your "
                                       "chapter notebook, e.g. 02_spheres.ipynb", "tests": []}
    else:
        try:
            res = results_json(grade_submission(sub, None, seed, isolate=mode))
        except Exception as exc:  # noqa: BLE001 - a submission we cannot read still gets an answer
            res = {"score": 0.0, "tests": [],
                   "output": f"{sub.name} could not be graded: {type(exc).__name__}: {str(exc)[:300]}"}
    res.setdefault("visibility", "visible")
    res.setdefault("stdout_visibility", "hidden")
    atomic_write(results / "results.json", json.dumps(res, indent=1))
    return res


def main(argv: list[str]) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m autograder gradescope")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="write autograder.zip for Gradescope")
    b.add_argument("--out", default="autograder.zip")
    b.add_argument("--config", default=None, help='JSON file with {"hidden_seed": N}')
    r = sub.add_parser("run", help="grade /autograder/submission (what run_autograder calls)")
    r.add_argument("--root", default=os.environ.get("AUTOGRADER_ROOT", "/autograder"))
    a = p.parse_args(argv)
    if a.cmd == "build":
        seed = None
        if a.config:
            seed = json.loads(Path(a.config).read_text()).get("hidden_seed")
        if seed is None and os.environ.get("AUTOGRADER_HIDDEN_SEED"):
            seed = int(os.environ["AUTOGRADER_HIDDEN_SEED"])
        try:
            print(build(a.out, seed))
        except ValueError as exc:
            print(exc, file=sys.stderr)
            return 2
        return 0
    res = run(a.root)
    print(f"{res.get('score', 0)} points; results in {Path(a.root) / 'results' / 'results.json'}")
    return 0
