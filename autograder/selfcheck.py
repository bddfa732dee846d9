"""Self-checks for the notebooks: run the public cases of an exercise in the learner's kernel.

    from autograder.selfcheck import check, check_image
    intersect_sphere = check("intersect_sphere", intersect_sphere)

``check`` prints a short report (each failing case: name, expected vs got, a hint) and returns
the learner's function if every public case passes, else the reference from ``solutions`` so
the chapter can go on. Hidden cases are never used here. The cases and the comparison are
the grader's own (:mod:`autograder.cases`, :mod:`autograder.compare`).
"""
from __future__ import annotations

import base64
import importlib
import os
from typing import Callable

import numpy as np

from . import cases as _cases
from .compare import compare_case, compare_images, to_uint8
from .config import EXERCISES, REFERENCE_DIR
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
    for case in _cases.public_cases(name):
        fields, notes, error, ni = call_case(fn, case, classes)
        if ni:
            return [], True
        r = compare_case(case, fields, error, notes)
        r["case"] = case
        results.append(r)
    return results, False


def _ref_name(name: str) -> str:
    return f"solutions.{EXERCISES[name].module}.{name}"


def check(name: str, fn: Callable | None, *, verbose: bool = True) -> Callable:
    """Check ``fn`` on the public cases of exercise ``name``; return it, or the reference."""
    if name not in EXERCISES:
        raise KeyError(f"unknown exercise {name!r}; one of {', '.join(EXERCISES)}")
    say = print if verbose else (lambda *a, **k: None)
    if not callable(fn):
        say(f"{name}: not defined (run its exercise cell) — using the reference `{_ref_name(name)}`")
        return reference(name)
    results, not_impl = run_public(name, fn)
    if not_impl:
        say(f"{name}: not implemented yet — using the reference `{_ref_name(name)}`")
        return reference(name)
    failed = [r for r in results if not r["ok"]]
    if not failed:
        say(f"✓ {name}: all {len(results)} public cases pass")
        for r in results:
            for line in r["info"]:
                say(f"    {r['case']['name']}: {line}")
        return fn
    say(f"✗ {name}: {len(failed)} of {len(results)} public cases fail")
    for r in failed[:MAX_SHOWN]:
        say(f"  • {r['case']['name']}: " + "; ".join(r["messages"]))
        say(f"    hint: {r['case']['hint']}")
    if len(failed) > MAX_SHOWN:
        say(f"  … and {len(failed) - MAX_SHOWN} more")
    say(f"  The chapter continues with the reference `{_ref_name(name)}`; fix the cell and run this check again.")
    return reference(name)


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
