"""Mutation testing of ``solutions/``: does each module's own test file notice a small change?

    nice -n 15 python -m tools.mutate [MODULE ...] [--quick] [--rerun] [--only TEXT] [--list]

Each mutant is one small change to one function of ``solutions/MODULE.py`` (a comparison
flipped, ``+``/``-``, ``*``/``/``, ``&``/``|`` swapped, a numeric constant times 10 or divided
by 10, ``np.minimum``/``np.maximum`` and their kin swapped, a wrapper such as ``np.abs`` or
``normalize`` dropped, a unary minus or ``~`` dropped). It runs ``tests/test_MODULE.py`` in a
forked child that imports the mutated source in place of the module (nothing is written to
``solutions/``), with ``pytest -x`` and a timeout; a failing test kills the mutant.

Mutants listed in ``tools/mutants_equivalent.txt`` (they cannot change any result; one line
each with the reason) are not run and do not count. The command prints, per module, the
mutants, equivalent, killed, survived, timed out and the score ``killed / (mutants -
equivalent)``, then every survivor and time-out with its line. Results go to
``build/mutants/MODULE.json``; ``--rerun`` runs only the mutants that survived or timed out
there last time (quick while writing tests). ``--quick`` runs at most 12 mutants per module,
evenly spread, to check that the machinery works.
"""
from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import re
import signal
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EQUIVALENT_FILE = ROOT / "tools" / "mutants_equivalent.txt"
RESULTS_DIR = ROOT / "build" / "mutants"
MODULES = ("sphere", "triangle", "aabb", "optics", "offset", "camera", "shading", "bvh", "accel")
QUICK_MAX = 12
PYTEST_ARGS = ["-x", "-q", "-p", "no:cacheprovider", "-p", "no:nbval", "--noconftest",
               "-o", "addopts=", "-W", "ignore::DeprecationWarning"]

COMPARE_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
                ast.Eq: ast.NotEq, ast.NotEq: ast.Eq}
BINOP_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
              ast.FloorDiv: ast.Mult, ast.Pow: ast.Mult, ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd}
NP_SWAP = {"minimum": "maximum", "maximum": "minimum", "fmin": "fmax", "fmax": "fmin",
           "min": "max", "max": "min", "argmin": "argmax", "argmax": "argmin",
           "any": "all", "all": "any", "floor": "ceil", "ceil": "floor"}
WRAPPERS = {"np.abs", "np.sqrt", "np.clip", "normalize"}  # call dropped, first argument kept
SHAPE_METHODS = {"reshape", "transpose"}
SHAPE_FUNCTIONS = {"np.full": 0, "np.zeros": 0, "np.ones": 0, "np.empty": 0}  # first argument: a shape
SKIP_KEYWORDS = {"axis", "dtype", "kind", "minlength"}   # constants there only break shapes


@dataclass
class Mutant:
    module: str
    function: str
    line: int
    kind: str
    before: str
    after: str
    index: int = 0        # position in the module's enumeration
    key: str = ""         # stable name, what tools/mutants_equivalent.txt refers to
    status: str = ""      # killed, survived, timeout, equivalent
    detail: str = ""      # the test that killed it, or the equivalence reason
    seconds: float = 0.0


def _name(node: ast.AST) -> str:
    return ast.unparse(node)


class _Mutator(ast.NodeTransformer):
    """Enumerates mutation sites in function bodies (and defaults); with ``target`` set,
    applies only the mutation of that number."""

    def __init__(self, target: int | None = None) -> None:
        self.target = target
        self.found: list[tuple[str, int, str, str, str]] = []  # function, line, kind, before, after
        self.functions: list[str] = []
        self.skip = 0
        self.parents: list[ast.AST] = []
        self.default_of: str | None = None

    def visit(self, node):
        self.parents.append(node)
        try:
            return super().visit(node)
        finally:
            self.parents.pop()

    def _context(self):
        """The nearest enclosing expression worth showing (a constant alone says little)."""
        for parent in reversed(self.parents[:-1]):
            if isinstance(parent, (ast.BinOp, ast.Compare, ast.Call, ast.BoolOp, ast.UnaryOp)):
                return parent
            if isinstance(parent, ast.stmt):
                return parent if "\n" not in _name(parent) else self.parents[-1]
        return self.parents[-1]

    def _shown(self, node, field_name, value):
        """(before, after) text of the context with ``node.field_name`` set to ``value``."""
        context = self._context()
        old = getattr(node, field_name)
        before = _name(context)
        setattr(node, field_name, value)
        after = _name(context)
        setattr(node, field_name, old)
        return before, after

    # -- structure: what is mutated and what is not --------------------------------------
    def visit_FunctionDef(self, node):
        self.functions.append(node.name)
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        positional = node.args.posonlyargs + node.args.args
        names = [a.arg for a in positional[len(positional) - len(node.args.defaults):]]
        node.args.defaults = [self._default(n, d) for n, d in zip(names, node.args.defaults)]
        node.args.kw_defaults = [d if d is None else self._default(a.arg, d)
                                 for a, d in zip(node.args.kwonlyargs, node.args.kw_defaults)]
        new_body = [self.visit(s) for s in body]
        node.body = node.body[:len(node.body) - len(body)] + new_body
        self.functions.pop()
        return node

    visit_AsyncFunctionDef = visit_FunctionDef

    def _default(self, name, node):
        """A default argument value, shown as ``name=value``."""
        self.default_of = name
        try:
            return self.visit(node)
        finally:
            self.default_of = None

    def visit_ClassDef(self, node):
        self.functions.append(node.name)
        node.body = [self.visit(s) if isinstance(s, (ast.FunctionDef, ast.ClassDef)) else s for s in node.body]
        self.functions.pop()
        return node

    def visit_Module(self, node):
        node.body = [self.visit(s) if isinstance(s, (ast.FunctionDef, ast.ClassDef)) else s for s in node.body]
        return node

    def _skipped(self, node):
        self.skip += 1
        try:
            return self.generic_visit(node)
        finally:
            self.skip -= 1

    def visit_Raise(self, node):   # error messages
        return node

    def visit_JoinedStr(self, node):
        return node

    def visit_Subscript(self, node):  # constants in indices only break shapes
        node.value = self.visit(node.value)
        node.slice = self._skipped(node.slice)
        return node

    def visit_keyword(self, node):
        if node.arg in SKIP_KEYWORDS:
            return node
        return self.generic_visit(node)

    def visit_AnnAssign(self, node):
        if node.value is not None:
            node.value = self.visit(node.value)
        return node

    # -- mutation sites ------------------------------------------------------------------
    def _offer(self, node, kind, replacement, shown=None):
        if self.skip or not self.functions:
            return node
        number = len(self.found)
        before, after = shown or (_name(node), _name(replacement))
        if self.default_of:
            before, after = f"{self.default_of}={before}", f"{self.default_of}={after}"
        self.found.append((".".join(self.functions), node.lineno, kind, before, after))
        if number == self.target:
            return ast.copy_location(replacement, node)
        return node

    def _each(self, node, options, shown=None):
        """Offer each (kind, replacement) in turn; the applied one (if any) is returned."""
        result = node
        for i, (kind, replacement) in enumerate(options):
            out = self._offer(node, kind, replacement, shown[i] if shown else None)
            if out is not node:
                result = out
        return result

    def visit_Compare(self, node):
        node = self.generic_visit(node)
        options = []
        for i, op in enumerate(node.ops):
            if type(op) in COMPARE_SWAP:
                new = copy.deepcopy(node)
                new.ops[i] = COMPARE_SWAP[type(op)]()
                options.append(("compare", new))
        return self._each(node, options)

    def visit_BinOp(self, node):
        node = self.generic_visit(node)
        if type(node.op) not in BINOP_SWAP or isinstance(node.left, ast.Constant) and isinstance(node.left.value, str):
            return node
        new = copy.deepcopy(node)
        new.op = BINOP_SWAP[type(node.op)]()
        return self._each(node, [("operator", new)])

    def visit_AugAssign(self, node):
        node = self.generic_visit(node)
        if type(node.op) not in BINOP_SWAP:
            return node
        new = copy.deepcopy(node)
        new.op = BINOP_SWAP[type(node.op)]()
        if self.skip or not self.functions:
            return node
        number = len(self.found)
        self.found.append((".".join(self.functions), node.lineno, "operator", _name(node), _name(new)))
        return ast.copy_location(new, node) if number == self.target else node

    def visit_BoolOp(self, node):
        node = self.generic_visit(node)
        new = copy.deepcopy(node)
        new.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        return self._each(node, [("operator", new)])

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant) \
                and isinstance(node.operand.value, (int, float)) and not isinstance(node.operand.value, bool):
            return self._constant(node, -node.operand.value)  # -1 is one constant
        node = self.generic_visit(node)
        if isinstance(node.op, (ast.USub, ast.Invert, ast.Not)):
            return self._each(node, [("unary dropped", copy.deepcopy(node.operand))])
        return node

    def visit_Constant(self, node):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return node
        return self._constant(node, value)

    def _constant(self, node, value):
        """``value`` times 10 and divided by 10 (ints: truncated); zero is left alone."""
        if value == 0:
            return node
        options = [value * 10, int(value / 10) if isinstance(value, int) else value / 10]
        values = [v for v in dict.fromkeys(options) if v != value]
        new = [ast.Constant(v) if v >= 0 else ast.UnaryOp(ast.USub(), ast.Constant(-v)) for v in values]
        shown = []
        for replacement in new:
            context = self._context() if isinstance(node, ast.Constant) else node
            before = _name(context)
            if isinstance(node, ast.Constant):
                old = node.value
                node.value = replacement.value if isinstance(replacement, ast.Constant) else -replacement.operand.value
                after = _name(context)
                node.value = old
            else:
                after = _name(replacement)
            shown.append((before, after))
        return self._each(node, [("constant", r) for r in new], shown)

    def visit_Attribute(self, node):
        node = self.generic_visit(node)
        if isinstance(node.value, ast.Name) and node.value.id == "np" and node.attr in NP_SWAP:
            new = ast.Attribute(value=ast.Name("np", ast.Load()), attr=NP_SWAP[node.attr], ctx=node.ctx)
            return self._each(node, [("function swapped", new)], [self._shown(node, "attr", new.attr)])
        return node

    def visit_Call(self, node):
        name = _name(node.func)
        if name.rsplit(".", 1)[-1] in SHAPE_METHODS or name in SHAPE_FUNCTIONS:
            # shapes and axes: a constant changed there only raises
            node.func = self.visit(node.func)
            first = SHAPE_FUNCTIONS.get(name)
            node.args = [self._skipped(a) if first is None or i == 0 else self.visit(a)
                         for i, a in enumerate(node.args)]
            node.keywords = [self.visit(k) for k in node.keywords]
        else:
            node = self.generic_visit(node)
        if _name(node.func) in WRAPPERS and node.args and not isinstance(node.args[0], ast.Starred):
            return self._each(node, [("wrapper dropped", copy.deepcopy(node.args[0]))])
        return node


def source_path(module: str) -> Path:
    return ROOT / "solutions" / f"{module}.py"


def test_path(module: str) -> Path:
    return ROOT / "tests" / f"test_{module}.py"


def enumerate_mutants(module: str, path: Path | None = None) -> list[Mutant]:
    """Every mutant of a module, with its stable key (function, code before => after, and
    the occurrence number when the same change appears more than once in that function)."""
    path = path or source_path(module)
    finder = _Mutator()
    finder.visit(ast.parse(path.read_text()))
    mutants, seen = [], {}
    for i, (function, line, kind, before, after) in enumerate(finder.found):
        base = f"{module} :: {function} :: {before} => {after}"
        seen[base] = seen.get(base, 0) + 1
        key = base if seen[base] == 1 else f"{module} :: {function} #{seen[base]} :: {before} => {after}"
        mutants.append(Mutant(module, function, line, kind, before, after, i, key))
    return mutants


def mutated_source(path: Path, index: int) -> str:
    tree = _Mutator(target=index).visit(ast.parse(path.read_text()))
    return ast.unparse(ast.fix_missing_locations(tree))


def equivalent_reason(m: Mutant, equivalent: dict[str, str]) -> str | None:
    """Why ``m`` is equivalent, if it is listed (alone, or its whole function as ``*``)."""
    function = m.key.split(" :: ")[1].split(" #")[0]
    return equivalent.get(m.key) or equivalent.get(f"{m.module} :: {function} :: *")


def read_equivalent(path: Path = EQUIVALENT_FILE) -> dict[str, str]:
    """``key :: reason`` lines of the equivalent-mutants file (``#`` starts a comment line)."""
    found = {}
    if not path.exists():
        return found
    for raw in path.read_text().splitlines():
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        parts = raw.rsplit(" :: ", 1)
        if len(parts) != 2 or parts[0].count(" :: ") != 2 or not (" => " in parts[0] or parts[0].endswith(" :: *")):
            raise ValueError(f"{path}: expected 'module :: function :: before => after :: reason': {raw!r}")
        found[parts[0].strip()] = parts[1].strip()
    return found


class _Finder:
    """Meta path finder giving the mutated source for one module name."""

    def __init__(self, name: str, path: Path, code: str) -> None:
        self.name, self.path, self.code = name, path, code

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name:
            return None
        import importlib.util
        return importlib.util.spec_from_loader(fullname, self, origin=str(self.path))

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        import linecache
        module.__file__ = str(self.path)
        # inspect.getsource (the notebooks paste exercise sources) must see the mutant's text
        lines = self.code.splitlines(keepends=True)
        linecache.cache[str(self.path)] = (len(self.code), None, lines, str(self.path))
        exec(compile(self.code, str(self.path), "exec"), module.__dict__)


class _KillersFirst:
    """pytest plugin: run first the tests that killed the most mutants so far (with ``-x`` a
    mutant then usually dies in its first test or two); otherwise keep the file's order."""

    def __init__(self, kills: dict[str, int]) -> None:
        self.kills = kills

    def pytest_collection_modifyitems(self, session, config, items):
        order = {id(item): i for i, item in enumerate(items)}
        items.sort(key=lambda item: (-self.kills.get(item.nodeid, 0), order[id(item)]))


def run_tests(tests: Path, cwd: Path, timeout: float, module_name: str | None = None,
              module_path: Path | None = None, code: str | None = None,
              extra_path: Path | None = None, kills: dict[str, int] | None = None) -> tuple[str, str, float]:
    """Run pytest on ``tests`` in a forked child, with ``module_name`` replaced by ``code``.
    Returns ``(status, detail, seconds)``: status ``passed``, ``failed`` or ``timeout``;
    ``detail`` names the first failing test. ``kills`` (test id: mutants killed) orders the tests."""
    log = tempfile.NamedTemporaryFile(prefix="mutant-", suffix=".log", delete=False)
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        status = 3
        try:
            os.dup2(log.fileno(), 1)
            os.dup2(log.fileno(), 2)
            # (a parent that is itself a pytest run has replaced sys.stdout: write to the log)
            sys.stdout = sys.__stdout__ = open(1, "w", closefd=False)
            sys.stderr = sys.__stderr__ = open(2, "w", closefd=False)
            os.chdir(cwd)
            for p in (cwd, extra_path):
                if p is not None and str(p) not in sys.path:
                    sys.path.insert(0, str(p))
            # The tree this tool lives in, not the one an editable install points to (a copy
            # of the repository then measures its own tests).
            sys.meta_path[:] = [f for f in sys.meta_path
                                if not getattr(f, "__module__", "").startswith("__editable__")]
            # Modules of the tree already imported (when the parent is itself a test run)
            # would hold the unmutated functions: import them afresh.
            for name, module in list(sys.modules.items()):
                where = getattr(module, "__file__", None) or ""
                if (where.startswith(str(cwd)) and "site-packages" not in where
                        and name != __name__ and not name.startswith("tools")):
                    del sys.modules[name]
            if code is not None:
                sys.meta_path.insert(0, _Finder(module_name, module_path, code))
            import pytest
            status = int(pytest.main([str(tests), *PYTEST_ARGS], plugins=[_KillersFirst(kills or {})]))
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(status)
    log.close()
    deadline = start + timeout
    while True:
        done, wait_status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.unlink(log.name)
            return "timeout", f"over {timeout:.0f} s", time.monotonic() - start
        time.sleep(0.02)
    seconds = time.monotonic() - start
    text = Path(log.name).read_text(errors="replace")
    os.unlink(log.name)
    code_ = os.waitstatus_to_exitcode(wait_status)
    if code_ == 0:
        return "passed", "", seconds
    failed = re.search(r"^(FAILED|ERROR) (\S+)", text, re.M)
    return "failed", failed.group(2) if failed else f"exit {code_}", seconds


def run_module(module: str, quick: bool = False, rerun: bool = False, only: str | None = None,
               equivalent: dict[str, str] | None = None, out=print) -> list[Mutant]:
    equivalent = read_equivalent() if equivalent is None else equivalent
    path, tests = source_path(module), test_path(module)
    mutants = enumerate_mutants(module, path)
    known = {m.key: equivalent_reason(m, equivalent) for m in mutants if equivalent_reason(m, equivalent)}
    listed = {k for k in equivalent if k.startswith(module + " :: ")}
    functions = {f"{module} :: {m.key.split(' :: ')[1].split(' #')[0]} :: *" for m in mutants}
    for stale in sorted(listed - set(known) - functions):
        out(f"warning: equivalent mutant not found (stale entry?): {stale}")
    previous = {}
    if rerun and (RESULTS_DIR / f"{module}.json").exists():
        previous = {m["key"]: m for m in json.loads((RESULTS_DIR / f"{module}.json").read_text())}
    status, detail, baseline = run_tests(tests, ROOT, timeout=600)
    if status != "passed":
        raise SystemExit(f"{tests.name} fails on the unmutated library ({detail}): fix that first")
    timeout = 10 + 4 * baseline
    chosen = [m for m in mutants if m.key not in known]
    if only:
        chosen = [m for m in chosen if only in m.key]
    if rerun and previous:
        chosen = [m for m in chosen if previous.get(m.key, {}).get("status") not in ("killed",)]
    if quick and len(chosen) > QUICK_MAX:
        step = len(chosen) / QUICK_MAX
        chosen = [chosen[int(i * step)] for i in range(QUICK_MAX)]
    chosen_keys = {m.key for m in chosen}
    kills: dict[str, int] = {}
    out(f"{module}: {len(mutants)} mutants, {len(known)} equivalent, running {len(chosen)} "
        f"(baseline {baseline:.1f} s, timeout {timeout:.0f} s)")
    for m in mutants:
        if m.key in known:
            m.status, m.detail = "equivalent", known[m.key]
        elif m.key not in chosen_keys:
            old = previous.get(m.key)
            if old:  # kept from the previous run
                m.status, m.detail, m.seconds = old["status"], old["detail"], old["seconds"]
            continue
        else:
            status, detail, seconds = run_tests(tests, ROOT, timeout, f"solutions.{module}", path,
                                                mutated_source(path, m.index), kills=kills)
            m.status = {"passed": "survived", "failed": "killed", "timeout": "timeout"}[status]
            m.detail, m.seconds = detail, seconds
            if m.status == "killed":
                kills[detail] = kills.get(detail, 0) + 1
            if m.status != "killed":
                out(f"  {m.status}: L{m.line} {m.key}")
    if not (quick or only):
        RESULTS_DIR.mkdir(parents=True, exist_ok=True)
        (RESULTS_DIR / f"{module}.json").write_text(json.dumps([asdict(m) for m in mutants], indent=1))
    return [m for m in mutants if m.status]


def table(results: dict[str, list[Mutant]]) -> str:
    rows = ["| module | mutants | equivalent | killed | survived | timed out | score |",
            "|---|---|---|---|---|---|---|"]
    for module, mutants in results.items():
        count = {s: sum(m.status == s for m in mutants) for s in ("equivalent", "killed", "survived", "timeout")}
        live = len(mutants) - count["equivalent"]
        score = f"{100 * count['killed'] / live:.1f} %" if live else "-"
        rows.append(f"| {module} | {len(mutants)} | {count['equivalent']} | {count['killed']} | "
                    f"{count['survived']} | {count['timeout']} | {score} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.mutate", description=__doc__.split("\n")[0])
    parser.add_argument("modules", nargs="*", help=f"modules of solutions/ (default: {' '.join(MODULES)})")
    parser.add_argument("--quick", action="store_true", help=f"at most {QUICK_MAX} mutants per module")
    parser.add_argument("--rerun", action="store_true", help="only the last run's survivors and time-outs")
    parser.add_argument("--only", help="only mutants whose key contains this text")
    parser.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    parser.add_argument("--table", metavar="DIR", type=Path,
                        help="print the table of results saved in DIR (e.g. build/mutants), run nothing")
    args = parser.parse_args(argv)
    modules = args.modules or list(MODULES)
    for module in modules:
        if not source_path(module).exists() or not test_path(module).exists():
            parser.error(f"{module}: needs solutions/{module}.py and tests/test_{module}.py")
    equivalent = read_equivalent()
    if args.table:
        results = {}
        for module in modules:
            saved = args.table / f"{module}.json"
            if saved.exists():
                results[module] = [Mutant(**m) for m in json.loads(saved.read_text())]
                for m in results[module]:   # today's list of equivalent mutants applies
                    if equivalent_reason(m, equivalent):
                        m.status, m.detail = "equivalent", equivalent_reason(m, equivalent)
        print(table(results))
        return 0
    if args.list:
        for module in modules:
            for m in enumerate_mutants(module):
                mark = "  (equivalent)" if equivalent_reason(m, equivalent) else ""
                print(f"L{m.line:<4} {m.kind:16} {m.key}{mark}")
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import numpy  # noqa: F401  (imported once here, shared by every forked child)
    import pytest  # noqa: F401
    results = {}
    for module in modules:
        results[module] = run_module(module, args.quick, args.rerun, args.only, equivalent)
    print()
    print(table(results))
    left = [m for ms in results.values() for m in ms if m.status in ("survived", "timeout")]
    if left:
        print("\nsurvived or timed out:")
        for m in left:
            print(f"  {m.status:8} L{m.line:<4} {m.key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
