"""What a section measured, printed as it goes and written as Markdown with charts."""
from __future__ import annotations

import platform
import sys
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

NOT_IMPLEMENTED = "not implemented yet"


@dataclass
class Table:
    headers: list[str]
    rows: list[list[Any]] = field(default_factory=list)
    caption: str = ""


@dataclass
class Figure:
    """One headline number beside its target, for the summary table."""
    name: str
    value: str
    target: str
    met: bool | None  # None: no target, or could not be measured


@dataclass
class Section:
    key: str
    title: str
    target: str
    tables: list[Table] = field(default_factory=list)
    charts: list[tuple[str, str]] = field(default_factory=list)   # (file name, caption)
    notes: list[str] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    chart_dir: Path | None = None

    def note(self, text: str) -> None:
        self.notes.append(text)
        print(f"  {text}", flush=True)

    def table(self, headers: list[str], caption: str = "") -> Table:
        t = Table(headers, [], caption)
        self.tables.append(t)
        return t

    def row(self, table: Table, *cells: Any) -> None:
        table.rows.append(list(cells))
        print("  " + " | ".join(f"{h}={fmt(c)}" for h, c in zip(table.headers, cells)), flush=True)

    def figure(self, name: str, value: str, target: str = "", met: bool | None = None) -> None:
        self.figures.append(Figure(name, value, target, met))
        status = "" if met is None else ("  [met]" if met else "  [MISSED]")
        print(f"  => {name}: {value}" + (f" (target {target})" if target else "") + status, flush=True)

    def attempt(self, label: str, fn: Callable[[], Any]) -> Any:
        """Run ``fn``; a stub in the library becomes a note ("not implemented yet") and
        ``None``, and so does any other error, so one missing piece never stops the report."""
        try:
            return fn()
        except NotImplementedError as exc:
            self.note(f"{label}: {NOT_IMPLEMENTED} ({stub_name(exc)})")
        except Exception as exc:  # a bug in a library piece still leaves the rest measured
            self.note(f"{label}: error: {type(exc).__name__}: {exc} ({where(exc)})")
            if "--strict" in sys.argv:
                raise
        return None

    def chart(self, name: str, caption: str, draw: Callable[[Any], None], ncols: int = 1) -> None:
        """Draw with ``draw(ax)`` (``draw(axes)`` for ``ncols > 1``) and save ``name`` into the chart folder."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, ncols, figsize=(6.4 if ncols == 1 else 5.2 * ncols, 4.2), dpi=100)
        draw(ax)
        for a in np.atleast_1d(ax):
            a.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        self.chart_dir.mkdir(parents=True, exist_ok=True)
        fig.savefig(self.chart_dir / name, metadata={"Software": None})
        plt.close(fig)
        self.charts.append((name, caption))


def stub_name(exc: BaseException) -> str:
    """``module.function`` of the innermost frame: the stub that raised."""
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    module = Path(frame.filename).stem
    return f"{module}.{frame.name}"


def where(exc: BaseException) -> str:
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    return f"{Path(frame.filename).name}:{frame.lineno}"


def fmt(x: Any) -> str:
    """Numbers with three significant digits, large ones with thousands separators."""
    if x is None:
        return "–"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return f"{int(x):,}"
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if not np.isfinite(x):
            return str(x)
        if x == 0:
            return "0"
        if abs(x) >= 1e4:
            return f"{x:,.0f}"
        if abs(x) < 1e-3:
            return f"{x:.2e}"
        return f"{x:.3g}"
    return str(x)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os
    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, "
            f"numpy {np.__version__}")


def summary_table(sections: list[Section]) -> list[str]:
    """Markdown rows: every headline figure beside its target."""
    out = ["| section | figure | measured | target | met |", "|---|---|---|---|---|"]
    for s in sections:
        for f in s.figures:
            met = "–" if f.met is None else ("yes" if f.met else "**no**")
            out.append(f"| {s.title} | {f.name} | {f.value} | {f.target or '–'} | {met} |")
    return out


def markdown(sections: list[Section], header: list[str]) -> str:
    """The whole report: a summary of headline figures against targets, then each section."""
    out = ["# Benchmarks", "", *header, "", "## Summary", "", *summary_table(sections)]
    for s in sections:
        out += ["", f"## {s.title}", "", f"Target: {s.target}", ""]
        for t in s.tables:
            if t.caption:
                out += [t.caption, ""]
            out.append("| " + " | ".join(t.headers) + " |")
            out.append("|" + "---|" * len(t.headers))
            out += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in t.rows]
            out.append("")
        for name, caption in s.charts:
            out += [f"![{caption}](report/{name})", ""]
        out += [f"- {n}" for n in s.notes]
    return "\n".join(out).rstrip() + "\n"
