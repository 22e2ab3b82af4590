"""DEM heights at the pixel centres of output tiles.

The general sampler calls :meth:`geoortho.dem.DEM.heights_xy` with the tile's pixel centres. When the DEM is one
north-up raster in the output grid's own CRS, with ellipsoidal heights and bilinear or nearest sampling, the same
numbers come faster from a separable evaluation: a grid's x depends only on the column and y only on the row, so
the DEM is interpolated along its columns first (for the few DEM rows the tile needs) and then along rows. Weights,
validity rules (a post with a non-zero weight that is nodata, masked or NaN makes the sample missing) and edge
handling are those of :class:`geoortho.dem.DEM`; the two agree to floating-point rounding (tested).
"""

from __future__ import annotations

import numpy as np
import rasterio
from rasterio.windows import Window

from . import native
from ..dem import DEM, ConstantHeight


def height_sampler(dem, grid, ellipsoid, *, exact: bool = False):
    """A function ``tile_grid -> (h_ellipsoid_m, valid)`` giving heights at a tile's pixel centres.

    The fast samplers also have ``relative(tile_grid) -> (h32, href, valid)``: float32 heights relative to ``href``
    (see :meth:`_Separable.relative`), which the lattice path uses.

    Parameters
    ----------
    dem : DEM or ConstantHeight
    grid : geoortho.grid.GeoGrid
        The output grid (its CRS decides whether the separable sampler applies).
    ellipsoid : geoortho.body.Ellipsoid
        The sensor model's ellipsoid.
    exact : bool
        Always sample through :meth:`geoortho.dem.DEM.heights_xy` (the exact path's reference heights).
    """
    if isinstance(dem, ConstantHeight):
        return _Constant(dem.h_ellipsoid_m)
    if not exact and _separable_ok(dem, grid):
        return _Separable(dem)

    def general(g):
        x, y = g.xy()
        return dem.heights_xy(x, y, g.crs)

    return general


class _Constant:
    def __init__(self, h):
        self.h = float(h)

    def __call__(self, g):
        return np.full(g.shape, self.h), np.ones(g.shape, dtype=bool)

    def relative(self, g):
        return np.zeros(g.shape, dtype=np.float32), self.h, np.ones(g.shape, dtype=bool)


def _separable_ok(dem, grid) -> bool:
    if not isinstance(dem, DEM) or len(dem._sources) != 1 or dem.geoid is not None:
        return False
    if dem.resampling not in ("bilinear", "nearest"):
        return False
    s = dem._sources[0]
    t = s.transform
    if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0:
        return False
    try:
        return s.horizontal_crs == grid.crs
    except Exception:  # an exotic CRS comparison failing just means: use the general path
        return False


def _axis(p, n, resampling):
    """Indices and weights of DEM posts along one axis for fractional pixel coordinates ``p`` (0..n inside)."""
    inside = (p >= 0) & (p <= n)
    if resampling == "nearest":
        i0 = np.minimum(np.floor(p).astype(np.int64), n - 1)
        i0 = np.clip(i0, 0, n - 1)
        return [i0], [np.ones_like(p)], inside
    u = p - 0.5
    i0 = np.floor(u).astype(np.int64)
    f = u - i0
    return [np.clip(i0, 0, n - 1), np.clip(i0 + 1, 0, n - 1)], [1.0 - f, f], inside


def _lerp_rows(rows, ok_rows, a, b, f):
    """Rows ``(1 - f) rows[a] + f rows[b]`` (``b`` is ``a`` or ``a + 1``) with their validity, in two row gathers.

    Written as ``rows[a] + f (rows[a + 1] - rows[a])`` with the differences taken once on the few DEM rows, so the
    per-pixel work is two gathers, a product and a sum. A sample is valid when ``rows[a]`` is, and ``rows[b]`` too
    if its weight is not zero (as the weighted sum of :class:`geoortho.dem.DEM`).
    """
    n = rows.shape[0]
    diff = np.zeros_like(rows)
    diff[:-1] = rows[1:] - rows[:-1]
    g = np.where(b != a, f, 0.0).astype(np.float32)
    acc = diff[a]
    acc *= g[:, None]
    acc += rows[a]
    if ok_rows is None:
        return acc, None
    both = np.zeros_like(ok_rows)
    both[:-1] = ok_rows[:-1] & ok_rows[1:]
    pick = np.where(g != 0, a + n, a)  # rows of [ok_rows; both]
    return acc, np.concatenate([ok_rows, both])[pick]


class _Separable:
    """The separable sampler; a DEM of up to ``cache_px`` posts (72 MB) is read once and kept, with its validity;
    a larger one is read window by window."""

    def __init__(self, dem: DEM, cache_px: int = 8_000_000):
        self.dem = dem
        s = dem._sources[0]
        self.cached = None
        if s.width * s.height <= cache_px:
            self.cached = self._whole()

    def _whole(self):
        """The DEM's posts and their validity, read once per DEM object and kept with it (read-only): a batch
        worker keeps its DEM between ortho tasks, and reading a 0.8 Mpost DEM was ~15 ms of a small ortho's
        ~0.1 s."""
        dem, s = self.dem, self.dem._sources[0]
        found = getattr(dem, "_separable_posts", None)
        if found is not None and found[0] == (s.path, dem.band):
            return found[1]
        data, good = self._read(Window(0, 0, s.width, s.height))
        data.setflags(write=False)
        good.setflags(write=False)
        try:
            dem._separable_posts = ((s.path, dem.band), (data, good))
        except AttributeError:  # a DEM that takes no attributes: read per sampler
            pass
        return data, good

    def _read(self, win):
        dem, s = self.dem, self.dem._sources[0]
        with rasterio.open(s.path) as src:
            data = src.read(dem.band, window=win).astype(np.float64)
            good = src.read_masks(dem.band, window=win) > 0
        good &= np.isfinite(data)
        if s.nodata is not None and np.isfinite(s.nodata):
            good &= data != s.nodata
        data[~good] = 0.0
        return data, good

    def __call__(self, g):
        """Ellipsoidal heights (float64, NaN where missing) and validity at the pixel centres of ``g``."""
        h32, href, valid, _ = self.relative_stats(g)
        h = h32.astype(np.float64)
        h += href
        h[~valid] = np.nan
        return h, valid

    def relative(self, g):
        """Heights as float32 offsets from a reference: ``(h32, href, valid)``, ``h = href + h32`` (0 where missing).

        The row pass (the only one over every pixel) runs in float32 on heights relative to the tile's mean, so it
        keeps about 4e-6 m over a 100 m relief.
        """
        return self.relative_stats(g)[:3]

    def relative_stats(self, g):
        """:meth:`relative` and ``stats``: ``(n_valid, i_lo, i_hi)`` (the flat indexes of the lowest and highest
        valid heights, found by the C row pass) or None."""
        dem = self.dem
        s = dem._sources[0]
        inv = ~s.transform
        t = g.transform
        cols = np.arange(g.shape[1]) + 0.5
        rows = np.arange(g.shape[0]) + 0.5
        px = inv.a * (t.c + t.a * cols) + inv.c
        py = inv.e * (t.f + t.e * rows) + inv.f
        ci, wc, in_c = _axis(px, s.width, dem.resampling)
        ri, wr, in_r = _axis(py, s.height, dem.resampling)
        h = np.zeros(g.shape, dtype=np.float32)
        valid = np.zeros(g.shape, dtype=bool)
        if not (in_c.any() and in_r.any()):
            return h, 0.0, valid, None
        csel = [c[in_c] for c in ci]
        rsel = [r[in_r] for r in ri]
        c0, c1 = int(min(c.min() for c in csel)), int(max(c.max() for c in csel))
        r0, r1 = int(min(r.min() for r in rsel)), int(max(r.max() for r in rsel))
        if self.cached is not None:
            data = self.cached[0][r0:r1 + 1, c0:c1 + 1]
            good = self.cached[1][r0:r1 + 1, c0:c1 + 1]
        else:
            data, good = self._read(Window(c0, r0, c1 - c0 + 1, r1 - r0 + 1))
        all_good = bool(good.all())
        # along columns: every DEM row of the window, the tile's columns
        acc_c = np.zeros((data.shape[0], csel[0].size))
        ok_c = None if all_good else np.ones(acc_c.shape, dtype=bool)
        for c, w in zip(csel, wc):
            w = w[in_c]
            acc_c += data[:, c - c0] * w
            if ok_c is not None:
                ok_c &= good[:, c - c0] | (w == 0.0)
        if dem.height_scale != 1.0 or s.scale != 1.0:
            acc_c *= dem.height_scale * s.scale
        off = dem.height_offset_m + dem.height_scale * s.offset
        if off:
            acc_c += off
        # the reference: the mean of the (valid) column-interpolated rows; then float32 for the row pass
        href = float(acc_c.mean() if ok_c is None else (acc_c[ok_c].mean() if ok_c.any() else 0.0))
        acc_c -= href
        if ok_c is not None:
            acc_c[~ok_c] = 0.0
        acc_c = acc_c.astype(np.float32)
        # along rows: the tile's rows
        stats = None
        if native.AVAILABLE:
            above = rsel[0] - r0
            # weight of the DEM row below (0 for nearest, and where both taps are the same clipped row)
            w_below = np.zeros(above.size, dtype=np.float32) if len(rsel) == 1 else \
                np.where(rsel[1] != rsel[0], wr[1][in_r], 0.0).astype(np.float32)
            acc, ok, stats = native.lerp_rows(acc_c, ok_c, above, w_below)
        elif len(rsel) == 2:
            acc, ok = _lerp_rows(acc_c, ok_c, rsel[0] - r0, rsel[1] - r0, wr[1][in_r])
        else:  # nearest: one row gather
            acc = acc_c[rsel[0] - r0]
            ok = None if ok_c is None else ok_c[rsel[0] - r0]
        if stats is None:
            if ok is None:
                ok = np.ones(acc.shape, dtype=bool)
            elif not ok.all():
                acc *= ok  # 0 where missing (acc is finite: DEM holes were zeroed)
        if in_r.all() and in_c.all():
            return acc, href, ok, stats
        h[np.ix_(in_r, in_c)] = acc
        valid[np.ix_(in_r, in_c)] = ok
        return h, href, valid, None
