"""Batch-level behaviour of the grader: ids, the output folder, the gradebook's status column,
resuming, the hidden-seed warning.

Most tests replace ``grade_submission`` by a fake that returns a report instantly (the batch
code is what is tested); one test grades a small .py submission for real (a few seconds)."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

from autograder import grade as G
from autograder.__main__ import main
from autograder.config import LIMITS


def _report(path, chapter=None, hidden_seed=None, limits=LIMITS, exercises=None, images=True, **exs):
    """A report as grade_submission returns it; ``exs``: name -> (status, problem messages of its cases)."""
    path = Path(path)
    score = float(len(path.read_bytes()) % 7) if path.exists() else 0.0
    rep = {"submission": str(path), "chapter": chapter or "01_rays", "notes": [], "tests": [],
           "score": score, "max_score": 10.0, "seconds": 0.01, "images": {}, "exercises": {}}
    for name, (status, msgs) in (exs or {"pixel_samples": ("graded", [])}).items():
        rep["exercises"][name] = {"name": name, "status": status, "score": 0.0, "max_score": 5.0,
                                  "hidden_passed": 0, "hidden_total": 0, "feedback": [], "problems": [],
                                  "public": [{"name": f"case {i}", "score": 0.0, "ok": not m, "messages": [m] if m else [],
                                              "hint": "", "info": [], "output": ""} for i, m in enumerate(msgs)]}
    return rep


@pytest.fixture
def fake(monkeypatch):
    """grade_submission replaced by an instant fake; returns the list of graded file names."""
    calls = []

    def fake_grade(path, chapter=None, hidden_seed=None, limits=LIMITS, exercises=None, images=True, isolate=True):
        calls.append(Path(path).name)
        return _report(path, chapter, hidden_seed, limits, exercises, images)
    monkeypatch.setattr(G, "grade_submission", fake_grade)
    return calls


def _rows(out: Path) -> list[dict]:
    return list(csv.DictReader((out / "gradebook.csv").open()))


# ---------------------------------------------------------------- 1, 2: ids

def test_ids_are_unique_against_every_id_and_the_plain_stem_is_kept(tmp_path, fake):
    d = tmp_path / "in"
    d.mkdir()
    for name, body in [("alice.ipynb", "x"), ("alice-2.ipynb", "xx"), ("alice.py", "xxx")]:
        (d / name).write_text(body)
    subs = G.find_submissions([str(d)])
    ids = {p.name: sid for sid, p in subs}
    assert ids == {"alice-2.ipynb": "alice-2", "alice.ipynb": "alice", "alice.py": "alice-3"}
    assert G.find_submissions([str(d)]) == subs   # deterministic
    rows = G.grade_batch([str(d)], str(tmp_path / "out"), progress=False)
    assert sorted(r["id"] for r in rows) == ["alice", "alice-2", "alice-3"]
    assert not any(r["status"].endswith("(resumed)") for r in rows)
    for r in rows:   # every row has the score of its own file
        assert r["score"] == float(len(Path(r["path"]).read_bytes()) % 7)
        res = json.loads((tmp_path / "out" / r["id"] / "results.json").read_text())
        assert res["extra_data"]["submission"] == Path(r["path"]).name


def test_ids_keep_unique_stems_even_when_a_duplicate_comes_first(tmp_path):
    for sub in ("x", "y", "z"):
        (tmp_path / sub).mkdir()
    (tmp_path / "x" / "alice.py").write_text("")
    (tmp_path / "y" / "alice.py").write_text("")
    (tmp_path / "z" / "alice-2.py").write_text("")
    subs = G.find_submissions([str(tmp_path / s) for s in ("x", "y", "z")])
    assert [(sid, p.parent.name) for sid, p in subs] == [("alice", "x"), ("alice-3", "y"), ("alice-2", "z")]


def test_an_id_never_names_a_file_of_the_batch(tmp_path, fake):
    d = tmp_path / "in"
    d.mkdir()
    (d / "gradebook.csv.ipynb").write_text("a")
    (d / "bob.ipynb").write_text("b")
    out = tmp_path / "out"
    assert main(["grade", str(d), "--out", str(out), "--quiet", "--hidden-seed", "1"]) == 0
    assert (out / "gradebook.csv").is_file()
    rows = _rows(out)
    assert len(rows) == 2 and "gradebook.csv" not in {r["id"] for r in rows}
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]
    for r in rows:
        assert (out / r["id"] / "results.json").is_file()


def test_ids_are_safe_folder_names(tmp_path):
    for name in ("..py", "...py", ".hidden.py", "a\\b.py", "GRADEBOOK.CSV.py"):
        (tmp_path / name).write_text("")
    subs = G.find_submissions([str(tmp_path / n) for n in ("..py", "...py", ".hidden.py", "a\\b.py", "GRADEBOOK.CSV.py")])
    ids = [sid for sid, _ in subs]
    assert len(set(ids)) == len(ids) == 5
    for sid in ids:
        assert sid not in (".", "..", "") and not sid.startswith(".") and "/" not in sid and "\\" not in sid
        assert sid.lower() != "gradebook.csv"


# ---------------------------------------------------------------- 3: status

def test_status_summarises_what_went_wrong():
    rep = _report("nothing", pixel_samples=("graded", ["time limit (2 s for the exercise) exceeded: endless loop?",
                                                       "not run: case x: time limit (2 s for the exercise) exceeded"]),
                  primary_rays=("graded", ["the Python process ended with a segmentation fault (SIGSEGV) during this case"]),
                  ambient=("missing", []), phong=("graded", ["expected 4, got 6"]),
                  reflect=("graded", ["the process was killed (memory limit or time limit)"]),
                  refract=("syntax", []), schlick=("not_implemented", []))
    s = G.batch_status(rep)
    assert s == ("timeout: pixel_samples; killed: reflect; crash: primary_rays; syntax: refract; "
                 "missing: ambient; not_implemented: schlick")
    assert G.batch_status(_report("nothing", phong=("graded", ["expected 4, got 6"]))) == "ok"
    rep = _report("nothing", **{f"ex{i}": ("missing", []) for i in range(80)})
    rep["notes"] = ["a long note " * 50]
    assert len(G.batch_status(rep)) < 200 and G.batch_status(rep).startswith("missing: ex0, ex1")


def test_status_of_a_real_submission_with_a_timeout_and_a_crash(tmp_path):
    sub = tmp_path / "carol.py"
    sub.write_text("import numpy as np\n\n"
                   "def intersect_sphere_naive(origins, directions, centers, radii, t_min=1e-3, t_max=np.inf):\n"
                   "    while True:\n        pass\n\n"
                   "def intersect_sphere(origins, directions, centers, radii, t_min=1e-3, t_max=np.inf):\n"
                   "    import os, signal\n    os.kill(os.getpid(), signal.SIGSEGV)\n")
    out = tmp_path / "out"
    rows = G.grade_batch([str(tmp_path)], str(out), "02", limits=G.limits_with(1.0), progress=False, images=False)
    assert rows[0]["status"].startswith("timeout: intersect_sphere_naive; crash: intersect_sphere; missing: "), rows[0]
    assert _rows(out)[0]["status"] == rows[0]["status"]
    assert len(rows[0]["status"]) < 200


# ---------------------------------------------------------------- 4: resume

def test_resume_regrades_when_the_submission_or_the_settings_change(tmp_path, fake):
    d = tmp_path / "in"
    d.mkdir()
    (d / "alice.py").write_text("a")
    (d / "bob.py").write_text("b")
    out = str(tmp_path / "out")

    def batch(**kw):
        fake.clear()
        args = dict(chapter="01", hidden_seed=5, limits=G.limits_with(4.0), progress=False)
        args.update(kw)
        rows = G.grade_batch([str(d)], out, **args)
        return sorted(fake), {r["id"]: r["status"] for r in rows}

    assert batch()[0] == ["alice.py", "bob.py"]
    assert batch() == ([], {"alice": "ok (resumed)", "bob": "ok (resumed)"})
    (d / "alice.py").write_text("a changed")
    assert batch() == (["alice.py"], {"alice": "ok", "bob": "ok (resumed)"})
    assert batch(hidden_seed=6)[0] == ["alice.py", "bob.py"]
    assert batch(hidden_seed=6)[0] == []
    assert batch(hidden_seed=6, chapter="02")[0] == ["alice.py", "bob.py"]
    assert batch(hidden_seed=6, chapter="02", limits=G.limits_with(9.0))[0] == ["alice.py", "bob.py"]
    assert batch(hidden_seed=6, chapter="02", limits=G.limits_with(9.0), regrade=True)[0] == ["alice.py", "bob.py"]
    assert batch(hidden_seed=6, chapter="02", limits=G.limits_with(9.0))[0] == []
    rows = _rows(Path(out))
    assert float(rows[0]["score"]) == float(len(b"a changed") % 7)
    # the seed cannot be read back from what a learner gets: nothing in their folder depends on it
    assert "fingerprint" not in (Path(out) / "alice" / "results.json").read_text()
    assert sorted(os.listdir(Path(out) / "alice")) == ["feedback.md", "results.json"]


# ---------------------------------------------------------------- 5: hidden seed

def test_warns_once_without_a_hidden_seed(tmp_path, fake, capsys, monkeypatch):
    monkeypatch.delenv("AUTOGRADER_HIDDEN_SEED", raising=False)
    (tmp_path / "a.py").write_text("")
    (tmp_path / "b.py").write_text("")
    assert main(["grade", str(tmp_path / "a.py"), str(tmp_path / "b.py"), "--out", str(tmp_path / "o1"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("no hidden seed") == 1 and "public cases only" in err
    monkeypatch.setenv("AUTOGRADER_HIDDEN_SEED", "3")
    assert main(["grade", str(tmp_path / "a.py"), "--out", str(tmp_path / "o2"), "--quiet"]) == 0
    assert "no hidden seed" not in capsys.readouterr().err
    monkeypatch.delenv("AUTOGRADER_HIDDEN_SEED")
    cfg = tmp_path / "cfg.json"
    cfg.write_text('{"hidden_seed": 4}')
    assert main(["grade", str(tmp_path / "a.py"), "--out", str(tmp_path / "o3"), "--quiet", "--config", str(cfg)]) == 0
    assert "no hidden seed" not in capsys.readouterr().err


def test_help_recommends_the_environment_or_a_config_for_the_seed(capsys):
    with pytest.raises(SystemExit):
        main(["grade", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "AUTOGRADER_HIDDEN_SEED" in out and "--config" in out and "/proc" in out
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert "AUTOGRADER_HIDDEN_SEED" in readme
