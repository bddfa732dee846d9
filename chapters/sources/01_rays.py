# Chapter 01 source: built into chapters/01_rays/01_rays.ipynb by `python -m tools.notebooks build`.
# %% [markdown]
# # 01 · Rays: from a pixel to a direction
#
# **What you will build.** The first stage of every ray tracer: for each pixel of the image,
# the ray that leaves the camera through it. Then several rays per pixel, placed by a
# *sampling pattern*, so that edges come out smooth instead of jagged.
#
# **What you will learn.**
# - How a pinhole camera maps pixel $(x, y)$ to a direction, as array code: one call makes the
#   rays of a whole image.
# - Why one ray per pixel aliases (jagged edges, shimmering stripes), and what grid, jittered
#   and random samples buy you, measured against an exact answer.
# - How many samples an 8-bit image actually needs, and how to spend them only where the
#   picture changes.
#
# **What you need.** numpy arrays and broadcasting, and vectors (dot and cross products).
#
# **Where it comes from.** The course follows the article *Ray Tracing from Scratch —
# intersections, shading and BVH* (a tutorial that builds a ray tracer in plain JavaScript):
# its scope, its formulas and its example scene. When a later chapter says "the article", it
# means this one; the article's own program rendered the reference image of chapter 05.
#
# | you write | in `solutions` |
# |---|---|
# | `pixel_samples`, `primary_rays` | `camera` |

# %% [howto]

# %% [setup]
import time
from pathlib import Path

import matplotlib.pyplot as plt
import ipywidgets as W
from IPython.display import display

import solutions
from solutions.camera import from_basis, look_at
from solutions.image import to_uint8
from solutions.widgets import live_preview
from autograder.selfcheck import check, check_image

ROOT = Path(solutions.__file__).resolve().parent.parent
plt.rcParams.update({"figure.dpi": 72, "font.size": 9})

# %% [markdown]
# ## The maths in short
#
# A ray is a half-line $P(t) = o + t\,d$, $t > 0$: an origin $o$ and a direction $d$.
# A pinhole camera sits at $o$ and has a frame of three vectors: *forward* $f$, *right* $r$ and
# *up* $u$. In front of it, at distance 1 along $f$, is the screen. With a vertical field of
# view $\varphi$ the screen reaches $\pm\tan(\varphi/2)$ up and down and
# $\pm\tan(\varphi/2)\cdot\text{aspect}$ left and right (aspect = width / height).
#
# Pixel coordinates run $x \in [0, W)$ to the right and $y \in [0, H)$ *down*; the centre of the
# top-left pixel is $(0.5, 0.5)$. A point $(x, y)$ of the image maps to the screen point
#
# $$ s_x = \Big(\frac{2x}{W} - 1\Big)\tan\frac{\varphi}{2}\,\text{aspect}, \qquad
#    s_y = \Big(1 - \frac{2y}{H}\Big)\tan\frac{\varphi}{2} $$
#
# (the $1 - \dots$ flips $y$: image rows go down, "up" goes up), and the ray direction is
#
# $$ d = \operatorname{normalize}(s_x\, r + s_y\, u + f). $$
#
# One ray through each pixel centre samples the picture at one point per pixel. A pixel,
# though, shows the *average* of everything inside its square. Shooting `spp` rays (samples per
# pixel) at different points of the square and averaging estimates that average; *where* in the
# square they go is the sampling pattern:
#
# - **grid**: an $n \times n$ sub-grid (`spp` $= n^2$);
# - **jittered**: one random point inside each cell of that sub-grid. This is *stratified*
#   sampling: the square is cut into strata (the cells) and each gets exactly one sample, so
#   the samples cannot clump the way purely random ones do;
# - **random**: `spp` points anywhere in the square.
#
# Sampling a picture too sparsely for its detail is *aliasing*: detail finer than the samples
# shows up as a false, coarser pattern (jagged edges, stripes), the way a spinning wheel seems
# to turn backwards on film.

# %%
fig, (ax, *pat) = plt.subplots(1, 4, figsize=(12, 3.2), gridspec_kw={"width_ratios": [1.6, 1, 1, 1]})
# side view: camera at the origin looking along +f, screen at distance 1
half = np.tan(np.radians(60) / 2)
ax.plot([0, 1, 1, 0], [0, half, -half, 0], color="0.6")
ax.plot([1, 1], [-half, half], color="k", lw=3)
H_side = 6
for j in range(H_side):
    sy = (1 - 2 * (j + 0.5) / H_side) * half
    ax.annotate("", (1.6, 1.6 * sy), (0, 0), arrowprops=dict(arrowstyle="->", color="C0", lw=0.8))
    ax.plot(1, sy, "o", color="C0", ms=3)
ax.annotate("screen at distance 1", (1.04, -half * 1.02), fontsize=8)
ax.annotate("", (1.1, half), (1.1, 0), arrowprops=dict(arrowstyle="<->", color="C3", lw=1.2))
ax.annotate(r"$\tan(\varphi/2)$", (1.13, half * 0.42), fontsize=9, color="C3",
            bbox=dict(fc="white", ec="none", pad=0.5))
ax.annotate(r"$\varphi/2$", (0.2, 0.04), fontsize=9)
ax.set(title="side view: one ray per pixel row", xlabel="along forward", ylabel="along up",
       xlim=(-0.1, 1.7), aspect="equal")
from solutions.camera import pixel_samples as ref_pixel_samples
for a, pattern in zip(pat, ("grid", "jittered", "random")):
    xy = ref_pixel_samples(2, 2, spp=16, pattern=pattern, seed=1)
    a.scatter(xy[:, 0], xy[:, 1], s=8, color="C1")
    for g in np.arange(0, 2.01, 0.25):
        a.axhline(g, color="0.9", lw=0.5, zorder=0)
        a.axvline(g, color="0.9", lw=0.5, zorder=0)
    for g in (0, 1, 2):
        a.axhline(g, color="k", lw=1)
        a.axvline(g, color="k", lw=1)
    a.set(title=f"{pattern}, 16 spp (2 x 2 pixels)", xlim=(0, 2), ylim=(2, 0), aspect="equal",
          xticks=[0, 1, 2], yticks=[0, 1, 2])
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Exercise 1: where the samples go
#
# Write `pixel_samples(width, height, spp, pattern, seed)`: the `(x, y)` positions, in pixel
# units, of every sample of every pixel, as one float64 array of shape `(H * W * spp, 2)`:
# pixel by pixel, row by row (x fastest), and the `spp` samples of a pixel one after another.
# With `spp=1` and `"grid"` you get the pixel centres `(x + 0.5, y + 0.5)`.
#
# Hints: `np.mgrid[0:H, 0:W]` gives the integer corner of every pixel; the sub-grid offsets
# of an $n \times n$ grid are $(i + 0.5) / n$ for $i = 0 \dots n-1$; for jittered replace the
# $0.5$ by a uniform random number in $[0, 1)$; for random draw the whole offset uniformly.
# Build the offsets as an `(H, W, spp, 2)` array and add the corners with broadcasting.
# Use `np.random.default_rng(seed)` so the same call gives the same samples.
#
# Check your arguments: for an unknown `pattern`, or a `spp` that is not a square number with
# `"grid"`/`"jittered"`, raise `ValueError` with a message that starts with the argument's name
# (`"pattern: ..."`, `"spp: ..."`); the self-check tries both.

# %% [exercise] camera.pixel_samples

# %%
# SELF-CHECK
pixel_samples = check("pixel_samples", pixel_samples)

# %% [markdown]
# ## Exercise 2: from samples to rays
#
# Write `primary_rays(camera, width, height, spp, pattern, seed, dtype)`: apply the mapping
# above to every sample (use your `pixel_samples`), normalise, and cast to `dtype`. Return
# `(origins, directions)`, both `(H * W * spp, 3)`. Every ray starts at the camera position
# (`np.broadcast_to` makes that array without copying). The camera's fields are `position`,
# `forward`, `right`, `up`, `tan_half_fov` and `aspect` (`None` means width / height). No
# Python loop over pixels: `sx[:, None] * camera.right + ...` builds all directions at once.

# %% [exercise] camera.primary_rays

# %%
# SELF-CHECK
primary_rays = check("primary_rays", primary_rays)

# %% [markdown]
# ## A first picture: a checkered floor under a sky
#
# Nothing to intersect yet except a plane, which is one division: the floor $y = -1$ is hit at
# $t = (-1 - o_y) / d_y$ by every ray going down ($d_y < 0$). Each hit point gets the colour of
# its checker square; rays going up see a sky that brightens toward the horizon. The camera is
# the article's: at $(0, 1, 1)$, looking along $(0, -0.1, -1)$ with a 90° field of view.
#
# Two ways to make a camera: `from_basis(position, forward, right, up, tan_half_fov)` takes the
# three frame vectors as given (the article writes its camera this way, with a forward that is
# not exactly perpendicular to up, so we keep its numbers to match its image), while
# `look_at(position, target, vfov_deg=...)` computes a perpendicular frame from a point to
# look at, which is handier for orbiting.

# %%
LIGHT, DARK = np.array([0.85, 0.85, 0.8]), np.array([0.15, 0.2, 0.3])


def shade_floor(origins, directions, square=1.0):
    """Colour (N, 3) of rays against the floor y = -1 (checker of side `square`) and the sky."""
    dy = directions[:, 1]
    down = dy < 0
    t = np.where(down, (-1.0 - origins[:, 1]) / np.where(down, dy, -1.0), 0.0)
    hit = origins + t[:, None] * directions
    odd = (np.floor(hit[:, 0] / square) + np.floor(hit[:, 2] / square)) % 2 == 1
    floor = np.where(odd[:, None], DARK, LIGHT)
    sky = np.array([0.45, 0.6, 0.9]) + (1 - np.clip(dy, 0, 1))[:, None] * np.array([0.35, 0.3, 0.1])
    return np.where(down[:, None], floor, np.minimum(sky, 1.0))


def render_floor(camera, width, height, spp=1, pattern="grid", square=1.0, seed=0, dtype=np.float64):
    """Average of `spp` samples per pixel: a float image (H, W, 3)."""
    o, d = primary_rays(camera, width, height, spp, pattern, seed, dtype)
    return shade_floor(o, d, square).reshape(height, width, spp, 3).mean(axis=2)


ARTICLE_CAMERA = from_basis((0, 1, 1), (0, -0.1, -1), (1, 0, 0), (0, 1, 0), tan_half_fov=1.0)
fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
for a, spp in zip(axs, (1, 16)):
    a.imshow(render_floor(ARTICLE_CAMERA, 320, 240, spp, "jittered"))
    a.set(title=f"{spp} ray{'s' if spp > 1 else ''} per pixel", xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %% [markdown]
# Far away, a single pixel covers many checker squares. One ray per pixel picks one of them
# at random-looking places: the far floor turns into *moiré* stripes (broad false bands, from
# two regular patterns beating against each other: the pixels and the checkers) and noise. With 16 jittered
# samples the pixel shows the average, a calm grey. That is aliasing, and the cure is to
# sample each pixel more than once.
#
# ## Live: move the camera
#
# The preview renders 320 × 240 on every slider move, in float32 (enough for directions, see
# chapter 02), at 1 sample per pixel. Its budget is 100 ms from the slider to the new picture;
# if a frame takes longer, the next ones are rendered at a lower resolution and the line under
# the picture says so. Orbit around the origin, raise the camera, widen the lens, change the
# samples per pixel and the pattern, and watch the far floor and the render time.

# %%
def preview_floor(width, height, orbit, height_m, fov, spp, pattern, square):
    a = np.radians(orbit)
    cam = look_at((6 * np.sin(a), height_m, 6 * np.cos(a)), (0, -1, 0), vfov_deg=fov)
    return render_floor(cam, width, height, spp, pattern, square, dtype=np.float32)


controls = {
    "orbit": W.FloatSlider(value=0, min=-180, max=180, step=5, description="orbit °"),
    "height_m": W.FloatSlider(value=1.0, min=-0.5, max=6.0, step=0.25, description="height"),
    "fov": W.FloatSlider(value=60, min=10, max=120, step=5, description="fov °"),
    "spp": W.Dropdown(options=[1, 4], value=1, description="spp"),
    "pattern": W.Dropdown(options=["grid", "jittered", "random"], value="jittered", description="pattern"),
    "square": W.FloatSlider(value=1.0, min=0.25, max=3.0, step=0.25, description="checker"),
}
preview = live_preview(preview_floor, controls)
display(preview)

# %%
# What one slider move costs in the kernel: the re-render plus the PNG for the browser.
for spp in (1, 4):
    controls["spp"].value = spp
    ms = preview.measure("orbit", [10, 20, 30, 40, 50, 60, 70])
    print(f"{spp} spp: {preview.report(ms)}")
controls["spp"].value = 1
controls["orbit"].value = 0

# %% [markdown]
# ## Speed against accuracy: how many samples, which pattern?
#
# To measure error we need the exact answer. A straight edge has one: if a pixel is cut by a
# line, its exact value is the *area* of the part of the pixel on one side of it. Put a slanted
# edge on the plane $z = -1$ right in front of a camera looking down $-z$: every ray hits that
# plane at its screen point $(s_x, s_y)$, and the edge $s_x\cos\theta + s_y\sin\theta < c$ is,
# in pixel coordinates, a line $a x + b y < c'$. The exact value of a pixel is the area of the
# part of its unit square below that line. That area has a closed form: as the line sweeps
# across the square it cuts off first a small triangle (area growing with the square of the
# distance swept), then a band of constant width (growing linearly), then all but a triangle.
# `edge_exact` writes those three pieces out (in probability terms it is the distribution
# function of $|a|U + |b|V$ for independent uniform $U, V$ in $[0, 1)$), so the exact image
# costs nothing. The next cell checks the closed form against a brute-force count, 1024 grid
# samples per pixel straight in pixel space: the differences must be no larger than that
# count's own resolution, and the cell asserts it.

# %%
EDGE_W, EDGE_H, EDGE_C = 64, 48, 0.05
EDGE_CAMERA = look_at((0, 0, 0), (0, 0, -1), vfov_deg=60)


def edge_image(camera, width, height, spp, pattern, theta, seed=0):
    """Fraction of each pixel's samples whose ray lands on the bright side of the edge."""
    o, d = primary_rays(camera, width, height, spp, pattern, seed)
    sx, sy = d[:, 0] / -d[:, 2], d[:, 1] / -d[:, 2]          # hit point on the plane z = -1
    inside = sx * np.cos(theta) + sy * np.sin(theta) < EDGE_C
    return inside.reshape(height, width, spp).mean(axis=2)


def edge_in_pixels(camera, width, height, theta):
    """The edge as a x + b y < c in pixel coordinates."""
    kx, ky = camera.tan_half_fov * width / height, camera.tan_half_fov
    a, b = 2 * kx * np.cos(theta) / width, -2 * ky * np.sin(theta) / height
    return a, b, EDGE_C + kx * np.cos(theta) - ky * np.sin(theta)


def edge_exact(camera, width, height, theta):
    """Exact area of every pixel on the bright side (closed form)."""
    a, b, c = edge_in_pixels(camera, width, height, theta)
    ys, xs = np.mgrid[0:height, 0:width]
    s = c - a * xs - b * ys - min(a, 0) - min(b, 0)        # shift so that |a|U + |b|V >= 0
    lo, hi = sorted((abs(a), abs(b)))
    s = np.clip(s, 0, lo + hi)
    return np.where(s < lo, s**2 / (2 * lo * hi),
                    np.where(s < hi, (s - lo / 2) / hi, 1 - (lo + hi - s) ** 2 / (2 * lo * hi)))


EDGES = {"slanted 20°": np.radians(20), "nearly vertical 3°": np.radians(3)}
exact = {name: edge_exact(EDGE_CAMERA, EDGE_W, EDGE_H, th) for name, th in EDGES.items()}
# independent check of the closed form: 1024 grid samples per pixel, straight in pixel space
for name, th in EDGES.items():
    a, b, c = edge_in_pixels(EDGE_CAMERA, EDGE_W, EDGE_H, th)
    xy = pixel_samples(EDGE_W, EDGE_H, 1024, "grid")
    dense = (a * xy[:, 0] + b * xy[:, 1] < c).reshape(EDGE_H, EDGE_W, 1024).mean(axis=2)
    ep = (exact[name] > 0) & (exact[name] < 1)
    worst = np.abs(dense - exact[name]).max()
    print(f"{name}: {ep.sum()} edge pixels; 1024-spp count vs closed form: max |diff| {worst:.4f}")
    assert worst < 2 / 32, "the closed form disagrees with the count by more than the count's resolution"

# %%
SPPS = [1, 4, 16, 64, 256]
PATTERNS = ("grid", "jittered", "random")
results = {}        # (edge, pattern, spp) -> (rays traced, RMS error, worst pixel in 8-bit levels)
for name, th in EDGES.items():
    ep = (exact[name] > 0) & (exact[name] < 1)
    for pattern in PATTERNS:
        for spp in SPPS:
            img = edge_image(EDGE_CAMERA, EDGE_W, EDGE_H, spp, pattern, th)
            err = img[ep] - exact[name][ep]
            results[name, pattern, spp] = (EDGE_W * EDGE_H * spp, np.sqrt(np.mean(err**2)), np.abs(err).max() * 255)

# Time: the median of 7 runs per point, with the spread (fastest to slowest) as a bar.
timing = {}
for pattern in PATTERNS:
    for spp in SPPS:
        runs = []
        for _ in range(7):
            t0 = time.perf_counter()
            edge_image(EDGE_CAMERA, EDGE_W, EDGE_H, spp, pattern, EDGES["slanted 20°"])
            runs.append((time.perf_counter() - t0) * 1e3)
        timing[pattern, spp] = np.median(runs), min(runs), max(runs)

fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
for a, name in zip(axs, EDGES):
    for pattern, m in zip(PATTERNS, "os^"):
        rays, rms, _ = np.array([results[name, pattern, s] for s in SPPS]).T
        a.loglog(rays, rms, m + "-", label=pattern)
    a.set(xlabel=f"rays traced for {EDGE_W}x{EDGE_H} pixels (1 to 256 per pixel)", title=f"edge {name}")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
axs[0].set_ylabel("RMS error on edge pixels")
for pattern, m in zip(PATTERNS, "os^"):
    med, lo, hi = np.array([timing[pattern, s] for s in SPPS]).T
    rays = np.array(SPPS) * EDGE_W * EDGE_H
    axs[2].errorbar(rays, med, yerr=[med - lo, hi - med], fmt=m + "-", capsize=3, label=pattern)
axs[2].set(xscale="log", yscale="log", xlabel="rays traced", ylabel="ms (median of 7, bar: fastest-slowest)",
           title="what the rays cost")
axs[2].legend()
axs[2].grid(True, which="both", alpha=0.3)
plt.tight_layout()
plt.show()

# %%
# worst edge pixel, in 8-bit levels, by samples per pixel
print("edge        pattern   " + "".join(f"{s:>6d}" for s in SPPS))
for name in EDGES:
    for pattern in ("grid", "jittered", "random"):
        worst = "".join(f"{results[name, pattern, s][2]:6.0f}" for s in SPPS)
        print(f"{name.split()[-1]:>10s}  {pattern:8s}  {worst}")
# %% [output]
# edge        pattern        1     4    16    64   256
#        20°  grid         125    40    12     4     1
#        20°  jittered     217    72    34    13     5
#        20°  random       217   131    59    33    19
#         3°  grid         122    60    26    10     2
#         3°  jittered     242    93    29    10     4
#         3°  random       242   137    53    31    17

# %% tags=["nbval-check-output"]
# The claims below, checked on the numbers of the charts (RMS error by rays traced).
rms = {k: v[1] for k, v in results.items()}
worse = all(rms[e, "random", s] >= max(rms[e, "grid", s], rms[e, "jittered", s]) for e in EDGES for s in SPPS[1:])
print("random has the largest RMS error at every budget above 1 spp, on both edges:", worse)
slope = {p: np.polyfit(np.log(SPPS[1:]), np.log([rms["slanted 20°", p, s] for s in SPPS[1:]]), 1)[0] for p in PATTERNS}
print("error ~ spp^k on the 20° edge, k =", ", ".join(f"{p} {slope[p]:.1f}" for p in PATTERNS))
print("grid beats jittered on the 20° edge at every budget above 1 spp:",
      all(rms["slanted 20°", "grid", s] < rms["slanted 20°", "jittered", s] for s in SPPS[1:]))
assert all(timing[p, 256][0] > timing[p, 1][0] for p in PATTERNS), "time should grow with the rays"

# %% [output]
# random has the largest RMS error at every budget above 1 spp, on both edges: True
# error ~ spp^k on the 20° edge, k = grid -0.9, jittered -0.7, random -0.5
# grid beats jittered on the 20° edge at every budget above 1 spp: True

# %% [markdown]
# What the measurements say (each point to the right traces four times as many rays; the right
# chart shows that time follows the rays, median of 7 runs with their spread, so the same
# charts hold on a faster or a busier machine, only the milliseconds change):
# - **random** is the worst at every budget above one sample (checked above): its error falls
#   only about as $\text{spp}^{-1/2}$ (the printed $k$ near $-0.5$), because random points
#   clump and leave gaps.
# - For a single straight edge the **grid** wins: a regular lattice measures the area under a
#   line very well. Its worst pixel (the table) still needs the largest budget to get within a
#   couple of 8-bit levels, and for the nearly vertical edge its RMS error is no better than
#   jittered's over most of the range (an $n\times n$ grid can only count $n + 1$ columns
#   crossing the edge: banding).
# - **jittered** costs the same as grid (the time is the rays, not the pattern: the right
#   chart) and its error falls faster than random's (a steeper $k$). Its errors are noise, not
#   structure; the next section shows why that matters.
#
# ## Where it breaks: a regular grid meets a regular scene
#
# The checker floor far away is periodic, and so is a grid of samples. Their beat is a
# *moiré*: large, smooth stripes that are not in the scene at all, and more grid samples only
# move them further off. Jittering turns the stripes into fine noise, which is what the eye
# forgives and what more samples average away. Below, the far floor at 4 spp, grid against
# jittered, next to a 64-spp reference (192 × 144 pixels). Two numbers per image, over the far floor: the RMS
# error per pixel, and the RMS error left after averaging 4 × 4 blocks of pixels, which is
# roughly what the eye does from a distance: noise averages away, stripes do not.

# %%
FAR_CAMERA = look_at((0, 0.2, 0), (0, -0.5, -20), vfov_deg=40)
FW, FH = 192, 144
ref_far = render_floor(FAR_CAMERA, FW, FH, 64, "jittered", seed=7)
band = slice(88, FH)                                # rows showing the floor far away


def blocks(img):
    """Mean of every 4 x 4 block of pixels."""
    h, w = img.shape[0] // 4 * 4, img.shape[1] // 4 * 4
    return img[:h, :w].reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3))


fig, axs = plt.subplots(1, 3, figsize=(13, 3.6))
far_err = {}
for a, pattern in zip(axs, ("grid", "jittered", None)):
    img = ref_far if pattern is None else render_floor(FAR_CAMERA, FW, FH, 4, pattern)
    a.imshow(img, interpolation="nearest")
    if pattern is None:
        a.set(title="64 spp jittered (reference)", xticks=[], yticks=[])
        continue
    err = img[band] - ref_far[band]
    far_err[pattern] = np.sqrt(np.mean(err**2)), np.sqrt(np.mean(blocks(err) ** 2))
    a.set(title=f"4 spp {pattern}: RMS {far_err[pattern][0]:.3f}, after 4x4 blur {far_err[pattern][1]:.3f}",
          xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %% tags=["nbval-check-output"]
(g_px, g_blur), (j_px, j_blur) = far_err["grid"], far_err["jittered"]
print(f"per pixel: grid {g_px:.3f}, jittered {j_px:.3f}; after the 4 x 4 blur: grid {g_blur:.3f},"
      f" jittered {j_blur:.3f} ({g_blur / j_blur:.1f} times less)")
assert j_blur < g_blur, "the blur should leave jittered's error below the grid's stripes"

# %% [output]
# per pixel: grid 0.042, jittered 0.042; after the 4 x 4 blur: grid 0.021, jittered 0.011 (2.0 times less)

# %% [markdown]
# Read the two numbers in the titles (the cell above checks the second claim). Per pixel the
# two are close (jittered's samples are noisier); after the 4 × 4 blur jittered is clearly
# better, because the grid's error is a stripe pattern that survives averaging: more samples
# per pixel average jitter's noise away, while a finer grid only moves its stripes further off.
#
# ## Model no more than the scene needs: samples only where the pixel changes
#
# An 8-bit image cannot show an error below half a level ($0.5/255 \approx 0.002$), and the
# table says even a uniform 256 spp leaves the worst edge pixel 1–2 levels off. But
# most pixels lie entirely on one side of the edge: one sample already gets them exactly
# right, and 255 more change nothing. So: take 4 samples everywhere; where a pixel's samples
# disagree, or its value differs from one of its 8 neighbours, the pixel may hold an edge, and
# only there take 256. (The neighbour test matters: an edge that just clips a pixel's corner
# can slip between its 4 samples.) Compare the 8-bit result with the exact image and count
# the rays.

# %%
def to8(img):
    """8-bit levels as the library stores them (solutions.image.to_uint8), as ints to subtract."""
    return to_uint8(img).astype(int)


def needs_more(coarse):
    """Pixels whose samples disagree or whose value differs from a neighbour's."""
    h, w = coarse.shape
    mask = (coarse > 0) & (coarse < 1)
    padded = np.pad(coarse, 1, mode="edge")
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            mask |= padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] != coarse
    return mask


th, ex = EDGES["slanted 20°"], exact["slanted 20°"]
uniform = edge_image(EDGE_CAMERA, EDGE_W, EDGE_H, 256, "grid", th)
coarse = edge_image(EDGE_CAMERA, EDGE_W, EDGE_H, 4, "grid", th)
refine = needs_more(coarse)
adaptive = np.where(refine, uniform, coarse)
# (a renderer would trace only the refined pixels again; here we slice them out of a full pass)
rays_uniform = 256 * ex.size
rays_adaptive = 4 * ex.size + 256 * int(refine.sum())
errors_8bit = {}
for name, img, rays in (("uniform 256 spp", uniform, rays_uniform), ("adaptive 4 -> 256", adaptive, rays_adaptive)):
    d = np.abs(to8(img) - to8(ex))
    errors_8bit[name] = (d.max(), (d > 1).sum())
    print(f"{name:18s} rays {rays:8d}   worst {d.max():3d} levels   pixels off by > 1 level: {(d > 1).sum()}")
assert errors_8bit["uniform 256 spp"] == errors_8bit["adaptive 4 -> 256"], "adaptive sampling lost accuracy"

# %%
print(f"adaptive sampling uses {rays_adaptive / rays_uniform:.1%} of the rays of uniform 256 spp")
# %% [output]
# adaptive sampling uses 6.8% of the rays of uniform 256 spp

# %% [markdown]
# The two printed lines have the same worst error and the same count of pixels off (the cell
# asserts it), from the fraction of the rays printed below them, because the scene has edges
# in few pixels. The price is a blind spot: a feature smaller
# than a pixel that none of the first samples touches (a far-away wire) is never refined.
# Chapter 04 meets the same idea again: don't trace what the image cannot show.
#
# ## Closing render
#
# The article's camera over the checker floor at 320 × 240, 16 grid samples per pixel. The
# reference image in `assets/reference/01_checker_floor.png` was made by a separate program
# (`tools/references.py`): the article's formula transcribed one pixel and one sample at a
# time in plain Python floats, with no numpy and no `solutions` code.

# %%
final = render_floor(ARTICLE_CAMERA, 320, 240, 16, "grid")
result = check_image(final, "01_checker_floor.png")

# %%
print(f"pixels within 1 level of the reference: {result['fraction_ok']:.2%}")
# %% [output]
# pixels within 1 level of the reference: 100.00%

# %% [markdown]
# ## What you have now
#
# - `pixel_samples` and `primary_rays(camera, W, H, spp, pattern)`: every ray of an image in
#   one array, one or many per pixel.
# - Measured: one ray per pixel aliases; at the same number of rays, grid and jittered samples
#   beat random ones on an edge, and jittered turns the grid's moiré stripes into noise that
#   averages away.
# - Adaptive sampling: many samples only where a pixel holds an edge, for the same 8-bit
#   image at a small fraction of the rays.
#
# From here on the question is only what each ray hits: spheres in chapter 02, triangles in 03.
