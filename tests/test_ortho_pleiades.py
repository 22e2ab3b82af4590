"""The ortho engine on the real Pleiades pair and s2p's DSM (ellipsoidal heights, NaN holes masked).

* geometric error with the coordinate image (fast path <= 0.01 px, exact path <= 0.001 px);
* agreement with ``gdalwarp -rpc -to RPC_DEM=dsm_s2p.tif -r bilinear`` on the same grid (Debian gdal-bin);
* co-registration of the orthos of img_01 and img_02 after the block adjustment's shift of img_02's RPC
  (:func:`geoortho.accuracy.coregistration`: least-squares matching in windows, with standard errors).
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
import rasterio

import geoortho
from geoortho.grid import GeoGrid
from geoortho.ortho import RasterReader, default_grid, exact_map, orthorectify, orthorectify_array

from conftest import need


@pytest.fixture(scope="module")
def pair(data_dir):
    d = data_dir / "pleiades-reunion-pair"
    return need(d / "img_01.tif"), need(d / "img_02.tif"), need(d / "dsm_s2p.tif")


@pytest.fixture(scope="module")
def model1(pair):
    return geoortho.open_sensor(pair[0])


@pytest.fixture(scope="module")
def dem(pair):
    return geoortho.DEM(pair[2], vertical="ellipsoid")


@pytest.fixture(scope="module")
def grid(model1, dem):
    return default_grid(model1, dem)


def coordinate_image(model):
    cc, rr = np.meshgrid(np.arange(model.width) + 0.5, np.arange(model.height) + 0.5)
    return np.stack([cc, rr]).astype(np.float32)


def exact_positions(model, dem, grid):
    x, y = grid.xy()
    h, valid = dem.heights_xy(x, y, grid.crs)
    m = exact_map(model, grid, np.where(valid, h, np.nan))
    return m.col, m.row, valid


def test_default_grid_is_the_dsm_grid(grid):
    # UTM 40S at the image's 0.5 m GSD, snapped to multiples of 0.5 m: the DSM's own grid
    assert grid.crs.to_epsg() == 32740 and grid.resolution == (0.5, 0.5)
    assert grid.bounds == (359746.0, 7651553.5, 360106.5, 7651923.0)


@pytest.mark.parametrize("max_error_px, bound", [(0.01, 0.01), (0.0, 0.001)])
def test_coordinate_image_error(model1, dem, grid, max_error_px, bound):
    res = orthorectify_array(model1, coordinate_image(model1), dem, grid, resampling="bilinear",
                             max_error_px=max_error_px)
    col, row, hvalid = exact_positions(model1, dem, grid)
    assert np.array_equal(res.valid, hvalid)  # the image covers the DSM: only DSM holes are masked
    ok = res.valid
    err = np.hypot(res.data[0][ok] - col[ok], res.data[1][ok] - row[ok])
    print(f"\nPleiades coordinate image, max_error_px={max_error_px}: max {err.max():.2e} px, "
          f"mean {err.mean():.2e} px over {ok.sum()} px; checked {res.report.max_error_px:.2e} px")
    assert err.max() <= bound


def _gdalwarp(src, dst, dsm, grid, extra=()):
    exe = shutil.which("gdalwarp")
    if exe is None:
        pytest.skip("gdalwarp not installed (Debian gdal-bin)")
    xmin, ymin, xmax, ymax = grid.bounds
    cmd = [exe, "-q", "-overwrite", "-rpc", "-to", f"RPC_DEM={dsm}", "-t_srs", grid.crs.to_string(),
           "-te", repr(xmin), repr(ymin), repr(xmax), repr(ymax), "-tr", repr(grid.resolution[0]),
           repr(grid.resolution[1]), "-r", "bilinear", "-wo", "SKIP_NOSOURCE=NO", "-wm", "2048", "-et", "0",
           *extra, str(src), str(dst)]
    subprocess.run(cmd, check=True, capture_output=True)


def test_agrees_with_gdalwarp(tmp_path, pair, model1, dem, grid):
    img1, _, dsm = pair
    # GDAL's own positions, from the coordinate image carrying img_01's RPC tags
    with rasterio.open(img1) as src:
        rpcs = src.rpcs
    coord = tmp_path / "coord.tif"
    with rasterio.open(coord, "w", driver="GTiff", width=model1.width, height=model1.height, count=2,
                       dtype="float32", rpcs=rpcs) as dst:
        dst.write(coordinate_image(model1))
    _gdalwarp(coord, tmp_path / "gdal_coord.tif", dsm, grid, ["-dstnodata", "nan"])
    _gdalwarp(img1, tmp_path / "gdal.tif", dsm, grid, ["-dstnodata", "0"])
    ours = orthorectify(img1, tmp_path / "ours.tif", dem=dem, grid=grid, resampling="bilinear")
    with rasterio.open(tmp_path / "gdal_coord.tif") as g:
        assert GeoGrid(g.crs, g.transform, g.shape) == grid
        gcol, grow = g.read()
    with rasterio.open(tmp_path / "gdal.tif") as g:
        gdal = g.read(1).astype(np.int64)
    with rasterio.open(ours.path) as o:
        mine = o.read(1).astype(np.int64)
        mine_ok = o.read_masks(1) > 0
    col, row, hvalid = exact_positions(model1, dem, grid)
    gdal_ok = gdal > 0
    # GDAL masks more next to DSM holes; it never has a pixel that geoortho masks
    assert not (gdal_ok & ~mine_ok).any()
    both = gdal_ok & mine_ok
    gdal_pos_err = np.hypot(gcol - col, grow - row)
    print(f"\nGDAL's positions vs the exact model: median {np.nanmedian(gdal_pos_err[both]):.1e} px, "
          f"max {np.nanmax(gdal_pos_err[both]):.2f} px; > 0.01 px at {(gdal_pos_err[both] > 0.01).sum()} px")
    sound = both & (gdal_pos_err < 0.01)
    assert sound.sum() > 0.99 * both.sum()
    diff = np.abs(gdal - mine)
    print(f"pixel for pixel where GDAL's positions are right: max |diff| {diff[sound].max()} DN over "
          f"{sound.sum()} px ({(diff[sound] > 0).sum()} differ by 1 DN: rounding of values near .5); "
          f"everywhere both are valid: max {diff[both].max()} DN")
    assert diff[sound].max() <= 1
    assert (diff[sound] > 0).mean() < 0.01


def _shifts(o_a, o_b, **kw):
    """Co-registration report of two :class:`OrthoArrays` of one grid (band 1, their masks)."""
    from geoortho.accuracy.coregistration import coregistration

    return coregistration(o_a.data[0].astype(np.float64), o_b.data[0].astype(np.float64), 64,
                          valid_a=o_a.valid, valid_b=o_b.valid, pixel_size_m=o_a.grid.resolution[0], **kw)


def test_the_pair_coregisters(pair, model1, dem, grid):
    """Issue 3: the orthos of img_01 and img_02 co-register within 0.3 px where the DSM is valid.

    The raw RPCs disagree by ~0.75 px (the pair's relative pointing error, which s2p removed before it made this
    DSM). The relative correction is estimated as a user would (docs/bundle.md): SIFT tie points, the block
    adjustment with img_01 held as delivered (the DSM is in its geometry) and a shift (a0, b0) of img_02's RPC,
    tie-point heights tied to the DSM (2 m) so that the part along the epipolar lines is determined too. The shifts
    are measured by least-squares matching in 64 px windows (docs/accuracy.md, "Co-registration").
    """
    pytest.importorskip("cv2")
    from geoortho.bundle import BundleConfig, adjust_block
    from geoortho.tiepoints import TiePointConfig, find_tie_points, read_image

    img1, img2, _ = pair
    model2 = geoortho.open_sensor(img2)
    fixed1, free2 = model1.with_adjustment("none"), model2.with_adjustment("shift")
    tp = find_tie_points([read_image(str(img1)), read_image(str(img2))], [fixed1, free2], terrain=dem,
                         config=TiePointConfig())
    adj = adjust_block([fixed1, free2], tp.tracks, image_names=[str(img1), str(img2)], terrain=dem,
                       config=BundleConfig(tie_sigma_px=0.2, reject_sigma=4.0, terrain_sigma_m=2.0))
    model2_adj = adj.models[1]
    with RasterReader(img1) as r1, RasterReader(img2) as r2:
        o1 = orthorectify_array(model1, r1, dem, grid)
        raw = _shifts(o1, orthorectify_array(model2, r2, dem, grid))
        o2 = orthorectify_array(model2_adj, r2, dem, grid)
    rep = _shifts(o1, o2)
    every = _shifts(o1, o2, max_sigma_px=np.inf)  # the precision screen off: every window >= 80 % valid
    s, e = rep.stats(), every.stats()
    b = model2_adj.bias
    print(f"\nraw RPCs: {raw.summary()}\nimg_02 shifted by the adjustment (a0 {b['a0']:+.3f}, b0 {b['b0']:+.3f} px; "
          f"tie-point RMS {adj.report['tie_points']['before']['rms_px']:.3f} -> "
          f"{adj.report['tie_points']['after']['rms_px']:.3f} px):\n  {rep.summary()}\n  precision screen off: "
          f"{every.summary()}")
    assert raw.stats()["median_px"] > 0.5  # the disagreement is real and is measured
    assert 0.5 < -b["a0"] < 0.9 and abs(b["b0"]) < 0.3
    # windows: 462 of 64 px every 32 px; those below 80 % valid (20, at the edges and big holes) are not measured
    assert rep.screened["mask"] <= 25 and rep.screened["diverged"] == 0 and rep.screened["ncc"] == 0
    assert s["n"] >= 420  # the few others: standard error > 0.05 px (shadows beside the DSM's large holes)
    assert s["median_px"] <= 0.1 and s["p90_px"] <= 0.2 and s["p99_px"] <= 0.25
    assert s["max_px"] <= 0.3  # the criterion, in every window measured well enough to test it
    assert e["n"] >= 430 and e["max_px"] <= 0.3  # and in the imprecise ones too
    assert abs(s["mean_dx_px"]) < 0.05 and abs(s["mean_dy_px"]) < 0.05  # no relative shift left
