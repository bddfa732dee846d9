"""``python -m solutions render``, end to end in a subprocess."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent


def _run(*args):
    return subprocess.run([sys.executable, "-m", "solutions", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_render_writes_png_and_prints_one_line(tmp_path):
    out = tmp_path / "a.png"
    r = _run("render", "assets/scenes/article.json", "-o", str(out), "--width", "80", "--height", "60")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    assert "80x60" in lines[0] and "ms" in lines[0] and "4,800 primary" in lines[0]
    img = np.asarray(Image.open(out))
    assert img.shape == (60, 80, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50       # a picture, not a flat fill


def test_render_with_spp(tmp_path):
    out = tmp_path / "b.png"
    r = _run("render", "assets/scenes/article.json", "-o", str(out), "--width", "20", "--height", "15",
             "--spp", "4")
    assert r.returncode == 0, r.stderr
    assert "1,200 primary" in r.stdout
    assert np.asarray(Image.open(out)).shape == (15, 20, 3)


def test_bad_scene_file_fails_with_a_clear_message(tmp_path):
    scene = json.loads((ROOT / "assets/scenes/article.json").read_text())
    scene["spheres"][1]["radius"] = -2
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(scene))
    out = tmp_path / "never.png"
    r = _run("render", str(bad), "-o", str(out))
    assert r.returncode != 0
    assert f"error: {bad}: spheres[1].radius: must be > 0" in r.stderr
    assert not out.exists()


def test_missing_scene_and_bad_options(tmp_path):
    r = _run("render", str(tmp_path / "none.json"), "-o", str(tmp_path / "x.png"))
    assert r.returncode != 0 and "none.json: no such scene file" in r.stderr
    r = _run("render", "assets/scenes/article.json", "-o", str(tmp_path / "x.png"), "--spp", "0")
    assert r.returncode != 0 and "--spp" in r.stderr
    r = _run("render", "assets/scenes/article.json", "-o", str(tmp_path / "x.png"), "--spp", "2")
    assert r.returncode != 0 and "spp" in r.stderr and "Traceback" not in r.stderr
    r = _run("render", "assets/scenes/article.json")
    assert r.returncode != 0 and "-o" in r.stderr


def test_shortcut_switches(tmp_path):
    # the glass scene at 40x30: the cutoff fires and phong shading skips lights behind
    counts = {}
    for flags in ((), ("--no-cutoff",), ("--no-skip-back-lights",), ("--cutoff", "--skip-back-lights")):
        out = tmp_path / f"{len(counts)}.png"
        r = _run("render", "assets/scenes/glass.json", "-o", str(out), "--width", "40", "--height", "30", *flags)
        assert r.returncode == 0, r.stderr
        counts[flags] = (r.stdout.split(" shadow skipped")[0].rsplit(" ", 1)[1],
                         r.stdout.split(" paths cut")[0].rsplit(" ", 1)[1])
    assert counts[()] == counts[("--cutoff", "--skip-back-lights")]
    assert counts[()][0] != "0" and counts[()][1] != "0"
    assert counts[("--no-skip-back-lights",)][0] == "0" and counts[("--no-cutoff",)][1] == "0"
    r = _run("render", "assets/scenes/glass.json", "-o", str(tmp_path / "x.png"), "--cutoff=maybe")
    assert r.returncode == 2 and "--cutoff" in r.stderr and "Traceback" not in r.stderr
