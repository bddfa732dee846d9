"""Scene files: the article's scene as the article writes it, and clear errors for bad files."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from solutions.scene import SceneError, load_scene, parse_scene

ARTICLE = "assets/scenes/article.json"
SCENES = ["article.json", "glass.json", "meshes.json", "shadow_large.json", "shadow_small.json"]


@pytest.mark.parametrize("name", SCENES)
def test_shipped_scenes_load(name):
    scene = load_scene(f"assets/scenes/{name}")
    assert scene.lights and (len(scene.sphere_radii) or scene.meshes)


def test_article_scene_is_the_articles():
    s = load_scene(ARTICLE)
    # values copied from the article's section 8
    np.testing.assert_array_equal(s.sphere_centers, [[0, 0, -5], [-2.5, 0, -6], [2.5, 0, -6], [0, -101, -5]])
    np.testing.assert_array_equal(s.sphere_radii, [1, 1, 1, 100])
    mats = [s.materials[i] for i in s.sphere_materials]
    assert [m.shininess for m in mats] == [40, 80, 120, 10]
    assert [m.reflectivity for m in mats] == [0.3, 0.0, 0.9, 0.0]
    assert [m.ks for m in mats] == [0.4, 0.6, 0.9, 0.1]
    np.testing.assert_array_equal(mats[0].albedo, [0.9, 0.2, 0.2])
    np.testing.assert_array_equal([l.position for l in s.lights], [[5, 8, -2], [-4, 3, -4]])
    np.testing.assert_array_equal([l.colour for l in s.lights], [[1, 0.95, 0.85], [0.3, 0.4, 0.8]])
    np.testing.assert_array_equal(s.sky, [0.05, 0.08, 0.13])
    cam = s.camera
    np.testing.assert_array_equal(cam.position, [0, 1, 1])
    np.testing.assert_allclose(cam.forward, np.array([0, -0.1, -1]) / math.sqrt(1.01), rtol=0, atol=1e-16)
    np.testing.assert_array_equal(cam.right, [1, 0, 0])
    np.testing.assert_array_equal(cam.up, [0, 1, 0])
    assert cam.tan_half_fov == math.tan(math.pi / 4)         # JS Math.tan(Math.PI / 4) gives the same double
    st = s.settings
    assert (st.width, st.height, st.max_depth, st.shading, st.offset, st.t_min) == (400, 300, 4, "article", "fixed", 0.001)


def _article_dict():
    with open(ARTICLE) as f:
        return json.load(f)


def _error(mutate, source="a.json"):
    d = _article_dict()
    mutate(d)
    with pytest.raises(SceneError) as e:
        parse_scene(d, source=source)
    return str(e.value)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("camera"), "a.json: camera: missing (required)"),
    (lambda d: d.update(lights2=[]), "a.json: lights2: unknown key (did you mean 'lights'?)"),
    (lambda d: d["spheres"][2].update(radius=-1), "a.json: spheres[2].radius: must be > 0, got -1"),
    (lambda d: d["spheres"][1].update(radius="big"), "a.json: spheres[1].radius: expected a number, got a string"),
    (lambda d: d["spheres"][0].update(radius=True), "a.json: spheres[0].radius: expected a number, got a boolean"),
    (lambda d: d["spheres"][0].update(material="rde"), "a.json: spheres[0].material: unknown material 'rde' (did you mean 'red'?)"),
    (lambda d: d["spheres"][3].update(centre=[0, 0, 0]), "a.json: spheres[3].centre: unknown key (did you mean 'center'?)"),
    (lambda d: d["spheres"][0].update(center=[0, 0]), "a.json: spheres[0].center: expected a list of 3 numbers, got a list of 2"),
    (lambda d: d["spheres"][0].pop("radius"), "a.json: spheres[0].radius: missing (required)"),
    (lambda d: d["spheres"][0]["center"].__setitem__(1, float("nan")), "a.json: spheres[0].center[1]: must be a finite number, got nan"),
    (lambda d: d["lights"][1].update(color=[1, 1, 1]), "a.json: lights[1].color: unknown key (did you mean 'colour'?)"),
    (lambda d: d["materials"]["red"].update(reflectivity=1.5), "a.json: materials.red.reflectivity: must be <= 1, got 1.5"),
    (lambda d: d["materials"]["blue"].pop("albedo"), "a.json: materials.blue.albedo: missing (required)"),
    (lambda d: d["render"].update(shading="fancy"), "a.json: render.shading: must be one of 'article', 'phong', got 'fancy'"),
    (lambda d: d["render"].update(spp=2), "a.json: render.spp: pattern 'grid' needs a square number of samples, got 2"),
    (lambda d: d["render"].update(width=0), "a.json: render.width: must be >= 1, got 0"),
    (lambda d: d["render"].update(width=12.5), "a.json: render.width: expected an integer"),
    (lambda d: d["camera"].pop("tan_half_fov"), "a.json: camera.tan_half_fov: missing"),
    (lambda d: d["camera"].update(forward=[0, 0, 0]), "a.json: camera.forward: must not be the zero vector"),
    (lambda d: d.update(spheres={}), "a.json: spheres: expected a list [...], got an object"),
    (lambda d: d.update(sky=[0.1, -0.2, 0]), "a.json: sky[1]: must be >= 0, got -0.2"),
    (lambda d: d["render"].update(cutoff="no"), "a.json: render.cutoff: expected true or false, got a string"),
    (lambda d: d["render"].update(skip_back_lights=0), "a.json: render.skip_back_lights: expected true or false, got a number"),
    (lambda d: d["render"].update(skip_backlights=False), "a.json: render.skip_backlights: unknown key (did you mean 'skip_back_lights'?)"),
])
def test_scene_errors_name_file_and_key(mutate, message):
    assert _error(mutate).startswith(message)


def test_non_finite_number_in_file(tmp_path):
    text = Path(ARTICLE).read_text().replace('"radius": 100', '"radius": Infinity')
    p = tmp_path / "inf.json"
    p.write_text(text)
    with pytest.raises(SceneError, match=r"inf.json: spheres\[3\].radius: must be a finite number, got inf"):
        load_scene(str(p))


def test_file_level_errors(tmp_path):
    with pytest.raises(SceneError, match="nope.json: no such scene file"):
        load_scene(str(tmp_path / "nope.json"))
    p = tmp_path / "broken.json"
    p.write_text('{"camera": {,}}')
    with pytest.raises(SceneError, match="broken.json: invalid JSON at line 1 column 13"):
        load_scene(str(p))
    p.write_text("[1, 2]")
    with pytest.raises(SceneError, match="broken.json: expected an object"):
        load_scene(str(p))


def test_look_at_camera():
    s = parse_scene({"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "vfov_deg": 90}})
    np.testing.assert_allclose(s.camera.forward, [0, 0, -1])
    assert s.camera.tan_half_fov == pytest.approx(1.0)
    with pytest.raises(SceneError, match="x: camera.vfov_deg: must be > 0"):
        parse_scene({"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "vfov_deg": 0}}, source="x")
    with pytest.raises(SceneError, match="x: camera.tan_half_fov: unknown key"):
        parse_scene({"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "tan_half_fov": 1}}, source="x")


# --- meshes ---------------------------------------------------------------------------------

def _mesh_scene(mesh):
    return {"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
            "materials": {"m": {"albedo": [1, 1, 1]}}, "meshes": [mesh]}


def test_make_mesh_with_transform():
    s = parse_scene(_mesh_scene({"make": "box", "extents": [2, 2, 2], "scale": 0.5,
                                 "translate": [10, 0, 0], "material": "m"}))
    v = s.meshes[0].mesh.vertices
    np.testing.assert_allclose(v.min(axis=0), [9.5, -0.5, -0.5])
    np.testing.assert_allclose(v.max(axis=0), [10.5, 0.5, 0.5])
    assert len(s.meshes[0].mesh.faces) == 12 and s.meshes[0].material == 0
    s = parse_scene(_mesh_scene({"make": "box", "rotate_deg": [0, 0, 90], "extents": [2, 1, 1]}))
    np.testing.assert_allclose(np.ptp(s.meshes[0].mesh.vertices, axis=0), [1, 2, 1], atol=1e-12)


def test_mesh_file_relative_to_scene(tmp_path):
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "tet.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                                            "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(_mesh_scene({"file": "m/tet.obj", "translate": [0, 0, -2]})))
    s = load_scene(str(scene))
    assert len(s.meshes[0].mesh.faces) == 4
    np.testing.assert_allclose(s.meshes[0].mesh.vertices[:, 2].min(), -2)


@pytest.mark.parametrize("mesh, message", [
    ({"file": "missing.obj"}, "meshes[0].file: no such mesh file 'missing.obj'"),
    ({"file": "garbage.obj"}, "meshes[0].file: cannot use mesh"),
    ({"make": "teapot"}, "meshes[0]: make_mesh: unknown kind 'teapot'"),
    ({"make": "box", "sides": 3}, "meshes[0]: make_mesh('box'): unknown parameter(s) ['sides']"),
    ({"make": "box", "extents": "big"}, "meshes[0].extents: expected a finite number or list of numbers"),
    ({"file": "x.obj", "make": "box"}, "meshes[0]: needs exactly one of 'file' or 'make'"),
    ({"file": "x.obj", "subdivisions": 2}, "meshes[0].subdivisions: unknown key"),
    ({"make": "box", "scale": 0}, "meshes[0].scale: must not be zero"),
    ({"make": "box", "material": "nope"}, "meshes[0].material: unknown material 'nope'"),
])
def test_mesh_errors(tmp_path, mesh, message):
    (tmp_path / "garbage.obj").write_text("this is not a mesh\n")
    p = tmp_path / "s.json"
    p.write_text(json.dumps(_mesh_scene(mesh)))
    with pytest.raises(SceneError) as e:
        load_scene(str(p))
    assert str(e.value).startswith(f"{p}: {message}")


def test_deeply_nested_json_is_a_scene_error(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match="nested too deeply"):
        load_scene(p)


def test_render_size_zero_is_an_error_not_the_default():
    from solutions.render import render
    scene = parse_scene({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0], "vfov_deg": 45}})
    with pytest.raises(ValueError, match="must be positive"):
        render(scene, 0, 0)
    with pytest.raises(ValueError):
        render(scene, 8, 6, spp=0)


def test_shortcut_switches_default_on_and_read_from_the_file():
    d = _article_dict()
    assert (load_scene(ARTICLE).settings.cutoff, load_scene(ARTICLE).settings.skip_back_lights) == (True, True)
    d["render"].update(cutoff=False, skip_back_lights=False)
    st = parse_scene(d).settings
    assert (st.cutoff, st.skip_back_lights) == (False, False)
