"""Camera and primary rays: closed-form directions, the article's mapping written out by hand,
sampling patterns (grid exact, jittered stratified, random inside the pixel), determinism."""
import math

import numpy as np
import pytest

from solutions.camera import from_basis, look_at, pixel_samples, primary_rays


def article_ray(px, py, width, height):
    """The article's generateRay, one pixel at a time in plain Python floats."""
    f = (0.0, -0.1, -1.0)
    n = math.sqrt(sum(c * c for c in f))
    f = tuple(c / n for c in f)
    sx = (2 * (px + 0.5) / width - 1) * math.tan(math.pi / 4) * (width / height)
    sy = (1 - 2 * (py + 0.5) / height) * math.tan(math.pi / 4)
    d = (sx + f[0], sy + f[1], f[2])
    n = math.sqrt(sum(c * c for c in d))
    return tuple(c / n for c in d)


ARTICLE = dict(position=(0, 1, 1), forward=(0, -0.1, -1), right=(1, 0, 0), up=(0, 1, 0),
               tan_half_fov=math.tan(math.pi / 4))


def test_article_mapping_matches_a_hand_transcription():
    cam = from_basis(**ARTICLE)
    o, d = primary_rays(cam, 40, 30)
    assert o.shape == d.shape == (1200, 3)
    np.testing.assert_array_equal(o, np.broadcast_to([0.0, 1.0, 1.0], (1200, 3)))
    expected = np.array([article_ray(x, y, 40, 30) for y in range(30) for x in range(40)])
    np.testing.assert_allclose(d, expected, rtol=0, atol=1e-15)


def test_centre_pixel_looks_forward_and_corners_span_the_field_of_view():
    cam = look_at((1, 2, 3), (1, 2, -7), vfov_deg=90, aspect=1.0)
    _, d = primary_rays(cam, 3, 3)
    np.testing.assert_allclose(d[4], [0, 0, -1], atol=1e-15)
    # top-left pixel centre: screen (-2/3, 2/3) at tan(45deg) = 1, forward -z
    np.testing.assert_allclose(d[0], np.array([-2 / 3, 2 / 3, -1]) / math.sqrt(1 + 8 / 9), atol=1e-15)


def test_look_at_frame_is_orthonormal_and_right_handed():
    cam = look_at((0, 0, 0), (1, 2, 3), up=(0.1, 1, 0))
    frame = np.stack([cam.right, cam.up, -cam.forward])
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.cross(cam.right, cam.up), -cam.forward, atol=1e-15)
    assert cam.up[1] > 0


def test_grid_samples_are_the_regular_subgrid():
    xy = pixel_samples(2, 1, spp=4, pattern="grid")
    np.testing.assert_array_equal(xy, [[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75],
                                       [1.25, 0.25], [1.75, 0.25], [1.25, 0.75], [1.75, 0.75]])


def test_jittered_samples_are_stratified_one_per_cell():
    n, w, h = 4, 5, 3
    xy = pixel_samples(w, h, spp=n * n, pattern="jittered", seed=3).reshape(h, w, n * n, 2)
    frac = xy - np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1)[:, :, None, :]
    assert np.all((frac >= 0) & (frac < 1))
    cells = np.floor(frac * n).astype(int)
    ids = np.sort(cells[..., 1] * n + cells[..., 0], axis=-1)
    np.testing.assert_array_equal(ids, np.broadcast_to(np.arange(n * n), ids.shape))


def test_random_samples_stay_in_their_pixel_and_are_seeded():
    a = pixel_samples(6, 4, spp=5, pattern="random", seed=1).reshape(4, 6, 5, 2)
    b = pixel_samples(6, 4, spp=5, pattern="random", seed=1).reshape(4, 6, 5, 2)
    c = pixel_samples(6, 4, spp=5, pattern="random", seed=2).reshape(4, 6, 5, 2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    base = np.stack(np.meshgrid(np.arange(6), np.arange(4)), -1)[:, :, None, :]
    assert np.all((a - base >= 0) & (a - base < 1))


def test_mean_of_samples_is_the_pixel_centre_for_grid():
    xy = pixel_samples(7, 5, spp=9).reshape(5, 7, 9, 2).mean(axis=2)
    centres = np.stack(np.meshgrid(np.arange(7) + 0.5, np.arange(5) + 0.5), -1)
    np.testing.assert_allclose(xy, centres, atol=1e-15)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_dtype_and_unit_length(dtype):
    _, d = primary_rays(from_basis(**ARTICLE), 16, 8, spp=4, pattern="jittered", dtype=dtype)
    assert d.dtype == dtype
    np.testing.assert_allclose(np.linalg.norm(d.astype(np.float64), axis=1), 1, atol=4 * np.finfo(dtype).eps)


@pytest.mark.parametrize("call, message", [
    (lambda: pixel_samples(0, 3), "width, height"),
    (lambda: pixel_samples(4, 3, spp=0), "spp"),
    (lambda: pixel_samples(4, 3, spp=3, pattern="grid"), "square"),
    (lambda: pixel_samples(4, 3, pattern="poisson"), "pattern"),
    (lambda: look_at((0, 0, 0), (0, 0, 0)), "target"),
    (lambda: look_at((0, 0, 0), (0, 1, 0), up=(0, 2, 0)), "up"),
    (lambda: look_at((0, 0, 0), (0, 0, -1), vfov_deg=180), "vfov_deg"),
    (lambda: look_at((0, 0, np.nan), (0, 0, -1)), "position"),
    (lambda: look_at((0, 0), (0, 0, -1)), "position"),
    (lambda: from_basis((0, 0, 0), (0, 0, 0), (1, 0, 0), (0, 1, 0), 1.0), "forward"),
    (lambda: from_basis((0, 0, 0), (0, 0, -1), (1, 0, 0), (0, 1, 0), -1.0), "tan_half_fov"),
])
def test_bad_input_names_the_argument(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# --- where it breaks: moire (chapter 01) ----------------------------------------------------

MOIRE_W, MOIRE_H, MOIRE_BAND = 96, 72, slice(44, 72)   # the chapter's far-floor setup


def moire_camera():
    return look_at((0, 0.2, 0), (0, -0.5, -20), vfov_deg=40)


def checker_floor(o, d):
    """1 on the odd squares of the unit checker on the floor y = -1, 0 on the even ones,
    0.5 for rays that miss the floor (none in the band the test looks at)."""
    dy = d[:, 1]
    down = dy < 0
    t = np.where(down, (-1.0 - o[:, 1]) / np.where(down, dy, -1.0), 0.0)
    x, z = o[:, 0] + t * d[:, 0], o[:, 2] + t * d[:, 2]
    return np.where(down, ((np.floor(x) + np.floor(z)) % 2 == 1).astype(float), 0.5)


def moire_reference(n=16, seed=7):
    """n*n jittered samples per pixel with their own seed, through a pinhole camera written
    out here (not primary_rays / pixel_samples): the box-filtered image up to noise of about
    0.5 / n per pixel, ~1e-3 after the 4x4 blur (256 vs 1024 spp differ by 9e-4 there)."""
    rng = np.random.default_rng(seed)
    f = np.array([0.0, -0.7, -20.0])
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    up = np.cross(r, f)
    tan_half = math.tan(math.radians(20))
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    cells = np.stack([j.ravel(), i.ravel()], -1)                         # (n*n, 2) as (x, y)
    off = (cells + rng.random((MOIRE_H, MOIRE_W, n * n, 2))) / n
    x = np.arange(MOIRE_W)[None, :, None] + off[..., 0]
    y = np.arange(MOIRE_H)[:, None, None] + off[..., 1]
    sx = ((2 * x / MOIRE_W - 1) * tan_half * MOIRE_W / MOIRE_H).reshape(-1, 1)
    sy = ((1 - 2 * y / MOIRE_H) * tan_half).reshape(-1, 1)
    d = sx * r + sy * up + f
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to([0.0, 0.2, 0.0], d.shape)
    return checker_floor(o, d).reshape(MOIRE_H, MOIRE_W, n * n).mean(-1)


def blocks4(img):
    """Mean of every 4 x 4 block of pixels (the chapter's stand-in for the eye's blur)."""
    h, w = img.shape[0] // 4 * 4, img.shape[1] // 4 * 4
    return img[:h, :w].reshape(h // 4, 4, w // 4, 4).mean(axis=(1, 3))


def test_jittered_sampling_breaks_the_moire_of_a_grid():
    # Chapter 01, "where it breaks": far away the checker is periodic and so is a grid of
    # samples; their beat is a moire, a structured error that survives the 4x4 blur. Jitter
    # turns it into noise that the blur averages away. Measured: blurred RMS error 0.042 for
    # grid, 0.020-0.024 for jittered (seeds 0-4), against ~1e-3 of reference noise.
    ref = moire_reference()[MOIRE_BAND]
    errors = {}
    for pattern in ("grid", "jittered"):
        o, d = primary_rays(moire_camera(), MOIRE_W, MOIRE_H, spp=4, pattern=pattern, seed=0)
        img = checker_floor(o, d).reshape(MOIRE_H, MOIRE_W, 4).mean(-1)[MOIRE_BAND]
        err = img - ref
        errors[pattern] = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(blocks4(err) ** 2))
    grid_rms, grid_blur = errors["grid"]
    jit_rms, jit_blur = errors["jittered"]
    assert grid_blur > 0.03                       # the test has teeth: the moire is there
    assert jit_blur < 0.7 * grid_blur, errors     # ...and jitter removes most of it
    # per pixel jitter is noisier, not better: the gain is in the structure of the error
    assert jit_rms > 0.5 * grid_rms and grid_blur / grid_rms > 1.4 * jit_blur / jit_rms, errors


# --- defaults and independence of the sample coordinates -------------------------------------

@pytest.mark.parametrize("pattern, spp", [("jittered", 16), ("random", 16), ("jittered", 1), ("random", 3)])
def test_sample_x_and_y_are_independent(pattern, spp):
    """Within its cell (jittered) or pixel (random) a sample's x and y offsets are independent
    uniforms: about a quarter of them differ by more than 1/2 (none would, were x and y the
    same draw), and their correlation is near 0."""
    n = int(round(np.sqrt(spp))) if pattern == "jittered" else 1
    w, h = 9, 7
    xy = pixel_samples(w, h, spp=spp, pattern=pattern, seed=4).reshape(h, w, spp, 2)
    frac = (xy - np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1)[:, :, None, :]) * n % 1
    jx, jy = frac[..., 0].ravel(), frac[..., 1].ravel()
    assert 0.15 < np.mean(np.abs(jx - jy) > 0.5) < 0.35
    assert abs(np.corrcoef(jx, jy)[0, 1]) < 0.15
    assert 0.4 < jx.mean() < 0.6 and 0.4 < jy.mean() < 0.6
    assert jx.min() < 0.1 and jx.max() > 0.9 and jy.min() < 0.1 and jy.max() > 0.9


def test_defaults():
    """look_at: up +y, a 60 degree field of view, aspect from the image; pixel_samples: one
    sample per pixel at its centre, seed 0; primary_rays: float64."""
    cam = look_at((1, 2, 3), (1, 2, -4))
    np.testing.assert_allclose(cam.forward, [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(cam.right, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cam.up, [0, 1, 0], atol=1e-15)
    assert cam.tan_half_fov == pytest.approx(1 / math.sqrt(3), rel=1e-15) and cam.aspect is None
    np.testing.assert_array_equal(pixel_samples(3, 2), [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5],
                                                        [0.5, 1.5], [1.5, 1.5], [2.5, 1.5]])
    np.testing.assert_array_equal(pixel_samples(3, 2, spp=4, pattern="jittered"),
                                  pixel_samples(3, 2, spp=4, pattern="jittered", seed=0))
    o, d = primary_rays(cam, 4, 2)
    assert o.dtype == d.dtype == np.float64
    np.testing.assert_array_equal(d, primary_rays(cam, 4, 2, spp=1, pattern="grid", seed=0)[1])
    # aspect None: from the image, 4 / 2; the right-most pixel centre is at s_x = 0.75 * tan * 2
    sx = 0.75 * (1 / math.sqrt(3)) * 2
    sy = 0.5 * (1 / math.sqrt(3))
    np.testing.assert_allclose(d[3], np.array([sx, sy, -1]) / math.sqrt(sx * sx + sy * sy + 1), atol=1e-15)


def test_look_at_closed_form_frame_and_field_of_view():
    """Looking along -x with up +z, a 90 degree field of view and a given aspect."""
    cam = look_at((5, -1, 2), (-5, -1, 2), up=(0, 0, 3), vfov_deg=90, aspect=2.0)
    np.testing.assert_allclose(cam.forward, [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cam.right, [0, 1, 0], atol=1e-15)   # forward x up
    np.testing.assert_allclose(cam.up, [0, 0, 1], atol=1e-15)
    assert cam.tan_half_fov == pytest.approx(1.0, rel=1e-15) and cam.aspect == 2.0
    o, d = primary_rays(cam, 2, 2)
    np.testing.assert_array_equal(o, np.broadcast_to([5.0, -1, 2], (4, 3)))
    # pixel (0, 0): s = (-0.5 * 1 * 2, 0.5 * 1) = (-1, 0.5)
    np.testing.assert_allclose(d[0], np.array([-1, -1, 0.5]) / 1.5, atol=1e-15)
    np.testing.assert_allclose(d[3], np.array([-1, 1, -0.5]) / 1.5, atol=1e-15)


def test_from_basis_keeps_right_and_up_and_normalises_forward():
    cam = from_basis((0, 0, 0), (0, 0, -4), (2, 0, 0), (0, 0.5, 0), 0.5, aspect=1.5)
    np.testing.assert_array_equal(cam.forward, [0, 0, -1])
    np.testing.assert_array_equal(cam.right, [2, 0, 0])
    np.testing.assert_array_equal(cam.up, [0, 0.5, 0])
    assert cam.tan_half_fov == 0.5 and cam.aspect == 1.5
    _, d = primary_rays(cam, 3, 1)
    # s_x = (2 x / 3 - 1) * 0.5 * 1.5 at x = 0.5, 1.5, 2.5; s_y = 0
    sx = (2 * np.array([0.5, 1.5, 2.5]) / 3 - 1) * 0.75
    expected = np.stack([2 * sx, np.zeros(3), -np.ones(3)], -1)
    np.testing.assert_allclose(d, expected / np.linalg.norm(expected, axis=1, keepdims=True), atol=1e-15)


def test_limits_of_the_arguments():
    """Each check at its boundary: up parallel to the view to within 1e-12 (the cross product's
    length, here exactly |a|), a field of view of 0, a 1x1 image, a 0-pixel side, non-integers."""
    for a, ok in [(5e-12, True), (1e-12, True), (5e-13, False), (0.0, False)]:
        if ok:
            cam = look_at((0, 0, 0), (0, 0, -1), up=(a, 0, -1))
            np.testing.assert_allclose(cam.right, [0, -1, 0], atol=1e-15)
        else:
            with pytest.raises(ValueError, match="up"):
                look_at((0, 0, 0), (0, 0, -1), up=(a, 0, -1))
    for vfov in (0.0, 180.0, -1.0):
        with pytest.raises(ValueError, match="vfov_deg"):
            look_at((0, 0, 0), (0, 0, -1), vfov_deg=vfov)
    assert look_at((0, 0, 0), (0, 0, -1), vfov_deg=1e-3).tan_half_fov > 0
    for tan in (0.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="tan_half_fov"):
            from_basis((0, 0, 0), (0, 0, -1), (1, 0, 0), (0, 1, 0), tan)
    np.testing.assert_array_equal(pixel_samples(1, 1), [[0.5, 0.5]])
    for w, h in [(0, 1), (1, 0), (1, -2), (2.0, 1), (1, 2.0), (2, 1.5)]:
        with pytest.raises(ValueError, match="width, height"):
            pixel_samples(w, h)
    for spp in (0, -1, 1.0):
        with pytest.raises(ValueError, match="spp"):
            pixel_samples(2, 2, spp=spp)


def test_random_with_one_sample_is_jittered_with_one_cell():
    """One stratum is the whole pixel: the same seeded draws give the same samples."""
    np.testing.assert_array_equal(pixel_samples(5, 3, pattern="random", seed=9),
                                  pixel_samples(5, 3, pattern="jittered", seed=9))


def test_a_zero_direction_stays_zero_not_nan():
    """from_basis lets up cancel forward: at the centre of the top row of a 1x2 image with
    up = (0, 0, 2) and tan = 1, s_y up + forward = 0. That ray's direction is 0, not NaN."""
    cam = from_basis((0, 0, 0), (0, 0, -1), (1, 0, 0), (0, 0, 2), 1.0)
    with np.errstate(all="raise"):
        _, d = primary_rays(cam, 1, 2)
    np.testing.assert_array_equal(d[0], [0, 0, 0])
    np.testing.assert_allclose(d[1], [0, 0, -1], atol=1e-15)    # s_y = -0.5: 2 * -0.5 - 1 = -2
