"""Fair grades: every typical mistake loses points under every hidden seed, every correct
alternative gets full marks, and a hint (a diagnosis named in a message) is shown only to the
mistake it is about.

The learners are ``tests/fixtures/learners/<exercise>/{mistake,correct}_<name>.py``: the source
of one exercise function as a learner writes it (helpers of its own allowed). Its docstring
says what it is; a line ``hint: <words>`` names the diagnosis it must be shown (none: it must
be shown none). Each is run in-process (our own code: no sandbox) with the exercise prelude of
CONTRIBUTING.md, the exercises in its ``uses`` bound to the reference, on the public cases and
the hidden cases of seeds 1, 2 and 3, and scored by :func:`autograder.compare.exercise_score`.

A diagnosis is the text after " — " in a message: the grader's guess at the cause, shown only
where the answer has that mistake's signature. The words of a ``hint:`` line must be in every
diagnosis the fixture is shown, or (for a crash) in the error the learner reads; at least
:data:`MIN_NAMED` of the mistakes must declare one (the issue's target: 90 % of caught mistakes
told their cause, none told a wrong one).
"""
from __future__ import annotations

import ast
import importlib
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from autograder import cases as C
from autograder.compare import compare_case, diagnoses, exercise_score, hidden_feedback
from autograder.config import CHAPTERS, EXERCISES
from autograder.runcase import call_case

FIX = Path(__file__).parent / "fixtures" / "learners"
SEEDS = (1, 2, 3)
MIN_MISTAKES, MIN_CORRECT = 8, 3
MIN_NAMED = 0.9


def _fixtures():
    out = []
    for path in sorted(FIX.glob("*/*.py")):
        ex, (kind, _, name) = path.parent.name, path.stem.partition("_")
        out.append((ex, kind, name, path))
    return out


FIXTURES = _fixtures()
MISTAKES = [f for f in FIXTURES if f[1] == "mistake"]
CORRECT = [f for f in FIXTURES if f[1] == "correct"]


def _doc(path: Path) -> tuple[str, str | None]:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    hint = next((line.split(":", 1)[1].strip() for line in doc.splitlines() if line.startswith("hint:")), None)
    return doc.splitlines()[0] if doc else "", hint


def prelude(ex: str) -> dict:
    """The names an exercise cell may use: numpy, the vector helpers, the validators, the
    module's dataclasses, and the exercises it calls (bound to the reference)."""
    from solutions import validate, vec
    e = EXERCISES[ex]
    mod = importlib.import_module(f"solutions.{e.module}")
    ns = {"np": np, **{k: getattr(vec, k) for k in ("dot", "norm", "normalize", "cross")},
          **{k: getattr(validate, k) for k in ("as_vectors", "as_directions", "as_scalars")},
          **{c: getattr(mod, c) for c in e.prelude}}
    for other in e.uses:
        ns[other] = getattr(importlib.import_module(f"solutions.{EXERCISES[other].module}"), other)
    return ns


def load(ex: str, path: Path):
    ns = prelude(ex)
    exec(compile(path.read_text(), str(path), "exec"), ns)
    return ns[ex]


@lru_cache(maxsize=None)
def cases(ex: str, seed: int | None) -> tuple:
    return tuple(C.public_cases(ex) if seed is None else C.hidden_cases(ex, seed))


@lru_cache(maxsize=None)
def _classes(ex: str) -> dict:
    mod = importlib.import_module(f"solutions.{EXERCISES[ex].module}")
    return {c: getattr(mod, c) for c in EXERCISES[ex].prelude}


def run(ex: str, fn, seed: int | None) -> list[dict]:
    out = []
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for case in cases(ex, seed):
            fields, notes, err, _ = call_case(fn, case, _classes(ex))
            out.append({**compare_case(case, fields, err, notes), "error": err})
    return out


@lru_cache(maxsize=None)
def graded(ex: str, path: Path) -> dict:
    """Public results and, per seed, hidden results and the exercise score."""
    fn = load(ex, path)
    pub = run(ex, fn, None)
    points, share = EXERCISES[ex].points, CHAPTERS[EXERCISES[ex].chapter].hidden_share
    out = {"public": pub, "hidden": {}, "score": {}}
    for seed in SEEDS:
        hid = run(ex, fn, seed)
        out["hidden"][seed] = hid
        out["score"][seed] = exercise_score(pub, list(cases(ex, None)), hid, list(cases(ex, seed)), points, share)
    return out


def _id(f):
    return f"{f[0]}-{f[2]}"


def test_every_exercise_has_enough_fixtures():
    counts = {ex: (sum(f[0] == ex for f in MISTAKES), sum(f[0] == ex for f in CORRECT)) for ex in EXERCISES}
    short = {ex: c for ex, c in counts.items() if c[0] < MIN_MISTAKES or c[1] < MIN_CORRECT}
    assert not short, f"(mistakes, correct alternatives) below ({MIN_MISTAKES}, {MIN_CORRECT}): {short}"
    assert {f[0] for f in FIXTURES} <= set(EXERCISES)
    for ex, kind, name, path in FIXTURES:
        assert kind in ("mistake", "correct"), path
        first, _ = _doc(path)
        assert first.lower().startswith(kind), f"{path}: the docstring's first line says what it is ({kind}: ...)"


@pytest.mark.parametrize("f", MISTAKES, ids=_id)
def test_mistake_loses_points_under_every_seed(f):
    ex, _, name, path = f
    g = graded(ex, path)
    full = EXERCISES[ex].points
    kept = {seed: round(s, 4) for seed, s in g["score"].items() if s >= full - 1e-9}
    assert not kept, f"{name} ({_doc(path)[0]}) keeps full marks under seeds {sorted(kept)}"


@pytest.mark.parametrize("f", CORRECT, ids=_id)
def test_correct_alternative_gets_full_marks_under_every_seed(f):
    ex, _, name, path = f
    g = graded(ex, path)
    full = EXERCISES[ex].points
    bad = [(c["name"], r["messages"][:2]) for c, r in zip(cases(ex, None), g["public"]) if not r["ok"]]
    for seed in SEEDS:
        bad += [(f"hidden seed {seed}: {c['name']}", r["messages"][:2])
                for c, r in zip(cases(ex, seed), g["hidden"][seed]) if not r["ok"]]
    assert not bad, bad[:4]
    assert all(abs(s - full) < 1e-9 for s in g["score"].values())


@pytest.mark.parametrize("f", MISTAKES, ids=_id)
def test_hint_shown_is_the_fixtures_own(f):
    """The diagnoses a learner reads (public messages, the hidden-case summary) name this
    mistake, or nothing: never another mistake's cause."""
    ex, _, name, path = f
    _, declared = _doc(path)
    shown, errors = told(ex, path)
    if declared is None:
        assert not shown, f"{name}: no hint fits this mistake, but it was told: {shown}"
    else:
        d = declared.lower()
        assert all(d in s.lower() for s in shown), f"{name}: expected a hint with {declared!r}, was told: {shown}"
        assert shown or any(d in e.lower() for e in errors), \
            f"{name}: expected a hint with {declared!r}, was told nothing (errors: {sorted(errors)[:2]})"


def told(ex: str, path: Path) -> tuple[set[str], set[str]]:
    """The diagnoses a learner reads (public messages, the hidden-case summary) and the errors
    of the public cases."""
    g = graded(ex, path)
    shown = set()
    for r in g["public"]:
        shown |= diagnoses(r["messages"])
    for seed in SEEDS:
        shown |= diagnoses([hidden_feedback(list(cases(ex, seed)), g["hidden"][seed])])
    return shown, {r["error"] for r in g["public"] if r["error"]}


def test_most_mistakes_are_told_their_cause():
    """At least MIN_NAMED of the mistakes declare the hint they are shown (each one checked by
    test_hint_shown_is_the_fixtures_own)."""
    named = [f for f in MISTAKES if _doc(f[3])[1]]
    per_ex = {ex: f"{sum(f[0] == ex for f in named)}/{sum(f[0] == ex for f in MISTAKES)}" for ex in EXERCISES}
    assert len(named) >= MIN_NAMED * len(MISTAKES), f"{len(named)} of {len(MISTAKES)} named: {per_ex}"


def test_every_named_hint_is_tested():
    """Every hint the cases can give is some mistake fixture's declared hint."""
    declared = {h.lower() for h in (_doc(p)[1] for *_, p in MISTAKES) if h}
    texts = set()
    for ex in EXERCISES:
        for case in cases(ex, None):
            for spec in case["expect"]:
                texts |= {m["says"] for m in spec.get("mistakes", ())}
                texts |= {spec[k] for k in ("negated", "unnormalised", "swapped") if k in spec}
    untested = sorted(t[:70] for t in texts if not any(d in t.lower() for d in declared))
    assert not untested, untested

