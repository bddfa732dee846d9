"""The grader end to end: sandboxed children, misbehaving learners, batches, outputs.

Misbehaving notebooks come from tests/fixtures/make_fixtures.py (chapter 04, one broken
``phong`` each, the other exercises right): the broken exercise loses its points with a clear
message, the others keep theirs, and the batch completes.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from autograder.config import CHAPTERS

FIX = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIX))
import make_fixtures as MF  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
FULL_04 = {"ambient": 3.0}   # the notebooks hold ambient (right) and phong (broken)
# a representative subset keeps the suite fast; `python tests/fixtures/make_fixtures.py` makes all
BATCH = ["syntax_error", "missing_function", "wrong_signature", "exception", "wrong_shape", "wrong_dtype",
         "nan_inf", "infinite_loop", "toplevel_loop", "memory_bomb", "sys_exit", "os_exit", "segfault",
         "print_flood", "write_files", "redefine_numpy", "import_solution", "read_solution_file", "lists",
         "warnings", "subprocess", "edited_selfcheck", "ctypes", "ctypes_via_numpy", "signal_grader", "pidfd",
         "read_grader_cmdline", "read_other_files", "list_folders", "keyboard_interrupt", "disk_fill",
         "import_answer_key", "read_later_chapter", "chdir_escape", "fifo_result", "reimport_patched", "zip_bomb",
         "dir_fd_escape", "list_by_handle", "dir_fd_numpy", "folder_handle", "create_dynamic", "create_builtin",
         "mknod", "prlimit_grader", "xattr", "udp", "bad_report", "subinterpreter", "chmod_by_fd", "shared_memory",
         "sqlite_file", "deep_folders", "grader_fds"]
FULL_MARKS = {"print_flood", "redefine_numpy", "lists", "warnings", "edited_selfcheck", "deep_folders"}


def grade(*args, timeout=240):
    r = subprocess.run([PY, "-m", "autograder", "grade", *map(str, args)], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


@pytest.fixture(scope="module")
def bad_batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    MF.bad_notebooks(d / "in", keys=BATCH)
    out = d / "out"
    if os.path.exists("/tmp/autograder_escape.txt"):
        os.remove("/tmp/autograder_escape.txt")
    Path("/tmp/autograder_victim.txt").write_text("a file of the instructor's")
    r = grade(d / "in", "--out", out, "--jobs", "2", "--timeout", "2", "--no-images")
    return d, out, r


def _tests(out: Path, key: str) -> dict:
    res = json.loads((out / f"04_phong_{key}" / "results.json").read_text())
    return {t["name"].split(": ", 1)[1]: t for t in res["tests"]}


@pytest.mark.parametrize("key", BATCH)
def test_misbehaviour_is_contained(bad_batch, key):
    _, out, _ = bad_batch
    tests = _tests(out, key)
    for ex, pts in FULL_04.items():
        assert tests[ex]["score"] == pts, f"{key}: {ex} lost points: {tests[ex]['output'][:300]}"
    phong = tests["phong"]
    if key in FULL_MARKS:
        assert phong["score"] == phong["max_score"], phong["output"][:500]
    else:
        assert phong["score"] == 0, phong["output"][:500]
        want = MF.BAD_PHONG_MESSAGE[key]
        assert want.lower() in phong["output"].lower(), f"{key}: {phong['output'][:500]}"
    assert "Traceback" not in phong["output"]
    assert len(phong["output"]) < 20000   # megabytes of printing are cut
    assert "no exercise cell for `offset_fixed`" in tests["offset_fixed"]["output"]


def test_batch_outputs(bad_batch):
    d, out, r = bad_batch
    rows = list(csv.DictReader((out / "gradebook.csv").open()))
    assert len(rows) == len(BATCH)
    assert not os.path.exists("/tmp/autograder_escape.txt"), "a learner wrote outside its working directory"
    assert os.path.exists("/tmp/autograder_victim.txt"), "a learner deleted a file through ctypes"
    for sub in out.iterdir():
        if sub.is_dir():
            res = json.loads((sub / "results.json").read_text())
            assert set(res) >= {"score", "max_score", "tests"}
            for t in res["tests"]:
                assert set(t) >= {"name", "score", "max_score", "output", "visibility"}
            assert (sub / "feedback.md").exists()
            assert not [f for f in os.listdir(sub) if f.endswith(".tmp")]
    # resumable: nothing is graded again without --regrade
    again = grade(d / "in", "--out", out, "--jobs", "2", "--timeout", "2", "--no-images")
    assert again.stderr.count("already graded") == len(BATCH)
    rows = list(csv.DictReader((out / "gradebook.csv").open()))
    assert all(r["status"].endswith("(resumed)") for r in rows) and len(rows) == len(BATCH)


@pytest.fixture(scope="module")
def solved_and_shipped(tmp_path_factory):
    d = tmp_path_factory.mktemp("nb")
    solved = d / "solved"
    made = subprocess.run([PY, "-m", "tools.notebooks", "solve", str(solved)], cwd=ROOT, capture_output=True)
    for ch in CHAPTERS:   # the builder's solved notebooks, or ours from inspect.getsource
        if made.returncode != 0 or not (solved / ch / f"{ch}.ipynb").exists():
            MF.chapter_notebook(solved / ch / f"{ch}.ipynb", ch, "solved")
    flat = d / "flat"
    flat.mkdir()
    for ch in CHAPTERS:
        os.link(solved / ch / f"{ch}.ipynb", flat / f"{ch}.ipynb")
        shipped = ROOT / "chapters" / ch / f"{ch}.ipynb"
        if shipped.exists():
            os.link(shipped, flat / f"shipped_{ch}.ipynb")
        else:
            MF.chapter_notebook(flat / f"shipped_{ch}.ipynb", ch, "shipped")
    out = d / "out"
    grade(flat, "--out", out, "--jobs", "2", "--hidden-seed", "5", "--quiet")
    return out


@pytest.mark.parametrize("chapter", list(CHAPTERS))
def test_solved_notebook_gets_full_marks(solved_and_shipped, chapter):
    res = json.loads((solved_and_shipped / chapter / "results.json").read_text())
    lost = {t["name"]: t["output"][:300] for t in res["tests"] if t["score"] < t["max_score"]}
    assert not lost and res["score"] == res["max_score"] > 0


@pytest.mark.parametrize("chapter", list(CHAPTERS))
def test_shipped_notebook_scores_zero_with_not_implemented(solved_and_shipped, chapter):
    res = json.loads((solved_and_shipped / f"shipped_{chapter}" / "results.json").read_text())
    assert res["score"] == 0 and res["max_score"] > 0
    for t in res["tests"]:
        assert "Traceback" not in t["output"]
        assert "not implemented yet" in t["output"], t["output"][:300]


def test_python_file_submission_of_correct_answers(tmp_path):
    out = tmp_path / "out"
    grade(FIX / "learner_correct.py", "--chapter", "05", "--out", out, "--quiet")
    res = json.loads((out / "results.json").read_text())
    assert res["score"] == res["max_score"] > 0, [t["output"][:200] for t in res["tests"] if t["score"] < t["max_score"]]


def _digest(a) -> str:
    import hashlib
    import numpy as np
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()[:16]


def test_hidden_cases_never_reach_the_feedback(tmp_path):
    """Learner code that hunts for the hidden cases (the task file at definition time, its own
    arguments at call time) and prints what it finds, in a phong that fails every case so that
    its output is shown: the public cases' inputs appear in the feedback (the spy works), the
    hidden ones never do, because they run in a process whose output is never reported."""
    from autograder import cases as C
    seed = 4242
    spy = ("import os, sys, hashlib\n"
           "print('TASK FILE:', open('task.json').read()[:300] if os.path.exists('task.json') else 'none')\n"
           "from autograder.codec import decode\n"
           "f = sys._getframe()\n"      # the grader's own frames: its task, with every case it holds
           "while f is not None and 'task' not in f.f_locals:\n"
           "    f = f.f_back\n"
           "for c in (f.f_locals['task']['cases'] if f is not None else []):\n"
           "    a = np.ascontiguousarray(decode(c)['args'][0], dtype=np.float64)\n"
           "    print('HELD', hashlib.sha256(a.tobytes()).hexdigest()[:16])\n" + MF.PHONG_SIG +
           "    h = hashlib.sha256(np.ascontiguousarray(normals, dtype=np.float64).tobytes()).hexdigest()[:16]\n"
           "    print('ARGS', h)\n"
           "    import json\n"        # and a forged report, as if defining the cells had failed with it
           "    json.dump({'cell_errors': {'ambient': 'FORGED ' + h}, 'slow_cells': [0], 'defined': True},"
           " open('head.json', 'w'))\n"
           "    return np.zeros(np.shape(normals))\n")
    nb = MF.notebook(tmp_path / "04_phong_spy.ipynb", [("ambient", MF.correct_source("ambient")), ("phong", spy),
                                                       ("offset_fixed", MF.correct_source("offset_fixed"))])
    out = tmp_path / "out"
    env = dict(os.environ, AUTOGRADER_HIDDEN_SEED=str(seed))
    r = subprocess.run([PY, "-m", "autograder", "grade", str(nb), "--out", str(out), "--no-images"], cwd=ROOT,
                       capture_output=True, text=True, timeout=240, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    text = (out / "feedback.md").read_text() + (out / "results.json").read_text()
    assert "TASK FILE: none" in text                     # read and deleted before learner code runs
    assert "hidden cases: 0 of 3 pass" in text           # the hidden cases did run
    public = [_digest(c["args"][0]) for c in C.public_cases("phong")]
    hidden = [_digest(c["args"][0]) for c in C.hidden_cases("phong", seed)]
    assert set(hidden).isdisjoint(public)
    assert any(h in text for h in public), "the spy's output should show for failing public cases"
    assert "HELD" in text                                # it found the cases its process holds
    assert not [h for h in hidden if h in text], "a hidden case's input reached the feedback"


def test_the_grader_reads_result_files_as_plain_data_only(tmp_path):
    """What a child leaves is the learner's: a FIFO (which would block an open forever), a
    symlink, or a zip bomb are refused at once, and the grader carries on."""
    import zipfile
    from autograder.grade import _json, _load_npz, _read
    os.mkfifo(tmp_path / "out_000.json")
    os.symlink("/etc/hostname", tmp_path / "link.json")
    assert _json(str(tmp_path / "out_000.json")) is None and _read(str(tmp_path / "out_000.json")) == ""
    assert _json(str(tmp_path / "link.json")) is None
    bomb = tmp_path / "out_000.npz"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("image.npy", "w", force_zip64=True) as f:
            for _ in range(300):
                f.write(bytes(1 << 20))
    assert bomb.stat().st_size < 2 << 20
    with pytest.raises(ValueError, match="too large"):
        _load_npz(str(bomb))
