"""Ray engines behind one interface: ``closest(o, d, t_min) -> (t, face)`` with ``t = inf``
and ``face = -1`` on a miss, and ``occluded(o, d, t_min, t_max) -> bool``.

Ours (``solutions.accel.MeshIntersector``: the 4-wide tree walked as a wave), the traversal it
replaced (the chapter's binary tree with a stack per ray), Embree (``embreex``), trimesh's
pure-numpy ray engine, and Mitsuba 3. The optional ones are imported lazily; :func:`missing` says why
one cannot run.
"""
from __future__ import annotations

import importlib
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from solutions.mesh import Mesh


def missing(module: str) -> str | None:
    """``None`` if ``module`` imports, else "not installed"."""
    try:
        importlib.import_module(module)
    except Exception:
        return "not installed"
    return None


def triangles(mesh: Mesh) -> np.ndarray:
    """(F, 3, 3) corners, without depending on the library's own helpers."""
    return mesh.vertices[mesh.faces]


class Ours:
    def __init__(self, mesh: Mesh, accel: str = "bvh", bvh_method: str = "sah"):
        from solutions.accel import MeshIntersector
        self.isect = MeshIntersector(mesh, accel=accel, bvh_method=bvh_method)

    def closest(self, o, d, t_min=0.0):
        t, face, _, _ = self.isect.closest(o, d, t_min=t_min)
        return t, face

    def occluded(self, o, d, t_min=0.0, t_max=np.inf):
        return self.isect.occluded(o, d, t_min=t_min, t_max=t_max)


class BinaryStack:
    """What ``MeshIntersector`` ran before the wide tree, kept as a yardstick: the binary SAH
    tree of an :class:`Ours` walked with a stack per ray (``solutions.bvh.closest_hit``, the
    chapter's exercise), float64 box tests, one slice of rays per thread."""

    def __init__(self, ours: Ours, threads: int | None = None):
        from solutions.accel import triangle_corners
        self.bvh, self.corners = ours.isect.bvh, triangle_corners(ours.isect.mesh)
        self.threads = threads or os.cpu_count() or 1

    def _walk(self, o, d, t_min, t_max, stop_at_first):
        from solutions.accel import pair_intersector
        from solutions.bvh import closest_hit
        t_max = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),))
        cuts = np.linspace(0, len(o), self.threads + 1).astype(int)
        with ThreadPoolExecutor(self.threads) as pool:
            parts = list(pool.map(lambda s: closest_hit(
                self.bvh, o[s], d[s], pair_intersector(self.corners, o[s], d[s], t_min=t_min), t_min, t_max[s],
                stop_at_first=stop_at_first), [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:])]))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def closest(self, o, d, t_min=0.0):
        return self._walk(o, d, t_min, np.inf, False)

    def occluded(self, o, d, t_min=0.0, t_max=np.inf):
        return self._walk(o, d, t_min, t_max, True)[1] >= 0


class Embree:
    """Embree 4 through embreex, single precision, one ray at a time in C (one thread)."""

    def __init__(self, mesh: Mesh):
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh
        self.scene = rtcs.EmbreeScene()
        self.mesh = TriangleMesh(self.scene, triangles(mesh).astype(np.float32))

    @staticmethod
    def _offset(o, d, t_min):
        return (o + t_min * d).astype(np.float32), d.astype(np.float32)

    def closest(self, o, d, t_min=0.0):
        o32, d32 = self._offset(o, d, t_min)
        res = self.scene.run(o32, d32, output=1)
        face = res["primID"].astype(np.int64)
        t = np.where(face >= 0, res["tfar"].astype(np.float64) + t_min, np.inf)
        return t, face

    def occluded(self, o, d, t_min=0.0, t_max=np.inf):
        o32, d32 = self._offset(o, d, t_min)
        dist = np.broadcast_to(np.asarray(t_max, np.float64) - t_min, (len(o),))
        dist = np.minimum(dist, 1e37).astype(np.float32)
        return self.scene.run(o32, d32, dists=dist, query="OCCLUDED") >= 0


class Trimesh:
    """trimesh's ray engine without Embree (``ray_triangle``: an R-tree, then numpy tests)."""

    def __init__(self, mesh: Mesh):
        import trimesh
        from trimesh.ray.ray_triangle import RayMeshIntersector
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        self.engine = RayMeshIntersector(tm)
        tm.triangles_tree  # build the R-tree now, not in the first query  # noqa: B018

    def closest(self, o, d, t_min=0.0):
        face, ray, loc = self.engine.intersects_id(o + t_min * d, d, multiple_hits=False,
                                                   return_locations=True)
        t = np.full(len(o), np.inf)
        hit = np.full(len(o), -1, np.int64)
        if len(ray):
            t[ray] = t_min + np.linalg.norm(loc - o[ray] - t_min * d[ray], axis=1) / np.linalg.norm(d[ray], axis=1)
        hit[ray] = face
        return t, hit


class Mitsuba:
    """Mitsuba 3 ``ray_intersect_preliminary`` (``llvm_ad_rgb``: vectorised, all cores)."""

    def __init__(self, mesh: Mesh):
        import mitsuba as mi
        self.mi = mi
        if mi.variant() is None:
            mi.set_variant("llvm_ad_rgb")   # the vectorised CPU variant: needs LLVM at run time
        m = mi.Mesh("bench", len(mesh.vertices), len(mesh.faces))
        params = mi.traverse(m)
        params["vertex_positions"] = mesh.vertices.astype(np.float32).ravel()
        params["faces"] = mesh.faces.astype(np.uint32).ravel()
        params.update()
        self.scene = mi.load_dict({"type": "scene", "mesh": m})

    def closest(self, o, d, t_min=0.0):
        import drjit as dr
        mi = self.mi
        oo = (o + t_min * d).astype(np.float32)
        ray = mi.Ray3f(mi.Point3f(*oo.T), mi.Vector3f(*d.astype(np.float32).T))
        pi = self.scene.ray_intersect_preliminary(ray)
        dr.eval(pi.t, pi.prim_index)
        t = np.array(pi.t, np.float64)
        hit = np.isfinite(t)
        face = np.where(hit, np.array(pi.prim_index, np.int64), -1)
        return np.where(hit, t + t_min, np.inf), face
