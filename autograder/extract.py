"""Find the exercise code in a submission: notebook exercise cells or a .py file's functions.

Nothing is executed here: notebooks are read as JSON, Python files are parsed with ``ast``.
A cell or function with a syntax error is kept with its error so the grader can report it
while still grading the others.
"""
from __future__ import annotations

import ast
import json
import re
from dataclasses import dataclass
from pathlib import Path

from .config import EXERCISES

MARKER = re.compile(r"^\s*#\s*EXERCISE:\s*([A-Za-z_][A-Za-z0-9_]*)")
MAX_CELL_CHARS = 200_000


@dataclass
class Cell:
    name: str          # exercise name, or "" for a helper block
    source: str
    error: str = ""    # syntax error, if any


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


def from_notebook(path: str | Path) -> tuple[list[Cell], dict]:
    """The exercise cells of a notebook and its metadata; ``ValueError`` if it is not readable JSON."""
    try:
        nb = json.loads(Path(path).read_text(encoding="utf-8", errors="replace"))
    except (json.JSONDecodeError, OSError) as exc:
        raise ValueError(f"{Path(path).name}: not a readable notebook ({exc})") from None
    cells = []
    for c in nb.get("cells", []) if isinstance(nb, dict) else []:
        if not isinstance(c, dict) or c.get("cell_type") != "code":
            continue
        src = c.get("source", "")
        src = "".join(src) if isinstance(src, list) else str(src)
        tags = (c.get("metadata") or {}).get("tags") or []
        m = MARKER.match(src.split("\n", 1)[0]) if src else None
        name = m.group(1) if m else ""
        if not name and "exercise" in tags:
            found = [n for n in EXERCISES if re.search(rf"^def\s+{n}\s*\(", src, re.M)]
            name = found[0] if found else ""
        if not name:
            continue
        src = _clean(src[:MAX_CELL_CHARS])
        cells.append(Cell(name, src, _syntax(src, name)))
    return cells, (nb.get("metadata") or {}) if isinstance(nb, dict) else {}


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
