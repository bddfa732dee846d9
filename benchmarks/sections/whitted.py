"""1. The article's Whitted scene against the article's own JavaScript under Node."""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from ..timing import time_once
from ..workloads import ROOT

KEY = "whitted"
TITLE = "1. Whitted scene"
TARGET = "400×300, depth 4: ≤ 0.5× the article's JavaScript (Node) time; match with the article's image"
SCENE = ROOT / "assets/scenes/article.json"
REFERENCE = ROOT / "assets/reference/article_400x300.png"
NODE_TOOL = ROOT.parent / "shared/tools/article_reference.py"


def node_ms(runs: int) -> float | None:
    """Median ms of the article's JS in Node, if the (optional) tool is beside the project."""
    if not NODE_TOOL.exists():
        return None
    with tempfile.TemporaryDirectory() as td:
        r = subprocess.run([sys.executable, str(NODE_TOOL), str(Path(td) / "js.png"), "--runs", str(runs)],
                           capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        return None
    return float(json.loads(r.stdout.strip().splitlines()[-1])["ms_median"])


def run(sec, ctx):
    from solutions import compare_images, load_png, load_scene, render
    scene = sec.attempt("load article.json", lambda: load_scene(str(SCENE)))
    if scene is None:
        return
    js_runs, pairs = (3, 1) if ctx.quick else (7, 3)
    ours, js = [], []
    for _ in range(pairs):   # alternate: each JS measurement next to one of ours, in one sitting
        t = sec.attempt("render", lambda: time_once(lambda: render(scene, 400, 300), ctx.runs))
        if t is None:
            return
        ours.append(t)
        js.append(node_ms(js_runs))
    image, stats = ours[-1].result
    ours_ms = statistics.median(t.ms for t in ours)
    tab = sec.table(["implementation", "ms (median)", "runs"])
    sec.row(tab, "ours (numpy)", ours_ms, pairs * ctx.runs)
    if None in js:
        sec.row(tab, "article's JS (Node)", "not available", 0)
        sec.figure("time vs the article's JS", "not available", "≤ 0.5×")
    else:
        rel = statistics.median(t.ms / j for t, j in zip(ours, js))
        sec.row(tab, "article's JS (Node)", statistics.median(js), pairs * js_runs)
        sec.figure("time vs the article's JS", f"{rel:.2f}×", "≤ 0.5×", rel <= 0.5)
        sec.note(f"ratio: median of {pairs} pairs (our median of {ctx.runs}, then the JS median of {js_runs} "
                 "in one Node process, first render included as the tool does)")
    if REFERENCE.exists():
        cmp = compare_images(image, load_png(str(REFERENCE)))
        sec.figure("pixels within 1/255 of the article's image", f"{100 * cmp['fraction_ok']:.3f} %")
        sec.note(f"max channel difference {cmp['max_diff']}/255, PSNR {cmp['psnr']:.1f} dB")
    sec.note(f"rays: {stats.primary_rays:,} primary, {stats.shadow_rays:,} shadow "
             f"({stats.shadow_rays_skipped:,} skipped), {stats.secondary_rays:,} secondary")
