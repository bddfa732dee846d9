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
