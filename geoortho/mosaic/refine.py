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
from .arrays import grown_box, labels_in
from .distance import nearest_indices
from .engine import read_patch
from .reads import GDAL_IO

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

    #: The temporary raster's codec: ZSTD at level 1 writes labels six times faster than DEFLATE (and reads them a
    #: third faster), smaller still; DEFLATE where GDAL was built without ZSTD.
    CODEC = dict(compress="zstd", zstd_level=1)
    FALLBACK_CODEC = dict(compress="deflate")

    def __init__(self, path: str, grid):
        self.path = path
        self.shape = tuple(grid.shape)
        profile = dict(driver="GTiff", width=grid.width, height=grid.height, count=1,
                       crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), transform=grid.transform, dtype="uint16",
                       tiled=True, blockxsize=256, blockysize=256, BIGTIFF="IF_SAFER")
        try:
            self._w = rasterio.open(path, "w", **profile, **self.CODEC)
        except rasterio.errors.RasterioError:  # no ZSTD in this GDAL (any other failure fails again below)
            self._w = rasterio.open(path, "w", **profile, **self.FALLBACK_CODEC)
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
    out = (slice(row_off - r0, row_off - r0 + rows), slice(col_off - c0, col_off - c0 + cols))
    if len(layers) < 2:
        return labels[out]
    labels = _seams.valid_or(labels, layers, lambda: _seams.initial_labels(layers, labels.shape))
    band = _seams.seam_band(labels, _seams.coverage_count(layers, labels.shape), f + 2.0)
    core = np.zeros(labels.shape, bool)
    core[out] = True
    band &= core  # the margin stays at the coarse labels: neighbouring blocks meet there
    if not band.any():
        return labels[out]
    # the cut reads the corridor's pixels and their neighbours only: features and graphs on its bounding box
    box = grown_box(band, CROP_PX, 2)
    (a0, a1), (b0, b1) = ((b.start, b.stop) for b in box)
    sub = [ly for ly in (_cropped(ly, a0, b0, a1, b1) for ly in layers) if ly is not None]
    _seams.compute_features(sub, scale=plan_.feature_scale)
    for ly in sub:
        ly.data = None  # the features carry what the cut needs
    hag = None if plan_.hag is None else \
        np.ascontiguousarray(plan_.hag.take(rr[a0:a1], axis=0).take(cc[b0:b1], axis=1))
    labels[box] = corridor_cut(labels[box].copy(), sub, hag, band[box], config.weights, f + 2.0)
    return labels[out]


#: Context kept around the corridor's bounding box: the cut reads the features of the corridor's neighbours
#: (1 pixel), and a feature reads the pixels 1 pixel around it (its Sobel gradient and the validity's erosion, whose
#: border differs at an array's edge), so the features there are those of the whole block. Even, so that the crop
#: keeps the block's 2 x 2 cells for :func:`corridor_cut`'s coarse step.
CROP_PX = 4


def _cropped(ly: _seams.Layer, a0: int, b0: int, a1: int, b1: int):
    """A layer (data, valid, nadir) on the rows ``a0:a1``, columns ``b0:b1`` of its label array, or None."""
    h, w = ly.shape
    i0, j0 = max(a0, ly.row_off), max(b0, ly.col_off)
    i1, j1 = min(a1, ly.row_off + h), min(b1, ly.col_off + w)
    if i1 <= i0 or j1 <= j0:
        return None
    sl = (slice(i0 - ly.row_off, i1 - ly.row_off), slice(j0 - ly.col_off, j1 - ly.col_off))
    return _seams.Layer(ly.index, i0 - a0, j0 - b0, np.ascontiguousarray(ly.data[(slice(None),) + sl]),
                        np.ascontiguousarray(ly.valid[sl]), np.ascontiguousarray(ly.nadir[sl]))


#: Corridor half-widths (pixels) from which :func:`corridor_cut` first solves on a grid twice as coarse, and the
#: half-width of the full-resolution band it then refines (the seam grid's banded cut,
#: :func:`geoortho.mosaic.seams.optimize_labels`, does the same with these numbers).
HALVED_FROM_PX = 12.0
NARROW_PX = 3.0


def corridor_cut(labels, layers, hag, band, weights, half_width_px: float) -> np.ndarray:
    """The labels moved by graph cut within ``band`` (the corridor, ``half_width_px`` on either side of the
    upsampled coarse seam); pixels outside it keep their labels.

    A wide corridor (a seam grid decimated 10 times or more) is cut in two steps, as the seam grid's own banded cut
    is: first on a grid twice as coarse (2 x 2 means of the features, a quarter of the pixels; the nadir weight
    doubled as there), then at full resolution within ``NARROW_PX`` of the seams found there (inside the corridor).
    Each graph is then about a quarter of the corridor's: at a factor of 12 the refinement's cuts take half the
    time, for seams as good against the truth (``benchmarks/mosaic.py --scene large``).
    """
    if half_width_px < HALVED_FROM_PX or min(labels.shape) < 8:
        return _seams.cut(labels, layers, hag, band, weights, cycles=REFINE_CYCLES)
    coarse, clab, chag, cw = _seams.halved(labels, layers, hag, weights)
    # a coarse pixel moves only when its four pixels may (the margin stays fixed)
    pb = np.zeros((2 * clab.shape[0], 2 * clab.shape[1]), bool)
    pb[:labels.shape[0], :labels.shape[1]] = band
    cband = pb[0::2, 0::2] & pb[0::2, 1::2] & pb[1::2, 0::2] & pb[1::2, 1::2]
    if cband.any():
        clab = _seams.cut(clab, coarse, chag, cband, cw, cycles=REFINE_CYCLES)
    moved = np.where(band, _seams.valid_or(_seams.doubled(clab, labels.shape), layers, labels), labels)
    narrow = band & _seams.seam_band(moved, _seams.coverage_count(layers, labels.shape), NARROW_PX)
    if not narrow.any():
        return moved
    return _seams.cut(moved, layers, hag, narrow, weights, cycles=REFINE_CYCLES)
