"""A large mosaic's heap (geoortho.mosaic.parallel.return_freed_memory): tile-sized buffers reused from tile to
tile (no page faults for each new one), arrays over the threshold given back when freed (bounded RSS)."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")

PROBE = r"""
import resource
import numpy as np
from geoortho.mosaic.parallel import FREED_MEMORY_THRESHOLD, return_freed_memory

return_freed_memory()


def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def rss_mb():
    with open("/proc/self/status") as f:
        return next(int(x.split()[1]) / 1024 for x in f if x.startswith("VmRSS"))


tile = 8 << 20  # a tile buffer: 8 MB, under the threshold
a = np.ones(tile, np.uint8)
del a
f0 = faults()
for _ in range(20):
    a = np.ones(tile, np.uint8)
    del a
reuse = faults() - f0
r0 = rss_mb()
b = np.ones(2 * FREED_MEMORY_THRESHOLD, np.uint8)
r1 = rss_mb()
del b
r2 = rss_mb()
print(reuse, r0, r1, r2)
"""


def test_tile_buffers_reused_and_large_arrays_returned():
    # numpy's huge pages off, so the page faults count each 4 kB page of a fresh mapping
    env = {**os.environ, "NUMPY_MADVISE_HUGEPAGE": "0"}
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         env=env).stdout.split()
    reuse, r0, r1, r2 = int(out[0]), *map(float, out[1:])
    # 20 fresh 8 MB buffers would fault 20 x 2048 pages in; reused from the heap they fault none
    assert reuse < 2048, f"{reuse} page faults for 20 reused 8 MB buffers"
    assert r1 - r0 > 50, "the 64 MB array was not touched"
    assert r2 - r0 < 16, f"RSS {r0:.0f} -> {r1:.0f} -> {r2:.0f} MB: the freed 64 MB array was kept"
