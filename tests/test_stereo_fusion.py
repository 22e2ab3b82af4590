"""Multi-pair stereo (``geoortho.stereo.fusion``) and DEM-predicted disparity ranges (``geoortho.stereo.ranges``),
against the synthetic scenes' true DSMs; the command line's pairs, reasons and one-line errors."""

import json

import numpy as np
import pytest
import rasterio

from geoortho.cli import main
from geoortho.synthetic.stereo_scenes import scene_arrays, stereo_scene, truth_on
from geoortho_rpc.writers import write_rpc_crop


@pytest.fixture(scope="module")
def triplet(tmp_path_factory):
    """Three images along one strip (70 % forward overlap): pairs 0-1, 1-2 (base/height 0.15) and 0-2 (0.29)."""
    from geoortho.synthetic import write_scene

    scene = stereo_scene(3)
    out = tmp_path_factory.mktemp("triplet")
    write_scene(scene, out)
    return scene, sorted((out / "images").glob("*.tif"))


@pytest.fixture(scope="module")
def tower(tmp_path_factory):
    """A pair whose scene has a 3 x 3 m tower 30 m tall (a third of the flying height) in the middle: too small for
    the tie points to see, so outside their height range."""
    from geoortho.synthetic import write_scene

    scene = stereo_scene(2, tower=True)
    out = tmp_path_factory.mktemp("tower")
    write_scene(scene, out)
    return scene, sorted((out / "images").glob("*.tif")), out / "dsm.tif"


def _run(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(["stereo", *map(str, args)])
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def _crop_pair(d, tmp_path, col, row, width, height):
    """The Pleiades pair cropped to image 1's window (``a.tif``) and to what image 2 sees of it at 2320 m, with 60 px
    to spare (``b.tif``), both with their RPCs moved to the crop."""
    from geoortho.plugins import load_plugins

    m1 = load_plugins().open_for_image(str(d / "img_01.tif"))
    m2 = load_plugins().open_for_image(str(d / "img_02.tif"))
    lon, lat = m1.image_to_ground(np.array([col, col + width], float), np.array([row, row + height], float), 2320.0)
    x2, y2 = m2.ground_to_image(lon, lat, 2320.0)
    c2, r2 = int(x2.min()) - 60, int(y2.min()) - 60
    write_rpc_crop(d / "img_01.tif", tmp_path / "a.tif", col, row, width, height)
    write_rpc_crop(d / "img_02.tif", tmp_path / "b.tif", c2, r2, int(x2.max()) + 60 - c2, int(y2.max()) + 60 - r2)


# --- pure parts --------------------------------------------------------------------------------------------------


def test_weighted_median_against_repetition():
    from geoortho.stereo.dsm import grid_points
    from geoortho.grid import GeoGrid

    rng = np.random.default_rng(1)
    grid = GeoGrid.from_bounds((500000.0, 7400000.0, 500004.0, 7400004.0), 1.0, "EPSG:32723")
    x = rng.uniform(500000, 500004, 400)
    y = rng.uniform(7400000, 7400004, 400)
    h = rng.normal(760, 2, 400)
    w = rng.integers(1, 4, 400)
    from geoortho.crs import transform_xy

    lon, lat = transform_xy("EPSG:32723", "EPSG:4326", x, y)
    weighted = grid_points(lon, lat, h, resolution_m=1.0, grid=grid, weights=w)
    repeated = grid_points(np.repeat(lon, w), np.repeat(lat, w), np.repeat(h, w), resolution_m=1.0, grid=grid)
    np.testing.assert_allclose(weighted.height, repeated.height)
    assert (weighted.count == grid_points(lon, lat, h, resolution_m=1.0, grid=grid).count).all()


def test_fuse_dsms_agreement():
    from geoortho.grid import GeoGrid
    from geoortho.stereo.dsm import GriddedDSM
    from geoortho.stereo.fusion import fuse_dsms

    grid = GeoGrid.from_bounds((0.0, 0.0, 4.0, 1.0), 1.0, "EPSG:32723")
    nan = np.nan
    layers = [[10.0, 10.0, 10.0, nan], [10.2, 13.0, nan, nan], [9.9, 16.0, nan, nan]]
    dsms = [GriddedDSM(grid, np.array([row]), np.array([[5, 5, 5, 0]]), np.array([[0.1, 0.1, 0.3, nan]]))
            for row in layers]
    fused, stats = fuse_dsms(dsms, agree_m=0.5)
    # cell 0: all agree -> their median; cell 1: 10, 13, 16 around 13: only 13 within 0.5 m -> one pair agrees,
    # rejected; cell 2: one pair only -> kept with its own spread; cell 3: nothing
    np.testing.assert_allclose(fused.height[0, :3], [10.0, nan, 10.0])
    assert np.isnan(fused.height[0, 3]) and fused.count[0].tolist() == [15, 0, 5, 0]
    assert fused.spread[0, 2] == pytest.approx(0.3)
    assert stats == {"cells_two_or_more_pairs": 2, "cells_one_pair": 1, "cells_rejected_by_agreement": 1}


def test_fuse_dsms_short_base_pairs_only_fill():
    """fill_only: the short-base pairs' DSMs (fused apart) give only the cells no other pair has a height on."""
    from geoortho.grid import GeoGrid
    from geoortho.stereo.dsm import GriddedDSM
    from geoortho.stereo.fusion import fuse_dsms

    grid = GeoGrid.from_bounds((0.0, 0.0, 4.0, 1.0), 1.0, "EPSG:32723")
    nan = np.nan
    layers = [[10.0, nan, 12.0, nan], [10.1, nan, nan, nan], [11.0, 20.0, 15.0, nan]]  # the last: short base
    dsms = [GriddedDSM(grid, np.array([row]), np.array([[4, 4, 4, 0]]), np.array([[0.1, 0.1, 0.1, nan]]))
            for row in layers]
    fused, stats = fuse_dsms(dsms, agree_m=0.5, fill_only=[False, False, True])
    np.testing.assert_allclose(fused.height[0], [10.05, 20.0, 12.0, nan])  # cell 1 only from the short base
    assert stats["cells_filled"] == 1 and fused.count[0].tolist() == [8, 4, 4, 0]
    plain, _ = fuse_dsms(dsms, agree_m=0.5)
    assert np.isnan(plain.height[0, 2])  # 12 and 15 disagree: rejected when fused alike
    same, _ = fuse_dsms(dsms, agree_m=0.5, fill_only=[True, True, True])  # all short: fused alike
    np.testing.assert_array_equal(same.height, plain.height)


def test_tiled_sgm_finds_a_shift_outside_one_tiles_range():
    """Two halves shifted by different disparities; the blocks' ranges say where each is; the tiles find both."""
    from geoortho.stereo.ranges import BlockRanges, tiled_sgm

    rng = np.random.default_rng(4)
    tex = rng.uniform(0, 255, (96, 400)).astype(np.float32)
    left = np.zeros((96, 320), np.float32)
    right = np.zeros((96, 320), np.float32)
    left[:, :160], right[:, :160] = tex[:, 40:200], tex[:, 50:210]  # left x = right x + 10: d = +10
    left[:, 160:], right[:, 160:] = tex[:, 200:360], tex[:, 170:330]  # left x = right x - 30: d = -30
    lo = np.array([[6.0] * 5 + [-34.0] * 5] * 3)
    ranges = BlockRanges(lo, lo + 8, np.zeros(lo.shape + (2,)), 32)
    d, tiles = tiled_sgm(left, right, ranges, tile_px=64, overlap_px=16)
    assert {tuple(t["disparity_range"]) for t in tiles} >= {(6, 14), (-34, -26)}
    assert np.isfinite(d[8:88, 60:140]).mean() > 0.9 and np.isfinite(d[8:88, 190:280]).mean() > 0.9
    assert np.nanmedian(d[8:88, 60:140]) == pytest.approx(10, abs=0.05)
    assert np.nanmedian(d[8:88, 190:280]) == pytest.approx(-30, abs=0.05)
    one_range = BlockRanges(np.full(lo.shape, 6.0), np.full(lo.shape, 14.0), np.zeros(lo.shape + (2,)), 32)
    d1, _ = tiled_sgm(left, right, one_range, tile_px=64, overlap_px=16)
    assert not (np.abs(d1[8:88, 190:280] + 30) < 0.5).any()  # the tie points' one range misses the right half


# --- pairs and fusion on the triplet -----------------------------------------------------------------------------

def test_select_pairs_of_the_triplet(triplet):
    from geoortho.stereo.fusion import scene_height, select_pairs

    scene, _ = triplet
    images, models, valids = scene_arrays(scene)
    h0 = scene_height(models, images=images, valids=valids)
    assert abs(h0 - scene.config.ground_h_m) < 3.0
    pairs = select_pairs(models, h0)
    geo = {(p.i, p.j): p for p in pairs}
    assert geo[(0, 1)].overlap == pytest.approx(0.7, abs=0.05) and geo[(0, 2)].overlap == pytest.approx(0.4, abs=0.07)
    # base 14.4 m (28.8 m) at 96 m: 0.15 (0.30)
    assert geo[(0, 1)].base_to_height == pytest.approx(0.15, abs=0.01)
    assert geo[(0, 2)].base_to_height == pytest.approx(0.30, abs=0.02)
    assert all(p.selected for p in pairs)
    one = select_pairs(models, h0, max_pairs_per_image=1)
    assert [(p.i, p.j) for p in one if p.selected] == [(0, 2)]
    assert all("already in 1 chosen pairs" in p.reason for p in one if not p.selected)
    far = select_pairs(models, h0, min_overlap=0.5)
    assert not geo_of(far)[(0, 2)].selected and "overlap 0.3" in geo_of(far)[(0, 2)].reason


def geo_of(pairs):
    return {(p.i, p.j): p for p in pairs}


def test_fused_triplet_more_complete_and_no_less_accurate(triplet):
    """Measured (seed 3): fused 16240 cells against the best pair's 11966 (1.36 x); on each pair's own cells the
    fused median |dh| is 0.040 / 0.084 / 0.049 m against the pair's 0.047 / 0.103 / 0.071 m, the p90 0.22-0.59 m
    against 0.50-0.63 m."""
    from geoortho.stereo.fusion import fused_dsm

    scene, _ = triplet
    images, models, valids = scene_arrays(scene)
    per_pair = []
    dsm, summary = fused_dsm(images, models, valids=valids, pair_dsms=per_pair)
    assert summary["fusion"] == "points" and summary["pairs_used"] == 3 and len(per_pair) == 3
    truth, buildings = truth_on(scene, dsm.grid)
    err = np.abs(dsm.height - truth)
    ok = np.isfinite(err)
    best = max(int(np.isfinite(d.height).sum()) for _, d in per_pair)
    assert ok.sum() > 1.25 * best
    assert np.median(err[ok & ~buildings]) < 0.1  # half the GSD on open ground
    for choice, d in per_pair:
        e = np.abs(d.height - truth)
        own = np.isfinite(e)
        both = own & ok
        assert both.sum() > 0.97 * own.sum()  # the fusion keeps (nearly) every cell a pair has
        assert np.median(err[both]) <= np.median(e[own]) + 0.003, (choice, np.median(err[both]), np.median(e[own]))
        assert np.percentile(err[both], 90) <= np.percentile(e[own], 90) + 0.02


def test_cli_triplet_prints_every_pair_and_its_reason(triplet, tmp_path, capsys):
    scene, paths = triplet
    out, rep = tmp_path / "dsm.tif", tmp_path / "run.json"
    code, stdout, err = _run(capsys, *paths, "-o", out, "--report", rep, "--max-pairs-per-image", "1")
    assert code == 0, err
    lines = stdout.strip().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("stereo: 1 pairs fused (points)")
    assert f"pair {paths[0].name} + {paths[2].name}: selected: overlap 0.3" in stdout
    assert stdout.count("not used: image ") == 2
    summary = json.loads(rep.read_text())
    assert [p["selected"] for p in summary["pairs"]] == [True, False, False]
    assert summary["pairs"][0]["points"] > 10000
    with rasterio.open(out) as ds:
        assert ds.count == 3 and ds.tags()["VERTICAL_REFERENCE"] == "ellipsoid"
        assert np.isfinite(ds.read(1)).sum() == summary["cells_with_height"]


def test_cli_min_base_to_height_refuses_the_short_base_pairs(triplet, tmp_path, capsys):
    scene, paths = triplet
    out, rep = tmp_path / "dsm.tif", tmp_path / "run.json"
    code, stdout, err = _run(capsys, *paths, "-o", out, "--report", rep, "--min-base-to-height", "0.2")
    assert code == 0, err
    assert stdout.count("not used: base/height 0.14") == 2 and "outside 0.2..1" in stdout
    summary = json.loads(rep.read_text())
    assert [p["selected"] for p in summary["pairs"]] == [True, False, False] and summary["pairs_used"] == 1
    assert summary["pairs"][0]["base_to_height"] > 0.2


# --- DEM-predicted ranges -----------------------------------------------------------------------------------------

def test_tower_outside_the_tie_points_range_is_matched_with_the_dem(tower, tmp_path, capsys):
    """Measured: no tie point within 1 m of the roof (tie disparities 63..75 px, the roof's about 105 px); without
    the DEM 0 of the tower's 64 cells within 1 m of its roof, with the DEM (its true DSM, margin 5 m) 42."""
    from geoortho.stereo.pipeline import stereo_dsm

    scene, paths, dem_path = tower
    roof = scene.terrain.buildings[-1]
    images, models, valids = scene_arrays(scene)
    plain, s_plain = stereo_dsm(*images, *models, valid1=valids[0], valid2=valids[1], resolution_m=0.4)
    out = tmp_path / "dsm.tif"
    code, stdout, err = _run(capsys, *paths, "-o", out, "--res", "0.4", "--dem", dem_path, "--dem-vertical",
                             "ellipsoid", "--report", tmp_path / "r.json")
    assert code == 0, err
    assert "disparities from the DEM" in stdout
    s_dem = json.loads((tmp_path / "r.json").read_text())
    # the premise: the roof is outside the range the tie points give
    from geoortho.stereo.calibrated import calibrated_rectification, to_rectified

    rect = calibrated_rectification(*models)
    cx, cy = 0.5 * (roof.xmin + roof.xmax), 0.5 * (roof.ymin + roof.ymax)
    from geoortho.crs import transform_xy

    lon, lat = transform_xy(scene.terrain.grid.crs, "EPSG:4326", np.array([cx]), np.array([cy]))
    u = [to_rectified(rect, m, k, *m.ground_to_image(lon, lat, np.array([roof.roof_h_m])))[0][0]
         for k, m in enumerate(models)]
    roof_d = u[0] - u[1]
    assert roof_d > s_plain["disparity_range"][1] + 10 and s_dem["tie_disparity_range"] == s_plain["disparity_range"]
    assert s_dem["disparity_range"][0] <= roof_d <= s_dem["disparity_range"][1]

    def on_roof(height, grid):
        x, y = grid.xy()
        inside = roof.contains(x, y)
        return int(inside.sum()), int((np.abs(height[inside] - roof.roof_h_m) < 1.0).sum())

    n, matched_plain = on_roof(plain.height, plain.grid)
    with rasterio.open(out) as ds:
        from geoortho.grid import GeoGrid

        grid = GeoGrid(scene.terrain.grid.crs, ds.transform, (ds.height, ds.width))
        n_dem, matched_dem = on_roof(ds.read(1), grid)
    assert n >= 40 and n_dem >= 40
    assert matched_plain <= 0.05 * n and matched_dem >= 0.5 * n_dem
    assert s_dem["cells_with_height"] >= s_plain["cells_with_height"]


# --- the command line's errors -----------------------------------------------------------------------------------

@pytest.mark.parametrize("case", ["one_image", "twice", "models", "margin", "cap", "overlap", "dem_missing",
                                  "dem_vertical", "exists", "ranges_dem", "disparity_margin", "min_bh"])
def test_bad_inputs_one_line_exit_2(triplet, tower, tmp_path, capsys, case):
    _, paths = triplet
    out = tmp_path / "d.tif"
    args = {"one_image": ([paths[0]], "stereo takes two or more images"),
            "twice": ([paths[0], paths[1], paths[0]], "an image is given twice"),
            "models": ([*paths, "--model", str(paths[0]).replace(".tif", ".camera.json")],
                       "--model is given once per image (3 times), got 1"),
            "margin": ([*paths, "--dem-margin", "-1"], "--dem-margin must be >= 0"),
            "cap": ([*paths, "--max-pairs-per-image", "0"], "--max-pairs-per-image must be at least 1"),
            "overlap": ([*paths, "--min-overlap", "1.5"], "--min-overlap must be in [0, 1)"),
            "dem_missing": ([*paths, "--dem", tmp_path / "nope.tif", "--dem-vertical", "ellipsoid"],
                            "nope.tif: DEM file not found"),
            "dem_vertical": ([*paths, "--dem", tower[2]], "state it with --dem-vertical"),
            "exists": ([*paths], "d.tif"),
            "ranges_dem": ([*paths, "--ranges", "dem"], "--ranges dem needs --dem DEM or --height H"),
            "disparity_margin": ([*paths, "--disparity-margin", "20"], "--disparity-margin is for a pair"),
            "min_bh": ([*paths, "--min-base-to-height", "1"], "--min-base-to-height must be in [0, 1)")}[case]
    if case == "exists":
        out.write_bytes(b"earlier")
    code, stdout, err = _run(capsys, *args[0], "-o", out)
    assert code == 2 and err.count("\n") == 1 and err.startswith("geoortho: error:") and args[1] in err, err
    assert (out.read_bytes() == b"earlier") if case == "exists" else not out.exists()


# --- satellite images: the Pleiades pair is two images only; two crops of one acquisition make a third ------------

def test_satellite_images_fuse_by_their_pair_dsms(data_dir, tmp_path, capsys):
    """Two overlapping crops of img_01 (one acquisition: no stereo base between them, so that pair is refused by its
    base/height) and the part of img_02 that sees both: the two real pairs are matched in epipolar tiles on one grid
    and fused by their DSMs; against s2p's DSM as the pair's own figures are."""
    from conftest import need
    from geoortho.stereo.satellite import dsm_difference

    d = data_dir / "pleiades-reunion-pair"
    need(d / "img_01.tif")
    from geoortho.plugins import load_plugins

    m1 = load_plugins().open_for_image(str(d / "img_01.tif"))
    m2 = load_plugins().open_for_image(str(d / "img_02.tif"))
    lon, lat = m1.image_to_ground(np.array([384.0, 736.0]), np.array([384.0, 640.0]), 2320.0)
    x2, y2 = m2.ground_to_image(lon, lat, 2320.0)
    c2, r2 = int(x2.min()) - 60, int(y2.min()) - 60
    write_rpc_crop(d / "img_01.tif", tmp_path / "a.tif", 384, 384, 224, 256)
    write_rpc_crop(d / "img_01.tif", tmp_path / "b.tif", 512, 384, 224, 256)
    write_rpc_crop(d / "img_02.tif", tmp_path / "c.tif", c2, r2, int(x2.max()) + 60 - c2, int(y2.max()) + 60 - r2)
    out, rep = tmp_path / "dsm.tif", tmp_path / "r.json"
    paths = [tmp_path / n for n in ("a.tif", "b.tif", "c.tif")]
    code, stdout, err = _run(capsys, *paths, "-o", out, "--res", "0.5", "--crs", "EPSG:32740", "--report", rep)
    assert code == 0, err
    summary = json.loads(rep.read_text())
    pairs = {tuple(p["images"]): p for p in summary["pairs"]}
    assert summary["satellite"] and summary["fusion"] == "dsms" and summary["pairs_used"] == 2
    assert not pairs[(0, 1)]["selected"] and "base/height 0.0" in pairs[(0, 1)]["reason"]
    assert pairs[(0, 2)]["selected"] and pairs[(1, 2)]["selected"]
    assert 2200 < summary["scene_height_m"] < 2450
    assert "a.tif + b.tif: not used: base/height" in stdout
    with rasterio.open(out) as ds, rasterio.open(d / "dsm_s2p.tif") as ref:
        h = ds.read(1)
        from rasterio.warp import Resampling, reproject

        on_ref = np.full((ref.height, ref.width), np.nan, np.float32)
        reproject(h, on_ref, src_transform=ds.transform, src_crs=ds.crs, dst_transform=ref.transform,
                  dst_crs=ref.crs, resampling=Resampling.nearest, src_nodata=np.nan, dst_nodata=np.nan)
        diff = dsm_difference(on_ref, ref.read(1), footprint=np.isfinite(on_ref) | np.isfinite(ref.read(1)))
    assert diff["cells_compared"] > 30000
    assert diff["median_abs_dh_m"] < 0.5 and diff["p90_abs_dh_m"] < 1.5
    both = [pairs[k]["cells_with_height"] for k in ((0, 2), (1, 2))]
    assert summary["cells_with_height"] > 1.2 * max(both)  # the two crops' pairs cover more than either


def test_satellite_pair_with_a_dem_takes_the_tiles_heights_from_it(data_dir, tmp_path, capsys):
    """--dem on an RPC pair: each epipolar tile's height range is where the tile meets the DEM (s2p's DSM of the
    pair here: 2270-2376 m), widened by --dem-margin, not its tie points' range plus 20 m."""
    from conftest import need

    d = data_dir / "pleiades-reunion-pair"
    need(d / "img_01.tif")
    _crop_pair(d, tmp_path, 384, 384, 256, 256)
    out, rep = tmp_path / "dsm.tif", tmp_path / "r.json"
    code, stdout, err = _run(capsys, tmp_path / "a.tif", tmp_path / "b.tif", "-o", out, "--res", "0.5", "--crs",
                             "EPSG:32740", "--dem", d / "dsm_s2p.tif", "--dem-vertical", "ellipsoid",
                             "--dem-margin", "3", "--report", rep)
    assert code == 0, err
    assert "tile heights from the DEM" in stdout
    summary = json.loads(rep.read_text())
    with rasterio.open(d / "dsm_s2p.tif") as ref:
        s2p = ref.read(1)
    lo, hi = np.nanmin(s2p), np.nanmax(s2p)
    for h0, h1 in summary["tile_heights_from_dem_m"]:
        assert lo - 3.01 <= h0 < h1 <= hi + 3.01
    assert summary["stated_vertical_max_px"] < 0.1 and summary["cells_with_height"] > 20000


def test_tower_is_matched_coarse_to_fine_without_a_dem(tower, tmp_path, capsys):
    """--ranges pyramid over a range wide enough for the tower (the tie points' plus 40 px): the same DSM as one SGM
    over that whole range (cells, heights, the tower's roof), from a smaller cost volume. Measured: 0.68 of the
    cost volume, 11 122 cells against 11 098, median difference 0.00003 m, median / p90 |dh| against the truth
    0.087 / 0.707 m against 0.086 / 0.712 m, 41 of the roof's 64 cells."""
    from geoortho.grid import GeoGrid
    from geoortho.stereo.pipeline import stereo_dsm

    scene, paths, _ = tower
    roof = scene.terrain.buildings[-1]
    out = tmp_path / "dsm.tif"
    code, stdout, err = _run(capsys, *paths, "-o", out, "--res", "0.4", "--ranges", "pyramid",
                             "--disparity-margin", "40", "--report", tmp_path / "r.json")
    assert code == 0, err
    assert "disparities from the x4 level" in stdout and "cost volume" in stdout
    s = json.loads((tmp_path / "r.json").read_text())
    with rasterio.open(out) as ds:
        h = ds.read(1)
        grid = GeoGrid(scene.terrain.grid.crs, ds.transform, (ds.height, ds.width))
    images, models, valids = scene_arrays(scene)
    full, s_full = stereo_dsm(*images, *models, valid1=valids[0], valid2=valids[1], grid=grid, margin_px=40)
    assert s["ranges"] == "pyramid" and s["tie_disparity_range"] == s_full["tie_disparity_range"]
    assert s["cost_volume"] < 0.75 * s_full["cost_volume"], (s["cost_volume"], s_full["cost_volume"])
    truth, _ = truth_on(scene, grid)
    both = np.isfinite(h) & np.isfinite(full.height)
    assert abs(np.isfinite(h).sum() / np.isfinite(full.height).sum() - 1) < 0.03
    assert both.sum() > 0.95 * np.isfinite(full.height).sum()
    assert np.median(np.abs(h - full.height)[both]) < 0.01
    e_p, e_f = np.abs(h - truth)[np.isfinite(h)], np.abs(full.height - truth)[np.isfinite(full.height)]
    assert np.median(e_p) < np.median(e_f) + 0.005 and np.percentile(e_p, 90) < np.percentile(e_f, 90) + 0.05
    x, y = grid.xy()
    inside = roof.contains(x, y)
    assert (np.abs(h[inside] - roof.roof_h_m) < 1.0).sum() >= 0.5 * inside.sum()  # the tower: as with the DEM


def test_satellite_pair_coarse_to_fine_inside_its_tiles(data_dir, tmp_path, capsys):
    """--ranges pyramid on an RPC pair: within each epipolar tile the blocks' ranges from the tile reduced four
    times; the same DSM as each tile's whole range (the same tiles), from a smaller cost volume. Measured on this
    384 x 256 crop (one tile): 0.94 of the cost volume, 99.6 % of the cells in common, median / p90 difference
    0.0006 / 0.030 m."""
    from conftest import need
    from geoortho.crs import as_crs
    from geoortho.plugins import load_plugins
    from geoortho.stereo.fusion import satellite_pair_dsm
    from geoortho.stereo.satellite import epipolar_tiles

    d = data_dir / "pleiades-reunion-pair"
    need(d / "img_01.tif")
    _crop_pair(d, tmp_path, 512, 384, 384, 256)
    out, rep = tmp_path / "dsm.tif", tmp_path / "r.json"
    code, stdout, err = _run(capsys, tmp_path / "a.tif", tmp_path / "b.tif", "-o", out, "--res", "0.5", "--crs",
                             "EPSG:32740", "--ranges", "pyramid", "--report", rep)
    assert code == 0, err
    assert "ranges pyramid, cost volume" in stdout
    s = json.loads(rep.read_text())
    assert s["ranges"] == "pyramid" and s["cells_with_height"] > 20000
    models = [load_plugins().open_for_image(str(tmp_path / n)) for n in ("a.tif", "b.tif")]
    images = []
    for n in ("a.tif", "b.tif"):
        with rasterio.open(tmp_path / n) as src:
            images.append(src.read(1).astype(np.float64))
    tiles = epipolar_tiles(*images, *models)
    full, s_full = satellite_pair_dsm(*images, *models, resolution_m=0.5, crs=as_crs("EPSG:32740"), tiles=tiles)
    pyr, s_pyr = satellite_pair_dsm(*images, *models, grid=full.grid, tiles=tiles, ranges="pyramid")
    assert s_full["ranges"] == "full" and s_pyr["ranges"] == "pyramid"
    assert s_pyr["cost_volume"] < 0.98 * s_full["cost_volume"], (s_pyr["cost_volume"], s_full["cost_volume"])
    both = np.isfinite(full.height) & np.isfinite(pyr.height)
    assert both.sum() > 0.97 * np.isfinite(full.height).sum()
    dh = np.abs(full.height - pyr.height)[both]
    assert np.median(dh) < 0.01 and np.percentile(dh, 90) < 0.1
