"""The mutation tool (python -m tools.mutate) on a toy module: mutants are enumerated with
stable keys, each runs the toy's tests in a forked child with the mutant imported in place of
the module, and the tests' gaps show up as survivors. Fast: a handful of tiny pytest runs."""
from __future__ import annotations

import textwrap

import pytest

from tools import mutate

TOY = '''
import numpy as np


def window(t, t_min=1.0, t_max=4.0):
    """Inside the open window?"""
    return (t > t_min) & (t < t_max)


def scale(x):
    return np.abs(2 * x + 1)


def spin(n):
    while n != 0:
        n -= 1
    return n
'''

TESTS = '''
import numpy as np

from toy_mutants import scale, spin, window


def test_window():
    assert window(2.0) and not window(5.0)    # no case on the ends: > and < flips survive


def test_scale():
    assert scale(1) == 3 and scale(-2) == 3


def test_spin():
    assert spin(3) == 0
'''


@pytest.fixture
def toy(tmp_path):
    (tmp_path / "toy_mutants.py").write_text(TOY)
    (tmp_path / "test_toy_mutants.py").write_text(TESTS)
    return tmp_path


def test_enumeration_keys_and_mutated_source(toy):
    mutants = mutate.enumerate_mutants("toy", toy / "toy_mutants.py")
    keys = [m.key for m in mutants]
    assert len(keys) == len(set(keys))
    assert "toy :: window :: t > t_min => t >= t_min" in keys
    assert "toy :: window :: t_min=1.0 => t_min=10.0" in keys          # defaults are mutated
    assert "toy :: scale :: np.abs(2 * x + 1) => 2 * x + 1" in keys      # wrappers dropped
    assert "toy :: spin :: n -= 1 => n += 1" in keys
    assert not any("Inside" in k for k in keys)                         # docstrings are not
    m = next(m for m in mutants if m.key == "toy :: window :: t > t_min => t >= t_min")
    source = mutate.mutated_source(toy / "toy_mutants.py", m.index)
    assert "t >= t_min" in source and source.count(">=") == 1


def test_runs_kill_survive_and_time_out(toy):
    mutants = {m.key: m for m in mutate.enumerate_mutants("toy", toy / "toy_mutants.py")}
    expected = {"toy :: window :: t > t_min => t >= t_min": "passed",     # a gap in the tests
                "toy :: window :: t_max=4.0 => t_max=40.0": "failed",
                "toy :: scale :: np.abs(2 * x + 1) => 2 * x + 1": "failed",
                "toy :: spin :: n -= 1 => n += 1": "timeout"}
    for key, status in expected.items():
        code = mutate.mutated_source(toy / "toy_mutants.py", mutants[key].index)
        got, detail, _ = mutate.run_tests(toy / "test_toy_mutants.py", toy, timeout=3 if status == "timeout" else 60,
                                          module_name="toy_mutants", module_path=toy / "toy_mutants.py",
                                          code=code, extra_path=toy)
        assert got == status, (key, detail)
        if status == "failed":
            assert "test_toy_mutants.py::test_" in detail
    assert mutate.run_tests(toy / "test_toy_mutants.py", toy, timeout=8, extra_path=toy)[0] == "passed"


def test_equivalent_file_and_table(tmp_path):
    assert mutate.read_equivalent()          # the project's file parses
    f = tmp_path / "eq.txt"
    f.write_text("# comment\n\ntoy :: f :: a < b => a <= b :: a and b are never equal\n")
    assert mutate.read_equivalent(f) == {"toy :: f :: a < b => a <= b": "a and b are never equal"}
    f.write_text("toy :: f :: no reason\n")
    with pytest.raises(ValueError):
        mutate.read_equivalent(f)
    ms = [mutate.Mutant("toy", "f", 1, "compare", "a", "b", status=s)
          for s in ("killed", "killed", "killed", "survived", "equivalent", "timeout")]
    assert "| toy | 6 | 1 | 3 | 1 | 1 | 60.0 % |" in mutate.table({"toy": ms})


def test_every_library_module_has_mutants_and_listing_works(capsys):
    for module in mutate.MODULES:
        assert len(mutate.enumerate_mutants(module)) > 10, module
    assert mutate.main(["--list", "offset"]) == 0
    out = capsys.readouterr().out
    assert "offset :: offset_robust :: np.abs(p) => p" in textwrap.dedent(out)
