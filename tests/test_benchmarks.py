"""Smoke test of ``python -m benchmarks --quick``: it runs, writes a report with every
section and a chart, and no section fails with an error. No timing is asserted."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_quick_benchmarks_write_a_report(tmp_path):
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    report = (tmp_path / "REPORT.md").read_text()
    from benchmarks.sections import ALL
    for section in ALL:
        assert f"## {section.TITLE}" in report
    errors = [line for line in report.splitlines() if ": error: " in line]
    assert not errors, "\n".join(errors)
    assert list((tmp_path / "report").glob("*.png")), "no chart was written"


def test_unknown_section_is_refused():
    r = subprocess.run([sys.executable, "-m", "benchmarks", "nosuchsection"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown section" in r.stderr


def test_readme_block_is_replaced_and_the_rest_kept(tmp_path):
    from benchmarks.cli import README_END, README_START, update_readme
    from benchmarks.report import Section
    sec = Section("k", "1. Thing", "fast")
    sec.figure("speed", "2.0×", "≥ 1×", True)
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nbefore\n{README_START}\nold figures\n{README_END}\nafter\n")
    update_readme(readme, [sec])
    text = readme.read_text()
    assert "old figures" not in text
    assert "| 1. Thing | speed | 2.0× | ≥ 1× | yes |" in text
    assert text.startswith("# Title\n\nbefore\n") and text.endswith(f"{README_END}\nafter\n")
    plain = tmp_path / "PLAIN.md"
    plain.write_text("no markers\n")
    update_readme(plain, [sec])
    assert plain.read_text() == "no markers\n"
