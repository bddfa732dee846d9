# Chapter 02 source: built into chapters/02_spheres/02_spheres.ipynb by `python -m tools.notebooks build`.
# %% [markdown]
# # 02 · Spheres: the quadratic, and the quadratic that survives float32
#
# **What you will build.** Ray-sphere intersection for every ray of an image against every
# sphere of a scene, the nearest hit per ray, and the surface normal there: enough to draw
# the article's four spheres.
#
# **What you will learn.**
# - The textbook quadratic as array code, and why it falls apart when the sphere is far away
#   compared with its size: two big, nearly equal numbers subtracted (*cancellation*).
# - A form of the same maths that keeps its accuracy, measured against 40-digit arithmetic.
# - When float32 is enough, so that you pay for float64 only where a scene needs it.
#
# **What you need.** Chapter 01 (`primary_rays`), numpy broadcasting: N rays × M spheres is
# one `(N, M)` array.
#
# | you write | in `solutions` |
# |---|---|
# | `intersect_sphere_naive`, `intersect_sphere`, `nearest_sphere`, `sphere_normals` | `sphere` |

# %% [reminder]

# %% [setup]
import time
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import mpmath
import ipywidgets as W
from IPython.display import display

import solutions
from solutions.camera import from_basis, look_at, primary_rays
from solutions.image import to_uint8
from solutions.widgets import live_preview
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# Put the ray $P(t) = o + t d$ into the sphere's equation $|P - c|^2 = r^2$. With
# $oc = o - c$ it becomes a quadratic in $t$:
#
# $$ a t^2 + b t + c_0 = 0, \qquad a = d\cdot d,\quad b = 2\, oc\cdot d,\quad c_0 = oc\cdot oc - r^2 $$
#
# The discriminant $\Delta = b^2 - 4 a c_0$ says how many times the line meets the sphere
# (none, touching, twice), and the hits are $t = (-b \mp \sqrt\Delta) / 2a$; the ray takes the
# smallest $t$ above a small $t_\min$.
#
# The trouble: for a sphere at distance $D$ and radius $r$, $b^2 \approx 4D^2$ and
# $4ac_0 \approx 4(D^2 - r^2)$. $\Delta$ is a difference of two numbers of size $D^2$ whose
# true difference is only of size $r^2$. float32 keeps 7 digits: at $D/r = 1000$ six of them
# cancel. The robust form computes the same $\Delta$ from the distance $\ell$ between the
# centre and the ray, $\Delta/4 = a\,(r^2 - |\ell|^2)$ with $\ell = oc - \frac{oc\cdot d}{d \cdot d} d$,
# where nothing big is subtracted; and it takes the second root as $c_0 / q$ instead of
# $-b + \sqrt\Delta$ (another cancellation).

# %%
fig, axs = plt.subplots(1, 3, figsize=(11, 3.2))
theta = np.linspace(0, 2 * np.pi, 200)
for a, (h, title) in zip(axs, [(1.4, "Δ < 0: miss"), (1.0, "Δ = 0: touching"), (0.45, "Δ > 0: two hits")]):
    a.plot(np.cos(theta), np.sin(theta), "k")
    a.annotate("", (2.2, h), (-3.0, h), arrowprops=dict(arrowstyle="->", color="C0"))
    a.plot(-3.0, h, "o", color="C0")
    a.text(-3.0, h + 0.15, "o", color="C0")
    if h < 1:
        x = np.sqrt(1 - h * h)
        a.plot([-x, x], [h, h], "o", color="C3")
        a.text(-x - 0.35, h + 0.15, "$t_0$", color="C3")
        a.text(x + 0.05, h + 0.15, "$t_1$", color="C3")
    a.plot([0, 0], [0, h], ":", color="0.5")
    a.text(0.05, h / 2 - 0.1, r"$|\ell|$", color="0.4")
    a.set(title=title, aspect="equal", xlim=(-3.3, 2.4), ylim=(-1.3, 1.8), xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Exercise 1: the textbook quadratic
#
# Write `intersect_sphere_naive` exactly as the formulas above say. It must broadcast:
# rays `(..., 3)` against centres `(..., 3)` and radii `(...)`; the result `t` has the
# broadcast shape without the last axis. Return the smaller root if it lies in
# `(t_min, t_max)`, else the larger one if it does, else `inf` (also where $\Delta < 0$). Take
# the square root of `np.maximum(disc, 0)` and choose with `np.where`, so misses make no
# NaN. Compute in the inputs' dtype (no `np.float64(...)` sneaking in), so we can compare
# precisions later. `dot(a, b)` from the prelude sums over the last axis.

# %% [exercise] sphere.intersect_sphere_naive

# %%
# SELF-CHECK
intersect_sphere_naive = check("intersect_sphere_naive", intersect_sphere_naive)

# %% [markdown]
# ## Exercise 2: the robust form
#
# Same answer, different arithmetic: the discriminant from the perpendicular offset $\ell$,
# and the two roots as $q/a$ and $c_0/q$ with $q = -(b' + \operatorname{sign}(b')\sqrt{\Delta'})$,
# $b' = oc\cdot d$, $\Delta' = a(r^2 - |\ell|^2)$. Same shapes and same choice of root as
# exercise 1: the two roots are not ordered, so take `np.minimum` and `np.maximum` of them
# first. A ray that starts inside the sphere has a negative near root and returns the far one,
# its exit distance. Hint: `np.sign(0)` is 0, which would make $q = 0$ for a ray that hits;
# use `np.copysign(sqrt, b')` instead. A miss with $b' = 0$ can still give $q = 0$: compute the
# roots under `np.errstate(divide="ignore", invalid="ignore")` and mask the misses afterwards.

# %% [exercise] sphere.intersect_sphere

# %%
# SELF-CHECK
intersect_sphere = check("intersect_sphere", intersect_sphere)

# %% [markdown]
# ## Exercise 3: the nearest of many spheres
#
# `nearest_sphere`: N rays against M spheres. Add an axis (`origins[:, None]`) so one call
# of `intersect_sphere` gives all `(N, M)` distances, then `argmin` along the spheres.
# Return `(t, index)`, both `(N,)`; misses are `t = inf`, index `-1`. `t_max` may be one number
# per ray (shape `(N,)`, the shadow rays of chapter 04 use that): give it the same extra axis.
# `method="naive"` uses your first function instead; anything else is a `ValueError`.

# %% [exercise] sphere.nearest_sphere

# %%
# SELF-CHECK
nearest_sphere = check("nearest_sphere", nearest_sphere)

# %% [markdown]
# ## Exercise 4: normals
#
# The outward unit normal at a point on a sphere is $(p - c)/r$. A computed hit point is only
# close to the sphere, so normalise the result.

# %% [exercise] sphere.sphere_normals

# %%
# SELF-CHECK
sphere_normals = check("sphere_normals", sphere_normals)

# %% [markdown]
# ## The article's spheres
#
# Four spheres, the big one a ground, seen by the article's camera. Shading is chapter 04;
# here each hit shows either its normal as a colour ($0.5 + 0.5\,n$: red = $+x$, green = up,
# blue = toward us), or its colour lit from one direction.

# %%
CENTERS = np.array([[0, 0, -5], [-2.5, 0, -6], [2.5, 0, -6], [0, -101, -5]], dtype=float)
RADII = np.array([1, 1, 1, 100], dtype=float)
COLOURS = np.array([[0.9, 0.2, 0.2], [0.2, 0.6, 0.9], [0.9, 0.9, 0.9], [0.6, 0.6, 0.6]])
SKY = np.array([0.05, 0.08, 0.13])
ARTICLE_CAMERA = from_basis((0, 1, 1), (0, -0.1, -1), (1, 0, 0), (0, 1, 0), tan_half_fov=1.0)
TO_LIGHT = normalize(np.array([0.5, 0.8, 0.3]))


def render_spheres(camera, width, height, centers=CENTERS, radii=RADII, colours=COLOURS,
                   mode="normals", dtype=np.float64, method="robust"):
    o, d = primary_rays(camera, width, height, dtype=dtype)
    t, index = nearest_sphere(o, d, centers.astype(dtype), radii.astype(dtype), method=method)
    image = np.broadcast_to(SKY, (len(t), 3)).copy()
    hit = index >= 0
    p = o[hit] + t[hit, None] * d[hit]
    n = sphere_normals(p, centers[index[hit]].astype(dtype), radii[index[hit]].astype(dtype))
    if mode == "normals":
        image[hit] = 0.5 + 0.5 * n
    else:
        image[hit] = colours[index[hit]] * (0.15 + 0.85 * np.maximum(n @ TO_LIGHT.astype(dtype), 0))[:, None]
    return image.reshape(height, width, 3)


fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
for a, mode in zip(axs, ("normals", "lit")):
    a.imshow(np.clip(render_spheres(ARTICLE_CAMERA, 320, 240, mode=mode), 0, 1))
    a.set(title=mode, xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Live: orbit, zoom, resize, recolour
#
# 320 × 240 rays against four spheres, in float32, on every slider move.

# %%
def preview_spheres(width, height, orbit, fov, radius, colour):
    a = np.radians(orbit)
    cam = look_at((6 * np.sin(a), 1.5, -5 + 6 * np.cos(a)), (0, 0, -5), vfov_deg=fov)
    radii, colours = RADII.copy(), COLOURS.copy()
    radii[0] = radius
    colours[0] = [int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)]
    return np.clip(render_spheres(cam, width, height, radii=radii, colours=colours, mode="lit",
                                  dtype=np.float32), 0, 1)


controls = {
    "orbit": W.FloatSlider(value=0, min=-180, max=180, step=5, description="orbit °"),
    "fov": W.FloatSlider(value=60, min=15, max=110, step=5, description="fov °"),
    "radius": W.FloatSlider(value=1.0, min=0.2, max=2.0, step=0.1, description="radius"),
    "colour": W.ColorPicker(value="#e63333", description="colour"),
}
preview = live_preview(preview_spheres, controls)
display(preview)

# %%
ms = preview.measure("orbit", [10, 20, 30, 40, 50, 60, 70])
print(f"per slider move, in the kernel: {preview.report(ms)} (budget 100 ms to the screen)")
controls["orbit"].value = 0

# %% [markdown]
# ## Speed against accuracy: naive or robust, float32 or float64?
#
# The trusted reference is the same intersection in 40-digit arithmetic (`mpmath`), on exactly
# the ray and sphere the floating-point code sees. A sphere of radius 1 sits at distance $D$;
# 24 rays aim at points spread over its visible half. The error is the distance between the
# computed and the exact hit point, in units of the radius. A normal drawn as a colour,
# $0.5 + 0.5\,n$, moves by half that: at 0.004 it is off by half an 8-bit level, where rounding
# starts to flip pixels, so that is where the error starts to show.

# %%
mpmath.mp.dps = 40
rng = np.random.default_rng(0)


def exact_t(o, d, c, r):
    """Nearest positive root, in 40-digit arithmetic, of exactly these (rounded) inputs."""
    o, d, c = ([mpmath.mpf(float(x)) for x in v] for v in (o, d, c))
    r = mpmath.mpf(float(r))
    oc = [o[i] - c[i] for i in range(3)]
    a = sum(x * x for x in d)
    b = sum(oc[i] * d[i] for i in range(3))
    disc = b * b - a * (sum(x * x for x in oc) - r * r)
    return float((-b - mpmath.sqrt(disc)) / a) if disc >= 0 else np.inf


def aim_rays(distance, n=24):
    """Rays from the origin at points on the visible half of a unit sphere at (0, 0, -distance)."""
    c = np.array([0, 0, -distance])
    m = rng.normal(size=(n, 3))
    m[:, 2] = np.abs(m[:, 2]) + 0.5            # facing the camera, not grazing
    p = c + normalize(m)
    return np.zeros((n, 3)), normalize(p), c


VARIANTS = [("naive", np.float32), ("robust", np.float32), ("naive", np.float64), ("robust", np.float64)]
FUNCS = {"naive": intersect_sphere_naive, "robust": intersect_sphere}
DISTANCES = np.logspace(0.5, 7, 14)
errors = {v: [] for v in VARIANTS}
for D in DISTANCES:
    o, d, c = aim_rays(D)
    for dt in (np.float32, np.float64):
        oo, dd, cc = o.astype(dt), d.astype(dt), c.astype(dt)
        exact = np.array([exact_t(oo[i], dd[i], cc, 1.0) for i in range(len(oo))])
        for method in ("naive", "robust"):
            t = FUNCS[method](oo, dd, cc, dt(1.0)).astype(np.float64)
            err = np.where(np.isfinite(t), np.abs(t - exact), 1.0)     # a lost hit counts as 1 radius
            errors[method, dt].append(np.median(err))

# time per ray-sphere test, 1M rays against one sphere at D = 1000: median of 5 runs and spread
timing = {}
o, d, c = aim_rays(1000.0, n=1_000_000)
for method, dt in VARIANTS:
    oo, dd, cc = o.astype(dt), d.astype(dt), c.astype(dt)
    FUNCS[method](oo[:1000], dd[:1000], cc, dt(1.0))
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        FUNCS[method](oo, dd, cc, dt(1.0))
        runs.append((time.perf_counter() - t0) * 1e3)     # ms per 1M tests = ns per test
    timing[method, dt] = np.median(runs), min(runs), max(runs)

fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
for (method, dt), m in zip(VARIANTS, "o^sv"):
    label = f"{method} {np.dtype(dt).name}"
    a1.loglog(DISTANCES, np.maximum(errors[method, dt], 1e-17), m + "-", label=label)
    i = np.argmin(np.abs(DISTANCES - 1000))
    med, lo, hi = timing[method, dt]
    a2.errorbar(med, max(errors[method, dt][i], 1e-17), xerr=[[med - lo], [hi - med]], fmt=m, ms=9, capsize=3,
                label=label)
a1.axhline(0.004, color="k", ls="--", lw=0.8)
a1.annotate("visible at 8 bits", (4, 0.006), fontsize=8)
a1.set(xlabel="distance / radius", ylabel="hit point error (radii), median", title="error against distance")
a2.axhline(0.004, color="k", ls="--", lw=0.8)
a2.set(xscale="log", yscale="log", xlabel="time per ray-sphere test (ns; median of 5, bar: fastest-slowest)",
       ylabel="error at D = 1000 (radii)",
       title="error against time (D = 1000)")
for a in (a1, a2):
    a.legend(fontsize=8)
    a.grid(True, which="both", alpha=0.3)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Model no more than the scene needs: where float32 is enough
#
# Read the largest $D/r$ at which each variant stays below the 8-bit threshold:

# %%
for method, dt in VARIANTS:
    ok = DISTANCES[np.array(errors[method, dt]) < 0.004]
    print(f"{method:6s} {np.dtype(dt).name}: error invisible up to D/r = {ok.max() if len(ok) else 0:.0e}")
# %% [output]
# naive  float32: error invisible up to D/r = 1e+02
# robust float32: error invisible up to D/r = 1e+05
# naive  float64: error invisible up to D/r = 3e+06
# robust float64: error invisible up to D/r = 1e+07

# %% [markdown]
# The robust form moves float32's limit by three orders of magnitude (the first two lines):
# at the printed $D/r$, a ball of 10 cm could be seen from 10 km. The article's scene spans $D/r \le 10$, so float32
# is plenty for it, and it needs half the memory per ray. The time and memory it saves, on the
# article's image:

# %%
import tracemalloc

peaks = {}
for dt in (np.float64, np.float32):
    render_spheres(ARTICLE_CAMERA, 80, 60, dtype=dt)
    t0 = time.perf_counter()
    for _ in range(3):
        img = render_spheres(ARTICLE_CAMERA, 320, 240, dtype=dt)
    ms = (time.perf_counter() - t0) / 3 * 1e3                  # mean of 3 renders
    tracemalloc.start()                     # numpy reports its arrays to tracemalloc
    render_spheres(ARTICLE_CAMERA, 320, 240, dtype=dt)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    peaks[np.dtype(dt).name] = peak
    print(f"{np.dtype(dt).name}: {ms:.0f} ms per 320 x 240 image, peak {peak / 2**20:.1f} MB of arrays"
          f" ({peak / (320 * 240):.0f} bytes per ray)")
assert peaks["float32"] < 0.6 * peaks["float64"], "float32 should need about half the memory"
img32 = render_spheres(ARTICLE_CAMERA, 320, 240, dtype=np.float32)
img64 = render_spheres(ARTICLE_CAMERA, 320, 240, dtype=np.float64)

# %%
d8 = np.abs(to_uint8(img32).astype(int) - to_uint8(img64))
print(f"float32 vs float64 on the article's scene: max difference {d8.max():.0f} levels, "
      f"{np.mean(d8.max(axis=2) > 1):.2%} of pixels off by more than one")
# %% [output]
# float32 vs float64 on the article's scene: max difference 1 levels, 0.00% of pixels off by more than one

# %% [markdown]
# ## Where it breaks: a far sphere in float32
#
# A unit sphere 3000 radii away, seen through a narrow lens so that it fills the frame. In
# float32 the textbook discriminant is mostly rounding noise, and the noise is as often
# positive as negative: rays that pass well outside the sphere "hit" it, so it comes out
# much too big, ringed with wrong normals. The robust form, in the same float32, draws it
# as float64 does.

# %%
FAR = np.array([[0.0, 0.0, -3000.0]])
far_cam = look_at((0, 0, 0), (0, 0, -1), vfov_deg=0.05)
fig, axs = plt.subplots(1, 3, figsize=(11, 3.3))
far_images = {}
for a, (method, dt) in zip(axs, [("naive", np.float32), ("robust", np.float32), ("robust", np.float64)]):
    far_images[method, dt] = render_spheres(far_cam, 160, 120, FAR, np.array([1.0]), mode="normals",
                                            dtype=dt, method=method)
    a.imshow(np.clip(far_images[method, dt], 0, 1))
    a.set(title=f"{method} {np.dtype(dt).name}", xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %%
ref8 = to_uint8(far_images["robust", np.float64]).astype(int)
for key in [("naive", np.float32), ("robust", np.float32)]:
    bad = np.abs(to_uint8(far_images[key]) - ref8).max(axis=2) > 2
    print(f"{key[0]:6s} float32: {bad.mean():.0%} of pixels wrong")
# %% [output]
# naive  float32: 78% of pixels wrong
# robust float32: 0% of pixels wrong

# %% [markdown]
# ## Where it breaks: a huge sphere in float32
#
# The other end of the same problem: the article's ground is a sphere of radius 100. Make it
# $10^6$ (top still at $y = -1$, two units below the camera) and render the same view in
# float32. The reference is float64 on the very same float32 inputs. The maps show, per ground
# pixel, how far each form's $t$ is from it, relative to $t$.

# %%
R_HUGE = 1e6
HUGE_CENTERS = CENTERS.copy()
HUGE_CENTERS[3] = [0, -1 - R_HUGE, -5]
HUGE_RADII = np.array([1, 1, 1, R_HUGE])
o32, d32 = primary_rays(ARTICLE_CAMERA, 160, 120, dtype=np.float32)
c32, r32 = HUGE_CENTERS.astype(np.float32), HUGE_RADII.astype(np.float32)
t_ref, i_ref = nearest_sphere(o32.astype(np.float64), d32.astype(np.float64),
                              c32.astype(np.float64), r32.astype(np.float64))
ground = i_ref == 3
huge = {}
fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
for a, method in zip(axs, ("naive", "robust")):
    t, index = nearest_sphere(o32, d32, c32, r32, method=method)
    rel = np.full(len(t), np.nan)                                  # NaN (white): not ground
    rel[ground] = np.abs(t[ground].astype(np.float64) - t_ref[ground]) / t_ref[ground]
    rel[ground & (index != 3)] = 1.0                               # a lost ground hit
    huge[method] = rel[ground]
    im = a.imshow(np.maximum(rel, 1e-7).reshape(120, 160), cmap="magma",
                  norm=matplotlib.colors.LogNorm(1e-5, 1e-1))
    a.set(title=f"{method} float32, ground radius 1e6", xticks=[], yticks=[])
fig.colorbar(im, ax=axs, label="relative error of t")
plt.show()

# %%
for method, rel in huge.items():
    lo, hi = np.percentile(rel, [1, 99])
    print(f"{method:6s} float32: {np.mean(rel > 1e-3):.1%} of ground pixels off by > 1e-3, "
          f"{np.sum(rel == 1.0)} lost; 1st-99th percentile {lo:.0e} to {hi:.0e}")

# %% [output]
# naive  float32: 60.2% of ground pixels off by > 1e-3, 0 lost; 1st-99th percentile 4e-05 to 1e-02
# robust float32: 0.1% of ground pixels off by > 1e-3, 0 lost; 1st-99th percentile 6e-04 to 6e-04

# %% [markdown]
# Both forms compute $c_0 = oc\cdot oc - r^2$, two numbers near $r^2$ whose true difference
# is tiny beside them; no rearrangement removes that cancellation. But $c_0$ is the same for
# every camera ray, so in the robust form it shifts the whole ground by a hair: a flat map and
# a narrow percentile range. The naive form adds noise of its own to each ray (its
# discriminant and $-b - \sqrt\Delta$ cancel as well), worst under the camera: the rings. No
# ground hit is lost here; the damage is wrong distances, and chapter 04 starts shadow rays
# from these points. The real fix is to model no more than the scene needs: a ground that is
# flat at the scale of the image is a plane, one division per ray (chapter 01's floor).
#
# ## Closing render
#
# The article's scene, normals as colours, 320 × 240. The reference
# `assets/reference/02_article_normals.png` was made by `tools/references.py`: the article's
# `generateRay` and `intersectSphere` transcribed pixel by pixel in plain Python floats.

# %%
final = render_spheres(ARTICLE_CAMERA, 320, 240, mode="normals")
result = check_image(final, "02_article_normals.png")

# %%
print(f"pixels within 1 level of the reference: {result['fraction_ok']:.2%}")
# %% [output]
# pixels within 1 level of the reference: 100.00%

# %% [markdown]
# ## What you have now
#
# - `intersect_sphere_naive` and `intersect_sphere`: the same roots, the second without the
#   two cancellations, so float32 keeps its accuracy a thousand times farther away.
# - `nearest_sphere`: N rays against M spheres in one `(N, M)` array, with a per-ray `t_max`
#   (chapter 04's shadow rays use it), and `sphere_normals`.
# - Measured: where float32 is enough (the article's scene, at half the memory), and the two
#   ways a sphere breaks it: far away (the discriminant) and huge (a ground that should be a
#   plane).
#
# Chapter 03 does the same for triangles, where the trouble is not distance but the edges
# two triangles share.
