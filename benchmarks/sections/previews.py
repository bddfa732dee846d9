"""7. Live previews: the re-render latency of every chapter's 320x240 preview."""
from __future__ import annotations

import json
import subprocess
import sys

from ..workloads import ROOT

KEY = "previews"
TITLE = "7. Live previews"
TARGET = "re-render (render + PNG) at 320×240 ≤ 100 ms for chapters 1–5, ≤ 300 ms for the chapter-6 mesh scene"
CHAPTERS = ("01_rays", "02_spheres", "03_triangles", "04_phong", "05_reflection", "06_bvh")


def budget_ms(chapter: str) -> float:
    return 300.0 if chapter.startswith("06") else 100.0


def chapter_latency(chapter: str) -> list[dict] | str:
    """Run the chapter's solved notebook in a fresh process and time its previews."""
    source = ROOT / "chapters/sources" / f"{chapter}.py"
    if not source.exists():
        return "no chapter source yet"
    r = subprocess.run([sys.executable, "-m", "benchmarks.preview_latency", str(source)], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        last = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "failed"
        return "not implemented yet" if "NotImplementedError" in last else f"error: {last}"
    return json.loads(r.stdout.strip().splitlines()[-1]) or "no live preview in the notebook"


def run(sec, ctx):
    if ctx.quick:
        sec.note("skipped in quick mode (each chapter's notebook is run to build its previews)")
        return
    tab = sec.table(["chapter", "control moved", "size", "ms per re-render (median)", "budget ms"])
    chart = {}
    for chapter in CHAPTERS:
        got = chapter_latency(chapter)
        if isinstance(got, str):
            sec.row(tab, chapter, got, "–", None, budget_ms(chapter))
            continue
        for p in got:
            sec.row(tab, chapter, p["control"], f"{p['width']}×{p['height']}", p["ms_median"], budget_ms(chapter))
        worst = max(p["ms_median"] for p in got)
        chart[chapter] = worst
        sec.figure(f"preview re-render, {chapter}", f"{worst:.0f} ms", f"≤ {budget_ms(chapter):.0f} ms",
                   worst <= budget_ms(chapter))
    if chart:
        sec.chart("previews.png", "slowest preview of each chapter against its budget", lambda ax: draw(ax, chart))


def draw(ax, chart):
    names = list(chart)
    ax.bar(names, [chart[n] for n in names], color=["C3" if chart[n] > budget_ms(n) else "C2" for n in names])
    ax.plot(names, [budget_ms(n) for n in names], "k_", markersize=30, label="budget")
    ax.set_ylabel("ms per re-render")
    ax.tick_params(axis="x", labelrotation=20)
    ax.legend()
