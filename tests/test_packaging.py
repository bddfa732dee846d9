"""What the course imports at run time must be installed by `pip install -e .` (the README's
course command), not only by the test extra: a learner's fresh clone has nothing else."""
from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent
LOCAL = {"solutions", "autograder", "tools", "benchmarks", "tests"}


def _optional(tree: ast.AST) -> set[int]:
    """Line numbers of imports guarded by ``try: ... except ImportError``."""
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(
                isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError")
                or isinstance(h.type, ast.Tuple) and any(getattr(e, "id", "") in ("ImportError", "ModuleNotFoundError") for e in h.type.elts)
                for h in node.handlers):
            lines |= {n.lineno for stmt in node.body for n in ast.walk(stmt) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return lines


def imported_modules(source: str) -> set[str]:
    tree = ast.parse(source)
    skip = _optional(tree)
    names = set()
    for node in ast.walk(tree):
        if node.lineno in skip if hasattr(node, "lineno") else False:
            continue
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names - LOCAL - set(sys.stdlib_module_names) - {"__future__"}


def runtime_sources() -> dict[str, str]:
    files = {p: p.read_text(encoding="utf-8") for d in ("solutions", "autograder") for p in (ROOT / d).rglob("*.py")}
    for p in (ROOT / "chapters" / "sources").glob("*.py"):
        # code cells only (markdown cells are comments anyway); IPython magics are not Python
        files[p] = "\n".join(line for line in p.read_text(encoding="utf-8").splitlines() if not line.startswith(("%", "!")))
    return {str(p.relative_to(ROOT)): s for p, s in files.items()}


def dependency_closure() -> set[str]:
    """Distributions that `pip install -e .` installs: the dependencies and theirs, recursively."""
    block = re.search(r"^dependencies = \[(.*?)^\]", (ROOT / "pyproject.toml").read_text(), re.S | re.M).group(1)
    todo = [Requirement(r).name for r in re.findall(r'"([^"]+)"', block)]
    seen: set[str] = set()
    while todo:
        name = todo.pop().lower().replace("_", "-")
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for r in map(Requirement, requires):
            if r.marker is None or r.marker.evaluate({"extra": ""}):
                todo.append(r.name)
    return seen


def test_runtime_imports_are_runtime_dependencies():
    closure = dependency_closure()
    owners = md.packages_distributions()
    missing = {}
    for path, source in runtime_sources().items():
        for module in imported_modules(source):
            dists = {d.lower().replace("_", "-") for d in owners.get(module, [module])}
            if not dists & closure:
                missing.setdefault(module, []).append(path)
    assert not missing, f"imported at run time but not installed by `pip install -e .`: {missing}"
