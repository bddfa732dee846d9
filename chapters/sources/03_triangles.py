# Chapter 03 source: built into chapters/03_triangles/03_triangles.ipynb by `python -m tools.notebooks build`.
# %% [markdown]
# # 03 · Triangles: Möller–Trumbore, watertight, and meshes
#
# **What you will build.** Ray-triangle intersection two ways, flat and smooth normals, and
# a renderer for triangle meshes loaded from files through `trimesh`.
#
# **What you will learn.**
# - Möller–Trumbore (1997): the hit distance and the barycentric coordinates $(u, v)$ of the
#   hit from one small linear system.
# - Why it *leaks*: a ray through the edge shared by two triangles can miss both, because each
#   triangle rounds its own edge test. And the watertight test (Woop, Benthin, Wald 2013) that
#   makes the two triangles agree.
# - Which meshes need the watertight test, measured.
#
# **What you need.** Chapters 01–02; cross and dot products.
#
# | you write | in `solutions` |
# |---|---|
# | `intersect_triangle_mt`, `intersect_triangle`, `triangle_normals`, `interpolate_normals` | `triangle` |

# %% [reminder]

# %% [setup]
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import trimesh
import ipywidgets as W
from IPython.display import display

import solutions
from solutions.camera import look_at, primary_rays
from solutions.mesh import load_mesh, make_mesh, transform
from solutions.widgets import live_preview
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# A point of the triangle $(v_0, v_1, v_2)$ is $(1 - u - v)\,v_0 + u\,v_1 + v\,v_2$ with
# $u, v \ge 0$ and $u + v \le 1$ (barycentric coordinates). Setting it equal to the ray
# $o + t d$ gives three linear equations in $(t, u, v)$:
#
# $$ \begin{bmatrix} -d & e_1 & e_2 \end{bmatrix} \begin{bmatrix} t \\ u \\ v \end{bmatrix} = s,
#    \qquad e_1 = v_1 - v_0,\; e_2 = v_2 - v_0,\; s = o - v_0 .$$
#
# Cramer's rule with triple products gives Möller–Trumbore: $h = d \times e_2$, determinant
# $a = e_1 \cdot h$ (near 0: the ray is parallel to the plane), $u = (s\cdot h)/a$,
# $q = s \times e_1$, $v = (d \cdot q)/a$, $t = (e_2 \cdot q)/a$.
#
# The watertight test instead moves the ray to the $z$ axis (translate by $o$, permute the
# axes so $d$'s largest component is $z$, shear so $d = (0, 0, 1)$) and evaluates the three
# 2D *edge functions* of the projected triangle. A shared edge gives the *same* edge function,
# up to sign, to both of its triangles, computed from the same two vertices, so a point can't
# be outside both; if one is exactly zero it is recomputed in float64.

# %%
fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
V = np.array([[0, 0], [1, 0], [0.3, 0.9]])
for a in (a1, a2):
    a.fill(*V.T, color="C0", alpha=0.15)
    a.plot(*np.vstack([V, V[:1]]).T, "k")
    a.set(aspect="equal", xticks=[], yticks=[])
for (u, v) in [(0.2, 0.3), (0.6, 0.2), (0.1, 0.7)]:
    p = (1 - u - v) * V[0] + u * V[1] + v * V[2]
    a1.plot(*p, "o", color="C3")
    a1.annotate(f"u={u}, v={v}", p, textcoords="offset points", xytext=(5, 3), fontsize=8)
for i, name in enumerate(["$v_0$", "$v_1$", "$v_2$"]):
    a1.annotate(name, V[i], textcoords="offset points", xytext=(-12 if i == 0 else 4, -10), fontsize=10)
a1.set_title("barycentric coordinates")
V2 = np.array([[1, 0], [1.2, 1.0], [0.3, 0.9]])
a2.fill(*V2.T, color="C1", alpha=0.15)
a2.plot(*np.vstack([V2, V2[:1]]).T, "k")
a2.plot([1, 0.3], [0, 0.9], color="C3", lw=2.5)
a2.plot(0.65, 0.45, "x", color="C3", ms=10, mew=2)
a2.set_title("a ray through the shared edge must hit one of them")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Exercise 1: Möller–Trumbore
#
# Write the formulas above as array code: rays `(..., 3)` against vertices `v0, v1, v2` that
# broadcast with them. Return `(t, u, v)`, each of the broadcast shape without the last axis:
# the distance and the barycentrics of the hit, and `t = inf`, `u = v = 0` on a miss.
# A hit needs $u \ge 0$, $v \ge 0$, $u + v \le 1$ and `t_min < t < t_max`; `|a| < eps`
# counts as parallel (a miss). Both sides of the triangle count, so do not test the sign of
# `a`. Hint: divide by `np.where(parallel, 1, a)` so no ray divides by zero, then mask.

# %% [exercise] triangle.intersect_triangle_mt

# %%
# SELF-CHECK
intersect_triangle_mt = check("intersect_triangle_mt", intersect_triangle_mt)

# %% [markdown]
# ## Exercise 2: the watertight test
#
# Same inputs and outputs as exercise 1 (no `eps`). Follow Woop, Benthin and Wald (2013):
#
# 1. **Permute.** $k_z$ = the axis of $d$'s largest magnitude (`np.argmax(np.abs(d), -1)`),
#    $k_x = (k_z + 1) \bmod 3$, $k_y = (k_z + 2) \bmod 3$; swap $k_x, k_y$ where $d_{k_z} < 0$
#    (keeps the winding). Component $k$ of `p`, with $k$ per ray, is
#    `np.where(k == 0, p[..., 0], np.where(k == 1, p[..., 1], p[..., 2]))`.
# 2. **Shear.** With $S_x = d_{k_x}/d_{k_z}$, $S_y = d_{k_y}/d_{k_z}$, $S_z = 1/d_{k_z}$, each
#    vertex relative to the origin, $a = \text{perm}(v_0 - o)$ (and $b$, $c$ from $v_1$, $v_2$),
#    becomes $A_x = a_x - S_x a_z$, $A_y = a_y - S_y a_z$ (and $B$, $C$ alike).
# 3. **Edge functions.** $U = C_x B_y - C_y B_x$, $V = A_x C_y - A_y C_x$, $W = B_x A_y - B_y A_x$.
#    In float32, recompute in float64 the ones that came out exactly 0 (a product of two
#    float32 numbers is exact in float64), so a rounded zero does not hide a sign.
# 4. **Decide.** Hit if $U, V, W$ all have the same sign (all $\ge 0$ or all $\le 0$) and
#    $\det = U + V + W \ne 0$. Then $t = S_z (U a_z + V b_z + W c_z) / \det$,
#    $u = V / \det$, $v = W / \det$; keep `t_min < t < t_max`.
#
# Zero-area triangles never hit (test `cross(v1 - v0, v2 - v0)`).

# %% [exercise] triangle.intersect_triangle

# %%
# SELF-CHECK
intersect_triangle = check("intersect_triangle", intersect_triangle)

# %% [markdown]
# ## Exercise 3 and 4: normals, flat and smooth
#
# Flat: the unit normal of the triangle's plane, zero for a degenerate triangle. Smooth: blend
# the three vertex normals with the hit's barycentrics and normalise.

# %% [exercise] triangle.triangle_normals

# %%
# SELF-CHECK
triangle_normals = check("triangle_normals", triangle_normals)

# %% [exercise] triangle.interpolate_normals

# %%
# SELF-CHECK
interpolate_normals = check("interpolate_normals", interpolate_normals)

# %% [markdown]
# ## Meshes through trimesh
#
# A mesh is an array of vertices and one of faces (three vertex indices each). The project
# makes its own (`make_mesh`); here one is written as an OBJ file and read back through
# `trimesh`, as any mesh from disk would be.
#
# Testing every ray against every triangle is $W \cdot H \cdot F$ pair tests (the cell below
# prints the count for the torus at 320 × 240). For *primary* rays we can do better without any tree: project
# each triangle onto the screen; only the pixels whose centre falls inside the projected
# triangle can hit it. We list the pixels of its 2D bounding box, then keep those within a
# pixel of the triangle by the sign of its three 2D edge functions (the idea the watertight
# test builds on). That list of (pixel, triangle) pairs is what we test. Chapter 06
# generalises this to any ray with a bounding volume hierarchy.

# %%
def export_and_load(mesh, name):
    """Write `mesh` as OBJ through trimesh and load it back with solutions.load_mesh."""
    path = Path(tempfile.mkdtemp()) / f"{name}.obj"
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    return load_mesh(str(path))


MESHES = {
    "torus": export_and_load(transform(make_mesh("torus", major_segments=24, minor_segments=12),
                                       rotate_deg=(60, 0, 20)), "torus"),
    "icosphere": export_and_load(make_mesh("icosphere", subdivisions=1), "icosphere"),
    "box": export_and_load(transform(make_mesh("box", extents=(1.4, 1.4, 1.4)), rotate_deg=(30, 40, 0)), "box"),
}
for name, m in MESHES.items():
    print(f"{name:10s} {len(m.vertices):5d} vertices {len(m.faces):5d} triangles")


def candidate_pairs(camera, width, height, v0, v1, v2, margin=1.0):
    """(pixel, triangle) pairs whose pixel centre lies within `margin` pixels of the projected
    triangle (look_at cameras): only these rays can hit it."""
    P = np.stack([v0, v1, v2], axis=1) - camera.position              # (F, 3, 3)
    z = P @ camera.forward
    sx = (P @ camera.right) / np.where(z > 1e-9, z, 1) / (camera.tan_half_fov * width / height)
    sy = (P @ camera.up) / np.where(z > 1e-9, z, 1) / camera.tan_half_fov
    px, py = (sx + 1) * width / 2, (1 - sy) * height / 2
    front = np.all(z > 1e-9, axis=1)
    # pixel x is a candidate if its centre x + 0.5 is inside the box (one pixel of slack for rounding)
    x0 = np.where(front, np.floor(px.min(1) - 0.5) - 1, 0).clip(0, width).astype(int)
    x1 = np.where(front, np.ceil(px.max(1) - 0.5) + 1, width).clip(0, width).astype(int)
    y0 = np.where(front, np.floor(py.min(1) - 0.5) - 1, 0).clip(0, height).astype(int)
    y1 = np.where(front, np.ceil(py.max(1) - 0.5) + 1, height).clip(0, height).astype(int)
    w, h = x1 - x0, y1 - y0
    count = w * h
    tri = np.repeat(np.arange(len(v0)), count)
    k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)   # index inside the box
    wt = np.repeat(np.maximum(w, 1), count)
    pixel = (np.repeat(y0, count) + k // wt) * width + np.repeat(x0, count) + k % wt
    # Edge functions on the screen: for edge i -> i+1, a x + b y + c is the distance (in pixels)
    # of (x, y) from the edge's line, positive on the triangle's side. A pixel centre more than
    # `margin` outside one edge cannot hit. Triangles reaching behind the camera, or seen
    # edge-on, keep their whole box.
    ex, ey = np.roll(px, -1, axis=1) - px, np.roll(py, -1, axis=1) - py
    side = np.sign(ex[:, 0] * ey[:, 1] - ey[:, 0] * ex[:, 1])[:, None]     # winding on screen
    length = np.hypot(ex, ey)
    a, b = -ey * side / np.where(length > 0, length, 1), ex * side / np.where(length > 0, length, 1)
    c = -(a * px + b * py)
    x, y = pixel % width + 0.5, pixel // width + 0.5
    inside = np.ones(len(pixel), bool)
    for i in range(3):
        inside &= a[tri, i] * x + b[tri, i] * y + c[tri, i] >= -margin
    keep = inside | ~front[tri] | (side[tri, 0] == 0)
    return pixel[keep], tri[keep]


def nearest_hits(mesh, camera, width, height, method="watertight", dtype=np.float64):
    """Per pixel the nearest triangle hit (-1: none) and its barycentrics, and the number of
    pair tests."""
    v0, v1, v2 = mesh.triangles()
    _, d = primary_rays(camera, width, height, dtype=dtype)
    pixel, tri = candidate_pairs(camera, width, height, v0, v1, v2)
    # Gather the pairs one coordinate at a time, into (3, K) and (9, K) arrays, and pass (K, 3)
    # views of them: numpy's arithmetic runs about twice as fast on those as on gathered rows.
    corners = np.concatenate([v0, v1, v2], axis=1).T.astype(dtype)       # (9, F)
    dk = np.take(np.ascontiguousarray(d.T), pixel, axis=1).T
    ck = np.take(corners, tri, axis=1).T
    o = np.broadcast_to(camera.position.astype(dtype), dk.shape)          # every ray starts at the camera
    intersect = intersect_triangle if method == "watertight" else intersect_triangle_mt
    t, u, v = intersect(o, dk, ck[:, 0:3], ck[:, 3:6], ck[:, 6:9])
    n_pairs = len(pixel)
    hit = np.flatnonzero(t < np.inf)                   # the nearest per pixel, among the hits
    pixel, tri, t, u, v = pixel[hit], tri[hit], t[hit], u[hit], v[hit]
    best = np.full(width * height, np.inf, dtype=t.dtype)
    np.minimum.at(best, pixel, t)
    win = t == best[pixel]
    face = np.full(width * height, -1)
    bu, bv = np.zeros(width * height), np.zeros(width * height)
    face[pixel[win]], bu[pixel[win]], bv[pixel[win]] = tri[win], u[win], v[win]
    return face, bu, bv, n_pairs


def shade_normals(mesh, face, bu, bv, width, height, smooth=True):
    """Normals as colours where a triangle was hit, background elsewhere."""
    image = np.broadcast_to(np.array([0.05, 0.08, 0.13]), (width * height, 3)).copy()
    hit = face >= 0
    f = mesh.faces[face[hit]]
    if smooth:
        vn = mesh.vertex_normals
        n = interpolate_normals(vn[f[:, 0]], vn[f[:, 1]], vn[f[:, 2]], bu[hit], bv[hit])
    else:
        v0, v1, v2 = mesh.triangles()
        n = triangle_normals(v0[face[hit]], v1[face[hit]], v2[face[hit]])
    image[hit] = 0.5 + 0.5 * n
    return image.reshape(height, width, 3)


def render_mesh(mesh, camera, width, height, method="watertight", smooth=True, dtype=np.float64):
    """Normals as colours (or background) for one ray per pixel, and the number of pair tests."""
    face, bu, bv, n_pairs = nearest_hits(mesh, camera, width, height, method, dtype)
    return shade_normals(mesh, face, bu, bv, width, height, smooth), n_pairs


cam = look_at((0, 0.5, 3.2), (0, 0, 0), vfov_deg=45)
fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
for a, smooth in zip(axs, (False, True)):
    img, pairs = render_mesh(MESHES["torus"], cam, 320, 240, smooth=smooth)
    a.imshow(img)
    a.set(title=f"torus, {'smooth' if smooth else 'flat'} normals", xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %%
print(f"pair tests: {pairs} instead of {320 * 240 * len(MESHES['torus'].faces)} for all rays x all triangles")

# %% [output]
# pair tests: 96708 instead of 44236800 for all rays x all triangles

# %% [markdown]
# ## Live: pick a mesh, orbit, flat or smooth, MT or watertight
#
# A move of the camera (orbit, fov), a new mesh or method re-projects the triangles, rebuilds
# the candidate pairs and intersects them in float32 (in the leak study below, Möller–Trumbore
# leaks about as often in float32 as in float64, and the watertight test in neither); flat or smooth only re-shades the last hits. The
# cell after the preview prints what one orbit move costs per mesh.

# %%
last_hits = {}     # the hits of the last camera, mesh and method: switching normals reuses them


def preview_mesh(width, height, mesh, orbit, fov, smooth, method):
    key = (width, height, mesh, orbit, fov, method)
    if key not in last_hits:
        a = np.radians(orbit)
        camera = look_at((3.2 * np.sin(a), 0.5, 3.2 * np.cos(a)), (0, 0, 0), vfov_deg=fov)
        last_hits.clear()
        last_hits[key] = nearest_hits(MESHES[mesh], camera, width, height, method, dtype=np.float32)
    face, bu, bv, _ = last_hits[key]
    return shade_normals(MESHES[mesh], face, bu, bv, width, height, smooth)


controls = {
    "mesh": W.Dropdown(options=list(MESHES), value="torus", description="mesh"),
    "orbit": W.FloatSlider(value=0, min=-180, max=180, step=5, description="orbit °"),
    "fov": W.FloatSlider(value=45, min=15, max=90, step=5, description="fov °"),
    "smooth": W.Checkbox(value=True, description="smooth normals"),
    "method": W.Dropdown(options=["mt", "watertight"], value="mt", description="method"),
}
preview = live_preview(preview_mesh, controls)
display(preview)

# %%
for mesh in MESHES:
    controls["mesh"].value = mesh
    ms = preview.measure("orbit", [10, 20, 30, 40, 50, 60, 70])
    print(f"{mesh:10s} {preview.report(ms)}")
controls["mesh"].value = "torus"
controls["orbit"].value = 0

# %% [markdown]
# ## Where it breaks: rays through shared edges
#
# Aim rays exactly at points on the edges of a closed mesh, from every side: each ray is a
# segment that starts outside the torus, passes through a point of an edge (computed as
# $v_a + s (v_b - v_a)$ in floating point, so on the edge up to rounding, just as a real ray
# meets an edge) and ends inside the tube. It *must* cross the surface. A segment that hits
# no triangle is a *leak*: a pixel of background inside a solid object, or a refracted ray
# escaping a glass one.

# %%
def edge_rays(mesh, per_edge=3, per_point=2, seed=0, dtype=np.float32):
    """Segments (origins, unit directions, lengths) from outside the torus through points on
    its edges to points inside its tube, in random directions (seeded)."""
    rng = np.random.default_rng(seed)
    edges = np.unique(np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    s = (np.arange(per_edge) + 0.5) / per_edge
    a, b = mesh.vertices[edges[:, 0]], mesh.vertices[edges[:, 1]]
    targets = np.repeat((a[:, None] + s[None, :, None] * (b - a)[:, None]).reshape(-1, 3), per_point, axis=0)
    core = targets * [1, 0, 1]                        # nearest point of the tube's core circle
    inside = core / np.linalg.norm(core, axis=1, keepdims=True) + rng.uniform(-0.05, 0.05, targets.shape)
    d = normalize(inside - targets)
    o = targets - 0.2 * d
    length = 0.2 + np.linalg.norm(inside - targets, axis=1)
    return o.astype(dtype), d.astype(dtype), length.astype(dtype), targets


def leaks(mesh, o, d, length, method, chunk=512):
    v0, v1, v2 = (x.astype(o.dtype) for x in mesh.triangles())
    intersect = intersect_triangle if method == "watertight" else intersect_triangle_mt
    missed = np.zeros(len(o), bool)
    for i in range(0, len(o), chunk):
        sl = slice(i, i + chunk)
        t, _, _ = intersect(o[sl, None], d[sl, None], v0, v1, v2, t_min=0.0, t_max=length[sl, None])
        missed[sl] = ~np.isfinite(t).any(axis=1)
    return missed


torus = make_mesh("torus", major_segments=24, minor_segments=12)   # axis along y, core radius 1
stats = {}
for dt in (np.float32, np.float64):
    o, d, length, targets = edge_rays(torus, dtype=dt)
    for method in ("mt", "watertight"):
        runs = []
        for _ in range(3):                   # median of 3 runs: one timing on a busy machine is noise
            t0 = time.perf_counter()
            miss = leaks(torus, o, d, length, method)
            runs.append((time.perf_counter() - t0) / (len(o) * len(torus.faces)) * 1e9)
        stats[method, dt] = (np.median(runs), miss)

fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
for (method, dt), (ns, miss) in stats.items():
    a1.semilogy(ns, max(miss.mean(), 1e-5), "o" if method == "mt" else "s", ms=9,
                label=f"{method} {np.dtype(dt).name}: {miss.sum()} leaks")
a1.set(xlabel="time per ray-triangle test (ns, median of 3 runs)", ylabel="fraction of edge rays that leak",
       title=f"{len(o)} rays through edges (1e-5 = none)")
a1.legend(fontsize=8)
a1.grid(True, which="both", alpha=0.3)
_, miss = stats["mt", np.float32]
a2.scatter(targets[:, 0], targets[:, 2], s=1, color="0.8")
a2.scatter(targets[miss, 0], targets[miss, 2], s=12, color="C3", label="MT float32 leaks")
wt_miss = stats["watertight", np.float32][1]
a2.scatter(targets[wt_miss, 0], targets[wt_miss, 2], s=12, color="C2", label="watertight leaks")
a2.set(title="edge points from above (grey), leaks in red", aspect="equal", xticks=[], yticks=[])
a2.legend(fontsize=8, loc="lower right")
plt.tight_layout()
plt.show()

# %%
for (method, dt), (ns, miss) in stats.items():
    print(f"{method:10s} {np.dtype(dt).name}: {'leaks' if miss.any() else 'no leaks'}")
print("watertight leaks in total:", sum(int(stats['watertight', dt][1].sum()) for dt in (np.float32, np.float64)))
# %% [output]
# mt         float32: leaks
# watertight float32: no leaks
# mt         float64: leaks
# watertight float64: no leaks
# watertight leaks in total: 0

# %% [markdown]
# ## Model no more than the scene needs: which meshes need watertight?
#
# Edge rays are the worst case. An ordinary image hits edges only by chance: count leaks of
# Möller–Trumbore for the primary rays of an actual 320 × 240 render of each mesh, against the
# watertight test on the same rays, and what the watertight test costs.

# %%
mt_faster = 0
for name, mesh in MESHES.items():
    renders, ms = {}, {}
    for method in ("mt", "watertight"):
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            renders[method] = render_mesh(mesh, cam, 320, 240, method, smooth=False)[0]
            runs.append((time.perf_counter() - t0) * 1e3)
        ms[method] = np.median(runs)
    mt_faster += ms["mt"] < ms["watertight"]
    diff = np.any(renders["mt"] != renders["watertight"], axis=2).sum()
    print(f"{name:10s} pixels that differ MT vs watertight: {diff:3d}   "
          f"render time, median of 5: MT {ms['mt']:.0f} ms, watertight {ms['watertight']:.0f} ms")
print(f"Möller-Trumbore was the faster on {mt_faster} of {len(MESHES)} meshes on this machine")

# %% [markdown]
# For opaque meshes seen by primary rays, leaks are rare to absent (the printed counts: a
# pixel leaks only if its ray passes an edge within rounding), so Möller–Trumbore is enough.
# It is the simpler test (no permutation, no shear, no float64 fallback); whether that makes
# it faster here the last printed line says, for this machine: the rest of the render (the
# candidate pairs, the gathers, the shading) costs the same for both.
# Where the ray must *not* escape, because it is inside a closed glass object (chapter 05) or
# because the count of crossings decides inside from outside, use the watertight test.
#
# ## Closing render
#
# The torus, flat normals, 320 × 240. The reference `assets/reference/03_torus_flat.png` was
# made by `tools/references.py` with trimesh's own ray casting (Embree when available) and
# trimesh's face normals, on the same OBJ file: no `solutions` intersection code involved.

# %%
final, _ = render_mesh(MESHES["torus"], cam, 320, 240, "watertight", smooth=False)
result = check_image(final, "03_torus_flat.png")

# %%
print(f"pixels within 1 level of the reference: {result['fraction_ok']:.1%}")
# %% [output]
# pixels within 1 level of the reference: 100.0%

# %% [markdown]
# ## What you have now
#
# - `intersect_triangle_mt` (Möller–Trumbore) and `intersect_triangle` (watertight): the hit
#   distance and barycentrics of every ray-triangle pair in one call.
# - `triangle_normals` and `interpolate_normals`: flat and smooth shading of a mesh.
# - Measured: Möller–Trumbore leaks rays through shared edges in float32 and float64 alike;
#   the watertight test leaks none. For primary rays on opaque meshes that rarely shows; for
#   rays that must not escape (inside glass, inside/outside counts) it matters.
#
# Chapter 04 lights what the rays hit, and starts the first rays that leave a surface.
