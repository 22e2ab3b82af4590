"""The bounded-memory mosaic engine: tiling and threads leave no trace, memory follows the tile, not the mosaic."""

import numpy as np
import pytest
import rasterio

from geoortho.mosaic import MosaicConfig, mosaic
from geoortho.mosaic.largescene import make_large_scene, truth
from geoortho.mosaic.parallel import StderrProgress
from geoortho.mosaic.runner import render_tiles
from geoortho.mosaic.testscene import make_block


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    b = make_block(shape=(240, 360), layout=(2, 3), n_buildings=14, seed=11)
    d = tmp_path_factory.mktemp("scale")
    return b, b.write(d)


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read().astype(np.float64), ds.dataset_mask() > 0


def _index(path):
    with rasterio.open(path) as ds:
        return ds.read(1)


@pytest.mark.parametrize("max_seam_pixels", [4_000_000, 60_000], ids=["full-res seams", "refined seams"])
def test_small_tiles_on_threads_equal_one_big_tile(block, tmp_path, max_seam_pixels):
    """Multiband blending tile by tile (odd tile size, two threads) equals the mosaic rendered as one tile."""
    b, paths = block
    common = dict(blend="multiband", max_seam_pixels=max_seam_pixels, seam_block=128)
    small = mosaic(paths["orthos"], tmp_path / "small.tif", dsm=paths["dsm"], quality=False,
                   config=MosaicConfig(tile_size=72, threads=2, **common))
    big = mosaic(paths["orthos"], tmp_path / "big.tif", dsm=paths["dsm"], quality=False,
                 config=MosaicConfig(tile_size=4096, threads=1, **common))
    assert (small.seam_factor > 1) == (max_seam_pixels < 1_000_000)
    ms, vs = _read(small.path)
    mb, vb = _read(big.path)
    assert np.array_equal(vs, vb)
    assert np.array_equal(_index(small.index_path), _index(big.index_path))
    diff = np.abs(ms - mb)
    assert diff.max() <= 1.0, diff.max()
    # the tile borders themselves (rows and columns on either side of every tile boundary)
    tiles = render_tiles(b.shape, 72)
    edges = np.unique([r for r, _, _, _ in tiles if r > 0] + [r - 1 for r, _, _, _ in tiles if r > 0])
    cols = np.unique([c for _, c, _, _ in tiles if c > 0] + [c - 1 for _, c, _, _ in tiles if c > 0])
    assert len(edges) >= 4 and len(cols) >= 8
    assert diff[:, edges, :].max() <= 1.0 and diff[:, :, cols].max() <= 1.0
    # and the seams cross tile borders, so the borders were blended (not trivially equal)
    lab = _index(big.index_path).astype(int)
    assert (lab[edges, 1:] != lab[edges, :-1]).any()


def test_refined_seams_stay_close_to_full_resolution_quality(block, tmp_path):
    """Seams found on a 3x-decimated grid and refined per block are as good, against the truth, as full-res ones."""
    b, paths = block
    full = mosaic(paths["orthos"], tmp_path / "f.tif", dsm=paths["dsm"], quality=False)
    ref = mosaic(paths["orthos"], tmp_path / "r.tif", dsm=paths["dsm"], quality=False,
                 config=MosaicConfig(max_seam_pixels=60_000, seam_block=128))
    assert full.seam_factor == 1 and ref.seam_factor >= 2
    errs = []
    for r in (full, ref):
        m, v = _read(r.path)
        errs.append(float(np.sqrt(np.mean((m[0][v] - b.truth[0][v] * (m[0][v].mean() / b.truth[0][v].mean())) ** 2))))
    assert errs[1] < 1.15 * errs[0], errs
    # refined labels are full resolution: seams are not staircases of the decimation factor
    lab = _index(ref.index_path).astype(int)
    steps = (lab[:, 1:] != lab[:, :-1]).sum(axis=0)
    assert (steps[np.arange(steps.size) % ref.seam_factor != ref.seam_factor - 1] > 0).any()


def test_large_scene_truth_is_window_independent_and_orthos_follow_it(tmp_path):
    big = truth(100, 200, 300, 400, seed=3)
    assert np.array_equal(truth(150, 260, 50, 70, seed=3), big[50:100, 60:130])
    assert 40 < big.mean() < 220 and big.std() > 10
    s = make_large_scene(tmp_path, layout=(2, 2), size=300, seed=3)
    o = s.orthos[3]
    with rasterio.open(o.path) as ds:
        d, m = ds.read(1).astype(float), ds.dataset_mask() > 0
        assert ds.crs.to_epsg() == 32617 and ds.profile["tiled"]
    t = truth(o.row_off, o.col_off, o.size, o.size, seed=3) * o.gain + o.offset
    assert 0.7 < m.mean() < 1.0  # corners cut
    assert np.abs(d[m] - t[m]).mean() < 1.5
    assert abs(np.mean([x.gain for x in s.orthos]) - 1) < 1e-9


def test_progress_lines_are_plain_when_not_a_terminal():
    import io

    buf = io.StringIO()
    p = StderrProgress(stream=buf, every_s=0.0)
    for k in range(4):
        p("render", k, 3)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("geoortho mosaic: render") and "\r" not in buf.getvalue()
    assert lines[-1].endswith("(3/3 tiles)")


def test_min_cut_agrees_with_scipy(monkeypatch):
    """Boykov-Kolmogorov (PyMaxflow) and SciPy's Dinic find cuts of the same cost on a random grid graph."""
    from geoortho.mosaic import mincut

    assert mincut._pymaxflow() is not None, "PyMaxflow is a dependency"
    rng = np.random.default_rng(4)
    h, w = 20, 30
    idx = np.arange(h * w).reshape(h, w)
    u = np.r_[idx[:, :-1].ravel(), idx[:-1, :].ravel()]
    v = np.r_[idx[:, 1:].ravel(), idx[1:, :].ravel()]
    k = rng.uniform(0, 2, u.size)
    delta = rng.normal(0, 1, h * w)

    def cost(sink):
        # s -> i cut when i is on the sink side, i -> t when on the source side, u -> v when u source, v sink
        c = np.where(sink & (delta > 0), delta, 0).sum() + np.where(~sink & (delta < 0), -delta, 0).sum()
        return c + k[~sink[u] & sink[v]].sum()

    fast = mincut.min_cut(h * w, u, v, k, delta)
    monkeypatch.setattr(mincut, "_pymaxflow", lambda: None)
    slow = mincut.min_cut(h * w, u, v, k, delta)
    assert 0 < fast.sum() < h * w
    assert abs(cost(fast) - cost(slow)) < 1e-2 * max(1.0, cost(slow)) + h * w * 1e-3


def test_render_tiles_cover_the_grid_once_and_merge_slivers():
    for shape, size in (((530, 763), 512), ((240, 360), 72), ((1000, 1030), 512), ((5, 7), 512)):
        cover = np.zeros(shape, int)
        for r, c, h, w in render_tiles(shape, size):
            assert h <= 1.5 * size and w <= 1.5 * size or (h, w) == shape
            cover[r:r + h, c:c + w] += 1
        assert (cover == 1).all()
    assert render_tiles((530, 763), 512) == [(0, 0, 530, 763)]
    assert len(render_tiles((1030, 1030), 512)) == 4 and len(render_tiles((1300, 1300), 512)) == 9


def test_per_tile_api_with_a_pickled_plan_equals_the_mosaic(block, tmp_path):
    """plan once -> (pickle, as to another process) -> tiles in any order -> assembled: the mosaic's pixels."""
    import pickle

    from geoortho import temporaries
    from geoortho.mosaic import engine
    from geoortho.mosaic.inputs import open_orthos
    from geoortho.mosaic.runner import refine_seams

    b, paths = block
    cfg = MosaicConfig(blend="multiband", max_seam_pixels=60_000, seam_block=128, tile_size=4096, threads=1)
    ref = mosaic(paths["orthos"], tmp_path / "ref.tif", dsm=paths["dsm"], quality=False, config=cfg)
    with open_orthos(paths["orthos"]) as oset:
        p = engine.plan(oset, cfg, dsm=paths["dsm"])
        assert p.factor > 1
        p.store = refine_seams(oset, p, cfg, tmp_path / "api.tif")
        try:
            q = pickle.loads(pickle.dumps(p))
            out = np.zeros((1,) + oset.grid.shape, np.float64)
            index = np.full(oset.grid.shape, -2, np.int64)
            for r0, c0, h, w in reversed(engine.render_tiles(oset.grid.shape, 80)):
                data, lab = engine.render_tile(oset, q, r0, c0, h, w, cfg.blend_options)
                out[:, r0:r0 + h, c0:c0 + w] = np.clip(np.rint(data), 0, 255)
                index[r0:r0 + h, c0:c0 + w] = lab
            q.store.close()
        finally:
            p.store.close()
            temporaries.remove(p.store.path)
    m, v = _read(ref.path)
    ri = _index(ref.index_path).astype(np.int64)
    ri[ri == 255] = -1
    assert np.array_equal(index, ri)
    assert np.abs(out - m)[:, v].max() <= 1.0


def test_refinement_on_the_corridors_box_equals_it_on_the_whole_block(block, monkeypatch):
    """The refinement cuts on the corridor's bounding box (features and graphs there only): the labels of every
    block are those of the whole block's cut, to the pixel."""
    from geoortho.mosaic import engine, refine
    from geoortho.mosaic.inputs import open_orthos

    b, paths = block
    config = MosaicConfig(max_seam_pixels=60_000, seam_block=128, threads=1)
    with open_orthos(paths["orthos"]) as oset:
        p = engine.plan(oset, config, dsm=paths["dsm"])
        todo = [bl for bl in refine.blocks(p, config.seam_block) if bl[4]]
        assert p.factor > 1 and len(todo) >= 4
        boxed = [refine.refine_block(oset, p, config, bl) for bl in todo]
        monkeypatch.setattr(refine, "CROP_PX", 10 ** 6)  # the box grown to the whole block
        whole = [refine.refine_block(oset, p, config, bl) for bl in todo]
        upsampled = [p.upsampled(r, c, r + h, c + w) for r, c, h, w, _ in todo]
    assert all(np.array_equal(x, y) for x, y in zip(boxed, whole))
    assert sum(int((x != u).sum()) for x, u in zip(boxed, upsampled)) > 100  # the seams did move


def test_wide_corridors_cut_in_two_steps_as_well_as_in_one():
    """A corridor of a seam grid decimated 12 times, cut first on a grid twice as coarse and then in a narrow band
    at full resolution (:func:`geoortho.mosaic.refine.corridor_cut`), ends as low in the seam energy as one cut of
    the whole corridor, and moves nothing outside it; narrow corridors are one cut, unchanged."""
    from scipy import ndimage

    from geoortho.mosaic import refine, seams

    rng = np.random.default_rng(5)
    n, size, step = 3, 200, 140
    shape = (step * (n - 1) + size,) * 2
    scene = ndimage.gaussian_filter(rng.standard_normal(shape), 2) * 30 + 100
    layers = []
    for k in range(n * n):
        r0, c0 = step * (k // n), step * (k % n)
        data = scene[None, r0:r0 + size, c0:c0 + size] + rng.normal(0, 2, (1, size, size))
        for _ in range(6):  # cars only this layer sees
            pr, pc = rng.integers(0, size - 12, 2)
            data[:, pr:pr + 12, pc:pc + 12] += 60
        valid = np.ones((size, size), bool)
        ly = seams.Layer(k, r0, c0, data.astype(np.float32), valid, seams.footprint_nadir_cost(valid))
        layers.append(ly)
    seams.compute_features(layers)
    labels = seams.initial_labels(layers, shape)
    band = seams.seam_band(labels, seams.coverage_count(layers, shape), 14.0)
    band[:, :20] = False  # a fixed margin, as a block's
    w = seams.SeamWeights()
    one = seams.cut(labels.copy(), layers, None, band, w, cycles=refine.REFINE_CYCLES)
    two = refine.corridor_cut(labels.copy(), layers, None, band, w, 14.0)
    e0, e1, e2 = (seams.seam_energy(x, layers, None, w) for x in (labels, one, two))
    assert e1 < 0.97 * e0 and e2 < 0.97 * e0, (e0, e1, e2)
    assert e2 <= 1.02 * e1, (e1, e2)
    assert np.array_equal(two[~band], labels[~band])
    assert (two != labels).sum() > 200 and (two != one).any()  # the seams moved, by another path
    narrow = seams.seam_band(labels, seams.coverage_count(layers, shape), 6.0)
    assert np.array_equal(refine.corridor_cut(labels.copy(), layers, None, narrow, w, 6.0),
                          seams.cut(labels.copy(), layers, None, narrow, w, cycles=refine.REFINE_CYCLES))
