"""Typical mistakes lose points with a message pointing at them; correct alternatives
(other algorithms, float32 arithmetic, other loop structures) get full marks.

Runs in-process with the grader's own cases and comparison (public and hidden cases)."""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from autograder import cases as C
from autograder.compare import compare_case
from autograder.config import EXERCISES
from autograder.runcase import call_case
from autograder.selfcheck import _classes

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
import learner_correct as L  # noqa: E402
import learner_mistakes as LM  # noqa: E402

SEED = 11


def run(ex, fn):
    out = []
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for case in C.public_cases(ex) + C.hidden_cases(ex, SEED):
            fields, notes, err, _ = call_case(fn, case, _classes(ex))
            r = compare_case(case, fields, err, notes)
            r["case"] = case
            out.append(r)
    return out


MISTAKES = [(ex, label, fn, kw) for ex, lst in LM.MISTAKES.items() for label, fn, kw in lst]


@pytest.mark.parametrize("ex,label,fn,keyword", MISTAKES, ids=[f"{m[0]}-{m[1]}" for m in MISTAKES])
def test_mistake_is_caught_with_a_pointing_message(ex, label, fn, keyword):
    bad = [r for r in run(ex, fn) if not r["ok"]]
    assert bad, f"{label}: no case fails"
    text = " ".join(r["case"]["name"] + " " + " ".join(r["messages"]) + " " + r["case"]["hint"] for r in bad
                    if r["case"]["public"]).lower()
    assert keyword.lower() in text, f"{label}: messages do not point at the mistake: {text[:400]}"


ALTERNATIVES = [(ex, label, fn) for ex, lst in LM.ALTERNATIVES.items() for label, fn in lst] + \
               [(ex, "learner_correct", getattr(L, ex)) for ex in EXERCISES]


@pytest.mark.parametrize("ex,label,fn", ALTERNATIVES, ids=[f"{a[0]}-{a[1]}" for a in ALTERNATIVES])
def test_correct_alternative_gets_full_marks(ex, label, fn):
    bad = [(r["case"]["name"], r["messages"]) for r in run(ex, fn) if not r["ok"]]
    assert not bad, bad[:3]


def test_every_exercise_has_mistakes():
    assert set(LM.MISTAKES) == set(EXERCISES)
