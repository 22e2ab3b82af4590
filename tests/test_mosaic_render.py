"""The render's shortcuts change no byte: pixels taken from the plan's layers instead of read again (factor 1,
aligned sources), the intermediate GeoTIFF in GDAL's memory instead of a scratch file (small mosaics)."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
import rasterio

from geoortho.mosaic import MosaicConfig, engine, mosaic, writer
from geoortho.mosaic.inputs import open_orthos
from geoortho.mosaic.testscene import make_block


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    b = make_block(shape=(200, 300), layout=(2, 3), n_buildings=10, seed=7)
    return b.write(tmp_path_factory.mktemp("render"))


def _bytes(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_layer_windows_are_the_reads_they_replace(block):
    """read_corrected from the plan's layer equals the aligned read it replaces, on windows inside a footprint,
    across its edge and outside it."""
    with open_orthos(block["orthos"]) as oset:
        p = engine.plan(oset, MosaicConfig(), dsm=block["dsm"])
        assert p.factor == 1 and all(s.aligned for s in oset.sources)
        g = oset.grid
        for s in oset.sources:
            for r0, c0, h, w in [(s.row_off + 5, s.col_off + 7, 40, 50), (s.row_off - 20, s.col_off - 30, 60, 70),
                                 (0, 0, g.height, g.width), (s.row_off + s.rows - 10, s.col_off + s.cols - 10, 10, 10)]:
                r0, c0 = max(0, r0), max(0, c0)
                h, w = min(h, g.height - r0), min(w, g.width - c0)
                win = g.window(r0, c0, h, w)
                held = engine._held(oset, p, s, win, r0, c0)
                assert held is not None
                data, valid = oset.read(s, win, r0, c0)
                data = p.correction.apply(s.index, data[p.bands])
                data[:, ~valid] = 0
                assert np.array_equal(held[1], valid) and np.array_equal(held[0], data)
                assert held[0].dtype == np.float32


def test_no_shortcut_changes_a_byte(block, tmp_path, monkeypatch):
    """The same mosaic, index and seam measures with the shortcuts as without (reads from the files, a DEFLATE
    scratch file on disk)."""
    common = dict(dsm=block["dsm"], overwrite=True)
    fast = mosaic(block["orthos"], tmp_path / "fast.tif", **common)
    monkeypatch.setattr(engine, "_held", lambda *a: None)
    monkeypatch.setattr(writer, "SMALL_MOSAIC_PX", 0)
    slow = mosaic(block["orthos"], tmp_path / "slow.tif", **common)
    assert _bytes(fast.path) == _bytes(slow.path) and _bytes(fast.index_path) == _bytes(slow.index_path)
    assert fast.mismatch == slow.mismatch and fast.visibility == slow.visibility
    with rasterio.open(fast.path) as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
    assert not list(tmp_path.glob("*part*")) and not list(tmp_path.glob(".*"))


def test_labels_in_is_np_unique_of_the_labels():
    from geoortho.mosaic.arrays import labels_in

    rng = np.random.default_rng(1)
    for lab in (rng.integers(-1, 7, (30, 40)), np.full((5, 5), -1), np.zeros((0, 3), np.int64),
                rng.integers(-3, 4, (9, 9)), np.array([[300, -1, 2]])):
        assert labels_in(lab) == [int(i) for i in np.unique(lab) if i >= 0]
