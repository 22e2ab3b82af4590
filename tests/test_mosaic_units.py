"""Unit tests of the mosaic cores: balance, seams, blend, seamline GeoPackage, quality."""

import shutil
import sqlite3
import subprocess

import numpy as np
import pytest
from affine import Affine
from scipy import ndimage

from geoortho.errors import ConfigError, InputFileError
from geoortho.mosaic import balance, blend, quality, seams, vector


# --- balance -------------------------------------------------------------------------------------------------------

def _strip_samples(gains, offsets, n=500, seed=1):
    """Overlap samples of a strip: image k sees x_k = G_k t + O_k of a common scene t."""
    rng = np.random.default_rng(seed)
    out = {}
    for k in range(len(gains) - 1):
        t = rng.uniform(20, 200, n)
        xa = gains[k] * t + offsets[k]
        xb = gains[k + 1] * t + offsets[k + 1]
        out[(k, k + 1)] = (xa[None], xb[None])
    return out


def test_balance_recovers_a_long_strip_without_drift():
    rng = np.random.default_rng(0)
    g = 1 + rng.uniform(-0.2, 0.2, 12)
    o = rng.uniform(-15, 15, 12)
    g = 1 / np.mean(1 / g) * g  # responses with mean 1 ...
    corr = balance.solve(_strip_samples(g, o), 12, 1)
    # corrected = gain * (G t + O) + offset must be the same function of t for every image
    a = corr.gain[:, 0] * g
    b = corr.gain[:, 0] * o + corr.offset[:, 0]
    assert np.ptp(a) < 1e-3, a
    assert np.ptp(b) < 0.05, b
    # gauge: the images' responses relative to the mosaic have mean gain 1 and mean offset 0
    resp_gain = 1 / corr.gain[:, 0]
    assert abs(resp_gain.mean() - 1) < 1e-9
    assert abs(np.mean(-corr.offset[:, 0] / corr.gain[:, 0])) < 1e-6


def test_balance_dense_solve_equals_the_sparse_one(monkeypatch):
    """Small blocks solve the same normal equations dense (no SciPy sparse import); the answers agree."""
    rng = np.random.default_rng(3)
    g = 1 + rng.uniform(-0.2, 0.2, 12)
    o = rng.uniform(-15, 15, 12)
    samples = _strip_samples(g, o)
    dense = balance.solve(samples, 12, 1)
    monkeypatch.setattr(balance, "MAX_DENSE_UNKNOWNS", 0)
    sparse = balance.solve(samples, 12, 1)
    np.testing.assert_allclose(dense.gain, sparse.gain, rtol=0, atol=1e-10)
    np.testing.assert_allclose(dense.offset, sparse.offset, rtol=0, atol=1e-8)


def test_balance_rejects_outliers():
    g, o = np.array([1.1, 0.9]), np.array([5.0, -5.0])
    s = _strip_samples(g, o, n=2000)
    xa, xb = s[(0, 1)]
    xb = xb.copy()
    xb[0, :200] += 80  # a moving car, a cloud
    corr = balance.solve({(0, 1): (xa, xb)}, 2, 1)
    a = corr.gain[:, 0] * g
    assert np.ptp(a) < 1e-3


def test_balance_identity_and_errors():
    c = balance.Correction.identity(3, 2)
    d = np.ones((2, 4, 4), np.float32)
    assert np.array_equal(c.apply(1, d), d)
    assert balance.solve({}, 3, 1).gain.tolist() == [[1.0], [1.0], [1.0]]
    with pytest.raises(ConfigError):
        balance.solve({}, 0, 1)


# --- seams ---------------------------------------------------------------------------------------------------------

def _two_layers(shape=(60, 80), seed=0):
    """Two fully overlapping layers that disagree strongly left of column 30 and agree elsewhere."""
    rng = np.random.default_rng(seed)
    base = ndimage.gaussian_filter(rng.standard_normal(shape), 2) * 20 + 100
    a = base.copy()
    b = base.copy()
    b[:, :30] += 60 * (rng.random((shape[0], 30)) > 0.5)
    valid = np.ones(shape, bool)
    la = seams.Layer(0, 0, 0, a[None].astype(np.float32), valid.copy())
    lb = seams.Layer(1, 0, 0, b[None].astype(np.float32), valid.copy())
    # nadir: a prefers the left, b the right; the most-nadir seam is at column 20, inside the disagreement
    cols = np.arange(shape[1]) + 0.5
    la.nadir = np.broadcast_to(cols / 40.0, shape).astype(np.float32)
    lb.nadir = np.broadcast_to((40.0 - cols) / 40.0 + 0.5, shape).astype(np.float32)
    return [la, lb]


def test_initial_labels_follow_nadir_and_validity():
    layers = _two_layers()
    layers[1].valid[:10, :] = False
    lab = seams.initial_labels(layers, (60, 80))
    assert (lab[20:, :15] == 0).all() and (lab[20:, 30:] == 1).all()
    assert (lab[:10] == 0).all()  # b invalid there
    none = seams.initial_labels([seams.Layer(0, 0, 0, np.zeros((1, 5, 5), np.float32), np.zeros((5, 5), bool),
                                             np.zeros((5, 5), np.float32))], (5, 5))
    assert (none == -1).all()


@pytest.mark.parametrize("max_band_pixels", [40_000, 500], ids=["one-level", "multi-resolution"])
def test_graph_cut_moves_the_seam_out_of_the_disagreement_and_lowers_the_energy(max_band_pixels):
    layers = _two_layers(shape=(80, 80))
    seams.compute_features(layers)
    init = seams.initial_labels(layers, (80, 80))
    w = seams.SeamWeights()
    opt = seams.optimize_labels(init, layers, band_px=30, weights=w, max_band_pixels=max_band_pixels)
    b0 = seams.label_boundaries(init)
    b1 = seams.label_boundaries(opt)
    assert b0[:, :30].mean() > 0.01
    assert b1[:, :29].sum() == 0, "seam should leave the columns where the images disagree"
    assert seams.seam_energy(opt, layers, weights=w) < seams.seam_energy(init, layers, weights=w)
    # labels only where the image is valid
    assert set(np.unique(opt)) <= {0, 1}


def test_graph_cut_respects_validity_and_band():
    layers = _two_layers()
    layers[0].valid[:, 50:] = False
    layers[0].data[:, :, 50:] = 0
    seams.compute_features(layers)
    init = seams.initial_labels(layers, (60, 80))
    opt = seams.optimize_labels(init, layers, band_px=5)
    assert not (opt[:, 50:] == 0).any()
    moved = opt != init
    d = ndimage.distance_transform_edt(~seams.label_boundaries(init))
    assert (d[moved] <= 5).all()


def _gather_by_layer(layers, lab, rr, cc):
    """What the cut gathered before the feature stack: per label, features ``(k, n)`` and validity, zero and
    invalid outside the layer's box and for label -1."""
    by_index = {ly.index: ly for ly in layers}
    k = layers[0].features.shape[0]
    out, ok = np.zeros((k, lab.size), np.float32), np.zeros(lab.size, bool)
    for n, (i, r, c) in enumerate(zip(lab, rr, cc)):
        if i < 0:
            continue
        ly = by_index[int(i)]
        r, c = r - ly.row_off, c - ly.col_off
        if 0 <= r < ly.shape[0] and 0 <= c < ly.shape[1]:
            out[:, n] = ly.features[:, r, c]
            ok[n] = ly.valid[r, c]
    return out, ok


def test_feature_stack_gathers_exactly_what_each_layer_holds():
    rng = np.random.default_rng(5)
    layers = []
    for i, (r0, c0, h, w) in enumerate([(0, 0, 30, 40), (10, 25, 35, 30), (22, 5, 20, 20)]):
        data = rng.uniform(0, 200, (3, h, w)).astype(np.float32)
        valid = rng.random((h, w)) > 0.1
        layers.append(seams.Layer(2 * i + 1, r0, c0, data, valid, rng.random((h, w)).astype(np.float32)))
    seams.compute_features(layers)
    before = [ly.features.copy() for ly in layers]
    lab_a, lab_b = rng.choice([-1, 1, 3, 5], 4000), rng.choice([-1, 1, 3, 5], 4000)
    rr, cc = rng.integers(-3, 60, 4000), rng.integers(-3, 62, 4000)  # inside and outside the boxes
    want_a, want_b = _gather_by_layer(layers, lab_a, rr, cc), _gather_by_layer(layers, lab_b, rr, cc)
    stack = seams.FeatureStack(layers)
    for ly, f in zip(layers, before):  # the layers' features are now views of the stack: same values
        np.testing.assert_array_equal(ly.features, f)
    fa, oka = stack.gather(lab_a, rr, cc)
    fb, okb = stack.gather(lab_b, rr, cc)
    np.testing.assert_array_equal(fa.T, want_a[0])
    np.testing.assert_array_equal(oka, want_a[1])
    np.testing.assert_array_equal(fb.T, want_b[0])
    # the per-edge difference: bit for bit the band-major mean the cut took before
    np.testing.assert_array_equal(seams._mean_abs(fa, fb), np.abs(want_a[0] - want_b[0]).mean(axis=0))
    # nadir cost: the layer's own where labelled inside its box, 0 for label -1
    lab, rr, cc = np.array([1, 3, 5, -1]), np.array([3, 12, 30, 4]), np.array([4, 30, 10, 4])
    want = [layers[0].nadir[3, 4], layers[1].nadir[2, 5], layers[2].nadir[8, 5], 0.0]
    np.testing.assert_array_equal(stack.nadir(lab, rr, cc), np.array(want, np.float32).astype(np.float64))


@pytest.mark.parametrize("density", [0.001, 0.3, 0.9])
def test_opencv_distances_equal_scipys(density):
    """The seam band and the blends' distances (OpenCV's exact transform) are SciPy's, bit for bit."""
    from geoortho.mosaic.distance import edt32, edt64

    rng = np.random.default_rng(int(density * 1000))
    m = rng.random((130, 170)) > density
    m[40:90, 20:150] = True  # a large region far from any False pixel
    m[0, 0] = False
    want = ndimage.distance_transform_edt(m)
    np.testing.assert_array_equal(edt64(m), want)
    np.testing.assert_array_equal(edt32(m), want.astype(np.float32))


def test_height_above_ground_finds_buildings():
    dsm = np.full((80, 80), 300.0) + np.linspace(0, 5, 80)[None, :]  # a gentle slope
    dsm[20:35, 20:40] += 9.0
    dsm[60, 60] = np.nan
    hag = seams.height_above_ground(dsm, 31)
    assert np.isfinite(hag).all()
    assert hag[22:33, 22:38].min() > 7.0
    assert np.percentile(hag[50:, :15], 99) < 0.6
    assert hag[60, 60] == 0


def test_seam_weights_are_validated():
    with pytest.raises(ConfigError):
        seams.SeamWeights(radiometric=-1)


# --- blend ---------------------------------------------------------------------------------------------------------

def _blend_inputs():
    shape = (64, 96)
    a = np.full((1,) + shape, 100, np.float32)
    b = np.full((1,) + shape, 140, np.float32)
    va = np.ones(shape, bool)
    vb = np.ones(shape, bool)
    va[:, 80:] = False
    lab = np.zeros(shape, np.int32)
    lab[:, 48:] = 1
    lab[:4, :4] = -1
    return {0: (a, va), 1: (b, vb)}, lab


@pytest.mark.parametrize("mode", ["none", "feather", "multiband"])
def test_blend_modes(mode):
    images, lab = _blend_inputs()
    out = blend.blend(images, lab, blend.BlendOptions(mode, width_px=16, levels=4))
    assert out.shape == (1, 64, 96)
    assert (out[:, :4, :4] == 0).all()
    row = out[0, 32]
    if mode == "none":
        assert row[47] == 100 and row[48] == 140
    else:
        assert np.max(np.abs(np.diff(row))) < 12, "a blended seam has no step"
        assert abs(row[5] - 100) < 1 and abs(row[90] - 140) < 1, "far from the seam pixels keep their image"
    assert np.allclose(out[0, 10:, 82:], 140, atol=0.5)  # where a is invalid only b counts


@pytest.mark.parametrize("mode", ["none", "feather", "multiband"])
def test_blend_of_footprint_windows_equals_blend_of_whole_tiles(mode):
    """Images given on their footprints' windows (how the engine passes them) blend exactly as on the whole tile."""
    rng = np.random.default_rng(3)
    shape = (90, 120)
    boxes = {0: (0, 0, 60, 70), 1: (10, 40, 90, 120), 2: (45, 0, 90, 80), 3: (20, 20, 70, 100)}
    whole, windows = {}, {}
    for i, (r0, c0, r1, c1) in boxes.items():
        v = np.zeros(shape, bool)
        v[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) > 0.02
        d = np.where(v, rng.normal(100 + 10 * i, 5, (2,) + shape), 0).astype(np.float32)
        whole[i] = (d, v)
        windows[i] = (d[:, r0:r1, c0:c1].copy(), v[r0:r1, c0:c1].copy(), (r0, c0))
    lab = seams.initial_labels([seams.Layer(i, 0, 0, None, v, seams.footprint_nadir_cost(v))
                                for i, (_, v) in whole.items()], shape)
    assert len(np.unique(lab[lab >= 0])) == 4 and (lab < 0).any()
    opt = blend.BlendOptions(mode, width_px=12, levels=3)
    a = blend.blend(whole, lab, opt)
    b = blend.blend(windows, lab, opt)
    assert np.allclose(a, b, atol=1e-3), np.abs(a - b).max()


def test_blend_options_are_validated():
    with pytest.raises(ConfigError):
        blend.BlendOptions("average")
    with pytest.raises(ConfigError):
        blend.BlendOptions("feather", width_px=0)


def test_feather_plain_weights_by_distance_to_the_edge():
    images, _ = _blend_inputs()
    out, ok = blend.feather_plain(images)
    assert ok.all()
    assert 100 < out[0, 32, 40] < 140
    assert out[0, 32, 90] == 140


# --- seamline GeoPackage -------------------------------------------------------------------------------------------

def test_geopackage_round_trip(tmp_path):
    import pyproj

    lab = np.zeros((40, 50), np.int32)
    lab[:, 25:] = 1
    lab[10:20, 5:15] = 2  # an island
    lab[30:, 40:] = -1
    t = Affine(0.5, 0, 359746.0, 0, -0.5, 7651923.0)
    polys = vector.polygons_from_labels(lab, t)
    assert set(polys) == {0, 1, 2}
    p = tmp_path / "s.gpkg"
    srcs = ["/a/one.tif", "/a/two.tif", "/a/three.tif"]
    vector.write_seamlines(p, polys, pyproj.CRS.from_epsg(32740), srcs)
    con = sqlite3.connect(p)
    assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47
    assert con.execute("SELECT srs_id FROM gpkg_geometry_columns").fetchone()[0] == 32740
    blob = con.execute("SELECT geom FROM seamlines WHERE source_index = 2").fetchone()[0]
    assert blob[:2] == b"GP"
    con.close()
    back = vector.read_seamlines(p, ["/elsewhere/one.tif", "/elsewhere/two.tif", "/elsewhere/three.tif"])
    lab2 = vector.labels_from_polygons(back, lab.shape, t)
    assert np.array_equal(lab2, lab)


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="ogrinfo (gdal-bin) not installed")
def test_geopackage_is_read_by_gdal(tmp_path):
    import pyproj

    lab = np.zeros((10, 10), np.int32)
    lab[:, 5:] = 1
    p = tmp_path / "s.gpkg"
    vector.write_seamlines(p, vector.polygons_from_labels(lab, Affine(1, 0, 0, 0, -1, 10)),
                           pyproj.CRS.from_epsg(32617), ["a.tif", "b.tif"])
    out = subprocess.run(["ogrinfo", "-ro", "-al", "-so", str(p)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "Feature Count: 2" in out.stdout and "Multi Polygon" in out.stdout
    # a file written by GDAL (as a GIS would after editing) reads back, here with image 1's polygon dropped
    edited = tmp_path / "edited.gpkg"
    out = subprocess.run(["ogr2ogr", "-f", "GPKG", str(edited), str(p), "-where", "source_index = 0", "-nln",
                          "my_edit"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    back = vector.read_seamlines(edited, ["a.tif", "b.tif"], pyproj.CRS.from_epsg(32617))
    assert set(back) == {0}
    got = vector.labels_from_polygons(back, lab.shape, Affine(1, 0, 0, 0, -1, 10))
    assert (got[:, :5] == 0).all() and (got[:, 5:] == -1).all()


def test_bad_seamline_files(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        vector.read_seamlines(tmp_path / "missing.gpkg", ["a.tif"])
    junk = tmp_path / "junk.gpkg"
    junk.write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(InputFileError, match="junk.gpkg"):
        vector.read_seamlines(junk, ["a.tif"])
    import pyproj

    lab = np.zeros((10, 10), np.int32)
    p = tmp_path / "s.gpkg"
    vector.write_seamlines(p, vector.polygons_from_labels(lab, Affine(1, 0, 0, 0, -1, 10)),
                           pyproj.CRS.from_epsg(32617), ["a.tif"])
    with pytest.raises(InputFileError, match="names no mosaic source"):
        vector.read_seamlines(p, [])
    with pytest.raises(InputFileError, match="EPSG:32617 but the mosaic is in EPSG:32740"):
        vector.read_seamlines(p, ["a.tif"], pyproj.CRS.from_epsg(32740))
    assert vector.read_seamlines(p, ["a.tif"], pyproj.CRS.from_epsg(32617))


# --- quality -------------------------------------------------------------------------------------------------------

def test_seam_mismatch_measures_an_injected_shift():
    rng = np.random.default_rng(3)
    scene = ndimage.gaussian_filter(rng.standard_normal((200, 200)), 1.5).astype(np.float32)
    shifted = ndimage.shift(scene, (0, 2.0), order=3)  # image 1 sees the ground 2 px further east
    lab = np.zeros((200, 200), np.int32)
    lab[:, 100:] = 1
    imgs = {0: scene, 1: shifted}

    def read(label, r0, c0, size):
        if r0 < 0 or c0 < 0 or r0 + size > 200 or c0 + size > 200:
            return np.zeros((1, size, size)), np.zeros((size, size), bool)
        return imgs[label][None, r0:r0 + size, c0:c0 + size], np.ones((size, size), bool)

    m = quality.seam_mismatch(read, lab, Affine(0.5, 0, 0, 0, -0.5, 0), window_px=32, step_px=24)
    s = m.summary()
    assert s["points"] >= 5
    assert abs(np.median(np.abs(m.dx_m)) - 1.0) < 0.1  # 2 px at 0.5 m
    assert np.median(np.abs(m.dy_m)) < 0.1


def test_seam_visibility_sees_a_step_and_not_texture():
    rng = np.random.default_rng(4)
    scene = ndimage.gaussian_filter(rng.standard_normal((100, 100)), 1) * 30 + 100
    lab = np.zeros((100, 100), np.int32)
    lab[:, 50:] = 1
    valid = np.ones((100, 100), bool)
    a, b = scene, scene + 20
    hard = np.where(lab == 0, a, b)
    imgs = {0: (a[None], valid), 1: (b[None], valid)}
    v_hard = quality.seam_visibility(hard, valid, lab, reference=imgs)
    v_none = quality.seam_visibility(scene, valid, lab, reference=imgs)
    assert abs(v_hard["median"] - 20) < 1
    assert v_none["median"] < 11  # half the level difference: the reference mixes both images
    assert quality.seam_visibility(scene, valid, lab, reference=scene)["mean"] < 1e-9
    eff = quality.effective_labels(hard[None], imgs)
    assert (eff[:, :45] == 0).all() and (eff[:, 55:] == 1).all()


@pytest.mark.parametrize("levels", [3, 5])
def test_multiband_halo_is_the_reach_of_a_pixels_blend(levels):
    """A window with ``halo_px`` of context blends its centre as the whole image does (float32 rounding only), and
    half that halo does not: the halo is what a pixel's blend depends on, neither more nor less."""
    rng = np.random.default_rng(7)
    shape = (520, 560)
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    centres = rng.uniform(0, 1, (7, 2)) * shape
    lab = np.argmin([(yy - a) ** 2 + (xx - b) ** 2 for a, b in centres], axis=0).astype(np.int32)
    smooth = ndimage.gaussian_filter(rng.normal(0, 30, (2,) + shape), (0, 6, 6))
    images = {i: ((100 + 15 * i + smooth + rng.normal(0, 4, (2,) + shape)).astype(np.float32),
                  np.ones(shape, bool)) for i in range(len(centres))}
    opt = blend.BlendOptions("multiband", levels=levels)
    assert opt.halo_px == 4 * 2 ** levels and opt.near_px < opt.halo_px
    whole = blend.blend(images, lab, opt)
    step = 2 ** levels
    r0, c0, rows, cols = 209, 229, 100, 110  # a tile of the image's interior, its windows inside the image

    def tiled(halo):
        a0, b0 = (r0 - halo) // step * step, (c0 - halo) // step * step  # windows on the coarsest step, as the engine
        a1, b1 = r0 + rows + halo, c0 + cols + halo
        win = {i: (d[:, a0:a1, b0:b1], v[a0:a1, b0:b1]) for i, (d, v) in images.items()}
        out = blend.blend(win, lab[a0:a1, b0:b1], opt)
        return out[:, r0 - a0:r0 - a0 + rows, c0 - b0:c0 - b0 + cols]

    ref = whole[:, r0:r0 + rows, c0:c0 + cols]
    assert len(np.unique(lab[r0:r0 + rows, c0:c0 + cols])) >= 2, "the tile must hold a seam"
    assert np.abs(tiled(opt.halo_px) - ref).max() < 1e-3
    assert np.abs(tiled(opt.halo_px // 2) - ref).max() > 1e-3  # 0.01 DN at 5 levels, 0.1 at 3


def test_multiband_on_the_box_its_kept_pixels_need_equals_it_on_the_whole_window(monkeypatch):
    """With a ``core`` (the tile a window is rendered for), the pyramids cover only the box that the core's pixels
    near a seam need: the core's values are the whole window's, and a window whose seams lie only in its halo, far
    from the core, is not blended at all."""
    rng = np.random.default_rng(2)
    shape = (480, 480)
    lab = np.zeros(shape, np.int32)
    lab[:, 300:] = 1  # a seam 300 px from the left, 44 px right of the core
    lab[380:, 300:] = 2
    smooth = ndimage.gaussian_filter(rng.normal(0, 30, (1,) + shape), (0, 5, 5))
    images = {i: ((90 + 20 * i + smooth + rng.normal(0, 3, (1,) + shape)).astype(np.float32), np.ones(shape, bool))
              for i in range(3)}
    opt = blend.BlendOptions("multiband", levels=5)
    boxes = []
    real = blend._pyramid_blend
    monkeypatch.setattr(blend, "_pyramid_blend", lambda im, lb, *a: boxes.append(lb.shape) or real(im, lb, *a))
    whole = blend.blend(images, lab, opt)
    core = (slice(128, 352), slice(32, 256))
    part = blend.blend(images, lab, opt, core=core)
    assert boxes[1][1] < boxes[0][1] < shape[1] and boxes[1][0] == shape[0], boxes  # the boxes the pixels need
    assert np.abs(part[(slice(None),) + core] - whole[(slice(None),) + core]).max() < 1e-3
    assert np.abs(whole[(slice(None),) + core] - blend.hard(images, lab)[(slice(None),) + core]).max() > 1
    far = (slice(128, 352), slice(0, 150))  # 150 px from the seam: beyond near_px (96)
    assert np.array_equal(blend.blend(images, lab, opt, core=far), blend.hard(images, lab))
    assert len(boxes) == 2
