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


# ---------------------------------------------------------------- the self-check names the mistake

def selfcheck_text(ex, label, capsys):
    from autograder.selfcheck import check
    fn = {lab: f for lab, f, _ in LM.MISTAKES[ex]}[label]
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        check(ex, fn)
    out = capsys.readouterr().out
    first = next(line for line in out.splitlines() if line.lstrip().startswith("•"))
    return out, first


def test_phong_flipped_r_is_named_not_blamed_on_clamping(capsys):
    out, first = selfcheck_text("phong", "phong_r_sign", capsys)
    assert "expected 1.03, got 0.63" in first
    assert "R = L - 2 (N.L) N" in first and "sign flipped" in first and "use R = 2 (N.L) N - L" in first
    behind = next(line for line in out.splitlines() if "• light behind the surface" in line)
    assert "sign flipped" in behind
    assert "clamp with" not in out and "diffuse term goes negative" not in out


def test_phong_unclamped_is_still_told_to_clamp(capsys):
    out, first = selfcheck_text("phong", "phong_no_clamp", capsys)
    assert "clamp it, kd max(N.L, 0)" in first and "sign flipped" not in out


def test_sphere_far_root_is_named_in_the_robust_form(capsys):
    out, first = selfcheck_text("intersect_sphere", "sphere_far_root", capsys)
    assert "expected 4, got 6" in first
    assert "you returned the farther of the two roots; the nearest root ahead of t_min is" in first
    assert "q/a" in first and "c/q" in first
    assert "(-b - sqrt(D)) / 2a" not in out   # the naive form belongs to intersect_sphere_naive


def test_sphere_far_root_naive_exercise_keeps_the_naive_form(capsys):
    out, first = selfcheck_text("intersect_sphere_naive", "sphere_far_root", capsys)
    assert "farther of the two roots" in first and "(-b - sqrt(D)) / 2a" in first and "q/a" not in out


def test_refract_inverted_eta_says_the_ray_bends_the_wrong_way(capsys):
    out, first = selfcheck_text("refract", "refract_eta_inverted", capsys)
    assert first.lstrip().startswith("• air to glass") and "expected 0.333333333, got 0.75" in first
    assert "bends the wrong way" in first and "eta inverted (n2 / n1)" in first
    assert "must bend toward the normal; yours bends away from it" in first
    assert "expected 19.5 degrees from -n, got 48.6" in first
    leaving = next(line for line in out.splitlines() if "• glass to air below" in line)
    assert "must bend away from the normal; yours bends toward it" in leaving


@pytest.mark.parametrize("ex,label,words", [
    ("intersect_triangle", "tri_swapped_uv", "u and v are swapped"),
    ("sphere_normals", "normals_inward", "point inward"),
    ("sphere_normals", "normals_r_squared", "points the right way but has length"),
    ("triangle_normals", "tri_normals_flipped", "point the other way"),
    ("primary_rays", "rays_no_flip", "upside down"),
    ("primary_rays", "rays_unnormalised", "points the right way but has length"),
    ("reflect", "reflect_backwards", "you returned -r"),
    ("refract", "refract_tir_passes_through", "you returned the incoming direction"),
    ("nearest_sphere", "nearest_first_hit", "first sphere in index order"),
    ("schlick", "schlick_incident_cosine", "incident cosine"),
])
def test_signature_of_the_mistake_is_named_in_the_first_failure(ex, label, words, capsys):
    _, first = selfcheck_text(ex, label, capsys)
    assert words in first, first
