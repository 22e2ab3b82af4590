"""Satellite pairs in epipolar tiles (geoortho/stereo/epipolar_tiles.py, satellite.py) on the Pleiades pair over
La Reunion (RPCs in the GeoTIFF tags), checked against s2p's own RPC correspondences and s2p's DSM of the pair."""

import numpy as np
import pytest
import rasterio

from conftest import need
from geoortho.plugins import load_plugins
from geoortho.stereo.epipolar_tiles import (EpipolarError, affine_fundamental, apply_affine, pointing_correction,
                                            resample_tile, tile_geometry)
from geoortho.stereo.satellite import dsm_difference, epipolar_tile, half_pixel_points, satellite_dsm, tiles_summary

PAIR = "pleiades-reunion-pair"


@pytest.fixture(scope="module")
def pleiades(data_dir):
    d = data_dir / PAIR
    reg = load_plugins()
    models, images = [], []
    for name in ("img_01.tif", "img_02.tif"):
        path = need(d / name)
        models.append(reg.open_for_image(str(path)))
        with rasterio.open(path) as src:
            images.append(src.read(1).astype(np.float64))
    return images, models, d


def test_affine_fundamental_recovers_an_affine_pair():
    rng = np.random.default_rng(0)
    x1, y1 = rng.uniform(0, 500, (2, 200))
    d = rng.uniform(-20, 20, 200)  # disparity along a rotated epipolar direction, rows shared after rotation
    t = np.deg2rad(12.0)
    u, v = np.cos(t) * x1 + np.sin(t) * y1, -np.sin(t) * x1 + np.cos(t) * y1
    x2, y2 = 1.1 * (np.cos(t) * (u - d) - np.sin(t) * v) + 3.0, 1.1 * (np.sin(t) * (u - d) + np.cos(t) * v) - 7.0
    a, b, c, dd, e = affine_fundamental(x1, y1, x2, y2)
    assert np.abs(a * x2 + b * y2 + c * x1 + dd * y1 + e).max() < 1e-9
    assert np.hypot(c, dd) == pytest.approx(1.0) and dd > 0
    with pytest.raises(EpipolarError):
        affine_fundamental(x1[:3], y1[:3], x2[:3], y2[:3])


def test_resample_tile_follows_the_gdal_pixel_convention():
    rows, cols = np.mgrid[0:80, 0:90]
    ramp = (cols + 0.5) + 2.0 * (rows + 0.5)  # f(x, y) = x + 2 y at GDAL pixel centres
    t = np.deg2rad(20.0)
    A = np.array([[np.cos(t), np.sin(t), 5.0], [-np.sin(t), np.cos(t), 40.0], [0, 0, 1.0]])
    out, ok = resample_tile(ramp, A, (60, 70))
    v, u = np.mgrid[0:60, 0:70] + 0.5
    x, y = apply_affine(np.linalg.inv(A), u, v)
    assert ok.sum() > 1000
    err = np.abs(out[ok] - (x + 2 * y)[ok])  # the cubic spline is exact on a ramp but near the edges
    assert np.median(err) < 1e-4 and err.max() < 5e-3  # 5e-3 of a ramp of slope 2.2 per px: 0.002 px


def test_half_pixel_points_interpolate_between_agreeing_neighbours():
    d = np.array([[1.0, 2.0, 9.0], [1.5, 2.5, np.nan]])
    ok = np.isfinite(d)
    u, v, dd = half_pixel_points(d, ok)
    pts = {(a, b): c for a, b, c in zip(u, v, dd)}
    assert len(pts) == len(u) == 5 + 2 + 2
    assert pts[(0.5, 0.5)] == 1.0 and pts[(2.5, 0.5)] == 9.0 and (2.5, 1.5) not in pts  # the matched pixels
    assert pts[(1.0, 0.5)] == 1.5 and (2.0, 0.5) not in pts  # 2 -> 9 is a jump: nothing between
    assert pts[(1.0, 1.5)] == 2.0 and pts[(0.5, 1.0)] == 1.25 and pts[(1.5, 1.0)] == 2.25
    assert (1.0, 1.0) not in pts  # 1, 2, 1.5, 2.5 spread over more than 1 px
    u, v, dd = half_pixel_points(d, ok, max_step_px=3.0)
    assert dict(zip(zip(u, v), dd))[(1.0, 1.0)] == 1.75
    assert len(u) == 5 + 2 + 2 + 1


def test_tile_geometry_against_s2p_rpc_correspondences(pleiades):
    """s2p's matches_from_rpc (its own RPC code, heights -20..2610 m over img_01's (100, 100, 200, 200)) rectified by
    our tile geometry for that window and range: their rows agree within the stated vertical disparity plus the
    0.057 px by which s2p's RPC code and GDAL's differ."""
    (_, _), (m1, m2), d = pleiades
    xy = np.loadtxt(need(d / "unit_matches_from_rpc.txt"))
    tile = tile_geometry(m1, m2, (100, 100, 200, 200), (-20.0, 2610.0))
    _, v1 = apply_affine(tile.A1, xy[:, 0], xy[:, 1])
    u2, v2 = apply_affine(tile.A2, xy[:, 2], xy[:, 3])
    assert np.abs(v1 - v2).max() <= tile.stated_vertical_px + 0.06
    # over the scene's own height range the affine model is far better than the goal of 0.1 px
    small = tile_geometry(m1, m2, (100, 100, 200, 200), (2250.0, 2400.0))
    assert small.stated_vertical_px < 0.02
    assert small.stated_vertical_px < tile.stated_vertical_px


def test_pointing_correction_removes_a_known_row_shift(pleiades):
    (_, _), (m1, m2), _ = pleiades
    tile = tile_geometry(m1, m2, (300, 300, 256, 256), (2250.0, 2400.0))
    rng = np.random.default_rng(1)
    x1, y1 = rng.uniform(300, 556, (2, 60))
    h = rng.uniform(2250, 2400, 60)
    x2, y2 = m2.ground_to_image(*m1.image_to_ground(x1, y1, h), h)
    u2, v2 = apply_affine(tile.A2, x2, y2)
    x2s, y2s = apply_affine(np.linalg.inv(tile.A2), u2, v2 - 0.6)  # image 2's content 0.6 rectified rows lower
    fixed = pointing_correction(tile, np.column_stack([x1, y1]), np.column_stack([x2s, y2s]))
    assert fixed.pointing["shift_px"] == pytest.approx(0.6, abs=0.01)
    assert fixed.pointing["after_p95_abs_px"] < 0.02
    assert pointing_correction(tile, np.zeros((2, 2)), np.zeros((2, 2))).pointing["corrected"] is False


def test_pleiades_tile_stated_and_confirmed_by_tie_points(pleiades):
    """One 256-px tile: its height range from SIFT tie points of the tile, its pointing correction from the same points
    refined by least-squares matching (each with its precision, after an outlier test). The stated vertical
    disparity is far below 0.1 px; the tie points' residual rows after the shift are below 0.1 px at the median, the
    shift known to < 0.01 px, and the least-squares points are about twice as precise as the NCC-refined ones."""
    (a, b), (m1, m2), _ = pleiades
    tiles = epipolar_tile(a, b, m1, m2, (384, 384, 256, 256), (2200.0, 2450.0))
    assert len(tiles) == 1
    t = tiles[0]
    assert 2200 <= t.heights[0] < t.heights[1] <= 2450
    assert t.stated_vertical_px < 0.1
    p = t.pointing
    assert p["corrected"] and p["ties"] >= 150 and p["outliers"] < 0.1 * p["ties"]
    assert 0.4 < p["shift_px"] < 1.0  # the pair's relative pointing error here, about 0.7 px
    assert p["shift_se_px"] < 0.01 and p["sigma_v_median_px"] < 0.05
    assert p["after_median_abs_px"] < 0.1 and p["after_rms_se_px"] < 0.01
    assert p["after_median_abs_px"] < p["before_median_abs_px"] / 5
    ncc = epipolar_tile(a, b, m1, m2, (384, 384, 256, 256), (2200.0, 2450.0), lsm_half_size=None)[0].pointing
    assert p["after_median_abs_px"] < 0.7 * ncc["after_median_abs_px"]
    assert abs(p["shift_px"] - ncc["shift_px"]) < 0.05
    s = tiles_summary(tiles)
    assert s["tiles"] == 1 and s["stated_vertical_max_px"] == t.stated_vertical_px
    assert s["worst_tile_shift_se_px"] == p["shift_se_px"]


def test_pleiades_tile_dsm_against_s2p(pleiades):
    """One 192-px tile matched, triangulated through the RPCs and gridded on s2p's grid: within the goals on the
    cells both have, and as complete as s2p inside the tile's cells."""
    from geoortho.crs import as_crs
    from geoortho.grid import GeoGrid

    (a, b), (m1, m2), d = pleiades
    with rasterio.open(need(d / "dsm_s2p.tif")) as src:
        ref = src.read(1)
        grid = GeoGrid(as_crs(src.crs.to_wkt()), src.transform, ref.shape)
    tiles = epipolar_tile(a, b, m1, m2, (400, 400, 192, 192), (2200.0, 2450.0))
    dsm, summary = satellite_dsm(a, b, m1, m2, grid=grid, tiles=tiles)
    v = np.isfinite(dsm.height)
    rr, cc = np.nonzero(v)
    box = np.zeros_like(v)
    box[rr.min() + 10:rr.max() - 10, cc.min() + 10:cc.max() - 10] = True  # inside the tile's (rotated) footprint
    diff = dsm_difference(dsm.height, ref, box)
    assert diff["cells_compared"] > 20000
    assert diff["completeness"] >= diff["reference_completeness"] - 0.03
    assert diff["median_abs_dh_m"] < 0.5 and diff["p90_abs_dh_m"] < 1.5
    assert summary["median_ray_miss_m"] < 0.2  # the pointing correction makes the rays meet


def _crop_with_rpc(src_path, dst_path, col0, row0, cols, rows):
    """A crop of an RPC image with its RPCs moved to the crop's pixels (the offsets are in crop pixels)."""
    with rasterio.open(src_path) as src:
        data = src.read(window=rasterio.windows.Window(col0, row0, cols, rows))
        rpc = src.rpcs
        rpc.samp_off -= col0
        rpc.line_off -= row0
        profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype=data.dtype.name)
    with rasterio.open(dst_path, "w", rpcs=rpc, **profile) as dst:
        dst.write(data)


def test_geoortho_stereo_takes_an_rpc_pair_through_epipolar_tiles(pleiades, tmp_path, capsys):
    from geoortho.cli import main

    (_, _), (m1, m2), d = pleiades
    # a 256-px crop of img_01 and the part of img_02 that sees it (plus a margin)
    lon, lat = m1.image_to_ground(np.array([384.0, 640.0]), np.array([384.0, 640.0]), 2320.0)
    x2, y2 = m2.ground_to_image(lon, lat, 2320.0)
    c2, r2 = int(x2.min()) - 60, int(y2.min()) - 60
    _crop_with_rpc(d / "img_01.tif", tmp_path / "a.tif", 384, 384, 256, 256)
    _crop_with_rpc(d / "img_02.tif", tmp_path / "b.tif", c2, r2, int(x2.max()) + 60 - c2, int(y2.max()) + 60 - r2)
    out = tmp_path / "dsm.tif"
    with pytest.raises(SystemExit) as exc:
        main(["stereo", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "-o", str(out), "--res", "0.5",
              "--crs", "EPSG:32740"])
    cap = capsys.readouterr()
    assert exc.value.code == 0, cap.err
    assert "epipolar tiles" in cap.out and "pointing correction" in cap.out and "held out" in cap.out
    with rasterio.open(out) as dsm, rasterio.open(d / "dsm_s2p.tif") as ref:
        assert dsm.count == 3 and dsm.tags()["VERTICAL_REFERENCE"] == "ellipsoid"
        h = dsm.read(1)
        r, c = np.nonzero(np.isfinite(h))
        t, u = dsm.transform, ref.transform
        x, y = t.c + t.a * (c + 0.5), t.f + t.e * (r + 0.5)
        cc, rr = np.floor((x - u.c) / u.a).astype(int), np.floor((y - u.f) / u.e).astype(int)
        inside = (rr >= 0) & (rr < ref.height) & (cc >= 0) & (cc < ref.width)
        s2p = ref.read(1)[rr[inside], cc[inside]]
        dh = h[np.isfinite(h)][inside] - s2p
    dh = dh[np.isfinite(dh)]
    assert dh.size > 20000
    assert np.median(np.abs(dh)) < 0.5 and np.percentile(np.abs(dh), 90) < 1.5


def test_geoortho_stereo_the_same_rpc_image_twice_is_one_line_error(pleiades, tmp_path, capsys):
    from geoortho.cli import main

    (_, _), (_, _), d = pleiades
    _crop_with_rpc(d / "img_01.tif", tmp_path / "a.tif", 384, 384, 200, 200)
    _crop_with_rpc(d / "img_01.tif", tmp_path / "b.tif", 384, 384, 200, 200)  # the same view under another name
    out = tmp_path / "dsm.tif"
    with pytest.raises(SystemExit) as exc:
        main(["stereo", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "-o", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.startswith("geoortho: error: ") and "no stereo base" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_tile_geometry_of_a_pushbroom_pair():
    """Any plugin's models: two synthetic line-scan cameras (the pushbroom plugin, across-track stereo with a base
    over height of about 0.1, 5 m GSD). The stated vertical disparity bounds that of random points of the tile at random
    heights, and the tile's disparity range holds their disparities."""
    from geoortho_pushbroom.synthetic import synthetic_pushbroom

    m1 = synthetic_pushbroom(width=1000, height=1000, gsd_m=5.0)
    lon, lat = m1.image_to_ground(500.0, 500.0, 0.0)
    probe = synthetic_pushbroom(width=1000, height=1000, gsd_m=5.0, roll_rad=0.1)
    plon, plat = probe.image_to_ground(500.0, 500.0, 0.0)
    m2 = synthetic_pushbroom(lon + (lon - plon), lat + (lat - plat), width=1000, height=1000, gsd_m=5.0,
                             roll_rad=0.1)
    window, heights = (300, 300, 400, 400), (0.0, 1500.0)
    tile = tile_geometry(m1, m2, window, heights)
    assert tile.stated_vertical_px < 0.1
    rng = np.random.default_rng(2)
    x1, y1 = rng.uniform(300, 700, (2, 500))
    h = rng.uniform(*heights, 500)
    x2, y2 = m2.ground_to_image(*m1.image_to_ground(x1, y1, h), h)
    assert np.all((x2 > 0) & (x2 < 1000) & (y2 > 0) & (y2 < 1000))  # the two images see the tile
    u1, v1 = apply_affine(tile.A1, x1, y1)
    u2, v2 = apply_affine(tile.A2, x2, y2)
    assert np.abs(v1 - v2).max() <= tile.stated_vertical_px + 1e-6
    d = u1 - u2
    assert tile.disparity_range[0] <= d.min() and d.max() <= tile.disparity_range[1]
    assert d.max() - d.min() > 15  # a real stereo base: ~30 px of parallax over the 1500 m


def _synthetic_pointing(n=1600, sigma=0.03, seed=3):
    """Tie points of 4 tiles of a 1024-px image: a shift per tile, a step of 0.3 px at image 2's column 840 (as on
    the Pleiades pair), noise of ``sigma``."""
    from geoortho.stereo.pointing import PointingTies

    rng = np.random.default_rng(seed)
    xy1 = rng.uniform(0, 1024, (n, 2))
    tile = (xy1[:, 0] >= 512).astype(int) + 2 * (xy1[:, 1] >= 512)
    x2 = xy1[:, 0] + 3.0
    step = np.where(x2 < 840, 0.1, -0.2)
    dv = np.array([0.70, 0.75, 0.72, 0.72])[tile] + step + rng.normal(0, sigma, n)
    return PointingTies(tile, xy1, x2, dv, np.full(n, sigma)), step


def test_column_profile_recovers_a_step_at_a_detector_column():
    from geoortho.stereo.pointing import fit_pointing, profile_at

    ties, step = _synthetic_pointing()
    fit = fit_pointing(ties, 4, knot_px=16.0, span=(0, 1030))
    shifts, profile, inl = fit.shifts, fit.profile, fit.inliers
    g = profile_at(profile, ties.x2)
    far = np.abs(ties.x2 - 840) > 48  # away from the step (the penalty spreads it over three knots)
    assert inl.mean() > 0.95  # the points on the step itself may be outliers
    # the shifts carry the mean, the profile the shape: their sum is the truth
    truth = np.array([0.70, 0.75, 0.72, 0.72])[ties.tile] + step
    assert np.abs(shifts[ties.tile] + g - truth)[far].max() < 0.03
    assert np.ptp(g[far]) == pytest.approx(0.3, abs=0.03)
    assert profile_at((), ties.x2).max() == 0.0
    # the correction's standard error describes its actual error (away from the step, which the penalty smooths)
    se = np.concatenate([fit.se(k, ties.x2[ties.tile == k]) for k in range(4)])
    err = np.concatenate([(shifts[k] + g - truth)[ties.tile == k] for k in range(4)])
    far_k = np.concatenate([far[ties.tile == k] for k in range(4)])
    assert 0.002 < np.median(se) < 0.01
    assert np.sqrt(np.mean((err / se)[far_k] ** 2)) < 2.0


def test_holdout_residuals_are_those_of_independent_points():
    """Held out (fitted without the point and its template's neighbours), the residuals are the noise, not less: a
    fit's own residuals would be optimistic. With the step unmodelled (a shift per tile only) they show it."""
    from geoortho.stereo.pointing import holdout_residuals

    ties, _ = _synthetic_pointing(sigma=0.03)
    r, inl = holdout_residuals(ties, 4, knot_px=16.0, span=(0, 1030))
    far = np.abs(ties.x2 - 840) > 48
    assert np.isfinite(r).all() and inl.mean() > 0.97
    assert np.sqrt(np.mean(r[far] ** 2)) == pytest.approx(0.03, rel=0.15)
    r0, _ = holdout_residuals(ties, 4, knot_px=None)
    right = ties.xy1[:, 0] >= 512  # the step is in the right tiles
    assert np.percentile(np.abs(r0[right]), 95) > 0.15 > 2 * np.percentile(np.abs(r[right & far]), 95)


def test_pleiades_column_profile_removes_the_coherent_error(pleiades):
    """A tile over image 1's columns 704-1024 (rows 0-512), where a shift per tile leaves its tie points' rows
    0.1-0.3 px off in patches: the error is a function of the column (a step near column 845, the same in every
    quarter of the rows), and a profile along image 2's columns removes it for held-out tie points (each checked
    against a fit without it and without the points whose templates overlap it)."""
    from geoortho.stereo.pointing import pair_pointing

    (a, b), (m1, m2), _ = pleiades
    tiles = epipolar_tile(a, b, m1, m2, (704, 0, 320, 512), (2200.0, 2450.0))
    assert len(tiles) == 1 and len(tiles[0].ties[0]) >= 300
    t = pair_pointing(tiles, span=(0.0, float(b.shape[1])))[0]
    p = t.pointing
    assert p["profile"] and p["holdout_n"] >= 300
    g = np.interp([780.0, 800.0, 900.0, 920.0], *t.profile)  # image 2's columns: image 1's plus ~3.5
    assert min(g[:2]) - max(g[2:]) > 0.2  # the step
    assert p["holdout_shift_only_p95_abs_px"] > 0.2 and p["holdout_shift_only_median_abs_px"] > 0.08
    assert p["holdout_p95_abs_px"] < 0.6 * p["holdout_shift_only_p95_abs_px"]
    assert p["holdout_median_abs_px"] < 0.05
    assert 0.4 < p["shift_px"] < 1.0
    # the stated bound with the correction's uncertainty: what the held-out points' most precise fifth allows
    assert p["correction_se_px"] < 0.03 and t.stated_vertical_px < p["vertical_bound_px"] < 0.1
    assert p["holdout_precise_rms_px"] < 0.06
    # the field: held-out residuals averaged per 64-px cell
    assert p["holdout_cells"] >= 20 and p["holdout_cells_p95_abs_px"] < 0.7 * p["holdout_shift_only_cells_p95_abs_px"]
    t0 = pair_pointing(tiles, knot_px=None)[0]  # s2p's shift only: the same figures as the shift-only hold-out
    assert not t0.profile and t0.pointing["holdout_p95_abs_px"] == pytest.approx(p["holdout_shift_only_p95_abs_px"])


def test_resample_tile_with_a_column_profile_moves_image_2_rows():
    """The profile is added to image 2's rectified rows as a function of its original column: resampling a ramp in
    rows through it moves each column's rows by the profile, and image2_from_rectified inverts image2_rows."""
    from dataclasses import replace

    from geoortho.stereo.epipolar_tiles import EpipolarTile, image2_from_rectified, image2_rows

    rows, cols = np.mgrid[0:80, 0:90]
    ramp = (rows + 0.5) * 1.0  # f = y
    profile = (np.array([0.0, 30.0, 60.0, 90.0]), np.array([0.0, 0.3, -0.2, 0.0]))
    A = np.eye(3)
    out0, ok0 = resample_tile(ramp, A, (60, 70))
    out, ok = resample_tile(ramp, A, (60, 70), profile=profile)
    v, u = np.mgrid[0:60, 0:70] + 0.5
    both = ok & ok0
    assert np.abs((out0 - out)[both] - np.interp(u, *profile)[both]).max() < 1e-3
    tile = EpipolarTile((0, 0, 90, 80), (0.0, 1.0), np.eye(3), np.eye(3), (80, 90), (80, 90), (0, 1), 0.0, {})
    t = replace(tile, A2=np.array([[0.2, -0.98, 80.0], [0.98, 0.2, 0.0], [0, 0, 1.0]]), profile=profile)
    x, y = np.random.default_rng(0).uniform(5, 85, (2, 50))
    xb, yb = image2_from_rectified(t, *image2_rows(t, x, y))
    assert np.abs(xb - x).max() < 1e-6 and np.abs(yb - y).max() < 1e-6
