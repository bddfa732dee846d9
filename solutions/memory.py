"""Keep freed memory for reuse: the vectorised tracer allocates and frees many large arrays.

A wavefront step allocates arrays of a few MB and frees them; by default glibc hands such
blocks back to the system at once (``mmap``/``munmap`` and heap trimming), so the next step
page-faults the same amount in again. On the machines measured here that cost more than the
tracing itself (article scene: ~85 ms instead of ~28 ms; a 512x512 mesh traversal ~1.4x).
"""
from __future__ import annotations

_TUNED = False


def keep_freed_memory() -> None:
    """Raise glibc's mmap threshold to 32 MiB (its dynamic maximum anyway) and its trim
    threshold to 128 MiB, so at most that much freed memory stays resident for reuse.
    Process-wide, done once, and only on glibc; elsewhere a no-op. The renderer and
    :class:`solutions.accel.MeshIntersector` call it."""
    global _TUNED
    if _TUNED:
        return
    _TUNED = True
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 << 20)      # M_MMAP_THRESHOLD
        libc.mallopt(-1, 128 << 20)     # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass
