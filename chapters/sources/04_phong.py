# %% [markdown]
# # 04 · Phong shading, shadows, and where a shadow ray starts
#
# **What you will build.** The colour of every hit point: an ambient floor, plus for each
# point light a diffuse and a specular term, but only if a *shadow ray* from the point to the
# light gets there unblocked. Then the one line that decides whether shadows work at all:
# where that shadow ray starts.
#
# **What you will learn.**
# - The Phong model as array code: one call shades every hit point of the image.
# - Why a shadow ray started exactly on the surface hits that surface again (*shadow acne*),
#   why the usual cure (move it `0.001` along the normal) fails at other scene scales, and an
#   offset that works for the same scene scaled by anything from `1e-4` to `1e6`.
# - To skip work the image cannot show (no shadow ray toward a light behind the surface), and
#   to check that the skip changes no pixel of the scene at hand.
#
# **What you need.** Chapters 01 (rays) and 02 (spheres). Their functions come from
# `solutions` here, so this notebook runs whether or not you finished them.
#
# | you write | in `solutions` |
# |---|---|
# | `ambient`, `phong` | `shading` |
# | `offset_fixed`, `offset_robust` | `offset` |

# %% [reminder]

# %% [setup]
import time
from pathlib import Path

import matplotlib.pyplot as plt

import solutions
from solutions.camera import look_at, primary_rays
from solutions.sphere import nearest_sphere, sphere_normals
from solutions.image import compare_images, load_png, to_uint8
from solutions.scene import load_scene
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# At a hit point with unit normal $N$, unit direction toward the viewer $V$, and for each light
# the unit direction toward it $L$:
#
# $$
# C = k_a\,A \;+\; \sum_{\text{lights not in shadow}} \Big[k_d \max(N\!\cdot\! L, 0)\, A \odot I
#     \;+\; k_s \max(R\!\cdot\! V, 0)^{n}\, I\Big], \qquad R = 2 (N\!\cdot\! L) N - L
# $$
#
# - $A$ is the surface colour (albedo), $I$ the light's colour, $\odot$ multiplies channel by
#   channel. $k_a, k_d, k_s$ weigh the three terms; the shininess $n$ sets how tight the
#   highlight is.
# - **Diffuse** $N\cdot L = \cos\theta$: a surface facing the light catches the most of it
#   (Lambert's cosine law).
# - **Specular**: $R$ is $L$ mirrored about $N$. When the viewer looks along $R$ they see the
#   light's reflection; $\cos^n$ makes that highlight fall off quickly away from $R$.
# - **Ambient** stands in for all the light bounced around the room that we do not trace.
#
# The picture shows the four vectors at one point.

# %%
def _phong_diagram():
    fig, ax = plt.subplots(figsize=(5, 2.6))
    ax.plot([-1.6, 1.6], [0, 0], color="0.3", lw=2)
    ax.fill_between([-1.6, 1.6], [0, 0], [-0.25, -0.25], color="0.85")
    th_l, th_v = np.radians(40), np.radians(-15)
    L = np.array([-np.sin(th_l), np.cos(th_l)])
    R = np.array([np.sin(th_l), np.cos(th_l)])
    V = np.array([-np.sin(th_v), np.cos(th_v)])
    for vec, name, col, ha in [((0, 1), "N ", "k", "right"), (L, "L (to light) ", "tab:orange", "right"),
                               (R, " R = 2(N·L)N − L", "tab:red", "left"), (V, " V (to eye)", "tab:blue", "left")]:
        ax.annotate("", xy=vec, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color=col, lw=2))
        ax.text(vec[0], vec[1], name, color=col, ha=ha, va="bottom")
    ax.text(-0.32, 0.45, "θ", color="tab:orange")
    ax.text(0.05, -0.2, "hit point", ha="center", va="top", fontsize=8)
    ax.set_xlim(-1.7, 1.9); ax.set_ylim(-0.3, 1.3); ax.set_aspect("equal"); ax.axis("off")
    ax.set_title("diffuse ∝ cos θ = N·L,  specular ∝ (R·V)ⁿ")
    plt.show()

_phong_diagram()

# %% [markdown]
# ## Exercise 1: ambient
#
# Arrays first: `albedo` is `(N, 3)`, one colour per hit point, and `ka` is `(N,)`, one number
# per hit point (or a plain number). Return `(N, 3)`. The whole exercise is one broadcast:
# give `ka` a trailing axis so it multiplies all three channels.

# %% [exercise] shading.ambient

# %%
# SELF-CHECK
ambient = check("ambient", ambient)

# %% [markdown]
# ## Exercise 2: one light's diffuse and specular
#
# `normals`, `view` and `to_light` are unit vectors `(N, 3)`; `light_colour` is `(3,)` or
# `(N, 3)`; `albedo` `(N, 3)`; `kd`, `ks`, `shininess` are `(N,)` or numbers.
# Compute `N·L` once with `dot`, clamp it for the diffuse term, build `R` from it, and raise
# `max(R·V, 0)` to the shininess. No loops: every line acts on all N points.

# %% [exercise] shading.phong

# %%
# SELF-CHECK
phong = check("phong", phong)

# %% [markdown]
# ## A first shaded image
#
# The scene is the article's (`assets/scenes/article.json`): four spheres (the last one, of
# radius 100, is the floor) and two lights. Its mirror looks dull for now: reflections are
# chapter 05. `shade` below is the whole of this chapter's renderer: nearest sphere per pixel
# (chapter 02), your `ambient`, and for each light a shadow ray and your `phong`.
#
# The shadow ray asks "is anything between the point and the light?": `nearest_sphere` with
# `t_max` set to the distance to the light. It is started at `start(points, normals, to_light, sizes)`,
# the function that the second half of this chapter is about; for now it is the article's
# `point + 0.001 * normal`.

# %%
article = load_scene(str(ROOT / "assets/scenes/article.json"))
_mats = [article.materials[i] for i in article.sphere_materials]
SPHERES = dict(centers=article.sphere_centers, radii=article.sphere_radii,   # one row per sphere
               albedo=np.array([m.albedo for m in _mats]),
               **{k: np.array([getattr(m, k) for m in _mats], float) for k in ("ka", "kd", "ks", "shininess")})
LIGHTS = [(light.position, light.colour) for light in article.lights]
SKY, CAMERA = article.sky, article.camera


def article_start(points, normals, to_light, sizes):
    return points + 1e-3 * normals


def primary_hits(spheres, origins, directions, t_min=1e-3, nearest=None):
    """What each ray sees: ray numbers that hit, sphere index, point, normal, view direction.
    ``nearest``: the ``(t, index)`` of ``nearest_sphere`` for these rays, if already known."""
    C, R = spheres["centers"].astype(origins.dtype), spheres["radii"].astype(origins.dtype)
    t, idx = nearest if nearest is not None else nearest_sphere(origins, directions, C, R, t_min=t_min)
    hit = np.flatnonzero(idx >= 0)
    P = origins[hit] + t[hit, None] * directions[hit]
    sizes = (np.max(np.abs(C), axis=1) + R)[idx[hit]]     # how big the object hit is
    return dict(n_rays=len(origins), hit=hit, m=idx[hit], P=P, sizes=sizes,
                N=sphere_normals(P, C[idx[hit]], R[idx[hit]]), V=-directions[hit])


def shadow_test(spheres, hits, light_pos, start=article_start, skip_behind=True, counts=None):
    """For one light: the hit points it reaches (indices into ``hits``) and the directions to it."""
    P, Nrm = hits["P"], hits["N"]
    C, R = spheres["centers"].astype(P.dtype), spheres["radii"].astype(P.dtype)
    to_l = light_pos.astype(P.dtype) - P
    dist = norm(to_l)
    L = to_l / dist[:, None]
    # a light behind the surface: diffuse is clamped to 0, and the object itself nearly always blocks it
    need = dot(Nrm, L) > 0 if skip_behind else np.ones(len(P), bool)
    if counts is not None:
        counts["shadow_rays"] = counts.get("shadow_rays", 0) + int(need.sum())
        counts["skipped"] = counts.get("skipped", 0) + int((~need).sum())
    s = np.flatnonzero(need)
    ts, _ = nearest_sphere(start(P[s], Nrm[s], L[s], hits["sizes"][s]), L[s], C, R, t_min=0.0, t_max=dist[s])
    return s[np.isinf(ts)], L


def shade_hits(spheres, lights, hits, shadows):
    """Colour (n_rays, 3): sky, or ambient plus Phong for each light in ``shadows`` (one per light)."""
    m = hits["m"]
    c = ambient(spheres["albedo"][m], spheres["ka"][m])
    for (_, light_colour), (lit, L) in zip(lights, shadows):
        mm = m[lit]
        c[lit] += phong(hits["N"][lit], hits["V"][lit], L[lit], light_colour, spheres["albedo"][mm],
                        spheres["kd"][mm], spheres["ks"][mm], spheres["shininess"][mm])
    colour = np.broadcast_to(SKY, (hits["n_rays"], 3)).astype(np.float64)
    colour[hits["hit"]] = c
    return colour


def shade(spheres, lights, origins, directions, start=article_start, skip_behind=True,
          t_min=1e-3, counts=None):
    """Colour (N, 3) of each ray: ambient + Phong per light that its shadow ray reaches."""
    hits = primary_hits(spheres, origins, directions, t_min)
    shadows = [shadow_test(spheres, hits, pos, start, skip_behind, counts) for pos, _ in lights]
    return shade_hits(spheres, lights, hits, shadows)


def render_spheres(spheres=SPHERES, lights=LIGHTS, camera=CAMERA, width=320, height=240,
                   dtype=np.float64, **kw):
    o, d = primary_rays(camera, width, height, dtype=dtype)
    return shade(spheres, lights, o, d, **kw).reshape(height, width, 3)


first = render_spheres()
plt.figure(figsize=(4, 3)); plt.imshow(to_uint8(first)); plt.axis("off"); plt.show()

# %% [markdown]
# ### Model no more than the scene needs: lights behind the surface
#
# When $N\cdot L \le 0$ the light is behind the surface. The diffuse term is zero, and for a
# closed object the shadow ray nearly always finds the object itself. *Nearly*: a ray started
# a distance $\delta$ above a sphere of radius $r$ escapes it for a light less than about
# $\sqrt{2\delta/r}$ radians below the horizon (about 2.6° for the article's $\delta = 0.001$
# and $r = 1$; 25° for a sphere of radius 0.01), and there `phong`'s specular term, which
# does not look at $N\cdot L$, adds light. So skipping these rays is exact only where no such
# pixel shows. `shade` skips them by default; the cell counts how many rays that saves, and
# checks on this scene that no pixel changes (the library's renderer, in the article's
# shading, casts them all: it must match the article's program on any scene).

# %%
counts_skip, counts_all = {}, {}
a = render_spheres(counts=counts_skip, skip_behind=True)
b = render_spheres(counts=counts_all, skip_behind=False)
print(f"shadow rays cast: {counts_skip['shadow_rays']} instead of {counts_all['shadow_rays']}"
      f" ({counts_skip['skipped'] / counts_all['shadow_rays']:.0%} skipped)")
changed = int(np.any(to_uint8(a) != to_uint8(b), axis=-1).sum())
print("8-bit pixels that differ:", changed)
assert changed == 0, "on this scene the skip must change no pixel (the text above says so)"

# %% [output]
# shadow rays cast: 70262 instead of 72500 (3% skipped)
# 8-bit pixels that differ: 0

# %% [markdown]
# ## Live preview
#
# Orbit the camera, move the light, change the material of the red sphere. The preview
# renders at 320×240 with the functions you wrote above (and the library's sphere code from
# chapter 02).

# %%
import ipywidgets as widgets
from solutions.widgets import live_preview


# What a slider changes decides what is recomputed. A material slider only re-shades. A camera
# move needs what the camera sees (the nearest sphere of every ray, the costly search) and
# the shadow rays from there: both are kept per orbit angle, and computed here, once, for
# every position of the orbit slider with the scene's lights, so orbiting costs what a
# material change costs. A light move casts the shadow rays again. float32 is cheaper still
# (at this scene's size the article's offset is still fine in float32; see below).
PIVOT = np.array([0.0, 0.0, -5.0])      # the red ball: the camera orbits around it
ORBITS = np.arange(-90.0, 90.1, 5.0)    # the orbit slider's positions


def orbit_camera(deg):
    """The article's camera turned by `deg` about the vertical axis through PIVOT."""
    a = np.radians(deg)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return Camera((CAMERA.position - PIVOT) @ rot.T + PIVOT, CAMERA.forward @ rot.T,
                  CAMERA.right @ rot.T, CAMERA.up @ rot.T, CAMERA.tan_half_fov, CAMERA.aspect)


_seen = {}       # (orbit, width, height) -> (t, sphere index) per camera ray: 5 bytes a pixel
_lit = {}        # (orbit, width, height, light position) -> which hits that light reaches
_last = {}       # the hit points of the last camera, while only materials or lights change


def hits_for(orbit, width, height):
    key = (orbit, width, height)
    if _last.get("key") != key:
        o, d = primary_rays(orbit_camera(orbit), width, height, dtype=np.float32)
        if key not in _seen:
            if len(_seen) > 2 * len(ORBITS):
                _seen.clear()
            C, R = (SPHERES[k].astype(np.float32) for k in ("centers", "radii"))
            t, idx = nearest_sphere(o, d, C, R, t_min=1e-3)
            _seen[key] = (t, idx.astype(np.int8))
        _last.update(key=key, hits=primary_hits(SPHERES, o, d, nearest=_seen[key]))
    return _last["hits"]


def shadows_for(orbit, width, height, hits, pos):
    key = (orbit, width, height, *pos)
    if key not in _lit:
        if len(_lit) > 4 * len(ORBITS):
            _lit.clear()
        lit, _ = shadow_test(SPHERES, hits, pos, article_start)
        _lit[key] = lit
    to_l = pos.astype(hits["P"].dtype) - hits["P"]
    return _lit[key], to_l / norm(to_l)[:, None]


def preview(orbit=0.0, light_x=5.0, light_y=8.0, light_z=-2.0, ka=0.05, kd=0.7, ks=0.4,
            shininess=40.0, width=320, height=240):
    hits = hits_for(orbit, width, height)
    s = {k: v.copy() for k, v in SPHERES.items()}
    s["ka"][0], s["kd"][0], s["ks"][0], s["shininess"][0] = ka, kd, ks, shininess
    lights = [(np.array([light_x, light_y, light_z]), LIGHTS[0][1]), LIGHTS[1]]
    shadows = [shadows_for(orbit, width, height, hits, pos) for pos, _ in lights]
    return shade_hits(s, lights, hits, shadows).reshape(height, width, 3)


def slider(value, lo, hi, step, name):
    return widgets.FloatSlider(value=value, min=lo, max=hi, step=step, description=name)


t0 = time.perf_counter()
for deg in ORBITS:                      # what every orbit position sees, with the scene's lights
    preview(orbit=float(deg))
warm_s = time.perf_counter() - t0
controls = dict(orbit=slider(0, -90, 90, 5, "orbit °"), light_x=slider(5, -8, 8, 0.25, "light x"),
                light_y=slider(8, -1, 12, 0.25, "light y"), light_z=slider(-2, -10, 4, 0.25, "light z"),
                ka=slider(0.05, 0, 0.5, 0.01, "ka"), kd=slider(0.7, 0, 1, 0.01, "kd"),
                ks=slider(0.4, 0, 1, 0.01, "ks"), shininess=slider(40, 1, 200, 1, "shininess"))
view = live_preview(preview, controls)
ms_orbit = view.measure("orbit", [10.0, 20.0, 30.0, 40.0, 50.0, 0.0])
ms_light = view.measure("light_x", [4.0, 3.0, 2.0, 1.0, 0.0, 5.0])
ms_ks = view.measure("ks", [0.3, 0.5, 0.6, 0.7, 0.2, 0.4])
print(f"{len(ORBITS)} orbit positions prepared in {warm_s:.1f} s"
      f" ({sum(t.nbytes + i.nbytes for t, i in _seen.values()) / 2**20:.0f} MB of distances and sphere numbers)")
print("per slider move, in the kernel (render + PNG; target 100 ms to the screen):")
for name, ms in (("orbit", ms_orbit), ("light", ms_light), ("material", ms_ks)):
    print(f"  {name:8s} {view.report(ms)}")
view

# %% [markdown]
# ## Where a shadow ray starts
#
# A hit point is computed, not known: `o + t d` in floating point lands a little above or
# below the true surface, by about `|p| · ε` (ε is the machine epsilon: `1.2e-7` for float32,
# `2.2e-16` for float64). Start the shadow ray below the surface and the first thing it hits
# is that same surface: the point shades itself black. That speckle is **shadow acne**.
#
# The article's cure moves the start `0.001` along the normal. That is a length, and it only
# works if the scene happens to be sized so that `0.001` is bigger than the rounding error
# and smaller than every gap in the scene:
#
# - in a **huge scene** the rounding error `|p| · ε` outgrows `0.001`: acne comes back;
# - in a **tiny scene** `0.001` is larger than the objects: the start jumps past whatever
#   should cast the shadow, and light **leaks** under the spheres.
#
# The robust offset measures the error instead of guessing it: move by a few ulps of the
# largest coordinate involved, `max(|p|, size of the object)`, and to the side the new ray
# leaves on (`sign(d · n)`), so a ray going into the surface (refraction, chapter 05) starts
# below it instead of above.

# %%
def _offset_diagram():
    fig, ax = plt.subplots(figsize=(6.2, 2.2))
    x = np.linspace(-1, 1, 200)
    ax.plot(x, 0 * x, "k", lw=1.5); ax.text(1.02, 0, "true surface", va="center", fontsize=8)
    ax.fill_between(x, -0.08, 0.08, color="tab:orange", alpha=0.25)
    ax.text(1.02, -0.1, "rounding band ≈ |p|·ε", color="tab:orange", fontsize=8, va="top")
    p = np.array([-0.55, -0.05])
    ax.plot(*p, "ko"); ax.text(p[0] - 0.05, p[1] - 0.12, "computed hit", fontsize=8, ha="right")
    ax.annotate("", xy=(-0.15, 0.6), xytext=p, arrowprops=dict(arrowstyle="->", color="tab:red"))
    ax.text(-0.15, 0.62, "start here: hits the surface itself (acne)", color="tab:red", fontsize=8)
    q = np.array([0.3, -0.05])
    ax.annotate("", xy=(q[0], 0.14), xytext=q, arrowprops=dict(arrowstyle="->", color="tab:green", lw=2))
    ax.text(q[0] + 0.04, 0.2, "robust: just past the band", color="tab:green", fontsize=8)
    ax.set_xlim(-1.05, 1.7); ax.set_ylim(-0.3, 0.8); ax.axis("off")
    plt.show()

_offset_diagram()

# %% [markdown]
# ## Exercise 3: the article's fixed offset
#
# `points + eps * normals`, shapes `(N, 3)`. Keep the dtype of `points` (a float32 scene
# stays float32: that is what makes the comparison below honest).

# %% [exercise] offset.offset_fixed

# %%
# SELF-CHECK
offset_fixed = check("offset_fixed", offset_fixed)

# %% [markdown]
# ## Exercise 4: a robust offset
#
# 1. The size that sets the error: `m = max(max|p_i|, scale)` per point (`scale` may be
#    `None`, a number, or one number per point).
# 2. The error bound: a few ulps of `m` in the dtype of `points`: `k * np.finfo(dtype).eps * m`
#    (try `k` around 8 to 64; the self-check tells you if it is too small).
# 3. The side: `s = sign(dot(directions, normals))`, with 0 counted as outside.
# 4. `points + (s * bound)[:, None] * normals`.

# %% [exercise] offset.offset_robust

# %%
# SELF-CHECK
offset_robust = check("offset_robust", offset_robust)

# %% [markdown]
# ## Where it breaks: one scene at ten orders of magnitude
#
# A sphere resting on a floor sphere, and a small sphere floating just above the floor, lit
# from above. We render the same picture with the whole scene (camera, spheres, light) scaled
# by `s` from `1e-4` to `1e6`, in **float32**, as a GPU would. Every scale should give the same
# image. The reference is the scene at `s = 1` in float64.
#
# Only shadows are compared: a pixel is *acne* if the reference sees the light and the test
# does not, a *leak* if the other way round.

# %%
OFF_SCENE = dict(
    centers=np.array([[0, 0, -5], [1.5, -0.68, -4.2], [0, -51, -5]], float),
    radii=np.array([1, 0.3, 50], float),
    albedo=np.array([[0.9, 0.3, 0.2], [0.2, 0.6, 0.9], [0.7, 0.7, 0.7]]),
    ka=np.full(3, 0.1), kd=np.full(3, 0.8), ks=np.full(3, 0.2), shininess=np.full(3, 20.0),
)
OFF_LIGHT = np.array([2.0, 6.0, -2.0])
SCALES = [1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6]
W, H = 160, 120


def shadow_mask(scale, start, dtype):
    """For each pixel: index of the sphere seen (-1: sky), whether the light reaches it, and
    the time of the shadow pass (offset + shadow rays): median, fastest and slowest of 5 runs."""
    cam = look_at(np.array([0, 1.2, 1.5]) * scale, np.array([0.3, -0.6, -5]) * scale, vfov_deg=45)
    o, d = primary_rays(cam, W, H, dtype=dtype)
    C = (OFF_SCENE["centers"] * scale).astype(dtype)
    R = (OFF_SCENE["radii"] * scale).astype(dtype)
    t, idx = nearest_sphere(o, d, C, R, t_min=0.0)
    hit = np.flatnonzero(idx >= 0)
    P = o[hit] + t[hit, None] * d[hit]
    Nrm = sphere_normals(P, C[idx[hit]], R[idx[hit]]).astype(dtype)
    to_l = (OFF_LIGHT * scale).astype(dtype) - P
    dist = norm(to_l)
    L = to_l / dist[:, None]
    sizes = (np.max(np.abs(C), axis=1) + R)[idx[hit]]
    runs = []
    for _ in range(5):                  # one timing on a busy machine is noise
        t0 = time.perf_counter()
        origin = start(P, Nrm, L, sizes)
        ts, _ = nearest_sphere(origin, L, C, R, t_min=0.0, t_max=dist)
        runs.append(time.perf_counter() - t0)
    seconds = (np.median(runs), min(runs), max(runs))
    lit = np.zeros(W * H, bool)
    lit[hit] = np.isinf(ts) & (dot(Nrm, L) > 0)
    return idx, lit, seconds


STARTS = {
    "fixed 1e-1": lambda p, n, l, s: offset_fixed(p, n, 1e-1),
    "fixed 1e-3 (article)": lambda p, n, l, s: offset_fixed(p, n, 1e-3),
    "fixed 1e-5": lambda p, n, l, s: offset_fixed(p, n, 1e-5),
    "robust": lambda p, n, l, s: offset_robust(p, n, l, s),
}
ref_idx, ref_lit, _ = shadow_mask(1.0, STARTS["robust"], np.float64)
results = {}
for name, start in STARTS.items():
    for s in SCALES:
        idx, lit, dt = shadow_mask(s, start, np.float32)
        same = (idx == ref_idx) & (idx >= 0)
        results[name, s] = dict(acne=int((ref_lit & ~lit & same).sum()),
                                leak=int((~ref_lit & lit & same).sum()), seconds=dt, lit=lit, same=same)

# %%
def _level(n):
    """Coarse bands, so the table reads the same on every machine."""
    f = n / (W * H)
    return "0" if n == 0 else "<10 px" if n < 10 else "<1%" if f < 0.01 else "1-10%" if f < 0.1 else ">10%"

print(f"{'':27s}" + "".join(f"{s:>12.0e}" for s in SCALES))
for name in STARTS:
    print(f"{name + ' acne':27s}" + "".join(f"{_level(results[name, s]['acne']):>12s}" for s in SCALES))
    print(f"{name + ' leak':27s}" + "".join(f"{_level(results[name, s]['leak']):>12s}" for s in SCALES))

# %% [output]
#                                   1e-04       1e-02       1e+00       1e+02       1e+04       1e+06
# fixed 1e-1 acne                       0         <1%         <1%           0           0        >10%
# fixed 1e-1 leak                   1-10%       1-10%         <1%           0           0           0
# fixed 1e-3 (article) acne           <1%         <1%           0           0        >10%        >10%
# fixed 1e-3 (article) leak         1-10%         <1%           0           0           0           0
# fixed 1e-5 acne                     <1%           0           0        >10%        >10%        >10%
# fixed 1e-5 leak                     <1%           0           0           0           0           0
# robust acne                           0           0           0           0           0           0
# robust leak                           0           0           0           0           0           0

# %% [markdown]
# Read it row by row. Every fixed epsilon has a window of scales where it works, and the
# window moves with epsilon: `1e-5` fails from `1e2` up, `1e-3` from `1e4` up, and `1e-1` is
# already too big at scale 1. The "acne" at the smallest scales has another cause: the start
# point jumps so far that it lands inside a different object (the floor), whose surface then
# blocks the light. The robust offset has no window: zero everywhere. In float64 (not run
# here) the rounding error shrinks by the ratio of the two machine epsilons, so the acne moves
# to far larger scales; the leaks at small scales stay: they have nothing to do with precision.

# %%
fig, axes = plt.subplots(2, len(SCALES), figsize=(11, 3.4))
for row, name in enumerate(["fixed 1e-3 (article)", "robust"]):
    for col, s in enumerate(SCALES):
        r = results[name, s]
        img = np.zeros((H * W, 3))
        img[ref_idx >= 0] = 0.35
        img[r["lit"]] = 0.85
        img[ref_lit & ~r["lit"] & r["same"]] = (1, 0.1, 0.1)     # acne
        img[~ref_lit & r["lit"] & r["same"]] = (0.1, 0.5, 1)     # leak
        ax = axes[row, col]
        ax.imshow(img.reshape(H, W, 3)); ax.set_xticks([]); ax.set_yticks([])
        if row == 0: ax.set_title(f"scale {s:.0e}")
        if col == 0: ax.set_ylabel(name.replace(" (article)", "\n(article)"))
fig.suptitle("float32 shadows: red = acne (shadow that should not be), blue = leak (light that should not be)")
plt.tight_layout(); plt.show()

# %% [markdown]
# ### Speed against accuracy
#
# Each point is one offset choice: the time of the shadow pass at scale 1 (computing the start
# points and tracing the shadow rays; median of five runs, the bar from the fastest to the
# slowest) against the wrong pixels summed over all six scales. The robust offset costs a few
# array operations more than `points + eps * normals`, a small part of the shadow pass, whose
# time is mostly the intersection tests (the cell prints the ratio measured here); and it is
# the only one that is right at every scale.

# %%
fig, ax = plt.subplots(figsize=(5, 3))
for name in STARTS:
    med, lo, hi = (1e3 * x for x in results[name, 1.0]["seconds"])
    wrong = sum(results[name, s]["acne"] + results[name, s]["leak"] for s in SCALES)
    ax.errorbar(med, wrong + 1, xerr=[[med - lo], [hi - med]], fmt="o", ms=7, capsize=3)
    ax.annotate(name, (med, wrong + 1), textcoords="offset points", xytext=(6, 4), fontsize=8)
ax.set_yscale("log"); ax.set_xlabel("shadow pass at scale 1, ms (160×120, float32; median of 5)")
ax.set_ylabel("acne + leak pixels + 1\n(all six scales)")
ax.set_title("offset choices: cost against error")
ax.margins(x=0.4)
plt.tight_layout(); plt.show()
ratio = results["robust", 1.0]["seconds"][0] / results["fixed 1e-3 (article)", 1.0]["seconds"][0]
print(f"shadow pass with the robust offset: {ratio:.2f} times the article's fixed offset (medians, this machine)")

# %% [markdown]
# ## Closing render, and an independent check
#
# The article's scene with your shading and the robust offset, at 400×300 in float64, against
# `assets/reference/04_phong.png`. That reference was **not** made with numpy or with the
# library: `python -m tools.references 04` computes the article's formulas one pixel at a time,
# in plain Python floats and the `math` module, with the same offset rule written out by hand,
# over all 120 000 pixels (too slow to run here). `scalar_pixel` below is the same computation,
# written again here; we run it on 300 random pixels.

# %%
import math

EPS64 = 2.0 ** -52


def scalar_pixel(px, py, width=400, height=300):
    """Colour of one pixel of the article's scene: Phong, shadows, no reflections."""
    cam = CAMERA
    sx = (2 * (px + 0.5) / width - 1) * cam.tan_half_fov * width / height
    sy = (1 - 2 * (py + 0.5) / height) * cam.tan_half_fov
    d = [cam.right[i] * sx + cam.up[i] * sy + cam.forward[i] for i in range(3)]
    ln = math.sqrt(sum(x * x for x in d))
    d = [x / ln for x in d]
    o = [float(x) for x in cam.position]
    spheres = [([float(x) for x in c], float(r)) for c, r in zip(SPHERES["centers"], SPHERES["radii"])]

    def nearest(o, d, tmin, tmax):
        best, hit = tmax, -1
        for i, (c, r) in enumerate(spheres):
            oc = [o[k] - c[k] for k in range(3)]
            b = sum(oc[k] * d[k] for k in range(3))
            disc = r * r - sum((oc[k] - b * d[k]) ** 2 for k in range(3))
            if disc < 0:
                continue
            for t in sorted([-b - math.sqrt(disc), -b + math.sqrt(disc)]):
                if tmin < t < best:
                    best, hit = t, i
                    break
        return best, hit

    t, i = nearest(o, d, 1e-3, math.inf)
    if i < 0:
        return [float(x) for x in SKY]
    c, r = spheres[i]
    p = [o[k] + t * d[k] for k in range(3)]
    n = [(p[k] - c[k]) / r for k in range(3)]
    ln = math.sqrt(sum(x * x for x in n))
    n = [x / ln for x in n]
    alb = [float(x) for x in SPHERES["albedo"][i]]
    ka, kd, ks, shin = (float(SPHERES[k][i]) for k in ("ka", "kd", "ks", "shininess"))
    col = [ka * alb[k] for k in range(3)]
    for pos, lc in LIGHTS:
        to_l = [float(pos[k]) - p[k] for k in range(3)]
        dist = math.sqrt(sum(x * x for x in to_l))
        L = [x / dist for x in to_l]
        nl = sum(n[k] * L[k] for k in range(3))
        if nl <= 0:
            continue                                    # light behind the surface
        delta = 16 * EPS64 * max(max(abs(x) for x in p), max(abs(x) for x in c) + r)
        if nearest([p[k] + delta * n[k] for k in range(3)], L, 0.0, dist)[1] >= 0:
            continue                                    # in shadow
        R = [2 * nl * n[k] - L[k] for k in range(3)]
        spec = max(-sum(R[k] * d[k] for k in range(3)), 0.0) ** shin
        for k in range(3):
            col[k] += kd * nl * alb[k] * float(lc[k]) + ks * spec * float(lc[k])
    return col

# %%
final = render_spheres(width=400, height=300, start=lambda p, n, l, sizes: offset_robust(p, n, l, sizes))
result = check_image(final, "04_phong.png", tolerance=1)

# %%
reference = load_png(str(ROOT / "assets/reference/04_phong.png"))
samples = np.random.default_rng(4).integers(0, [400, 300], size=(300, 2))
scalar = to_uint8(np.array([scalar_pixel(x, y) for x, y in samples])).astype(int)
within = lambda a, b: np.mean(np.all(np.abs(a.astype(int) - b.astype(int)) <= 1, axis=-1))
print(f"300 plain-Python pixels within 1 of the reference file: {within(scalar, reference[samples[:, 1], samples[:, 0]]):.0%}")
print(f"300 plain-Python pixels within 1 of your render:        {within(scalar, to_uint8(final)[samples[:, 1], samples[:, 0]]):.0%}")
print(f"your render within 1 of the reference, all pixels:      {compare_images(to_uint8(final), reference, 1)['fraction_ok']:.2%}")

# %% [output]
# 300 plain-Python pixels within 1 of the reference file: 100%
# 300 plain-Python pixels within 1 of your render:        100%
# your render within 1 of the reference, all pixels:      100.00%

# %% [markdown]
# ### Why `offset_robust` asks for the size of the object
#
# The floor is a sphere of radius 100 whose centre is 101 units down. A point on it near the
# red ball has `|p| ≈ 5`, but it was computed from numbers of size 100, and its rounding error
# is that of 100, not of 5. Leave out `scale` and the bound is more than ten times too small:

# %%
no_size = render_spheres(width=400, height=300, start=lambda p, n, l, sizes: offset_robust(p, n, l, None))
wrong = np.any(np.abs(to_uint8(no_size).astype(int) - reference) > 1, axis=-1)
print(f"robust offset with scale=None: {np.count_nonzero(wrong)} wrong pixels (acne on the floor); with the sizes:"
      f" {np.count_nonzero(np.any(np.abs(to_uint8(final).astype(int) - reference) > 1, axis=-1))}")

# %% [output]
# robust offset with scale=None: 764 wrong pixels (acne on the floor); with the sizes: 0

# %% [markdown]
# ## What you have now
#
# - `ambient` and `phong`: the local shading of any hit point, for any number of lights.
# - Shadow rays that skip lights behind the surface: cheaper, and on this scene no pixel
#   changes; near a small sphere's horizon they can (measure before you skip).
# - `offset_robust`: secondary rays that start just off the surface at any scale, in float32
#   or float64. Chapter 05 uses it for reflected and refracted rays, which is why it takes the
#   ray direction: a refracted ray must start *below* the surface.
