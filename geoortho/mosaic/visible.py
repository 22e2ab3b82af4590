"""True-ortho mosaics: the orthos' quality layers (occlusion flag, view angle) used by the mosaic.

An ortho made with ``geoortho ortho --occlusion mask --quality Q`` has its hidden ground masked, and ``Q`` says, per
pixel, whether the sensor saw the ground (band ``occluded``) and at what angle off nadir (band ``view_angle_deg``;
:mod:`geoortho.ortho.quality`). The ortho names ``Q`` in its ``GEOORTHO_QUALITY`` tag (a path relative to the
ortho's folder), so the mosaic finds it by itself (``quality_layers="auto"``, the default), or is given the files
(one per ortho, in order, None for none). With the layers the mosaic

- prefers visible, near-nadir sources: the nadir cost of each source on the seam grid is its view angle / 45
  (:func:`geoortho.mosaic.seams.view_angle_nadir_cost`), unless sensor models were given, and the ground within
  :data:`NEAR_HIDDEN_PX` mosaic pixels of a source's hidden area costs :data:`NEAR_HIDDEN_COST` more (the edge of
  an occlusion, where a roof's lean may still show, is taken from another image wherever one sees it, and from
  this one where none other does); the hidden ground itself is invalid in a masked ortho, so other images fill it;
- marks the pixels that some ortho covers but no image sees (hidden in every ortho that covers them) with their own
  code in the source-index layer, :func:`unseen_code` (254 for a uint8 index, 65534 for uint16; nodata, 255 or
  65535, stays "outside every ortho"), and counts them (the mosaic result's ``seen_by_no_image``).

Nothing here writes files; shapes are ``(rows, cols)`` on the mosaic grid or its decimated seam grid.
"""

from __future__ import annotations

import os

import numpy as np
import rasterio
import rasterio.errors
from rasterio.enums import Resampling
from rasterio.warp import reproject
from rasterio.windows import Window

from ..errors import ConfigError, InputFileError
from ..grid import GeoGrid
from .inputs import OrthoSource
from .reads import GDAL_IO

#: The ortho tag naming its quality file (relative to the ortho's folder).
TAG = "GEOORTHO_QUALITY"
#: Ground this close (mosaic pixels) to a source's hidden area is taken from another source where one sees it:
#: its nadir cost is raised by NEAR_HIDDEN_COST (the cost of a view angle of 45 degrees is 1).
NEAR_HIDDEN_PX = 2
NEAR_HIDDEN_COST = 4.0


def _bands() -> tuple:
    """The quality file's band names (:data:`geoortho.ortho.quality.BANDS`), imported when a quality file is read
    (importing :mod:`geoortho.ortho` loads the whole ortho engine, which a mosaic without quality layers never uses)."""
    from ..ortho.quality import BANDS

    return BANDS


def _band(name: str) -> int:
    """1-based band of the quality file holding ``name``."""
    return _bands().index(name) + 1


def unseen_code(index_nodata: int) -> int:
    """The source-index value of a pixel some ortho covers but no image sees (one below the index's nodata)."""
    return int(index_nodata) - 1


class QualitySource:
    """One ortho's quality file, placed on the mosaic grid as its ortho is: an
    :class:`~geoortho.mosaic.inputs.OrthoSource` of its own (the same per-thread, least-recently-used handles), read
    under the run's GDAL lock (:data:`geoortho.mosaic.reads.GDAL_IO`) as the orthos are."""

    def __init__(self, path: str, ortho):
        try:
            ds = rasterio.open(path)
        except rasterio.errors.RasterioError as exc:
            raise InputFileError(f"cannot read quality layers ({' '.join(str(exc).split())})", path=path) from None
        self.src = OrthoSource(ortho.index, path, ds, ds.count, ortho.aligned, ortho.row_off, ortho.col_off,
                               ortho.rows, ortho.cols)
        self.path, self.index = path, ortho.index
        self.aligned, self.row_off, self.col_off = ortho.aligned, ortho.row_off, ortho.col_off
        self.rows, self.cols = ortho.rows, ortho.cols

    @property
    def dataset(self):
        """The dataset opened first (metadata only; reads go through a thread's handle)."""
        return self.src.dataset

    def close(self):
        self.src.close()

    def read(self, band: int, window: GeoGrid, row_off=None, col_off=None, *, full_grid=None,
             resampling=Resampling.nearest) -> np.ndarray:
        """Band ``band`` on ``window`` (float32, NaN where the ortho has no source pixel or outside the file)."""
        rows, cols = window.shape
        out = np.full((rows, cols), np.nan, np.float32)
        if self.aligned and row_off is not None and full_grid is not None \
                and window.resolution == full_grid.resolution:
            r0, c0 = max(row_off, self.row_off), max(col_off, self.col_off)
            r1 = min(row_off + rows, self.row_off + self.rows)
            c1 = min(col_off + cols, self.col_off + self.cols)
            if r1 > r0 and c1 > c0:
                win = Window(c0 - self.col_off, r0 - self.row_off, c1 - c0, r1 - r0)
                out[r0 - row_off:r1 - row_off, c0 - col_off:c1 - col_off] = self._guard(
                    lambda: self.src.handle().read(band, window=win, out_dtype=np.float32))
            return out
        self._guard(lambda: reproject(rasterio.band(self.src.handle(), band), out, dst_transform=window.transform,
                                      dst_crs=rasterio.crs.CRS.from_wkt(window.crs.to_wkt()), dst_nodata=np.nan,
                                      resampling=resampling))
        return out

    def _guard(self, fn):
        try:
            with GDAL_IO:
                return fn()
        except rasterio.errors.RasterioError as exc:
            raise InputFileError(f"cannot read quality layers ({' '.join(str(exc).split())})",
                                 path=self.path) from None


class QualitySet:
    """The quality layers of a mosaic's orthos (``sources[i]`` for ortho ``i``, or None); closes its files."""

    def __init__(self, sources: list):
        self.sources = sources

    def __bool__(self):
        return any(q is not None for q in self.sources)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        for q in self.sources:
            if q is not None:
                q.close()

    @property
    def paths(self) -> list:
        return [None if q is None else q.path for q in self.sources]


def discover(ortho_path: str, dataset) -> str | None:
    """The quality file an ortho names in its :data:`TAG` (None when it names none or the file is gone)."""
    rel = dataset.tags().get(TAG)
    if not rel:
        return None
    path = os.path.join(os.path.dirname(os.path.abspath(ortho_path)), rel)
    return path if os.path.isfile(path) else None


def open_quality(orthos, spec="auto") -> QualitySet:
    """The quality layers of ``orthos`` (an :class:`~geoortho.mosaic.inputs.OrthoSet`).

    Parameters
    ----------
    spec : "auto", "none", None or sequence
        ``"auto"``: the files the orthos name (:func:`discover`); ``"none"``/None: no layers; a sequence: one
        path (or None) per ortho, in input order.
    """
    sources = orthos.sources
    if spec is None or (isinstance(spec, str) and spec == "none"):
        paths = [None] * len(sources)
    elif isinstance(spec, str) and spec == "auto":
        paths = [discover(s.path, s.dataset) for s in sources]
    elif isinstance(spec, (str, os.PathLike)):
        raise ConfigError(f"quality_layers must be 'auto', 'none' or one path per ortho, got {os.fspath(spec)!r}",
                          field="quality_layers")
    else:
        paths = [None if p is None else os.fspath(p) for p in spec]
        if len(paths) != len(sources):
            raise ConfigError(f"{len(paths)} quality files for {len(sources)} orthos: give one per ortho (None for "
                              "none)", field="quality_layers")
    out = []
    try:
        for s, p in zip(sources, paths):
            out.append(None if p is None else _checked(QualitySource(_exists(p), s), s))
    except BaseException:
        QualitySet([q for q in out if q is not None]).close()
        raise
    return QualitySet(out)


def _exists(path):
    if not os.path.isfile(path):
        raise InputFileError("no such quality file", path=path, field="quality_layers")
    return path


def _checked(q: QualitySource, ortho) -> QualitySource:
    """A quality file must be the layers of its ortho: the bands of :data:`geoortho.ortho.quality.BANDS`, on the
    ortho's grid."""
    ds, o = q.dataset, ortho.dataset
    try:
        bands = _bands()
        if tuple(ds.descriptions[:len(bands)]) != bands:
            raise InputFileError(f"is not a quality file (bands {ds.descriptions}, expected {bands})", path=q.path,
                                 field="descriptions")
        if (ds.width, ds.height) != (o.width, o.height) or ds.crs != o.crs \
                or not ds.transform.almost_equals(o.transform):
            raise InputFileError(f"is not on the grid of its ortho {ortho.path} ({ds.width} x {ds.height} px vs "
                                 f"{o.width} x {o.height})", path=q.path, field="grid")
    except BaseException:
        q.close()
        raise
    return q


def seam_layer(quality: QualitySet, index: int, window: GeoGrid, row_off: int, col_off: int, factor: int,
               *, with_angle: bool):
    """``(nadir, near)`` of source ``index`` on a window of the seam grid: its view-angle nadir cost (None when
    ``with_angle`` is False) and where the ground is near its hidden area (:func:`near_hidden_cost`).

    Returns None when the source has no quality layers.
    """
    q = quality.sources[index]
    if q is None:
        return None
    full = None if factor != 1 else window  # aligned reads need the window on the mosaic grid itself
    occ = q.read(_band("occluded"), window, row_off, col_off, full_grid=full, resampling=Resampling.average)
    hidden = np.nan_to_num(occ, nan=0.0) > 0
    reach = max(1, int(np.ceil(NEAR_HIDDEN_PX / factor)))
    from scipy import ndimage  # only for quality layers: the mosaic's default path imports no SciPy

    near = ndimage.binary_dilation(hidden, iterations=reach) if hidden.any() else hidden
    nadir = None
    if with_angle:
        va = q.read(_band("view_angle_deg"), window, row_off, col_off, full_grid=full, resampling=Resampling.average)
        va = np.where(np.isfinite(va), va, 90.0)  # no layer value: the ortho has no pixel there
        nadir = (va / 45.0).astype(np.float32)
    return nadir, near


def near_hidden_cost(nadir: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The nadir cost raised by :data:`NEAR_HIDDEN_COST` where the ground is near the source's hidden area."""
    return (nadir + np.float32(NEAR_HIDDEN_COST) * near).astype(np.float32)


def mark_unseen(quality: QualitySet, grid: GeoGrid, row_off: int, col_off: int, valid: np.ndarray,
                index: np.ndarray, code: int) -> int:
    """Write ``code`` into ``index`` (rows, cols) where no source is valid but some ortho's ground is hidden;
    returns how many pixels."""
    rows, cols = valid.shape
    window = grid.window(row_off, col_off, rows, cols)
    hidden = np.zeros(valid.shape, bool)
    for q in quality.sources:
        if q is None or not _meets(q, row_off, col_off, rows, cols):
            continue
        hidden |= q.read(_band("occluded"), window, row_off, col_off, full_grid=grid) == 1
    unseen = hidden & ~valid
    index[unseen] = code
    return int(np.count_nonzero(unseen))


def _meets(q, row_off, col_off, rows, cols) -> bool:
    return not (row_off >= q.row_off + q.rows or row_off + rows <= q.row_off
                or col_off >= q.col_off + q.cols or col_off + cols <= q.col_off)


def unseen_summary(unseen_px: int, covered_px: int, code: int, grid_px: int) -> dict:
    """The mosaic result's ``seen_by_no_image``: pixels, their share of the pixels some ortho covers, the code."""
    return {"pixels": int(unseen_px), "share": float(unseen_px / covered_px) if covered_px else 0.0,
            "share_of_grid": float(unseen_px / grid_px) if grid_px else 0.0, "index_code": int(code)}
