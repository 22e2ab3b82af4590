"""Full-resolution seams from the coarse seam grid's: refined block by block in a corridor around them.

When the seam grid is decimated (factor ``f > 1``), its seams are only ``f`` pixels accurate. Each block of
``seam_block`` mosaic pixels that a coarse seam crosses is refined on its own: every ortho labelled in the block (plus
a margin of context) is read by window at full resolution and balanced, its features computed with the seam grid's
normalization, and the seam labels are moved by the same alpha-expansion graph cut as on the seam grid, within
``f + 2`` pixels of the upsampled coarse seam (the corridor). Pixels of the margin are fixed at the upsampled coarse
labels, so neighbouring blocks meet where the coarse seam crosses their border. Blocks are fixed on the mosaic grid
(they do not depend on the render tile size), so the full-resolution labels, written to a temporary tiled raster,
are the same however the mosaic is rendered.

Memory per worker: the block and its margin, plus every ortho labelled in it on its own footprint within
the block (not one block per ortho).
"""

from __future__ import annotations

import threading

import numpy as np
import rasterio
from rasterio.windows import Window

from . import seams as _seams
from .arrays import labels_in
from .distance import nearest_indices
from .engine import read_patch
from .inputs import GDAL_IO

#: Passes of alpha-expansion moves over a block's labels. The coarse seams are already a local minimum, and the
#: corridor is a few pixels wide: one pass moves them to the full-resolution optimum but for a few pixels (a second
#: changed 4 254 of the 24 Mpx case's 23.8 M index pixels, its truth RMSE the same 1.557 DN, its seam visibility
#: 0.386 DN with it, 0.382 without) for a fifth of the refinement's time.
REFINE_CYCLES = 1


class _Closed:
    closed = True

    def close(self):
        pass


class LabelRaster:
    """Full-resolution seam labels in a tiled temporary GeoTIFF (``label + 1``, 0 where no image is valid).

    Written block by block from one thread (:meth:`write`), then read by window from any thread (:meth:`read`,
    one dataset handle per thread).
    """

    def __init__(self, path: str, grid):
        self.path = path
        self.shape = tuple(grid.shape)
        self._w = rasterio.open(path, "w", driver="GTiff", width=grid.width, height=grid.height, count=1,
                                crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), transform=grid.transform,
                                dtype="uint16", tiled=True, blockxsize=256, blockysize=256,
                                compress="deflate", BIGTIFF="IF_SAFER")
        self._local = threading.local()
        self._readers = []
        self._lock = threading.Lock()

    def __getstate__(self):
        """A finished raster pickles as its path and shape (for a plan sent to another process)."""
        if not self._w.closed:
            raise TypeError("a LabelRaster still being written cannot be pickled")
        return {"path": self.path, "shape": self.shape}

    def __setstate__(self, state):
        self.path, self.shape = state["path"], state["shape"]
        self._w = _Closed()
        self._local = threading.local()
        self._readers = []
        self._lock = threading.Lock()

    def write(self, r0: int, c0: int, labels: np.ndarray):
        with GDAL_IO:
            self._w.write((labels + 1).astype(np.uint16)[None],
                          window=Window(c0, r0, labels.shape[1], labels.shape[0]))

    def finish(self):
        with GDAL_IO:
            self._w.close()

    def read(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        ds = getattr(self._local, "ds", None)
        if ds is None:
            ds = rasterio.open(self.path)
            self._local.ds = ds
            with self._lock:
                self._readers.append(ds)
        with GDAL_IO:
            return ds.read(1, window=Window(c0, r0, c1 - c0, r1 - r0)).astype(np.int32) - 1

    def close(self):
        if not self._w.closed:
            self._w.close()
        with self._lock:
            for ds in self._readers:
                ds.close()
            self._readers.clear()
        self._local = threading.local()


def blocks(plan_, size: int) -> list[tuple]:
    """``(row_off, col_off, rows, cols, has_seam)`` of every refinement block of ``size`` pixels, row by row."""
    grid, f = plan_.grid, plan_.factor
    edge = _seams.label_boundaries(plan_.labels)
    out = []
    for t in grid.tiles(size):
        rows, cols = t.grid.shape
        r0, c0 = t.row_off // f, t.col_off // f
        r1, c1 = -(-(t.row_off + rows) // f), -(-(t.col_off + cols) // f)
        has = bool(edge[max(0, r0 - 1):r1 + 1, max(0, c0 - 1):c1 + 1].any())
        out.append((t.row_off, t.col_off, rows, cols, has))
    return out


def _nadir_up(ly: _seams.Layer, rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
    """A seam-grid layer's nadir cost at mosaic rows ``rr // f`` and columns ``cc // f`` (nearest, finite)."""
    r = np.clip(rr - ly.row_off, 0, ly.shape[0] - 1)
    c = np.clip(cc - ly.col_off, 0, ly.shape[1] - 1)
    nadir = ly.nadir.take(r, axis=0).take(c, axis=1)  # nadir[r[:, None], c[None, :]], by two 1-D takes
    bad = ~np.isfinite(nadir)
    if bad.all():
        return np.full(nadir.shape, 10.0, np.float32)
    if bad.any():  # pixels valid at full resolution only (footprint edges): the nearest finite value
        idx = nearest_indices(bad)
        nadir = nadir[idx[0], idx[1]]
    return nadir.astype(np.float32)


def refine_block(orthos, plan_, config, block) -> np.ndarray:
    """Full-resolution labels of one block ``(row_off, col_off, rows, cols, has_seam)`` (int32, -1 outside)."""
    row_off, col_off, rows, cols, has_seam = block
    grid, f = plan_.grid, plan_.factor
    if not has_seam:
        return plan_.upsampled(row_off, col_off, row_off + rows, col_off + cols)
    m = 2 * f + 4
    r0, c0 = max(0, row_off - m), max(0, col_off - m)
    r1, c1 = min(grid.height, row_off + rows + m), min(grid.width, col_off + cols + m)
    labels = plan_.upsampled(r0, c0, r1, c1)
    rr, cc = np.arange(r0, r1) // f, np.arange(c0, c1) // f
    present = set(labels_in(labels))  # np.unique's labels >= 0, by one counting pass
    layers = []
    for s in orthos.overlapping(r0, c0, r1 - r0, c1 - c0):
        if s.index not in present:
            continue
        # each ortho on its own footprint within the block: memory grows with the block, not the number of orthos
        patch = read_patch(orthos, plan_, s.index, r0, c0, r1, c1)
        if patch is not None:
            data, valid, (pr, pc) = patch
            nadir = _nadir_up(plan_.layer(s.index), rr[pr:pr + valid.shape[0]], cc[pc:pc + valid.shape[1]])
            layers.append(_seams.Layer(s.index, pr, pc, data, valid, nadir))
    if len(layers) < 2:
        return labels[row_off - r0:row_off - r0 + rows, col_off - c0:col_off - c0 + cols]
    _seams.compute_features(layers, scale=plan_.feature_scale)
    for ly in layers:
        ly.data = None  # the features carry what the cut needs
    labels = _seams.valid_or(labels, layers, _seams.initial_labels(layers, labels.shape))
    hag = None if plan_.hag is None else np.ascontiguousarray(plan_.hag.take(rr, axis=0).take(cc, axis=1))
    band = _seams.seam_band(labels, _seams.coverage_count(layers, labels.shape), f + 2.0)
    core = np.zeros(labels.shape, bool)
    core[row_off - r0:row_off - r0 + rows, col_off - c0:col_off - c0 + cols] = True
    band &= core  # the margin stays at the coarse labels: neighbouring blocks meet there
    if band.any():
        labels = _seams.cut(labels, layers, hag, band, config.weights, cycles=REFINE_CYCLES)
    return labels[row_off - r0:row_off - r0 + rows, col_off - c0:col_off - c0 + cols]
