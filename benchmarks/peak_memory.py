"""Peak memory of building and tracing one mesh, measured in a fresh process.

``python -m benchmarks.peak_memory INPUT.npz METHOD`` where the file holds ``vertices``,
``faces``, ``origins``, ``directions``; prints JSON with the resident set size after loading
and at its peak (``VmHWM``), and the peak of numpy/Python allocations during
build + trace (``tracemalloc``)."""
from __future__ import annotations

import json
import resource
import sys
import tracemalloc

import numpy as np


def maxrss_mb() -> float:
    """Peak resident set of this process. ``VmHWM``, not ``getrusage``: on Linux a child's
    ``ru_maxrss`` starts at its parent's peak (kept across fork and exec)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(path: str, method: str) -> dict:
    from solutions.accel import MeshIntersector
    from solutions.mesh import Mesh
    data = np.load(path)
    mesh = Mesh(data["vertices"], data["faces"])
    o, d = data["origins"], data["directions"]
    before = maxrss_mb()
    tracemalloc.start()
    isect = MeshIntersector(mesh, accel="bvh", bvh_method=method)
    isect.closest(o, d)
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"rss_loaded_mb": before, "rss_peak_mb": maxrss_mb(), "traced_peak_mb": traced / 2**20}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2])))
