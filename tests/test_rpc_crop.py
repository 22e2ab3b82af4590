"""geoortho_rpc.writers.write_rpc_crop: a window of an RPC image with its RPCs moved to the window's pixels (the
satellite stereo tests and benchmarks make their third view this way)."""

import numpy as np
import pytest
import rasterio

import geoortho
from geoortho.errors import InputFileError
from geoortho.raster import open_ungeoreferenced
from geoortho_rpc.writers import write_rpc_crop

from conftest import need


def test_the_crop_sees_each_ground_point_at_its_pixel_less_the_offset(data_dir, tmp_path):
    src = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    out = write_rpc_crop(src, tmp_path / "crop.tif", 384, 320, 224, 256)
    with rasterio.open(src) as a, rasterio.open(out) as b:
        assert (b.width, b.height, b.count, b.dtypes) == (224, 256, a.count, a.dtypes)
        np.testing.assert_array_equal(b.read(), a.read(window=rasterio.windows.Window(384, 320, 224, 256)))
        assert b.rpcs.samp_off == a.rpcs.samp_off - 384 and b.rpcs.line_off == a.rpcs.line_off - 320
    whole, crop = geoortho.open_sensor(src), geoortho.open_sensor(out)
    rng = np.random.default_rng(2)
    col, row = rng.uniform(384, 608, 50), rng.uniform(320, 576, 50)
    lo, hi = whole.height_range_m()
    h = rng.uniform(lo, hi, 50)
    lon, lat = whole.image_to_ground(col, row, h)
    c, r = crop.ground_to_image(lon, lat, h)
    np.testing.assert_allclose(c, col - 384, atol=1e-6)
    np.testing.assert_allclose(r, row - 320, atol=1e-6)


def test_an_image_without_rpcs_is_refused_and_nothing_written(tmp_path):
    plain = tmp_path / "plain.tif"
    with open_ungeoreferenced(plain, "w", driver="GTiff", width=8, height=8, count=1, dtype="uint8") as ds:
        ds.write(np.zeros((1, 8, 8), np.uint8))
    with pytest.raises(InputFileError, match="no RPCs"):
        write_rpc_crop(plain, tmp_path / "crop.tif", 0, 0, 4, 4)
    assert not (tmp_path / "crop.tif").exists()
