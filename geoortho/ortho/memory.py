"""Process memory tuning for the tile loop.

The engine allocates and frees arrays of a few megabytes per tile. With glibc's defaults each such array is mapped
and unmapped at every allocation and its pages are faulted in (and zeroed) again each time, which costs about a third
of a run. :func:`keep_freed_memory` raises glibc's mmap and trim thresholds (to 64 MB and 256 MB) once per process,
so freed tile buffers are reused; peak memory is unchanged. Elsewhere than Linux/glibc it does nothing.
"""

from __future__ import annotations

def keep_freed_memory():
    """Ask glibc to keep freed tile buffers (see the module docstring); idempotent, never raises."""
    global _MALLOC_TUNED
    if _MALLOC_TUNED:
        return
    _MALLOC_TUNED = True
    try:
        import ctypes
        import ctypes.util
        import sys

        if not sys.platform.startswith("linux"):
            return
        try:
            libc = ctypes.CDLL("libc.so.6")  # glibc's soname; find_library would fork ldconfig to find it
        except OSError:
            libc = ctypes.CDLL(ctypes.util.find_library("c"))
        m_trim_threshold, m_mmap_threshold = -1, -3
        libc.mallopt(m_mmap_threshold, 64 << 20)
        libc.mallopt(m_trim_threshold, 256 << 20)
    except Exception:  # not glibc: nothing to tune
        pass


_MALLOC_TUNED = False
