"""Tiles on a thread pool, results in order, and a progress line on standard error.

The mosaic's per-tile work (windowed GDAL reads, numpy, OpenCV pyramids, SciPy distance transforms and max-flow)
releases the GIL for most of its time, so threads share the cores without copying tiles between processes. At most
twice as many tiles as workers are in flight, so memory is bounded by the tile size whatever the mosaic's size.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import os
import sys
import time

from ..errors import ConfigError


def return_freed_memory():
    """Ask glibc to give freed tile buffers back to the system (bounded RSS on a thread pool); never raises.

    glibc raises its mmap threshold as large blocks are freed, after which tile-sized arrays come from per-thread
    arenas that fragment and keep growing with the number of tiles; a fixed 256 kB threshold keeps every array of
    that size in its own mapping, returned when freed. (:func:`geoortho.ortho.memory.keep_freed_memory` is the
    opposite choice, for the ortho engine's speed; the last one called wins for the process.)
    """
    try:
        import ctypes

        if not sys.platform.startswith("linux"):
            return
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        libc.mallopt(m_mmap_threshold, 256 << 10)
        libc.mallopt(m_trim_threshold, 1 << 20)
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


def ordered_map(fn, items, workers: int):
    """``fn(item)`` for every item, on ``workers`` threads, yielded in the items' order.

    One item, or one worker, runs in the calling thread (nothing to share the cores with)."""
    items = list(items)
    if workers == 1 or len(items) <= 1:
        for it in items:
            yield fn(it)
        return
    # parallelism is over tiles: BLAS thread pools would only fight the tile threads for the cores
    with _blas_limited():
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
