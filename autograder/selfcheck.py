"""Self-checks for the notebooks: run the public cases of an exercise in the learner's kernel.

    from autograder.selfcheck import check, check_image
    intersect_sphere = check("intersect_sphere", intersect_sphere)

``check`` prints a short report (each failing case: name, expected vs got, a hint) and returns
the learner's function if every public case passes, else the reference from ``solutions`` so
the chapter can go on. Hidden cases are never used here: the cases come from the public case
files (:mod:`autograder.public`), the comparison is the grader's own (:mod:`autograder.compare`).

In a learner release (:mod:`solutions.written`) a graded chapter's exercise has no reference:
``check`` keeps the learner's function for the library when it passes, else returns a stand-in
raising :class:`~solutions.written.NotWritten`; and every cell of the notebook is run so that a
``NotWritten`` (or a name that a cell skipped for that reason did not make) prints one line and
skips the rest of the cell (:func:`guard_cells`, installed when this module is imported in an
IPython kernel of a release).
"""
from __future__ import annotations

import __future__
import ast
import base64
import contextlib
import importlib
import io
import os
import sys
from typing import Callable

import numpy as np

from solutions import validate, vec, written
from .compare import compare_case, compare_images, to_uint8
from .config import EXERCISES, REFERENCE_DIR, ROOT
from .public import public_cases
from .runcase import call_case

MAX_SHOWN = 4


def reference(name: str) -> Callable:
    """The reference implementation of exercise ``name`` from ``solutions``."""
    ex = EXERCISES[name]
    return getattr(importlib.import_module(f"solutions.{ex.module}"), name)


def _classes(name: str) -> dict[str, type]:
    ex = EXERCISES[name]
    mod = importlib.import_module(f"solutions.{ex.module}")
    return {c: getattr(mod, c) for c in ex.prelude}


def run_public(name: str, fn: Callable) -> tuple[list[dict], bool]:
    """Results of every public case: ``[{"case", "score", "ok", "messages", "info"}]``."""
    results = []
    classes = _classes(name)
    for case in public_cases(name):
        fields, notes, error, ni = call_case(fn, case, classes)
        if ni:
            return [], True
        r = compare_case(case, fields, error, notes)
        r["case"] = case
        results.append(r)
    return results, False


def _ref_name(name: str) -> str:
    return f"solutions.{EXERCISES[name].module}.{name}"


def _graded(name: str) -> bool:
    """Is ``name`` left to the learner (a graded chapter of a release: no reference)?"""
    return EXERCISES[name].chapter in written.GRADED


def _instead(name: str, say, problem: str | None) -> Callable:
    """What the chapter goes on with when the learner's ``name`` cannot be used (``problem``:
    not defined, not implemented; ``None``: fails public cases): the reference, or in a release
    for a graded chapter a stand-in raising NotWritten, kept for the library too."""
    graded = _graded(name)
    if problem is None:
        say("  The cells that need it will say so until it passes; fix the cell and run this check again."
            if graded else f"  The chapter continues with the reference `{_ref_name(name)}`; fix the cell and "
                           "run this check again.")
    else:
        say(f"{name}: {problem} — " + ("the cells that need it will say so" if graded
                                       else f"using the reference `{_ref_name(name)}`"))
    if not graded:
        return reference(name)
    stand_in = written.missing(name, EXERCISES[name].chapter,
                               "does not pass its self-check yet" if problem is None else "is not written yet")
    written.keep(name, stand_in)
    return stand_in


def check(name: str, fn: Callable | None, *, verbose: bool = True) -> Callable:
    """Check ``fn`` on the public cases of exercise ``name``; return it, or the reference (in a
    release, for a graded chapter: a stand-in raising NotWritten)."""
    if name not in EXERCISES:
        raise KeyError(f"unknown exercise {name!r}; one of {', '.join(EXERCISES)}")
    say = print if verbose else (lambda *a, **k: None)
    if not callable(fn):
        return _instead(name, say, "not defined (run its exercise cell)")
    results, not_impl = run_public(name, fn)
    if not_impl:
        return _instead(name, say, "not implemented yet")
    failed = [r for r in results if not r["ok"]]
    if not failed:
        say(f"✓ {name}: all {len(results)} public cases pass")
        for r in results:
            for line in r["info"]:
                say(f"    {r['case']['name']}: {line}")
        if _graded(name):
            written.keep(name, fn)
        return fn
    say(f"✗ {name}: {len(failed)} of {len(results)} public cases fail")
    for r in failed[:MAX_SHOWN]:
        say(f"  • {r['case']['name']}: " + "; ".join(r["messages"]))
        say(f"    hint: {r['case']['hint']}")
    if len(failed) > MAX_SHOWN:
        say(f"  … and {len(failed) - MAX_SHOWN} more")
    return _instead(name, say, None)


def _png(image: np.ndarray) -> bytes:
    from solutions.image import encode_png
    return encode_png(to_uint8(image))


def load_reference(reference: str) -> np.ndarray:
    """``assets/reference/<reference>`` as (H, W, 3) uint8."""
    from solutions.image import load_png
    return load_png(os.path.join(REFERENCE_DIR, reference))


def check_image(image: np.ndarray, reference: str, tolerance: int = 1, *, verbose: bool = True) -> dict:
    """Compare a rendered image with ``assets/reference/<reference>``; show got / expected /
    diff and the fraction of pixels off. Returns the comparison (see ``compare_images``)."""
    expected = load_reference(reference)
    got = to_uint8(image)
    res = compare_images(got, expected, tolerance)
    if verbose:
        if res.get("error"):
            print(f"✗ {reference}: {res['error']}")
            return res
        off = 1 - res["fraction_ok"]
        mark = "✓" if off == 0 else "✗"
        print(f"{mark} {reference}: {off:.2%} of pixels differ by more than {tolerance} "
              f"(max difference {res['max_diff']}, PSNR {res['psnr']:.1f} dB)")
        _display(got, expected, res["diff"])
    return res


def _display(got, expected, diff):
    try:
        from IPython import get_ipython
        from IPython.display import HTML, display
        if get_ipython() is None:
            return
    except ImportError:
        return
    cells = "".join(
        f"<figure style='display:inline-block;margin:4px'><img src='data:image/png;base64,"
        f"{base64.b64encode(_png(im)).decode()}' style='image-rendering:pixelated;max-width:320px'/>"
        f"<figcaption style='text-align:center'>{cap}</figcaption></figure>"
        for im, cap in ((got, "yours"), (expected, "expected"), (diff, "difference (red: off)")))
    display(HTML(f"<div>{cells}</div>"))


# --- a learner release: the learner's saved work of other chapters, and cells that skip --------

_SAVED: dict[str, tuple[float, dict[str, Callable]]] = {}   # chapter -> (notebook mtime, its exercises)


def _saved_exercises(chapter: str) -> dict[str, Callable]:
    """The exercises of ``chapter`` as the learner's saved notebook defines them, each the
    learner's function if it passes its public cases, else a stand-in raising NotWritten."""
    from .extract import from_notebook

    path = ROOT / "chapters" / chapter / f"{chapter}.ipynb"
    try:
        mtime = path.stat().st_mtime
    except OSError:
        mtime = -1.0
    if chapter in _SAVED and _SAVED[chapter][0] == mtime:
        return _SAVED[chapter][1]
    names = [n for n, e in EXERCISES.items() if e.chapter == chapter]
    _SAVED[chapter] = (mtime, {})        # while checking: a call back into this chapter finds nothing
    ns: dict = {"np": np, "__name__": f"saved_{chapter}", "dot": vec.dot, "norm": vec.norm,   # the exercise prelude
                "normalize": vec.normalize, "cross": vec.cross, "as_vectors": validate.as_vectors,
                "as_directions": validate.as_directions, "as_scalars": validate.as_scalars}
    for n in names:
        ns.update(_classes(n))
    found: dict[str, Callable] = {}
    try:
        cells = from_notebook(path)[0] if mtime >= 0 else []
    except ValueError:
        cells = []
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        for cell in cells:
            if cell.name in names and not cell.error:
                try:
                    exec(compile(cell.source, f"<{chapter} {cell.name}>", "exec",
                                 flags=__future__.annotations.compiler_flag, dont_inherit=True), ns)
                except Exception:
                    continue
        for n in names:
            fn = ns.get(n)
            results, not_impl = run_public(n, fn) if callable(fn) else ([], True)
            ok = not not_impl and all(r["ok"] for r in results)
            found[n] = fn if ok else written.missing(
                n, chapter, "is not written yet" if not_impl else "does not pass its self-check yet")
    _SAVED[chapter] = (mtime, found)
    return found


def saved_work(name: str) -> Callable | None:
    """The learner's ``name`` from their saved notebook of its chapter (see :func:`_saved_exercises`);
    ``None`` outside a graded chapter of a release."""
    return _saved_exercises(EXERCISES[name].chapter).get(name) if _graded(name) else None


_PENDING: dict[str, BaseException] = {}   # names a skipped cell did not make -> the NotWritten that skipped it


def _assigned(body: list[ast.stmt]) -> list[str]:
    """Names the top-level code of a cell binds (not inside functions, classes, lambdas, comprehensions)."""
    found: set[str] = set()

    def visit(node):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            found.add(node.name)
            return
        if isinstance(node, (ast.Lambda, ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp)):
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.update((a.asname or a.name).split(".")[0] for a in node.names if a.name != "*")
        elif isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            found.add(node.id)
        elif isinstance(node, ast.ExceptHandler) and node.name:
            found.add(node.name)
        for child in ast.iter_child_nodes(node):
            visit(child)
    for st in body:
        visit(st)
    return sorted(found)


def skipped(exc: BaseException, steps: tuple[tuple[int, bool, tuple[str, ...]], ...], ns: dict) -> bool:
    """Called when a cell raised ``exc``: for a NotWritten, or a NameError of a name a skipped
    cell did not make, print one line, forget the names the cell binds, and return True.
    ``steps``: each top-level statement's last line, whether it only defines (``def``, ``class``,
    ``import``), and its names; a definition that ran before the failing statement is kept
    (any other value may be half made: a dict the failing loop was filling)."""
    if isinstance(exc, written.NotWritten):
        cause = exc
        print(f"⏭ {exc.name} (chapter {exc.chapter}) {exc.why}: the rest of this cell is skipped.")
    elif isinstance(exc, NameError) and getattr(exc, "name", None) in _PENDING:
        cause = _PENDING[exc.name]
        print(f"⏭ skipped: needs `{exc.name}`, which a cell above did not make ({cause.name} {cause.why}).")
    else:
        return False
    line = exc.__traceback__.tb_lineno if exc.__traceback__ is not None else 0   # in the cell's own frame
    for end, defines, names in steps:
        for n in names if end >= line or not defines else ():
            ns.pop(n, None)
            _PENDING[n] = cause
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")     # no half-drawn figure
    return True


_HELD: list = [None]


def _hold(value):
    _HELD[0] = value


def _shown():
    value, _HELD[0] = _HELD[0], None
    return value


_HANDLER = """
try:
    pass
except (__import__("solutions.written").written.NotWritten, NameError) as _course_exc:
    if not __import__("autograder.selfcheck").selfcheck.skipped(_course_exc, STEPS, globals()):
        raise
"""


_MODULE = "__import__('autograder.selfcheck').selfcheck"


def _at(tree: ast.AST, where: ast.stmt) -> ast.AST:
    """``tree`` with every node placed at the line of ``where`` (code the learner did not write)."""
    for n in ast.walk(tree):
        if "lineno" in n._attributes:
            n.lineno, n.end_lineno = where.lineno, where.end_lineno
            n.col_offset, n.end_col_offset = where.col_offset, where.end_col_offset
    return tree


class _SkipCells(ast.NodeTransformer):
    """Wraps every cell so that a NotWritten skips the rest of it (see :func:`skipped`); a last
    expression is still shown."""

    def visit_Module(self, node: ast.Module) -> ast.Module:
        body = list(node.body)
        head = []
        while body and isinstance(body[0], ast.ImportFrom) and body[0].module == "__future__":
            head.append(body.pop(0))
        if not body:
            return node
        defs = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Import, ast.ImportFrom)
        steps = tuple((st.end_lineno, isinstance(st, defs), tuple(_assigned([st]))) for st in body)
        last = body[-1] if isinstance(body[-1], ast.Expr) else None
        if last is not None:
            hold = _at(ast.parse(f"{_MODULE}._hold(0)", mode="eval").body, last)
            hold.args = [last.value]
            body[-1] = ast.copy_location(ast.Expr(hold), last)
        wrap = _at(ast.parse(_HANDLER.replace("STEPS", repr(steps))).body[0], body[-1])
        wrap.body = body
        node.body = head + [wrap]
        if last is not None:
            node.body.append(_at(ast.Expr(ast.parse(f"{_MODULE}._shown()", mode="eval").body), last))
        return node


def guard_cells() -> None:
    """In an IPython kernel, run every later cell through :class:`_SkipCells` (once)."""
    try:
        from IPython import get_ipython
    except ImportError:
        return
    ip = get_ipython()
    if ip is not None and not any(isinstance(t, _SkipCells) for t in ip.ast_transformers):
        ip.ast_transformers.append(_SkipCells())


if written.GRADED:
    written.LOADERS.append(saved_work)
    guard_cells()
