"""Dense matching (census + SGM, sub-pixel, checks), triangulation through the models, and the gridded DSM against
the synthetic truth."""

import cv2
import numpy as np
import pytest

from geoortho.stereo import calibrated_rectification, pair_tie_points, rectify_pair
from geoortho.stereo.calibrated import to_rectified
from geoortho.stereo.dsm import edge_distance, grid_points, points_from_disparity, triangulate
from geoortho.stereo.sgm import refine_lk, sgm


def _texture(shape=(160, 240), seed=0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 1.5)


def _shifted(img, shift):
    rows, cols = img.shape
    xx, yy = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    return cv2.remap(img, xx + np.float32(shift), yy, cv2.INTER_CUBIC)  # x_right = x_left - shift


@pytest.mark.parametrize("shift", [3.0, 3.25, 3.5, 3.8])
def test_sgm_finds_a_known_shift(shift):
    left = _texture()
    right = _shifted(left, shift)
    d = sgm(left, right, (0, 8))
    inner = d.disparity[20:-20, 20:-20]
    assert np.isfinite(inner).mean() > 0.98
    assert abs(np.nanmedian(inner) - shift) < 0.15  # census costs lock towards whole pixels a little
    refined = refine_lk(left, right, d.disparity)[20:-20, 20:-20]
    assert abs(np.nanmedian(refined) - shift) < 0.03
    assert np.nanpercentile(np.abs(refined - shift), 90) < 0.1


def test_left_right_check_removes_the_occluded_band():
    """A square in front (disparity 9) over a background (disparity 3): the background just left of the square is
    hidden in the right image; the check must drop it, and keep both surfaces elsewhere."""
    bg, fg = _texture(seed=1), _texture(seed=2)
    rows, cols = bg.shape
    left = bg.copy()
    left[50:110, 100:160] = fg[50:110, 100:160]
    right = _shifted(bg, 3.0)
    right[50:110, 91:151] = fg[50:110, 100:160]
    d = sgm(left, right, (0, 14)).disparity
    assert abs(np.nanmedian(d[60:100, 115:150]) - 9.0) < 0.2
    assert abs(np.nanmedian(d[60:100, 20:80]) - 3.0) < 0.2
    band = d[60:100, 94:100]  # seen in the left image only (the right sees the square there)
    assert np.isfinite(band).mean() < 0.3
    wrong = np.abs(d[60:100, 20:80] - 3.0) > 1
    assert np.nanmean(wrong) < 0.02


def test_triangulation_and_gridding():
    from geoortho.synthetic import make_scene

    scene = make_scene(n_images=2, width=160, height=120, focal_px=240, workers=1, seed=5, supersample=1,
                       radiometry=False, n_gcp=0, n_check=0, buildings=False)
    m1, m2 = (scene.models[c.name] for c in scene.cameras)
    lon, lat = m1.image_to_ground(np.array([40.0, 80.0, 120.0]), np.array([30.0, 60.0, 90.0]), 750.0)
    h = np.array([748.0, 755.0, 761.5])
    xy1 = np.column_stack(m1.ground_to_image(lon, lat, h))
    xy2 = np.column_stack(m2.ground_to_image(lon, lat, h))
    lo, la, hh, miss = triangulate(m1, m2, xy1, xy2)
    assert np.abs(hh - h).max() < 1e-4 and miss.max() < 1e-4
    assert np.abs(lo - lon).max() < 1e-9 and np.abs(la - lat).max() < 1e-9
    g = grid_points(np.repeat(lo, 3), np.repeat(la, 3), np.repeat(hh, 3) + np.tile([0.0, 1.0, -0.5], 3),
                    resolution_m=1.0)
    ok = np.isfinite(g.height)
    assert ok.sum() == 3 and set(g.count[ok]) == {3} and np.all(g.count[~ok] == 0)
    assert np.allclose(np.sort(g.height[ok]), np.sort(hh), atol=1e-6)  # medians of (h, h + 1, h - 0.5)
    assert np.allclose(g.spread[ok], 0.5)


@pytest.fixture(scope="module")
def scene():
    from geoortho.synthetic import make_scene

    return make_scene(n_images=2, width=320, height=240, focal_px=480, workers=1, seed=3, supersample=2,
                      radiometry=False, n_gcp=0, n_check=0)


@pytest.fixture(scope="module")
def chain(scene):
    """The whole chain on the scene: rectify, match, refine, triangulate through the models, grid (0.25 m cells)."""
    names = [c.name for c in scene.cameras]
    models = [scene.models[n] for n in names]
    images = [scene.images[n] for n in names]
    ties = pair_tie_points(*[im.astype(float).mean(axis=0) for im in images])
    pair = rectify_pair(*images, *models, ties=ties)
    rect = calibrated_rectification(*models)
    u1, _ = to_rectified(rect, models[0], 0, *ties.xy1.T)
    u2, _ = to_rectified(rect, models[1], 1, *ties.xy2.T)
    dd = u1 - u2
    L, R = (im.astype(np.float32).mean(axis=0) for im in pair.images)
    disp = sgm(L, R, (int(dd.min()) - 4, int(dd.max()) + 5), valid_left=pair.valid[0], valid_right=pair.valid[1])
    refined = refine_lk(L, R, disp.disparity)
    lon, lat, h, miss = points_from_disparity(rect, models[0], models[1], refined)
    g = grid_points(lon, lat, h, resolution_m=0.25, crs=scene.terrain.grid.crs)
    unrefined = grid_points(*points_from_disparity(rect, models[0], models[1], disp.disparity)[:3], grid=g.grid,
                            resolution_m=0.25)
    return g, miss, unrefined


def _on_grid(raster, terrain, g):
    from scipy.ndimage import map_coordinates

    x, y = g.grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    return map_coordinates(raster, [r - 0.5, c - 0.5], order=1, mode="nearest")


def test_dsm_of_the_synthetic_pair_against_the_truth(scene, chain):
    """On open ground (cells over 2 m from a building) the median |dh| is below half the GSD (0.1 m)."""
    from scipy.ndimage import binary_dilation

    g, miss, _ = chain
    assert np.median(miss) < 1e-6  # rectified rows are exact epipolar lines: the rays meet
    terrain = scene.terrain
    truth = _on_grid(terrain.dsm, terrain, g)
    open_ground = ~binary_dilation(terrain.building_mask_on(g.grid), iterations=8)
    ok = np.isfinite(g.height) & open_ground
    dh = np.abs(g.height - truth)[ok]
    assert ok.sum() / open_ground.sum() > 0.6
    assert np.median(dh) < 0.1, np.median(dh)
    assert np.percentile(dh, 90) < 0.8


def test_building_edges_within_one_gsd(scene, chain):
    """The DSM's building edges (cells over 1.5 m above the true bare earth next to lower ones) are on average
    within one GSD (0.2 m) of the true footprints' edges; the measure itself gives 0 for the footprints and one
    cell for footprints grown by one cell."""
    from scipy.ndimage import binary_dilation

    g, _, unrefined = chain
    terrain = scene.terrain
    ground = _on_grid(terrain.dtm, terrain, g)
    footprint = terrain.building_mask_on(g.grid)
    cell = g.grid.transform.a
    assert edge_distance(np.where(footprint, ground + 5.0, ground), ground, footprint, cell_m=cell) == 0.0
    grown = binary_dilation(footprint)
    assert edge_distance(np.where(grown, ground + 5.0, ground), ground, footprint, cell_m=cell) == pytest.approx(
        cell, rel=0.05)
    edges = edge_distance(g.height, ground, footprint, cell_m=cell)
    assert edges < scene.config.gsd_m, edges
    # the sub-pixel refinement leaves the edges where SGM put them (without keep_edges: 0.168 against 0.119 m)
    assert edges < edge_distance(unrefined.height, ground, footprint, cell_m=cell) + 0.02


def test_refinement_keeps_the_disparities_at_a_depth_edge():
    """refine_lk moves the pixels of smooth windows only: at a disparity jump (and next to a hole) a pixel keeps the
    given disparity where the refinement converges (and is dropped where it does not, as elsewhere); away from them
    the quarter-pixel shift is found."""
    left = _texture(seed=4)
    right = _shifted(left, 3.25)
    d = np.full(left.shape, 3.0, np.float32)
    d[:, 150:] = 6.0  # a made-up jump: the pixels within 3 px of it keep their values or are dropped
    d[80:84, 60:64] = np.nan
    r = refine_lk(left, right, d)
    band = r[:, 147:153]
    assert np.all((band == d[:, 147:153]) | np.isnan(band))
    assert np.isfinite(band[:, :3]).mean() > 0.9 and np.isnan(band[:, 3:]).mean() > 0.9  # 6 px is 2.75 px off
    assert np.array_equal(r[77:87, 57:67], d[77:87, 57:67], equal_nan=True)
    assert np.nanmedian(np.abs(r[20:-20, 20:140] - 3.25)) < 0.03
    free = refine_lk(left, right, d, keep_edges=False)
    assert not np.array_equal(free[20:-20, 147:150], d[20:-20, 147:150])


def test_no_disparity_where_the_right_image_has_no_pixels():
    """Rows the right image does not cover get no disparity (the aggregation's paths would carry one into them
    from the rows above), and the rows it covers keep theirs."""
    left = _texture(seed=3)
    right = _shifted(left, 4.0)
    vr = np.ones(right.shape, bool)
    vr[100:] = False
    right[100:] = 0.0
    d = sgm(left, right, (0, 10), valid_right=vr).disparity
    assert np.isfinite(d[97:]).sum() == 0  # from 3 rows above: the census window touches the missing rows
    assert np.isfinite(d[20:90, 20:-20]).mean() > 0.98
    vr2 = np.ones(right.shape, bool)
    vr2[:, 120:] = False  # a right half missing: left pixels that match into it
    d2 = sgm(left, _shifted(left, 4.0), (0, 10), valid_right=vr2).disparity
    assert np.isfinite(d2[20:-20, 127:]).sum() == 0
