"""Benchmarks of the reference library: ``python -m benchmarks`` prints the figures and
writes ``benchmarks/REPORT.md`` with charts in ``benchmarks/report/``.

Each section measures one thing against its target (see :mod:`benchmarks.sections`).
Sections whose library pieces are still stubs say "not implemented yet" instead of failing.
"""
