"""The engine's C loop (geoortho.ortho.native) against the numpy path it replaces, which stays the reference.

Same scene as test_ortho_synthetic.py (a tilted pinhole over a DSM with sharp-walled buildings and a hole): every
kernel, every supported type, source masks, DEM holes, image edges, lattice and exact paths. The C loop works in
double where the numpy path uses float32, so positions agree to ~1e-5 px and integer values to 1 DN (rounding of
values that land within float32's error of .5).
"""

from __future__ import annotations

import os
import shutil
import sysconfig

import numpy as np
import pytest

from geoortho.ortho import ArrayReader, native, orthorectify_array

from test_ortho_synthetic import coordinate_image, exact_reference, interior, texture
from test_ortho_synthetic import dem, dsm_path, grid, model  # noqa: F401


def test_the_extension_is_built_where_a_compiler_exists():
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if not (shutil.which(cc) or shutil.which("gcc") or shutil.which("cc")):
        pytest.skip("no C compiler: the engine runs its numpy path")
    if not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")):
        pytest.skip("no Python headers (python3-dev): the engine runs its numpy path")
    assert native.BUILT, "geoortho.ortho._native did not build (pip install -e . prints the compiler's error)"


needs_native = pytest.mark.skipif(not native.AVAILABLE, reason="the C extension is not built (or GEOORTHO_NATIVE=0)")


def run(monkeypatch, use_native, *args, **kw):
    monkeypatch.setattr(native, "AVAILABLE", use_native)
    return orthorectify_array(*args, **kw)


@needs_native
@pytest.mark.parametrize("max_error_px", [0.01, 0.0])
def test_positions_agree_with_the_numpy_path(monkeypatch, model, dem, grid, max_error_px):
    img = coordinate_image(model)
    c = run(monkeypatch, True, model, img, dem, grid, resampling="bilinear", max_error_px=max_error_px, tile_size=128)
    p = run(monkeypatch, False, model, img, dem, grid, resampling="bilinear", max_error_px=max_error_px,
            tile_size=128)
    assert c.report.tiles == p.report.tiles
    # the same pixels are valid, except where a position lies within float32's error of the image's edge
    assert (c.valid != p.valid).sum() <= 2, (c.valid != p.valid).sum()
    both = c.valid & p.valid
    assert both.sum() > 0.5 * both.size
    d = np.hypot(*(c.data - p.data)[:, both])
    assert d.max() < 1e-4, d.max()
    # and both are right: against the exact model at the pixel centres and DSM heights
    col, row, hvalid = exact_reference(model, dem, grid)
    ok = both & hvalid & interior(col, row, model)  # at the border the bilinear kernel lacks taps
    err = np.hypot(c.data[0][ok] - col[ok], c.data[1][ok] - row[ok])
    assert err.max() <= max(max_error_px, 1e-3)


@needs_native
@pytest.mark.parametrize("kernel", ["nearest", "bilinear", "cubic", "lanczos"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
def test_values_agree_with_the_numpy_path(monkeypatch, model, dem, grid, kernel, dtype):
    img = texture(model, dtype)
    img = np.concatenate([img, img[:, ::-1, :]])  # two bands, different content
    kw = dict(resampling=kernel, tile_size=128)
    c = run(monkeypatch, True, model, img, dem, grid, **kw)
    p = run(monkeypatch, False, model, img, dem, grid, **kw)
    assert c.data.dtype == p.data.dtype == np.dtype(dtype)
    assert (c.valid != p.valid).sum() <= 2
    both = c.valid & p.valid
    d = np.abs(c.data.astype(np.float64) - p.data.astype(np.float64))[:, both]
    if dtype == "float32":
        assert d.max() <= 1e-4 * np.abs(p.data[:, both]).max()
    else:
        # 1 DN where float32 position/weight rounding (numpy path) moves a value across .5: 16-bit textures here
        # change by thousands of DN per pixel, so 1e-5 px of position is a few hundredths of a DN
        assert d.max() <= 1
        assert (d > 0).mean() < (1e-3 if dtype == "uint8" else 1e-2)
    outside = c.data[:, ~c.valid]
    assert np.all(np.isnan(outside)) if np.isnan(c.nodata) else np.all(outside == c.nodata)


@needs_native
@pytest.mark.parametrize("kernel", ["nearest", "bilinear", "cubic"])
def test_source_masks_agree_with_the_numpy_path(monkeypatch, model, dem, grid, kernel):
    img = texture(model, np.uint16)
    img[0, 100:160, 200:300] = 0  # nodata
    img[0, 250:252, :] = 0
    reader = ArrayReader(img, nodata=0)
    c = run(monkeypatch, True, model, reader, dem, grid, resampling=kernel, tile_size=128)
    p = run(monkeypatch, False, model, reader, dem, grid, resampling=kernel, tile_size=128)
    assert (~c.valid).sum() > (~run(monkeypatch, True, model, texture(model, np.uint16), dem, grid,
                                    resampling=kernel, tile_size=128).valid).sum()
    assert (c.valid != p.valid).sum() <= 2
    both = c.valid & p.valid
    d = np.abs(c.data.astype(np.int64) - p.data.astype(np.int64))[:, both]
    assert d.max() <= 1


@needs_native
def test_the_environment_switch(monkeypatch):
    import importlib

    monkeypatch.setenv("GEOORTHO_NATIVE", "0")
    try:
        assert importlib.reload(native).AVAILABLE is False
    finally:
        monkeypatch.delenv("GEOORTHO_NATIVE")
        importlib.reload(native)
    assert native.AVAILABLE


@needs_native
def test_the_dem_row_pass_agrees_with_the_numpy_path(monkeypatch, model, dem, grid):
    from geoortho.ortho.heights import height_sampler

    sampler = height_sampler(dem, grid, model.ellipsoid)
    for tile in (grid, grid.window(40, 60, 200, 300), grid.window(0, 0, 64, 64)):
        h, href, v, stats = sampler.relative_stats(tile)
        monkeypatch.setattr(native, "AVAILABLE", False)
        hn, hrefn, vn, statsn = sampler.relative_stats(tile)
        monkeypatch.setattr(native, "AVAILABLE", True)
        assert statsn is None and href == hrefn
        assert np.array_equal(v, vn)
        assert np.allclose(h[v], hn[v], rtol=0, atol=1e-5) and np.all(h[~v] == 0)
        n_valid, i_lo, i_hi = stats
        assert n_valid == v.sum() > 0
        assert h.flat[i_lo] == h[v].min() and h.flat[i_hi] == h[v].max() and v.flat[i_lo] and v.flat[i_hi]
