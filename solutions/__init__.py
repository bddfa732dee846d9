"""solutions: the reference ray tracer of the course, one module per idea.

=============  ===========================================================
``camera``     pinhole camera, primary rays, anti-aliasing patterns
``sphere``     ray-sphere: textbook quadratic and robust form
``triangle``   ray-triangle: Moller-Trumbore and watertight
``mesh``       meshes through trimesh, and meshes made here
``shading``    Phong: ambient, diffuse, specular
``offset``     where secondary rays start (shadow acne and leaks)
``optics``     reflection, refraction, Fresnel, Schlick
``aabb``       ray-box slab tests
``bvh``        bounding volume hierarchy: build and traversal
``accel``      brute force or BVH, whichever a mesh needs
``memory``     keeping freed memory for reuse (fewer page faults while rendering)
``scene``      scene files
``render``     Whitted tracing of a scene
``image``      PNG in and out, image comparison
``written``    a learner release's graded exercises: the learner's own, or ``NotWritten``
=============  ===========================================================

Quick start (the example scenes are in the repository's ``assets/scenes``; an installed copy
has none, so build a scene from a dict with :func:`parse_scene`, same format)::

    import solutions as rt
    scene = rt.load_scene("assets/scenes/article.json")
    image, stats = rt.render(scene)
    rt.save_png("article.png", image)

    scene = rt.parse_scene({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0],
                                       "vfov_deg": 45},
                            "meshes": [{"make": "torus"}], "lights": [{"position": [2, 3, 4]}]})
"""
from .camera import Camera, from_basis, look_at, pixel_samples, primary_rays
from .image import compare_images, encode_png, load_png, save_png, to_uint8
from .mesh import Mesh, load_mesh, make_mesh
from .render import RenderStats, render, render_file, trace
from .scene import Scene, SceneError, load_scene, parse_scene
from .written import NotWritten

__all__ = [
    "Camera", "from_basis", "look_at", "pixel_samples", "primary_rays",
    "compare_images", "encode_png", "load_png", "save_png", "to_uint8",
    "Mesh", "load_mesh", "make_mesh",
    "RenderStats", "render", "render_file", "trace",
    "Scene", "SceneError", "load_scene", "parse_scene",
    "NotWritten",
]
__version__ = "0.1.0"
