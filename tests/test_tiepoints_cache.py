"""The feature cache's key (geoortho.tiepoints.cache.image_key): what shares an entry and what misses.

The key is the pixels as read, the detector options and the detector's versions: two files with the same pixels
share an entry (detection sees only the pixels and the options); a changed pixel, nodata mask, option, format
version, geoortho version or OpenCV version is a miss."""

import cv2
import numpy as np
import pytest

import geoortho
from geoortho.raster import open_ungeoreferenced
from geoortho.tiepoints import FeatureCache, detect, image_key, read_image, to_uint8
from geoortho.tiepoints import cache as cache_module


def _pixels(seed=1, shape=(120, 160)):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1.5)
    return np.round((img - img.min()) / np.ptp(img) * 255).astype(np.uint8)


def _write(path, pixels, **profile):
    with open_ungeoreferenced(path, "w", driver="GTiff", width=pixels.shape[1], height=pixels.shape[0], count=1,
                              dtype="uint8", **profile) as ds:
        ds.write(pixels, 1)
    return path


KEY = dict(method="sift", max_features=500)


def test_files_with_the_same_pixels_share_one_entry(tmp_path):
    px = _pixels()
    a = read_image(_write(tmp_path / "a.tif", px))
    b = read_image(_write(tmp_path / "copy-of-a.tif", px, compress="deflate", tiled=True, blockxsize=64,
                          blockysize=64))
    other = read_image(_write(tmp_path / "other.tif", _pixels(seed=2)))
    assert image_key(a, **KEY) == image_key(b, **KEY) != image_key(other, **KEY)
    cache = FeatureCache(tmp_path / "features")
    feats = detect(to_uint8(a, valid=np.isfinite(a)), **KEY)
    assert len(feats) > 50
    cache.save(image_key(a, **KEY), feats)
    got = cache.load(image_key(b, **KEY))                       # the copy reads the first file's entry
    assert got is not None and cache.hits == 1
    np.testing.assert_array_equal(got.xy, feats.xy)
    np.testing.assert_array_equal(got.descriptors, feats.descriptors)
    assert cache.load(image_key(other, **KEY)) is None and cache.misses == 1
    assert len(list((tmp_path / "features").glob("*.npz"))) == 1


def test_changed_pixels_mask_or_dtype_is_another_key():
    px = _pixels().astype(np.float64)
    base = image_key(px, **KEY)
    one = px.copy()
    one[60, 80] += 1.0
    masked = px.copy()
    masked[0, 0] = np.nan                                     # a pixel that became nodata
    keys = {base, image_key(one, **KEY), image_key(masked, **KEY), image_key(px.astype(np.float32), **KEY),
            image_key(px[:, :-1], **KEY)}
    assert len(keys) == 5
    assert image_key(px.copy(), **KEY) == base                # the same pixels in another array: the same key


@pytest.mark.parametrize("change", ["method", "max_features", "format", "geoortho", "opencv"])
def test_a_changed_option_or_version_misses(change, tmp_path, monkeypatch):
    px = _pixels().astype(np.float64)
    cache = FeatureCache(tmp_path)
    before = image_key(px, **KEY)
    cache.save(before, detect(to_uint8(px), **KEY))
    opts = dict(KEY)
    if change == "method":
        opts["method"] = "orb"
    elif change == "max_features":
        opts["max_features"] = 499
    elif change == "format":
        monkeypatch.setattr(cache_module, "FORMAT_VERSION", cache_module.FORMAT_VERSION + 1)
    elif change == "geoortho":
        monkeypatch.setattr(geoortho, "__version__", geoortho.__version__ + ".post1")
    else:
        monkeypatch.setattr(cv2, "__version__", cv2.__version__ + "-other")
    after = image_key(px, **opts)
    assert after != before and cache.load(after) is None     # a miss: detected again
    monkeypatch.undo()
    assert image_key(px, **KEY) == before and cache.load(before) is not None
