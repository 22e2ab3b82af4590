"""The mosaic engine: plan the seams on a bounded seam grid, then render the mosaic tile by tile.

Memory stays bounded whatever the mosaic's size:

- the *seam grid* is the mosaic grid decimated by the smallest integer factor that keeps it under
  ``max_seam_pixels`` pixels; balancing statistics, seam labels, the DSM's height above ground and the seam
  optimization all live there (exact seams at full resolution for mosaics up to that size);
- the mosaic is rendered in tiles of ``tile_size`` pixels, each read with a halo wide enough for its blend, so a
  tile's pixels do not depend on the tiling.

Nothing here writes files; :mod:`geoortho.mosaic.runner` does.

Per-tile use, for a caller that schedules the tiles itself (what :func:`geoortho.mosaic.mosaic` does on a thread
pool)::

    with open_orthos(paths) as oset:                       # inputs.open_orthos
        p = plan(oset, config, dsm=dsm)                    # once: seam grid, balance, seams
        if p.factor > 1:                                   # seams refined at full resolution, once
            p.store = runner.refine_seams(oset, p, config, output)
        for row_off, col_off, rows, cols in render_tiles(oset.grid.shape, config.tile_size):
            data, index = render_tile(oset, p, row_off, col_off, rows, cols, config.blend_options)
            # data: float32 (bands, rows, cols); index: int32 source of each pixel, -1 outside

Tiles are independent given the plan: rendered in any order, on any thread or process, they give the same pixels.
A :class:`Plan` pickles (its refined labels as the label raster's path), so another process renders tiles with its
own ``open_orthos(paths)`` (the same grid) and the unpickled plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import rasterio
from rasterio.enums import Resampling
from rasterio.warp import reproject

from ..errors import ConfigError, InputFileError
from ..grid import GeoGrid
from . import balance as _balance
from . import seams as _seams
from . import visible as _visible
from .arrays import labels_in, zero_invalid
from .blend import BlendOptions, blend
from .inputs import OrthoSet, decimated
from .parallel import n_workers, ordered_map
from .reads import reads_unlocked
from .vector import labels_from_polygons
from .viewangle import view_angle_deg


@dataclass(frozen=True)
class MosaicConfig:
    """Options of a mosaic.

    Attributes
    ----------
    blend : {"none", "feather", "multiband"}
    feather_width_px : float
        Feather width across seams, mosaic pixels.
    levels : int
        Multiband pyramid levels.
    balance : {"none", "gain"}
        Per-image, per-band gain and offset from all overlaps.
    seams : {"cut", "nadir"}
        ``cut`` optimizes seams by graph cut; ``nadir`` keeps the most-nadir partition.
    band_m : float, optional
        How far (ground units) seams may move from the most-nadir partition; default 48 seam-grid pixels.
    ground_window_m : float
        Opening window for the DSM's ground, a little larger than the largest building (ground units).
    max_seam_pixels : int
        Size cap of the seam grid, counted over the mosaic and every ortho's footprint on it (what the seam grid
        holds in memory); above it the grid is decimated and its seams refined at full resolution block by block.
    tile_size : int
        Render tile size, mosaic pixels (a tile and its blending halo per overlapping ortho are in memory per
        worker).
    seam_block : int
        Side of the blocks (mosaic pixels) in which seams found on a decimated seam grid are refined at full
        resolution; fixed on the mosaic grid, so the seams do not depend on ``tile_size``.
    threads : int, optional
        Threads rendering tiles and refining seams; default the number of CPUs.
    view_angle_band : int, optional
        1-based band of every ortho holding its view angle off nadir in degrees; used for the nadir preference
        and left out of the mosaic.
    weights : seams.SeamWeights
    """

    blend: str = "multiband"
    feather_width_px: float = 16.0
    levels: int = 5
    balance: str = "gain"
    seams: str = "cut"
    band_m: float | None = None
    ground_window_m: float = 40.0
    max_seam_pixels: int = 4_000_000
    tile_size: int = 512
    seam_block: int = 1024
    threads: int | None = None
    view_angle_band: int | None = None
    weights: _seams.SeamWeights = field(default_factory=_seams.SeamWeights)

    def __post_init__(self):
        BlendOptions(self.blend, self.feather_width_px, self.levels)
        if self.balance not in ("none", "gain"):
            raise ConfigError(f"balance must be none or gain, got {self.balance!r}")
        if self.seams not in ("cut", "nadir"):
            raise ConfigError(f"seams must be cut or nadir, got {self.seams!r}")
        if self.max_seam_pixels < 1024:
            raise ConfigError(f"max_seam_pixels must be >= 1024, got {self.max_seam_pixels}")
        if self.tile_size < 16:
            raise ConfigError(f"tile_size must be >= 16, got {self.tile_size}")
        if self.seam_block < 64:
            raise ConfigError(f"seam_block must be >= 64, got {self.seam_block}")
        if self.threads is not None and int(self.threads) < 1:
            raise ConfigError(f"threads must be >= 1, got {self.threads}", field="threads")
        if self.band_m is not None and not self.band_m > 0:
            raise ConfigError(f"band_m must be > 0, got {self.band_m}")
        if not self.ground_window_m > 0:
            raise ConfigError(f"ground_window_m must be > 0, got {self.ground_window_m}")

    @property
    def blend_options(self) -> BlendOptions:
        return BlendOptions(self.blend, self.feather_width_px, self.levels)


@dataclass
class Plan:
    """Everything decided on the seam grid before rendering."""

    grid: GeoGrid
    seam_grid: GeoGrid
    factor: int
    layers: list
    correction: _balance.Correction
    labels: np.ndarray
    hag: np.ndarray | None
    bands: list[int]
    feature_scale: float = 1.0
    store: object = None  # full-resolution labels (refine.LabelRaster) once refined

    def layer(self, index):
        return self.layers[index]

    def upsampled(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """The seam grid's labels on rows ``r0:r1``, columns ``c0:c1`` of the mosaic grid (nearest)."""
        f = self.factor
        if f == 1:
            return self.labels[r0:r1, c0:c1].copy()
        # two 1-D takes: labels[rows[:, None], cols[None, :]], several times faster
        return self.labels.take(np.arange(r0, r1) // f, axis=0).take(np.arange(c0, c1) // f, axis=1)

    def labels_window(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """Full-resolution seam labels of a window (refined ones when the seams were refined)."""
        if self.store is not None:
            return self.store.read(r0, c0, r1, c1)
        return self.upsampled(r0, c0, r1, c1)


def _spans(n: int, size: int) -> list[tuple[int, int]]:
    """``(offset, length)`` pieces of ``size`` covering ``n``; a last piece under half a size joins the one before."""
    spans = [(o, min(size, n - o)) for o in range(0, n, size)]
    if len(spans) > 1 and spans[-1][1] < size / 2:
        (o, a), (_, b) = spans[-2], spans[-1]
        spans[-2:] = [(o, a + b)]
    return spans


def render_tiles(shape, size: int) -> list[tuple[int, int, int, int]]:
    """Render tiles ``(row_off, col_off, rows, cols)`` of ``size`` pixels, row by row.

    A last row or column of tiles narrower than half a tile joins its neighbour (tiles of at most 1.5 ``size``),
    which saves that sliver's blending halo: a 530 x 763 mosaic is one tile at 512, not four.
    """
    return [(r, c, h, w) for r, h in _spans(shape[0], size) for c, w in _spans(shape[1], size)]


def seam_factor(grid: GeoGrid, max_pixels: int, sources=()) -> int:
    """Smallest integer decimation that brings the seam grid under ``max_pixels``.

    Counted over what the seam grid holds: the mosaic grid itself and every source's footprint on it.
    """
    def size(f):
        n = (-(-grid.shape[0] // f)) * (-(-grid.shape[1] // f))
        return n + sum((-(-s.rows // f) + 1) * (-(-s.cols // f) + 1) for s in sources)

    f = max(1, math.ceil(math.sqrt(size(1) / max_pixels)))
    while f > 1 and size(f - 1) <= max_pixels:
        f -= 1
    while size(f) > max_pixels:
        f += 1
    return f


def _output_bands(orthos: OrthoSet, config: MosaicConfig) -> list[int]:
    bands = list(range(orthos.count))
    if config.view_angle_band is not None:
        k = int(config.view_angle_band) - 1
        if not 0 <= k < orthos.count:
            raise ConfigError(f"view_angle_band {config.view_angle_band} is not a band of the orthos "
                              f"(they have {orthos.count})")
        bands.remove(k)
        if not bands:
            raise ConfigError("the orthos have no band left besides the view-angle band")
    return bands


def read_layers(orthos: OrthoSet, seam_grid: GeoGrid, factor: int, config: MosaicConfig, bands, models=None,
                dsm=None, quality=None):
    """Every source on its footprint window of the seam grid (block averages when decimated).

    The nadir preference comes from, in order: ``models[i]`` (a sensor model: view angle off nadir, heights from
    ``dsm`` on the seam grid when given), the source's quality layers (``quality``, :mod:`.visible`: their view
    angle, and a higher cost near the source's hidden area), the view-angle band, or the
    distance to the footprint's centre.

    The sources are read on ``config.threads`` threads (:func:`~.reads.reads_unlocked`: nothing of the mosaic's
    is open for writing yet), in order, at most two per thread in flight; the rest (sensor models, quality layers)
    runs in the calling thread.
    """
    def box(s):
        r0, c0 = s.row_off // factor, s.col_off // factor
        return (r0, c0, min(seam_grid.height, -(-(s.row_off + s.rows) // factor)),
                min(seam_grid.width, -(-(s.col_off + s.cols) // factor)))

    def read(s):
        r0, c0, r1, c1 = box(s)
        with reads_unlocked():
            return orthos.read_decimated(s, r0, c0, r1 - r0, c1 - c0, factor)

    layers = []
    for s, (data, valid) in zip(orthos.sources, ordered_map(read, orthos.sources, n_workers(config.threads),
                                                                  limit_blas=False)):
        r0, c0, r1, c1 = box(s)
        win = seam_grid.window(r0, c0, r1 - r0, c1 - c0)
        if not valid.any():
            raise InputFileError("has no valid pixel", path=s.path)
        model = None if models is None else models[s.index]
        seen = None if not quality else _visible.seam_layer(quality, s.index, win, r0, c0, factor,
                                                                with_angle=model is None)
        if model is not None:
            h = None if dsm is None else dsm[r0:r1, c0:c1]
            nadir = _seams.view_angle_nadir_cost(view_angle_deg(model, win, height_m=h))
        elif seen is not None:
            nadir = seen[0]
        elif config.view_angle_band is not None:
            nadir = _seams.view_angle_nadir_cost(data[int(config.view_angle_band) - 1])
        else:
            nadir = _seams.footprint_nadir_cost(valid)
        if seen is not None:
            nadir = _visible.near_hidden_cost(nadir, seen[1])
        layers.append(_seams.Layer(s.index, r0, c0, np.ascontiguousarray(data[bands]), valid, nadir))
    return layers


def read_dsm(path, grid: GeoGrid) -> np.ndarray:
    """A DSM warped (bilinear) onto ``grid``; NaN where it has no data. Heights in metres, any vertical datum."""
    out = np.full(grid.shape, np.nan, np.float32)
    try:
        with rasterio.open(path) as ds:
            if ds.crs is None:
                raise InputFileError("DSM has no CRS", path=path, field="crs")
            if ds.count != 1:
                raise InputFileError(f"the raster has {ds.count} bands; a DSM has one band of heights", path=path,
                                     field="count")
            reproject(rasterio.band(ds, 1), out, dst_transform=grid.transform,
                      dst_crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), dst_nodata=np.nan,
                      resampling=Resampling.bilinear)
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(f"cannot read DSM ({' '.join(str(exc).split())})", path=path) from None
    if not np.isfinite(out).any():
        raise InputFileError("DSM does not cover the mosaic", path=path)
    return out


def _fix_labels(labels, layers):
    """Labels valid everywhere.

    Pixels left without a polygon, or labelled with an image that is invalid there, go to the most-nadir valid
    image among those that have polygons, and only where none of those is valid to the most-nadir of the others
    (so deleting an image's polygon removes the image wherever another one sees the ground).
    """
    ok = np.zeros(labels.shape, bool)
    for ly in layers:
        sl = ly.slices()
        ok[sl] |= (labels[sl] == ly.index) & ly.valid
    named = set(np.unique(labels[labels >= 0]).tolist())
    first = _seams.initial_labels([ly for ly in layers if ly.index in named], labels.shape)
    rest = _seams.initial_labels([ly for ly in layers if ly.index not in named], labels.shape)
    fallback = np.where(first >= 0, first, rest)
    return np.where(ok, labels, fallback).astype(np.int32)


def plan(orthos: OrthoSet, config: MosaicConfig, *, dsm=None, seamlines: dict | None = None, models=None,
         quality=None, layers=None) -> Plan:
    """Balance and seams on the seam grid.

    Parameters
    ----------
    orthos : OrthoSet
    config : MosaicConfig
    dsm : path-like, optional
        DSM for the height-above-ground seam cost.
    seamlines : dict, optional
        ``label -> list of polygons`` (mosaic CRS) to use instead of computing seams; gaps and pixels where the
        named image is invalid fall back to the most-nadir image.
    models : list, optional
        One sensor model (or None) per ortho, in input order: the nadir preference becomes each model's view angle.
    quality : visible.QualitySet, optional
        The orthos' quality layers: visible, near-nadir sources preferred (:func:`read_layers`).
    layers : list, optional
        What :func:`read_layers` gives for these orthos on this plan's seam grid, read elsewhere (the batch job reads
        them in parallel tasks); used as they are.
    """
    grid = orthos.grid
    factor = seam_factor(grid, config.max_seam_pixels, orthos.sources)
    sgrid = decimated(grid, factor)
    bands = _output_bands(orthos, config)
    if models is not None and len(models) != len(orthos.sources):
        raise ConfigError(f"{len(models)} sensor models for {len(orthos.sources)} orthos: give one per ortho")
    dsm_grid = read_dsm(dsm, sgrid) if dsm is not None else None
    if layers is None:
        layers = read_layers(orthos, sgrid, factor, config, bands, models=models, dsm=dsm_grid, quality=quality)
    nb = len(bands)
    if config.balance == "gain" and len(layers) > 1:
        corr = _balance.solve(_balance.overlap_samples(layers), len(layers), nb)
    else:
        corr = _balance.Correction.identity(len(layers), nb)
    for ly in layers:
        ly.data = corr.apply(ly.index, ly.data)
        zero_invalid(ly.data, ly.valid)
    hag = None
    scale = 1.0
    if dsm is not None:
        res = sgrid.resolution[0]
        hag = _seams.height_above_ground(dsm_grid, int(round(config.ground_window_m / res)))
    if seamlines is not None:
        labels = labels_from_polygons(seamlines, sgrid.shape, sgrid.transform)
        labels = _fix_labels(labels, layers)
    else:
        labels = _seams.initial_labels(layers, sgrid.shape)
        if config.seams == "cut" and len(layers) > 1:
            scale = _seams.compute_features(layers)
            band_px = 48.0 if config.band_m is None else config.band_m / sgrid.resolution[0]
            labels = _seams.optimize_labels(labels, layers, hag=hag, band_px=band_px, weights=config.weights)
            for ly in layers:
                ly.features = None  # only the cut needed them (refinement recomputes them per block)
    return Plan(grid, sgrid, factor, layers, corr, labels, hag, bands, scale)


def read_corrected(orthos: OrthoSet, plan_: Plan, index: int, window: GeoGrid, row_off: int, col_off: int):
    """One source on a window of the mosaic grid, balanced, output bands only (from the plan's layer, without a
    read, when it holds those very values: :func:`_held`)."""
    s = orthos.sources[index]
    held = _held(orthos, plan_, s, window, row_off, col_off)
    if held is not None:
        return held
    data, valid = orthos.read(s, window, row_off, col_off)
    if len(plan_.bands) != data.shape[0]:
        data = data[plan_.bands]
    plan_.correction.apply_in_place(index, data)  # a new array from the read: changed in place
    zero_invalid(data, valid)
    return data, valid


def _held(orthos: OrthoSet, plan_: Plan, s, window: GeoGrid, row_off: int, col_off: int):
    """A window of source ``s`` from its plan layer, or None: when the seam grid is the mosaic grid (factor 1) and
    ``s`` is aligned with it, the layer holds what :func:`read_corrected` would read (the same aligned read on the
    source's footprint box, balanced and zeroed the same way), so the render and the seam measures read nothing
    twice."""
    if plan_.factor != 1 or not s.aligned or window.resolution != orthos.grid.resolution \
            or plan_.seam_grid.resolution != orthos.grid.resolution:
        return None
    ly = plan_.layer(s.index)
    if ly.data is None or ly.data.shape[1:] != ly.valid.shape:
        return None
    rows, cols = window.shape
    data = np.zeros((ly.data.shape[0], rows, cols), np.float32)
    valid = np.zeros((rows, cols), bool)
    a0, b0 = max(row_off, ly.row_off), max(col_off, ly.col_off)
    a1, b1 = min(row_off + rows, ly.row_off + ly.shape[0]), min(col_off + cols, ly.col_off + ly.shape[1])
    if a1 > a0 and b1 > b0:
        src = (slice(a0 - ly.row_off, a1 - ly.row_off), slice(b0 - ly.col_off, b1 - ly.col_off))
        dst = (slice(a0 - row_off, a1 - row_off), slice(b0 - col_off, b1 - col_off))
        data[(slice(None),) + dst] = ly.data[(slice(None),) + src]
        valid[dst] = ly.valid[src]
    return data, valid


def read_patch(orthos: OrthoSet, plan_: Plan, index: int, r0: int, c0: int, r1: int, c1: int):
    """One source, balanced, on the part of the window ``r0:r1, c0:c1`` (mosaic grid) that its footprint box covers.

    Returns ``(data, valid, (row, col))``, the arrays' offset in the window, or None where the source has no valid
    pixel: memory per source is its footprint, not the window, so a window that many small orthos meet stays small.
    """
    s = orthos.sources[index]
    a0, b0 = max(r0, s.row_off), max(c0, s.col_off)
    a1, b1 = min(r1, s.row_off + s.rows), min(c1, s.col_off + s.cols)
    if a1 <= a0 or b1 <= b0:
        return None
    data, valid = read_corrected(orthos, plan_, index, orthos.grid.window(a0, b0, a1 - a0, b1 - b0), a0, b0)
    if not valid.any():
        return None
    return data, valid, (a0 - r0, b0 - c0)


def _patch_slices(patch):
    (r, c), (h, w) = patch[2], patch[1].shape
    return slice(r, r + h), slice(c, c + w)


def _most_nadir(plan_: Plan, images: dict, shape, rr, cc) -> np.ndarray:
    """The valid image of lowest nadir cost at each pixel of a window (-1 where none), among ``images``
    (``label -> patch``, in the order they were read; the first wins a tie); ``rr``, ``cc``: the window's rows and
    columns on the seam grid."""
    best = np.full(shape, np.inf, np.float32)
    fallback = np.full(shape, -1, np.int32)
    for i, patch in images.items():
        sl = _patch_slices(patch)
        ly = plan_.layer(i)
        lr = np.clip(rr[sl[0]] - ly.row_off, 0, ly.shape[0] - 1)
        lc = np.clip(cc[sl[1]] - ly.col_off, 0, ly.shape[1] - 1)
        # two 1-D takes: the same gather as nadir[lr[:, None], lc[None, :]], several times faster
        cost = np.where(patch[1], ly.nadir.take(lr, axis=0).take(lc, axis=1), np.inf)
        better = cost < best[sl]
        np.copyto(best[sl], cost, where=better)
        np.copyto(fallback[sl], i, where=better)
    return fallback


def render_tile(orthos: OrthoSet, plan_: Plan, row_off: int, col_off: int, rows: int, cols: int,
                options: BlendOptions):
    """Mosaic pixels of one window of the mosaic grid.

    Memory: the tile with its halo, times the bands and the blend's pyramids, plus each overlapping source on its
    own footprint within the window (not one window per source).

    Returns
    -------
    data : ndarray, float32, (bands, rows, cols)
    index : ndarray, int32, (rows, cols)
        Source label of each pixel, -1 outside the mosaic.
    """
    grid, f = plan_.grid, plan_.factor
    halo = options.halo_px
    # windows start on multiples of the coarsest pyramid step, so every tile's pyramid samples the same pixels
    step = 2 ** int(options.levels) if options.mode == "multiband" else 1
    r0, c0 = max(0, (row_off - halo) // step * step), max(0, (col_off - halo) // step * step)
    r1, c1 = min(grid.height, row_off + rows + halo), min(grid.width, col_off + cols + halo)
    rr = np.arange(r0, r1) // f
    cc = np.arange(c0, c1) // f
    labels = plan_.labels_window(r0, c0, r1, c1)
    images = {}
    near = orthos.overlapping(r0, c0, r1 - r0, c1 - c0)
    present = set(labels_in(labels))

    def take(sources):
        for s in sources:
            patch = read_patch(orthos, plan_, s.index, r0, c0, r1, c1)
            if patch is not None:
                images[s.index] = patch

    # the labelled sources first; the others, and the nadir costs, only if some pixel needs a fallback
    take([s for s in near if s.index in present])
    ok = np.zeros(labels.shape, bool)
    for i, patch in images.items():
        sl = _patch_slices(patch)
        ok[sl] |= (labels[sl] == i) & patch[1]
    final = present  # every labelled pixel's image is valid there: the labels stand
    if (~ok & (labels >= 0)).any() or (f > 1 and (labels < 0).any()):
        take([s for s in near if s.index not in present])
        labels = np.where(ok, labels, _most_nadir(plan_, images, labels.shape, rr, cc))
        final = set(labels_in(labels))
    images = {i: p for i, p in images.items() if i in final}  # the fallback candidates no pixel took
    nb = len(plan_.bands)
    sr, sc = row_off - r0, col_off - c0
    if images:
        out = blend(images, labels, options, core=(slice(sr, sr + rows), slice(sc, sc + cols)),
                    present=sorted(final))
    else:
        out = np.zeros((nb,) + labels.shape, np.float32)
    return out[:, sr:sr + rows, sc:sc + cols], labels[sr:sr + rows, sc:sc + cols]
