# %% [markdown]
# # 05 · Mirrors and glass: reflection, refraction, Fresnel
#
# **What you will build.** The four functions that turn a hit into the next ray: the mirror
# direction, the refracted direction through glass (or the news that there is none), and how
# much light is reflected rather than transmitted, exactly (Fresnel) and fast (Schlick).
# With them the renderer becomes recursive: *Whitted ray tracing* (after Turner Whitted,
# 1980), where every hit on a mirror or on glass sends out new rays, and their colours,
# weighted, add up to the pixel's.
#
# **What you will learn.**
# - Snell's law as vector algebra, and total internal reflection as the point where its
#   square root has no real answer.
# - How good Schlick's approximation is (very, from outside) and how it goes wrong from inside
#   glass if you feed it the wrong cosine, as the article does ("the article" is chapter 01's
#   source, *Ray Tracing from Scratch — intersections, shading and BVH*).
# - How deep the recursion needs to go, and why a path can stop as soon as its weight can no
#   longer change an 8-bit pixel.
#
# **What you need.** Chapter 04 (shading and offsets). The renderer (`solutions.render`) and
# the scene files (`solutions.scene`) come from the library.
#
# | you write | in `solutions` |
# |---|---|
# | `reflect`, `refract`, `fresnel_dielectric`, `schlick` | `optics` |

# %% [reminder]

# %% [setup]
import time
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt

import solutions
from solutions import optics as reference_optics
from solutions.image import compare_images, load_png, to_uint8
from solutions.camera import look_at
from solutions.render import render
from solutions.scene import load_scene
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# Conventions: `d` is the unit direction of the incoming ray, `n` the unit normal **on the
# side the ray comes from** (so `d·n ≤ 0`), and $\cos\theta_i = -d\cdot n$.
#
# **Reflection.** Flip the component of `d` along `n`: $\;r = d - 2 (d\cdot n)\, n$.
#
# **Refraction.** Snell: $n_1 \sin\theta_i = n_2 \sin\theta_t$. With $\eta = n_1 / n_2$,
#
# $$ \sin^2\theta_t = \eta^2 (1 - \cos^2\theta_i), \qquad
#    \cos\theta_t = \sqrt{1 - \sin^2\theta_t}, \qquad
#    t = \eta\, d + (\eta \cos\theta_i - \cos\theta_t)\, n . $$
#
# $n_1$ and $n_2$ are the *indices of refraction* (IOR) of the two media: how many times slower
# light is there than in vacuum (air 1.0, water 1.33, glass about 1.5). Glass and water are
# *dielectrics*: materials that do not conduct electricity, so light that is not reflected goes
# through instead of being absorbed at the surface (metals are the other kind).
#
# If $\sin^2\theta_t \ge 1$ (at and past the critical angle) there is no transmitted ray:
# **total internal reflection** (TIR).
# It happens only when leaving the denser medium ($n_1 > n_2$), past the critical angle
# $\theta_c = \arcsin(n_2 / n_1)$, 41.8° for glass to air.
#
# **Fresnel.** The fraction of light reflected. It differs for the two *polarisations* of light
# (the direction its electric field swings in: perpendicular to the plane of $d$ and $n$, $s$,
# or in that plane, $p$); ordinary light is an even mix of both, so we average:
#
# $$ r_s = \frac{n_1\cos\theta_i - n_2\cos\theta_t}{n_1\cos\theta_i + n_2\cos\theta_t},\quad
#    r_p = \frac{n_2\cos\theta_i - n_1\cos\theta_t}{n_2\cos\theta_i + n_1\cos\theta_t},\quad
#    R = \tfrac12 (r_s^2 + r_p^2),\quad T = 1 - R, $$
#
# and $R = 1$ under TIR. **Schlick** replaces it with a polynomial:
# $R \approx R_0 + (1 - R_0)(1 - \cos\theta)^5$, $R_0 = \left(\frac{n_1 - n_2}{n_1 + n_2}\right)^2$,
# where $\cos\theta$ must be the cosine **on the less dense side**: $\cos\theta_i$ entering
# glass, $\cos\theta_t$ leaving it.

# %%
def _interface_diagram():
    fig, axes = plt.subplots(1, 2, figsize=(8, 2.8))
    for ax, (n1, n2, deg, title) in zip(axes, [(1.0, 1.5, 50, "air → glass"), (1.5, 1.0, 48, "glass → air, past 41.8°: TIR")]):
        ax.axhline(0, color="0.3", lw=1.5)
        ax.fill_between([-1.3, 1.3], 0, -1.2 if n2 > n1 else 1.2, color="lightblue", alpha=0.5)
        th = np.radians(deg)
        d = np.array([np.sin(th), -np.cos(th)])
        ax.annotate("", xy=(0, 0), xytext=-d, arrowprops=dict(arrowstyle="->", lw=2))
        ax.annotate("", xy=(np.sin(th), np.cos(th)), xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="tab:red", lw=2))
        ax.plot([0, 0], [-1.1, 1.1], "k:", lw=1)
        s = n1 / n2 * np.sin(th)
        if s <= 1:
            tt = np.arcsin(s)
            ax.annotate("", xy=(np.sin(tt), -np.cos(tt)), xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="tab:green", lw=2))
            ax.text(np.sin(tt) + 0.05, -np.cos(tt), "t (refracted)", color="tab:green")
        ax.text(-d[0] - 0.05, -d[1], "d", ha="right")
        ax.text(np.sin(th) + 0.05, np.cos(th), "r (reflected)", color="tab:red")
        ax.text(0.05, 1.0, "n", fontsize=9)
        ax.text(-1.25, 0.1, f"n₁ = {n1}", fontsize=8); ax.text(-1.25, -0.2, f"n₂ = {n2}", fontsize=8)
        ax.set_title(title); ax.set_xlim(-1.3, 1.9); ax.set_ylim(-1.2, 1.2); ax.set_aspect("equal"); ax.axis("off")
    plt.show()

_interface_diagram()

# %% [markdown]
# ## Exercise 1: reflect
#
# `d` and `n` are `(..., 3)`. One line with `dot`; mind the trailing axis when you multiply
# the `(...)` dot product back onto `n`.

# %% [exercise] optics.reflect

# %%
# SELF-CHECK
reflect = check("reflect", reflect)

# %% [markdown]
# ## Exercise 2: refract
#
# Who normalises: `refract` itself (its docstring says so). A caller may pass a `d` or an `n`
# that is only close to unit length, a computed normal for instance, so normalise both first;
# `n` must face the incoming ray (`d·n ≤ 0`), and `eta` is $n_1 / n_2$.
# Return two things: the transmitted unit directions and a boolean mask `tir`. Where `tir` is
# true the transmitted direction does not exist; return the mirror direction there, so the
# array is always usable. Clamp `1 - sin²θ_t` at 0 before the square root so no NaN is made
# for the TIR rays, then pick with `np.where`. `eta` may be a number or one per ray.

# %% [exercise] optics.refract

# %%
# SELF-CHECK
refract = check("refract", refract)

# %% [markdown]
# ## Exercise 3: exact Fresnel reflectance
#
# From `cos_i`, `n1`, `n2` (numbers or arrays that broadcast): compute `sin²θ_t`, the mask of
# TIR, `cos_t` (clamped), then `r_s`, `r_p`, and `R = (r_s² + r_p²) / 2`, set to 1 under TIR.
# At grazing incidence under TIR ($\cos\theta_i = 0$, $n_1 > n_2$) `r_s` and `r_p` are 0/0:
# compute them under `np.errstate(divide="ignore", invalid="ignore")`; the TIR mask replaces them.

# %% [exercise] optics.fresnel_dielectric

# %%
# SELF-CHECK
fresnel_dielectric = check("fresnel_dielectric", fresnel_dielectric)

# %% [markdown]
# ## Exercise 4: Schlick, done right
#
# `R0 + (1 - R0) (1 - c)^5`, where `c = cos_i` when entering the denser medium
# (`n1 <= n2`) and `c = cos_t` when leaving it, and `R = 1` under TIR. The article always
# uses `cos_i`; the next section shows what that costs.

# %% [exercise] optics.schlick

# %%
# SELF-CHECK
schlick = check("schlick", schlick)

# %% [markdown]
# ## Speed against accuracy: Schlick against exact Fresnel
#
# The trusted reference is the exact formula. Before trusting it we check it against a
# different derivation of the same physics, Fresnel's angle form
# $R = \tfrac12\left[\frac{\sin^2(\theta_i-\theta_t)}{\sin^2(\theta_i+\theta_t)} +
# \frac{\tan^2(\theta_i-\theta_t)}{\tan^2(\theta_i+\theta_t)}\right]$.
# Then each approximation is measured over every angle in both directions, and timed on a
# million cosines.

# %%
theta = np.radians(np.linspace(0.05, 89.95, 1799))
cos_i = np.cos(theta)
GLASS = 1.5


def fresnel_angle_form(theta_i, n1, n2):
    theta_t = np.arcsin(n1 / n2 * np.sin(theta_i))
    return 0.5 * ((np.sin(theta_i - theta_t) / np.sin(theta_i + theta_t)) ** 2
                  + (np.tan(theta_i - theta_t) / np.tan(theta_i + theta_t)) ** 2)


below = theta < np.arcsin(1 / GLASS)
curves = {}
for label, (n1, n2) in {"air → glass": (1.0, GLASS), "glass → air": (GLASS, 1.0)}.items():
    curves[label] = dict(exact=reference_optics.fresnel_dielectric(cos_i, n1, n2),
                         schlick=schlick(cos_i, n1, n2),
                         naive=reference_optics.schlick_naive(cos_i, n1, n2),
                         yours=fresnel_dielectric(cos_i, n1, n2))
mask = {"air → glass": np.ones_like(below), "glass → air": below}

# %%
for label, (n1, n2) in {"air → glass": (1.0, GLASS), "glass → air": (GLASS, 1.0)}.items():
    c, m = curves[label], mask[label]
    print(f"{label}: exact formula and angle form agree within 1e-12:"
          f" {np.max(np.abs(c['exact'][m] - fresnel_angle_form(theta[m], n1, n2))) < 1e-12}")
    print(f"  your fresnel_dielectric agrees with the reference within 1e-9: {np.max(np.abs(c['yours'] - c['exact'])) < 1e-9}")
    for name in ("schlick", "naive"):
        err = np.abs(c[name] - c["exact"])
        print(f"  {name:8s} max |error| {err.max():.3f} at {np.degrees(theta[err.argmax()]):.0f}°,"
              f" mean {err.mean():.4f}")

# %% [output]
# air → glass: exact formula and angle form agree within 1e-12: True
#   your fresnel_dielectric agrees with the reference within 1e-9: True
#   schlick  max |error| 0.036 at 85°, mean 0.0092
#   naive    max |error| 0.036 at 85°, mean 0.0092
# glass → air: exact formula and angle form agree within 1e-12: True
#   your fresnel_dielectric agrees with the reference within 1e-9: True
#   schlick  max |error| 0.036 at 42°, mean 0.0027
#   naive    max |error| 0.959 at 42°, mean 0.4255

# %%
fig, axes = plt.subplots(1, 3, figsize=(11, 3))
for ax, label in zip(axes[:2], curves):
    c = curves[label]
    deg = np.degrees(theta)
    ax.plot(deg, c["exact"], "k", lw=2, label="exact Fresnel")
    ax.plot(deg, c["schlick"], "tab:green", label="Schlick (right cosine)")
    ax.plot(deg, c["naive"], "tab:red", ls="--", label="Schlick as in the article")
    if label == "glass → air":
        ax.axvline(np.degrees(np.arcsin(1 / GLASS)), color="0.5", ls=":")
        ax.text(43, 0.4, "critical\nangle 41.8°", fontsize=8)
    ax.set_title(f"reflectance, {label}"); ax.set_xlabel("angle of incidence (°)"); ax.set_ylim(0, 1.02)
axes[0].legend(fontsize=8)
n = 1_000_000
c_big = np.random.default_rng(0).random(n)
timings = {}      # ns per cosine: median, fastest, slowest of 7 runs
for name, fn in [("exact", reference_optics.fresnel_dielectric), ("Schlick", reference_optics.schlick),
                 ("Schlick (article)", reference_optics.schlick_naive)]:
    runs = []
    for _ in range(7):                  # one timing on a busy machine is noise
        t0 = time.perf_counter(); fn(c_big, GLASS, 1.0); runs.append((time.perf_counter() - t0) * 1e9 / n)
    timings[name] = np.median(runs), min(runs), max(runs)
angle_form_diff = np.max(np.abs(curves["glass → air"]["exact"][below] - fresnel_angle_form(theta[below], GLASS, 1.0)))
errs = {"exact": angle_form_diff,   # against the angle form: rounding only
        "Schlick": np.max(np.abs(curves["glass → air"]["schlick"] - curves["glass → air"]["exact"])),
        "Schlick (article)": np.max(np.abs(curves["glass → air"]["naive"] - curves["glass → air"]["exact"]))}
ax = axes[2]
for name, (med, lo, hi) in timings.items():
    ax.errorbar(med, errs[name], xerr=[[med - lo], [hi - med]], fmt="o", ms=7, capsize=3)
    ax.annotate(name, (med, errs[name]), xytext=(5, 5), textcoords="offset points", fontsize=8)
ax.set_yscale("log"); ax.set_xlabel("ns per cosine (1e6 at once; median of 7)"); ax.set_ylabel("max error, glass → air")
ax.set_title("speed against accuracy"); ax.margins(x=0.5, y=0.3)
plt.tight_layout(); plt.show()
print(f"Schlick (right cosine) takes {timings['Schlick'][0] / timings['exact'][0]:.0%} of exact Fresnel's time"
      f" here (medians), the article's Schlick {timings['Schlick (article)'][0] / timings['exact'][0]:.0%}")

# %% [markdown]
# From outside (the first printed block), Schlick's mean error is under 0.01 and its worst
# is near grazing incidence: the article's "within 1% for most angles" holds there. Done right
# it is as good from inside (second block). The right panel and the line under it show what it
# saves on this machine: less than the short polynomial suggests, because leaving glass it needs
# `cos_t` too, the same few array operations as the exact formula. The article's version, fed the incident cosine from inside
# glass, is wrong by almost the whole range (the last printed line): it has no idea that a
# critical angle exists.
#
# ## Where it breaks: total internal reflection
#
# Shoot rays from inside a glass block at the surface, at every angle. Up to the critical
# angle part of the light leaves; at and past it, `refract` reports TIR and all of it is
# reflected. The article's Schlick instead reports that most of the light leaves, along a
# direction that does not exist (its `refract` returns `null` there, so that light simply
# vanishes from the image). The table samples a few angles; the chart after it follows the
# light over all of them.

# %%
n_in = np.array([0.0, 0.0, -1.0])   # the surface z = 0, air above; the normal faces the ray, into the glass
crit = np.degrees(np.arcsin(1 / GLASS))
for deg in [0.0, 30.0, 41.5, 41.8, 41.9, 60.0, 89.0]:
    th = np.radians(deg)
    d = np.array([np.sin(th), 0.0, np.cos(th)])   # inside the glass, going up toward the surface
    t_dir, tir = refract(d, n_in, GLASS / 1.0)
    ci = -dot(d, n_in)
    out = "TIR" if bool(tir) else f"leaves at {np.degrees(np.arccos(np.clip(t_dir[2], -1, 1))):5.1f}°"
    print(f"{deg:6.2f}°: {out:18s} Fresnel R = {float(fresnel_dielectric(ci, GLASS, 1.0)):.3f}"
          f"   article Schlick R = {float(reference_optics.schlick_naive(ci, GLASS, 1.0)):.3f}")

# %% [output]
#   0.00°: leaves at   0.0°   Fresnel R = 0.040   article Schlick R = 0.040
#  30.00°: leaves at  48.6°   Fresnel R = 0.055   article Schlick R = 0.040
#  41.50°: leaves at  83.7°   Fresnel R = 0.542   article Schlick R = 0.041
#  41.80°: leaves at  88.9°   Fresnel R = 0.891   article Schlick R = 0.041
#  41.90°: TIR                Fresnel R = 1.000   article Schlick R = 0.041
#  60.00°: TIR                Fresnel R = 1.000   article Schlick R = 0.070
#  89.00°: TIR                Fresnel R = 1.000   article Schlick R = 0.919

# %%
# Light a path keeps at a glass → air surface: reflected share R plus, unless refract reports
# TIR, the transmitted share 1 - R. The article's refract gives nothing under TIR.
deg_all = np.linspace(0.0, 89.9, 900)
d_all = np.stack([np.sin(np.radians(deg_all)), np.zeros_like(deg_all), np.cos(np.radians(deg_all))], -1)
_, tir_all = refract(d_all, n_in, GLASS / 1.0)
cos_all = -dot(d_all, n_in)
fig, ax = plt.subplots(figsize=(6, 2.8))
for name, R_all, style in [("exact Fresnel", fresnel_dielectric(cos_all, GLASS, 1.0), "k-"),
                           ("Schlick, right cosine", schlick(cos_all, GLASS, 1.0), "g--"),
                           ("Schlick as in the article", reference_optics.schlick_naive(cos_all, GLASS, 1.0), "r-")]:
    ax.plot(deg_all, R_all + np.where(tir_all, 0.0, 1.0 - R_all), style, label=name)
ax.axvline(crit, color="0.5", ls=":")
ax.set(xlabel="angle of incidence inside the glass (°)", ylabel="light kept (R + T)", ylim=(0, 1.05),
       title="glass → air: where the article's light goes missing")
ax.legend(fontsize=8, loc="lower left")
plt.tight_layout(); plt.show()

# %% [markdown]
# Below the critical angle every model keeps all the light, split between the two rays. Past
# it the right models send it all into the reflected ray; the article's keeps only its Schlick
# value and loses the rest, which shows up as glass that is too dark where rays inside it
# meet the surface at a grazing angle. The fix is the pair you wrote: `refract` reports TIR,
# and `schlick` (or `fresnel_dielectric`) returns 1 there.
#
# ## Recursion: how deep is deep enough?
#
# Whitted tracing spawns a reflected ray at every mirror and a reflected plus a refracted ray
# at every glass surface, each weighted by its share of the light. The library's renderer
# (`solutions.render`) does that, with the reference versions of your four functions. The scene
# is `assets/scenes/glass.json`: a glass ball in front of three coloured spheres and a mirror.
#
# `max_depth` counts the rays along a path as the article's `MAX_DEPTH` does: 1 is the camera
# ray alone (mirrors and glass show the sky), 2 allows one bounce, and so on. We render at
# depths 1 to 8 against a reference at depth 16, and count the rays each traces: the work,
# the same on any machine.

# %%
glass_scene = load_scene(str(ROOT / "assets/scenes/glass.json"))


def render_at(scene, width=200, height=150, cutoff=True, **settings):
    s = replace(scene, settings=replace(scene.settings, **settings))
    t0 = time.perf_counter()
    image, stats = render(s, width, height, cutoff=cutoff)
    return image, stats, time.perf_counter() - t0


deep, deep_stats, _ = render_at(glass_scene, max_depth=16)
deep8 = to_uint8(deep)
depth_rows = []
for depth in range(1, 9):
    img, stats, sec = render_at(glass_scene, max_depth=depth)
    cmp = compare_images(to_uint8(img), deep8, 1)
    depth_rows.append((depth, sec, 1 - cmp["fraction_ok"], cmp["mean_abs"], stats.secondary_rays))

# %%
print("depth  pixels off by >1   mean |diff| (8-bit)   secondary rays")
for depth, sec, off, mad, rays in depth_rows:
    print(f"{depth:5d}  {off:17.1%}   {mad:19.2f}   {rays:14d}")

# %% [output]
# depth  pixels off by >1   mean |diff| (8-bit)   secondary rays
#     1              15.6%                  5.73                0
#     2               8.6%                  3.58             9434
#     3               4.6%                  0.20            16370
#     4               0.9%                  0.03            22611
#     5               0.5%                  0.02            25923
#     6               0.1%                  0.00            26904
#     7               0.1%                  0.00            27417
#     8               0.0%                  0.00            27726

# %%
fig, axes = plt.subplots(1, 3, figsize=(12, 3))
ax = axes[0]
for depth, sec, off, mad, rays in depth_rows:
    work = 200 * 150 + rays                        # camera rays plus secondary rays
    ax.scatter(work, max(off, 1e-4), color="tab:blue")
    ax.annotate(str(depth), (work, max(off, 1e-4)), xytext=(4, 3), textcoords="offset points")
ax.set_yscale("log"); ax.set_xlabel("rays traced, camera + secondary (200×150; labels: depth)")
ax.set_ylabel("pixels off by > 1 vs depth 16")
ax.set_title("recursion depth: cost against error")
axes[1].imshow(to_uint8(render_at(glass_scene, max_depth=1)[0])); axes[1].axis("off"); axes[1].set_title("depth 1")
axes[2].imshow(deep8); axes[2].axis("off"); axes[2].set_title("depth 16")
plt.tight_layout(); plt.show()

# %% [markdown]
# And the same trade at the level of the image: the glass scene with exact Fresnel against
# Schlick (the right form). Rays from the camera meet the glass from outside, where Schlick is
# good; the rays inside the ball are where the cosine choice matters.

# %%
img_exact, _, sec_exact = render_at(glass_scene, max_depth=8, fresnel="exact")
img_schlick, _, sec_schlick = render_at(glass_scene, max_depth=8, fresnel="schlick")
cmp = compare_images(to_uint8(img_schlick), to_uint8(img_exact), 1)
print(f"Schlick against exact Fresnel, glass scene: {1 - cmp['fraction_ok']:.2%} of pixels off by more than 1,"
      f" max difference {cmp['max_diff']} (8-bit)")

# %% [output]
# Schlick against exact Fresnel, glass scene: 2.07% of pixels off by more than 1, max difference 5 (8-bit)

# %% [markdown]
# ## Model no more than the scene needs: stop a path once it cannot matter
#
# A path's *weight* is the product of the reflectances along it: after three bounces off a
# 0.3 mirror it is 0.027. No path can be brighter than its weight times the brightest colour
# in the scene, so once that bound is below half an 8-bit step (the renderer keeps a budget of
# `0.5/255` per pixel for all the paths it drops), nothing the path could find can change the
# pixel, and the renderer stops it. How many rays does that save, and does the image change?

# %%
cut_img, cut_stats, cut_sec = render_at(glass_scene, max_depth=16)
full_img, full_stats, full_sec = render_at(glass_scene, max_depth=16, cutoff=False)
print(f"secondary rays: {cut_stats.secondary_rays} with the cut, {full_stats.secondary_rays} without"
      f" ({1 - cut_stats.secondary_rays / full_stats.secondary_rays:.0%} saved); paths cut: {cut_stats.paths_cut_by_weight}")
cmp = compare_images(to_uint8(cut_img), to_uint8(full_img), 0)
print(f"8-bit pixels that differ: {round((1 - cmp['fraction_ok']) * cut_img.shape[0] * cut_img.shape[1])}, max difference {cmp['max_diff']}")

# %% [output]
# secondary rays: 28517 with the cut, 106956 without (73% saved); paths cut: 4024
# 8-bit pixels that differ: 477, max difference 1

# %% [markdown]
# The pixels that differ are off by one level: values that sat within a hair of a rounding
# boundary, nudged across it by light the cut dropped (at most half a level per pixel in
# total, by construction). Three quarters of the secondary rays were not worth tracing.

# %%
print(f"time of that one render on this machine: {cut_sec * 1e3:.0f} ms with the cut, {full_sec * 1e3:.0f} ms without")

# %% [markdown]
# ## Live preview
#
# Orbit the camera; change the glass ball's index of refraction, the mirror's reflectivity,
# and the recursion depth. The picture is 320×240, one ray per pixel (lower if a frame takes
# longer than the budget, and then the line under it says so); the cell measures what a move
# of the IOR and of the orbit slider costs.

# %%
import ipywidgets as widgets
from solutions.widgets import live_preview

GLASS_M = glass_scene.material_names.index("glass")
MIRROR_M = glass_scene.material_names.index("mirror")


TARGET = np.array([0.0, 0.6, -1.0])     # where the scene's camera looks


def orbit_camera(deg):
    """The scene's camera moved by `deg` around the vertical axis through TARGET."""
    a = np.radians(deg)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return look_at((glass_scene.camera.position - TARGET) @ rot.T + TARGET, TARGET, vfov_deg=50)


def preview(orbit=0.0, reflectivity=0.85, ior=1.5, depth=6, width=320, height=240):
    mats = list(glass_scene.materials)
    mats[MIRROR_M] = replace(mats[MIRROR_M], reflectivity=reflectivity)
    mats[GLASS_M] = replace(mats[GLASS_M], ior=ior)
    s = replace(glass_scene, camera=orbit_camera(orbit), materials=mats,
                settings=replace(glass_scene.settings, max_depth=int(depth)))
    return render(s, width, height)[0]


controls = dict(
    orbit=widgets.FloatSlider(value=0, min=-60, max=60, step=5, description="orbit °"),
    reflectivity=widgets.FloatSlider(value=0.85, min=0, max=1, step=0.05, description="mirror refl."),
    ior=widgets.FloatSlider(value=1.5, min=1.0, max=2.5, step=0.05, description="glass IOR"),
    depth=widgets.IntSlider(value=6, min=1, max=10, description="max depth"),
)
view = live_preview(preview, controls)
ms_ior = view.measure("ior", [1.4, 1.3, 1.6, 1.7, 1.2, 1.5])
ms_orbit = view.measure("orbit", [10, 20, 30, -10, -20, 0])
print("per slider move, in the kernel (render + PNG; target 100 ms to the screen):")
print(f"  glass IOR {view.report(ms_ior)}")
print(f"  orbit     {view.report(ms_orbit)}")
view

# %% [markdown]
# ## Closing render: the article's scene against the article's own program
#
# `assets/reference/article_400x300.png` was made by running the article's JavaScript (its
# section 8, with the one-word fix that makes its shadows land) under Node. It is an
# independent oracle: a different language, written by someone else, one pixel at a time.
# `assets/scenes/article.json` is the same scene; with `"shading": "article"` and
# `"offset": "fixed"` the library reproduces the article's formulas, including its quirks
# (the mirror mixes `(1 - reflectivity)` of the local colour, the specular term ignores whether
# the light is behind the surface).

# %%
article = load_scene(str(ROOT / "assets/scenes/article.json"))
article_image, article_stats = render(article)
result = check_image(article_image, "article_400x300.png", tolerance=1)

# %%
oracle = load_png(str(ROOT / "assets/reference/article_400x300.png"))
cmp = compare_images(to_uint8(article_image), oracle, 1)
print(f"pixels within 1 of the article's JavaScript: {cmp['fraction_ok']:.2%}, max diff {cmp['max_diff']}")
print(f"rays: {article_stats.primary_rays} primary, {article_stats.shadow_rays} shadow, {article_stats.secondary_rays} secondary")

# %% [output]
# pixels within 1 of the article's JavaScript: 100.00%, max diff 0
# rays: 120000 primary, 116796 shadow, 3749 secondary

# %% [markdown]
# ## What you have now
#
# - `reflect`, `refract` (with a TIR mask), `fresnel_dielectric` and `schlick`: the optics of
#   Whitted ray tracing, checked against an independent derivation.
# - A measured answer to "how deep": the error against depth, and a weight cut that stops
#   paths the image cannot show.
# - The article's image, reproduced from its scene file.
#
# Chapter 06 makes the scene big: meshes of a hundred thousand triangles, and a tree that
# finds the right one in a few dozen tests.
