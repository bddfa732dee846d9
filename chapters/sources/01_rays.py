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
# | you write | in `solutions` |
# |---|---|
# | `pixel_samples`, `primary_rays` | `camera` |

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
# - **jittered** (stratified): one random point inside each cell of that sub-grid;
# - **random**: `spp` points anywhere in the square.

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
# at random-looking places: the far floor turns into moiré stripes and noise. With 16 jittered
# samples the pixel shows the average, a calm grey. That is aliasing, and the cure is to
# sample each pixel more than once.
#
# ## Live: move the camera
#
# The preview renders 320 × 240 on every slider move, in float32 (enough for directions, see
# chapter 02), at 1 sample per pixel: the budget for a preview that follows the mouse is
# about 100 ms. Orbit around the origin, raise the
# camera, widen the lens, change the samples per pixel and the pattern, and watch the far
# floor and the render time.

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
# What one slider move costs: re-render at 320 x 240 plus the PNG for the browser.
for spp in (1, 4):
    controls["spp"].value = spp
    ms = preview.measure("orbit", [10, 20, 30, 40, 50])
    print(f"{spp} spp: median {np.median(ms):.0f} ms per update")
controls["spp"].value = 1

# %% [markdown]
# ## Speed against accuracy: how many samples, which pattern?
#
# To measure error we need the exact answer. A straight edge has one: if a pixel is cut by a
# line, its exact value is the *area* of the part of the pixel on one side of it. Put a slanted
# edge on the plane $z = -1$ right in front of a camera looking down $-z$: every ray hits that
# plane at its screen point $(s_x, s_y)$, and the edge $s_x\cos\theta + s_y\sin\theta < c$ is,
# in pixel coordinates, a line $a x + b y < c'$. The area of the unit pixel square under that
# line is the distribution function of $|a|U + |b|V$ for uniform $U, V$, a piecewise
# quadratic, so the exact image costs nothing. The next cell checks the closed form against
# a brute-force count, 1024 grid samples per pixel straight in pixel space: the printed
# differences should be no larger than that count's own resolution (a few thousandths).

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
    print(f"{name}: {ep.sum()} edge pixels; 1024-spp count vs closed form: "
          f"max |diff| {np.abs(dense - exact[name]).max():.4f}")

# %%
SPPS = [1, 4, 16, 64, 256]
results = {}
for name, th in EDGES.items():
    ep = (exact[name] > 0) & (exact[name] < 1)
    for pattern in ("grid", "jittered", "random"):
        for spp in SPPS:
            t0 = time.perf_counter()
            img = edge_image(EDGE_CAMERA, EDGE_W, EDGE_H, spp, pattern, th)
            ms = (time.perf_counter() - t0) * 1e3
            err = img[ep] - exact[name][ep]
            results[name, pattern, spp] = (ms, np.sqrt(np.mean(err**2)), np.abs(err).max() * 255)

fig, axs = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
for a, name in zip(axs, EDGES):
    for pattern, m in zip(("grid", "jittered", "random"), "os^"):
        ms, rms, _ = np.array([results[name, pattern, s] for s in SPPS]).T
        a.loglog(ms, rms, m + "-", label=pattern)
        if pattern == "grid":
            for s, x, y in zip(SPPS, ms, rms):
                a.annotate(str(s), (x, y), textcoords="offset points", xytext=(-4, -12), fontsize=7)
    a.set(xlabel=f"time for {EDGE_W}x{EDGE_H} pixels (ms)", title=f"edge {name} (labels: spp)")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
axs[0].set_ylabel("RMS error on edge pixels")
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

# %% [markdown]
# What the measurements say (each point to the right costs more time):
# - **random** is the worst at every budget: its error falls only about as
#   $\text{spp}^{-1/2}$, because random points clump and leave gaps.
# - For a single straight edge the **grid** wins: a regular lattice measures the area under a
#   line very well. Its worst pixel (the table) still needs the largest budget to get within a
#   couple of 8-bit levels, and for the nearly vertical edge its RMS error is no better than
#   jittered's over most of the range (an $n\times n$ grid can only count $n + 1$ columns
#   crossing the edge: banding).
# - **jittered** costs the same as grid (the time is the rays, not the pattern) and is close to
#   it here. Its errors are noise, not structure; the next section shows why that matters.
#
# ## Where it breaks: a regular grid meets a regular scene
#
# The checker floor far away is periodic, and so is a grid of samples. Their beat is a
# *moiré*: large, smooth stripes that are not in the scene at all, and more grid samples only
# move them further off. Jittering turns the stripes into fine noise, which is what the eye
# forgives and what more samples average away. Below, the far floor at 4 spp, grid against
# jittered, next to a 256-spp reference. Two numbers per image, over the far floor: the RMS
# error per pixel, and the RMS error left after averaging 4 × 4 blocks of pixels, which is
# roughly what the eye does from a distance: noise averages away, stripes do not.

# %%
FAR_CAMERA = look_at((0, 0.2, 0), (0, -0.5, -20), vfov_deg=40)
FW, FH = 96, 72
ref_far = render_floor(FAR_CAMERA, FW, FH, 256, "jittered", seed=7)
band = slice(44, FH)                                # rows showing the floor far away


def blocks(img):
    """Mean of every 4 x 4 block of pixels."""
    h, w = img.shape[0] // 4 * 4, img.shape[1] // 4 * 4
    return img[:h, :w].reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3))


fig, axs = plt.subplots(1, 3, figsize=(12, 3.3))
far_err = {}
for a, pattern in zip(axs, ("grid", "jittered", None)):
    img = ref_far if pattern is None else render_floor(FAR_CAMERA, FW, FH, 4, pattern)
    a.imshow(img, interpolation="nearest")
    if pattern is None:
        a.set(title="256 spp (reference)", xticks=[], yticks=[])
        continue
    err = img[band] - ref_far[band]
    far_err[pattern] = np.sqrt(np.mean(err**2)), np.sqrt(np.mean(blocks(err) ** 2))
    a.set(title=f"4 spp {pattern}: RMS {far_err[pattern][0]:.3f}, after 4x4 blur {far_err[pattern][1]:.3f}",
          xticks=[], yticks=[])
plt.tight_layout()
plt.show()

# %% [markdown]
# Read the two numbers in the titles. Per pixel, jittered is a little *worse* than grid (its
# samples are noisier); after the 4 × 4 blur it is clearly better, because the grid's error is
# a stripe pattern that survives averaging: more samples per pixel average jitter's noise
# away, while a finer grid only moves its stripes further off.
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
for name, img, rays in (("uniform 256 spp", uniform, rays_uniform), ("adaptive 4 -> 256", adaptive, rays_adaptive)):
    d = np.abs(to8(img) - to8(ex))
    print(f"{name:18s} rays {rays:8d}   worst {d.max():3d} levels   pixels off by > 1 level: {(d > 1).sum()}")

# %%
print(f"adaptive sampling uses {rays_adaptive / rays_uniform:.1%} of the rays of uniform 256 spp")
# %% [output]
# adaptive sampling uses 6.8% of the rays of uniform 256 spp

# %% [markdown]
# The two printed lines have the same worst error and the same count of pixels off, from the
# fraction of the rays printed below them, because the scene has edges in few pixels. The price is a blind spot: a feature smaller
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
# `primary_rays(camera, W, H, spp, pattern)` gives every ray of an image in one array. From
# here on the question is only what each ray hits: spheres in chapter 02, triangles in 03.
