"""The plan stage's fast paths against the slower ones they replace: reading layers on a decimated seam grid by
plain reads and block means (against GDAL's average warp)."""

import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.enums import Resampling

from geoortho.mosaic import inputs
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
            warp, wok = inputs._read_warped(s, sg.window(r0, c0, r1 - r0, c1 - c0), Resampling.average)
            # the block means by hand, from the full-resolution read
            full, fok = inputs._read_aligned(s, r0 * factor, c0 * factor, (r1 - r0) * factor, (c1 - c0) * factor)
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
        monkeypatch.setattr(inputs, "DECIMATE_STRIP_PIXELS", 100)  # strips of one decimated row
        strips = oset.read_decimated(s, 8, 15, 28, 24, 2)
    assert np.array_equal(whole[0], strips[0]) and np.array_equal(whole[1], strips[1])
