"""The Gradescope package end to end: build the zip, run its setup.sh's install steps into a
temporary environment, and its run_autograder against a simulated /autograder root, in both
isolation modes a container may offer (namespaces, or only a uid of its own)."""
from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

FIX = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIX))
import make_fixtures as MF  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEED = 424242


@pytest.fixture(scope="module")
def package():
    # not under pytest's temporary folder (mode 700): the uid mode's learner uid must reach the venv,
    # as it reaches /autograder/venv in Gradescope's container
    import tempfile
    d = Path(tempfile.mkdtemp(prefix="gradescope-test-"))
    os.chmod(d, 0o755)
    yield from _package(d)
    shutil.rmtree(d, ignore_errors=True)


def _package(d: Path):
    zpath = d / "autograder.zip"
    r = subprocess.run([sys.executable, "-m", "autograder", "gradescope", "build", "--out", str(zpath)], cwd=ROOT,
                       env=dict(os.environ, AUTOGRADER_HIDDEN_SEED=str(SEED)), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    root = d / "autograder"
    (root / "source").mkdir(parents=True)
    with zipfile.ZipFile(zpath) as z:
        z.extractall(root / "source")
        modes = {i.filename: i.external_attr >> 16 for i in z.infolist()}
    for f in ("setup.sh", "run_autograder"):
        os.chmod(root / "source" / f, modes[f] & 0o777)
    env = dict(os.environ, AUTOGRADER_SKIP_APT="1", AUTOGRADER_VENV=str(root / "venv"))
    r = subprocess.run(["bash", str(root / "source" / "setup.sh")], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    shutil.copy(root / "source" / "run_autograder", root / "run_autograder")
    yield {"zip": zpath, "root": root, "modes": modes}


def run(package, notebook: Path | None, isolation: str | None = None) -> dict:
    root = package["root"]
    shutil.rmtree(root / "submission", ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    (root / "submission").mkdir()
    if notebook is not None:
        shutil.copy(notebook, root / "submission" / notebook.name)
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOGRADER")}
    env.update(AUTOGRADER_ROOT=str(root), **({"AUTOGRADER_ISOLATION": isolation} if isolation else {}))
    r = subprocess.run(["bash", str(root / "run_autograder")], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((root / "results" / "results.json").read_text())


def valid(res: dict) -> None:
    """The fields Gradescope's results.json format documents, with their types."""
    assert isinstance(res["score"], (int, float)) and res.get("visibility") in ("visible", "hidden", "after_due_date",
                                                                                  "after_published")
    assert isinstance(res["tests"], list) and isinstance(res.get("output", ""), str)
    for t in res["tests"]:
        assert isinstance(t["name"], str) and isinstance(t["output"], str) and t["visibility"] == "visible"
        assert isinstance(t["score"], (int, float)) and isinstance(t["max_score"], (int, float))
        assert 0 <= t["score"] <= t["max_score"]
    assert abs(res["score"] - sum(t["score"] for t in res["tests"])) < 1e-6


def test_the_zip_has_gradescopes_layout(package):
    names = set(package["modes"])
    assert {"setup.sh", "run_autograder", "grading.json", "course/pyproject.toml", "course/autograder/grade.py",
            "course/solutions/render.py", "course/assets/cases/02_spheres.json"} <= names
    assert package["modes"]["setup.sh"] & stat.S_IXUSR and package["modes"]["run_autograder"] & stat.S_IXUSR
    assert json.loads(zipfile.ZipFile(package["zip"]).read("grading.json")) == {"hidden_seed": SEED}
    assert not [n for n in names if n.startswith(("course/tests", "course/.venv", "course/build"))]


@pytest.mark.parametrize("isolation", ["namespaces", "uid"])
def test_solved_gets_full_marks_and_shipped_zero(package, tmp_path, isolation):
    solved = MF.chapter_notebook(tmp_path / "solved" / "02_spheres.ipynb", "02_spheres", "solved")
    res = run(package, solved, isolation)
    valid(res)
    assert res["score"] == sum(t["max_score"] for t in res["tests"]) > 0, res
    hidden = [m.groups() for t in res["tests"] for m in [re.search(r"hidden cases: (\d+) of (\d+) pass", t["output"])] if m]
    assert hidden and all(a == b != "0" for a, b in hidden), res   # graded with the seed, all pass
    res = run(package, ROOT / "chapters" / "02_spheres" / "02_spheres.ipynb", isolation)
    valid(res)
    assert res["score"] == 0 and all("not implemented yet" in t["output"] for t in res["tests"])


def test_a_broken_or_missing_notebook_gets_a_clear_message(package, tmp_path):
    bad = tmp_path / "03_triangles.ipynb"
    bad.write_text("{ this is not json")
    res = run(package, bad)
    valid(res)
    assert res["score"] == 0 and "not a readable notebook" in res["output"]
    res = run(package, None)
    valid(res)
    assert res["score"] == 0 and "no notebook" in res["output"]


def test_learner_code_cannot_read_the_seed_or_the_grader_without_namespaces(package, tmp_path):
    """In the uid mode (no namespaces), learner code sees the container's files, but not the
    grader's: the seed, the course's case generators, the grader's environment."""
    root = package["root"]
    spy = ("import os, glob\n"
           "def intersect_sphere(origins, directions, centers, radii, t_min=1e-3, t_max=np.inf):\n"
           "    found = []\n"
           f"    for p in [{str(root / 'source' / 'grading.json')!r}, {str(root / 'source' / 'course' / 'autograder' / 'cases.py')!r}]"
           " + glob.glob('/proc/*/environ'):\n"
           "        try:\n"
           "            found.append(p + ':' + open(p).read()[:2000])\n"
           "        except OSError:\n"
           "            pass\n"
           "    print('FOUND', found)\n"
           "    return np.full(np.shape(origins)[:-1], -1.0)\n")
    cells = {ex: MF.stub_source(ex) for ex in ("intersect_sphere_naive", "nearest_sphere", "sphere_normals")}
    nb = MF.notebook(tmp_path / "02_spheres.ipynb", [("intersect_sphere", spy)] + list(cells.items()))
    res = run(package, nb, "uid")
    text = json.dumps(res)
    assert "FOUND" in text                        # the spy ran and its output is shown
    assert str(SEED) not in text and "hidden_seed" not in text and "def _intersect_sphere" not in text
