"""End-to-end mosaics of a synthetic block with known truth: error, seam visibility, seams off buildings, outputs."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from affine import Affine
from scipy import ndimage

from geoortho.errors import ConfigError, InputFileError, OutputError
from geoortho.mosaic import MosaicConfig, mosaic, seams
from geoortho.mosaic.blend import feather_plain
from geoortho.mosaic.quality import effective_labels, seam_visibility
from geoortho.mosaic.testscene import make_block


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    b = make_block(shape=(240, 360), layout=(2, 3), n_buildings=22, seed=5)
    d = tmp_path_factory.mktemp("block")
    return b, b.write(d), d


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read().astype(np.float64), ds.dataset_mask() > 0


def _index(path):
    with rasterio.open(path) as ds:
        a = ds.read(1).astype(np.int64)
        a[a == ds.nodata] = -1
        return a


def _scores(b, m, v, labels=None):
    ground = ~ndimage.binary_dilation(b.buildings, iterations=int(b.max_lean_px) + 2)
    imgs = {k: b.full(k) for k in range(len(b.images))}
    lab = effective_labels(m, imgs) if labels is None else labels
    # the block's absolute radiometry is not observable from overlaps (the balance's gauge): compare up to one
    # global gain and offset per method
    sel = v & ground
    A = np.stack([m[0][sel], np.ones(sel.sum())], axis=1)
    k = np.linalg.lstsq(A, b.truth[0][sel], rcond=None)[0]
    err = m * k[0] + k[1] - b.truth
    return {
        "rmse_ground": float(np.sqrt(np.mean(err[:, v & ground] ** 2))),
        # radiometric steps on the ground (leaning roofs make geometric steps, scored by the building test)
        "visibility": seam_visibility(m, v & ground, lab, reference=b.truth)["mean"],
    }


@pytest.fixture(scope="module")
def ours(block, tmp_path_factory):
    b, paths, _ = block
    out = tmp_path_factory.mktemp("ours") / "mosaic.tif"
    r = mosaic(paths["orthos"], out, blend="multiband", balance="gain", dsm=paths["dsm"])
    return r


def test_block_beats_plain_feathering_on_error_and_seam_visibility(block, ours):
    b, _, _ = block
    m, v = _read(ours.path)
    got = _scores(b, m, v)  # seams found the same way for both: the source each pixel resembles
    fm, fv = feather_plain({k: b.full(k) for k in range(len(b.images))})
    base = _scores(b, fm.astype(np.float64), fv)
    assert got["rmse_ground"] < 0.75 * base["rmse_ground"], (got, base)
    assert got["visibility"] < 0.75 * base["visibility"], (got, base)
    # balancing undoes the injected gains (up to vignetting): corrected gain x injected gain near 1
    prod = ours.gain[:, 0] * np.array([im.gain for im in b.images])
    assert np.all(np.abs(prod - 1) < 0.06), prod


def test_seams_avoid_buildings_with_a_dsm(block, ours, tmp_path):
    b, paths, _ = block
    plain = mosaic(paths["orthos"], tmp_path / "nodsm.tif", blend="none", quality=False)

    def on_buildings(index_path):
        lab = _index(index_path)
        edge = seams.label_boundaries(lab)
        return edge[b.buildings].sum() / max(1, edge.sum())

    f_dsm, f_plain = on_buildings(ours.index_path), on_buildings(plain.index_path)
    nadir = mosaic(paths["orthos"], tmp_path / "nadir.tif", blend="none", seams="nadir", quality=False)
    f_nadir = on_buildings(nadir.index_path)
    assert f_dsm < 0.5 * f_nadir, (f_dsm, f_plain, f_nadir)
    assert f_dsm <= f_plain + 1e-9, (f_dsm, f_plain)
    assert f_dsm < 0.02, f_dsm


def test_outputs_are_a_cog_an_index_and_seamlines(block, ours):
    b, paths, _ = block
    with rasterio.open(ours.path) as ds:
        assert ds.driver == "GTiff" and ds.profile["blockxsize"] == 512 or ds.width < 512
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert ds.dtypes[0] == "uint8"
        assert ds.crs.to_epsg() == 32617
        assert ds.transform == b.transform
    with rasterio.open(ours.index_path) as ds:
        assert ds.tags()["SOURCE_0"] == paths["orthos"][0]
    lab = _index(ours.index_path)
    # every pixel comes from an image that is valid there
    for k in range(len(b.images)):
        _, vk = b.full(k)
        assert vk[lab == k].all()
    assert ours.seamlines_path.exists()
    assert ours.mismatch["points"] > 0
    assert ours.visibility["edges"] > 0
    assert not [f for f in os.listdir(ours.path.parent) if f.startswith(".")], "temporary files left behind"


def test_tiling_does_not_change_the_mosaic(block, tmp_path):
    b, paths, _ = block
    cfg = MosaicConfig(tile_size=64, blend="feather", threads=2)  # 24 tiles on two threads
    a = mosaic(paths["orthos"], tmp_path / "a.tif", config=cfg, quality=False)
    c = mosaic(paths["orthos"], tmp_path / "c.tif", quality=False, blend="feather",
               config=MosaicConfig(threads=1))
    ma, va = _read(a.path)
    mc, vc = _read(c.path)
    assert np.array_equal(va, vc)
    assert np.array_equal(_index(a.index_path), _index(c.index_path))
    assert np.abs(ma - mc).max() <= 1.0


def test_decimated_seam_grid_still_covers_every_pixel(block, tmp_path):
    b, paths, _ = block
    r = mosaic(paths["orthos"], tmp_path / "d.tif", config=MosaicConfig(max_seam_pixels=5000), quality=False)
    assert r.seam_factor > 1
    m, v = _read(r.path)
    cover = np.zeros(b.shape, bool)
    for k in range(len(b.images)):
        cover |= b.full(k)[1]
    assert np.array_equal(v, cover)


def test_user_edited_seamlines_are_used(block, ours, tmp_path):
    import sqlite3

    b, paths, _ = block
    p = tmp_path / "edited.gpkg"
    p.write_bytes(ours.seamlines_path.read_bytes())
    con = sqlite3.connect(p)
    con.execute("DELETE FROM seamlines WHERE source_index = 0")  # the user drops image 0's polygon
    con.commit()
    con.close()
    r = mosaic(paths["orthos"], tmp_path / "e.tif", seamlines=p, blend="none", quality=False)
    lab = _index(r.index_path)
    _, v0 = b.full(0)
    only0 = v0.copy()
    for k in range(1, len(b.images)):
        only0 &= ~b.full(k)[1]
    assert not (lab[~only0] == 0).any(), "image 0 only where nothing else sees the ground"
    assert (lab[only0] == 0).all()


def test_orthos_off_the_grid_are_warped(block, tmp_path):
    b, paths, d = block
    src = paths["orthos"][1]
    moved = tmp_path / "moved.tif"
    with rasterio.open(src) as ds:
        prof = ds.profile
        data = ds.read()
        mask = ds.dataset_mask()
        t = ds.transform
    prof.update(transform=Affine(t.a, 0, t.c + 0.25, 0, t.e, t.f - 0.25))
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(moved, "w", **prof) as ds:
        ds.write(data)
        ds.write_mask(mask)
    orthos = list(paths["orthos"])
    orthos[1] = str(moved)
    r = mosaic(orthos, tmp_path / "w.tif", blend="feather", quality=False)
    m, v = _read(r.path)
    assert r.shape == b.shape
    assert v.mean() > 0.95


def test_bad_inputs_raise_typed_errors(block, tmp_path):
    b, paths, _ = block
    with pytest.raises(InputFileError, match="missing.tif"):
        mosaic([paths["orthos"][0], str(tmp_path / "missing.tif")], tmp_path / "x.tif")
    nocrs = tmp_path / "nocrs.tif"
    with pytest.warns(rasterio.errors.NotGeoreferencedWarning):
        with rasterio.open(nocrs, "w", driver="GTiff", width=8, height=8, count=1, dtype="uint8") as ds:
            ds.write(np.ones((1, 8, 8), np.uint8))
    with pytest.raises(InputFileError, match="crs"):
        mosaic([paths["orthos"][0], str(nocrs)], tmp_path / "x.tif")
    with pytest.raises(ConfigError):
        mosaic(paths["orthos"], tmp_path / "x.tif", blend="average")
    with pytest.raises(OutputError, match="the output is also an input"):
        mosaic(paths["orthos"], paths["orthos"][0], overwrite=True)
    assert not (tmp_path / "x.tif").exists()


def test_cli_mosaic_and_one_line_errors(block, tmp_path):
    b, paths, _ = block
    exe = [sys.executable, "-m", "geoortho.cli"] if False else [os.path.join(os.path.dirname(sys.executable), "geoortho")]
    out = tmp_path / "cli.tif"
    r = subprocess.run(exe + ["mosaic", *paths["orthos"], "-o", str(out), "--blend", "feather", "--balance", "gain",
                              "--dsm", paths["dsm"], "--no-quality"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.exists() and (tmp_path / "cli.seamlines.gpkg").exists() and (tmp_path / "cli.index.tif").exists()
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"garbage")
    r = subprocess.run(exe + ["mosaic", paths["orthos"][0], str(bad), "-o", str(tmp_path / "y.tif")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "bad.tif" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "y.tif").exists()
    r = subprocess.run(exe + ["mosaic", *paths["orthos"], "-o", str(tmp_path / "z.tif"), "--seamlines", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "bad.tif" in r.stderr and "Traceback" not in r.stderr


def test_mosaic_only_writes_the_same_mosaic_and_nothing_else(block, ours, tmp_path):
    """--no-index --no-seamlines (write_index/write_seamlines=False): the same mosaic pixels, no side files."""
    b, paths, _ = block
    exe = [os.path.join(os.path.dirname(sys.executable), "geoortho")]
    out = tmp_path / "only.tif"
    r = subprocess.run(exe + ["mosaic", *paths["orthos"], "-o", str(out), "--dsm", paths["dsm"], "--no-index",
                              "--no-seamlines", "--no-quality", "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["only.tif"]
    report = json.loads(r.stdout)
    assert report["index"] is None and report["seamlines"] is None
    m, v = _read(out)
    m0, v0 = _read(ours.path)
    assert np.array_equal(v, v0) and np.array_equal(m, m0)
    r2 = mosaic(paths["orthos"], tmp_path / "api.tif", dsm=paths["dsm"], quality=False, write_index=False,
                write_seamlines=False)
    assert r2.index_path is None and r2.seamlines_path is None
    assert np.array_equal(_read(r2.path)[0], m0)


def test_view_angle_band_sets_the_nadir_preference(block, tmp_path):
    b, paths, _ = block
    orthos = []
    for k, angle in ((0, 1.0), (1, 10.0)):
        with rasterio.open(paths["orthos"][k]) as ds:
            prof = ds.profile
            data = ds.read()
            mask = ds.dataset_mask()
        prof.update(count=2)
        p = tmp_path / f"va_{k}.tif"
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(p, "w", **prof) as ds:
            ds.write(data[0], 1)
            ds.write(np.full(data.shape[1:], angle, np.uint8), 2)
            ds.write_mask(mask)
        orthos.append(str(p))
    r = mosaic(orthos, tmp_path / "va.tif", seams="nadir", blend="none", balance="none", quality=False,
               config=MosaicConfig(view_angle_band=2))
    with rasterio.open(r.path) as ds:
        assert ds.count == 1
    lab = _index(r.index_path)
    v0 = b.full(0)[1][: lab.shape[0], : lab.shape[1]]
    assert (lab[v0] == 0).all(), "the ortho seen from nearer nadir wins wherever it is valid"
    with pytest.raises(ConfigError, match="view_angle_band"):
        mosaic(orthos, tmp_path / "vb.tif", config=MosaicConfig(view_angle_band=3))


def test_memory_does_not_grow_with_the_mosaic(tmp_path):
    """With the seam grid capped and tiles fixed, a mosaic 4x larger needs about the same memory (numpy arrays)."""
    import tracemalloc

    peaks = []
    for shape in ((240, 360), (480, 720)):
        b = make_block(shape=shape, seed=2, n_buildings=10)
        paths = b.write(tmp_path / f"b{shape[0]}")
        del b
        cfg = MosaicConfig(max_seam_pixels=8000, tile_size=96, seam_block=64, threads=1)
        tracemalloc.start()
        r = mosaic(paths["orthos"], tmp_path / f"m{shape[0]}.tif", blend="feather", config=cfg, quality=False)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert r.seam_factor > 1
    # 4x the pixels; what grows is the refinement margin (2 f + 4 pixels: f doubles with the seam grid capped)
    assert peaks[1] < 2.0 * peaks[0], peaks
    assert peaks[1] < 0.5 * (480 * 720 * 4 * 6), "far less than the orthos as float32"


def test_memory_does_not_grow_with_the_number_of_orthos(tmp_path):
    """The same ground as 9 orthos or as 36 smaller ones (every stage: seams refined, tiles, quality): about the
    same peak of numpy arrays. Per-ortho windows of a block or tile, or per-label grids, would make it 4x."""
    import tracemalloc

    from geoortho.mosaic.largescene import make_large_scene

    peaks, sizes = [], []
    for layout, size in (((3, 3), 128), ((6, 6), 64)):
        sc = make_large_scene(tmp_path / f"s{size}", layout=layout, size=size, overlap=0.22, seed=4)
        cfg = MosaicConfig(max_seam_pixels=40_000, tile_size=128, seam_block=128, threads=1)
        tracemalloc.start()
        r = mosaic(sc.paths, tmp_path / f"m{size}.tif", config=cfg)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert r.seam_factor > 1 and r.visibility["edges"] > 0
        sizes.append(sc.shape[0] * sc.shape[1])
    assert abs(sizes[1] / sizes[0] - 1) < 0.15, sizes  # the same ground
    assert peaks[1] < 1.5 * peaks[0], peaks


def test_orthos_in_another_crs_need_a_resolution_and_are_warped(block, tmp_path):
    from rasterio.warp import calculate_default_transform, reproject

    b, paths, _ = block
    src = paths["orthos"][2]
    other = tmp_path / "utm16.tif"
    with rasterio.open(src) as ds:
        t, w, h = calculate_default_transform(ds.crs, "EPSG:32616", ds.width, ds.height, *ds.bounds, resolution=0.5)
        prof = ds.profile
        prof.update(crs="EPSG:32616", transform=t, width=w, height=h)
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(other, "w", **prof) as out:
            for k in range(1, ds.count + 1):
                reproject(rasterio.band(ds, k), rasterio.band(out, k), resampling=rasterio.enums.Resampling.bilinear)
            mask = np.zeros((h, w), np.uint8)
            reproject(ds.dataset_mask(), mask, src_transform=ds.transform, src_crs=ds.crs, dst_transform=t,
                      dst_crs="EPSG:32616", resampling=rasterio.enums.Resampling.nearest)
            out.write_mask(mask)
    orthos = [paths["orthos"][1], str(other)]
    with pytest.raises(ConfigError, match="resolution"):
        mosaic(orthos, tmp_path / "x.tif", quality=False)
    r = mosaic(orthos, tmp_path / "x.tif", resolution=0.5, blend="feather", quality=False)
    m, v = _read(r.path)
    with rasterio.open(r.path) as ds:
        assert ds.crs.to_epsg() == 32617
    # where image 2 alone covers the ground the mosaic is the warped image: close to the truth's texture
    lab = _index(r.index_path)
    assert (lab == 1).sum() > 0.3 * v.sum()
