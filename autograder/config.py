"""Everything a course team tunes lives here: exercises per chapter, points, limits.

Points: every exercise has ``points``, spread over its cases by their ``weight`` (edge cases
weigh more); a case with several output fields earns the fraction of fields that are right
when ``partial`` is on. Hidden cases share the exercise's points with the public ones
(``hidden_share``). Chapter image checks have their own points.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES_DIR = ROOT / "assets" / "cases"
REFERENCE_DIR = ROOT / "assets" / "reference"
SCENES_DIR = ROOT / "assets" / "scenes"

PUBLIC_SEED = 20240601   # public random cases; the hidden seed comes from the instructor


@dataclass(frozen=True)
class Exercise:
    name: str
    chapter: str
    module: str                 # solutions.<module>
    outputs: tuple[str, ...]    # names of the returned fields, in order
    points: float = 10.0
    partial: bool = True        # per-field partial credit within a case
    prelude: tuple[str, ...] = ()  # dataclasses of its module the exercise may use
    uses: tuple[str, ...] = ()     # other exercises it may call: graded with their reference versions


@dataclass(frozen=True)
class ImageCheck:
    """Render ``scene`` with the reference pipeline (``solutions.render``), every exercise of the
    chapter replaced by the learner's, and compare with the reference render."""
    name: str
    scene: str                  # assets/scenes/<scene>
    settings: tuple = ()        # (key, value) overrides of the scene's render settings
    size: tuple[int, int] = (160, 120)
    points: float = 10.0
    tolerance: int = 2          # per channel, 8-bit levels
    min_fraction_ok: float = 0.995

    @property
    def reference(self) -> str:
        return f"grade_{self.name}.png"


@dataclass(frozen=True)
class Chapter:
    name: str
    exercises: tuple[str, ...]
    images: tuple[ImageCheck, ...] = ()
    hidden_share: float = 0.5   # fraction of each exercise's points on hidden cases


_E = Exercise
EXERCISES: dict[str, Exercise] = {e.name: e for e in [
    _E("pixel_samples", "01_rays", "camera", ("samples",)),
    _E("primary_rays", "01_rays", "camera", ("origins", "directions"), prelude=("Camera",), uses=("pixel_samples",)),
    _E("intersect_sphere_naive", "02_spheres", "sphere", ("t",), points=5),
    _E("intersect_sphere", "02_spheres", "sphere", ("t",)),
    _E("nearest_sphere", "02_spheres", "sphere", ("t", "index"), uses=("intersect_sphere", "intersect_sphere_naive")),
    _E("sphere_normals", "02_spheres", "sphere", ("normals",), points=5),
    _E("intersect_triangle_mt", "03_triangles", "triangle", ("t", "u", "v")),
    _E("intersect_triangle", "03_triangles", "triangle", ("t", "u", "v")),
    _E("triangle_normals", "03_triangles", "triangle", ("normals",), points=5),
    _E("interpolate_normals", "03_triangles", "triangle", ("normals",), points=5),
    _E("ambient", "04_phong", "shading", ("colour",), points=3),
    _E("phong", "04_phong", "shading", ("colour",)),
    _E("offset_fixed", "04_phong", "offset", ("points",), points=3),
    _E("offset_robust", "04_phong", "offset", ("points",)),
    _E("reflect", "05_reflection", "optics", ("directions",), points=5),
    _E("refract", "05_reflection", "optics", ("directions", "tir"), uses=("reflect",)),
    _E("fresnel_dielectric", "05_reflection", "optics", ("reflectance",)),
    _E("schlick", "05_reflection", "optics", ("reflectance",)),
    _E("safe_inverse", "06_bvh", "aabb", ("inverse",), points=5),
    _E("intersect_aabb", "06_bvh", "aabb", ("hit", "t_enter", "t_exit")),
    _E("build_bvh", "06_bvh", "bvh", ("bvh",), prelude=("BVH",)),
    _E("closest_hit", "06_bvh", "bvh", ("t", "prim", "u", "v", "stats"),
       prelude=("BVH", "TraversalStats"), uses=("safe_inverse", "intersect_aabb")),
    _E("any_hit", "06_bvh", "bvh", ("hit", "stats"), prelude=("BVH", "TraversalStats"),
       uses=("safe_inverse", "intersect_aabb", "closest_hit")),
]}

_PHONG = (("shading", "phong"), ("offset", "robust"))
IMAGE_CHECKS: dict[str, tuple[ImageCheck, ...]] = {
    "01_rays": (ImageCheck("01_article", "article.json", _PHONG),),
    "02_spheres": (ImageCheck("02_article", "article.json", _PHONG),),
    "03_triangles": (ImageCheck("03_meshes", "meshes.json"),),
    "04_phong": (ImageCheck("04_article", "article.json", _PHONG),),
    "05_reflection": (ImageCheck("05_glass", "glass.json", _PHONG),),
    "06_bvh": (ImageCheck("06_meshes", "meshes.json"),),
}
CHAPTERS: dict[str, Chapter] = {
    ch: Chapter(ch, tuple(e.name for e in EXERCISES.values() if e.chapter == ch), IMAGE_CHECKS.get(ch, ()))
    for ch in dict.fromkeys(e.chapter for e in EXERCISES.values())}


@dataclass(frozen=True)
class Limits:
    """Limits of the learner's sandboxed process. Time limits are ``relative_limit`` times what the
    course's version takes on the grading machine (measured at the start of a batch), and at
    least the ``*_timeout_s`` floors."""
    timeout_s: float = 10.0          # wall clock per exercise (all its public or hidden cases), at least
    relative_limit: float = 50.0     # ... and at least this many times the reference's time
    image_timeout_s: float = 30.0    # one render of an image check, at least
    image_relative_limit: float = 200.0
    cell_timeout_s: float = 3.0      # running one cell
    memory_mb: int = 2048            # cgroup memory (with tmpfs and memfds) and RLIMIT_AS
    max_tasks: int = 64              # processes and threads
    cpu_s: int = 1800                # CPU seconds of one worker process
    output_bytes: int = 8192         # captured stdout/stderr shown in feedback
    file_bytes: int = 64 * 2**20     # RLIMIT_FSIZE: biggest file the learner's process may write
    disk_bytes: int = 256 * 2**20    # size of its working folder (a tmpfs)
    max_restarts: int = 3            # after a crash, resume with the next case this often
    hidden_cases: int = 3            # random hidden batches per exercise


LIMITS = Limits()


def chapter_key(arg: str) -> str:
    """``"2"``, ``"02"`` or ``"02_spheres"`` -> ``"02_spheres"``."""
    for ch in CHAPTERS:
        if arg == ch or arg.zfill(2) == ch[:2]:
            return ch
    raise ValueError(f"unknown chapter {arg!r}; one of {', '.join(CHAPTERS)}")
