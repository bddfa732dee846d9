"""Build the chapter notebooks from their sources.

Usage (from the project root)::

    python -m tools.notebooks build [NAME ...]     # chapters/sources/NN_name.py -> chapters/NN_name/NN_name.ipynb
    python -m tools.notebooks solve OUTDIR [NAME ...]  # solved copies: OUTDIR/NN_name/NN_name.ipynb
    python -m tools.notebooks check [NAME ...]     # exit 1 if a committed notebook differs from a fresh build
    python -m tools.notebooks run NAME [--solved]  # execute once, print the time of every cell
    python -m tools.notebooks fill [NAME ...]      # run as shipped, write checked outputs into the source
    python -m tools.notebooks fill --check [NAME ...]  # run as shipped, exit 1 if a stored output is stale

``NAME`` is a chapter name (``02_spheres``) or its number (``02``); none means every source.

Source format
=============

A source is a jupytext-style "percent" Python file, ``chapters/sources/NN_name.py``. Lines
before the first cell marker may only be comments or blank (a file header; dropped). Every
cell starts with a marker line:

``# %% [markdown]``
    A markdown cell. Each line is ``# text`` (the ``# `` prefix is stripped; a bare ``#``
    is an empty line). A line that is not a comment is an error.
``# %%``
    A code cell, emitted verbatim (leading and trailing blank lines dropped).
``# %% tags=["a", "b"]``
    Any marker may end with ``tags=[...]`` (a JSON list of strings): cell tags.
``# %% [setup]``
    The setup cell (first code cell of a notebook): the builder writes the exercise prelude
    (:func:`prelude`: numpy, ``dot norm normalize cross``, ``as_vectors as_directions
    as_scalars``, which every exercise may use, then only those of the dataclasses
    ``Camera BVH TraversalStats`` and the type names ``NDArray Array PairIntersector`` that
    the chapter's code or its exercises' signatures use) and then the cell's own lines.
``# %% [exercise] module.function``
    An exercise, e.g. ``# %% [exercise] sphere.intersect_sphere``. Emitted as a code cell with
    tag ``exercise`` whose first line is ``# EXERCISE: function``. As shipped, the rest is the
    signature and docstring of ``solutions.module.function`` (decorators included) followed by
    ``raise NotImplementedError("Exercise: write function ...")``; if the source cell has body
    lines, they replace the ``raise`` as a starter (indent them as function body; if they are
    not indented at all the builder indents them). Solved (``solve``), the rest is
    ``inspect.getsource`` of the solution. The signature and docstring therefore always come
    from ``solutions``: one source of truth.
``# %% [howto]``, ``# %% [reminder]``
    A markdown cell with no lines of its own: the builder writes how the course works
    (:data:`HOWTO`, chapter 01) or the short reminder of it (:data:`REMINDER`, the other
    chapters), both with the grading rules (:data:`GRADING`) and the chapter's file name.
``# %% [output]``
    The expected standard output of the code cell just before it. Lines as in markdown
    (``# `` stripped). The builder gives that cell the tag ``nbval-check-output`` (nbval's
    cell tag for "compare this cell's output"; a source may also write it in the cell's
    ``tags=[...]``, so that ``fill`` adds the block) and stores the text as the cell's output
    (with an execution count, so nbval treats it as run), and ``pytest --nbval-lax`` compares
    it with what the cell prints (after ``tests/nbval_sanitize.cfg``). nbval's comment markers
    (``# NBVAL_CHECK_OUTPUT`` and the like) are refused: the learner would see them; use the
    tags (``nbval-check-output``, ``nbval-ignore-output``, ``nbval-skip``). No other cell ships
    with an output: built notebooks are a pure function of the source and ``solutions``, and
    need no execution to build.

A code cell whose first line starts with ``# SELF-CHECK`` gets the tag ``selfcheck``; a cell
tagged ``selfcheck`` must start with that line. Self-checks call
``autograder.selfcheck.check("function", function)``.

Cell ids are derived from the notebook name and the cell's position, so a build is
byte-for-byte reproducible.

Expected outputs: ``fill``
==========================

``fill`` builds a chapter, executes the notebook *as shipped* (exercise stubs, so the
self-checks fall back to ``solutions``; :func:`execute`, the same machinery as ``run``), and
for every code cell tagged ``nbval-check-output`` replaces the ``# %% [output]`` block
after it in the source (adding one if missing) with what the cell printed to stdout; then it
rebuilds the notebook. A block whose text differs only in what ``tests/nbval_sanitize.cfg``
masks (timings, addresses) is left alone, so re-filling does not churn the sources. It warns
(on stderr, exit status 1) about a checked cell that writes to stderr, raises, shows anything
besides stdout, or prints something an ``[output]`` block cannot hold (nothing, no final
newline, leading or trailing blank lines); nbval would fail on those, so their blocks are not
touched. Review the diff of ``chapters/sources`` before committing: ``fill`` records what the
code does now, right or wrong.

``fill --check`` runs the same way and writes nothing: it prints a diff for every checked cell
whose stored output (sanitized) differs from the run, and exits 1. It is a quick check of one
chapter; the test of record is nbval (``pytest chapters``), which compares the stored outputs
of both the shipped notebooks and the solved copies.
"""
from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import json
import re
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ROOT / "chapters" / "sources"
CHAPTERS = ROOT / "chapters"

PRELUDE = """\
from __future__ import annotations

import numpy as np
# What your exercises may use besides numpy: the course's vector helpers and input checks.
from solutions.vec import dot, norm, normalize, cross
from solutions.validate import as_vectors, as_directions, as_scalars"""

# Names a chapter may need besides PRELUDE: (name, the line that defines it), in order. Each
# is written into the setup cell only if the chapter's code or its exercises use it.
OPTIONAL_NAMES = (
    ("NDArray", "from numpy.typing import NDArray"),
    ("Camera", "from solutions.camera import Camera"),
    ("BVH", "from solutions.bvh import BVH"),
    ("TraversalStats", "from solutions.bvh import TraversalStats"),
    ("PairIntersector", "from solutions.bvh import PairIntersector"),
    ("Array", "Array = NDArray[np.floating]   # the signatures' name for a float array of any shape"),
)
CHECK_TAG = "nbval-check-output"
# The README's course command after `jupyter lab`: the course's JupyterLab settings (no news
# prompt, kernels start by themselves), and the chapters' folder as JupyterLab's home.
COURSE_LAB_ARGS = ("--LabApp.app_settings_dir=chapters/.jupyter/lab/settings", "chapters/")
_NBVAL_COMMENT = re.compile(r"^\s*#\s*(NBVAL_[A-Z_]+|PYTEST_VALIDATE_IGNORE_OUTPUT)\s*$")

KINDS = ("code", "markdown", "setup", "exercise", "output", "howto", "reminder")

# How the grader treats a notebook: said in every chapter, in these words (see autograder/).
GRADING = (
    "When your notebook is graded, the grader runs your exercise cells and every code cell you "
    "added or changed, top to bottom (not the course's own unchanged cells and not the self-check "
    "cells), each in a sandbox; a cell that fails is reported by name. It then calls each exercise "
    "function on the public cases (the ones the self-checks use, which you can see) and on hidden "
    "cases (other inputs of the same kinds, which you cannot see); each exercise's points are "
    "split half and half between public and hidden cases, with partial credit per case. When an "
    "exercise calls another exercise (e.g. `nearest_sphere` calling `intersect_sphere`), it is "
    "graded with the course's version of the other, so one mistake costs one exercise. Finally it "
    "renders the chapter's image with your functions and compares it with the reference.")

HOWTO = """\
## How this course works

**Where you write.** Every exercise is a code cell whose first line is `# EXERCISE: name`. It
holds the function's signature and docstring (the task), then
`raise NotImplementedError(...)`: replace that line with your code, keep the first line and the
function's name, and run the cell (Shift+Enter). Your code may use numpy and the helpers that
the first code cell imports (`dot`, `norm`, `normalize`, `cross`, `as_vectors`,
`as_directions`, `as_scalars`); helpers of your own go in cells of your own, above the exercise
that calls them.

**The self-check.** The cell after an exercise starts with `# SELF-CHECK`. It calls your
function on that exercise's *public cases* (fixed inputs with known answers, shipped with the
course in `assets/cases/`) and prints ✓, or each failing case with what was expected and a hint.
{fallback}

**When to re-run.** A cell uses the functions as they were when it ran. After you change an
exercise, run it, its self-check and every cell below it again (menu *Run ▸ Run Selected Cell
and All Below*); *Run ▸ Run All Cells* starts over from the top.

**How it is graded.** {grading}

**Handing in.** Save the notebook (Ctrl+S) and hand in the notebook file itself, `{name}.ipynb`
(in JupyterLab's file browser: `{name}/{name}.ipynb`), the way your course collects work. Its
outputs do not matter: the grader runs the code."""

REMINDER = """\
**How this notebook works** (in full: chapter 01, *How this course works*). Write each exercise in
the cell that starts `# EXERCISE: name`, replacing `raise NotImplementedError(...)`; the
`# SELF-CHECK` cell after it runs the public cases, and {fallback}
After a change, re-run that cell, its self-check and the cells below. Hand in this file,
`{name}.ipynb`.

**How it is graded.** {grading}"""


# What happens while an exercise fails or is not written: (howto, reminder) wording, in the
# course, and in a learner release (no reference of the graded chapters, solutions.written).
FALLBACK = {
    "course": ("While your function fails, or is not written yet, the self-check says so and hands the rest of\n"
               "the chapter the course's reference version (from `solutions`) instead, so every cell still\n"
               "runs: **the pictures and numbers after a failing self-check are the reference's, not yours.**",
               "while your function fails or is not\nwritten it hands the chapter the reference version, "
               "so the pictures after it are not yours."),
    "graded": ("While your function fails, or is not written yet, the self-check says so, and every cell that\n"
               "needs it prints one line (`⏭ … is not written yet`) and skips the rest: this release of the\n"
               "course has no reference version of the exercises you are graded on. Once it passes, the cells\n"
               "below use yours, and so do later chapters (from this notebook as you last saved it).",
               "while your function fails or is not\nwritten every cell that needs it says so in one line "
               "and skips the rest (no reference\nversion of graded exercises comes with this release)."),
    "other": ("\nA cell that needs an exercise of a graded chapter that you have not written there yet\n"
              "(and saved) says so in one line and skips the rest.",) * 2,
}


def course_text(kind: str, name: str, release: tuple[str, ...] | None = None) -> str:
    """The markdown of a ``[howto]`` or ``[reminder]`` cell for chapter ``name``; ``release``:
    the graded chapters of a learner release."""
    k = 0 if kind == "howto" else 1
    if release is None:
        fallback = FALLBACK["course"][k]
    elif name in release:
        fallback = FALLBACK["graded"][k]
    else:
        fallback = FALLBACK["course"][k] + FALLBACK["other"][k]
    return (HOWTO if kind == "howto" else REMINDER).format(name=name, grading=GRADING, fallback=fallback)
_MARKER = re.compile(r"^# %%(?:\s+\[(?P<kind>[a-z]+)\])?(?P<rest>.*)$")
_TAGS = re.compile(r"^tags\s*=\s*(?P<tags>\[.*\])$")
_TARGET = re.compile(r"^(?P<module>[a-z_][a-z0-9_]*)\.(?P<func>[A-Za-z_][A-Za-z0-9_]*)$")


class SourceError(ValueError):
    """A malformed source file; the message names the file and line."""


@dataclass
class Cell:
    kind: str                     # one of KINDS
    lines: list[str]
    tags: list[str] = field(default_factory=list)
    target: tuple[str, str] | None = None   # (module, function) of an exercise
    lineno: int = 0               # line of the marker in the source
    output: str | None = None     # expected stdout (from a following [output] cell)
    end: int = 0                  # line after the cell's last line (next marker, or EOF + 1)
    output_span: tuple[int, int] | None = None   # (marker line, end) of its [output] block


def _comment_text(lines: list[str], where: str, start: int) -> list[str]:
    out = []
    for i, line in enumerate(lines):
        if line == "#":
            out.append("")
        elif line.startswith("# "):
            out.append(line[2:])
        elif not line.strip():
            out.append("")
        else:
            raise SourceError(f"{where}:{start + i + 1}: expected a '# ' comment line, got {line!r}")
    return out


def _trim(lines: list[str]) -> list[str]:
    lo, hi = 0, len(lines)
    while lo < hi and not lines[lo].strip():
        lo += 1
    while hi > lo and not lines[hi - 1].strip():
        hi -= 1
    return lines[lo:hi]


def parse_source(path: str | Path) -> list[Cell]:
    """Cells of a source file, ``[output]`` blocks already attached to their code cells."""
    path = Path(path)
    where = path.name
    text = path.read_text(encoding="utf-8")
    cells: list[Cell] = []
    current: Cell | None = None
    all_lines = text.splitlines()
    for n, line in enumerate(all_lines, 1):
        m = _MARKER.match(line)
        if m and (line == "# %%" or line.startswith("# %% ")):
            kind = m.group("kind") or "code"
            if kind not in KINDS:
                raise SourceError(f"{where}:{n}: unknown cell kind [{kind}] (one of {', '.join(KINDS[1:])})")
            rest = m.group("rest").strip()
            target = None
            if kind == "exercise":
                name, _, rest = rest.partition(" ")
                t = _TARGET.match(name)
                if not t:
                    raise SourceError(f"{where}:{n}: [exercise] needs 'module.function', got {name!r}")
                target = (t.group("module"), t.group("func"))
                rest = rest.strip()
            tags: list[str] = []
            if rest:
                t = _TAGS.match(rest)
                if not t:
                    raise SourceError(f"{where}:{n}: cannot read {rest!r} (expected tags=[\"...\"])")
                try:
                    tags = json.loads(t.group("tags"))
                except json.JSONDecodeError as exc:
                    raise SourceError(f"{where}:{n}: tags: {exc}") from None
                if not all(isinstance(x, str) for x in tags):
                    raise SourceError(f"{where}:{n}: tags must be strings")
            current = Cell(kind, [], list(tags), target, n)
            cells.append(current)
        elif current is None:
            if line.strip() and not line.startswith("#"):
                raise SourceError(f"{where}:{n}: code before the first '# %%' marker")
        else:
            current.lines.append(line)
    for cell, nxt in zip(cells, cells[1:] + [None]):
        cell.end = nxt.lineno if nxt is not None else len(all_lines) + 1

    out: list[Cell] = []
    for cell in cells:
        if cell.kind in ("markdown", "output"):
            cell.lines = _trim(_comment_text(cell.lines, where, cell.lineno))
        else:
            cell.lines = _trim(cell.lines)
        if cell.kind in ("howto", "reminder") and cell.lines:
            raise SourceError(f"{where}:{cell.lineno}: a [{cell.kind}] cell has no lines of its own")
        if cell.kind == "output":
            prev = out[-1] if out else None
            if prev is None or prev.kind not in ("code", "setup") or prev.output is not None:
                raise SourceError(f"{where}:{cell.lineno}: [output] must follow a code cell")
            if CHECK_TAG not in prev.tags:
                prev.tags.append(CHECK_TAG)
            prev.output = "\n".join(cell.lines) + "\n"
            prev.output_span = (cell.lineno, cell.end)
            continue
        if cell.kind in ("code", "setup", "exercise"):
            for k, line in enumerate(cell.lines):
                if _NBVAL_COMMENT.match(line):
                    raise SourceError(f"{where}:{cell.lineno}: {line.strip()!r} would show in the notebook: "
                                      f"use the cell tag {line.strip().lstrip('#').strip().lower().replace('_', '-')!r}"
                                      " (an [output] block adds nbval-check-output by itself)")
        if cell.kind in ("code", "setup"):
            is_check = bool(cell.lines) and cell.lines[0].startswith("# SELF-CHECK")
            if is_check and "selfcheck" not in cell.tags:
                cell.tags.append("selfcheck")
            if "selfcheck" in cell.tags and not is_check:
                raise SourceError(f"{where}:{cell.lineno}: a selfcheck cell must start with '# SELF-CHECK'")
        if cell.kind == "exercise" and "exercise" not in cell.tags:
            cell.tags.insert(0, "exercise")
        out.append(cell)
    return out


def solution_function(module: str, name: str):
    """``solutions.module.name``; ``SourceError`` if it does not exist."""
    try:
        mod = importlib.import_module(f"solutions.{module}")
    except ImportError as exc:
        raise SourceError(f"exercise {module}.{name}: cannot import solutions.{module} ({exc})") from None
    fn = getattr(mod, name, None)
    if not inspect.isfunction(fn):
        raise SourceError(f"exercise {module}.{name}: solutions.{module} has no function {name}")
    return fn


def solution_source(module: str, name: str) -> str:
    """The full source of the solution, dedented, without a trailing newline."""
    return textwrap.dedent(inspect.getsource(solution_function(module, name))).rstrip("\n")


def stub_source(module: str, name: str, starter: list[str] | None = None) -> str:
    """Signature and docstring of the solution, then ``starter`` or ``raise NotImplementedError``."""
    src = solution_source(module, name)
    node = ast.parse(src).body[0]
    if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        raise SourceError(f"exercise {module}.{name}: not a plain function")
    first = node.body[0]
    has_doc = (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
               and isinstance(first.value.value, str))
    if not has_doc:
        raise SourceError(f"exercise {module}.{name}: the solution needs a docstring (it is the exercise text)")
    lines = src.splitlines()
    head = lines[: first.end_lineno]
    indent = " " * first.col_offset
    if starter:
        body = starter
        if not any(l.startswith((" ", "\t")) for l in body if l.strip()):
            body = [indent + l if l.strip() else l for l in body]
    else:
        body = [f'{indent}raise NotImplementedError("Exercise: write function {name}")']
    text = "\n".join(head + body)
    try:
        ast.parse(text)
    except SyntaxError as exc:
        raise SourceError(f"exercise {module}.{name}: the starter does not parse ({exc.msg}, line {exc.lineno})") from None
    return text


def exercise_source(cell: Cell, solved: bool) -> str:
    module, name = cell.target
    body = solution_source(module, name) if solved else stub_source(module, name, cell.lines)
    return f"# EXERCISE: {name}\n{body}"


def _names_used(texts: list[str]) -> set[str]:
    """Every identifier read or annotated in ``texts`` (Python code cells)."""
    found: set[str] = set()
    for text in texts:
        try:
            tree = ast.parse(text)
        except SyntaxError:
            continue
        found |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    return found


def prelude(cells: list[Cell]) -> str:
    """The setup cell's first lines for a chapter: :data:`PRELUDE`, then the lines of
    :data:`OPTIONAL_NAMES` whose name the chapter uses (in a code cell, or in an exercise as
    shipped or solved: its signature and its solution)."""
    texts = []
    for cell in cells:
        if cell.kind == "exercise":
            texts += [exercise_source(cell, solved=False), exercise_source(cell, solved=True)]
        elif cell.kind in ("code", "setup"):
            texts.append("\n".join(cell.lines))
    used = _names_used(texts)
    if "Array" in used:
        used.add("NDArray")                       # Array is defined from it
    lines = [line for name, line in OPTIONAL_NAMES if name in used]
    grouped: dict[str, list[str]] = {}
    out = []
    for line in lines:                            # one import line per module
        if line.startswith("from ") and " import " in line:
            module, _, name = line[5:].partition(" import ")
            if module not in grouped:
                grouped[module] = []
                out.append(module)
            grouped[module].append(name)
        else:
            out.append(line)
    text = [f"from {m} import {', '.join(grouped[m])}" if m in grouped else m for m in out]
    return PRELUDE + ("\n" + "\n".join(text) if text else "")


def build_notebook(source: str | Path, solved: bool = False,
                   release: tuple[str, ...] | None = None) -> nbformat.NotebookNode:
    """The notebook made from ``source`` (shipped, or with the solutions filled in). ``release``
    (the graded chapters of a learner release, see ``tools.release``): its course texts, and no
    stored outputs, since cells that need a graded exercise print a line of their own there."""
    source = Path(source)
    stem = source.stem
    nb = nbformat.v4.new_notebook()
    nb.metadata = {
        "kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
        "course": {"source": f"chapters/sources/{source.name}", "solved": solved},
    }
    cells = parse_source(source)
    for i, cell in enumerate(cells):
        if cell.kind == "markdown":
            nbc = nbformat.v4.new_markdown_cell("\n".join(cell.lines))
        elif cell.kind in ("howto", "reminder"):
            nbc = nbformat.v4.new_markdown_cell(course_text(cell.kind, stem, release))
        else:
            if cell.kind == "exercise":
                text = exercise_source(cell, solved)
            elif cell.kind == "setup":
                text = prelude(cells) + ("\n\n" + "\n".join(cell.lines) if cell.lines else "")
            else:
                text = "\n".join(cell.lines)
            nbc = nbformat.v4.new_code_cell(text)
            if cell.output is not None and release is None:   # nbval compares only cells that count as run
                nbc.outputs = [nbformat.v4.new_output("stream", name="stdout", text=cell.output)]
                nbc.execution_count = 1 + sum(c.cell_type == "code" for c in nb.cells)
        nbc.id = f"{stem[:2]}-{i:03d}"
        tags = [t for t in cell.tags if release is None or t != CHECK_TAG]
        if tags:
            nbc.metadata["tags"] = tags
        nb.cells.append(nbc)
    nbformat.validate(nb)
    return nb


def dumps(nb: nbformat.NotebookNode) -> str:
    return nbformat.writes(nb, version=4) + "\n"


def sources(names: list[str] | None = None) -> list[Path]:
    """Source files, all or those named (``02`` or ``02_spheres``)."""
    found = sorted(p for p in SOURCES.glob("[0-9][0-9]_*.py"))
    if not names:
        return found
    picked = []
    for name in names:
        hit = [p for p in found if p.stem == name or p.stem.split("_")[0] == name]
        if not hit:
            raise SystemExit(f"no source for {name!r} in {SOURCES}")
        picked += hit
    return picked


def notebook_path(source: Path, outdir: Path = CHAPTERS) -> Path:
    return Path(outdir) / source.stem / f"{source.stem}.ipynb"


def exercises(source: str | Path) -> list[tuple[str, str]]:
    """``(module, function)`` of every exercise in a source, in order."""
    return [c.target for c in parse_source(source) if c.kind == "exercise"]


def write(source: Path, outdir: Path = CHAPTERS, solved: bool = False) -> Path:
    path = notebook_path(source, outdir)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = dumps(build_notebook(source, solved))
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")
    return path


def stale(names: list[str] | None = None) -> list[str]:
    """Problems: notebooks missing or different from what ``build`` makes."""
    problems = []
    for src in sources(names):
        path = notebook_path(src)
        if not path.exists():
            problems.append(f"{path.relative_to(ROOT)}: missing (run python -m tools.notebooks build)")
        elif path.read_text(encoding="utf-8") != dumps(build_notebook(src)):
            problems.append(f"{path.relative_to(ROOT)}: differs from {src.relative_to(ROOT)} "
                            "(run python -m tools.notebooks build)")
    return problems


def execute(path: Path, timeout: int = 300, report=None, allow_errors: bool = False) -> nbformat.NotebookNode:
    """Execute a notebook in its folder, one cell at a time, and return it with its outputs.
    ``report(index, cell, seconds)`` is called after every code cell. With ``allow_errors`` a
    failing cell keeps its error output and the rest still runs."""
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=allow_errors,
                            resources={"metadata": {"path": str(path.parent)}})
    with client.setup_kernel():
        for i, cell in enumerate(nb.cells):
            if cell.cell_type != "code":
                continue
            t0 = time.perf_counter()
            client.execute_cell(cell, i)
            if report is not None:
                report(i, cell, time.perf_counter() - t0)
    return nb


def run(path: Path, timeout: int = 300, save: Path | None = None) -> float:
    """Execute a notebook in its folder; print each code cell's time and printed output
    (``save``: write the executed notebook there). Returns the total time."""
    def report(i, cell, seconds):
        first = cell.source.splitlines()[0] if cell.source else ""
        print(f"{seconds:7.2f} s  [{i:3d}] {first[:70]}")
        for out in cell.outputs:
            if out.output_type == "stream":
                mark = "=" if CHECK_TAG in cell.metadata.get("tags", []) else "|"
                print(textwrap.indent(out.text.rstrip(), f"          {mark} "))

    t_all = time.perf_counter()
    nb = execute(path, timeout, report)
    total = time.perf_counter() - t_all
    print(f"{total:7.2f} s  total (kernel start included)")
    if save is not None:
        nbformat.write(nb, save)
    return total


# --- fill: expected outputs from a run -------------------------------------------------------

SANITIZE = ROOT / "tests" / "nbval_sanitize.cfg"


def _is_checked(cell: Cell) -> bool:
    """Is this source cell's output compared by nbval (tag ``nbval-check-output``)?"""
    return cell.kind in ("code", "setup") and CHECK_TAG in cell.tags


def sanitize(text: str) -> str:
    """``text`` with the replacements of ``tests/nbval_sanitize.cfg`` applied, as nbval does."""
    from nbval.plugin import get_sanitize_patterns

    for regex, replace in get_sanitize_patterns(SANITIZE.read_text(encoding="utf-8")):
        text = re.sub(regex, replace, text)
    return text


def output_block(text: str) -> list[str]:
    """The ``# %% [output]`` block (marker included) that stores ``text``."""
    return ["# %% [output]"] + [f"# {l}" if l else "#" for l in text.rstrip("\n").split("\n")]


def _stored_as(text: str) -> str:
    """What the builder makes of ``output_block(text)``: ``text`` itself, unless the block
    cannot hold it (no trailing newline, leading or trailing blank lines, nothing printed)."""
    return "\n".join(_trim(_comment_text(output_block(text)[1:], "output", 0))) + "\n"


@dataclass
class Filled:
    """What a run printed in one checked (``nbval-check-output``) cell."""
    cell: Cell                    # the source cell
    index: int                    # its position in the notebook
    stdout: str
    problems: list[str]           # stderr, errors, other outputs: nbval would fail on them

    @property
    def changed(self) -> bool:
        old = self.cell.output
        return old is None or sanitize(old) != sanitize(self.stdout)


def collect_outputs(source: Path, nb: nbformat.NotebookNode) -> list[Filled]:
    """The printed output of every checked (``nbval-check-output``) cell of an executed notebook
    built from ``source`` (notebook cell ``i`` is source cell ``i``)."""
    cells = parse_source(source)
    if len(cells) != len(nb.cells):
        raise SourceError(f"{source.name}: the notebook has {len(nb.cells)} cells, the source "
                          f"{len(cells)} (rebuild it)")
    found = []
    for i, (cell, nbc) in enumerate(zip(cells, nb.cells)):
        if nbc.cell_type != "code" or not _is_checked(cell):
            continue
        stdout = [o.text for o in nbc.outputs if o.output_type == "stream" and o.name == "stdout"]
        problems = []
        for o in nbc.outputs:
            if o.output_type == "error":
                problems.append(f"error: {o.ename}: {o.evalue}")
            elif o.output_type == "stream" and o.name == "stderr":
                problems.append("stderr: " + o.text.strip().replace("\n", "\n    "))
            elif o.output_type != "stream":
                problems.append(f"{o.output_type} output ({', '.join(o.get('data', {}))}): "
                                "nbval compares it too, but [output] holds stdout only")
        text = "".join(stdout)                 # nbval joins the pieces too
        if not problems and _stored_as(text) != text:
            problems.append("stdout cannot be stored as an [output] block (it must be non-empty, "
                            "end with a newline, and not start or end with a blank line)")
        found.append(Filled(cell, i, text, problems))
    return found


def fill_source(source: Path, filled: list[Filled]) -> str:
    """The text of ``source`` with the ``[output]`` block of each cell in ``filled`` replaced
    (or added) by what it printed; cells with problems, or whose output only changed in what
    the nbval sanitizer masks (timings), keep theirs."""
    lines = source.read_text(encoding="utf-8").splitlines()
    for f in sorted(filled, key=lambda f: -f.cell.lineno):    # bottom up: line numbers stay valid
        if f.problems or not f.changed:
            continue
        last = f.cell.end - 1                                  # last non-blank line of the code cell
        while last > f.cell.lineno and not lines[last - 1].strip():
            last -= 1
        stop = f.cell.output_span[1] if f.cell.output_span else f.cell.end
        block = [""] + output_block(f.stdout) + ([""] if stop <= len(lines) else [])
        lines[last:stop - 1] = block
    return "\n".join(lines).rstrip("\n") + "\n"


def fill(source: Path, check: bool = False, timeout: int = 600) -> int:
    """Build and run the shipped notebook of ``source``; then write the stdout of its
    checked (``nbval-check-output``) cells into the source and rebuild (``check``: only report the
    cells whose stored output differs). Returns 0, or 1 if a cell differs (``check``) or has
    stderr, an error, or output nbval cannot match."""
    path = write(source)
    nb = execute(path, timeout, allow_errors=True)
    filled = collect_outputs(source, nb)
    status = 0
    for f in filled:
        where = f"{source.relative_to(ROOT)}:{f.cell.lineno}"
        for problem in f.problems:
            print(f"warning: {where}: {problem}", file=sys.stderr)
            status = 1
        if check and f.changed and not f.problems:
            import difflib

            diff = difflib.unified_diff((f.cell.output or "").splitlines(), f.stdout.splitlines(),
                                        "stored", "printed", lineterm="")
            print(f"{where}: stored output differs from the run\n" + "\n".join(diff), file=sys.stderr)
            status = 1
    changed = [f for f in filled if f.changed and not f.problems]
    if check:
        print(f"{source.name}: {len(filled)} checked cells, {len(changed)} differ")
        return status
    text = fill_source(source, filled)
    if text != source.read_text(encoding="utf-8"):
        source.write_text(text, encoding="utf-8")
    write(source)
    print(f"{source.name}: {len(filled)} checked cells, {len(changed)} output blocks written")
    return status


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.notebooks", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="write chapters/NN_name/NN_name.ipynb from the sources")
    b.add_argument("names", nargs="*")
    s = sub.add_parser("solve", help="write solved copies into OUTDIR")
    s.add_argument("outdir", type=Path)
    s.add_argument("names", nargs="*")
    c = sub.add_parser("check", help="fail if a committed notebook is not what build makes")
    c.add_argument("names", nargs="*")
    r = sub.add_parser("run", help="execute a notebook once and time its cells")
    r.add_argument("name")
    r.add_argument("--solved", action="store_true", help="run a solved copy (made in build/solved)")
    r.add_argument("--save", type=Path, help="write the executed notebook here")
    f = sub.add_parser("fill", help="run notebooks as shipped; write their checked cells' stdout "
                                    "into the sources' [output] blocks, and rebuild")
    f.add_argument("names", nargs="*")
    f.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if a stored output differs from the run")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "build":
            for src in sources(args.names):
                print(write(src).relative_to(ROOT))
        elif args.cmd == "solve":
            for src in sources(args.names):
                print(write(src, args.outdir, solved=True))
        elif args.cmd == "check":
            problems = stale(args.names)
            for p in problems:
                print(p, file=sys.stderr)
            if problems:
                return 1
            print(f"{len(sources(args.names))} notebooks in sync with their sources")
        elif args.cmd == "run":
            (src,) = sources([args.name])
            path = write(src, ROOT / "build" / "solved", solved=True) if args.solved else notebook_path(src)
            run(path, save=args.save)
        elif args.cmd == "fill":
            status = 0
            for src in sources(args.names):
                status |= fill(src, check=args.check)
            return status
    except SourceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
