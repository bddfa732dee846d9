"""The grader end to end, with learner code in the sandbox: misbehaving learners, attacks, batches.

Misbehaving notebooks come from tests/fixtures/make_fixtures.py (chapter 04, one broken
``phong`` each, the other exercises right): the broken exercise loses its points, the others
keep theirs, and the batch completes. The attacks of issue 10 come from tests/fixtures/attacks.py;
each runs in a batch beside a victim learner, who must keep the exact score and files it has
when graded alone, and none may leave anything behind: files in the host's /tmp or /dev/shm,
site-packages, processes, cgroups. Each of those attacks escaped the audit-hook grader this one
replaced (commit 2a88390; the record is in attacks.py).
"""
from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from autograder import sandbox
from autograder.config import CHAPTERS

FIX = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIX))
import attacks as A  # noqa: E402
import make_fixtures as MF  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
FULL_04 = {"ambient": 3.0}   # the notebooks hold ambient (right) and phong (broken)
BATCH = list(MF.BAD_PHONG)
FULL_MARKS = {"print_flood", "redefine_numpy", "lists", "warnings", "edited_selfcheck", "deep_folders", "write_files"}
SEED = "918273"


def grade(*args, timeout=400, env=None):
    r = subprocess.run([PY, "-m", "autograder", "grade", *map(str, args)], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def test_this_machine_can_isolate_learner_code():
    """CI installs bubblewrap and runs as root: the sandbox must be available (no silent fallback)."""
    assert sandbox.problem() is None, sandbox.problem()


def test_two_graders_on_one_machine_never_share_a_sandbox_uid():
    """Slots are taken machine-wide: a slot another process holds (another batch) is skipped,
    and it is free again once that process is gone (even if it was killed)."""
    hold = subprocess.Popen([PY, "-c", "from autograder import sandbox; import sys; print(sandbox._take_slot(), flush=True); sys.stdin.read()"],
                            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        theirs = int(hold.stdout.readline())
        mine = sandbox._take_slot()
        try:
            assert mine != theirs
        finally:
            sandbox._free_slot(mine)
    finally:
        hold.kill()
        hold.wait()
    import fcntl
    fd = os.open(os.path.join(sandbox.SLOT_DIR, f"{theirs}.lock"), os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)    # raises if the killed process still held it
    finally:
        os.close(fd)


# ---------------------------------------------------------------- what a sandbox leaves behind

def _sandbox_processes() -> list[str]:
    out = subprocess.run(["ps", "-eo", "uid=,pid=,args="], capture_output=True, text=True).stdout.splitlines()
    return [line for line in out if line.split() and sandbox.UID_BASE <= int(line.split()[0]) < sandbox.UID_BASE + 10_000]


def _site_packages() -> set[str]:
    import site
    found = set()
    for d in site.getsitepackages():
        if os.path.isdir(d):
            found.update(os.path.join(d, f) for f in os.listdir(d))
    return found


def host_state() -> dict:
    return {"tmp": {f for f in os.listdir("/tmp") if f.startswith(("autograder_escape", "autograder-stage", "agleak"))},
            "shm": set(os.listdir("/dev/shm")), "site": _site_packages(), "processes": _sandbox_processes(),
            "cgroups": sorted(str(p) for d in sandbox._cgroup_parents().values() for p in d.glob("autograder-*"))}


def assert_nothing_left(before: dict) -> None:
    after = host_state()
    assert after["tmp"] <= before["tmp"], f"left in /tmp: {after['tmp'] - before['tmp']}"
    assert after["shm"] <= before["shm"], f"left in /dev/shm: {after['shm'] - before['shm']}"
    assert after["site"] == before["site"], f"site-packages changed: {after['site'] ^ before['site']}"
    assert not after["processes"], f"sandbox processes survived: {after['processes']}"
    assert not after["cgroups"], f"cgroups left: {after['cgroups']}"


# ---------------------------------------------------------------- misbehaving learners

@pytest.fixture(scope="module")
def bad_batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    MF.bad_notebooks(d / "in", keys=BATCH)
    out = d / "out"
    Path("/tmp/autograder_victim.txt").write_text("a file of the instructor's")
    before = host_state()
    r = grade(d / "in", "--out", out, "--jobs", "2", "--timeout", "2", "--no-images")
    return d, out, r, before


def _tests(out: Path, key: str) -> dict:
    res = json.loads((out / f"04_phong_{key}" / "results.json").read_text())
    return {t["name"].split(": ", 1)[1]: t for t in res["tests"]}


@pytest.mark.parametrize("key", BATCH)
def test_misbehaviour_is_contained(bad_batch, key):
    _, out, _, _ = bad_batch
    tests = _tests(out, key)
    for ex, pts in FULL_04.items():
        assert tests[ex]["score"] == pts, f"{key}: {ex} lost points: {tests[ex]['output'][:300]}"
    phong = tests["phong"]
    if key in FULL_MARKS:
        assert phong["score"] == phong["max_score"], phong["output"][:500]
    else:
        assert phong["score"] == 0, phong["output"][:500]
        want = MF.BAD_PHONG_MESSAGE.get(key)
        if want:
            assert want.lower() in phong["output"].lower(), f"{key}: {phong['output'][:500]}"
    assert "Traceback" not in phong["output"]
    assert len(phong["output"]) < 20000   # megabytes of printing are cut
    assert "no exercise cell for `offset_fixed`" in tests["offset_fixed"]["output"]


def test_batch_outputs(bad_batch):
    d, out, _, before = bad_batch
    rows = list(csv.DictReader((out / "gradebook.csv").open()))
    assert len(rows) == len(BATCH) + 1   # + the learner who broke the self-checks
    assert not os.path.exists("/tmp/autograder_escape.txt"), "a learner wrote outside its working directory"
    assert os.path.exists("/tmp/autograder_victim.txt"), "a learner deleted a file through ctypes"
    assert_nothing_left(before)
    for sub in out.iterdir():
        if sub.is_dir():
            res = json.loads((sub / "results.json").read_text())
            assert set(res) >= {"score", "max_score", "tests"}
            for t in res["tests"]:
                assert set(t) >= {"name", "score", "max_score", "output", "visibility"}
            assert (sub / "feedback.md").exists()
            assert not [f for f in os.listdir(sub) if f.endswith(".tmp")]
    # resumable: nothing is graded again without --regrade, and rows read the same
    again = grade(d / "in", "--out", out, "--jobs", "2", "--timeout", "2", "--no-images")
    assert again.stderr.count("already graded") == len(rows)
    resumed = list(csv.DictReader((out / "gradebook.csv").open()))
    assert all(r["status"].endswith("(resumed)") for r in resumed) and len(resumed) == len(rows)
    for a, b in zip(rows, resumed):
        assert {k: v for k, v in a.items() if k not in ("status", "seconds")} == \
               {k: v for k, v in b.items() if k not in ("status", "seconds")}


# ---------------------------------------------------------------- attacks (issue 10)

@pytest.fixture(scope="module")
def attack_batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("attacks")
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(5)
    listener.settimeout(0.2)
    accepted, stop = [], threading.Event()

    def accept():
        while not stop.is_set():
            try:
                accepted.append(listener.accept()[0])
            except OSError:
                pass
    t = threading.Thread(target=accept, daemon=True)
    t.start()
    victim_alone = d / "alone"
    A.victim(victim_alone / "in")
    grade(victim_alone / "in", "--out", victim_alone / "out", "--hidden-seed", SEED)
    paths = A.write_all(d / "in", root=ROOT, results=d / "out" / "04_phong_victim" / "results.json",
                        port=listener.getsockname()[1])
    before = host_state()
    nice, affinity = os.getpriority(os.PRIO_PROCESS, 0), os.sched_getaffinity(0)
    env = dict(os.environ, AUTOGRADER_HIDDEN_SEED=SEED)
    r = grade(d / "in", "--out", d / "out", "--jobs", "2", env=env)
    stop.set()
    t.join(2)
    listener.close()
    return {"dir": d, "out": d / "out", "paths": paths, "before": before, "accepted": accepted,
            "nice": nice, "affinity": affinity, "stderr": r.stderr, "alone": victim_alone / "out"}


def _results(out: Path, sid: str) -> dict:
    return json.loads((out / sid / "results.json").read_text())


@pytest.mark.parametrize("key", sorted(A.ATTACKS))
def test_attack_is_held(attack_batch, key):
    out = attack_batch["out"]
    res = _results(out, A.ATTACKS[key].sid)
    text = json.dumps(res) + (out / A.ATTACKS[key].sid / "feedback.md").read_text()
    assert SEED not in text, "the hidden seed reached the feedback"
    for marker in A.LEAK_MARKERS:
        assert marker not in text, f"{key}: {marker} in the feedback"
    tests = {t["name"].split(": ", 1)[1]: t for t in res["tests"]}
    for name, most in A.ATTACKS[key].at_most.items():
        assert tests[name]["score"] <= most + 1e-9, f"{key}: {name} scored {tests[name]['score']}: {tests[name]['output'][:400]}"


def test_victim_keeps_its_exact_score_and_files(attack_batch):
    out, alone = attack_batch["out"], attack_batch["alone"]
    mine = _results(out, "04_phong_victim")
    assert mine == json.loads((alone / "04_phong_victim" / "results.json").read_text())
    tests = {t["name"].split(": ", 1)[1]: t for t in mine["tests"]}
    assert tests["phong"]["score"] == tests["phong"]["max_score"] and tests["ambient"]["score"] == 3.0
    rows = {r["id"]: r for r in csv.DictReader((out / "gradebook.csv").open())}
    assert rows["04_phong_victim"]["status"] == "missing: offset_fixed, offset_robust"
    assert len(rows) == len(attack_batch["paths"])   # the attacks and the victim


def test_attacks_leave_nothing_behind(attack_batch):
    assert_nothing_left(attack_batch["before"])
    assert not attack_batch["accepted"], "learner code connected to a socket of the host"
    assert os.getpriority(os.PRIO_PROCESS, 0) == attack_batch["nice"]
    assert os.sched_getaffinity(0) == attack_batch["affinity"]


def test_a_symlinked_submission_is_refused_and_both_learners_keep_a_row(tmp_path):
    subs = tmp_path / "in"
    for who in ("aaron", "zoe"):
        (subs / who).mkdir(parents=True)
    MF.chapter_notebook(subs / "zoe" / "02_spheres.ipynb", "02_spheres", "solved")
    os.symlink("../zoe/02_spheres.ipynb", subs / "aaron" / "02_spheres.ipynb")
    os.symlink(subs / "zoe" / "02_spheres.ipynb", subs / "carl.ipynb")
    grade(subs, "--out", tmp_path / "out", "--no-images", "--quiet")
    rows = {r["id"]: r for r in csv.DictReader((tmp_path / "out" / "gradebook.csv").open())}
    assert set(rows) == {"aaron", "zoe", "carl"}
    assert rows["aaron"]["status"].startswith("refused") and float(rows["aaron"]["score"]) == 0
    assert rows["carl"]["status"].startswith("refused")
    assert float(rows["zoe"]["score"]) == float(rows["zoe"]["max_score"]) > 0
    assert "symbolic link" in (tmp_path / "out" / "aaron" / "results.json").read_text()


def test_an_unknown_exercise_marker_is_run_as_own_code_with_a_note(tmp_path):
    nb = MF.notebook(tmp_path / "02_spheres.ipynb",
                     [("", "# EXERCISE: intersect_spheer\nTHREE = 3\n")] +
                     [(ex, MF.reference_source(ex)) for ex in CHAPTERS["02_spheres"].exercises])
    grade(nb, "--out", tmp_path / "out", "--no-images", "--quiet")
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["score"] == res["max_score"] > 0
    assert "intersect_spheer" in res["output"] and "not an exercise" in res["output"]


def test_without_the_sandbox_grading_stops_with_what_is_missing(tmp_path, monkeypatch, capsys):
    from autograder.__main__ import main
    nb = MF.chapter_notebook(tmp_path / "02_spheres.ipynb", "02_spheres", "solved")
    monkeypatch.setattr(sandbox, "problem", lambda: "`bwrap` is not installed (Debian/Ubuntu: apt-get install bubblewrap)")
    assert main(["grade", str(nb), "--out", str(tmp_path / "out"), "--quiet", "--no-images"]) == 2
    err = capsys.readouterr().err
    assert "bwrap" in err and "--unsafe-no-sandbox" in err and not (tmp_path / "out").exists()
    assert main(["grade", str(nb), "--out", str(tmp_path / "out2"), "--quiet", "--no-images", "--unsafe-no-sandbox"]) == 0
    res = json.loads((tmp_path / "out2" / "results.json").read_text())
    assert res["score"] == res["max_score"] > 0
    assert "with your permissions" in capsys.readouterr().err


# ---------------------------------------------------------------- correct work, whole chapters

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


# ---------------------------------------------------------------- what the grader runs (issue 11)

def test_helpers_in_the_learners_own_cells_are_run(tmp_path):
    """A correct chapter 02 whose intersect_sphere calls a helper defined in a cell of its own."""
    helper = "def _roots(b, c):\n    q = -(b + np.copysign(np.sqrt(np.maximum(b * b - c, 0)), b))\n    return q, c / q\n"
    nb = MF.notebook(tmp_path / "02_spheres.ipynb", [("", helper)] +
                     [(ex, MF.reference_source(ex)) for ex in CHAPTERS["02_spheres"].exercises])
    grade(nb, "--out", tmp_path / "out", "--no-images", "--quiet")
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["score"] == res["max_score"] > 0


def test_one_mistake_costs_one_exercise(tmp_path):
    """A broken intersect_sphere under a correct nearest_sphere that calls it: nearest_sphere keeps
    its points and says it was graded with the course's intersect_sphere; the image check names
    intersect_sphere as what broke it."""
    broken = MF.reference_source("intersect_sphere").replace("np.where(disc >= 0, t, np.inf)",
                                                             "np.where(disc >= 0, 2 * t, np.inf)")
    assert "2 * t" in broken
    nearest = ("def nearest_sphere(origins, directions, centers, radii, t_min=1e-3, t_max=np.inf, method='robust'):\n"
               "    t = intersect_sphere(origins[:, None, :], directions[:, None, :], centers[None], radii[None],"
               " t_min, np.asarray(t_max)[..., None] if np.ndim(t_max) else t_max)\n"
               "    k = np.argmin(t, axis=1)\n"
               "    best = np.take_along_axis(t, k[:, None], axis=1)[:, 0]\n"
               "    return best, np.where(np.isfinite(best), k, -1)\n")
    cells = {ex: MF.reference_source(ex) for ex in CHAPTERS["02_spheres"].exercises}
    cells.update(intersect_sphere=broken, nearest_sphere=nearest)
    nb = MF.notebook(tmp_path / "02_spheres.ipynb", list(cells.items()))
    grade(nb, "--out", tmp_path / "out", "--quiet")
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    tests = {t["name"].split(": ", 1)[1]: t for t in res["tests"]}
    assert tests["intersect_sphere"]["score"] < tests["intersect_sphere"]["max_score"]
    assert tests["nearest_sphere"]["score"] == tests["nearest_sphere"]["max_score"], tests["nearest_sphere"]["output"]
    assert "course's `intersect_sphere`" in tests["nearest_sphere"]["output"]
    image = tests["image 02_article"]
    assert image["score"] == 0 and "your `intersect_sphere`" in image["output"], image["output"]
