"""Keep freed memory for reuse: the vectorised tracer allocates and frees many large arrays.

A wavefront step allocates arrays of a few MB and frees them; by default glibc hands such
blocks back to the system at once (``mmap``/``munmap`` and heap trimming), so the next step
page-faults the same amount in again. Measured here on the article scene (median of 21
renders, a fresh process each way): 13.4 ms with this tuning against 17.8 ms without, and
18.6 against 25.0 ms in a busier spell. The BVH traversal does not need it: it works on
slices small enough for glibc to reuse (512x512 rays on 260k triangles: no consistent change).
"""
from __future__ import annotations

_TUNED = False


def keep_freed_memory() -> None:
    """Raise glibc's mmap threshold to 32 MiB (its dynamic maximum anyway) and its trim
    threshold to 128 MiB, so at most that much freed memory stays resident for reuse.
    Process-wide, done once, and only on glibc; elsewhere a no-op. The renderer calls it."""
    global _TUNED
    if _TUNED:
        return
    _TUNED = True
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 << 20)      # M_MMAP_THRESHOLD
        libc.mallopt(-1, 128 << 20)     # M_TRIM_THRESHOLD
    except (ImportError, OSError, AttributeError):  # no ctypes (a sandbox), no glibc: keep the defaults
        pass
