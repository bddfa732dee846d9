"""A learner's view: JupyterLab in headless Chromium runs every chapter as the README starts it.

For each chapter: open it in JupyterLab started in ``chapters/`` with the course's settings
(``chapters/.jupyter/lab/settings``, as the README's command), Run All, and check that no cell
wrote to stderr (errors, tracebacks, warnings), that no output is longer than 40 lines, and
that every live preview shows a new picture after its slider moves. Chapter 06's cost view
must toggle (a colour bar appears, the picture changes, and it follows the leaf-size slider).
Run All times and slider latencies (key press to new picture, median of the moves) are
measured and reported in ``build/browser/report.json`` and on the terminal, not asserted: they
depend on the machine. A screenshot of every chapter's preview is saved in ``build/browser/``.

It needs Debian's ``chromium`` (``.ci/run`` installs it; Playwright's own browser download is
not used).
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tools import notebooks as nbt

ROOT = Path(__file__).resolve().parents[1]
ARTEFACTS = ROOT / "build" / "browser"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
CHAPTERS = ["01_rays", "02_spheres", "03_triangles", "04_phong", "05_reflection", "06_bvh"]
BUDGET_MS = {"06_bvh": 300}            # the targets, reported beside the latencies
MAX_OUTPUT_LINES = 40
MOVES = 5

if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI: chromium is not installed; .ci/run should have installed it")
    pytest.skip("no chromium on this machine (apt-get install chromium)", allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on localhost, started in a copy of ``chapters/`` as the README's command does."""
    work = tmp_path_factory.mktemp("lab")
    shutil.copytree(ROOT / "chapters", work / "chapters", ignore=shutil.ignore_patterns("sources"))
    port, token = _free_port(), "browser-test"
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(work / "cfg"), JUPYTER_RUNTIME_DIR=str(work / "rt"),
               JUPYTER_DATA_DIR=str(Path(sys.prefix) / "share" / "jupyter"))
    log = open(work / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", f"--port={port}",
         "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={token}",
         *nbt.COURSE_LAB_ARGS],
        cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), 0.2).close()
            break
        except OSError:
            time.sleep(0.2)
    else:
        proc.kill()
        raise RuntimeError(f"JupyterLab did not start: {(work / 'lab.log').read_text()[-2000:]}")
    yield f"http://127.0.0.1:{port}", token, work
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def report():
    """Run All times and latencies of every chapter, written to build/browser/report.json."""
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    found: dict = {}
    yield found
    (ARTEFACTS / "report.json").write_text(json.dumps(found, indent=2) + "\n", encoding="utf-8")
    lines = ["", "browser: chapter, Run All, slider latency (key press to new picture, median of moves)"]
    for chapter, r in found.items():
        lat = "; ".join(f"{k} {v['median_ms']:.0f} ms (spread {v['min_ms']:.0f}-{v['max_ms']:.0f})"
                        for k, v in r.get("latency", {}).items())
        lines.append(f"  {chapter}: Run All {r.get('run_all_s', float('nan')):.1f} s; {lat}"
                     f" (target {BUDGET_MS.get(chapter, 100)} ms)")
    print("\n".join(lines))


def _api(url: str, token: str, path: str, method: str = "GET"):
    req = urllib.request.Request(f"{url}{path}?token={token}", method=method)
    with urllib.request.urlopen(req, timeout=30) as r:
        body = r.read()
    return json.loads(body) if body else None


# In the page: remember when the readout of a slider gets Enter, and when the preview's picture
# next changes (ipywidgets swaps the <img>'s src for every new PNG).
_WATCH = """([root, readout]) => {
  const img = root.querySelector('img');
  window.__rt = {pressed: null, changed: null, src: img.src};
  const onKey = e => {
    if (e.key === 'Enter' && window.__rt.pressed === null) { window.__rt.pressed = performance.now(); }
  };
  window.addEventListener('keydown', onKey, {capture: true});
  window.__rt.stop = () => window.removeEventListener('keydown', onKey, {capture: true});
  const obs = new MutationObserver(() => {
    if (img.src !== window.__rt.src && window.__rt.changed === null) { window.__rt.changed = performance.now(); obs.disconnect(); }
  });
  obs.observe(img, {attributes: true, attributeFilter: ['src']});
}"""


def _move(page, preview, slider_text: str, value) -> float:
    """Type ``value`` into the readout of the preview's slider labelled ``slider_text`` and
    return the ms from the Enter key to the new picture."""
    slider = preview.locator(".widget-slider", has_text=slider_text).first
    readout = slider.locator(".widget-readout").first
    page.evaluate(_WATCH, [preview.element_handle(), readout.element_handle()])
    readout.click()
    page.keyboard.press("Control+a")
    page.keyboard.type(f"{value:g}")
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.__rt.changed !== null", timeout=30_000)
    ms = page.evaluate("() => { window.__rt.stop(); return window.__rt.changed - window.__rt.pressed; }")
    assert 0 <= ms < 30_000, f"latency {ms} ms: the key press or the new picture was not seen"
    return ms


_STATE = """() => {
  const prompts = Array.from(document.querySelectorAll('.jp-CodeCell .jp-InputArea-prompt')).map(e => e.textContent);
  return {cells: prompts.length, running: prompts.filter(t => t.includes('*')).length,
          done: prompts.filter(t => /\\[\\d+\\]/.test(t)).length,
          blank: prompts.filter(t => !t.includes('*') && !/\\[\\d+\\]/.test(t)).length,
          errors: document.querySelectorAll('.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]').length};
}"""


def _run_all(page) -> None:
    page.locator(".lm-MenuBar-item", has_text="Run").first.click()
    page.locator(".lm-Menu-item", has_text="Run All Cells").first.click()


def _wait_for_run_all(page, timeout_s: float) -> dict:
    """Wait until Run All has finished (every code cell numbered, or it stopped at an error).
    If nothing has started after 30 s (the menu click was lost), ask once more."""
    start = time.time()
    deadline, calm, state, asked_again = start + timeout_s, 0, {}, False
    while time.time() < deadline:
        state = page.evaluate(_STATE)
        if not asked_again and time.time() - start > 30 and state["done"] == 0 and state["running"] == 0:
            asked_again = True
            page.locator(".jp-Notebook").first.click()
            _run_all(page)
        finished = state["done"] > 0 and state["running"] == 0 and (state["blank"] == 0 or state["errors"] > 0)
        calm = calm + 1 if finished else 0
        if calm >= 3:
            return state
        time.sleep(0.5)
    page.screenshot(path=str(ARTEFACTS / "run-all-timeout.png"))
    raise AssertionError(f"Run All did not finish in {timeout_s:.0f} s: {state}")


def _show(preview) -> None:
    """Scroll so that the preview's picture is in the middle of the window (for the screenshot)."""
    preview.locator("img").first.evaluate("e => e.scrollIntoView({block: 'center'})")
    time.sleep(0.3)


def _latency(times: list[float]) -> dict:
    s = sorted(times)
    return {"median_ms": s[len(s) // 2], "min_ms": s[0], "max_ms": s[-1], "moves": len(s)}


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_chapter_runs_and_previews_respond_in_the_browser(lab, browser, report, chapter):
    url, token, work = lab
    nb = f"{chapter}/{chapter}.ipynb"       # the path the learner sees in JupyterLab's file browser
    assert (work / "chapters" / nb).exists(), f"{nb} is missing"
    result = report.setdefault(chapter, {})
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    try:
        # a workspace of its own, so no notebook of another test is restored beside it
        page.goto(f"{url}/lab/workspaces/{chapter}/tree/{nb}?reset&token={token}")
        page.wait_for_selector(".jp-Notebook", timeout=60_000)
        dialog = page.locator(".jp-Dialog .jp-mod-accept")
        try:                                  # the course settings start the kernel by themselves
            dialog.wait_for(timeout=3_000)
            result["kernel_dialog"] = True
            dialog.click()
        except Exception:
            result["kernel_dialog"] = False
        # Run All before the kernel is connected runs nothing: wait for it to be idle first.
        page.locator(".jp-StatusBar-Item", has_text="Idle").first.wait_for(timeout=120_000)
        page.locator(".jp-Notebook").first.click()
        t0 = time.perf_counter()
        _run_all(page)
        state = _wait_for_run_all(page, timeout_s=float(os.environ.get("RT_RUN_ALL_TIMEOUT", 300)))
        result["run_all_s"] = round(time.perf_counter() - t0, 1)
        assert state["blank"] == 0, f"Run All stopped with {state['blank']} code cells not run: {state}"
        news = page.locator(".jp-toast-message, .Toastify__toast", has_text="news")
        assert news.count() == 0, "JupyterLab's news prompt is showing: the course settings were not applied"

        stderr = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
        texts = stderr.all_text_contents()
        assert not texts, f"{len(texts)} cells wrote errors or warnings, the first: {texts[0][:1500]}"
        lengths = page.evaluate("""() => Array.from(document.querySelectorAll('.jp-Cell-outputArea'))
            .map(e => e.textContent.replace(/\\n+$/, '').split('\\n').length)""")
        assert max(lengths) <= MAX_OUTPUT_LINES, \
            f"an output is {max(lengths)} lines long (cell outputs longer than {MAX_OUTPUT_LINES} lines)"

        previews = page.locator(".rt-preview")
        assert previews.count() >= 1, "no live preview in this chapter"
        result["latency"] = {}
        for k in range(previews.count()):
            preview = previews.nth(k)
            preview.scroll_into_view_if_needed()
            slider = preview.locator(".widget-slider", has_text="orbit").first
            old = float(slider.locator(".widget-readout").first.text_content().strip())
            times = [_move(page, preview, "orbit", old + 5 * (i + 1)) for i in range(MOVES)]
            result["latency"][f"preview {k + 1} orbit"] = _latency(times)
            if chapter == "04_phong":                # a material move, to compare with the orbit
                old = float(preview.locator(".widget-slider", has_text="ks").first
                            .locator(".widget-readout").first.text_content().strip())
                times = [_move(page, preview, "ks", round(old + 0.05 * (i + 1), 2)) for i in range(MOVES)]
                result["latency"][f"preview {k + 1} material (ks)"] = _latency(times)
            result.setdefault("status", []).append(preview.locator(".rt-status").first.text_content())
            _show(preview)
            page.screenshot(path=str(ARTEFACTS / f"{chapter}.png"))
            if chapter == "06_bvh":
                _check_cost_view(page, preview, result)
    finally:
        try:
            for kernel in _api(url, token, "/api/kernels"):      # one kernel at a time on 2 cores
                _api(url, token, f"/api/kernels/{kernel['id']}", "DELETE")
        finally:
            page.close()


def _check_cost_view(page, preview, result) -> None:
    """Chapter 06: 'show' switches to the cost view (colour bar, new picture), the leaf-size
    slider changes it, and 'shaded' switches back."""
    colorbar = preview.locator(".rt-colorbar")
    assert colorbar.count() == 0, "a colour bar is shown beside the shaded picture"
    img = preview.locator("img").first
    before = img.get_attribute("src")
    t0 = time.perf_counter()
    preview.locator("button", has_text="nodes visited").first.click()
    colorbar.first.wait_for(timeout=30_000)
    page.wait_for_function("([el, src]) => el.src !== src", arg=[img.element_handle(), before], timeout=30_000)
    result["cost_view_toggle_ms"] = round((time.perf_counter() - t0) * 1e3)
    assert "nodes visited" in colorbar.first.text_content()
    times = [_move(page, preview, "leaf size", v) for v in (8, 16, 2, 1, 4)]
    result["latency"]["cost view leaf size"] = _latency(times)
    result.setdefault("status", []).append(preview.locator(".rt-status").first.text_content())
    _show(preview)
    page.screenshot(path=str(ARTEFACTS / "06_bvh-cost-view.png"))
    preview.locator("button", has_text="shaded").first.click()
    colorbar.first.wait_for(state="detached", timeout=30_000)
