"""The renderer: the article's own image, pixels worked out by hand, and the ray counts.

The oracle ``assets/reference/article_400x300.png`` is the article's scene rendered by the
article's JavaScript under Node (with its shadow-call bug fixed), so it does not come from
this code. The hand-worked pixels use 1x1 images, whose single ray goes straight down the
camera's forward axis.
"""
import numpy as np
import pytest

import solutions as rt
from solutions.image import compare_images, load_png, to_uint8
from solutions.scene import parse_scene

ARTICLE = "assets/scenes/article.json"
ORACLE = "assets/reference/article_400x300.png"


@pytest.fixture(scope="module")
def article():
    scene = rt.load_scene(ARTICLE)
    image, stats = rt.render(scene)
    return scene, image, stats


# --- the article's image --------------------------------------------------------------------

def test_matches_the_articles_javascript(article):
    _, image, _ = article
    ref = load_png(ORACLE)
    cmp = compare_images(to_uint8(image), ref, tolerance=1)
    assert image.shape == (300, 400, 3)
    assert cmp["fraction_ok"] >= 0.999, cmp
    # Measured when this was written: every pixel identical (fraction 1.0, max diff 0).
    assert cmp["max_diff"] <= 1, cmp


def test_article_shading_casts_a_shadow_ray_toward_every_light(article):
    # its shadow ray can escape its own sphere toward a light behind, and the un-clamped
    # specular then adds light: no light is skipped there, whatever the switch says
    scene, image, stats = article
    assert stats.shadow_rays_skipped == 0 and stats.shadow_rays == stats.hits * len(scene.lights)
    image2, stats2 = rt.render(scene, skip_back_lights=False)
    assert (stats2.shadow_rays, stats2.shadow_sphere_tests) == (stats.shadow_rays, stats.shadow_sphere_tests)
    assert np.array_equal(to_uint8(image), to_uint8(image2))


def test_article_stats_are_consistent(article):
    scene, _, stats = article
    assert stats.primary_rays == 400 * 300
    assert stats.rays_per_bounce[0] == stats.primary_rays
    assert stats.secondary_rays == sum(stats.rays_per_bounce[1:])
    assert len(stats.rays_per_bounce) <= scene.settings.max_depth
    assert stats.shadow_rays + stats.shadow_rays_skipped == stats.hits * len(scene.lights)
    assert stats.total_rays == stats.primary_rays + stats.secondary_rays + stats.shadow_rays
    # shadow cones: most shadow rays need no sphere test at all
    assert 0 < stats.shadow_sphere_tests < 0.1 * stats.shadow_rays * len(scene.sphere_radii)


def test_weight_cutoff_never_fires_in_the_article(article):
    # the smallest path weight there is 0.3^3 = 0.027: far above half an 8-bit level
    scene, image, stats = article
    assert stats.paths_cut_by_weight == 0


# --- pixels by hand -------------------------------------------------------------------------

def _axis_scene(shading, spheres, materials, lights, sky=(0.1, 0.2, 0.3), max_depth=4, **render):
    return parse_scene({
        "camera": {"position": [0, 0, 0], "forward": [0, 0, -1], "right": [1, 0, 0], "up": [0, 1, 0],
                   "tan_half_fov": 1},
        "materials": materials, "spheres": spheres, "lights": lights, "sky": list(sky),
        "render": {"width": 1, "height": 1, "max_depth": max_depth, "shading": shading, **render}})


A = {"albedo": [0.5, 0.25, 0.125], "ka": 0.1, "kd": 0.6, "ks": 0.3, "shininess": 7}


def test_shininess_zero_gives_full_specular_even_where_r_dot_v_is_negative():
    # The article's max(R.V, 0)^shininess is 1 for shininess 0, also where R.V < 0.
    # Off-axis sphere: the axis ray hits it where N.V is small; a light with N.L > 0 but
    # R.V < 0. The specular term alone is the difference with ks = 0: ks * light colour.
    p = np.array([0.0, 0.0, -5 + np.sqrt(0.19)])
    n = (p - [0.9, 0, -5]) / 1.0
    to_light = np.array([-0.6, 0.0, 0.8])
    r = 2 * (n @ to_light) * n - to_light
    assert n @ to_light > 0 and r @ [0, 0, 1] < 0
    light = [{"position": list(p + 10 * to_light), "colour": [1.0, 0.5, 0.25]}]
    images = []
    for ks in (0.3, 0.0):
        mat = {**A, "shininess": 0, "ks": ks}
        scene = _axis_scene("article", [{"center": [0.9, 0, -5], "radius": 1, "material": "a"}],
                            {"a": mat}, light)
        images.append(rt.render(scene)[0][0, 0])
    np.testing.assert_allclose(images[0] - images[1], 0.3 * np.array([1.0, 0.5, 0.25]), rtol=1e-12)


@pytest.mark.parametrize("shading", ["article", "phong"])
def test_phong_pixel_by_hand(shading):
    # Ray (0,0,-1) hits the sphere at (0,0,-4) with N = (0,0,1); the light on the axis at
    # (0,0,2) gives L = N, R = 2(N.L)N - L = N, V = N: diffuse and specular factors are 1.
    scene = _axis_scene(shading, [{"center": [0, 0, -5], "radius": 1, "material": "a"}],
                        {"a": A}, [{"position": [0, 0, 2], "colour": [1.0, 0.5, 0.25]}])
    image, stats = rt.render(scene)
    alb, light = np.array(A["albedo"]), np.array([1.0, 0.5, 0.25])
    want = 0.1 * alb + 0.6 * alb * light + 0.3 * light
    np.testing.assert_allclose(image[0, 0], want, rtol=1e-12)
    assert to_uint8(image)[0, 0].tolist() == [round(v * 255) for v in want]
    assert (stats.primary_rays, stats.shadow_rays, stats.secondary_rays) == (1, 1, 0)


@pytest.mark.parametrize("shading", ["article", "phong"])
def test_shadowed_pixel_is_ambient(shading):
    # a small sphere between the hit point and the light blocks it
    scene = _axis_scene(shading, [{"center": [0, 0, -5], "radius": 1, "material": "a"},
                                  {"center": [0, 3, -4], "radius": 0.5, "material": "a"}],
                        {"a": A}, [{"position": [0, 6, -4], "colour": [1, 1, 1]}])
    image, stats = rt.render(scene)
    np.testing.assert_allclose(image[0, 0], 0.1 * np.array(A["albedo"]), rtol=1e-12)


@pytest.mark.parametrize("max_depth", [0, 1, 2, 4])
def test_mirror_mix_and_depth_limit(max_depth):
    # A (reflectivity 0.5) at z=-5 reflects the axis ray straight back, past the camera,
    # onto B at z=+5 (hit at (0,0,4), N = (0,0,-1)). The light at the camera's position lies
    # on both normals, so each local colour is ka a + kd a c + ks c. The article's depth rule:
    # traceRay(depth >= max_depth) returns the sky without tracing.
    mats = {"a": {**A, "reflectivity": 0.5},
            "b": {"albedo": [0.2, 0.9, 0.4], "ka": 0.2, "kd": 0.5, "ks": 0.1, "shininess": 3}}
    scene = _axis_scene("article", [{"center": [0, 0, -5], "radius": 1, "material": "a"},
                                    {"center": [0, 0, 5], "radius": 1, "material": "b"}],
                        mats, [{"position": [0, 0, 0], "colour": [1, 1, 1]}], max_depth=max_depth)
    image, stats = rt.render(scene)
    sky = np.array([0.1, 0.2, 0.3])
    col_a = 0.1 * np.array(A["albedo"]) + 0.6 * np.array(A["albedo"]) + 0.3
    col_b = 0.2 * np.array([0.2, 0.9, 0.4]) + 0.5 * np.array([0.2, 0.9, 0.4]) + 0.1
    want = {0: sky, 1: 0.5 * col_a + 0.5 * sky}.get(max_depth, 0.5 * col_a + 0.5 * col_b)
    np.testing.assert_allclose(image[0, 0], want, rtol=1e-12)
    assert stats.rays_per_bounce == [1, 1][:min(max_depth, 2)]


@pytest.mark.parametrize("fresnel", ["exact", "schlick"])
def test_glass_at_normal_incidence(fresnel):
    # Clear glass (ior 1.5, no local shading) on the axis in front of an opaque sphere B.
    # At normal incidence both interfaces reflect F = ((1.5 - 1) / (1.5 + 1))^2 = 0.04 and
    # the refracted ray goes straight on. With max_depth 3: the entry reflection sees the sky;
    # inside, the exit reflection's children end at the depth limit (sky), the exit
    # transmission reaches B, whose light is blocked by the glass (full shadow), so B shows
    # its ambient ka * albedo. Pixel = F S + (1 - F) (F S + (1 - F) ka albedo_B).
    F = 0.04
    mats = {"glass": {"albedo": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "transparency": 1, "ior": 1.5},
            "b": {"albedo": [0.2, 0.9, 0.4], "ka": 0.5, "kd": 0.5, "ks": 0.1}}
    scene = _axis_scene("phong", [{"center": [0, 0, -5], "radius": 1, "material": "glass"},
                                  {"center": [0, 0, -10], "radius": 1, "material": "b"}],
                        mats, [{"position": [0, 0, 0], "colour": [1, 1, 1]}], max_depth=3,
                        fresnel=fresnel)
    image, stats = rt.render(scene, cutoff=False)
    sky = np.array([0.1, 0.2, 0.3])
    want = F * sky + (1 - F) * (F * sky + (1 - F) * 0.5 * np.array([0.2, 0.9, 0.4]))
    np.testing.assert_allclose(image[0, 0], want, rtol=1e-9)
    # depth 0: 1 primary; depth 1: reflected + refracted; depth 2: from the refracted one only
    assert stats.rays_per_bounce == [1, 2, 2]


def test_transparent_unlit_sphere_is_invisible_against_uniform_sky():
    # weights at every surface sum to 1 (including total internal reflection inside), so a
    # glass ball that adds no light of its own shows exactly the uniform sky
    scene = parse_scene({
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "vfov_deg": 60},
        "materials": {"g": {"albedo": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "transparency": 1, "ior": 1.7}},
        "spheres": [{"center": [0, 0, 0], "radius": 1, "material": "g"}],
        "sky": [0.3, 0.5, 0.7], "render": {"width": 24, "height": 16, "max_depth": 8}})
    image, stats = rt.render(scene, cutoff=False)
    np.testing.assert_allclose(image, np.broadcast_to([0.3, 0.5, 0.7], image.shape), rtol=1e-12)
    image2, stats2 = rt.render(scene)
    assert stats2.paths_cut_by_weight > 0
    assert np.abs(image2 - image).max() <= 0.5 / 255


# --- the rest of the interface --------------------------------------------------------------

def test_trace_matches_render():
    scene = rt.load_scene(ARTICLE)
    image, _ = rt.render(scene, 40, 30)
    o, d = rt.primary_rays(scene.camera, 40, 30)
    colours, stats = rt.trace(scene, o, d)
    np.testing.assert_allclose(colours.reshape(30, 40, 3), image, rtol=1e-12, atol=1e-15)
    assert stats.primary_rays == 1200


def test_supersampling_is_the_mean_of_the_samples():
    scene = rt.load_scene(ARTICLE)
    image4, stats = rt.render(scene, 20, 15, spp=4)
    assert image4.shape == (15, 20, 3) and stats.primary_rays == 20 * 15 * 4
    o, d = rt.primary_rays(scene.camera, 20, 15, 4)
    colours, _ = rt.trace(scene, o, d)
    np.testing.assert_allclose(image4, colours.reshape(15, 20, 4, 3).mean(axis=2), rtol=1e-12, atol=1e-15)


def test_cutoff_on_the_glass_scene():
    scene = rt.load_scene("assets/scenes/glass.json")
    full, s_full = rt.render(scene, 80, 60, cutoff=False)
    cut, s_cut = rt.render(scene, 80, 60)
    assert s_cut.paths_cut_by_weight > 0
    assert s_cut.secondary_rays < s_full.secondary_rays
    assert np.abs(to_uint8(cut).astype(int) - to_uint8(full)).max() <= 1
    assert s_cut.shadow_rays + s_cut.shadow_rays_skipped == s_cut.hits * len(scene.lights)


# The lesson scenes are one scene in unit coordinates, scaled by 1e12 (large) and 1e-3
# (small): balls (0,1,0) r 1 and (1.7,0.25,1) r 0.25 on a ground sphere (0,-1000,0) r 1000,
# the light at (-3,6,3). The oracle below works in those unit coordinates.
LESSON_CENTERS = np.array([[0.0, 1.0, 0.0], [1.7, 0.25, 1.0], [0.0, -1000.0, 0.0]])
LESSON_RADII = np.array([1.0, 0.25, 1000.0])
LESSON_LIGHT = np.array([-3.0, 6.0, 3.0])


def _lesson_shadow_oracle(o, d, margin=0.02):
    """Which pixels must be lit, decided without the renderer: the nearest sphere along each
    unit ray (closed form, centre-to-line distance in float64), and whether the segment from
    that hit point to the light passes through another sphere (a sphere cannot shadow itself
    where N.L > 0: it is convex). Pixels within ``margin`` (relative) of a silhouette, a
    terminator or a shadow boundary are left out as "unsure". Returns (object, lit, sure)."""
    n = len(d)
    oc = o[:, None] - LESSON_CENTERS[None]                              # (n, 3 spheres, 3)
    b = np.einsum("nsk,nk->ns", oc, d)
    perp = np.linalg.norm(oc - b[..., None] * d[:, None], axis=2)      # centre-to-line distance
    h2 = LESSON_RADII ** 2 - perp ** 2
    t = np.where(h2 > 0, -b - np.sqrt(np.maximum(h2, 0)), np.inf)
    t = np.where(t > 0, t, np.inf)
    obj = np.argmin(t, axis=1)
    t_hit = t[np.arange(n), obj]
    sure = np.isfinite(t_hit) & np.all(np.abs(perp - LESSON_RADII) > margin * np.minimum(LESSON_RADII, 1), axis=1)
    p = o + np.where(sure, t_hit, 0)[:, None] * d
    normal = (p - LESSON_CENTERS[obj]) / LESSON_RADII[obj, None]
    to_light = LESSON_LIGHT - p
    dist = np.linalg.norm(to_light, axis=1)
    to_light /= dist[:, None]
    n_dot_l = np.einsum("ij,ij->i", normal, to_light)
    sure &= np.abs(n_dot_l) > margin
    blocked = np.zeros(n, bool)
    for j in range(3):
        pc = p - LESSON_CENTERS[j]
        s = np.clip(-np.einsum("ij,ij->i", pc, to_light), 0, dist)       # closest approach on the segment
        gap = np.linalg.norm(pc + s[:, None] * to_light, axis=1)
        other = obj != j
        blocked |= other & (gap < LESSON_RADII[j])
        sure &= ~other | (np.abs(gap - LESSON_RADII[j]) > margin * min(LESSON_RADII[j], 1))
    return obj, (n_dot_l > 0) & ~blocked, sure


@pytest.mark.parametrize("name, scale", [("shadow_large", 1e12), ("shadow_small", 1e-3)])
def test_shadow_lesson_scenes_show_acne_and_leaks(name, scale):
    # Against the closed-form oracle: with the article's fixed offset the large scene is
    # speckled (acne: pixels that must be lit come out ambient only, measured 1510 of 3527)
    # and the small one leaks (pixels that must be in shadow come out lit: the contact
    # shadows, measured 78 of 226); the robust offset gets every sure pixel right.
    scene = rt.load_scene(f"assets/scenes/{name}.json")
    o, d = rt.primary_rays(scene.camera, 80, 60)
    obj, lit, sure = _lesson_shadow_oracle(np.asarray(o) / scale, d)
    assert sure.sum() > 0.7 * len(d) and (sure & ~lit).sum() > 150      # lit and shadowed pixels to judge
    mats = [scene.materials[m] for m in scene.sphere_materials]
    ambient = np.array([np.array(mats[k].albedo) * mats[k].ka for k in obj])
    wrong = {}
    for mode in ("fixed", "robust"):
        scene.settings.offset = mode
        image, _ = rt.render(scene, 80, 60)
        dark = np.all(np.abs(image.reshape(-1, 3) - ambient) < 1e-9, axis=1)   # ambient only
        wrong[mode] = (int((sure & lit & dark).sum()), int((sure & ~lit & ~dark).sum()))   # (acne, leaks)
    assert wrong["robust"] == (0, 0), wrong
    acne, leaks = wrong["fixed"]
    if name == "shadow_large":
        assert acne > 0.2 * (sure & lit).sum(), wrong
    else:
        assert leaks > 0.2 * (sure & ~lit).sum(), wrong


def test_mesh_scene_renders():
    scene = rt.load_scene("assets/scenes/meshes.json")
    image, stats = rt.render(scene, 64, 48)
    assert set(stats.accel) == {0, 1, 2, 3}
    assert set(stats.accel.values()) <= {"brute", "bvh"}
    assert np.isfinite(image).all()
    # the meshes are there: the image is not just sky and ground
    assert stats.hits > 0 and stats.secondary_rays > 0


def _euler_xyz(deg):
    """Rotation about x, then y, then z (the scene format's rotate_deg), written out here."""
    ax, ay, az = np.radians(deg)
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _moller_trumbore_f64(o, d, v0, v1, v2):
    """Plain float64 Moller-Trumbore of rays (N, 3) against triangles (M, 3): nearest t per
    ray (inf on a miss) and the smallest barycentric of every triangle (how far from its edges)."""
    e1, e2 = v1 - v0, v2 - v0
    h = np.cross(d[:, None], e2[None])
    det = np.einsum("mk,nmk->nm", e1, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1 / det
        s = o[:, None] - v0[None]
        u = f * np.einsum("nmk,nmk->nm", s, h)
        q = np.cross(s, e1[None])
        v = f * np.einsum("nk,nmk->nm", d, q)
        t = f * np.einsum("mk,nmk->nm", e2, q)
        bary = np.minimum(np.minimum(u, v), 1 - u - v)
        t = np.where((bary >= 0) & (t > 0), t, np.inf)
    return t.min(axis=1, initial=np.inf), np.nan_to_num(np.abs(bary), nan=np.inf).min(axis=1, initial=np.inf)


def test_mesh_scene_pixels_hit_what_an_independent_tracer_hits():
    # Every material made flat (ka = 1, no diffuse, specular or mirror, one bounce), each
    # object its own albedo: each pixel then shows exactly the albedo of what its ray meets
    # first. The oracle places the make_mesh triangles with its own Euler rotation, tests
    # them with its own float64 Moller-Trumbore (brute force, no BVH, no slab tests) and the
    # ground sphere in closed form. Pixels whose ray passes within 1e-9 (barycentric) of an
    # edge are left out as unsure (none here).
    import json

    from solutions.mesh import make_mesh

    width, height = 64, 48
    with open("assets/scenes/meshes.json") as fh:
        data = json.load(fh)
    albedo = {"ground": [0.1, 0.2, 0.3]}
    for i, m in enumerate(data["meshes"]):
        albedo[f"obj{i}"] = [0.3 + 0.1 * i, 0.9 - 0.2 * i, 0.05 * i]
        m["material"] = f"obj{i}"
    data["materials"] = {k: {"albedo": c, "ka": 1, "kd": 0, "ks": 0} for k, c in albedo.items()}
    data["spheres"][0]["material"] = "ground"
    data["render"].update(width=width, height=height, max_depth=1)
    scene = parse_scene(data)
    image, stats = rt.render(scene)
    assert set(stats.accel.values()) == {"bvh"}
    palette = np.array([data["sky"], albedo["ground"]] + [albedo[f"obj{i}"] for i in range(4)])
    seen = np.argmin(np.abs(image.reshape(-1, 1, 3) - palette[None]).max(-1), axis=1) - 2  # -2 sky, -1 ground
    np.testing.assert_allclose(image.reshape(-1, 3), palette[seen + 2], rtol=0, atol=1e-12)

    o, d = (np.array(a) for a in rt.primary_rays(scene.camera, width, height))
    oc = o - [0.0, -1000.0, 0.0]                                       # the ground sphere
    b = np.einsum("ij,ij->i", oc, d)
    h2 = 1000.0 ** 2 - np.sum((oc - b[:, None] * d) ** 2, axis=1)
    t_best = np.where(h2 > 0, -b - np.sqrt(np.maximum(h2, 0)), np.inf)
    t_best = np.where(t_best > 0, t_best, np.inf)
    want = np.where(np.isfinite(t_best), -1, -2)
    edge_margin = np.full(len(d), np.inf)
    for i, m in enumerate(data["meshes"]):
        params = {k: v for k, v in m.items()
                  if k not in ("make", "scale", "rotate_deg", "translate", "material", "smooth")}
        mesh = make_mesh(m["make"], **params)
        V = (mesh.vertices * m.get("scale", 1.0)) @ _euler_xyz(m.get("rotate_deg", [0, 0, 0])).T \
            + m.get("translate", [0, 0, 0])
        centre = V.mean(axis=0)
        radius = np.linalg.norm(V - centre, axis=1).max()
        oc = o - centre                                                # bounding-sphere cull
        near = np.flatnonzero(np.sum((oc - np.einsum("ij,ij->i", oc, d)[:, None] * d) ** 2, axis=1)
                              < (1.01 * radius) ** 2)
        t, margin = _moller_trumbore_f64(o[near], d[near], *(V[mesh.faces[:, k]] for k in range(3)))
        edge_margin[near] = np.minimum(edge_margin[near], margin)
        closer = t < t_best[near]
        want[near[closer]], t_best[near[closer]] = i, t[closer]
    sure = edge_margin > 1e-9
    assert sure.sum() >= len(d) - 3
    counts = np.bincount(want + 2, minlength=6)
    assert counts.min() > 30                        # sky, ground and all four meshes are in view
    mismatch = np.flatnonzero(sure & (seen != want))
    assert len(mismatch) == 0, f"{len(mismatch)} pixels see the wrong object, e.g. {mismatch[:10]}"


def test_candidate_filter_keeps_every_robust_hit():
    # the renderer's fused prefilter must not drop a pair that sphere.nearest_sphere hits,
    # also for rays starting on (or just off) a sphere's surface and for huge/tiny scales
    import sys
    from solutions.sphere import nearest_sphere
    R = sys.modules["solutions.render"]
    rng = np.random.default_rng(5)
    for scale in (1e-6, 1.0, 1e9):
        centers = rng.normal(size=(6, 3)) * 3 * scale
        radii = rng.uniform(0.3, 1.5, 6) * scale
        scene = parse_scene({"camera": {"position": [0, 0, 10], "look_at": [0, 0, 0]},
                             "spheres": [{"center": list(c), "radius": float(r)} for c, r in zip(centers, radii)],
                             "render": {"shading": "phong"}})
        P = R._Prepared(scene, True)
        n = 4000
        o = rng.normal(size=(n, 3)) * 5 * scale
        on = rng.integers(0, 6, n // 2)                         # half start on a surface
        u = rng.normal(size=(n // 2, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        o[: n // 2] = centers[on] + radii[on, None] * u
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t_ref, i_ref = nearest_sphere(o, d, centers, radii, 0.0)
        t, i = R._spheres_nearest(P, np.ascontiguousarray(o.T), np.ascontiguousarray(d.T), None)
        assert np.array_equal(i, np.where(np.isfinite(t_ref), i_ref, -1)), scale
        np.testing.assert_array_equal(t, t_ref)


def test_jittered_supersampling_is_seeded():
    scene = rt.load_scene("assets/scenes/glass.json")
    scene.settings.pattern = "jittered"
    a, _ = rt.render(scene, 16, 12, spp=4)
    b, _ = rt.render(scene, 16, 12, spp=4)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("shading", ["article", "phong"])
def test_inside_a_sphere_its_own_wall_blocks_the_light(shading):
    # Camera at the centre of a closed sphere (radius 5), light outside it above. The axis
    # ray hits the inner wall at (0,0,-5); the normal facing the ray is (0,0,1) and the light
    # is on that side (N.L > 0), but the shadow ray must cross the wall: only ambient.
    scene = _axis_scene(shading, [{"center": [0, 0, 0], "radius": 5, "material": "a"}],
                        {"a": A}, [{"position": [0, 10, 0], "colour": [1, 1, 1]}])
    image, stats = rt.render(scene)
    np.testing.assert_allclose(image[0, 0], 0.1 * np.array(A["albedo"]), rtol=1e-12)
    assert stats.shadow_rays == 1


@pytest.mark.parametrize("shading, light_at", [("phong", "above"), ("article", "above"), ("article", "inside")])
def test_shadow_cone_and_reach_filters_keep_every_blocker(shading, light_at):
    # the shadow-ray prefilters (cone around the light, and "the sphere lies beyond the ray's
    # start") must find exactly the blockers the unfiltered test finds, at any scale, with
    # tiny spheres (r 0.01) and the light inside a sphere
    import sys
    R = sys.modules["solutions.render"]
    rng = np.random.default_rng(7)
    for scale in (1e-6, 1.0, 1e9):
        centers = rng.normal(size=(8, 3)) * 3 * scale
        radii = rng.uniform(0.3, 1.5, 8) * scale
        radii[:2] = 0.01 * scale
        centers[-1], radii[-1] = (0, -1000 * scale, 0), 1000 * scale          # a ground sphere
        light = rng.normal(size=3) * 4 * scale + (0, 6 * scale, 0)
        if light_at == "inside":
            light = centers[2] + (0.3 * radii[2], 0.5 * radii[2], 0)
        scene = parse_scene({"camera": {"position": [0, 0, 10], "look_at": [0, 0, 0]},
                             "spheres": [{"center": list(c), "radius": float(r)} for c, r in zip(centers, radii)],
                             "lights": [{"position": list(light)}],
                             "render": {"shading": shading, "t_min": 1e-7 * scale if shading == "article" else 0}})
        P = R._Prepared(scene)
        n = 6000
        on = rng.integers(0, 8, n)
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        p = centers[on] + radii[on, None] * u                        # hit points on the spheres
        offset = 1e-6 * scale
        o = p + rng.uniform(-1, 1, (n, 3)) * offset / np.sqrt(3)    # shadow-ray origins near them
        L = light - p
        t_max = np.linalg.norm(L, axis=1)
        d = np.ascontiguousarray((L / t_max[:, None]).T)
        o = np.ascontiguousarray(o.T)
        plain = R._spheres_occluded(P, o, d, t_max)
        coned = R._spheres_occluded(P, o, d, t_max, (0, offset, np.full(n, -1)))
        assert plain.any() and not plain.all(), scale
        np.testing.assert_array_equal(coned, plain)
        # origins lifted outward: a ray toward a light in front cannot meet the sphere it leaves
        lifted = np.ascontiguousarray((p + offset * u).T)
        own = np.where(np.einsum("ij,ji->i", u, d) > 0, on, -1)
        np.testing.assert_array_equal(R._spheres_occluded(P, lifted, d, t_max, (0, offset, own)),
                                      R._spheres_occluded(P, lifted, d, t_max))


def _terminator_pixels(render, margin):
    """A smooth-shaded low-poly sphere (icosphere, 80 faces, radius 1) lit from the side, light
    near grazing across the visible face. Ground truth without the renderer: each pixel's ray
    meets the mesh (brute force over the faces), its shading normal is interpolated here from
    the vertex normals, and the true sphere the mesh stands for is intersected analytically.
    Returns (pixels that must be lit, those of them in shadow): the shading normal faces the
    light by more than ``margin``, and so does the true sphere's normal where the ray meets
    it, so its straight line to the light clears the (convex) sphere; in shadow means the
    pixel shows ambient only."""
    from solutions.mesh import make_mesh
    from solutions.triangle import intersect_triangle_mt

    light = np.array([10.0, 1.5, -0.5])
    mat = {"albedo": [0.8, 0.8, 0.8], "ka": 0.1, "kd": 0.9, "ks": 0.0}
    scene = parse_scene({
        "camera": {"position": [0, 0, 3.2], "look_at": [0, 0, 0], "vfov_deg": 45},
        "materials": {"m": mat},
        "meshes": [{"make": "icosphere", "subdivisions": 1, "radius": 1, "smooth": True, "material": "m"}],
        "lights": [{"position": list(light), "colour": [1, 1, 1]}], "sky": [0, 0, 0],
        "render": {"width": 96, "height": 96, "max_depth": 1, "shading": "phong", "offset": "robust"}})
    image, _ = render(scene)

    mesh = make_mesh("icosphere", subdivisions=1, radius=1)
    o, d = rt.primary_rays(scene.camera, 96, 96)
    o, d = np.broadcast_to(o, d.shape), d / np.linalg.norm(d, axis=1, keepdims=True)
    v0, v1, v2 = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    t, u, v = intersect_triangle_mt(o[:, None], d[:, None], v0, v1, v2)        # (pixels, faces)
    f = np.argmin(t, axis=1)
    px = np.arange(len(d))
    hit = np.isfinite(t[px, f])
    u, v = u[px, f][:, None], v[px, f][:, None]
    vn = mesh.vertex_normals[mesh.faces[f]]
    sn = (1 - u - v) * vn[:, 0] + u * vn[:, 1] + v * vn[:, 2]
    sn /= np.linalg.norm(sn, axis=1, keepdims=True)
    p = o + np.where(hit, t[px, f], 0)[:, None] * d
    to_light = light - p
    to_light /= np.linalg.norm(to_light, axis=1, keepdims=True)
    b = np.einsum("ij,ij->i", o, d)                                   # unit sphere at the origin
    q = o + (-b - np.sqrt(np.maximum(b * b - np.einsum("ij,ij->i", o, o) + 1, 0)))[:, None] * d
    q_light = light - q
    q_light /= np.linalg.norm(q_light, axis=1, keepdims=True)
    must_be_lit = hit & (np.einsum("ij,ij->i", sn, to_light) > margin) & \
        (np.einsum("ij,ij->i", q, q_light) > margin)
    ambient_only = np.all(np.abs(image.reshape(-1, 3) - 0.1 * np.array(mat["albedo"])) < 1e-9, axis=1)
    return int(must_be_lit.sum()), int((must_be_lit & ambient_only).sum())


def test_smooth_mesh_terminator_is_not_shadowed_by_its_own_facets():
    # Shadow rays from a smooth mesh start on the flat triangle; where the shading normal
    # faces the light but the facet does not, they used to hit the mesh itself, giving a
    # faceted, too-dark terminator. Lifted toward the curved surface (Hanika 2021) they clear it.
    candidates, dark = _terminator_pixels(rt.render, margin=0.05)
    assert candidates > 500
    assert dark == 0, f"{dark} of {candidates} pixels facing the light are in shadow"


# --- the shortcuts against the full computation ----------------------------------------------
# The renderer's shortcuts must leave the image as it is without them: skipping lights behind
# the surface ("phong" shading only), the weight cutoff (less than half an 8-bit level per
# sample), the primary-ray and shadow-ray cones, the shadow reach test and the fused sphere
# prefilter. Scenes built to break them: back-lit, tiny, near the camera, grazing, lights
# inside spheres and below the ground, mirrors far from the origin.

VARIATIONS = "assets/reference/variations"
VARIATION_NAMES = ["near_sphere_161x241", "tiny_backlit_64x64", "grazing_96x48", "lights_inside_80x60",
                   "mirrors_72x54", "far_mirrors_72x54", "inside_sphere_48x36"]


def _xyz(v):
    return [v["x"], v["y"], v["z"]]


def _article_variation(name):
    """The article's scene with the overrides of ``VARIATIONS/name.json`` (the article JS's field
    names, as ``article_reference.py --scene`` takes them; see assets/reference/README.md)."""
    import json
    with open(ARTICLE) as fh:
        data = json.load(fh)
    with open(f"{VARIATIONS}/{name}.json") as fh:
        var = json.load(fh)
    data.pop("description")
    data["render"].update(width=var.get("width", 400), height=var.get("height", 300),
                          max_depth=var.get("max_depth", 4))
    if "sky" in var:
        data["sky"] = _xyz(var["sky"])
    cam = var.get("camera", {})
    data["camera"].update({k: _xyz(cam[k]) for k in ("position", "forward", "right", "up") if k in cam})
    if "tanFov" in cam:
        data["camera"]["tan_half_fov"] = cam["tanFov"]
    if "scene" in var:
        spheres = var["scene"]["spheres"]
        data["materials"] = {f"m{i}": {"albedo": _xyz(s["mat"]["albedo"]),
                                       **{k: s["mat"][k] for k in ("ka", "kd", "ks", "shininess", "reflectivity")}}
                             for i, s in enumerate(spheres)}
        data["spheres"] = [{"center": _xyz(s["center"]), "radius": s["radius"], "material": f"m{i}"}
                           for i, s in enumerate(spheres)]
        data["lights"] = [{"position": _xyz(li["pos"]), "colour": _xyz(li["colour"])} for li in var["scene"]["lights"]]
    return parse_scene(data, source=f"{name}.json")


def _assert_near_oracle(image, oracle):
    """Within 1/255 on every pixel but at most one in 10,000 (rounding can differ between CPUs
    at a grazing hit); measured when written: every pixel identical."""
    cmp = compare_images(to_uint8(image), oracle, tolerance=1)
    off = int(np.count_nonzero(cmp["diff"].max(axis=-1) > 32))       # pixels more than 1 level off
    assert off <= image.shape[0] * image.shape[1] // 10_000, cmp | {"pixels_off": off, "diff": None}


@pytest.mark.parametrize("name", VARIATION_NAMES)
def test_article_variations_match_the_articles_javascript(name):
    # Before lights behind were cast in article shading, four of these differed (up to
    # 216/255 on 4 % of tiny_backlit's pixels); the fused quadratic for reflected rays broke
    # far_mirrors (17 pixels, up to 85/255).
    scene = _article_variation(name)
    image, stats = rt.render(scene)
    assert stats.shadow_rays_skipped == 0
    _assert_near_oracle(image, load_png(f"{VARIATIONS}/{name}.png"))


@pytest.mark.parametrize("name", ["near_sphere_161x241", "tiny_backlit_64x64", "grazing_96x48",
                                  "lights_inside_80x60"])
@pytest.mark.parametrize("offset", ["fixed", "robust"])
def test_skipping_lights_behind_changes_nothing_in_phong_shading(name, offset):
    # the same back-lit, tiny, near and grazing scenes in the course's shading, where a light
    # behind the surface gives nothing: skipping its shadow ray must change no value
    scene = _article_variation(name)
    scene.settings.shading, scene.settings.offset = "phong", offset
    scene.settings.t_min = 0.0 if offset == "robust" else scene.settings.t_min
    scene.settings.width, scene.settings.height = 48, 40
    image, stats = rt.render(scene)
    full, fstats = rt.render(scene, skip_back_lights=False)
    assert stats.shadow_rays_skipped > 0 and fstats.shadow_rays_skipped == 0
    assert fstats.shadow_rays == stats.shadow_rays + stats.shadow_rays_skipped
    np.testing.assert_array_equal(image, full)


def test_skipping_lights_behind_on_a_smooth_mesh():
    # shading normals that face a light their facet does not (and the other way round)
    scene = rt.load_scene("assets/scenes/meshes.json")
    image, stats = rt.render(scene, 40, 30)
    full, fstats = rt.render(scene, 40, 30, skip_back_lights=False)
    assert stats.shadow_rays_skipped > 0
    np.testing.assert_array_equal(image, full)


def _cutoff_scene(shading):
    """Low-reflectivity mirrors facing each other, a clear glass ball between them (many paths
    per sample share its budget), shininess 0 (full specular wherever lit) and a white sky
    that is the radiance bound: what is cut comes close to the half level (measured 0.493/255)."""
    mat = {"albedo": [0.9, 0.8, 0.7], "ka": 0.1, "kd": 0.3, "ks": 0.3, "shininess": 0, "reflectivity": 0.03}
    return parse_scene({
        "camera": {"position": [0, 0, 0.5], "look_at": [0, 0, -3], "vfov_deg": 70},
        "materials": {"m": mat, "glass": {"albedo": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "transparency": 1, "ior": 1.7}},
        "spheres": [{"center": [-1.02, 0, -3], "radius": 1, "material": "m"},
                    {"center": [1.02, 0, -3], "radius": 1, "material": "m"},
                    {"center": [0, 0.1, -1.2], "radius": 0.4, "material": "glass"},
                    {"center": [0, -101, -3], "radius": 100, "material": "m"}],
        "lights": [{"position": [0, 5, -3], "colour": [0.5, 0.5, 0.5]}, {"position": [0, 0, -2.9], "colour": [0.4, 0.4, 0.4]},
                   {"position": [3, 0.2, 1], "colour": [0.3, 0.3, 0.3]}],
        "sky": [1, 1, 1], "render": {"width": 48, "height": 36, "max_depth": 8, "shading": shading,
                                     "spp": 4, "pattern": "jittered"}})


@pytest.mark.parametrize("shading", ["article", "phong"])
def test_weight_cutoff_drops_less_than_half_a_level_per_sample(shading):
    scene = _cutoff_scene(shading)
    o, d = rt.primary_rays(scene.camera, 48, 36, 4, "jittered")
    cut, stats = rt.trace(scene, o, d)
    full, fstats = rt.trace(scene, o, d, cutoff=False)
    assert stats.paths_cut_by_weight > 100 and fstats.paths_cut_by_weight == 0
    dropped = full - cut                       # every contribution is >= 0: the cutoff only darkens
    assert dropped.min() >= -1e-12 and 0.4 / 255 < dropped.max() <= 0.5 / 255, (dropped.min(), dropped.max())
    scene.settings.cutoff = False              # the scene file's switch
    image, istats = rt.render(scene)
    assert istats.paths_cut_by_weight == 0
    np.testing.assert_allclose(image, full.reshape(36, 48, 4, 3).mean(axis=2), rtol=1e-12, atol=1e-15)


def test_shortcut_switches_reject_bad_values():
    scene = rt.load_scene(ARTICLE)
    with pytest.raises(ValueError, match="cutoff: expected True, False or None"):
        rt.render(scene, 4, 3, cutoff="no")
    with pytest.raises(ValueError, match="skip_back_lights: expected True, False or None"):
        rt.render(scene, 4, 3, skip_back_lights=0)


def _article_quadratic(o, d, centers, radii, t_min):
    """The article's intersectSphere and closestHit written out as its JavaScript does, every
    ray against every sphere: nearest t (inf on a miss) and the sphere index (-1)."""
    oc = o[:, None] - centers[None]                                  # (N, M, 3)
    a = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    b = 2 * (oc[..., 0] * d[:, None, 0] + oc[..., 1] * d[:, None, 1] + oc[..., 2] * d[:, None, 2])
    c = oc[..., 0] * oc[..., 0] + oc[..., 1] * oc[..., 1] + oc[..., 2] * oc[..., 2] - radii * radii
    D = b * b - 4 * a[:, None] * c
    s = np.sqrt(np.maximum(D, 0))
    t1, t2 = (-b - s) / (2 * a[:, None]), (-b + s) / (2 * a[:, None])
    t = np.where(t1 > t_min, t1, np.where(t2 > t_min, t2, np.inf))
    t[D < 0] = np.inf
    i = np.argmin(t, axis=1)                                         # first sphere wins a tie
    best = t[np.arange(len(t)), i]
    return best, np.where(np.isfinite(best), i, -1)


@pytest.mark.parametrize("shift", [0.0, 3e6])
def test_article_nearest_hit_is_the_articles_quadratic(shift):
    # The fused candidate pass (and, from the camera, the cones) must keep every pair the
    # article's quadratic hits, and the t must be the article's: near the camera, tiny,
    # grazing, from inside, and far from the origin (where the fused expansion
    # |o|^2 - 2 c.o + |c|^2 loses the digits the article's o - c keeps).
    import sys
    R = sys.modules["solutions.render"]
    rng = np.random.default_rng(11)
    cam = np.array([shift, 1.0, 1.0])
    centers = cam + np.array([[0.25, -0.1, -0.7], [0, 0, -0.06], [0.3, 0.2, -2], [-1, -1, -4], [0, -101, -5]])
    radii = np.array([0.65, 0.01, 0.5, 1.5, 100.0])
    scene = parse_scene({"camera": {"position": list(cam), "look_at": list(cam + [0, 0, -1])},
                         "spheres": [{"center": list(c), "radius": float(r)} for c, r in zip(centers, radii)],
                         "render": {"shading": "article", "offset": "fixed", "t_min": 0.001}})
    P = R._Prepared(scene)
    n = 6000
    d = rng.normal(size=(n, 3)) + [0, 0, -2]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    on = rng.integers(0, 5, n)                                  # origins on and just off the spheres
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    o = centers[on] + radii[on, None] * u * rng.choice([1.0, 1 + 1e-3, 1 - 1e-3, 0.5], n)[:, None]
    o[: n // 4] = cam                                           # a quarter from the camera, as general rays
    for origin, o_const in ((o, None), (np.broadcast_to(cam, (n, 3)), cam)):
        t_ref, i_ref = _article_quadratic(origin, d, centers, radii, 0.001)
        t, i = R._spheres_nearest(P, None if o_const is not None else np.ascontiguousarray(origin.T),
                                  np.ascontiguousarray(d.T), o_const)
        assert (i_ref >= 0).sum() > n // 4
        assert np.array_equal(i, i_ref), np.flatnonzero(i != i_ref)[:10]
        np.testing.assert_allclose(t, t_ref, rtol=1e-9, atol=0)


@pytest.mark.parametrize("shading", ["article", "phong"])
def test_mesh_bounding_box_test_drops_no_hit(shading, monkeypatch):
    # Rays that miss a mesh's box are not handed to its intersector. Against handing it every
    # ray: the meshes scene, plus a flat square (a box 1e-9 high, so its bounding box
    # is nearly flat) seen and lit at grazing angles, and a tiny box 0.05 from the camera.
    import json
    import sys
    R = sys.modules["solutions.render"]
    with open("assets/scenes/meshes.json") as fh:
        data = json.load(fh)
    data["meshes"] += [{"make": "box", "extents": [3, 1e-9, 3], "translate": [0, 0.02, 0]},
                       {"make": "box", "extents": [0.01, 0.01, 0.01], "rotate_deg": [30, 40, 0],
                        "translate": list(np.add(data["camera"]["position"], [0, 0, -0.05]))}]
    data["lights"].append({"position": [40, 0.03, 1], "colour": [1, 1, 1]})
    data["render"].update(width=40, height=30, shading=shading)
    scene = parse_scene(data)
    image, _ = rt.render(scene)
    monkeypatch.setattr(R, "_in_box", lambda m, o, d, t_min, t_max: np.arange(d.shape[1]))
    full, _ = rt.render(scene)
    np.testing.assert_array_equal(image, full)
