"""Find the code of a submission: its exercise cells and the cells the learner wrote, or a .py
file's functions.

Nothing is executed here: notebooks are read as JSON, Python files are parsed with ``ast``.
A cell or function with a syntax error is kept with its error so the grader can report it
while still grading the others. :func:`graded_cells` is what the grader runs: the exercise
cells and every code cell the learner added or changed, in notebook order; the course's own
unchanged cells and the self-checks are left out.
"""
from __future__ import annotations

import ast
import json
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .config import EXERCISES

MARKER = re.compile(r"^\s*#\s*EXERCISE:\s*([A-Za-z_][A-Za-z0-9_]*)")
MAX_CELL_CHARS = 200_000


@dataclass
class Cell:
    name: str          # exercise name, or "" for a helper block
    source: str
    error: str = ""    # syntax error, if any
    label: str = ""    # how feedback names a cell that is not an exercise cell ("cell 7 (def helper(x):)")
    note: str = ""     # said about the cell in the feedback (an unknown exercise marker ...)


SELFCHECK = re.compile(r"^\s*#\s*SELF-CHECK")

def _clean(src: str) -> str:
    """Comment out IPython magics and shell escapes, which are not Python."""
    return "\n".join(("# " + l) if l.lstrip().startswith(("%", "!")) else l for l in src.splitlines())


def _syntax(src: str, name: str) -> str:
    try:
        ast.parse(src)
        return ""
    except SyntaxError as exc:
        return f"SyntaxError in the {name} cell, line {exc.lineno}: {exc.msg}" + (
            f" ({exc.text.strip()})" if exc.text else "")
    except (ValueError, RecursionError) as exc:
        return f"the {name} cell cannot be parsed ({type(exc).__name__})"


def _read_notebook(path: str | Path) -> tuple[list[dict], dict]:
    try:
        nb = json.loads(Path(path).read_text(encoding="utf-8", errors="replace"))
    except (json.JSONDecodeError, OSError, RecursionError) as exc:
        raise ValueError(f"{Path(path).name}: not a readable notebook ({type(exc).__name__})") from None
    if not isinstance(nb, dict):
        raise ValueError(f"{Path(path).name}: not a notebook (no cells)")
    out = []
    cells = nb.get("cells", [])
    for n, c in enumerate(cells if isinstance(cells, list) else [], 1):
        if not isinstance(c, dict) or c.get("cell_type") != "code":
            continue
        src = c.get("source", "")
        src = "".join(map(str, src)) if isinstance(src, list) else str(src)
        tags = (c.get("metadata") or {}).get("tags") if isinstance(c.get("metadata"), dict) else []
        out.append({"n": n, "source": src, "tags": [str(t) for t in tags] if isinstance(tags, list) else []})
    meta = nb.get("metadata")
    return out, meta if isinstance(meta, dict) else {}


def _exercise_name(src: str, tags: list[str]) -> tuple[str, str]:
    """``(exercise, unknown marker)`` of a cell: its ``# EXERCISE: name`` line or, with the
    ``exercise`` tag, the exercise it defines."""
    m = MARKER.match(src.split("\n", 1)[0]) if src else None
    if m:
        return (m.group(1), "") if m.group(1) in EXERCISES else ("", m.group(1))
    if "exercise" in tags:
        found = [n for n in EXERCISES if re.search(rf"^def\s+{n}\s*\(", src, re.M)]
        return (found[0] if found else ""), ""
    return "", ""


def _cell(name: str, src: str, label: str = "", note: str = "") -> Cell:
    src = _clean(src[:MAX_CELL_CHARS])
    return Cell(name, src, _syntax(src, name or label), label, note)


def from_notebook(path: str | Path) -> tuple[list[Cell], dict]:
    """The exercise cells of a notebook and its metadata; ``ValueError`` if it is not readable JSON."""
    raw, meta = _read_notebook(path)
    cells = []
    for c in raw:
        name, _ = _exercise_name(c["source"], c["tags"])
        if name:
            cells.append(_cell(name, c["source"]))
    return cells, meta


def _normal(src: str) -> str:
    return "\n".join(line.rstrip() for line in src.strip().splitlines())


@lru_cache(maxsize=None)
def shipped_sources(chapter: str) -> frozenset[str]:
    """The code cells of the chapter's notebook as the course ships it (whitespace-normalised)."""
    from .config import ROOT
    path = ROOT / "chapters" / chapter / f"{chapter}.ipynb"
    try:
        return frozenset(_normal(c["source"]) for c in _read_notebook(path)[0])
    except ValueError:
        return frozenset()


def graded_cells(path: str | Path, chapter: str) -> list[Cell]:
    """What the grader runs, in notebook order: exercise cells, and the code cells the learner
    added or changed (not the self-checks). For a ``.py`` file: its top-level code, see
    :func:`from_python`."""
    path = Path(path)
    if path.suffix != ".ipynb":
        return extract(path)[0]
    shipped = shipped_sources(chapter)
    out = []
    for c in _read_notebook(path)[0]:
        src = c["source"]
        name, unknown = _exercise_name(src, c["tags"])
        if name:
            out.append(_cell(name, src))
            continue
        if "selfcheck" in c["tags"] or SELFCHECK.match(src) or not src.strip() or _normal(src) in shipped:
            continue
        first = next((line.strip() for line in src.splitlines() if line.strip()), "")
        label = f"cell {c['n']} ({first[:40]})"
        note = (f"{label} is marked `# EXERCISE: {unknown}`, which is not an exercise of this course: "
                "it was run as your own code") if unknown else ""
        out.append(_cell("", src, label, note))
    return out


def from_python(path: str | Path) -> list[Cell]:
    """Top-level imports become a helper block; every top-level def/class its own block."""
    src = Path(path).read_text(encoding="utf-8", errors="replace")[:10 * MAX_CELL_CHARS]
    try:
        tree = ast.parse(src)
    except SyntaxError:
        return _split_python(src)
    lines = src.splitlines()
    cells, helpers = [], []
    for node in tree.body:
        start = (node.decorator_list[0].lineno if getattr(node, "decorator_list", None) else node.lineno) - 1
        seg = "\n".join(lines[start:node.end_lineno])
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            cells.append(Cell(node.name if node.name in EXERCISES else "", seg))
        elif isinstance(node, (ast.Import, ast.ImportFrom, ast.ClassDef)) or (
                isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)):
            helpers.append(seg)
    return ([Cell("", "\n".join(helpers))] if helpers else []) + cells


def _split_python(src: str) -> list[Cell]:
    """A file that does not parse: cut it at top-level ``def``s and parse each piece alone."""
    parts = re.split(r"(?m)^(?=def\s|import\s|from\s)", src)
    cells = []
    for p in parts:
        if not p.strip():
            continue
        m = re.match(r"def\s+([A-Za-z_]\w*)", p)
        name = m.group(1) if m and m.group(1) in EXERCISES else ""
        cells.append(Cell(name, p, _syntax(p, name or "top-level")))
    return cells


def extract(path: str | Path) -> tuple[list[Cell], dict]:
    """The exercise cells of a ``.ipynb`` or ``.py`` submission, and the notebook's metadata (``{}`` for ``.py``)."""
    path = Path(path)
    if path.suffix == ".ipynb":
        return from_notebook(path)
    if path.suffix == ".py":
        return from_python(path), {}
    raise ValueError(f"{path.name}: expected a .ipynb notebook or a .py file")
