"""Tiles on a thread pool, results in order, and a progress line on standard error.

The mosaic's per-tile work (windowed GDAL reads, numpy, OpenCV pyramids, SciPy distance transforms and max-flow)
releases the GIL for most of its time, so threads share the cores without copying tiles between processes. At most
twice as many tiles as workers are in flight, so memory is bounded by the tile size whatever the mosaic's size.
"""

from __future__ import annotations

import collections
import contextlib
import concurrent.futures as cf
import os
import sys
import time

from ..errors import ConfigError


#: glibc's mmap and trim thresholds for a large mosaic (see :func:`return_freed_memory`), and its arena limit.
FREED_MEMORY_THRESHOLD = 32 << 20
ARENA_MAX = 2


def return_freed_memory():
    """Bound a large mosaic's heap (RSS bounded by the tiles in flight on a thread pool); never raises.

    glibc raises its mmap threshold as large blocks are freed, after which tile-sized arrays come from per-thread
    arenas that fragment and keep growing with the number of tiles. Fixed thresholds stop that: arrays under 32 MB
    come from the heap and are reused from tile to tile, larger ones are mapped and returned when freed, and a free
    top of the heap over 32 MB is given back; at most two arenas (the tile threads share them: numpy's allocations
    are few and large, so they hardly contend). A threshold of 256 kB, used before, kept every tile array in its
    own mapping, and re-faulting its zeroed pages at each allocation was half of a large mosaic's CPU (system time
    6.8 s of 13 on 9 Mpx; 1.1 s with these settings, the same peak RSS). (:func:`geoortho.ortho.memory.
    keep_freed_memory` is the ortho engine's choice, for its speed; the last one called wins for the process.)
    """
    try:
        import ctypes

        if not sys.platform.startswith("linux"):
            return
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold, m_arena_max = -1, -3, -8
        libc.mallopt(m_mmap_threshold, FREED_MEMORY_THRESHOLD)
        libc.mallopt(m_trim_threshold, FREED_MEMORY_THRESHOLD)
        libc.mallopt(m_arena_max, ARENA_MAX)
    except Exception:  # not glibc: nothing to tune
        pass


def n_workers(workers: int | None) -> int:
    """``workers`` threads, default the number of CPUs this process may use."""
    if workers is None:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except (AttributeError, OSError):
            return max(1, os.cpu_count() or 1)
    workers = int(workers)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}", field="workers")
    return workers


_CONTROLLER = []


def _blas_limited():
    """BLAS limited to one thread while tiles run on several (one scan of the process's libraries per process:
    :class:`threadpoolctl.ThreadpoolController` finds them, which alone is 30-60 ms)."""
    if not _CONTROLLER:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")


def ordered_map(fn, items, workers: int, limit_blas: bool = True):
    """``fn(item)`` for every item, on ``workers`` threads, yielded in the items' order.

    One item, or one worker, runs in the calling thread (nothing to share the cores with). ``limit_blas``: BLAS
    held to one thread meanwhile (False for work that calls no BLAS, such as reads: the limit's first use costs
    20-60 ms)."""
    items = list(items)
    if workers == 1 or len(items) <= 1:
        for it in items:
            yield fn(it)
        return
    # parallelism is over tiles: BLAS thread pools would only fight the tile threads for the cores
    with (_blas_limited() if limit_blas else contextlib.nullcontext()):
        pending = collections.deque()
        with cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="geoortho-mosaic") as pool:
            try:
                for it in items:
                    pending.append(pool.submit(fn, it))
                    if len(pending) >= 2 * workers:
                        yield pending.popleft().result()
                while pending:
                    yield pending.popleft().result()
            finally:
                for f in pending:
                    f.cancel()


class StderrProgress:
    """``progress(stage, done, total)`` as a line on standard error.

    On a terminal the line is rewritten in place; otherwise (a log file, a pipe) one plain line is printed per
    tile, at most one every ``every_s`` seconds besides each stage's first and last.
    """

    def __init__(self, name: str = "geoortho mosaic", stream=None, every_s: float = 2.0):
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = every_s
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = {}
        self.last = 0.0

    def __call__(self, stage: str, done: int, total: int):
        now = time.monotonic()
        t0 = self.t0.setdefault(stage, now)
        final = done >= total
        if not (final or done == 0 or self.tty or now - self.last >= self.every_s):
            return
        self.last = now
        pct = 100 * done / max(total, 1)
        eta = ""
        if 0 < done < total:
            eta = f", {(now - t0) * (total - done) / done:.0f} s left"
        unit = "blocks" if stage == "seams" else "tiles"
        line = f"{self.name}: {stage} {pct:5.1f}% ({done}/{total} {unit}{eta})"
        if self.tty:
            self.stream.write("\r" + line.ljust(72) + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
