"""The learner release of a graded class (issue 14, ``python -m tools.release``).

One release is built per session, chapters 01-03 graded (the module fixture), and one with
every chapter graded. Truths: the course's own ``solutions`` (the reference bodies the search
must find there and nowhere in a release), the existing grader (shipped 0, solved full marks),
nbval on the release's notebooks, and a kernel run of one of them.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from autograder import grade as G
from autograder.config import CHAPTERS, EXERCISES
from autograder.public import public_cases
from tools import notebooks as nbt
from tools import release as R

ROOT = Path(__file__).resolve().parent.parent
GRADED = ("01_rays", "02_spheres", "03_triangles")
SEED = 918273


@pytest.fixture(scope="module")
def release(tmp_path_factory) -> Path:
    return R.build(tmp_path_factory.mktemp("release") / "course", GRADED)


# A Python that sees no installed copy of the course, as on a learner's machine: the development
# venv's editable install would otherwise answer for modules a release leaves out (autograder.truth).
NO_COURSE = """import sys
sys.meta_path[:] = [f for f in sys.meta_path
                    if not (getattr(f, "__module__", "") or type(f).__module__).startswith("__editable__")]
"""


def release_env(folder: Path) -> dict:
    """An environment whose Python (and its kernels) finds the release's packages, and no others."""
    site = folder.parent / "no_course_installed"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(NO_COURSE)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=f"{folder}{os.pathsep}{site}", PYTHONDONTWRITEBYTECODE="1")
    return env


def run_in(folder: Path, code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=folder, env=release_env(folder),
                          capture_output=True, text=True, timeout=120)


# --- what a release contains ----------------------------------------------------------------

def test_the_search_finds_every_graded_body_in_the_course_itself():
    found = R.find_reference_code(ROOT / "solutions", list(EXERCISES))
    assert {f.split(": ", 2)[1].split()[-1] for f in found} == set(EXERCISES)


def test_release_has_no_graded_reference_code_and_keeps_the_others(release):
    graded = R.graded_exercises(GRADED)
    assert graded == [n for n, e in EXERCISES.items() if e.chapter in GRADED] and len(graded) == 10
    assert R.find_reference_code(release, graded) == []
    others = [n for n in EXERCISES if n not in graded]
    kept = {f.split(": ", 2)[1].split()[-1] for f in R.find_reference_code(release / "solutions", others)}
    assert kept == set(others)


def test_library_code_working_out_a_graded_answer_is_left_out(release):
    """The traversal's float32 Moller-Trumbore pre-test (an answer of chapter 03) is not in a
    release grading chapter 03: every pair goes to the exact test, the learner's own. With
    chapter 03 not graded it stays, without its region markers."""
    course = (ROOT / "solutions" / "accel.py").read_text()
    assert "# answer 03_triangles:" in course and "det = e1[0] * p[0]" in course
    released = (release / "solutions" / "accel.py").read_text()
    assert "det = e1[0] * p[0]" not in released and "# answer" not in released
    assert "return np.arange(len(ray))" in released
    kept = R.strip_answers(course, ("01_rays",), "accel.py")
    assert "det = e1[0] * p[0]" in kept and "# answer" not in kept and "# end answer" not in kept
    for bad in ("# answer 03_triangles: x\n", "# end answer\n", "# answer 09_x: y\nz\n# end answer\n"):
        with pytest.raises(R.ReleaseError):
            R.strip_answers(bad, GRADED, "x.py")


def test_graded_exercises_are_stubs_that_keep_signature_and_docstring(release):
    import ast
    import inspect
    import importlib

    for name in R.graded_exercises(GRADED):
        ex = EXERCISES[name]
        tree = ast.parse((release / "solutions" / f"{ex.module}.py").read_text())
        node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)
        ref = getattr(importlib.import_module(f"solutions.{ex.module}"), name)
        assert ast.get_docstring(node) == inspect.getdoc(ref)
        assert ast.dump(node.args) == ast.dump(ast.parse(nbt.solution_source(ex.module, name)).body[0].args)
        assert len(node.body) == 3 and f"own({name!r}, {ex.chapter!r})" in ast.unparse(node.body[2])


def test_release_holds_public_cases_and_only_what_the_notebooks_import(release):
    files = {str(p.relative_to(release)) for p in release.rglob("*") if p.is_file()}
    assert {f for f in files if f.startswith("autograder/")} == {
        f"autograder/{m}.py" for m in ("__init__", "codec", "compare", "config", "errors", "extract",
                                       "public", "runcase", "selfcheck")}
    assert "pairs" in R.notebook_autograder_modules()       # kept where chapter 03 is not graded
    assert "assets/cases/pair_hits.json" in files
    for never in R.NEVER:
        assert f"autograder/{never}.py" not in files
    assert not [f for f in files if f.endswith((".pyc", ".zip")) or "__pycache__" in f or "egg-info" in f
                or f.startswith(("build/", ".git", "tests/", "tools/", "benchmarks/"))]
    for ch in CHAPTERS:
        case_file = f"assets/cases/{ch}.json"
        assert (release / case_file).read_bytes() == (ROOT / case_file).read_bytes()
        data = json.loads((release / case_file).read_text())
        assert all(c["public"] is True for cases in data["exercises"].values() for c in cases)
    text = "\n".join((release / f).read_text(errors="replace") for f in files if not f.endswith(".png"))
    for secret in ("AUTOGRADER_HIDDEN_SEED", "hidden_cases(", "def generate("):
        assert secret not in text
    pyproject = (release / "pyproject.toml").read_text()
    assert 'packages = ["solutions", "autograder"]' in pyproject and '"numpy>=1.24",' in pyproject
    assert "[project.optional-dependencies]" not in pyproject and "[tool.pytest" not in pyproject
    nb = json.loads((release / "chapters/02_spheres/02_spheres.ipynb").read_text())
    assert not [c for c in nb["cells"] if c.get("outputs") or nbt.CHECK_TAG in c["metadata"].get("tags", [])]


def test_every_chapter_graded_is_answer_free_and_deterministic(tmp_path):
    everything = tuple(CHAPTERS)
    a = R.build(tmp_path / "a", everything)
    assert R.find_reference_code(a, list(EXERCISES)) == []
    b = R.build(tmp_path / "b", everything)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert [f for f in files if (a / f).read_bytes() != (b / f).read_bytes()] == []


def test_bad_requests_are_refused_by_name(tmp_path, capsys):
    assert R.main(["--graded", "01,09", "--out", str(tmp_path / "x")]) == 2
    assert "'09'" in capsys.readouterr().err
    assert R.main(["--graded", " , ", "--out", str(tmp_path / "x")]) == 2
    assert "at least one chapter" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    assert R.main(["--graded", "02", "--out", str(tmp_path / "full")]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert R.parse_graded("3,1,02_spheres") == GRADED


# --- how a release behaves ------------------------------------------------------------------

def test_release_uses_its_own_packages_and_has_no_grader(release):
    r = run_in(release, "import importlib.util, solutions, autograder; print(solutions.__file__); "
                        "print(autograder.__file__); print(importlib.util.find_spec('autograder.compare').origin); "
                        f"print([m for m in {sorted(R.NEVER | set(R.ANSWERS))} if importlib.util.find_spec('autograder.' + m)])")
    assert r.returncode == 0, r.stderr
    *paths, found = r.stdout.split("\n")[:4]
    assert all(Path(p).is_relative_to(release) for p in paths) and found == "[]"


def test_traversal_self_checks_run_on_recorded_pair_hits(release):
    """Chapter 03 graded: no trusted triangle intersector (pairs.py, a Moller-Trumbore) in the
    release; the traversal self-checks use its recorded hits, and still tell right from wrong."""
    assert not (release / "autograder" / "pairs.py").exists()
    r = run_in(release, "from autograder.selfcheck import check, reference\n"
                        "check('closest_hit', reference('closest_hit')); check('any_hit', reference('any_hit'))\n"
                        "def off(*a, **k):\n    t, *rest = reference('closest_hit')(*a, **k)\n    return (t * 1.01, *rest)\n"
                        "check('closest_hit', off)\n")
    assert r.returncode == 0, r.stderr
    heads = [line for line in r.stdout.splitlines() if line[:1] in "✓✗"]
    n = {ex: len(public_cases(ex)) for ex in ("closest_hit", "any_hit")}
    assert heads == [f"✓ closest_hit: all {n['closest_hit']} public cases pass", f"✓ any_hit: all {n['any_hit']} public cases pass",
                     f"✗ closest_hit: {n['closest_hit']} of {n['closest_hit']} public cases fail"]


def test_a_graded_exercise_says_which_and_uses_the_learners_saved_work(release, tmp_path):
    """As shipped, library code needing primary_rays raises NotWritten naming it and its chapter;
    with a solved 01_rays notebook saved, the same call runs on the learner's function."""
    code = ("import numpy as np, autograder.selfcheck\n"
            "from solutions.camera import look_at, primary_rays\n"
            "from solutions.written import NotWritten\n"
            "try:\n    o, d = primary_rays(look_at((0, 0, 0), (0, 0, -1)), 4, 3)\n"
            "    print('ran', np.round(d, 12).tolist())\n"
            "except NotWritten as exc:\n    print('NotWritten', exc.name, exc.chapter, '|', exc)\n")
    shipped = run_in(release, code)
    assert shipped.returncode == 0, shipped.stderr
    assert shipped.stdout.startswith("NotWritten primary_rays 01_rays | primary_rays (chapter 01_rays) is not written yet")
    solved = tmp_path / "course"
    import shutil
    shutil.copytree(release, solved)
    (src,) = nbt.sources(["01"])
    nbt.notebook_path(src, solved / "chapters").write_text(nbt.dumps(nbt.build_notebook(src, solved=True, release=GRADED)))
    learner = run_in(solved, code)
    assert learner.returncode == 0, learner.stderr
    from solutions.camera import look_at, primary_rays
    import numpy as np
    expect = np.round(primary_rays(look_at((0, 0, 0), (0, 0, -1)), 4, 3)[1], 12).tolist()
    assert learner.stdout.strip() == f"ran {expect}"


def test_release_notebooks_run_under_nbval(release):
    """Every cell of every chapter runs as shipped: the graded 01-03, and 04-06, whose cells need
    the graded exercises through the library."""
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--nbval-lax", "chapters"],
                       cwd=release, env=release_env(release), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    cells = sum(c["cell_type"] == "code" for ch in CHAPTERS
                for c in json.loads((release / "chapters" / ch / f"{ch}.ipynb").read_text())["cells"])
    assert f"{cells} passed" in r.stdout          # nbval: one item per code cell, none skipped


def test_a_cell_that_needs_an_unwritten_exercise_says_so_in_one_line(release):
    """Chapter 02 as shipped, in a kernel: no error output; the cells after the exercises print
    one line each, naming the exercise that is missing."""
    script = (
        "import json, sys, nbformat\nfrom nbclient import NotebookClient\n"
        "nb = nbformat.read('chapters/02_spheres/02_spheres.ipynb', as_version=4)\n"
        "NotebookClient(nb, timeout=300, kernel_name='python3', "
        "resources={'metadata': {'path': 'chapters/02_spheres'}}).execute()\n"
        "print(json.dumps([[[o.get('output_type'), o.get('name'), o.get('text', '')] for o in c.outputs] "
        "for c in nb.cells if c.cell_type == 'code']))\n")
    r = run_in(release, script)
    assert r.returncode == 0, r.stderr[-3000:]
    cells = json.loads(r.stdout.splitlines()[-1])
    assert not [o for c in cells for o in c if o[0] == "error" or o[1] == "stderr"]
    stdout = ["".join(o[2] for o in c if o[0] == "stream") for c in cells]
    skips = [line for text in stdout for line in text.splitlines() if line.startswith("⏭")]
    assert len(skips) >= 10 and all(text.count("⏭") <= 1 for text in stdout)
    assert "⏭ primary_rays (chapter 01_rays) is not written yet: the rest of this cell is skipped." in skips
    assert any(s.startswith("⏭ intersect_sphere_naive (chapter 02_spheres) is not written yet") for s in skips)
    assert [t for t in stdout if "intersect_sphere:" in t] == [
        "intersect_sphere: not implemented yet — the cells that need it will say so\n"]


@pytest.mark.parametrize("chapter", GRADED)
def test_release_notebooks_grade_0_as_shipped_and_full_marks_solved(release, tmp_path, chapter):
    shipped = release / "chapters" / chapter / f"{chapter}.ipynb"
    r0 = G.grade_submission(shipped, hidden_seed=SEED)
    assert r0["chapter"] == chapter and r0["max_score"] > 0 and r0["score"] == 0, r0["notes"]
    solved = tmp_path / f"{chapter}.ipynb"
    (src,) = nbt.sources([chapter[:2]])
    solved.write_text(nbt.dumps(nbt.build_notebook(src, solved=True, release=GRADED)))
    r1 = G.grade_submission(solved, hidden_seed=SEED)
    assert r1["score"] == pytest.approx(r1["max_score"]) and r1["max_score"] == r0["max_score"], r1["notes"]


def test_cells_skip_on_not_written_and_fail_on_anything_else(capsys):
    """The cell guard of a release, in an IPython shell: NotWritten (and a name it left undefined)
    skip the rest of the cell in one line with a successful cell; other errors stay errors; the
    last expression is still the cell's result."""
    from IPython.core.interactiveshell import InteractiveShell

    from autograder import selfcheck
    from solutions.written import NotWritten

    shell = InteractiveShell.instance()
    shell.ast_transformers.append(selfcheck._SkipCells())
    shell.user_ns["NotWritten"] = NotWritten
    try:
        def run(code):
            res = shell.run_cell(code, store_history=False)
            return res, capsys.readouterr().out
        res, out = run("def f():\n    return 1\nhalf = {}\nhalf[1] = f()\nraise NotWritten('phong', '04_phong')\nlost = 2")
        assert res.success and out == "⏭ phong (chapter 04_phong) is not written yet: the rest of this cell is skipped.\n"
        assert "f" in shell.user_ns and "half" not in shell.user_ns and "lost" not in shell.user_ns
        res, out = run("print('before')\nlost + 1")
        assert res.success and out == ("before\n⏭ skipped: needs `lost`, which a cell above did not make "
                                       "(phong is not written yet).\n")
        res, out = run("undefined_here + 1")
        assert isinstance(res.error_in_exec, NameError)
        res, _ = run("1 / 0")
        assert isinstance(res.error_in_exec, ZeroDivisionError)
        res, _ = run("f() + 41")
        assert res.success and res.result == 42
    finally:
        shell.ast_transformers.pop()
        InteractiveShell.clear_instance()


def test_public_cases_come_from_their_files_only(tmp_path, monkeypatch):
    """The self-checks' loader reads assets/cases and names a missing file; the generators'
    public_cases still makes them when the file is missing."""
    from autograder import cases as C
    from autograder import public

    stored = public.public_cases("phong")
    assert stored and all(c["public"] for c in stored)
    monkeypatch.setattr(public, "CASES_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="no public cases of phong in .*04_phong.json"):
        public.public_cases("phong")
    assert json.dumps(C.encode(C.public_cases("phong")), sort_keys=True) == json.dumps(C.encode(stored), sort_keys=True)
