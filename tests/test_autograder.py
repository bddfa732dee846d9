"""Autograder: cases, ground truth, comparison, self-checks, extraction (all in-process, fast)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from autograder import cases as C
from autograder import truth
from autograder.compare import compare_case, compare_images, normalise, OutputError
from autograder.config import CHAPTERS, EXERCISES, PUBLIC_SEED
from autograder.extract import extract
from autograder.selfcheck import check, check_image

FIX = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIX))
import learner_correct as L  # noqa: E402
import make_fixtures as MF  # noqa: E402


def test_every_exercise_of_the_contract_has_cases():
    for ch in CHAPTERS.values():
        for ex in ch.exercises:
            assert len(C.public_cases(ex)) >= 2, ex


def test_public_case_files_are_current():
    """assets/cases/*.json is what `python -m autograder.cases build` writes."""
    for ch in CHAPTERS:
        data = json.loads(Path(C.case_file(ch)).read_text())
        for ex in CHAPTERS[ch].exercises:
            fresh = json.loads(json.dumps(C.encode(C.generate(ex, True, PUBLIC_SEED))))
            assert data["exercises"][ex] == fresh, f"{ex}: run python -m autograder.cases build"


def test_hidden_cases_depend_on_the_seed_and_are_not_public():
    a, b = C.hidden_cases("intersect_sphere", 1), C.hidden_cases("intersect_sphere", 2)
    assert len(a) == len(b) > 0
    assert json.dumps(C.encode(a)) != json.dumps(C.encode(b))
    assert all(not c["public"] for c in a)


def test_json_roundtrip_keeps_inf_and_negative_zero():
    x = np.array([np.inf, -np.inf, -0.0, 1e-300], np.float32)
    y = C.decode(json.loads(json.dumps(C.encode({"a": x}))))["a"]
    assert y.dtype == np.float32 and np.array_equal(y, x) and np.signbit(y[2])


def test_ground_truth_closed_forms():
    assert truth.sphere_hit((0, 0, 0), (0, 0, -1), (0, 0, -5), 1, 1e-3, np.inf)[0] == 4.0
    assert truth.sphere_hit((0, 0, -5), (0, 0, -1), (0, 0, -5), 1, 1e-3, np.inf)[0] == 1.0
    t, u, v, _ = truth.triangle_hit((0.6, 0.1, 0), (0, 0, -1), (0, 0, -5), (1, 0, -5), (0, 1, -5), 1e-3, np.inf)
    assert (t, u, v) == (5.0, pytest.approx(0.6), pytest.approx(0.1))
    assert truth.fresnel(1.0, 1.0, 1.5)[0] == pytest.approx(0.04)
    assert truth.schlick(0.2, 1.5, 1.0)[0] == 1.0   # beyond the critical angle
    assert truth.inverse(-0.0, np.float64) == -np.inf
    assert truth.slab((1, 0, 0), (0, 0, -1), (-1, -1, -6), (1, 1, -4), 0, np.inf)[0]


def test_tolerances_accept_the_public_reference_values_and_reject_far_roots():
    case = C.public_cases("intersect_sphere")[0]   # head-on hit, with a hit and a miss control ray
    t = np.asarray(case["expect"][0]["value"])
    assert t[0] == 4.0 and np.isfinite(t[1]) and t[2] == np.inf
    fields, _ = normalise("intersect_sphere", t.copy())
    assert compare_case(case, fields)["ok"]
    far = t.copy(); far[0] = 6.0
    fields, _ = normalise("intersect_sphere", far)
    r = compare_case(case, fields)
    assert not r["ok"] and "expected 4" in r["messages"][0]


def test_multi_output_compared_field_by_field():
    case = next(c for c in C.public_cases("intersect_triangle") if c["name"] == "barycentric order")
    t, u, v = (np.asarray(s["value"]) for s in case["expect"])
    assert (t[0], u[0], v[0]) == (5, pytest.approx(0.6), pytest.approx(0.1))
    fields, _ = normalise("intersect_triangle", (t.copy(), v.copy(), u.copy()))
    r = compare_case(case, fields)
    assert r["score"] == pytest.approx(1 / 3) and len(r["messages"]) == 2 and "swapped" in r["messages"][0]
    fields, _ = normalise("intersect_triangle", (np.full_like(t, np.inf), u.copy(), v.copy()))
    assert compare_case(case, fields)["score"] == 0  # a wrong t earns nothing, right u and v or not
    with pytest.raises(OutputError, match="tuple of 3"):
        normalise("intersect_triangle", np.array([5.0]))


def test_compare_images_counts_pixels_off():
    a = np.zeros((4, 5, 3), np.uint8)
    b = a.copy(); b[0, 0] = 9
    r = compare_images(b, a, tolerance=2)
    assert r["fraction_ok"] == pytest.approx(19 / 20) and r["diff"].shape == (4, 5, 3)


def test_selfcheck_returns_the_learners_function_when_right(capsys):
    assert check("intersect_sphere", L.intersect_sphere) is L.intersect_sphere
    assert "all" in capsys.readouterr().out


def test_selfcheck_stub_uses_the_reference_without_traceback(capsys):
    def intersect_sphere(origins, directions, centers, radii, t_min=1e-3, t_max=np.inf):
        raise NotImplementedError("Exercise: write intersect_sphere")
    fn = check("intersect_sphere", intersect_sphere)
    out = capsys.readouterr().out
    from solutions.sphere import intersect_sphere as ref
    assert fn is ref
    assert "not implemented yet — using the reference `solutions.sphere.intersect_sphere`" in out
    assert "Traceback" not in out


def test_selfcheck_reports_failures_and_hints_but_no_hidden_cases(capsys):
    def sphere_normals(points, centers, radii):
        return points / np.asarray(radii)[..., None]
    fn = check("sphere_normals", sphere_normals)
    out = capsys.readouterr().out
    assert fn is not sphere_normals and "hint:" in out and "expected" in out and "hidden" not in out


def test_check_image_against_a_reference(tmp_path, capsys):
    from autograder.selfcheck import load_reference
    ref = load_reference("article_400x300.png")
    r = check_image(ref.astype(float) / 255, "article_400x300.png")
    assert r["fraction_ok"] == 1.0 and "0.00%" in capsys.readouterr().out


def test_extract_notebook_and_python(tmp_path):
    nb = MF.chapter_notebook(tmp_path / "02_spheres.ipynb", "02_spheres", "shipped")
    cells, _ = extract(nb)
    assert [c.name for c in cells] == list(CHAPTERS["02_spheres"].exercises)
    cells = extract(FIX / "learner_correct.py")[0]
    assert {c.name for c in cells} >= set(EXERCISES)
    bad = tmp_path / "bad.py"
    bad.write_text("def reflect(d, n):\n    return d - 2 * (\n\ndef schlick(c, a, b):\n    return c\n")
    cells = extract(bad)[0]
    assert [c.name for c in cells if not c.error] == ["schlick"]
    assert any("SyntaxError" in c.error for c in cells)


def test_cli_says_when_it_finds_no_submission(tmp_path, capsys):
    from autograder.__main__ import main

    (tmp_path / "empty").mkdir()
    assert main(["grade", str(tmp_path / "empty"), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    assert "no submissions" in capsys.readouterr().err


# ---------------------------------------------------------------- the grader trusts nothing it reads back

def _trivial_value(spec, case, kind):
    """What a learner who implemented nothing might return for one field."""
    if spec["kind"] == "prop":
        p = spec["params"]
        if spec["check"] == "bvh_valid":
            n = len(p["prim_min"])
            return {"bounds_min": np.zeros((1, 3)), "bounds_max": np.zeros((1, 3)), "left": np.zeros(1, np.int32),
                    "first": np.zeros(1, np.int32), "count": np.zeros(1, np.int32),
                    "order": (np.arange(n) if kind == "echo" else np.zeros(n)).astype(np.int64)}
        if spec["check"] == "traversal_counts":
            n = int(p["n_rays"])
            c = np.full(n, 0 if kind == "zeros" else 1, np.int64)
            return {"nodes_visited": c, "prims_tested": c.copy()}
        if spec["check"] == "offset_robust":
            return case["args"][0].copy() if kind == "echo" else np.zeros_like(case["args"][0])
        if spec["check"] == "shared_edge":
            shape = (len(p["t_edge"]), 2)
        elif "value" in p:
            shape = np.shape(p["value"])
        else:
            shape = (int(p["width"]) * int(p["height"]) * int(p["spp"]), 2)
        fill = {"zeros": 0.0, "miss": np.inf, "hit": 1.0, "echo": 0.5}[kind]
        return np.full(shape, fill)
    if spec["kind"] == "ignore":
        return np.zeros(())
    exp = np.asarray(spec["value"])
    if kind == "echo":
        a = next((x for x in case["args"] if isinstance(x, np.ndarray)), None)
        if a is not None and a.shape == exp.shape:
            return a.copy()
    if exp.dtype.kind == "b":
        return np.full(exp.shape, kind == "hit")
    if exp.dtype.kind in "iu":
        return np.full(exp.shape, -1 if kind == "miss" else 0)
    return np.full(exp.shape, {"zeros": 0.0, "miss": np.inf, "hit": 1.0, "echo": 0.0}[kind])


def _trivial_fields(case, kind):
    fields = {}
    for spec in case["expect"]:
        if spec["field"] != "*":
            fields[spec["field"]] = _trivial_value(spec, case, kind)
    return fields


@pytest.mark.parametrize("kind", ["zeros", "miss", "hit", "echo"])
@pytest.mark.parametrize("ex", list(EXERCISES))
def test_trivial_answers_score_nothing(ex, kind):
    """Always miss, always hit, zeros, the input echoed back (with fake stats where there are stats):
    no credit on any public or hidden case, under several seeds."""
    from autograder.compare import exercise_score
    public = C.public_cases(ex)
    pres = [compare_case(c, _trivial_fields(c, kind)) for c in public]
    assert [c["name"] for c, r in zip(public, pres) if r["score"] > 0] == []
    share = CHAPTERS[EXERCISES[ex].chapter].hidden_share
    for seed in (1, 2, 3):
        hidden = C.hidden_cases(ex, seed)
        hres = [compare_case(c, _trivial_fields(c, kind)) for c in hidden]
        assert [c["name"] for c, r in zip(hidden, hres) if r["score"] > 0] == [], seed
        assert exercise_score(pres, public, hres, hidden, EXERCISES[ex].points, share) == 0


def test_where_masks_come_from_the_expected_values_only():
    """u and v are compared wherever the expected t is a hit, whatever t the learner returned."""
    case = next(c for c in C.public_cases("intersect_triangle_mt") if c["name"] == "barycentric order")
    t, u, v = (np.asarray(s["value"]) for s in case["expect"])
    r = compare_case(case, {"t": np.full_like(t, np.inf), "u": u.copy(), "v": v.copy()})
    assert r["score"] == 0 and not r["ok"]
    r = compare_case(case, {"t": t.copy(), "u": np.zeros_like(u), "v": v.copy()})
    assert 0 < r["score"] < 1 and any(m.startswith("u:") for m in r["messages"])


# ---------------------------------------------------------------- hidden cases a lookup table cannot pass

def _fingerprint(x, h):
    """Feed what a function receives into a hash, as a learner looking up answers would."""
    import dataclasses
    if isinstance(x, np.ndarray):
        h.update(str((x.dtype, x.shape)).encode()); h.update(np.ascontiguousarray(x).tobytes())
    elif dataclasses.is_dataclass(x):
        for f in dataclasses.fields(x):
            _fingerprint(getattr(x, f.name), h)
    elif callable(x) and not isinstance(x, type):
        _fingerprint(np.asarray(x(np.array([0]), np.array([0]))), h)  # probe the intersector
    elif isinstance(x, type):
        h.update(x.__name__.encode())
    else:
        h.update(repr(x).encode())


def _key(args, kwargs):
    import hashlib
    h = hashlib.sha256()
    for a in args:
        _fingerprint(a, h)
    for k in sorted(kwargs):
        h.update(k.encode()); _fingerprint(kwargs[k], h)
    return h.hexdigest()


def _lookup_learner(ex):
    """A 'solution' that answers from a table of the public cases' reference answers, keyed by a
    hash of its inputs, and gives up on anything else."""
    from autograder.runcase import build_args
    from autograder.selfcheck import _classes, reference
    table = {}
    for case in C.public_cases(ex):
        args, kwargs = build_args(case, _classes(ex))
        key = _key(args, kwargs)
        args, kwargs = build_args(case, _classes(ex))
        table[key] = reference(ex)(*args, **kwargs)

    def fn(*args, **kwargs):
        key = _key(args, kwargs)
        if key not in table:
            raise ValueError("not in my table")
        return table[key]
    return fn


@pytest.mark.parametrize("ex", list(EXERCISES))
def test_a_lookup_table_of_public_answers_passes_no_hidden_case(ex):
    from autograder.runcase import call_case
    from autograder.selfcheck import _classes
    fn = _lookup_learner(ex)

    def score(case):
        fields, notes, error, _ = call_case(fn, case, _classes(ex))
        return compare_case(case, fields, error, notes)["score"]
    with np.errstate(all="ignore"):
        assert all(score(c) == 1 for c in C.public_cases(ex)), "the table reproduces the public answers"
        for seed in (1, 2, 3, 4, 5):
            assert [c["name"] for c in C.hidden_cases(ex, seed) if score(c) > 0] == [], seed


def test_no_hidden_case_has_a_public_cases_arguments():
    for ex in EXERCISES:
        public = {json.dumps(C.encode([c["args"], c["kwargs"]]), sort_keys=True) for c in C.public_cases(ex)}
        for seed in (1, 2, 3, 4, 5):  # the seeds the lookup test above generates too
            same = [c["name"] for c in C.hidden_cases(ex, seed)
                    if json.dumps(C.encode([c["args"], c["kwargs"]]), sort_keys=True) in public]
            assert not same, (ex, seed, same)


def test_hidden_feedback_is_neutral_and_shows_no_numbers():
    from autograder.compare import DIAGNOSIS_SEP, hidden_feedback
    for ex in EXERCISES:
        hidden = C.hidden_cases(ex, 1)
        text = hidden_feedback(hidden, [{"ok": False}] * len(hidden))
        assert DIAGNOSIS_SEP not in text and "dtype" not in text
        assert not any(ch.isdigit() for ch in text.replace("float32", "").replace("float64", "").split("(", 1)[1]), text
    assert hidden_feedback(hidden, [{"ok": True}] * len(hidden)).endswith("pass")
