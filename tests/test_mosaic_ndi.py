"""The mosaic's SciPy-free filters and feature transform give ``scipy.ndimage``'s values to the bit
(geoortho.mosaic.filters, geoortho.mosaic.distance.nearest_indices), so dropping SciPy from the mosaic's imports
changes no pixel."""

import numpy as np
import pytest
from scipy import ndimage

from geoortho.mosaic import distance, filters

SHAPES = [(1, 1), (1, 7), (2, 3), (5, 4), (7, 1), (31, 17), (64, 90)]


def _arrays(dtype, seed=0):
    rng = np.random.default_rng(seed)
    for shape in SHAPES:
        yield rng.normal(100, 30, shape).astype(dtype)  # fractional values: the rounding order shows
        yield np.round(rng.normal(0, 3, shape)).astype(dtype)  # ties and exact zeros


@pytest.fixture(params=["native", "numpy"])
def path(request, monkeypatch):
    """Each filter through the C extension and through its numpy fallback."""
    if request.param == "numpy":
        monkeypatch.setattr(distance, "NATIVE", False)
    elif not distance.NATIVE:
        pytest.skip("geoortho.mosaic._ndi not built")
    return request.param


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("size", [2, 3, 4, 5, 9])
def test_uniform_filter_is_scipy_s(dtype, size, path):
    for a in _arrays(dtype):
        got, want = filters.uniform_filter(a, size), ndimage.uniform_filter(a, size)
        assert got.dtype == want.dtype and np.array_equal(got, want), (a.shape, size)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("axis", [0, 1])
def test_sobel_is_scipy_s(dtype, axis, path):
    for a in _arrays(dtype, seed=1):
        got, want = filters.sobel(a, axis), ndimage.sobel(a, axis=axis)
        assert got.dtype == want.dtype and np.array_equal(got, want), a.shape


@pytest.mark.parametrize("size", [1, 2, 3, 4, 7, 15])
def test_minimum_and_maximum_filters_are_scipy_s(size):
    for a in _arrays(np.float64, seed=2):
        assert np.array_equal(filters.minimum_filter(a, size), ndimage.minimum_filter(a, size=size)), a.shape
        assert np.array_equal(filters.maximum_filter(a, size), ndimage.maximum_filter(a, size=size)), a.shape


@pytest.mark.parametrize("iterations", [1, 2, 3])
def test_binary_erosion_is_scipy_s(iterations):
    rng = np.random.default_rng(3)
    for shape in SHAPES:
        for p in (0.5, 0.9, 1.0):
            m = rng.random(shape) < p
            want = ndimage.binary_erosion(m, iterations=iterations, border_value=0)
            got = filters.binary_erosion(m, iterations)
            assert got.dtype == bool and np.array_equal(got, want), (shape, p)


def test_uniform_filter_of_other_shapes_takes_the_numpy_path():
    a = np.random.default_rng(5).normal(size=(3, 9, 8)).astype(np.float32)
    assert np.array_equal(filters.uniform_filter(a, 3), ndimage.uniform_filter(a, 3))
    b = np.asfortranarray(a[0])
    assert np.array_equal(filters.uniform_filter(b, 4), ndimage.uniform_filter(b, 4))


def test_label_boxes_are_find_objects():
    from geoortho.mosaic.quality import _boxes

    rng = np.random.default_rng(6)
    lab = rng.integers(-1, 6, (40, 30))
    lab[lab == 3] = -1  # a label absent
    objects = ndimage.find_objects(lab + 1)
    want = {i: objects[i] for i in range(len(objects)) if objects[i] is not None}  # objects[i]: lab == i
    assert _boxes(lab) == want and _boxes(np.full((4, 4), -1)) == {}


def test_nearest_indices_are_scipy_s_among_equidistant_pixels():
    """Random masks, sparse and dense, and masks with few False pixels (many equidistant candidates): SciPy's indices."""
    rng = np.random.default_rng(4)
    for trial in range(300):
        shape = tuple(int(n) for n in rng.integers(1, 50, 2))
        m = rng.random(shape) < rng.choice([0.05, 0.5, 0.95, 0.999])
        if trial % 3 == 0:  # a few isolated False pixels: wide ties
            m = np.ones(shape, bool)
            m[rng.integers(0, shape[0], 3), rng.integers(0, shape[1], 3)] = False
        m.flat[rng.integers(0, m.size)] = False
        want = ndimage.distance_transform_edt(m, return_distances=False, return_indices=True)
        got = distance.nearest_indices(m)
        assert got.dtype == np.int32 and np.array_equal(got, want), shape


def test_nearest_indices_without_the_extension_is_scipy_itself(monkeypatch):
    m = np.ones((9, 11), bool)
    m[2, 3] = m[7, 8] = False
    native = distance.nearest_indices(m)
    monkeypatch.setattr(distance, "NATIVE", False)
    assert np.array_equal(distance.nearest_indices(m), native)
    with pytest.raises(ValueError, match="2-D"):
        distance.nearest_indices(np.ones(4, bool))


def test_the_extension_is_built_where_a_compiler_is():
    import shutil
    import sysconfig

    if shutil.which(sysconfig.get_config_var("CC").split()[0] if sysconfig.get_config_var("CC") else "cc") is None:
        pytest.skip("no C compiler: the SciPy fallback runs")
    assert distance._ndi is not None, "geoortho.mosaic._ndi was not built (pip install -e . compiles it)"


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_zero_invalid_is_numpy_s_boolean_assignment(dtype, path, monkeypatch):
    from geoortho.mosaic.arrays import zero_invalid

    rng = np.random.default_rng(2)
    if path == "numpy":
        monkeypatch.setenv("GEOORTHO_NATIVE", "0")
    for shape in [(1, 1), (4, 7), (1, 31, 17), (3, 64, 90), (2, 2, 5, 6)]:
        a = rng.normal(0, 3, shape).astype(dtype)
        a[rng.random(shape) < 0.05] = np.nan
        a[rng.random(shape) < 0.05] = -0.0
        valid = rng.random(shape[-2:]) < 0.6
        want = a.copy()
        want[(Ellipsis, ~valid)] = 0
        zero_invalid(a, valid)
        assert np.array_equal(a.view(np.uint8), want.view(np.uint8)), shape
    strided = rng.normal(0, 1, (3, 20, 30)).astype(dtype)[:, ::2]  # not C-ordered: numpy's own assignment
    valid = rng.random((10, 30)) < 0.5
    want = strided.copy()
    want[:, ~valid] = 0
    zero_invalid(strided, valid)
    assert np.array_equal(strided, want)


def test_labels_in_is_np_unique_s_non_negative_labels(path, monkeypatch):
    """blend.labels_in through the extension's one pass (labels_present) and through numpy: np.unique's answer."""
    from geoortho.mosaic import arrays
    from geoortho.mosaic.arrays import labels_in

    if path == "numpy":
        monkeypatch.setenv("GEOORTHO_NATIVE", "0")
    rng = np.random.default_rng(3)
    coherent = np.full((300, 400), -1, np.int32)
    coherent[50:200, :150], coherent[200:, 100:] = 4, 1
    cases = [np.full((5, 5), -1, np.int32), np.zeros((1, 1), np.int32), coherent,
             rng.integers(-1, 7, (120, 130)).astype(np.int32),
             rng.integers(-1, 70_000, (60, 50)).astype(np.int32),  # beyond the first 1024 labels: the table grows
             rng.integers(-1, 3, (40, 90)).astype(np.int32)[:, ::3],  # not C-ordered
             rng.integers(-1, 9, (30, 30)).astype(np.int64),  # another type: numpy's count
             np.array([[3, -2, 5]], np.int32)]  # below -1: np.unique
    for labels in cases:
        assert labels_in(labels) == [int(i) for i in np.unique(labels) if i >= 0]
    if path == "native":
        assert arrays.labels_present(coherent) == [1, 4]
        assert arrays.labels_present(np.array([-2, 1], np.int32)) is None
