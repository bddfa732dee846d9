"""Build a learner release for a graded class: the course without the reference code of the
graded chapters' exercises.

    python -m tools.release --graded 01,02,03 --out DIR

``DIR`` (new, or empty) is made from ``chapters/sources``, ``solutions``, ``autograder`` and
``assets`` of this checkout, never edited by hand:

- ``chapters/NN_name/NN_name.ipynb``: built by :func:`tools.notebooks.build_notebook` with the
  release's course texts and no stored outputs; ``chapters/.jupyter``: the JupyterLab settings.
- ``solutions/``: the library; every exercise of a graded chapter keeps its signature and
  docstring, and its body calls :func:`solutions.written.own` (the learner's function once it
  passes its self-check, else :class:`solutions.written.NotWritten`).
- ``autograder/``: the modules the notebooks import and what those import, nothing else (no case
  generator, ground truth, hidden seed, grader or sandbox: :data:`NEVER`; nor, for a graded
  chapter, a module holding a working answer of it: :data:`ANSWERS`).
- ``assets/cases/*.json`` (public cases; with chapter 03 graded also ``pair_hits.json``, see
  :func:`pair_hits`), ``assets/scenes/``, the reference images the notebooks compare with;
  ``README.md`` and ``pyproject.toml`` for the learner.

The build ends with :func:`find_reference_code` over the whole folder and fails if any graded
exercise's body is found.
"""
from __future__ import annotations

import argparse
import ast
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np

from autograder.config import CHAPTERS, EXERCISES, chapter_key
from tools import notebooks as nbt

ROOT = nbt.ROOT
# grader modules a release never contains; a release module may import them only inside a
# function that copes with their absence (autograder.compare's traversal-cost check)
NEVER = frozenset({"cases", "truth", "grade", "sandbox", "session", "worker", "wire", "gradescope", "__main__"})
TEXT_SUFFIXES = (".py", ".ipynb", ".json", ".md", ".toml", ".typed")
# autograder modules that hold a working answer of a chapter's exercises, left out when it is
# graded: pairs (the trusted float64 Moller-Trumbore of the traversal cases) for chapter 03; the
# release then has its hits on the public cases instead (autograder.runcase.PAIR_HITS)
ANSWERS = {"pairs": "03_triangles"}


class ReleaseError(ValueError):
    """A release cannot be built as asked; the message says why."""


def parse_graded(text: str) -> tuple[str, ...]:
    """``"01,02,3"`` -> ``("01_rays", "02_spheres", "03_triangles")``, in course order."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise ReleaseError("--graded needs at least one chapter, e.g. --graded 01,02,03")
    found = set()
    for p in parts:
        try:
            found.add(chapter_key(p))
        except ValueError as exc:
            raise ReleaseError(f"--graded: {exc}") from None
    return tuple(ch for ch in CHAPTERS if ch in found)


def graded_exercises(graded: tuple[str, ...]) -> list[str]:
    return [n for n, e in EXERCISES.items() if e.chapter in graded]


# --- solutions ------------------------------------------------------------------------------

def _forward(node: ast.FunctionDef) -> str:
    """The call passing a function's parameters on, as its signature takes them."""
    a = node.args
    call = [x.arg for x in a.posonlyargs + a.args]
    call += [f"*{a.vararg.arg}"] if a.vararg else []
    call += [f"{x.arg}={x.arg}" for x in a.kwonlyargs]
    call += [f"**{a.kwarg.arg}"] if a.kwarg else []
    return ", ".join(call)


def stub_module(path: Path, names: list[str]) -> str:
    """The text of ``solutions/<module>.py`` with the functions ``names`` made stubs calling
    :func:`solutions.written.own`."""
    module = path.stem
    lines = path.read_text(encoding="utf-8").splitlines()
    nodes = [n for n in ast.parse("\n".join(lines)).body if isinstance(n, ast.FunctionDef) and n.name in names]
    if sorted(n.name for n in nodes) != sorted(names):
        raise ReleaseError(f"solutions/{module}.py: no top-level function {sorted(set(names) - {n.name for n in nodes})}")
    for node in sorted(nodes, key=lambda n: -n.lineno):
        start = (node.decorator_list[0].lineno if node.decorator_list else node.lineno) - 1
        if nbt.solution_source(module, node.name) != "\n".join(lines[start:node.end_lineno]):
            raise ReleaseError(f"solutions.{module} is imported from {sys.modules['solutions'].__file__}, "
                               f"not from {ROOT}: run from the checkout (PYTHONPATH={ROOT})")
        body = ["from .written import own   # an exercise of a graded chapter: the learner writes it",
                f"return own({node.name!r}, {EXERCISES[node.name].chapter!r})({_forward(node)})"]
        lines[start:node.end_lineno] = nbt.stub_source(module, node.name, body).splitlines()
    return "\n".join(lines) + "\n"


ANSWER_START = re.compile(r"^(\s*)# answer (\w+): (.+)$")
ANSWER_END = re.compile(r"^\s*# end answer$")


def strip_answers(text: str, graded: tuple[str, ...], where: str) -> str:
    """Library code that works out a graded chapter's answer in its own way (a fast pre-test
    that is an exercise's formula) sits between ``# answer CHAPTER: REPLACEMENT`` and
    ``# end answer``: where CHAPTER is graded the region becomes REPLACEMENT (at the marker's
    indentation), elsewhere only the two marker lines go."""
    out, region = [], None
    for k, line in enumerate(text.splitlines(), 1):
        start = ANSWER_START.match(line)
        if start:
            if region is not None:
                raise ReleaseError(f"{where}:{k}: an answer region inside another")
            indent, chapter, replacement = start.groups()
            if chapter not in CHAPTERS:
                raise ReleaseError(f"{where}:{k}: unknown chapter {chapter!r} in an answer region")
            region = chapter
            if chapter in graded:
                out.append(indent + replacement)
            continue
        if ANSWER_END.match(line):
            if region is None:
                raise ReleaseError(f"{where}:{k}: '# end answer' without its start")
            region = None
            continue
        if region is None or region not in graded:
            out.append(line)
    if region is not None:
        raise ReleaseError(f"{where}: an answer region is not closed")
    return "\n".join(out) + "\n"


def release_solutions(out: Path, graded: tuple[str, ...]) -> None:
    src = ROOT / "solutions"
    (out / "solutions").mkdir(parents=True)
    by_module: dict[str, list[str]] = {}
    for name in graded_exercises(graded):
        by_module.setdefault(EXERCISES[name].module, []).append(name)
    for path in sorted(src.glob("*.py")) + [src / "py.typed"]:
        text = stub_module(path, by_module[path.stem]) if path.stem in by_module else path.read_text(encoding="utf-8")
        text = strip_answers(text, graded, f"solutions/{path.name}")
        if path.name == "written.py":
            text, n = re.subn(r"^GRADED: tuple\[str, \.\.\.\] = \(\)", f"GRADED: tuple[str, ...] = {graded!r}",
                              text, flags=re.M)
            if n != 1:
                raise ReleaseError("solutions/written.py: no line `GRADED: tuple[str, ...] = ()` to set")
        (out / "solutions" / path.name).write_text(text, encoding="utf-8")


# --- autograder: what the notebooks import --------------------------------------------------

def _autograder_imports(text: str) -> tuple[set[str], set[str]]:
    """``autograder`` modules imported by ``text`` (package-relative or absolute): at module
    level, and inside functions."""
    top: set[str] = set()
    lazy: set[str] = set()

    def names(node) -> set[str]:
        if isinstance(node, ast.Import):
            return {a.name.split(".")[1] for a in node.names if a.name.startswith("autograder.")}
        mod = node.module or ""
        if node.level == 1:                                   # from . import x, from .x import y
            return {mod.split(".")[0]} if mod else {a.name for a in node.names}
        if node.level == 0 and mod == "autograder":
            return {a.name for a in node.names}
        return {mod.split(".")[1]} if node.level == 0 and mod.startswith("autograder.") else set()

    def visit(node, inside: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                (lazy if inside else top).update(names(child))
            visit(child, inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))
    visit(ast.parse(text), False)
    return top, lazy


def notebook_autograder_modules(leave_out: frozenset[str] = frozenset()) -> list[str]:
    """The ``autograder`` modules the notebooks need: those their code imports, and the modules
    those import (at any depth; a lazy import of a :data:`NEVER` module, or of one in
    ``leave_out``, is left out)."""
    todo = set()
    for src in nbt.sources():
        for cell in nbt.parse_source(src):
            if cell.kind in ("code", "setup"):
                top, lazy = _autograder_imports("\n".join(cell.lines))
                todo |= top | lazy
    done: set[str] = set()
    while todo:
        m = todo.pop()
        if m in NEVER:
            raise ReleaseError(f"the notebooks need autograder.{m}, which a release never contains")
        done.add(m)
        top, lazy = _autograder_imports((ROOT / "autograder" / f"{m}.py").read_text(encoding="utf-8"))
        bad = top & NEVER
        if bad:
            raise ReleaseError(f"autograder/{m}.py imports autograder.{min(bad)}, which a release never contains")
        if top & leave_out:
            raise ReleaseError(f"autograder/{m}.py imports autograder.{min(top & leave_out)} at module level, "
                               "which this release leaves out")
        todo |= (top | (lazy - NEVER - leave_out)) - done
    return sorted(done)


INIT = '''"""autograder, as a learner release has it: the self-checks of the notebooks and what they use.

The grader itself, its case generators, ground truth and hidden cases are not part of a release.
"""
'''


def pair_hits() -> dict:
    """Every hit of the trusted pair intersector on the triangles and rays of the public cases:
    ``{pair_key: [[ray, triangle, t, u, v], ...]}``."""
    from autograder import public, runcase
    from autograder.pairs import triangles_hit_np

    hits = {}
    for name in EXERCISES:
        for case in public.public_cases(name):
            for a in case["args"]:
                if isinstance(a, dict) and "__tri_intersector__" in a:
                    t = a["__tri_intersector__"]
                    v0, v1, v2, o, d = (np.asarray(x, np.float64) for x in
                                        (t["v0"], t["v1"], t["v2"], case["args"][1], case["args"][2]))
                    r, p = (x.ravel() for x in np.meshgrid(np.arange(len(o)), np.arange(len(v0)), indexing="ij"))
                    tt, uu, vv = triangles_hit_np(o[r], d[r], v0[p], v1[p], v2[p])
                    k = np.flatnonzero(np.isfinite(tt))
                    hits[runcase.pair_key(v0, v1, v2, o, d)] = [
                        [int(r[i]), int(p[i]), float(tt[i]), float(uu[i]), float(vv[i])] for i in k]
    return dict(sorted(hits.items()))


def release_autograder(out: Path, graded: tuple[str, ...]) -> list[str]:
    (out / "autograder").mkdir(parents=True)
    (out / "autograder" / "__init__.py").write_text(INIT, encoding="utf-8")
    leave_out = frozenset(m for m, ch in ANSWERS.items() if ch in graded)
    modules = notebook_autograder_modules(leave_out)
    for m in modules:
        shutil.copyfile(ROOT / "autograder" / f"{m}.py", out / "autograder" / f"{m}.py")
    if "pairs" in leave_out:
        from autograder.runcase import PAIR_HITS
        (out / "assets" / "cases" / PAIR_HITS.name).write_text(json.dumps(pair_hits()) + "\n", encoding="utf-8")
    return modules


# --- assets, notebooks, README --------------------------------------------------------------

def release_assets(out: Path) -> None:
    cases = out / "assets" / "cases"
    cases.mkdir(parents=True)
    for path in sorted((ROOT / "assets" / "cases").glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        hidden = [c.get("name") for ex in data["exercises"].values() for c in ex if c.get("public") is not True]
        if hidden:
            raise ReleaseError(f"{path.relative_to(ROOT)} holds cases that are not public: {hidden[:3]}")
        shutil.copyfile(path, cases / path.name)
    shutil.copytree(ROOT / "assets" / "scenes", out / "assets" / "scenes")
    wanted = set()
    for src in nbt.sources():
        wanted |= set(re.findall(r"([\w.-]+\.png)\b", src.read_text(encoding="utf-8")))
    (out / "assets" / "reference").mkdir()
    for name in sorted(wanted):
        if (ROOT / "assets" / "reference" / name).exists():
            shutil.copyfile(ROOT / "assets" / "reference" / name, out / "assets" / "reference" / name)


def release_notebooks(out: Path, graded: tuple[str, ...]) -> None:
    for src in nbt.sources():
        path = nbt.notebook_path(src, out / "chapters")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(nbt.dumps(nbt.build_notebook(src, release=graded)), encoding="utf-8")
    shutil.copytree(ROOT / "chapters" / ".jupyter", out / "chapters" / ".jupyter")


README = """# Ray tracing from scratch, in numpy: your course

Six Jupyter notebooks take you from a camera and its rays to spheres, triangle meshes, Phong
shading, mirrors and glass, and a bounding volume hierarchy. Graded in your class: {graded}.

## Start

```bash
python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/jupyter lab {lab}
```

Open `01_rays/01_rays.ipynb`; chapter 01 starts with *How this course works*. Write each exercise
in the cell that starts `# EXERCISE: name`; the `# SELF-CHECK` cell after it runs the exercise's
public cases (`assets/cases/`). This copy of the course has no reference code for the exercises
of the graded chapters: until yours passes its self-check, every cell that needs it prints one
line (`⏭ ... is not written yet`) and skips the rest. Later chapters use your own functions of
earlier chapters, from their notebooks as you last saved them, once they pass their self-checks.

`solutions/` is the course's library (rendering, scenes, meshes, images, and the reference
exercises of the chapters that are not graded); `autograder/` holds the self-checks. Hand in the
notebook files the way your course asks.
"""


def release_readme(out: Path, graded: tuple[str, ...]) -> None:
    (out / "README.md").write_text(README.format(graded=", ".join(f"`{g}`" for g in graded),
                                                 lab=" ".join(nbt.COURSE_LAB_ARGS)), encoding="utf-8")
    (out / "pyproject.toml").write_text(learner_pyproject((ROOT / "pyproject.toml").read_text(encoding="utf-8")),
                                        encoding="utf-8")


def learner_pyproject(text: str) -> str:
    """The course's ``pyproject.toml`` without the sections only its developers use (extras and
    pytest's settings)."""
    sections = re.split(r"(?m)^(?=\[)", text)
    keep = [s for s in sections if not s.startswith(("[project.optional-dependencies]", "[tool.pytest"))]
    return "".join(keep).rstrip("\n") + "\n"


# --- the check: no graded body anywhere -----------------------------------------------------

def _normal_lines(text: str) -> list[str]:
    """Lines stripped, without blank and comment-only lines."""
    return [s for s in (line.strip() for line in text.splitlines()) if s and not s.startswith("#")]


def body_of(name: str) -> tuple[list[str], str]:
    """Exercise ``name``'s reference body in the course: its normalised lines after the
    docstring, and the ``ast.dump`` of those statements."""
    ex = EXERCISES[name]
    node = ast.parse(nbt.solution_source(ex.module, name)).body[0]
    stmts = node.body[1:]              # after the docstring (every exercise has one)
    text = "\n".join(ast.get_source_segment(nbt.solution_source(ex.module, name), s) for s in stmts)
    return _normal_lines(text), ast.dump(ast.Module(stmts, []))


def _texts(folder: Path):
    """``(file, text)`` of every file of ``folder``: a notebook as its cells' sources and outputs."""
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        raw = path.read_bytes()
        text = raw.decode("utf-8", errors="replace")
        if path.suffix == ".ipynb":
            nb = json.loads(text)
            parts = []
            for c in nb.get("cells", []):
                parts.append("".join(c.get("source", "")))
                for o in c.get("outputs", []):
                    parts.append("".join(o.get("text", "")) + json.dumps(o.get("data", {})))
            text = "\n".join(parts)
        yield path, text


# a line that only checks inputs (`o, d = as_vectors("origins", origins), ...`): the signature's
# contract, shared by many functions; two of them in a row say nothing of an answer
_INPUT_CHECK = re.compile(r"^[\w, ]+ = (np\.clip\()?as_(vectors|directions|scalars|limit)\(")


def find_reference_code(folder: Path, names: list[str]) -> list[str]:
    """Where in ``folder`` the body of an exercise in ``names`` appears: two consecutive
    normalised lines of its reference body (not both input checks), or a function (or notebook
    cell's function) whose statements have the same ``ast.dump``. Empty if nowhere."""
    bodies = {n: body_of(n) for n in names}
    found = []
    for path, text in _texts(folder):
        lines = _normal_lines(text)
        pairs = set(zip(lines, lines[1:]))
        dumps = set()
        for code in ([text] if path.suffix == ".py" else re.split(r"\n(?=# EXERCISE:)", text)
                     if path.suffix == ".ipynb" else []):
            try:
                tree = ast.parse(code)
            except SyntaxError:
                continue
            dumps |= {ast.dump(ast.Module(f.body[1:] if ast.get_docstring(f) else f.body, []))
                      for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))}
        for name, (body, dump) in bodies.items():
            hit = next((p for p in zip(body, body[1:]) if p in pairs
                        and not all(_INPUT_CHECK.match(x) for x in p)), None)
            if hit:
                found.append(f"{path.relative_to(folder)}: lines of {name}: {hit[0]!r} / {hit[1]!r}")
            elif dump in dumps:
                found.append(f"{path.relative_to(folder)}: a function with the body of {name}")
    return found


# --- the command ----------------------------------------------------------------------------

def build(out: str | Path, graded: tuple[str, ...]) -> Path:
    """Write the release of ``graded`` chapters into ``out`` (new or empty); returns it."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ReleaseError(f"{out} exists and is not an empty folder: give a new one")
    where = out.resolve()
    if (where == ROOT or ROOT in where.parents) and not (ROOT / "build") in [where, *where.parents]:
        raise ReleaseError(f"{out} is inside the course checkout: give a folder outside it (or under build/)")
    out.mkdir(parents=True, exist_ok=True)
    release_solutions(out, graded)
    release_assets(out)
    release_autograder(out, graded)
    release_notebooks(out, graded)
    release_readme(out, graded)
    odd = [str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and
           not (p.suffix in TEXT_SUFFIXES or p.suffix == ".png")]
    leaks = find_reference_code(out, graded_exercises(graded))
    if odd or leaks:
        raise ReleaseError("the release is not answer-free: " + "; ".join(odd + leaks))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.release", description=__doc__.split("\n\n")[0])
    ap.add_argument("--graded", required=True, metavar="NN,NN",
                    help=f"chapters graded in the class, e.g. 01,02,03 (of {', '.join(CHAPTERS)})")
    ap.add_argument("--out", required=True, type=Path, metavar="DIR", help="a new (or empty) folder for the release")
    args = ap.parse_args(argv)
    try:
        graded = parse_graded(args.graded)
        out = build(args.out, graded)
    except ReleaseError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    n = len(graded_exercises(graded))
    print(f"{out}: learner release, graded {', '.join(graded)} ({n} exercises without reference code)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
