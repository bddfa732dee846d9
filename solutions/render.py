"""Whitted ray tracing of a :class:`~solutions.scene.Scene`, vectorised over all rays of a bounce.

Each bounce is one batch: find the nearest hit of every live ray, shade it (ambient plus each
light whose shadow ray is clear), then spawn the reflected / refracted rays of the hits whose
material asks for them. A path stops at ``max_depth`` or once its weight can no longer change
an 8-bit pixel. :class:`RenderStats` counts the rays of each kind, and the work saved.

The batch ("wavefront") holds only the live rays, as structure-of-arrays ``(3, N)`` float64
(rows x, y, z: dot products and gathers are then contiguous), with each ray's sample index
and path weight. A pixel's colour is the sum over its paths of ``weight x local colour``:
the article's recursive ``col (1 - refl) + refl traceRay(...)`` unrolled. At a surface with
reflectivity ``r``, transparency ``tau`` and Fresnel reflectance ``F`` the weights are
``(1 - tau)(1 - r)`` for the local colour, ``(1 - tau) r + tau F`` for the reflected ray and
``tau (1 - F)`` for the refracted ray; they sum to 1, so no path is ever brighter than the
brightest local colour or the sky (the bound the weight cutoff uses).

Every sphere test starts with one fused pass for all spheres (the per-sphere constants folded
into einsums, no input checks) that keeps only the ray-sphere pairs that can have a root
ahead; the roots are then found for those few pairs. A primary ray is tested only against
the spheres whose cone from the camera contains it; a shadow ray toward a point light only
against those whose shadow cone (apex at the light) contains it, and never against the
sphere it leaves outward. Meshes are tested only for rays that meet their
bounding box. Two shading modes (``scene.settings.shading``):

- ``"article"``: the article's formulas exactly: its quadratic on ``o - c`` with
  ``t > t_min`` roots (for rays from the camera the fused candidate pass computes it in that
  form; other rays' candidates get it from :func:`_pair_t`), its normal, its Phong with
  un-clamped specular, shadow rays toward every light that count any hit closer than it.
- ``"phong"`` (default): the course's functions: ``sphere.intersect_sphere`` (robust) on the
  candidate pairs, ``shading.ambient`` and ``shading.phong``; lights behind the surface
  give nothing.

Both modes share reflection, refraction and Fresnel (``solutions.optics``), offsets
(``solutions.offset``, fixed or robust per ``settings.offset``; on smooth meshes shadow rays
start lifted toward the curved surface, see :func:`_shadow_points`) and meshes
(``solutions.accel.MeshIntersector``, built once per scene and cached on it). Transparent
objects cast full shadows (the classic Whitted simplification).

The shortcuts, and why each leaves the image as the full computation makes it (tested
against it, and against the article's JavaScript, in ``tests/test_render.py``):

- the weight cutoff (``cutoff``): drops less than half an 8-bit level per sample (above);
- skipping lights behind the surface (``skip_back_lights``): "phong" shading only, where such
  a light gives nothing; in "article" shading its ray can escape (see :func:`_shade`);
- camera cones, the fused candidate pass, shadow cones and reach, mesh bounding boxes: each
  only drops pairs that cannot hit, with a margin for rounding (see each function);
- not testing the sphere a shadow ray leaves outward toward a light in front: it is convex;
- the mesh intersectors cached on the scene: meshes are immutable.

The first two can be switched off (``render(..., cutoff=False, skip_back_lights=False)``,
``render.cutoff`` / ``render.skip_back_lights`` in the scene file, ``--no-cutoff`` /
``--no-skip-back-lights`` on the command line) to compare with the full computation.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .aabb import intersect_aabb, safe_inverse
from .camera import primary_rays
from .memory import keep_freed_memory
from .offset import offset_fixed, offset_robust
from .optics import fresnel_dielectric, reflect, refract, schlick
from .scene import Scene
from .shading import ambient, phong
from .sphere import intersect_sphere
from .triangle import interpolate_normals
from .validate import as_directions, as_vectors

CHUNK_RAYS = 1 << 18        # samples per wavefront; bounds memory for big images / many spp
CUT_BUDGET = 0.5 / 255      # per sample: total radiance the cutoff may drop (< half an 8-bit level)


@dataclass
class RenderStats:
    primary_rays: int = 0
    shadow_rays: int = 0
    shadow_rays_skipped: int = 0     # lights behind the surface in "phong" shading: no ray needed
    secondary_rays: int = 0          # reflected and refracted
    paths_cut_by_weight: int = 0     # stopped because they could not change an 8-bit pixel
    accel: dict = field(default_factory=dict)  # per mesh: "brute" or "bvh"
    hits: int = 0                    # surface hits shaded (all bounces)
    shadow_sphere_tests: int = 0     # shadow ray x sphere root tests done (of shadow_rays x spheres)
    rays_per_bounce: list = field(default_factory=list)   # rays traced at depth 0, 1, ...
    seconds: float = 0.0

    @property
    def total_rays(self) -> int:
        return self.primary_rays + self.secondary_rays + self.shadow_rays

    def summary(self) -> str:
        accel = "".join(f", mesh {k}: {v}" for k, v in self.accel.items())
        return (f"{self.seconds * 1e3:.1f} ms, {self.total_rays:,} rays ({self.primary_rays:,} primary, "
                f"{self.secondary_rays:,} secondary, {self.shadow_rays:,} shadow; "
                f"{self.shadow_rays_skipped:,} shadow skipped, {self.paths_cut_by_weight:,} paths cut{accel})")


def _dot(a, b):
    """Row-wise dot of two (3, N) arrays."""
    return np.einsum("ij,ij->j", a, b)


def _mat3(m, a):
    """(M, 3) x (3, N) -> (M, N) without BLAS: for three columns einsum is as fast, and
    BLAS worker threads spinning after the call slow down everything that follows."""
    return np.einsum("mk,kn->mn", m, a)


def _take(a, i):
    """Gather along the last axis (take is several times faster than fancy indexing)."""
    return a.take(i, axis=-1)


def _switch(name: str, value, default: bool) -> bool:
    """A shortcut's switch: ``value`` if given (``True`` or ``False``), else the scene's setting."""
    if value is None:
        return bool(default)
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True, False or None (the scene's setting), got {value!r}")
    return bool(value)


class _Prepared:
    """Per-render constants of a scene in the layouts the wavefront wants."""

    def __init__(self, scene: Scene, skip_back_lights: bool | None = None, cutoff: bool | None = None):
        s = scene.settings
        self.article = s.shading == "article"
        self.fixed = s.offset == "fixed"
        self.eps, self.t_min, self.max_depth, self.fresnel = s.offset_eps, s.t_min, s.max_depth, s.fresnel
        self.cutoff = _switch("cutoff", cutoff, s.cutoff)
        # exact only where a light behind gives nothing (see _shade)
        self.skip_back = _switch("skip_back_lights", skip_back_lights, s.skip_back_lights) and not self.article
        self.sky = np.asarray(scene.sky, np.float64)
        self.centers = np.asarray(scene.sphere_centers, np.float64).reshape(-1, 3)
        self.radii = np.asarray(scene.sphere_radii, np.float64)
        self.M = len(self.radii)
        self.CT = np.ascontiguousarray(self.centers.T)
        self.C2 = np.einsum("ij,ij->i", self.centers, self.centers) - self.radii ** 2
        self.Cm1 = np.hstack([self.centers, -np.ones((self.M, 1))])                 # (M, 4)
        self.C5 = np.hstack([-2 * self.centers, self.C2[:, None], np.ones((self.M, 1))])   # (M, 5)
        self.R2 = self.radii ** 2
        self.sphere_scale = np.max(np.abs(self.centers), axis=1) + self.radii if self.M else np.zeros(0)
        self.extent = float(np.max(np.linalg.norm(self.centers, axis=1) + self.radii, initial=0.0))

        mats = scene.materials
        self.ALB = np.array([m.albedo for m in mats], np.float64).reshape(-1, 3).T.copy()   # (3, K)
        for name in ("ka", "kd", "ks", "shininess", "reflectivity", "transparency", "ior"):
            setattr(self, name, np.array([getattr(m, name) for m in mats], np.float64))
        self.AMB = self.ALB * self.ka
        self.KD_ALB = self.ALB * self.kd
        self.any_transparent = bool(np.any(self.transparency > 0))
        # object index -> material: spheres first, then one index per mesh
        self.obj_mat = np.concatenate([np.asarray(scene.sphere_materials, np.int64),
                                       np.array([mo.material for mo in scene.meshes], np.int64)])
        self.LP = np.array([l.position for l in scene.lights], np.float64).reshape(-1, 3)
        self.LC = np.array([l.colour for l in scene.lights], np.float64).reshape(-1, 3)
        # shadow cones: from each light, unit axes toward the sphere centres, negated (M, 3)
        to_c = self.centers[None] - self.LP[:, None]                                  # (L, M, 3)
        self.cone_dist = np.linalg.norm(to_c, axis=2)
        self.cone_axis = -to_c / np.where(self.cone_dist > 0, self.cone_dist, 1)[..., None]
        # Brightest possible local colour: ambient + every light fully diffuse and specular
        # (max(N.L, 0) <= 1 and max(R.V, 0)^n <= 1 for unit vectors).
        lights = self.LC.sum(axis=0)[:, None]
        local = self.AMB + self.KD_ALB * lights + self.ks * lights if len(mats) else np.zeros((3, 1))
        self.radiance_bound = float(max(np.max(local, initial=0.0), np.max(self.sky, initial=0.0))) * (1 + 1e-9)
        self.meshes = [_mesh_entry(scene, i) for i in range(len(scene.meshes))]
        self.shadow_sphere_tests = 0


def _mesh_entry(scene: Scene, i: int) -> dict:
    """The cached intersector, face normals and error scales of mesh ``i``."""
    from .accel import MeshIntersector
    from .triangle import triangle_normals

    mo = scene.meshes[i]
    key = ("mesh", i, id(mo.mesh))
    entry = scene.cache.get(key)
    if entry is None:
        mesh = mo.mesh
        v0, v1, v2 = mesh.triangles()
        isect = MeshIntersector(mesh)
        entry = {"isect": isect, "face_normals": np.ascontiguousarray(triangle_normals(v0, v1, v2)),
                 "box_min": mesh.vertices.min(axis=0), "box_max": mesh.vertices.max(axis=0),
                 "scale": np.max(np.abs(np.stack([v0, v1, v2])), axis=(0, 2)),
                 "smooth": bool(mo.smooth and mesh.vertex_normals is not None), "mesh": mesh,
                 "accel": str(getattr(isect, "accel", getattr(isect, "kind", "auto")))}
        scene.cache[key] = entry
    return entry


# --- intersection ---------------------------------------------------------------------------

def _sphere_candidates(P: _Prepared, o, d, a, o_const, slack: bool):
    """The ray-sphere pairs ``(sph, ray)`` (sphere-major) that may have a root, with
    ``h = d.(c - o)`` (minus half the article's ``b``) and ``D = h^2 - a c`` there.

    A pair can hit only if ``D >= 0`` and either the origin is inside the sphere (``c < 0``)
    or the centre is ahead (``h > 0``); the root test rejects the other pairs kept. Rays from
    one point need one einsum over (M, N) for ``h``: outside a sphere they can only meet it
    inside the cone from the point around it, ``h >= sqrt(a c)`` (with the smallest ``a``,
    less a margin for rounding). Other rays need two einsums with the constants folded in
    (``h = [C, -1].[d, o.d]``, ``a c = [-2C, |C|^2 - r^2, 1].[a o, a, a |o|^2]``) and three
    passes for ``D >= 0``. With ``slack`` the tests are widened by a bound on their rounding
    error, so that no pair a robust test would hit is dropped."""
    n = d.shape[1]
    tol = tol_h = 0.0
    if slack:
        size = (np.max(np.abs(o_const if o is None else o), initial=0.0) + P.extent) * np.sqrt(np.max(a, initial=1.0))
        tol_h = 16 * np.finfo(np.float64).eps * size
        tol = tol_h * size * 4
    if o_const is not None:
        oc = P.centers - o_const
        c = np.einsum("ij,ij->i", oc, oc) - P.radii ** 2
        h = _mat3(oc, d)
        ca = c * np.min(a, initial=1.0)
        g = ca - tol
        away = g > 1e-6 * (np.abs(ca) + tol) + tol_h ** 2     # else no cone: the point is in or at it
        cone = np.where(away, np.sqrt(np.maximum(g, 0)) * (1 - 1e-9), -np.inf)
        k = np.flatnonzero(h >= cone[:, None])
        sph, ray = k // n, k % n
        h = h.ravel().take(k)
        D = h * h
        D -= c.take(sph) * a.take(ray)
    else:
        h = np.einsum("mk,kn->mn", P.Cm1, np.concatenate([d, _dot(o, d)[None]]))
        ao = o * a
        ac = np.einsum("mk,kn->mn", P.C5, np.concatenate([ao, a[None], _dot(ao, o)[None]]))
        D = h * h
        D -= ac
        k = np.flatnonzero(D >= -tol)
        sph, ray = k // n, k % n
        h, D = h.ravel().take(k), D.ravel().take(k)
    return sph, ray, h, D


def _article_t(h, D, a, t_min, t_max=None):
    """The article's root choice ``t1 > t_min ? t1 : t2`` from ``h = -b/2`` and
    ``D = (b^2 - 4ac)/4``; ``inf`` where there is none in ``(t_min, t_max)``."""
    s = np.sqrt(np.maximum(D, 0))
    t = h - s
    t /= a
    miss = ~(t > t_min)
    if miss.any():
        t2 = h + s
        t2 /= a
        np.copyto(t, t2, where=miss)
        miss = ~(t > t_min)
    miss |= D < 0
    if t_max is not None:
        miss |= ~(t < t_max)
    t[miss] = np.inf
    return t


def _pair_t(P: _Prepared, o, d, ray, sph, t_max):
    """Distance along ray ``ray[i]`` to sphere ``sph[i]`` in ``(t_min, t_max[i])``, ``inf``
    if none: the article's quadratic on ``oc = o - c`` as it writes it, or
    ``sphere.intersect_sphere`` (robust). ``o`` is (3, N), or (3,) for rays from one point."""
    dk, ck = _take(d, ray), _take(P.CT, sph)
    if not P.article:
        # (K, 3) views of (3, K) arrays: with every operand in the same memory layout numpy
        # stays on its contiguous loops (mixing layouts made this test ~1.5x slower)
        ok = o if o.ndim == 1 else _take(o, ray).T
        return intersect_sphere(ok, dk.T, ck.T, P.radii[sph], P.t_min, t_max)
    ok = o[:, None] - ck if o.ndim == 1 else _take(o, ray) - ck   # oc
    h = -_dot(ok, dk)
    a = _dot(dk, dk)
    D = h * h
    D -= a * (_dot(ok, ok) - P.R2[sph])
    return _article_t(h, D, a, P.t_min, t_max)


def _sphere_hits(P: _Prepared, o, d, o_const, t_max=None):
    """Candidate pairs ``(sph, ray)`` (see :func:`_sphere_candidates`) and the distance ``t``
    of each (``inf``: no root in ``(t_min, t_max)``)."""
    a = _dot(d, d)
    own_form = P.article and o_const is not None     # from one point h and D are the article's own
    sph, ray, h, D = _sphere_candidates(P, o, d, a, o_const, slack=not own_form)
    tk = None if t_max is None else t_max.take(ray)
    if own_form:
        return sph, ray, _article_t(h, D, a.take(ray), P.t_min, tk)
    return sph, ray, _pair_t(P, o_const if o_const is not None else o, d, ray, sph,
                             np.inf if tk is None else tk)


def _spheres_nearest(P: _Prepared, o, d, o_const):
    n = d.shape[1]
    best = np.full(n, np.inf)
    idx = np.full(n, -1, np.int64)
    if P.M == 0:
        return best, idx
    sph, ray, t = _sphere_hits(P, o, d, o_const)
    np.minimum.at(best, ray, t)
    win = np.flatnonzero((t == best.take(ray)) & (t < np.inf))[::-1]     # reversed: first sphere wins a tie
    idx[ray.take(win)] = sph.take(win)
    return best, idx


def _shadow_cones(P: _Prepared, li: int, offset: float):
    """Cosines of the cones, with apex at light ``li``, outside which no sphere can block a
    shadow ray: the ray runs parallel to the line from its hit point to the light, at most
    ``offset`` from it, so it can meet sphere ``j`` only if that line passes within
    ``r_j + offset`` of the centre. Widened by 1e-9 for rounding; -2 (everything) where the
    light is inside that distance."""
    dist = P.cone_dist[li]
    sin = (P.radii + offset) / dist
    cos = np.sqrt(np.maximum(1 - sin * sin, 0)) - 1e-9
    return np.where(sin < 1, cos, -2.0)[:, None]


def _in_reach(P: _Prepared, li: int, offset: float, cos, sph, t_max):
    """Which shadow-ray x sphere pairs inside a shadow cone (:func:`_shadow_cones`) can be
    blocked before the ray ends, given ``cos`` (the ray's cosine to the cone's axis) and
    ``t_max`` (the distance from its hit point to the light).

    Seen from light ``li`` the ray runs back along a line at most ``offset`` beside it and
    ends at most ``t_max + offset`` along it. The sphere widened by ``offset`` covers that
    line from ``s - h`` to ``s + h``, with ``s = dist cos`` and
    ``h^2 = (r + offset)^2 - dist^2 + s^2``: the sphere can block only if
    ``s - h <= t_max + offset``. This drops, e.g., the ground under a lit object: its shadow
    cone holds nearly every shadow ray, but it lies beyond the ray's start. Widened by
    1e-9 of ``(dist + r)^2`` for rounding, as the cones are."""
    dist = P.cone_dist[li].take(sph)
    r = P.radii.take(sph) + offset
    s = dist * cos
    g = s - t_max - offset                     # how far past the ray's start the line's closest point lies
    h2 = r * r - dist * dist + s * s
    return (g <= 0) | (g * g <= h2 + 1e-9 * (dist + r) ** 2)


def _spheres_occluded(P: _Prepared, o, d, t_max, cone=None, active=None):
    """Any sphere hit in ``(t_min, t_max)``; ``cone = (light, offset, own)`` for shadow rays
    toward a point light: then only the pairs inside that sphere's shadow cone are tested,
    and not the sphere a ray leaves (``own``, -1 for none): a ray leaving a sphere outward,
    toward a light in front of the surface, cannot meet it again. Rays not ``active`` are
    not tested (and not occluded)."""
    n = d.shape[1]
    occ = np.zeros(n, bool)
    if P.M == 0 or n == 0:
        return occ
    if cone is None:
        _, ray, t = _sphere_hits(P, o, d, None, t_max if active is None else np.where(active, t_max, -1.0))
    else:
        li, offset, own = cone
        # u_j . (p - light) / |p - light| = -u_j . d  for d the unit direction to the light
        cos = _mat3(P.cone_axis[li], d)
        inside = cos >= _shadow_cones(P, li, offset)
        inside &= np.arange(P.M)[:, None] != own
        k = np.flatnonzero(inside)
        ray, sph = k % n, k // n
        test = _in_reach(P, li, offset, cos.ravel().take(k), sph, t_max.take(ray))
        if active is not None:
            test &= active.take(ray)
        test = np.flatnonzero(test)
        ray, sph = ray.take(test), sph.take(test)
        P.shadow_sphere_tests += len(ray)
        t = _pair_t(P, o, d, ray, sph, t_max.take(ray))
    occ[ray[t < np.inf]] = True
    return occ


def _in_box(m: dict, o, d, t_min, t_max):
    """Rays (indices) that meet the mesh's bounding box within ``(t_min, t_max)``: only
    these are handed to the mesh intersector."""
    hit, _, _ = intersect_aabb(o.T, safe_inverse(d.T), m["box_min"], m["box_max"], t_min, t_max)
    return np.flatnonzero(hit)


def _nearest(P: _Prepared, o, d, o_const):
    """Nearest hit: ``(t, obj, face, u, v)``; ``obj`` indexes spheres then meshes, -1 on a miss."""
    t, obj = _spheres_nearest(P, o, d, o_const)
    n = len(t)
    face = u = v = None
    if P.meshes:
        face, u, v = np.full(n, -1, np.int64), np.zeros(n), np.zeros(n)
        if o_const is not None:
            o = np.broadcast_to(o_const[:, None], d.shape)
        for j, m in enumerate(P.meshes):
            sel = _in_box(m, o, d, P.t_min, t)
            if len(sel) == 0:
                continue
            tm, fm, um, vm = (np.asarray(x) for x in
                              m["isect"].closest(_take(o, sel).T, _take(d, sel).T, P.t_min, t[sel]))
            closer = np.flatnonzero(tm < t[sel])
            k = sel[closer]
            t[k], obj[k], face[k] = tm[closer], P.M + j, fm[closer]
            u[k], v[k] = um[closer], vm[closer]
    return t, obj, face, u, v


def _occluded(P: _Prepared, o, d, t_max, cone=None, active=None):
    """Is anything hit in ``(t_min, t_max)``? Rays not ``active`` are not tested."""
    occ = _spheres_occluded(P, o, d, t_max, cone, active)
    for m in P.meshes:
        todo = np.flatnonzero(~occ if active is None else ~occ & active)
        if len(todo) == 0:
            break
        ot, dt = _take(o, todo), _take(d, todo)
        sel = _in_box(m, ot, dt, P.t_min, t_max[todo])
        if len(sel):
            occ[todo[sel]] = m["isect"].occluded(_take(ot, sel).T, _take(dt, sel).T, P.t_min,
                                                  t_max[todo[sel]])
    return occ


# --- shading --------------------------------------------------------------------------------

def _normals(P: _Prepared, p, d, obj, face, u, v):
    """Geometric and shading normals (3, N), both turned to face the incoming ray, the
    object-size scale for robust offsets, and whether each ray arrives from outside."""
    if P.meshes:
        n = np.empty_like(p)
        si = np.flatnonzero(obj < P.M)
        ns = _take(p, si) - _take(P.CT, obj[si])
    else:
        n = ns = p - _take(P.CT, obj)
    ns *= 1 / np.sqrt(_dot(ns, ns))                       # the article's normalise(): scale by 1/length
    if P.meshes:
        n[:, si] = ns
    smooth = any(m["smooth"] for m in P.meshes)
    shade_n = n.copy() if smooth else n
    scale = _take(P.sphere_scale, np.minimum(obj, P.M - 1)) if P.M else np.zeros(len(obj))
    if P.meshes:
        for j, m in enumerate(P.meshes):
            mi = np.flatnonzero(obj == P.M + j)
            if len(mi) == 0:
                continue
            f = face[mi]
            n[:, mi] = m["face_normals"][f].T
            scale[mi] = m["scale"][f]
            if m["smooth"]:
                vn = m["mesh"].vertex_normals[m["mesh"].faces[f]]            # (K, 3 corners, 3)
                shade_n[:, mi] = interpolate_normals(vn[:, 0], vn[:, 1], vn[:, 2], u[mi], v[mi]).T
            elif smooth:
                shade_n[:, mi] = n[:, mi]
    outside = _dot(n, d) < 0
    if not outside.all():
        flip = np.where(outside, 1.0, -1.0)
        n *= flip
        if shade_n is not n:
            shade_n *= flip
    if shade_n is not n:
        back = _dot(shade_n, d) > 0          # a smooth normal tilted away from the ray
        shade_n[:, back] = n[:, back]
    return n, shade_n, scale, outside


def _article_normals(P: _Prepared, n, sn, obj, outside):
    """The normals the article's formulas use: a sphere's outward normal even where the ray
    arrives from inside (its shading, offsets and shadow rays; a camera inside a sphere sees
    the article's picture). Mesh normals stay turned toward the ray: their winding is arbitrary."""
    if outside.all():
        return n, sn
    back = np.where(outside | (obj >= P.M), 1.0, -1.0)
    return n * back, sn * back


def _shadow_points(P: _Prepared, p, obj, face, u, v, outside):
    """Where shadow rays start (before the offset): the hit point, except on smooth meshes.

    There the shading normal can face a light the flat triangle faces away from, so a shadow
    ray from the triangle itself would hit the mesh it leaves: a faceted, too-dark terminator.
    Instead the point is lifted toward the curved surface the vertex normals describe
    (Hanika 2021, "Hacking the shadow terminator"): for each corner ``c_i`` with normal
    ``n_i`` (turned to the side the ray came from), ``p += w_i max(0, (c_i - p).n_i) n_i``,
    ``w_i`` the barycentric weights. Zero at the corners and where the surface is concave.
    Returns ``p`` itself (not a copy) when nothing is lifted."""
    ps = p
    for j, m in enumerate(P.meshes):
        mi = np.flatnonzero(obj == P.M + j) if m["smooth"] else ()
        if len(mi) == 0:
            continue
        mesh = m["mesh"]
        corner = mesh.faces[face[mi]]                                        # (K, 3 corners)
        cn = mesh.vertex_normals[corner] * np.where(outside[mi], 1.0, -1.0)[:, None, None]
        w = np.stack([1 - u[mi] - v[mi], u[mi], v[mi]], axis=1)              # (K, 3 corners)
        height = np.einsum("kcj,kcj->kc", mesh.vertices[corner] - _take(p, mi).T[:, None], cn)
        if ps is p:
            ps = p.copy()
        ps[:, mi] += np.einsum("kc,kcj->jk", w * np.maximum(height, 0), cn)
    return ps


def _offset(P: _Prepared, p, n, scale, side: float):
    """Secondary-ray origins: off the surface to the side of ``side * n``."""
    to = n if side > 0 else -n
    if P.fixed:
        return offset_fixed(p.T, to.T, P.eps).T
    return offset_robust(p.T, n.T, to.T, scale).T


def _shade(P: _Prepared, stats: RenderStats, p, d, sn, ps, so, mat, obj, outside, scale):
    """Local colour (3, N): ambient plus every light whose shadow ray is clear.

    Shadow rays run from ``so`` (``ps``, see :func:`_shadow_points`, offset) toward the light.
    A light with ``N.L <= 0`` (shading normal) is behind the surface. In "phong" shading it
    gives nothing, so (``P.skip_back``) no shadow ray is cast for it. In "article" shading
    every light gets its shadow ray: the article's ray, started ``offset_eps`` above the
    surface, can miss its own sphere for a light behind (within about
    ``sqrt(2 offset_eps / r)`` of the horizon, or where ``t1 <= t_min`` and the exit lies
    beyond the light), and its un-clamped specular then adds light."""
    nh = p.shape[1]
    L = len(P.LP)
    if P.article:
        col = _take(P.AMB, mat)
    else:
        col = ambient(_take(P.ALB, mat).T, P.ka[mat]).T.copy()
    if L == 0 or nh == 0:
        return col
    if P.article:
        nv2 = -2 * _dot(sn, d)                 # 2 N.V,  V = -d
        sh = _take(P.shininess, mat)
        diffs, specs = np.zeros((L, nh)), np.zeros((L, nh))     # 0 where unlit
    # How far shadow-ray origins sit from their hit points (for the shadow cones), and
    # whether they surely sit outside the sphere they leave: the robust offset is made to,
    # a fixed one only if it exceeds the hit points' rounding error (else acne is real, and
    # the own sphere must be tested, as the article does). |p| is at most the scale of the
    # object hit (up to rounding, which the 1% covers); a lifted point's can exceed it.
    size = max(np.max(scale, initial=0.0), 0.0 if ps is p else np.max(np.abs(ps), initial=0.0))
    x = np.array([[1.0, 0.0, 0.0]])
    error = float(offset_robust(np.zeros((1, 3)), x, x, size)[0, 0])   # offset_robust's own distance
    offset = P.eps * (1 + 1e-9) if P.fixed else error * 1.01
    safe = not P.fixed or P.eps > 4 * error
    own = np.where((obj < P.M) & outside, obj, -1) if safe else np.full(nh, -1)   # -1: none
    for li in range(L):
        Ld = P.LP[li][:, None] - p
        ld = np.sqrt(_dot(Ld, Ld))
        Ld *= 1 / ld
        ndl = _dot(sn, Ld)
        Sd, sd = Ld, ld                        # shadow-ray direction and length
        if ps is not p:
            Sd = P.LP[li][:, None] - ps
            sd = np.sqrt(_dot(Sd, Sd))
            Sd *= 1 / sd
        front = ndl > 0
        own_l = np.where(front, own, -1)       # a ray into its own sphere can meet it
        if P.skip_back:
            n_front = int(np.count_nonzero(front))
            stats.shadow_rays += n_front
            stats.shadow_rays_skipped += nh - n_front
            lit = ~_occluded(P, so, Sd, sd, (li, offset, own_l), None if n_front == nh else front)
        else:
            stats.shadow_rays += nh
            lit = ~_occluded(P, so, Sd, sd, (li, offset, own_l))
        if not P.article:
            lit &= front                       # the course's model: a light behind gives nothing
        if P.article:
            # the article's  max(N.L, 0)  and  max(R.V, 0)^shininess,  R = 2 (N.L) N - L,
            # with R.V = L.d + 2 (N.L)(N.V); pow only where R.V > 0 (pow(0, n) is slow), or
            # where the exponent is 0 (max(R.V, 0)^0 = 1 for any R.V)
            np.copyto(diffs[li], ndl, where=lit & front)
            rv = ndl * nv2
            rv += _dot(Ld, d)
            np.power(rv, sh, out=specs[li], where=lit & ((rv > 0) | (sh == 0)))
        else:
            k = np.flatnonzero(lit)
            if len(k) == 0:
                continue
            mk = mat[k]
            c = phong(_take(sn, k).T, -_take(d, k).T, _take(Ld, k).T, P.LC[li],
                      _take(P.ALB, mk).T, P.kd[mk], P.ks[mk], P.shininess[mk])
            col[:, k] += c.T
    if P.article:
        # sum over lights first: colour += kd albedo (sum_l light_l diff_l) + ks (sum_l light_l spec_l)
        dsum = np.einsum("lc,ln->cn", P.LC, diffs)
        dsum *= _take(P.KD_ALB, mat)
        ssum = np.einsum("lc,ln->cn", P.LC, specs)
        ssum *= _take(P.ks, mat)
        col += dsum
        col += ssum
    return col


# --- the wavefront --------------------------------------------------------------------------

def _accumulate(acc, pix, values):
    for ch in range(3):
        np.add.at(acc[ch], pix, values[ch])


def _cut(P: _Prepared, stats: RenderStats, budget, pix, w):
    """Mask of child rays to keep: a ray is dropped when ``w x radiance_bound`` fits in what
    is left of its sample's budget (all rays of a sample in this batch together), so the
    total dropped per sample stays below half an 8-bit level."""
    spend = w * P.radiance_bound
    cand = np.flatnonzero(spend <= CUT_BUDGET)
    keep = np.ones(len(w), bool)
    if len(cand) == 0:
        return keep
    total = np.zeros(len(budget))
    np.add.at(total, pix[cand], spend[cand])
    ok = cand[total[pix[cand]] <= budget[pix[cand]]]
    if len(ok):
        np.subtract.at(budget, pix[ok], spend[ok])
        keep[ok] = False
        stats.paths_cut_by_weight += len(ok)
    return keep


def _weight(w, factor, m):
    """Weights of the children ``m``: the parent's path weight times the surface's factor."""
    return _take(factor, m) if w is None else _take(w, m) * _take(factor, m)


def _wavefront(P: _Prepared, stats: RenderStats, d, acc, o=None, o_const=None):
    """Add to ``acc`` (3, N) the colour of rays ``d`` (3, N) from ``o`` (3, N) or the point
    ``o_const``; ray ``i`` belongs to sample ``i``."""
    n_samples = acc.shape[1]
    pix = np.arange(n_samples)
    w = None                                    # path weights; None: all 1 (primary rays)
    budget = np.full(n_samples, CUT_BUDGET) if P.cutoff else None
    sky = P.sky[:, None]
    for depth in range(P.max_depth):
        n = d.shape[1]
        if n == 0:
            break
        stats.rays_per_bounce.append(n)
        if depth:
            stats.secondary_rays += n
        t, obj, face, u, v = _nearest(P, o, d, o_const)
        miss = np.flatnonzero(obj < 0)
        if len(miss):
            _accumulate(acc, _take(pix, miss),
                        np.broadcast_to(sky, (3, len(miss))) if w is None else sky * _take(w, miss))
        hi = np.flatnonzero(obj >= 0)
        stats.hits += len(hi)
        d, t, obj, pix = _take(d, hi), _take(t, hi), _take(obj, hi), _take(pix, hi)
        if w is not None:
            w = _take(w, hi)
        if face is not None:
            face, u, v = _take(face, hi), _take(u, hi), _take(v, hi)
        p = d * t
        p += o_const[:, None] if o_const is not None else _take(o, hi)
        mat = _take(P.obj_mat, obj)
        n, sn, scale, outside = _normals(P, p, d, obj, face, u, v)
        ln, lsn = _article_normals(P, n, sn, obj, outside) if P.article else (n, sn)
        so = _offset(P, p, ln, scale, 1.0)
        ps = _shadow_points(P, p, obj, face, u, v, outside)
        shadow_o = so if ps is p else _offset(P, ps, ln, scale, 1.0)
        col = _shade(P, stats, p, d, lsn, ps, shadow_o, mat, obj, outside, scale)

        r = _take(P.reflectivity, mat)
        w_local = 1 - r
        w_refl = r
        w_refr = None
        if P.any_transparent:
            tau = _take(P.transparency, mat)
            tr = np.flatnonzero(tau > 0)
            if len(tr):
                ior = P.ior[mat[tr]]
                n1 = np.where(outside[tr], 1.0, ior)
                n2 = np.where(outside[tr], ior, 1.0)
                cos_i = -_dot(_take(sn, tr), _take(d, tr))
                F = (fresnel_dielectric if P.fresnel == "exact" else schlick)(cos_i, n1, n2)
                w_local = w_local * (1 - tau)
                w_refl = w_refl * (1 - tau)
                w_refl[tr] += tau[tr] * F
                w_refr = np.zeros_like(r)
                w_refr[tr] = tau[tr] * (1 - F)
        col *= w_local if w is None else w_local * w
        _accumulate(acc, pix, col)

        children = []   # (origins, directions, sample, weight)
        m = np.flatnonzero(w_refl > 0)
        if len(m):
            dm = reflect(_take(d, m).T, _take(lsn, m).T).T
            children.append((_take(so, m), dm, _take(pix, m), _weight(w, w_refl, m)))
        if w_refr is not None:
            m = np.flatnonzero(w_refr > 0)
            if len(m):
                ni = _take(n, m)
                eta = np.where(outside[m], 1.0, P.ior[mat[m]]) / np.where(outside[m], P.ior[mat[m]], 1.0)
                dt, _ = refract(_take(d, m).T, _take(sn, m).T, eta)
                oi = _offset(P, _take(p, m), ni, _take(scale, m), -1.0)
                children.append((oi, np.ascontiguousarray(dt.T), _take(pix, m), _weight(w, w_refr, m)))
        if not children:
            d = np.zeros((3, 0))
            break
        o = np.concatenate([c[0] for c in children], axis=1)
        d = np.ascontiguousarray(np.concatenate([c[1] for c in children], axis=1))
        pix = np.concatenate([c[2] for c in children])
        w = np.concatenate([c[3] for c in children])
        o_const = None
        if P.cutoff and depth < P.max_depth - 1:
            keep = _cut(P, stats, budget, pix, w)
            if not keep.all():
                k = np.flatnonzero(keep)
                o, d, pix, w = _take(o, k), _take(d, k), _take(pix, k), _take(w, k)
    if d.shape[1]:                              # traceRay(depth >= MAX_DEPTH) returns the sky
        _accumulate(acc, pix, np.broadcast_to(sky, (3, len(pix))) if w is None else sky * w)


def trace(scene: Scene, origins: NDArray, directions: NDArray, *, cutoff: bool | None = None,
          skip_back_lights: bool | None = None) -> tuple[NDArray, RenderStats]:
    """Colour (N, 3) float64 seen along each ray; the switches as in :func:`render`."""
    keep_freed_memory()
    t0 = time.perf_counter()
    o = as_vectors("origins", origins, np.float64).reshape(-1, 3)
    d = as_directions("directions", directions, np.float64).reshape(-1, 3)
    if o.shape != d.shape:
        o = np.broadcast_to(o, d.shape) if len(o) == 1 else o
        if o.shape != d.shape:
            raise ValueError(f"origins, directions: shapes differ ({o.shape} vs {d.shape})")
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    P = _Prepared(scene, skip_back_lights, cutoff)
    stats = RenderStats(primary_rays=len(d))
    out = np.empty((len(d), 3))
    for s in range(0, len(d), CHUNK_RAYS):
        e = min(s + CHUNK_RAYS, len(d))
        acc = np.zeros((3, e - s))
        _wavefront(P, stats, np.ascontiguousarray(d[s:e].T), acc, o=np.ascontiguousarray(o[s:e].T))
        out[s:e] = acc.T
    stats.accel = {i: m["accel"] for i, m in enumerate(P.meshes)}
    stats.shadow_sphere_tests = P.shadow_sphere_tests
    stats.seconds = time.perf_counter() - t0
    return out, stats


def render(scene: Scene, width: int | None = None, height: int | None = None,
           spp: int | None = None, *, cutoff: bool | None = None,
           skip_back_lights: bool | None = None) -> tuple[NDArray, RenderStats]:
    """Render to a float image (H, W, 3) in linear [0, inf); ``None`` takes the scene's setting.

    The two shortcuts (``render.cutoff`` and ``render.skip_back_lights`` in the scene file,
    both on by default) leave the image as the full computation makes it: ``cutoff=False``
    traces every path to ``max_depth`` (with it, each sample loses less than half an 8-bit
    level); ``skip_back_lights=False`` also casts shadow rays toward lights behind the
    surface, which in "phong" shading give nothing (in "article" shading they are always
    cast: its specular term does not vanish there)."""
    keep_freed_memory()
    t0 = time.perf_counter()
    s = scene.settings
    W = s.width if width is None else width
    H = s.height if height is None else height
    n_spp = s.spp if spp is None else spp
    P = _Prepared(scene, skip_back_lights, cutoff)
    _, dirs = primary_rays(scene.camera, W, H, n_spp, s.pattern, s.seed)
    n = len(dirs)
    stats = RenderStats(primary_rays=n)
    cam = np.asarray(scene.camera.position, np.float64)
    out = np.zeros((3, n))
    for start in range(0, n, CHUNK_RAYS):
        stop = min(start + CHUNK_RAYS, n)
        _wavefront(P, stats, np.ascontiguousarray(dirs[start:stop].T), out[:, start:stop], o_const=cam)
    image = out.T.reshape(H, W, n_spp, 3)
    image = image[:, :, 0] if n_spp == 1 else image.mean(axis=2)
    stats.accel = {i: m["accel"] for i, m in enumerate(P.meshes)}
    stats.shadow_sphere_tests = P.shadow_sphere_tests
    stats.seconds = time.perf_counter() - t0
    return image, stats


def render_file(scene_path: str | os.PathLike, out_path: str | os.PathLike | None = None, width: int | None = None,
                height: int | None = None, spp: int | None = None) -> tuple[NDArray, RenderStats]:
    """Load a scene file, render it and (if ``out_path``) save the PNG."""
    from .image import save_png
    from .scene import load_scene

    image, stats = render(load_scene(scene_path), width, height, spp)
    if out_path is not None:
        save_png(out_path, image)
    return image, stats
