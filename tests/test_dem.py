import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.warp import Resampling, reproject

from geoortho.body import WGS84
from geoortho.dem import DEM, ConstantHeight, open_dem
from geoortho.errors import DEMCoverageError, DEMError, InputFileError, VerticalDatumError
from geoortho.geoid import Geoid
from geoortho.grid import apply_affine

from conftest import need


def write_dem(path, data, transform, crs, nodata=None):
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype=data.dtype, crs=crs, transform=transform, nodata=nodata) as dst:
        dst.write(data, 1)
    return path


@pytest.fixture
def smooth_dem(tmp_path):
    rng = np.random.default_rng(1)
    rows, cols = 60, 80
    yy, xx = np.mgrid[0:rows, 0:cols]
    data = (100 + 20 * np.sin(xx / 7.0) * np.cos(yy / 5.0) + rng.normal(0, 2, (rows, cols))).astype(np.float32)
    t = Affine(2.0, 0, 500000.0, 0, -2.0, 4000000.0)
    return write_dem(tmp_path / "dem.tif", data, t, "EPSG:32633"), data, t


def gdal_resample_at_offset(path, dx, dy, method, shape):
    """GDAL's warper resampling at pixel centres shifted by (dx, dy) source pixels (same resolution)."""
    with rasterio.open(path) as src:
        t = src.transform @ Affine.translation(dx, dy)
        out = np.full(shape, np.nan)
        reproject(rasterio.band(src, 1), out, dst_transform=t, dst_crs=src.crs, resampling=method,
                  dst_nodata=np.nan)
    return out, t


@pytest.mark.parametrize("method,name", [(Resampling.bilinear, "bilinear"), (Resampling.cubic, "cubic")])
def test_sampling_equals_gdal_at_random_points(smooth_dem, method, name):
    path, data, _ = smooth_dem
    dem = DEM(path, vertical="ellipsoid", resampling=name)
    rng = np.random.default_rng(7)
    shape = (50, 70)
    for dx, dy in rng.uniform(0.05, 0.95, (6, 2)):
        ref, t = gdal_resample_at_offset(path, dx, dy, method, shape)
        r, c = np.mgrid[0:shape[0], 0:shape[1]]
        x, y = apply_affine(t, c + 0.5, r + 0.5)
        h, ok = dem.heights_xy(x, y, "EPSG:32633")
        inner = np.zeros(shape, bool)
        inner[2:-3, 2:-3] = True  # away from the edges, where GDAL and we both use full kernels
        sel = inner & ok & np.isfinite(ref)
        assert sel.sum() > 1000
        np.testing.assert_allclose(h[sel], ref[sel], atol=2e-5, rtol=0)


def test_nearest_equals_pixel_values(smooth_dem):
    path, data, t = smooth_dem
    dem = DEM(path, vertical="ellipsoid", resampling="nearest")
    rng = np.random.default_rng(3)
    c, r = rng.uniform(0, 80, 500), rng.uniform(0, 60, 500)
    x, y = apply_affine(t, c, r)
    h, ok = dem.heights_xy(x, y, "EPSG:32633")
    assert ok.all()
    np.testing.assert_array_equal(h, data[r.astype(int), c.astype(int)].astype(np.float64))


def test_pixel_centre_convention(smooth_dem):
    """At a pixel centre, bilinear returns exactly that pixel's value."""
    path, data, t = smooth_dem
    dem = DEM(path, vertical="ellipsoid")
    x, y = apply_affine(t, 10.5, 20.5)
    h, ok = dem.heights_xy([x], [y], "EPSG:32633")
    assert ok[0] and h[0] == pytest.approx(float(data[20, 10]), abs=1e-9)


def test_holes_and_outside_are_explicit(tmp_path):
    data = np.full((10, 10), 50.0, dtype=np.float32)
    data[4, 4] = np.nan
    data[7, 7] = -9999
    t = Affine(1.0, 0, 0.0, 0, -1.0, 10.0)
    dem = DEM(write_dem(tmp_path / "h.tif", data, t, "EPSG:32631", nodata=-9999), vertical="ellipsoid")
    xs = np.array([4.5, 4.9, 7.5, 2.5, 11.0, -0.5])
    ys = np.array([5.5, 5.5, 2.5, 2.5, 5.0, 5.0])
    h, ok = dem.heights_xy(xs, ys, "EPSG:32631")
    assert ok.tolist() == [False, False, False, True, False, False]
    assert np.isnan(h[~ok]).all() and h[3] == 50.0
    lon, lat = __import__("geoortho.crs", fromlist=["x"]).transform_xy("EPSG:32631", "EPSG:4326", xs, ys)
    with pytest.raises(DEMCoverageError, match="5 point"):
        dem.heights_or_raise(lon, lat)


def test_vertical_reference_must_be_known(tmp_path, smooth_dem):
    path, _, _ = smooth_dem
    with pytest.raises(VerticalDatumError, match="--dem-vertical"):
        DEM(path)
    with pytest.raises(VerticalDatumError, match="--geoid-grid"):
        DEM(path, vertical="geoid")
    data = np.full((5, 5), 10.0, dtype=np.float32)
    p3d = write_dem(tmp_path / "e.tif", data, Affine(0.01, 0, 10, 0, -0.01, 45), "EPSG:4979")
    assert DEM(p3d).vertical == "ellipsoid"
    pc = write_dem(tmp_path / "c.tif", data, Affine(100, 0, 500000, 0, -100, 5000000), "EPSG:32633+5773")
    with pytest.raises(VerticalDatumError, match="geoid based"):
        DEM(pc)


def test_never_convert_twice(tmp_path, data_dir, smooth_dem):
    path, _, _ = smooth_dem
    grid = need(data_dir / "geoid" / "egm96_5.tif")
    with pytest.raises(VerticalDatumError, match="twice"):
        DEM(path, vertical="ellipsoid", geoid_grid=grid)


def test_geoid_reference_undulations(data_dir):
    ref = need(data_dir / "geoid" / "reference_undulations.txt")
    geoid = Geoid(data_dir / "geoid" / "egm96_5.tif")
    n_checked = 0
    for line in ref.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        lat, lon, n = float(parts[1]), float(parts[2]), float(parts[3])
        got = float(geoid.undulation_m(lon, lat))
        assert got == pytest.approx(n, abs=1e-3), line
        n_checked += 1
    assert n_checked >= 12


def test_geoid_dem_converted_once(tmp_path, data_dir):
    grid = need(data_dir / "geoid" / "egm96_5.tif")
    data = np.full((20, 20), 100.0, dtype=np.float32)
    # a DEM over Munich in UTM 32N with EGM96 heights declared in its compound CRS
    t = Affine(50, 0, 691000, 0, -50, 5335500)
    p = write_dem(tmp_path / "m.tif", data, t, "EPSG:32632+5773")
    dem = DEM(p, geoid_grid=grid)
    h = dem.heights_or_raise(11.58, 48.14)
    assert float(h) == pytest.approx(100.0 + 45.476, abs=2e-3)
    dem2 = DEM(write_dem(tmp_path / "m2.tif", data, t, "EPSG:32632"), vertical="geoid", geoid_grid=grid)
    assert float(dem2.heights_or_raise(11.58, 48.14)) == pytest.approx(float(h), abs=1e-9)
    lo, hi = dem.height_bounds_m()
    assert lo <= float(h) <= hi


def test_several_sources_and_other_crs(tmp_path):
    a = np.full((10, 10), 10.0, dtype=np.float32)
    a[:, 5:] = np.nan
    b = np.full((40, 40), 20.0, dtype=np.float32)
    pa = write_dem(tmp_path / "a.tif", a, Affine(0.001, 0, 10.0, 0, -0.001, 45.0), "EPSG:4326")
    pb = write_dem(tmp_path / "b.tif", b, Affine(0.0005, 0, 9.995, 0, -0.0005, 45.005), "EPSG:4326")
    dem = DEM([pa, pb], vertical="ellipsoid")
    h, ok = dem.heights([10.002, 10.008], [44.995, 44.995])
    assert ok.all() and h.tolist() == [10.0, 20.0]
    # sample the geographic DEM from UTM coordinates
    from geoortho.crs import transform_xy

    x, y = transform_xy("EPSG:4326", "EPSG:32632", 10.002, 44.995)
    hx, okx = dem.heights_xy(x, y, "EPSG:32632")
    assert okx and float(hx) == 10.0
    assert 0.03 < dem.resolution_m < 0.06 * 1000


def test_height_scale_offset_and_constant(smooth_dem):
    path, data, t = smooth_dem
    dem = DEM(path, vertical="ellipsoid", height_scale=2.0, height_offset_m=5.0, resampling="nearest")
    x, y = apply_affine(t, 3.5, 4.5)
    h, _ = dem.heights_xy([x], [y], "EPSG:32633")
    assert h[0] == pytest.approx(5.0 + 2.0 * float(data[4, 3]))
    c = ConstantHeight(123.0)
    assert c.heights([1, 2], [3, 4])[0].tolist() == [123.0, 123.0]
    assert isinstance(open_dem(height_m=5.0), ConstantHeight)
    with pytest.raises(DEMError):
        open_dem()


def test_bad_dem_files(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        DEM(tmp_path / "nope.tif", vertical="ellipsoid")
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a tiff")
    with pytest.raises(InputFileError, match="bad.tif"):
        DEM(bad, vertical="ellipsoid")
    nocrs = tmp_path / "nocrs.tif"
    with rasterio.Env(), pytest.warns(rasterio.errors.NotGeoreferencedWarning), rasterio.open(nocrs, "w", driver="GTiff", width=2, height=2, count=1, dtype="float32") as dst:
        dst.write(np.zeros((2, 2), np.float32), 1)
    with pytest.raises(DEMError, match="no CRS"):
        DEM(nocrs, vertical="ellipsoid")


def test_pleiades_dsm_bilinear_equals_gdal(data_dir):
    path = need(data_dir / "pleiades-reunion-pair" / "dsm_s2p.tif")
    dem = DEM(path, vertical="ellipsoid")
    with rasterio.open(path) as src:
        shape = (src.height - 1, src.width - 1)
    ref, t = gdal_resample_at_offset(path, 0.37, 0.61, Resampling.bilinear, shape)
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    x, y = apply_affine(t, c + 0.5, r + 0.5)
    h, ok = dem.heights_xy(x, y, "EPSG:32740")
    assert ok.mean() > 0.6
    sel = ok & np.isfinite(ref)
    # where all four neighbours are valid, GDAL's bilinear is the same four-point formula
    np.testing.assert_allclose(h[sel], ref[sel], atol=1e-4)
    lo, hi = dem.height_bounds_m()
    assert lo == pytest.approx(2270.45, abs=0.01) and hi == pytest.approx(2376.44, abs=0.01)


def test_vrt_mosaic_of_two_rasters(tmp_path):
    """A VRT is a DEM like any raster (GDAL builds the mosaic)."""
    a = np.full((10, 10), 1.0, dtype=np.float32)
    b = np.full((10, 10), 2.0, dtype=np.float32)
    write_dem(tmp_path / "a.tif", a, Affine(1, 0, 0, 0, -1, 10), "EPSG:32631")
    write_dem(tmp_path / "b.tif", b, Affine(1, 0, 10, 0, -1, 10), "EPSG:32631")
    wkt = rasterio.crs.CRS.from_epsg(32631).to_wkt()
    bands = "".join(
        f"<SimpleSource><SourceFilename relativeToVRT=\"1\">{n}</SourceFilename><SourceBand>1</SourceBand>"
        f"<SrcRect xOff=\"0\" yOff=\"0\" xSize=\"10\" ySize=\"10\"/><DstRect xOff=\"{off}\" yOff=\"0\" xSize=\"10\" ySize=\"10\"/>"
        "</SimpleSource>" for n, off in (("a.tif", 0), ("b.tif", 10)))
    vrt = (f"<VRTDataset rasterXSize=\"20\" rasterYSize=\"10\"><SRS>{wkt}</SRS>"
           "<GeoTransform>0, 1, 0, 10, 0, -1</GeoTransform>"
           f"<VRTRasterBand dataType=\"Float32\" band=\"1\">{bands}</VRTRasterBand></VRTDataset>")
    (tmp_path / "m.vrt").write_text(vrt)
    dem = DEM(tmp_path / "m.vrt", vertical="ellipsoid")
    h, ok = dem.heights_xy([5.0, 15.0, 9.5, 10.0], [5.0, 5.0, 5.0, 5.0], "EPSG:32631")
    assert ok.all() and h.tolist() == [1.0, 2.0, 1.0, 1.5]


def test_vertical_reference_read_from_the_crs():
    import pyproj

    from geoortho.dem import vertical_from_crs

    assert vertical_from_crs(pyproj.CRS("EPSG:4979")) == "ellipsoid"  # WGS 84 3-D geographic
    assert vertical_from_crs(pyproj.CRS("EPSG:32740").to_3d()) == "ellipsoid"  # UTM 40S + ellipsoidal height
    assert vertical_from_crs(pyproj.CRS("EPSG:9518")) == "geoid"  # WGS 84 + EGM2008 height (compound)
    assert vertical_from_crs(pyproj.CRS("EPSG:32740")) is None
    assert vertical_from_crs(pyproj.CRS("EPSG:4326")) is None
