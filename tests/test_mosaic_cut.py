"""The seam cut's C move (geoortho.mosaic._cut, expansion._solve_native) against the numpy reference with PyMaxflow
(expansion._solve_move): the same minimum cut, the same labels to the bit; and the plan's other fast paths against
the numpy expressions they replace."""

import numpy as np
import pytest

from geoortho.mosaic import expansion, mincut, seams

pytestmark = pytest.mark.skipif(expansion._cut is None, reason="geoortho.mosaic._cut not built (no C compiler)")


def _grid_graph(rng, h, w, cmax, keep=0.8):
    idx = np.arange(h * w).reshape(h, w)
    u = np.r_[idx[:, :-1].ravel(), idx[:-1, :].ravel()]
    v = np.r_[idx[:, 1:].ravel(), idx[1:, :].ravel()]
    sel = rng.random(u.size) < keep
    u, v = u[sel], v[sel]
    flip = rng.random(u.size) < 0.5
    u, v = np.where(flip, v, u), np.where(flip, u, v)
    return u, v, rng.integers(0, cmax, u.size).astype(np.int64), rng.integers(-cmax, cmax, h * w).astype(np.int64)


def _native_cut(n, u, v, k, d):
    sink = np.zeros(n, np.uint8)
    keep = k > 0
    expansion._cut.min_cut(n, int(keep.sum()), np.ascontiguousarray(u[keep], np.int64),
                           np.ascontiguousarray(v[keep], np.int64), np.ascontiguousarray(k[keep]), d.copy(), sink)
    return sink.astype(bool)


def test_the_c_max_flow_finds_pymaxflow_s_side_of_the_cut():
    """Many equal-cost cuts (capacities of 0-2): the C cut returns PyMaxflow's (the smallest sink side)."""
    rng = np.random.default_rng(0)
    for trial in range(400):
        h, w = (int(x) for x in rng.integers(1, 14, 2))
        u, v, k, d = _grid_graph(rng, h, w, int(rng.choice([2, 3, 50, 5000])))
        # mincut.min_cut rounds capacities / 1000: give it the integers as thousandths
        want = mincut.min_cut(h * w, u, v, k / 1000.0, d / 1000.0)
        assert np.array_equal(_native_cut(h * w, u, v, k, d), want), trial


def test_the_c_max_flow_checks_its_edges():
    with pytest.raises(ValueError):
        expansion._cut.min_cut(2, 1, np.array([0]), np.array([0]), np.array([1]), np.zeros(2, np.int64),
                               np.zeros(2, np.uint8))
    with pytest.raises(ValueError):
        expansion._cut.min_cut(2, 1, np.array([0]), np.array([2]), np.array([1]), np.zeros(2, np.int64),
                               np.zeros(2, np.uint8))


def _layers(n=3, size=44, step=30, bands=1, seed=0, holes=True):
    """``n x n`` overlapping layers over one smooth scene, each with its noise, a patch only it sees and ragged
    validity."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    shape = (step * (n - 1) + size, step * (n - 1) + size + 3)
    scene = ndimage.gaussian_filter(rng.standard_normal((bands,) + shape), (0, 2, 2)) * 30 + 100
    layers = []
    for k in range(n * n):
        r0, c0 = step * (k // n), step * (k % n) + int(rng.integers(0, 4))
        data = scene[:, r0:r0 + size, c0:c0 + size] + rng.normal(0, 2, (bands, size, size))
        pr, pc = rng.integers(0, size - 10, 2)
        data[:, pr:pr + 10, pc:pc + 10] += 50
        valid = np.ones((size, size), bool)
        if holes:
            valid[: rng.integers(0, 5), :] = False
            valid[rng.random((size, size)) < 0.01] = False
        ly = seams.Layer(k, r0, c0, data.astype(np.float32), valid)
        ly.nadir = seams.footprint_nadir_cost(valid)
        layers.append(ly)
    seams.compute_features(layers)
    return layers, shape


def _both(monkeypatch, run):
    out = []
    for native in (False, True):
        monkeypatch.setattr(expansion, "NATIVE", native)
        out.append(run())
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("with_hag", [False, True])
def test_c_moves_give_the_numpy_labels(monkeypatch, seed, with_hag):
    layers, shape = _layers(seed=seed, bands=1 + seed % 3, holes=seed != 1)
    rng = np.random.default_rng(seed)
    hag = (np.clip(rng.normal(0, 2, shape), 0, None).astype(np.float32) if with_hag else None)
    labels = seams.initial_labels(layers, shape)
    band = seams.seam_band(labels, seams.coverage_count(layers, shape), 10.0)
    w = seams.SeamWeights(radiometric=1.0 + seed / 3, nadir=0.02 * (seed + 1))

    def run():
        stack = expansion.FeatureStack(layers)
        scratch = expansion._Scratch(shape)
        lab = labels.copy()
        counts = [expansion._expand(lab, band, g, stack, hag, w, scratch) for g in expansion.classes(layers, band)
                  for _ in range(2)]
        assert (scratch.alpha == -1).all() and (scratch.node == -1).all()
        return lab, counts

    (ref, n_ref), (got, n_got) = _both(monkeypatch, run)
    assert sum(n_ref) > 0 and n_ref == n_got
    assert np.array_equal(ref, got)


def test_the_coarse_to_fine_cut_gives_the_numpy_labels(monkeypatch):
    layers, shape = _layers(n=4, size=70, step=50, seed=5)
    hag = np.zeros(shape, np.float32)
    hag[30:60, 40:90] = 6.0
    labels = seams.initial_labels(layers, shape)
    ref, got = _both(monkeypatch, lambda: seams.optimize_labels(labels, layers, hag=hag, band_px=24.0,
                                                                 max_band_pixels=2000))
    assert (ref != labels).any() and np.array_equal(ref, got)


def test_the_synthetic_block_s_plan_is_the_numpy_one(monkeypatch, tmp_path):
    from geoortho.mosaic import engine
    from geoortho.mosaic.inputs import open_orthos
    from geoortho.mosaic.testscene import make_block

    paths = make_block(shape=(160, 240), layout=(2, 3), n_buildings=8, seed=2).write(tmp_path / "scene")

    def run():
        with open_orthos(paths["orthos"]) as oset:
            return engine.plan(oset, engine.MosaicConfig(), dsm=paths["dsm"]).labels

    ref, got = _both(monkeypatch, run)
    assert np.array_equal(ref, got)


def test_solve_move_refuses_maps_that_disagree_with_the_move():
    layers, shape = _layers(n=2, seed=1)
    stack = expansion.FeatureStack(layers)
    labels = seams.initial_labels(layers, shape)
    amap = np.full(shape, -1, np.int32)
    node = np.full(shape, -1, np.int64)
    ar, ac, la = np.array([5]), np.array([5]), np.array([1], np.int32)  # not marked in the maps
    with pytest.raises(ValueError, match="disagree"):
        expansion._solve_native(labels, ar, ac, la, amap, node, stack, None, seams.SeamWeights())
    with pytest.raises(ValueError, match="outside"):
        expansion._solve_native(labels, np.array([shape[0]]), ac, la, amap, node, stack, None, seams.SeamWeights())


def test_mean2x2_is_numpy_s_block_mean():
    rng = np.random.default_rng(3)
    for trial in range(400):
        h2, w2 = (int(x) for x in rng.integers(1, 7, 2))
        shape = [(), (1,), (3,), (2, 2)][trial % 4] + (2 * h2, 2 * w2)
        a = (rng.normal(0, 1, shape) * rng.choice([1e-3, 1.0, 100.0])).astype(np.float32)
        if trial % 5 == 0:
            a[rng.random(shape) < 0.2] = np.inf
        want = a.reshape(shape[:-2] + (h2, 2, w2, 2)).mean(axis=(-3, -1))
        with np.errstate(invalid="ignore"):
            got = seams.mean2x2(a)
        assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True), shape


def test_footprint_centre_and_float32_opening_give_the_same_values():
    rng = np.random.default_rng(6)
    for trial in range(20):
        valid = rng.random((int(rng.integers(1, 60)), int(rng.integers(1, 80)))) < rng.uniform(0.05, 1.0)
        got = seams.footprint_nadir_cost(valid)
        rr, cc = np.nonzero(valid)
        if rr.size == 0:
            assert np.isinf(got).all()
            continue
        r0, c0 = rr.mean() + 0.5, cc.mean() + 0.5
        radius = max(1.0, np.sqrt(rr.size / np.pi))
        r = (np.arange(valid.shape[0], dtype=np.float32) + 0.5 - r0)[:, None]
        c = (np.arange(valid.shape[1], dtype=np.float32) + 0.5 - c0)[None, :]
        assert np.array_equal(got, (np.sqrt(r * r + c * c) / radius).astype(np.float32))
    dsm = rng.normal(100, 5, (90, 130)).astype(np.float32)
    dsm[10:30, 20:50] += 8
    dsm[rng.random(dsm.shape) < 0.05] = np.nan
    for window in (9, 40):
        assert np.array_equal(seams.height_above_ground(dsm, window),
                              seams.height_above_ground(dsm.astype(np.float64), window))


@pytest.mark.parametrize("band_px", [0.0, 1.0, 1.4142135623730951, 3.0, 5.0, 12.345, 24.0, 48.0, 100.5, 3000.0])
def test_the_seam_band_from_float32_distances_is_the_float64_one(band_px):
    from geoortho.mosaic.distance import edt64

    rng = np.random.default_rng(int(band_px * 10) % 1000)
    for shape in [(40, 60), (257, 130)]:
        labels = np.zeros(shape, np.int32)
        for k in range(1, 5):
            r, c = rng.integers(0, shape[0]), rng.integers(0, shape[1])
            labels[r:r + rng.integers(5, 90), c:c + rng.integers(5, 90)] = k
        labels[rng.random(shape) < 0.01] = -1
        coverage = rng.integers(1, 4, shape).astype(np.int16)
        b = seams.label_boundaries(labels)
        want = (edt64(~b) <= band_px) & (coverage >= 2)
        assert np.array_equal(seams.seam_band(labels, coverage, band_px), want)
    a = rng.normal(0, 5, (37, 52)).astype(np.float32)
    h2, w2 = 19, 26
    p = np.full((2 * h2, 2 * w2), -np.inf, np.float32)
    p[:37, :52] = a
    assert np.array_equal(seams._half_max(a), p.reshape(h2, 2, w2, 2).max(axis=(1, 3)))
