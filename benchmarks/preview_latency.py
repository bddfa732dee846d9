"""Re-render latency of a chapter's live previews, measured as a learner meets them.

``python -m benchmarks.preview_latency SOURCE.py`` builds the solved notebook from the
chapter source (``tools.notebooks``), runs its code cells in one namespace (no kernel), and
then moves the first slider of every :class:`solutions.widgets.LivePreview` it made, as a
user dragging it would: each move is a 320x240 re-render plus PNG encoding. Prints JSON:
one entry per preview with the median ms of the moves."""
from __future__ import annotations

import json
import statistics
import sys

import numpy as np

MOVES = 7


def run_notebook(source: str) -> list:
    """Execute the solved notebook's code cells; return the previews it built."""
    import matplotlib
    matplotlib.use("Agg")
    from solutions import widgets
    from tools.notebooks import build_notebook
    made = []
    init = widgets.LivePreview.__init__

    def recording_init(self, *a, **k):
        init(self, *a, **k)
        made.append(self)
    widgets.LivePreview.__init__ = recording_init
    ns = {"__name__": "__main__"}
    for i, cell in enumerate(build_notebook(source, solved=True).cells):
        if cell.cell_type == "code":
            code = "\n".join(l for l in cell.source.splitlines() if not l.lstrip().startswith(("%", "!")))
            exec(compile(code, f"{source}:cell{i}", "exec"), ns)
    return made


def slider_moves(preview) -> tuple[str, list]:
    """The first numeric slider and ``MOVES`` values across its range, starting near its value."""
    for name, c in preview.controls.items():
        if hasattr(c, "min") and hasattr(c, "max") and isinstance(c.value, (int, float)):
            values = np.linspace(c.min, c.max, MOVES + 2)[1:-1]
            if isinstance(c.value, int):
                values = np.unique(np.round(values).astype(int))
            return name, [type(c.value)(v) for v in values]
    return next(iter(preview.controls)), [next(iter(preview.controls.values())).value] * MOVES


def main(source: str) -> list[dict]:
    out = []
    for p in run_notebook(source):
        name, values = slider_moves(p)
        p.refresh()                                   # warm: caches built once, as in the notebook
        ms = p.measure(name, values)
        out.append({"control": name, "width": p.width, "height": p.height,
                    "ms_median": statistics.median(ms), "moves": len(ms)})
    return out


if __name__ == "__main__":
    result = main(sys.argv[1])
    print(json.dumps(result))
