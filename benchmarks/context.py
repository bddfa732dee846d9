"""What sections share: the run's scale and options, and the mesh set-ups built once
(mesh, primary rays, engines with their build times, Embree's primary hits)."""
from __future__ import annotations

from dataclasses import dataclass, field

from . import engines
from .timing import measure
from .workloads import Scale, benchmark_mesh, mesh_rays

OLD = "sah, binary stacks (old)"   # the traversal MeshIntersector ran before the 4-wide wave


@dataclass
class MeshSetup:
    source: str
    mesh: object
    origins: object
    directions: object
    engines: dict = field(default_factory=dict)       # name -> engine
    build_times: dict = field(default_factory=dict)   # name -> Timing
    primary: dict = field(default_factory=dict)       # name -> (t, face)


@dataclass
class Context:
    scale: Scale
    sources: list[str]
    chart_dir: object
    cache: dict = field(default_factory=dict)

    @property
    def quick(self) -> bool:
        return self.scale.quick

    @property
    def runs(self) -> int:
        return self.scale.runs

    def setup(self, source: str, faces: int) -> MeshSetup:
        """Mesh, rays, and Embree plus our SAH and median BVH built (builds timed, interleaved);
        the old traversal (:data:`OLD`) walks the SAH engine's binary tree."""
        key = (source, faces)
        if key not in self.cache:
            print(f"  (setting up {source} at ~{faces:,} triangles: mesh, rays, builds)", flush=True)
            mesh = benchmark_mesh(source, faces)
            o, d = mesh_rays(mesh, self.scale.image_size)
            s = MeshSetup(source, mesh, o, d)
            builders = {"sah": lambda: engines.Ours(mesh, "bvh", "sah"),
                        "median": lambda: engines.Ours(mesh, "bvh", "median")}
            if engines.missing("embreex") is None:
                builders["embree"] = lambda: engines.Embree(mesh)
            s.build_times = measure(builders, runs=self.scale.heavy_runs, warmup=0)
            s.engines = {k: t.result for k, t in s.build_times.items()}
            s.engines[OLD] = engines.BinaryStack(s.engines["sah"])     # the same SAH tree, no build
            self.cache[key] = s
        return self.cache[key]
