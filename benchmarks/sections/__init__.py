"""The benchmark sections, in report order. Each module has ``KEY``, ``TITLE``, ``TARGET``
and ``run(section, ctx)``, which fills a :class:`benchmarks.report.Section`."""
from . import whitted, meshes, profile, build, shadows, growth, accuracy, previews

ALL = [whitted, meshes, profile, build, shadows, growth, accuracy, previews]
ALIASES = {"crossover": "growth"}
