"""The ortho engine on a synthetic scene that needs no shared data: an analytic tilted pinhole camera over a DSM
with sharp-walled buildings and a hole, written with rasterio in tmp_path. Known truth: the exact model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import rasterio
from affine import Affine

import geoortho
from geoortho.crs import transform_xy
from geoortho.dem import DEM
from geoortho.errors import ConfigError, DEMCoverageError, GeoorthoError
from geoortho.grid import GeoGrid
from geoortho.ortho import (ArrayReader, OrthoConfig, default_grid, exact_map, lattice_map, orthorectify,
                            orthorectify_array, round_resolution)
from geoortho.ortho.heights import height_sampler
from geoortho.sensor import SensorModel, Status

LON0, LAT0 = 55.70, -21.23  # southern and eastern hemisphere, UTM 40S
H_GROUND = 2000.0


class TiltedPinhole(SensorModel):
    """A frame camera over a locally flat world: x = east, y = north (metres from LON0, LAT0), z = h.

    Not a real sensor, but a smooth, strongly perspective one: the camera is tilted 15 degrees, so a 25 m building
    wall moves by about 13 px in the image.
    """

    name = "test-pinhole"

    def __init__(self, width=600, height=400, focal_px=2000.0, centre=(0.0, 268.0, 3000.0), tilt_deg=15.0):
        self.width, self.height = width, height
        self.f = focal_px
        self.c = np.asarray(centre, dtype=np.float64)
        t = np.radians(tilt_deg)
        nadir = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # camera x east, y south, z down
        tilt = np.array([[1.0, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        self.r = tilt @ nadir
        self.k_lat = 111_320.0
        self.k_lon = 111_320.0 * np.cos(np.radians(LAT0))

    def height_range_m(self):
        return (0.0, 2900.0)

    def _ground_to_image(self, lon, lat, h):
        x = (lon - LON0) * self.k_lon - self.c[0]
        y = (lat - LAT0) * self.k_lat - self.c[1]
        z = h - self.c[2]
        d = self.r @ np.stack([x, y, z])
        col = self.width / 2 + self.f * d[0] / d[2]
        row = self.height / 2 + self.f * d[1] / d[2]
        status = np.where(d[2] > 0, Status.OK, Status.BEHIND_SENSOR).astype(np.int8)
        return col, row, status

    def _image_to_ground(self, col, row, h):
        ray = self.r.T @ np.stack([(col - self.width / 2) / self.f, (row - self.height / 2) / self.f,
                                   np.ones_like(col)])
        s = (h - self.c[2]) / ray[2]
        x = self.c[0] + s * ray[0]
        y = self.c[1] + s * ray[1]
        status = np.where(s > 0, Status.OK, Status.BEHIND_SENSOR).astype(np.int8)
        return LON0 + x / self.k_lon, LAT0 + y / self.k_lat, status


UTM40S = "EPSG:32740"


def write_dsm(path, *, hole=True, nodata=None):
    """A 1 m DSM in UTM 40S: gently sloping ground at ~2000 m with flat-roofed buildings (sharp walls) and a hole."""
    x0, y0 = transform_xy("EPSG:4326", UTM40S, LON0, LAT0)
    x0, y0 = float(np.floor(x0)) - 250.0, float(np.floor(y0)) + 200.0
    rows, cols = 500, 500
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    z = H_GROUND + 0.02 * xx - 0.01 * yy + 1.5 * np.sin(xx / 37.0) * np.cos(yy / 23.0)
    for r0, c0, size, height in [(180, 200, 40, 25.0), (260, 300, 30, 12.0), (220, 120, 25, 18.0), (300, 230, 20, 30.0)]:
        z[r0:r0 + size, c0:c0 + size] += height
    if hole:
        z[240:252, 250:262] = np.nan if nodata is None else nodata
    z = z.astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
                       crs=UTM40S, transform=Affine(1.0, 0, x0, 0, -1.0, y0),
                       nodata=float("nan") if nodata is None else nodata) as dst:
        dst.write(z, 1)
    return path


def coordinate_image(model, dtype=np.float32):
    cc, rr = np.meshgrid(np.arange(model.width) + 0.5, np.arange(model.height) + 0.5)
    return np.stack([cc, rr]).astype(dtype)


def texture(model, dtype):
    cc, rr = np.meshgrid(np.arange(model.width), np.arange(model.height))
    v = 0.5 + 0.25 * np.sin(cc / 7.0) * np.cos(rr / 11.0) + 0.25 * np.sin((cc + rr) / 29.0)
    if np.dtype(dtype).kind == "f":
        return (1000 * v).astype(dtype)[None]
    info = np.iinfo(dtype)
    lo, hi = max(info.min, -20000), min(info.max, 60000)
    return (lo + (hi - lo) * v).round().astype(dtype)[None]


@pytest.fixture(scope="module")
def model():
    return TiltedPinhole()


@pytest.fixture(scope="module")
def dsm_path(tmp_path_factory):
    return write_dsm(tmp_path_factory.mktemp("dsm") / "dsm.tif")


@pytest.fixture(scope="module")
def dem(dsm_path):
    return DEM(dsm_path, vertical="ellipsoid")


@pytest.fixture(scope="module")
def grid(model, dem):
    return default_grid(model, dem)


def interior(col, row, model, margin=0.5):
    """Positions whose bilinear neighbourhood is inside the image (at the border the kernel lacks taps)."""
    with np.errstate(invalid="ignore"):
        return (col >= margin) & (col <= model.width - margin) & (row >= margin) & (row <= model.height - margin)


def exact_reference(model, dem, grid):
    x, y = grid.xy()
    h, valid = dem.heights_xy(x, y, grid.crs)
    ref = exact_map(model, grid, np.where(valid, h, np.nan))
    return ref.col, ref.row, valid


# -- the coordinate-image geometric error test --------------------------------------------------------------------

@pytest.mark.parametrize("max_error_px, bound", [(0.01, 0.01), (0.0, 0.001)])
def test_coordinate_image_error(model, dem, grid, max_error_px, bound):
    res = orthorectify_array(model, coordinate_image(model), dem, grid, resampling="bilinear",
                             max_error_px=max_error_px, tile_size=128, workers=2)
    col, row, hvalid = exact_reference(model, dem, grid)
    assert not (res.valid & ~hvalid).any(), "a pixel without DEM height is valid"
    ok = res.valid & interior(col, row, model)
    assert ok.sum() > 0.5 * ok.size
    err = np.hypot(res.data[0][ok] - col[ok], res.data[1][ok] - row[ok])
    assert err.max() <= bound, f"max error {err.max():.3g} px"
    assert res.report.max_error_px <= max_error_px / 2 + 1e-15
    if max_error_px:
        assert set(res.report.tiles) <= {"lattice", "empty"} and res.report.tiles["lattice"] > 0
        # sharp building walls: the pixels next to a wall differ by many pixels in the source
        assert np.nanmax(np.abs(np.diff(np.where(ok, res.data[1], np.nan), axis=0))) > 5


def test_tight_bound_refines_the_lattice(model, dem, grid):
    h, v = height_sampler(dem, grid, model.ellipsoid)(grid)
    loose = lattice_map(model, grid, h, v, 0.5)
    tight = lattice_map(model, grid, h, v, 2e-3)
    assert loose.method == tight.method == "lattice"
    assert tight.step_px < loose.step_px or tight.degree > loose.degree
    assert tight.model_points > loose.model_points
    col, row, _ = exact_reference(model, dem, grid)
    for m, bound in ((loose, 0.5), (tight, 2e-3)):
        e = np.hypot(m.col - col, m.row - row)[v]
        assert np.nanmax(e) <= bound
        assert m.error_px <= bound / 2 and m.error_at is not None


@pytest.mark.parametrize("step", [2, 7, 48, 64])
def test_coefficient_maps_interpolate_the_lattice(model, dem, grid, step):
    """The per-pixel maps (two float32 matrix products) equal the lattice's float64 interpolation, any step."""
    from geoortho.ortho.lattice import Lattice

    g = grid.window(10, 20, 80, 96)  # 80 rows, 96 cols
    h, v = height_sampler(dem, g, model.ellipsoid)(g)
    hs = np.where(v, h, np.nanmean(h))
    hc, hr = 0.5 * (hs.min() + hs.max()), 0.5 * (hs.max() - hs.min())
    lat = Lattice(model, g, step, 3, hc, hr)
    assert lat.ok
    t = np.clip(lat.t_of(hs), -1, 1)
    origin = (round(lat.ref[0]), round(lat.ref[1]))
    c32, r32 = lat.pixels(t.astype(np.float32), origin)
    rows, cols = g.shape
    uu, vv = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
    c64, r64 = lat.at(uu.ravel(), vv.ravel(), hc + hr * t.ravel())
    assert np.abs(c32.astype(np.float64).ravel() + origin[0] - c64).max() < 1e-4
    assert np.abs(r32.astype(np.float64).ravel() + origin[1] - r64).max() < 1e-4


def test_fast_and_exact_orthos_agree(model, dem, grid):
    img = texture(model, np.float32)
    fast = orthorectify_array(model, img, dem, grid, resampling="cubic", tile_size=128)
    exact = orthorectify_array(model, img, dem, grid, resampling="cubic", max_error_px=0, tile_size=128)
    assert (fast.valid != exact.valid).sum() < 20  # positions within 0.005 px of the image border may differ
    both = fast.valid & exact.valid
    d = np.abs(fast.data[0] - exact.data[0])[both]
    # the texture's gradient is below 1000 * 0.25 * (1/7 + 1/11 + 1/29) ~ 67 per px; positions agree to 0.005 px
    assert d.max() < 67 * 0.005


# -- heights on the output grid --------------------------------------------------------------------------------------

def test_separable_heights_equal_dem_heights(model, dem, grid):
    sampler = height_sampler(dem, grid, model.ellipsoid)
    tile = grid
    h, v = sampler(tile)
    x, y = tile.xy()
    h2, v2 = dem.heights_xy(x, y, tile.crs)
    assert np.array_equal(v, v2) and (~v).any()
    # the row pass runs in float32 on heights relative to the tile's mean: a few micrometres
    assert np.allclose(h[v], h2[v], rtol=0, atol=2e-5)
    h32, href, v3 = sampler.relative(tile)
    assert np.array_equal(v3, v) and np.allclose(href + h32[v].astype(np.float64), h2[v], rtol=0, atol=2e-5)


def test_separable_heights_without_the_dem_cache(model, dem, grid):
    from geoortho.ortho.heights import _Separable

    tile = grid.window(100, 150, 200, 300)
    cached, windowed = _Separable(dem), _Separable(dem, cache_px=0)
    assert cached.cached is not None and windowed.cached is None
    (h1, v1), (h2, v2) = cached(tile), windowed(tile)
    assert np.array_equal(v1, v2) and np.array_equal(h1[v1], h2[v2])


def test_the_dem_is_read_once_per_dem_object(model, dsm_path, grid, monkeypatch):
    """A batch worker keeps its DEM between ortho tasks: the samplers of later orthos reuse its posts (read-only),
    a new DEM object reads them again."""
    from geoortho.ortho import heights

    reads = []
    real = heights._Separable._read
    monkeypatch.setattr(heights._Separable, "_read", lambda self, win: reads.append(win) or real(self, win))
    dem = DEM(dsm_path, vertical="ellipsoid")
    first, second = heights._Separable(dem), heights._Separable(dem)
    assert len(reads) == 1 and first.cached[0] is second.cached[0]
    assert not first.cached[0].flags.writeable and not first.cached[1].flags.writeable
    tile = grid.window(100, 150, 200, 300)
    h1, v1 = first(tile)
    h2, v2 = heights._Separable(DEM(dsm_path, vertical="ellipsoid"))(tile)
    assert len(reads) == 2 and np.array_equal(v1, v2) and np.array_equal(h1[v1], h2[v2])


@pytest.mark.parametrize("resampling", ["nearest", "bilinear", "cubic"])
def test_heights_on_another_grid(model, dsm_path, resampling):
    dem = DEM(dsm_path, vertical="ellipsoid", resampling=resampling)
    g = GeoGrid.from_bounds((LON0 - 0.001, LAT0 - 0.001, LON0 + 0.001, LAT0 + 0.001), 1e-5, "EPSG:4326")
    h, v = height_sampler(dem, g, model.ellipsoid)(g)
    x, y = g.xy()
    h2, v2 = dem.heights_xy(x, y, g.crs)
    assert np.array_equal(v, v2) and np.allclose(h[v], h2[v], atol=1e-9)  # the general sampler: heights_xy
    g2 = GeoGrid.from_bounds((359700, 7651500, 359900, 7651700), 0.7, UTM40S)
    h, v = height_sampler(dem, g2, model.ellipsoid)(g2)
    x, y = g2.xy()
    h2, v2 = dem.heights_xy(x, y, g2.crs)
    assert np.array_equal(v, v2) and np.allclose(h[v], h2[v], atol=2e-5)


# -- masks ----------------------------------------------------------------------------------------------------------

def test_dem_holes_are_masked_or_an_error(model, dem, grid):
    img = texture(model, np.uint16)
    res = orthorectify_array(model, img, dem, grid, tile_size=128)
    _, _, hvalid = exact_reference(model, dem, grid)
    assert (~hvalid).sum() > 100
    assert not res.valid[~hvalid].any()
    assert np.all(res.data[0][~res.valid] == res.nodata)
    with pytest.raises(DEMCoverageError, match="no DEM height"):
        orthorectify_array(model, img, dem, grid, dem_holes="error", tile_size=128)


def test_source_nodata_and_uncovered_pixels_are_masked(model, dem, grid):
    img = texture(model, np.uint16)
    img[0, 100:200, 200:300] = 0
    res = orthorectify_array(model, ArrayReader(img, nodata=0), dem, grid, resampling="bilinear", tile_size=128)
    col, row, hvalid = exact_reference(model, dem, grid)
    with np.errstate(invalid="ignore"):
        inside = (col >= 0) & (col < model.width) & (row >= 0) & (row < model.height) & hvalid
        outside = ((col < -0.01) | (col > model.width + 0.01) | (row < -0.01) | (row > model.height + 0.01)
                   | np.isnan(col) | ~hvalid)
        hole = (col > 201) & (col < 299) & (row > 101) & (row < 199)
    assert outside.sum() > 100, "the grid should reach beyond the image"
    assert not res.valid[outside].any()
    assert hole.sum() > 100 and not res.valid[hole].any()
    assert res.valid[inside & ~hole].mean() > 0.97
    assert not np.any(res.data[0][res.valid] == 0)


# -- resampling kernels, types ------------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
@pytest.mark.parametrize("resampling", ["nearest", "bilinear", "cubic", "lanczos"])
def test_all_kernels_keep_the_type(model, dem, grid, dtype, resampling):
    img = np.concatenate([texture(model, dtype), texture(model, dtype)[:, ::-1]])
    sub = grid.window(0, 0, 160, 200)  # reaches past the image's edge
    res = orthorectify_array(model, img, dem, sub, resampling=resampling, tile_size=128)
    assert res.data.dtype == np.dtype(dtype) and res.data.shape == (2,) + sub.shape
    assert 0.5 < res.valid.mean() < 1.0
    v = res.data[0][res.valid].astype(np.float64)
    src = img[0].astype(np.float64)
    span = src.max() - src.min()
    assert v.min() >= src.min() - 0.1 * span and v.max() <= src.max() + 0.1 * span


def test_default_grid(model, dem, grid):
    assert grid.crs.to_epsg() == 32740
    gsd = model.gsd_m(height_m=2010.0)
    assert grid.resolution == (round_resolution(gsd),) * 2
    assert abs(grid.resolution[0] / gsd - 1) < 0.15
    for v, r in zip(grid.bounds, (grid.resolution[0], grid.resolution[1]) * 2):
        assert abs(v / r - round(v / r)) < 1e-6
    g2 = default_grid(model, dem, crs="EPSG:32740", resolution_m=2.0, bounds=(365000, 7651800, 365100, 7651900))
    assert g2.shape == (50, 50) and g2.bounds == (365000, 7651800, 365100, 7651900)
    assert round_resolution(0.493) == 0.5 and round_resolution(0.0625) == 0.06 and round_resolution(13) == 12
    with pytest.raises(ConfigError, match="do not overlap the image footprint"):  # docs/ortho.md: exits 2
        default_grid(model, dem, crs="EPSG:32740", resolution_m=2.0, bounds=(359600, 7651400, 359700, 7651500))
    with pytest.raises(ConfigError, match="more than 2.31"):
        default_grid(model, dem, resolution_m=0.0001)
    assert default_grid(model, dem, resolution_m=0.0001, bounds=(365000, 7651800, 365001, 7651801)).shape == (
        10000, 10000)  # small bounds: allowed


def test_default_grid_in_degrees_for_a_geographic_crs(model, dem):
    # the GSD at the footprint's latitude as degrees of latitude (about 1.1e5 m each), not metres taken as degrees
    g = default_grid(model, dem, crs="EPSG:4326")
    gsd = model.gsd_m(height_m=2010.0)
    m_per_deg = 110574.0 + (110704.0 - 110574.0) * 21.2 / 45.0  # close to Reunion's latitude, within 0.1 %
    assert g.resolution[0] == round_resolution(gsd / m_per_deg)
    utm = default_grid(model, dem)
    lat_extent_m = (g.bounds[3] - g.bounds[1]) * m_per_deg
    assert abs(lat_extent_m / (utm.bounds[3] - utm.bounds[1]) - 1) < 0.1


def test_config_validation():
    for kw in ({"resampling": "bicubic"}, {"max_error_px": -1}, {"dem_holes": "fill"}, {"tile_size": 100},
               {"workers": 0}, {"compress": "jpeg"}, {"max_error_px": float("nan")}, {"work_size": 768},
               {"tile_size": 512, "work_size": 256}):
        with pytest.raises(ConfigError):
            OrthoConfig(**kw)
    with pytest.raises(ConfigError, match="nodata"):
        from geoortho.ortho.config import output_nodata
        output_nodata("uint8", OrthoConfig(nodata=-1))


def test_units_of_work_cover_the_grid_whatever_their_size(model, dem, grid):
    # the default unit is about 1024 px, smaller for small grids so every worker gets several
    cfg = OrthoConfig(tile_size=128, workers=2)
    assert cfg.work_size_for((8000, 8000)) == 1024
    assert cfg.work_size_for(grid.shape) * 2 <= max(grid.shape) or cfg.work_size_for(grid.shape) == 128
    assert OrthoConfig(tile_size=512, workers=2).work_size_for((1000, 1000)) == 512
    img = coordinate_image(model)
    small = orthorectify_array(model, img, dem, grid, tile_size=64, work_size=64)
    large = orthorectify_array(model, img, dem, grid, tile_size=64, work_size=256)
    # (a pixel whose position lies within the bound of the image's edge may fall either side)
    assert (small.valid != large.valid).sum() <= 2e-4 * small.valid.size, (small.valid != large.valid).sum()
    assert large.report.tiles["lattice"] < small.report.tiles["lattice"]
    # different units fit different lattices: the sampled positions agree within the bound
    both = small.valid & large.valid
    diff = np.hypot(*(small.data - large.data)[:, both])
    assert diff.max() <= 0.01, diff.max()


# -- files: GeoTIFF, COG, atomic writes, CLI ------------------------------------------------------------------------

def write_image(path, model, dtype="uint16"):
    img = texture(model, dtype)
    with warnings.catch_warnings():  # a sensor image has no geotransform
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path, "w", driver="GTiff", width=model.width, height=model.height, count=1,
                           dtype=dtype) as dst:
            dst.write(img)
    return path


@pytest.mark.parametrize("cog", [False, True])
def test_orthorectify_writes_a_geotiff(tmp_path, model, dem, grid, cog):
    src = write_image(tmp_path / "img.tif", model)
    out = tmp_path / "ortho.tif"
    calls = []
    run = orthorectify(model, out, image=src, dem=dem, tile_size=128, cog=cog,
                       progress=lambda d, t: calls.append((d, t)))
    assert calls[-1][0] == calls[-1][1] and len(calls) == calls[-1][1]
    with rasterio.open(out) as ds:
        assert ds.crs.to_epsg() == 32740 and ds.dtypes == ("uint16",) and ds.nodata is None  # validity: the mask
        assert ds.transform == grid.transform and (ds.height, ds.width) == grid.shape
        assert ds.profile["tiled"] and ds.block_shapes[0] == (128, 128)
        assert ds.overviews(1)
        tags = ds.tags()
        assert float(tags["GEOORTHO_ERROR_PX"]) == run.report.max_error_px <= 0.005
        assert tags["GEOORTHO_RESAMPLING"] == "bilinear" and "test-pinhole" in tags["GEOORTHO_SENSOR_MODEL"]
        assert "dsm.tif" in tags["GEOORTHO_DEM"]
        mask = ds.read_masks(1)
        data = ds.read(1)
        if cog:
            assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
    ref = orthorectify_array(model, texture(model, "uint16"), dem, grid, tile_size=128)
    assert np.array_equal(mask > 0, ref.valid) and np.array_equal(data, ref.data[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img.tif", "ortho.tif"]
    import os
    import stat

    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask  # an ordinary file (it was 0600)


def test_a_failed_run_leaves_nothing(tmp_path, model, dem):
    src = write_image(tmp_path / "img.tif", model)
    out = tmp_path / "ortho.tif"

    def boom(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        orthorectify(model, out, image=src, dem=dem, tile_size=64, progress=boom)
    with pytest.raises(DEMCoverageError):
        orthorectify(model, out, image=src, dem=dem, tile_size=64, dem_holes="error")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img.tif"]


def test_wrong_image_size_is_a_one_line_error(tmp_path, model, dem):
    bad = tmp_path / "small.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(bad, "w", driver="GTiff", width=10, height=10, count=1, dtype="uint8") as dst:
            dst.write(np.zeros((1, 10, 10), np.uint8))
    with pytest.raises(GeoorthoError, match="expects 600 x 400") as ei:
        orthorectify(model, tmp_path / "o.tif", image=bad, dem=dem)
    assert "\n" not in str(ei.value) and str(bad) in str(ei.value)


@pytest.fixture
def cli_plugin_registry(model):
    """A registry with the pinhole registered as a plugin, so the CLI can open it."""
    class Plugin:
        @geoortho.hookimpl
        def register_sensor_models(self, register):
            register("test-pinhole", lambda p, **kw: _with_source(TiltedPinhole(), p),
                     sniff=lambda p: str(p).endswith(".pinhole.tif"))

    return geoortho.load_plugins(extra=[Plugin()], entry_points=True)


def _with_source(m, p):
    m.source = str(p)
    return m


def test_cli(tmp_path, model, dsm_path, cli_plugin_registry, capsys):
    from geoortho.cli import build_cli

    src = write_image(tmp_path / "img.pinhole.tif", model, "uint8")
    out = tmp_path / "o.tif"
    cli = build_cli(cli_plugin_registry)
    rv = cli.main(args=["ortho", str(src), "-o", str(out), "--dem", str(dsm_path), "--dem-vertical", "ellipsoid",
                        "--res", "1", "--resampling", "cubic", "--max-error-px", "0.02", "--tile-size", "128",
                        "--of", "GTiff", "--no-overviews"], prog_name="geoortho", standalone_mode=False)
    assert rv in (None, 0)
    err = capsys.readouterr().err
    assert "error" in err and "bound 0.02" in err
    with rasterio.open(out) as ds:
        assert ds.res == (1.0, 1.0) and ds.dtypes == ("uint8",) and not ds.overviews(1)
        assert float(ds.tags()["GEOORTHO_MAX_ERROR_PX"]) == 0.02


def test_cli_bad_input_exits_2(tmp_path):
    import subprocess

    exe = [str(venv_script())]
    out = tmp_path / "o.tif"
    r = subprocess.run(exe + ["ortho", str(tmp_path / "missing.tif"), "-o", str(out), "--height", "100"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "missing.tif" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def venv_script():
    import shutil
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / "geoortho"
    if not exe.exists():
        found = shutil.which("geoortho")
        if not found:
            pytest.skip("the geoortho script is not installed")
        exe = Path(found)
    return exe
