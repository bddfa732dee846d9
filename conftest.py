"""Project-wide pytest setup: run the chapter notebooks with nbval, as shipped and solved.

When this file is imported the solved copies are built into ``build/solved/`` (``tools.notebooks
solve``), and both ``chapters/*/*.ipynb`` and ``build/solved/*/*.ipynb`` are added to the
collection when pytest runs with its default paths. ``--nbval-lax`` (in ``pyproject.toml``)
executes every cell and compares only cells tagged ``nbval-check-output``, after the
timing sanitizer ``tests/nbval_sanitize.cfg``.
"""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent
SOLVED = ROOT / "build" / "solved"


def _build_solved_copies() -> None:
    from tools import notebooks

    for src in notebooks.sources():
        notebooks.write(src, SOLVED, solved=True)


# pytest globs its testpaths (build/solved among them) right after importing this file and
# before any hook runs, so on a fresh clone the solved copies must be written here, at import.
_build_solved_copies()


def pytest_collection_modifyitems(session, config, items):
    # notebooks last: the quick unit tests report first
    items.sort(key=lambda item: str(item.fspath).endswith(".ipynb"))
