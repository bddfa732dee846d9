"""The public cases, read from ``assets/cases/NN_name.json``: all that the self-checks need.

No case generator and no ground truth here (those are :mod:`autograder.cases` and
:mod:`autograder.truth`, which a learner release leaves out); the files are written by
``python -m autograder cases build``.
"""
from __future__ import annotations

import json
import os
from functools import lru_cache

from .codec import decode
from .config import CASES_DIR, EXERCISES


def case_file(chapter: str) -> str:
    """``assets/cases/<chapter>.json``."""
    return str(CASES_DIR / f"{chapter}.json")


@lru_cache(maxsize=None)
def _load_chapter(path: str, mtime: float) -> dict:
    with open(path) as f:
        return json.load(f)


def stored_cases(name: str) -> list[dict] | None:
    """The public cases of exercise ``name`` from its chapter's file, or ``None`` if not there."""
    path = case_file(EXERCISES[name].chapter)
    if not os.path.exists(path):
        return None
    data = _load_chapter(path, os.path.getmtime(path))
    return decode(data["exercises"][name]) if name in data["exercises"] else None


def public_cases(name: str) -> list[dict]:
    """The public cases of exercise ``name``; ``FileNotFoundError`` naming the file if missing."""
    found = stored_cases(name)
    if found is None:
        raise FileNotFoundError(f"no public cases of {name} in {case_file(EXERCISES[name].chapter)} "
                                "(the course writes them with: python -m autograder cases build)")
    return found
