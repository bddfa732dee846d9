"""The learner's own exercises, in a learner release of the course.

In the course every exercise has its reference here in ``solutions``. A release for a graded
class (``python -m tools.release``) replaces the body of each graded chapter's exercise with a
call to :func:`own`: the learner's function once it passes its self-check (in this kernel, or
from the learner's saved notebook of that chapter, see :data:`LOADERS`), else
:class:`NotWritten`. So library code that calls a graded exercise (the renderer calling
``intersect_sphere``) runs on the learner's work, or says which exercise it needs.
"""
from __future__ import annotations

from typing import Callable

GRADED: tuple[str, ...] = ()   # the chapters a release leaves to the learner (written by the release builder)

# name -> the learner's function, or one raising NotWritten (kept by the self-checks of this kernel)
_OWN: dict[str, Callable] = {}
# functions ``loader(name) -> function | None`` that find the learner's saved work (autograder.selfcheck adds one)
LOADERS: list[Callable[[str], Callable | None]] = []


class NotWritten(NotImplementedError):
    """An exercise of a graded chapter that the learner has not written, or whose self-check fails."""

    def __init__(self, name: str, chapter: str, why: str = "is not written yet"):
        self.name, self.chapter, self.why = name, chapter, why
        super().__init__(f"{name} (chapter {chapter}) {why}: write it in {chapter}/{chapter}.ipynb "
                         "and run its self-check")


def keep(name: str, fn: Callable) -> None:
    """Use ``fn`` wherever the library needs exercise ``name`` (in this process)."""
    _OWN[name] = fn


def missing(name: str, chapter: str, why: str) -> Callable:
    """A stand-in for exercise ``name`` that raises :class:`NotWritten` ``why`` when called."""
    def not_written(*args, **kwargs):
        raise NotWritten(name, chapter, why)
    not_written.__name__ = not_written.__qualname__ = name
    return not_written


def own(name: str, chapter: str) -> Callable:
    """The learner's exercise ``name``: kept by a self-check, else found by a loader; else a
    :class:`NotWritten` (raised here)."""
    fn = _OWN.get(name)
    for load in LOADERS if fn is None else ():
        fn = load(name)
        if fn is not None:
            break
    if fn is None:
        raise NotWritten(name, chapter)
    return fn
