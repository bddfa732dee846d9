"""The public case files come out bit-identical on any x86-64 CPU.

numpy picks SIMD kernels at run time (SSE4.2, AVX2/FMA3, AVX-512 with SVML transcendentals)
and OpenBLAS picks its kernels per CPU; reductions, products and transcendental functions
may round differently on each. The case generators avoid all of them (dyadic draws, fixed-order
elementwise arithmetic, mpmath). Two ways to show it on this machine:

- regenerate in a subprocess with every dispatchable SIMD target this CPU has switched off
  (``NPY_DISABLE_CPU_FEATURES``) and another BLAS kernel (``OPENBLAS_CORETYPE``);
- regenerate in a subprocess where numpy's reductions and transcendental functions are
  nudged by one ulp (a CPU that rounds them differently): nothing may change.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autograder import cases as C
from autograder.config import CHAPTERS, PUBLIC_SEED

ROOT = Path(__file__).resolve().parent.parent

GENERATE = """
import json, sys
from autograder import cases as C
from autograder.config import EXERCISES, PUBLIC_SEED
out = {ex: C.encode(C.generate(ex, True, PUBLIC_SEED)) for ex in EXERCISES}
json.dump(out, sys.stdout)
"""

NUDGE = """
import numpy as np

def nudge(fn):
    def wrapped(*a, **k):
        r = fn(*a, **k)
        if (isinstance(r, np.ndarray) and r.dtype.kind == "f") or isinstance(r, np.floating):
            return np.nextafter(r, np.inf)
        return r
    return wrapped

for name in ("sum", "dot", "einsum", "matmul", "inner", "vdot", "mean", "sin", "cos", "tan", "arcsin",
             "arccos", "arctan2", "exp", "log", "power", "float_power", "hypot", "cbrt", "degrees"):
    setattr(np, name, nudge(getattr(np, name)))
np.linalg.norm = nudge(np.linalg.norm)
"""


def _committed() -> dict:
    out = {}
    for ch in CHAPTERS:
        out.update(json.loads(Path(C.case_file(ch)).read_text())["exercises"])
    return out


def _regenerate(code: str, env: dict | None = None) -> dict:
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, **(env or {})})
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def _first_difference(a, b, path=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a.keys() | b.keys():
            d = _first_difference(a.get(k), b.get(k), f"{path}/{k}")
            if d:
                return d
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            d = _first_difference(x, y, f"{path}/{i}")
            if d:
                return d
    elif a != b and not (isinstance(a, float) and isinstance(b, float) and a != a and b != b):  # NaN is NaN
        return f"{path}: {str(a)[:80]} != {str(b)[:80]}"
    return ""


def _dispatch_targets() -> list[str]:
    """The SIMD targets numpy would dispatch to on this CPU (beyond its compiled baseline)."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as mu
    return [f for f in mu.__cpu_dispatch__ if mu.__cpu_features__.get(f)]


def test_committed_case_files_equal_a_fresh_build():
    fresh = {ex: json.loads(json.dumps(C.encode(C.generate(ex, True, PUBLIC_SEED))))
             for ch in CHAPTERS.values() for ex in ch.exercises}
    assert not _first_difference(_committed(), fresh), "run python -m autograder cases build"


def test_cases_are_identical_without_simd_dispatch_and_with_another_blas_kernel():
    targets = _dispatch_targets()
    if not targets:
        pytest.fail("this CPU has no dispatchable SIMD target to switch off: the check would prove nothing")
    env = {"NPY_DISABLE_CPU_FEATURES": " ".join(targets), "OPENBLAS_CORETYPE": "Prescott",
           "OPENBLAS_NUM_THREADS": "1"}
    check = "from numpy._core import _multiarray_umath as mu; import sys; " \
            f"sys.exit(any(mu.__cpu_features__.get(f) for f in {targets!r}))"
    assert subprocess.run([sys.executable, "-c", check], env={**os.environ, **env}).returncode == 0, \
        "NPY_DISABLE_CPU_FEATURES did not switch the targets off"
    diff = _first_difference(_committed(), _regenerate(GENERATE, env))
    assert not diff, f"cases differ with {targets} disabled: {diff}"


def test_cases_do_not_depend_on_how_reductions_and_transcendentals_round():
    diff = _first_difference(_committed(), _regenerate(NUDGE + GENERATE))
    assert not diff, f"a case depends on numpy reductions or transcendental functions: {diff}"


def test_random_draws_are_dyadic():
    rng = C.Draws(np.random.default_rng(7))
    for x in (rng.normal(size=50), rng.uniform(-3, 3, 50), rng.random(50), rng.dirichlet([1, 1, 1], 5).ravel()):
        m, _ = np.frexp(x)
        assert np.all(np.ldexp(m, C.DYADIC_BITS) == np.round(np.ldexp(m, C.DYADIC_BITS)))
    assert isinstance(rng.uniform(0, 1), float)


def test_cases_do_not_depend_on_mpmaths_global_precision():
    """A test or a notebook that sets mpmath's precision (tests/test_optics.py sets 30 digits)
    must not change the cases: the generators work at truth.DPS digits whatever is set."""
    import mpmath as mp

    committed = _committed()
    saved = mp.mp.dps
    try:
        mp.mp.dps = 15
        for ex in ("phong", "refract", "intersect_sphere"):
            assert json.loads(json.dumps(C.encode(C.generate(ex, True, PUBLIC_SEED)))) == committed[ex], ex
    finally:
        mp.mp.dps = saved
