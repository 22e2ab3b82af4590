"""The plan stage's fast paths against the slower ones they replace: reading layers on a decimated seam grid by
plain reads and block means (against GDAL's average warp)."""

import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.enums import Resampling

from geoortho.mosaic import reads
from geoortho.mosaic.inputs import decimated, open_orthos


def _ortho(path, x0, y0, shape, seed, dtype="uint8"):
    """An ortho on a 0.5 m grid whose origin is (x0, y0), valid inside an irregular blob (an internal mask)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    data = rng.integers(1, 250, (3, h, w)).astype(dtype)
    yy, xx = np.mgrid[0:h, 0:w]
    mask = ((yy - h / 2) ** 2 / (h / 2.1) ** 2 + (xx - w / 2) ** 2 / (w / 2.3) ** 2 < 1) & (rng.random((h, w)) > 0.02)
    prof = dict(driver="GTiff", width=w, height=h, count=3, dtype=dtype, crs="EPSG:32631",
                transform=Affine(0.5, 0, x0, 0, -0.5, y0), tiled=True, blockxsize=64, blockysize=64)
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(path, "w", **prof) as ds:
        ds.write(data)
        ds.write_mask((mask * 255).astype(np.uint8))
    return path


@pytest.mark.parametrize("factor", [2, 3])
def test_decimated_reads_are_the_average_warps_inside_the_footprint(tmp_path, factor):
    # odd offsets on the mosaic grid: the decimated pixels straddle the orthos' edges
    paths = [_ortho(tmp_path / "a.tif", 500000.0, 4000000.0, (75, 93), 0),
             _ortho(tmp_path / "b.tif", 500000.0 + 0.5 * 31, 4000000.0 - 0.5 * 17, (80, 71), 1)]
    with open_orthos(paths) as oset:
        sg = decimated(oset.grid, factor)
        for s in oset.sources:
            assert s.aligned
            r0, c0 = s.row_off // factor, s.col_off // factor
            r1 = -(-(s.row_off + s.rows) // factor)
            c1 = -(-(s.col_off + s.cols) // factor)
            got, ok = oset.read_decimated(s, r0, c0, r1 - r0, c1 - c0, factor)
            warp, wok = reads._read_warped(s, sg.window(r0, c0, r1 - r0, c1 - c0), Resampling.average)
            # the block means by hand, from the full-resolution read
            full, fok = reads._read_aligned(s, r0 * factor, c0 * factor, (r1 - r0) * factor, (c1 - c0) * factor)
            n = fok.reshape(r1 - r0, factor, c1 - c0, factor).sum(axis=(1, 3))
            tot = full.astype(np.float64).reshape(3, r1 - r0, factor, c1 - c0, factor).sum(axis=(2, 4))
            assert np.array_equal(ok, n > 0)
            assert np.array_equal(got[:, ok], (tot[:, ok] / n[ok]).astype(np.float32))
            assert not got[:, ~ok].any()
            # GDAL's warp: the same values wherever it agrees that a block is valid, and valid everywhere ours is
            # (it also counts, with weights of about 1e-7, pixels just outside a block at the footprint's edge)
            assert not (ok & ~wok).any()
            both = ok & wok
            assert np.array_equal(got[:, both], warp[:, both])
            assert both.sum() > 0.9 * ok.sum()


def test_decimated_reads_go_by_strips(tmp_path, monkeypatch):
    paths = [_ortho(tmp_path / "a.tif", 500000.0, 4000000.0, (75, 93), 0),
             _ortho(tmp_path / "b.tif", 500000.0 + 0.5 * 31, 4000000.0 - 0.5 * 17, (80, 71), 1)]
    with open_orthos(paths) as oset:
        s = oset.sources[1]
        whole = oset.read_decimated(s, 8, 15, 28, 24, 2)
        monkeypatch.setattr(reads, "DECIMATE_STRIP_PIXELS", 100)  # strips of one decimated row
        strips = oset.read_decimated(s, 8, 15, 28, 24, 2)
    assert np.array_equal(whole[0], strips[0]) and np.array_equal(whole[1], strips[1])


# --- the cut: independent moves solved as one graph ------------------------------------------------------------------

def _tiled_layers(n=4, size=40, step=28, seed=0):
    """``n x n`` overlapping layers on a common scene, each with its own noise and a patch it disagrees on."""
    from scipy import ndimage

    from geoortho.mosaic import seams

    rng = np.random.default_rng(seed)
    shape = (step * (n - 1) + size, step * (n - 1) + size)
    scene = ndimage.gaussian_filter(rng.standard_normal((3,) + shape), (0, 2, 2)) * 30 + 100
    layers = []
    for k in range(n * n):
        r0, c0 = step * (k // n), step * (k % n)
        data = scene[:, r0:r0 + size, c0:c0 + size] + rng.normal(0, 2, (3, size, size))
        pr, pc = rng.integers(0, size - 10, 2)
        data[:, pr:pr + 10, pc:pc + 10] += 50  # a car only this layer sees
        valid = np.ones((size, size), bool)
        valid[: rng.integers(0, 4), :] = False
        ly = seams.Layer(k, r0, c0, data.astype(np.float32), valid)
        ly.nadir = seams.footprint_nadir_cost(valid)
        layers.append(ly)
    seams.compute_features(layers)
    return layers, shape


def test_a_class_of_moves_as_one_graph_equals_them_one_by_one():
    from geoortho.mosaic import expansion, seams

    layers, shape = _tiled_layers()
    labels = seams.initial_labels(layers, shape)
    band = seams.seam_band(labels, seams.coverage_count(layers, shape), 8.0)
    groups = expansion.classes(layers, band)
    assert len(groups) < len(layers) and max(len(g) for g in groups) > 1
    w = seams.SeamWeights()
    stack = expansion.FeatureStack(layers)
    scratch = expansion._Scratch(shape)
    together, apart = labels.copy(), labels.copy()
    for group in groups:
        n1 = expansion._expand(together, band, group, stack, None, w, scratch)
        n2 = sum(expansion._expand(apart, band, [ly], stack, None, w, scratch) for ly in group)
        assert n1 == n2
        assert np.array_equal(together, apart)
    assert (scratch.alpha == -1).all() and (scratch.node == -1).all()  # reset after each move


def test_batched_cut_is_as_good_as_label_by_label():
    from geoortho.mosaic import expansion, seams

    for seed in range(3):
        layers, shape = _tiled_layers(seed=seed)
        hag = np.zeros(shape, np.float32)
        labels = seams.initial_labels(layers, shape)
        band = seams.seam_band(labels, seams.coverage_count(layers, shape), 8.0)
        w = seams.SeamWeights()
        batched = expansion.cut(labels.copy(), layers, hag, band, w, 2)
        one_by_one = expansion.cut(labels.copy(), layers, hag, band, w, 2, batched=False)
        e0, e1, e2 = (seams.seam_energy(x, layers, hag, w) for x in (labels, one_by_one, batched))
        assert e2 < e0 and e1 < e0
        assert e2 <= e1 * 1.01, (seed, e1, e2)


def test_per_pixel_differences_give_the_same_costs_as_gathering_every_edge():
    from geoortho.mosaic import expansion, seams

    layers, shape = _tiled_layers(n=3)
    labels = seams.initial_labels(layers, shape)
    stack = expansion.FeatureStack(layers)
    rng = np.random.default_rng(1)
    pr = rng.integers(0, shape[0], 3000)
    pc = rng.integers(0, shape[1] - 1, 3000)
    P, Q = (pr, pc), (pr, pc + 1)
    Lp, Lq = labels[P], labels[Q]
    La = rng.integers(0, 9, 3000).astype(np.int32)
    h = rng.uniform(0, 3, 3000)
    w = seams.SeamWeights()
    nan = np.full(3000, np.nan, np.float32)  # the differences are float32, as _mean_abs gives
    none = (nan, np.zeros(3000, bool), nan, np.zeros(3000, bool))
    want = expansion._move_costs(stack, Lp, La, Lq, P, Q, h, w, none)
    kp, kq = rng.random(3000) < 0.5, rng.random(3000) < 0.5
    own_p = expansion._diff(stack, Lp, La, *P)
    own_q = expansion._diff(stack, Lq, La, *Q)
    got = expansion._move_costs(stack, Lp, La, Lq, P, Q, h, w, (own_p, kp, own_q, kq))
    for a, b in zip(want, got):
        assert np.array_equal(a, b)


def test_plan_reads_are_unlocked_in_their_own_threads_only():
    """The plan's layers are read on threads without the GDAL lock (nothing of the mosaic's is being written yet);
    every other thread's reads still take it."""
    import threading

    seen = {}

    def other():
        seen["other"] = reads._io_lock() is reads.GDAL_IO

    with reads.reads_unlocked():
        assert reads._io_lock() is not reads.GDAL_IO
        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert seen["other"] and reads._io_lock() is reads.GDAL_IO


@pytest.mark.parametrize("band_px", [1.0, 2.5, 3.0, 4.0, 5.0, 14.0])
def test_seam_band_by_dilation_or_on_a_box_is_the_distance_transforms(band_px):
    """The band found on the seams' bounding box (and by a disk dilation for narrow bands) is the whole array's
    distance transform within ``band_px`` where two images see the ground."""
    from geoortho.mosaic import seams
    from geoortho.mosaic.distance import edt32

    rng = np.random.default_rng(int(band_px * 10))
    for _ in range(5):
        lab = (rng.random((300, 400)) < 0.001).cumsum(axis=1).astype(np.int32) % 4
        lab[rng.random(lab.shape) < 0.01] = -1
        lab[:40] = 0  # a seam-free margin: the box is smaller than the array
        cov = rng.integers(1, 4, lab.shape).astype(np.int16)
        b = seams.label_boundaries(lab)
        ref = (edt32(~b) <= seams.band_threshold(band_px)) & (cov >= 2)
        assert np.array_equal(seams.seam_band(lab, cov, band_px), ref)


def test_warped_plan_reads_on_threads_raise_no_warning(tmp_path):
    """Orthos that need a warp onto the seam grid, read by the plan on two threads, again and again: rasterio's
    silencing of its NotGeoreferencedWarning swaps process-wide filters, so two warps at once let the warning
    escape (an error under this suite's filters); the warps take the lock."""
    from geoortho.mosaic import MosaicConfig, engine

    paths = [_ortho(tmp_path / f"{k}.tif", 500000.0 + 0.5 * 13 * k, 4000000.0 - 0.5 * 7 * k, (60, 70), k)
             for k in range(6)]
    config = MosaicConfig(threads=2)
    with open_orthos(paths, resolution=1.25) as oset:  # not the orthos' 0.5 m: every read is a warp
        assert not any(s.aligned for s in oset.sources)
        grid = decimated(oset.grid, 1)
        for _ in range(15):
            layers = engine.read_layers(oset, grid, 1, config, [0, 1, 2])
            assert len(layers) == 6 and all(ly.valid.any() for ly in layers)
