"""A learner's view: JupyterLab in headless Chromium runs a chapter, a slider moves, the picture changes.

This is what proves that the live previews work in a browser, not just in a kernel. It needs
Debian's ``chromium`` (``.ci/run`` installs it; Playwright's own browser download is not used).
"""
from __future__ import annotations

import io
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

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
    """A JupyterLab server on localhost serving a copy of the chapters."""
    work = tmp_path_factory.mktemp("lab")
    shutil.copytree(ROOT / "chapters", work / "chapters", ignore=shutil.ignore_patterns("sources"))
    shutil.copytree(ROOT / "assets", work / "assets")
    port, token = _free_port(), "browser-test"
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(work / "cfg"), JUPYTER_RUNTIME_DIR=str(work / "rt"),
               JUPYTER_DATA_DIR=str(Path(sys.prefix) / "share" / "jupyter"))
    log = open(work / "lab.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root", f"--port={port}",
         "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
         "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        env=env, stdout=log, stderr=subprocess.STDOUT)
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


def _pixels(png: bytes) -> np.ndarray:
    import matplotlib.image as mpimg
    return mpimg.imread(io.BytesIO(png), format="png")


@pytest.mark.parametrize("chapter", ["01_rays", "06_bvh"])
def test_slider_rerenders_preview(lab, chapter):
    from playwright.sync_api import sync_playwright

    url, token, work = lab
    nb = f"chapters/{chapter}/{chapter}.ipynb"
    assert (work / nb).exists(), f"{nb} is missing"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            # a workspace of its own, so no notebook of another test is restored beside it
            page.goto(f"{url}/lab/workspaces/{chapter}/tree/{nb}?reset&token={token}")
            page.wait_for_selector(".jp-Notebook", timeout=60_000)
            # A notebook whose kernelspec is unknown asks "Select Kernel"; accept the default.
            dialog = page.locator(".jp-Dialog .jp-mod-accept")
            try:
                dialog.wait_for(timeout=3_000)
                dialog.click()
            except Exception:
                pass
            page.locator(".jp-Notebook").first.click()
            page.locator(".lm-MenuBar-item", has_text="Run").first.click()
            page.locator(".lm-Menu-item", has_text="Run All Cells").first.click()
            preview = page.locator(".rt-preview img").first
            preview.wait_for(timeout=120_000)
            # wait until every cell has run (the kernel is idle and no cell shows [*])
            page.wait_for_function(
                "() => !Array.from(document.querySelectorAll('.jp-InputArea-prompt'))"
                ".some(e => e.textContent.includes('*'))", timeout=120_000)
            errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
            tracebacks = [t for t in errors.all_inner_texts() if "Traceback" in t or "Error" in t]
            assert not tracebacks, f"cells raised: {tracebacks[:1]}"
            preview.scroll_into_view_if_needed()
            before = _pixels(preview.screenshot())
            # the camera orbit slider: type a new angle into its readout, as a learner can
            slider = page.locator(".rt-preview .widget-slider", has_text="orbit").first
            readout = slider.locator(".widget-readout").first
            old = readout.inner_text().strip()
            new = f"{(float(old) + 90) % 360 - 180 if float(old) >= 0 else float(old) + 90:g}"
            readout.click()
            page.keyboard.press("Control+a")
            page.keyboard.type(new)
            page.keyboard.press("Enter")
            deadline = time.time() + 30
            changed = 0.0
            while time.time() < deadline:
                time.sleep(0.5)
                after = _pixels(preview.screenshot())
                if after.shape == before.shape:
                    changed = float(np.mean(np.any(np.abs(after - before) > 2 / 255, axis=-1)))
                    if changed > 0.01:
                        break
            page.screenshot(path=str(work / f"{chapter}.png"))
            assert changed > 0.01, f"moving the slider from {old} to {new} did not change the preview"
        finally:
            browser.close()
