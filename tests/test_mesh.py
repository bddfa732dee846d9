"""Meshes: made here (watertight where claimed, deterministic), transformed, loaded through
trimesh from OBJ/PLY/STL/GLB, and bad files rejected with the file's name."""
from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from solutions.mesh import Mesh, from_trimesh, load_mesh, make_mesh, transform, vertex_normals

CLOSED = [("icosphere", dict(subdivisions=2), 320),
          ("icosphere", dict(frequency=3, radius=2.0), 180),
          ("bumpy_sphere", dict(subdivisions=3, seed=1), 1280),
          ("bumpy_sphere", dict(faces=1000), 980),
          ("box", dict(extents=(1, 2, 3)), 12),
          ("box", dict(segments=3), 108),
          ("torus", dict(), 1024),
          ("cylinder", dict(segments=12), 48)]


def as_trimesh(mesh: Mesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)


def canonical_triangles(mesh: Mesh, decimals: int = 5) -> np.ndarray:
    """Faces as corner coordinates, each rotated to start at its smallest corner (the winding
    is kept) and sorted: equal for the same surface whatever the vertex and face order."""
    tri = np.round(np.stack(mesh.triangles(), axis=1), decimals) + 0.0    # (F, 3, 3)
    keys = tri @ [1e6, 1e3, 1]
    start = np.argmin(keys, axis=1)
    rolled = np.stack([tri[np.arange(len(tri)), (start + k) % 3] for k in range(3)], axis=1)
    flat = rolled.reshape(len(tri), 9)
    return flat[np.lexsort(flat.T[::-1])]


@pytest.mark.parametrize("kind,params,faces", CLOSED, ids=[f"{c[0]}-{i}" for i, c in enumerate(CLOSED)])
def test_closed_meshes_are_watertight_outward_and_deterministic(kind, params, faces):
    mesh = make_mesh(kind, **params)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert len(mesh.faces) == faces
    tm = as_trimesh(mesh)
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0                                          # outward winding
    assert len(np.unique(mesh.faces, axis=0)) == faces
    again = make_mesh(kind, **params)
    np.testing.assert_array_equal(again.vertices, mesh.vertices)
    np.testing.assert_array_equal(again.faces, mesh.faces)
    n = mesh.vertex_normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-12)


def test_closed_form_sizes_and_shapes():
    box = make_mesh("box", extents=(1, 2, 3))
    assert np.isclose(as_trimesh(box).volume, 6.0)
    np.testing.assert_array_equal(box.vertices.min(0), [-0.5, -1, -1.5])
    sphere = make_mesh("icosphere", subdivisions=3, radius=2.0)
    np.testing.assert_allclose(np.linalg.norm(sphere.vertices, axis=1), 2.0, rtol=1e-14)
    assert np.all(np.sum(sphere.vertex_normals * sphere.vertices, 1) / 2 > 0.999)
    torus = make_mesh("torus", major_radius=1.0, minor_radius=0.25)
    rho = np.hypot(torus.vertices[:, 0], torus.vertices[:, 2])
    np.testing.assert_allclose(np.hypot(rho - 1.0, torus.vertices[:, 1]), 0.25, rtol=1e-14)
    cyl = make_mesh("cylinder", radius=0.5, height=3.0, segments=64)
    np.testing.assert_allclose(np.ptp(cyl.vertices, axis=0), [1.0, 3.0, 1.0], atol=1e-3)
    bumpy = make_mesh("bumpy_sphere", subdivisions=3, radius=1.0, amplitude=0.2, seed=0)
    r = np.linalg.norm(bumpy.vertices, axis=1)
    assert 0.8 <= r.min() < 0.97 and 1.03 < r.max() <= 1.2


def test_seeds_change_noise_and_faces_target():
    a, b = make_mesh("bumpy_sphere", seed=0), make_mesh("bumpy_sphere", seed=1)
    assert not np.allclose(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    for target in (1_000, 10_000):
        n = len(make_mesh("bumpy_sphere", faces=target).faces)
        assert abs(n - target) / target < 0.1
    start = time.perf_counter()
    big = make_mesh("bumpy_sphere", faces=100_000)
    assert time.perf_counter() - start < 2.0 and len(big.faces) == 100_820
    assert len(np.unique(np.sort(big.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)) \
        == 3 * len(big.faces) // 2                    # every edge shared by two faces (closed)


def test_terrain_is_open_seeded_heightfield_facing_up():
    t = make_mesh("terrain", n=16, size=4.0, height=0.5, seed=3)
    assert len(t.faces) == 2 * 16 ** 2 and len(t.vertices) == 17 ** 2
    assert not as_trimesh(t).is_watertight
    assert np.all(t.vertex_normals[:, 1] > 0)
    np.testing.assert_allclose([t.vertices[:, 0].min(), t.vertices[:, 0].max()], [-2, 2])
    assert np.ptp(t.vertices[:, 1]) > 0.05 and np.abs(t.vertices[:, 1]).max() <= 0.5
    np.testing.assert_array_equal(make_mesh("terrain", n=16, size=4.0, height=0.5, seed=3).vertices, t.vertices)
    assert not np.allclose(make_mesh("terrain", n=16, seed=4).vertices[:, 1], t.vertices[:, 1])


def test_make_mesh_rejects_unknown_kind_and_params():
    with pytest.raises(ValueError, match="teapot"):
        make_mesh("teapot")
    with pytest.raises(ValueError, match="radius_typo"):
        make_mesh("icosphere", radius_typo=2)
    with pytest.raises(ValueError, match="torus"):
        make_mesh("torus", minor_radius=2.0)


def test_vertex_normals_are_area_weighted():
    """Ground truth from a plain loop over faces, on a mesh where weighting matters."""
    vertices = np.array([[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 1], [1, 1, 3]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 4, 2]])
    expected = np.zeros((5, 3))
    for f in faces:
        a, b, c = vertices[f]
        for k in f:
            expected[k] += np.cross(b - a, c - a)          # = 2 * area * unit normal
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_normals(vertices, faces), expected, rtol=1e-14)
    unused = vertex_normals(np.vstack([vertices, [9, 9, 9]]), faces)
    np.testing.assert_array_equal(unused[-1], 0)


def test_triangles_are_face_corners():
    box = make_mesh("box")
    v0, v1, v2 = box.triangles()
    assert v0.shape == (12, 3)
    np.testing.assert_array_equal(v1, box.vertices[box.faces[:, 1]])
    with pytest.raises(ValueError, match="faces"):
        Mesh(box.vertices, box.faces + 100)


def test_transform_closed_form():
    box = make_mesh("box")
    moved = transform(box, scale=2.0, rotate_deg=(0, 0, 90), translate=(1, 2, 3))
    x = np.array([0.5, -0.5, -0.5])                    # a corner of the unit box
    i = np.flatnonzero(np.all(box.vertices == x, axis=1))[0]
    np.testing.assert_allclose(moved.vertices[i], [1 + 1, 2 + 1, 3 - 1], atol=1e-15)  # x -> y
    assert box.vertices[i].tolist() == x.tolist()      # the input is untouched
    # XYZ order: about x first, then z; (0, 1, 0) -> x 90 -> (0, 0, 1) -> z 90 -> (0, 0, 1)
    p = Mesh(np.array([[0, 1.0, 0], [1, 0, 0], [0, 0, 1]]), np.array([[0, 1, 2]]))
    np.testing.assert_allclose(transform(p, rotate_deg=(90, 0, 90)).vertices,
                               [[0, 0, 1], [0, 1, 0], [1, 0, 0]], atol=1e-15)


def test_transform_carries_normals_and_keeps_winding_outward():
    sphere = make_mesh("icosphere", subdivisions=2)
    for scale in (1.5, (1, 2, 3), (-1, 1, 1), (-1, -2, 0.5)):
        t = transform(sphere, scale=scale, rotate_deg=(10, 20, 30), translate=(1, 0, 0))
        assert as_trimesh(t).volume > 0
        if np.ndim(scale) == 0:       # similarity: same as recomputing the area-weighted normals
            np.testing.assert_allclose(t.vertex_normals, vertex_normals(t.vertices, t.faces), atol=1e-12)
        centred = t.vertices - t.vertices.mean(0)
        assert np.all(np.sum(t.vertex_normals * centred, 1) > 0)
    with pytest.raises(ValueError, match="scale"):
        transform(sphere, scale=(1, 0, 1))


# --- loading ---------------------------------------------------------------------------------

@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
@pytest.mark.parametrize("kind,params", [("torus", dict(major_segments=12, minor_segments=6)),
                                         ("bumpy_sphere", dict(subdivisions=2, seed=2)),
                                         ("terrain", dict(n=6))])
def test_round_trip_through_files(tmp_path, ext, kind, params):
    mesh = make_mesh(kind, **params)
    path = tmp_path / f"{kind}.{ext}"
    as_trimesh(mesh).export(str(path))
    loaded = load_mesh(str(path))
    assert loaded.vertices.dtype == np.float64 and loaded.faces.dtype == np.int64
    assert len(loaded.faces) == len(mesh.faces) and len(loaded.vertices) == len(mesh.vertices)
    np.testing.assert_allclose(canonical_triangles(loaded), canonical_triangles(mesh), atol=2e-5)
    assert as_trimesh(loaded).is_watertight == as_trimesh(mesh).is_watertight
    np.testing.assert_allclose(np.linalg.norm(loaded.vertex_normals, axis=1), 1, atol=1e-12)


def test_scene_is_concatenated_with_transforms(tmp_path):
    box, sphere = make_mesh("box"), make_mesh("icosphere", subdivisions=1)
    scene = trimesh.Scene()
    scene.add_geometry(as_trimesh(box), node_name="box")
    scene.add_geometry(as_trimesh(sphere), node_name="ball",
                       transform=trimesh.transformations.translation_matrix([5, 0, 0]))
    path = tmp_path / "two.glb"
    scene.export(str(path))
    loaded = load_mesh(path)
    assert len(loaded.faces) == 12 + 80
    np.testing.assert_allclose(loaded.vertices.max(0), [6, 1, 1], atol=1e-6)


def test_from_trimesh():
    tm = trimesh.creation.box(extents=(1, 2, 3))
    mesh = from_trimesh(tm)
    np.testing.assert_array_equal(mesh.vertices, tm.vertices)
    np.testing.assert_array_equal(mesh.faces, tm.faces)
    assert mesh.vertex_normals.shape == mesh.vertices.shape
    with pytest.raises(TypeError):
        from_trimesh(np.zeros((3, 3)))


@pytest.mark.parametrize("name,content", [
    ("missing.obj", None),
    ("empty.obj", b""),
    ("points_only.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ("garbage.ply", b"this is not a ply file\n\x00\x01\x02"),
    ("garbage.glb", b"glTF\x02\x00\x00\x00junk"),
    ("empty.stl", b""),
    ("mesh.unknownext", b"v 0 0 0\n"),
])
def test_bad_files_raise_value_error_naming_the_file(tmp_path, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        load_mesh(str(path))


@pytest.mark.parametrize("vertices, faces, error, words", [
    ([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], ValueError, "vertices: contains NaN"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0.9, 1.2, 2.7]], ValueError, "faces: indices must be whole"),
    ([[0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], TypeError, "vertices: cannot be read"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]], ValueError, "faces: indices must be in [0, 3)"),
    ([["a", "b", "c"]], [[0, 0, 0]], TypeError, "vertices: expected numbers"),
])
def test_bad_mesh_arrays_are_named(vertices, faces, error, words):
    with pytest.raises(error, match=words.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        Mesh(vertices, faces)


def test_meshes_are_immutable_copies():
    """A mesh owns read-only copies: editing the caller's arrays, or the mesh's, cannot make a
    BVH or a renderer cache built from it stale."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    m = Mesh(v, [[0, 1, 2]])
    v[0] = 5.0
    assert m.vertices[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        m.vertices[0] = 1.0
    with pytest.raises(AttributeError):
        m.vertices = v
    assert v.flags.writeable    # the caller's array is left alone


@pytest.mark.parametrize("kind, params, words", [
    ("icosphere", {"radius": -1}, "radius must be > 0"),
    ("icosphere", {"radius": 0}, "radius must be > 0"),
    ("icosphere", {"radius": float("nan")}, "radius must be finite"),
    ("icosphere", {"subdivisions": 2.7}, "subdivisions must be a whole number"),
    ("icosphere", {"radius": "x"}, "radius must be a number"),
    ("cylinder", {"radius": float("nan")}, "radius must be finite"),
    ("terrain", {"size": 0}, "size must be > 0"),
    ("box", {"extents": (1, 2)}, "extents must be one number or three"),
    ("torus", {"major_segments": 3.5}, "major_segments must be a whole number"),
])
def test_bad_make_mesh_parameters_are_named(kind, params, words):
    with pytest.raises(ValueError, match=words):
        make_mesh(kind, **params)


def test_good_make_mesh_parameters_still_build():
    assert len(make_mesh("box", extents=2).faces) == 12
    assert len(make_mesh("terrain", n=4, height=-0.2).faces) == 32      # a negative height is a valley
    assert len(make_mesh("icosphere", subdivisions=2.0).faces) == 320
