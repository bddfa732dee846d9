"""The chapter notebooks: in sync with their sources, and faithful to the exercise contract.

The notebooks themselves run under nbval (see ``conftest.py``); these tests check their
structure, which is quick and gives a readable failure.
"""
from __future__ import annotations

import ast
import builtins
import inspect
import re
import textwrap
from pathlib import Path

import nbformat
import numpy as np
import pytest

from tools import notebooks as nbt

ROOT = Path(__file__).resolve().parent.parent
PRELUDE_NAMES = {"np", "dot", "norm", "normalize", "cross", "as_vectors", "as_directions",
                 "as_scalars", "Camera", "BVH", "TraversalStats"}


def contract() -> list[tuple[str, str, str]]:
    """``(chapter, module, function)`` from CONTRIBUTING.md's exercise table, in order."""
    rows = []
    for line in (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\|\s*(\d\d_\w+)\s*\|(.*)\|\s*$", line)
        if not m:
            continue
        # "`a`, `b` (module), `c` (other)": each group of names ends with its module
        for names, module in re.findall(r"((?:`\w+`(?:,\s*)?)+)\s*\((\w+)\)", m.group(2)):
            rows += [(m.group(1), module, n) for n in re.findall(r"`(\w+)`", names)]
    return rows


CONTRACT = contract()
CHAPTERS = sorted({c for c, _, _ in CONTRACT})


def test_contract_table_is_read():
    assert len(CHAPTERS) == 6 and len(CONTRACT) >= 20


def test_built_notebooks_in_sync_with_sources():
    assert nbt.stale() == []


def _source(chapter: str) -> Path:
    path = nbt.SOURCES / f"{chapter}.py"
    assert path.exists(), f"{chapter}: no source {path.name} in chapters/sources"
    return path


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_every_exercise_has_a_cell_and_a_selfcheck(chapter):
    nb = nbt.build_notebook(_source(chapter))
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert "from solutions.vec import dot, norm, normalize, cross" in code[0].source, \
        "the first code cell must be the setup cell with the exercise prelude"
    for ch, module, name in (r for r in CONTRACT if r[0] == chapter):
        idx = [i for i, c in enumerate(code) if c.source.startswith(f"# EXERCISE: {name}\n")]
        assert len(idx) == 1, f"{name}: expected one exercise cell, found {len(idx)}"
        cell = code[idx[0]]
        assert "exercise" in cell.metadata.get("tags", [])
        assert f'raise NotImplementedError("Exercise: write function {name}")' in cell.source \
            or "def " + name in cell.source
        later = [c for c in code[idx[0] + 1:] if "selfcheck" in c.metadata.get("tags", [])
                 and c.source.startswith("# SELF-CHECK") and re.search(rf"check\(\s*[\"']{name}[\"']", c.source)]
        assert later, f"{name}: no '# SELF-CHECK' cell calling check({name!r}, ...) after the exercise"


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_exercise_cells_as_shipped_are_stubs_with_the_solution_signature(chapter):
    for module, name in nbt.exercises(_source(chapter)):
        stub = nbt.stub_source(module, name)
        ns: dict = {}
        exec(compile("from __future__ import annotations\nimport numpy as np\n" + stub, name, "exec"), ns)
        fn = ns[name]
        ref = nbt.solution_function(module, name)
        assert inspect.signature(fn) == inspect.signature(ref) or \
            str(inspect.signature(fn)) == str(inspect.signature(ref))
        assert fn.__doc__ == ref.__doc__
        with pytest.raises(NotImplementedError):
            fn(*[None] * len([p for p in inspect.signature(fn).parameters.values()
                              if p.default is inspect.Parameter.empty]))


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_solved_copies_contain_the_solution_source(chapter, tmp_path):
    src = _source(chapter)
    path = nbt.write(src, tmp_path, solved=True)
    nb = nbformat.read(path, as_version=4)
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    for module, name in nbt.exercises(src):
        solution = textwrap.dedent(inspect.getsource(nbt.solution_function(module, name))).rstrip()
        assert f"# EXERCISE: {name}\n{solution}" in text
        assert f'Exercise: write function {name}"' not in text


def _free_names(fn) -> set[str]:
    """Names a function reads that it does not bind itself (annotations excluded: they are
    strings under ``from __future__ import annotations``)."""
    func = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0]
    in_annotations = set()
    for node in ast.walk(func):
        for ann in (getattr(node, "annotation", None), getattr(node, "returns", None)):
            if ann is not None:
                in_annotations |= {id(n) for n in ast.walk(ann)}
    bound, used = set(), set()
    for node in ast.walk(func):
        if isinstance(node, ast.arg):
            bound.add(node.arg)
        elif isinstance(node, ast.Name) and id(node) not in in_annotations:
            (used if isinstance(node.ctx, ast.Load) else bound).add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node is not func:
            bound.add(node.name)
        elif isinstance(node, ast.ExceptHandler) and node.name:
            bound.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            bound |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return used - bound - set(dir(builtins))


@pytest.mark.parametrize("chapter,module,name", CONTRACT, ids=[r[2] for r in CONTRACT])
def test_exercise_solution_is_self_contained(chapter, module, name):
    """The solved notebook pastes the solution's source into a cell: it may use only the
    prelude, its module's dataclasses and exercises of the same or earlier chapters."""
    fn = nbt.solution_function(module, name)
    earlier = {n for c, _, n in CONTRACT if c <= chapter}
    free = _free_names(fn) - PRELUDE_NAMES - earlier
    assert not free, f"solutions.{module}.{name} uses {sorted(free)}, which a notebook cell does not have"


def test_source_format_errors_name_file_and_line(tmp_path):
    bad = tmp_path / "09_bad.py"
    bad.write_text("# %% [markdown]\n# fine\nnot a comment\n", encoding="utf-8")
    with pytest.raises(nbt.SourceError, match=r"09_bad.py:3"):
        nbt.parse_source(bad)
    bad.write_text("# %% [exercise] nomodule\n", encoding="utf-8")
    with pytest.raises(nbt.SourceError, match="module.function"):
        nbt.parse_source(bad)
    bad.write_text("# %%\n# NBVAL_CHECK_OUTPUT\nprint(1)\n# %% [output]\n# 1\n", encoding="utf-8")
    with pytest.raises(nbt.SourceError, match=r"09_bad.py:1: .*nbval-check-output"):
        nbt.parse_source(bad)
    bad.write_text("# %% [markdown]\n# text\n# %% [output]\n# 1\n", encoding="utf-8")
    with pytest.raises(nbt.SourceError, match="must follow a code cell"):
        nbt.parse_source(bad)


def test_output_blocks_become_stored_outputs(tmp_path):
    src = tmp_path / "09_demo.py"
    src.write_text("# %%\nprint('a')\n# %% [output]\n# a\n# %% tags=[\"x\"]\n"
                   "# SELF-CHECK\nf = 1\n", encoding="utf-8")
    nb = nbt.build_notebook(src)
    assert [c.outputs for c in nb.cells][0] == [nbformat.v4.new_output("stream", name="stdout", text="a\n")]
    assert nb.cells[0].metadata["tags"] == ["nbval-check-output"]     # nbval's tag, no visible marker
    assert nb.cells[0].source == "print('a')"
    assert nb.cells[1].metadata["tags"] == ["x", "selfcheck"]
    assert nbt.dumps(nb) == nbt.dumps(nbt.build_notebook(src))   # reproducible


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_every_checked_cell_has_an_output_block(chapter):
    """nbval compares only cells that ship with an output: a cell tagged ``nbval-check-output``
    without a ``# %% [output]`` block would run unchecked (``python -m tools.notebooks fill``).
    The marker is a cell tag: no cell shows nbval's comment markers to the learner."""
    src = _source(chapter)
    cells = nbt.parse_source(src)
    checked = [c for c in cells if nbt._is_checked(c)]
    assert len(checked) >= 3, f"{src.name}: only {len(checked)} output-checked cells"
    missing = [c.lineno for c in checked if c.output is None]
    assert not missing, f"{src.name}: nbval-check-output cells without an [output] block at lines {missing}"
    nb = nbt.build_notebook(src)
    stored = [c for c in nb.cells if c.cell_type == "code" and nbt.CHECK_TAG in c.metadata.get("tags", [])]
    assert len(stored) == len(checked) and all(c.outputs and c.execution_count for c in stored)
    assert not [c for c in nb.cells if c.cell_type == "code" and c.outputs and c not in stored], \
        "only output-checked cells ship with an output"
    assert not [c.id for c in nb.cells if "NBVAL" in c.source], "a cell shows an nbval comment marker"


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_setup_cell_defines_the_names_of_the_signatures_and_nothing_of_other_chapters(chapter):
    """The first code cell imports the exercise prelude, the type names the signatures use
    (``NDArray``, ``Array``), and no dataclass the chapter does not use."""
    src = _source(chapter)
    nb = nbt.build_notebook(src)
    setup = [c for c in nb.cells if c.cell_type == "code"][0].source
    ns: dict = {}
    exec(compile(setup, "setup", "exec"), ns)
    annotations = set()
    for module, name in nbt.exercises(src):
        func = ast.parse(nbt.solution_source(module, name)).body[0]
        for node in ast.walk(func):
            for ann in (getattr(node, "annotation", None), getattr(node, "returns", None)):
                if ann is not None:
                    annotations |= {n.id for n in ast.walk(ann) if isinstance(n, ast.Name)}
    undefined = {n for n in annotations if n not in ns and not hasattr(builtins, n)}
    assert not undefined, f"{chapter}: signatures use {sorted(undefined)}, which the setup cell does not define"
    text = "\n".join(c.source for c in nb.cells[1:] if c.cell_type == "code")
    solved = "\n".join(nbt.solution_source(m, n) for m, n in nbt.exercises(src))
    for name in ("Camera", "BVH", "TraversalStats", "PairIntersector"):
        if name in ns:
            assert re.search(rf"\b{name}\b", text + solved + setup.split(name, 1)[1].split("\n", 1)[1]) or \
                name in annotations, f"{chapter}: the setup cell imports {name}, which the chapter never uses"


_CHECK_IMAGE = re.compile(r"""check_image\([^()]*?["']([\w.-]+\.png)["']""")


def test_check_image_references_exist_and_have_a_maker():
    """Every ``check_image(..., "NAME.png")`` of a notebook names a file in assets/reference
    that ``python -m tools.references`` makes (or a documented external oracle)."""
    from tools import references

    used = {}
    for src in nbt.sources():
        for cell in nbt.parse_source(src):
            for name in _CHECK_IMAGE.findall("\n".join(cell.lines)):
                used.setdefault(name, []).append(src.stem)
    assert len(used) >= 6, used
    for name, chapters in sorted(used.items()):
        assert (references.OUT / name).is_file(), f"{name} (used by {chapters}): not in assets/reference"
        assert name in references.MAKERS or name in references.EXTERNAL, \
            f"{name} (used by {chapters}): no maker in tools/references.py MAKERS"
    for name, (key, maker) in references.MAKERS.items():
        assert callable(maker) and (references.OUT / name).is_file(), name


def test_default_run_collects_shipped_and_solved_notebooks(request):
    """A plain ``pytest`` (the README's command) must run every chapter twice: as shipped and solved."""
    if request.config.args_source != pytest.Config.ArgsSource.TESTPATHS:
        pytest.skip("only meaningful for a plain `pytest` run over the default paths")
    notebooks = {Path(str(item.fspath)).relative_to(ROOT) for item in request.session.items
                 if str(item.fspath).endswith(".ipynb")}
    shipped = {p.parent.name for p in notebooks if p.parts[0] == "chapters"}
    solved = {p.parent.name for p in notebooks if p.parts[:2] == ("build", "solved")}
    assert shipped == set(CHAPTERS), f"shipped notebooks collected: {sorted(shipped)}"
    assert solved == set(CHAPTERS), f"solved notebooks collected: {sorted(solved)}"


def test_readme_course_command_uses_the_course_settings():
    """The README starts JupyterLab in chapters/ with the settings shipped in the course (no news
    prompt, kernels start by themselves), exactly as the browser test does, and names the path
    the learner sees there."""
    import json

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    start = readme.split("## Start the course", 1)[1].split("\n## ", 1)[0]
    assert "jupyter lab " + " ".join(nbt.COURSE_LAB_ARGS) in start
    assert "open `01_rays`, then\n`01_rays.ipynb`" in start
    settings = json.loads((ROOT / "chapters/.jupyter/lab/settings/overrides.json").read_text(encoding="utf-8"))
    assert settings["@jupyterlab/apputils-extension:notification"]["fetchNews"] == "false"
    assert settings["@jupyterlab/notebook-extension:tracker"]["autoStartDefaultKernel"] is True


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_every_chapter_says_how_it_works_and_how_it_is_graded(chapter):
    """Chapter 01 has the full "How this course works", every other chapter the reminder, near
    the top; both carry the grading rules word for word and the chapter's file name."""
    nb = nbt.build_notebook(_source(chapter))
    first_code = next(i for i, c in enumerate(nb.cells) if c.cell_type == "code")
    top = [c.source for c in nb.cells[:first_code] if c.cell_type == "markdown"]
    text = "\n".join(top)
    assert ("## How this course works" in text) == (chapter == "01_rays")
    assert " ".join(nbt.GRADING.split()) in " ".join(text.split()), f"{chapter}: the grading rules are missing"
    assert f"`{chapter}.ipynb`" in text and "raise NotImplementedError(...)" in text
    assert "# EXERCISE: name" in text and "# SELF-CHECK" in text
    last = [c for c in nb.cells if c.cell_type == "markdown"][-1].source
    assert "## What you have now" in last, f"{chapter}: no summary at the end"


def test_preview_lowers_its_resolution_over_budget_and_says_so():
    """A preview whose frames take longer than its budget renders smaller (shown at the same
    size), says so under the picture, and goes back to full size when frames are fast again.
    The render function sleeps in proportion to its pixels, so the test does not depend on the
    machine's speed."""
    import ipywidgets as widgets

    from solutions.widgets import SCALES, heat_map, live_preview

    cost = {"ms_per_full_frame": 400.0}
    sizes = []

    def render(width, height, x):
        sizes.append((width, height))
        import time
        time.sleep(cost["ms_per_full_frame"] / 1e3 * width * height / (320 * 240))
        return np.zeros((height, width, 3))

    slider = widgets.FloatSlider(value=0, min=0, max=100)
    view = live_preview(render, {"x": slider}, budget_ms=100)
    assert sizes == [(320, 240)] and view.scale < 1
    view.measure("x", [1.0, 2.0])
    w, h = sizes[-1]
    assert w < 320 and h < 240 and w * 3 == h * 4, sizes
    assert "resolution lowered" in view.label.value and "320x240 frame took" in view.label.value
    assert (view.image.width, view.image.height) == ("320", "240")      # shown at full size
    cost["ms_per_full_frame"] = 1.0
    view.measure("x", [float(v) for v in range(3, 23)])
    assert sizes[-1] == (320, 240) and view.scale == SCALES[0]
    assert "lowered" not in view.label.value
    # a heat map gets a colour bar, an image none
    view.render_fn = lambda width, height, x: heat_map(np.arange(width * height).reshape(height, width),
                                                       "nodes visited per pixel", vmax=64)
    view.refresh()
    assert "rt-colorbar" in view.colorbar.value and "64+" in view.colorbar.value
    view.render_fn = render
    view.refresh()
    assert view.colorbar.value == ""


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_no_cell_ends_in_a_call_that_returns_a_dict_or_array(chapter):
    """A cell's last expression is displayed: ``check_image(...)`` there would print its whole
    result dict (difference image included) under the picture. Assign it instead."""
    nb = nbt.build_notebook(_source(chapter))
    noisy = {"check_image", "compare_images", "render", "render_spheres", "render_mesh", "primary_rays"}
    for cell in nb.cells:
        if cell.cell_type != "code" or not cell.source.strip():
            continue
        last = ast.parse(cell.source).body[-1]
        if isinstance(last, ast.Expr) and isinstance(last.value, ast.Call):
            f = last.value.func
            name = f.id if isinstance(f, ast.Name) else getattr(f, "attr", "")
            assert name not in noisy, f"{chapter} cell {cell.id}: ends in {name}(...), whose result would be dumped"
