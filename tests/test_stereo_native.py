"""The dense matcher's C loops (geoortho.stereo._sgm) against the numba kernels of geoortho.stereo.sgm (the
reference), and the NCC cost against a brute-force NCC."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import importlib

from geoortho.errors import ConfigError
from geoortho.stereo import sgm_native as nat
from geoortho.stereo.ncc import ncc_cost, ncc_cost_native
from geoortho.stereo.sgm import sgm

S = importlib.import_module("geoortho.stereo.sgm")  # the module (geoortho.stereo.sgm is also the function)

native = pytest.mark.skipif(not nat.BUILT, reason="geoortho.stereo._sgm is not built (no C compiler)")


def _texture(shape=(70, 90), seed=0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 1.2)


def _pair(seed=0, shape=(70, 90), shift=5.3):
    """A textured pair shifted by ``shift`` with a nearer square (shift + 4) and a few invalid pixels."""
    left = _texture(shape, seed)
    rows, cols = shape
    xx, yy = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    right = cv2.remap(left, xx + np.float32(shift), yy, cv2.INTER_CUBIC)
    right[20:45, 30:55] = left[20:45, 34 + int(shift):59 + int(shift)]
    vl, vr = np.ones(shape, bool), np.ones(shape, bool)
    vl[:, :4] = False  # a no-data margin and a hole
    vr[50:54, 60:63] = False
    return left, right, vl, vr


def _volume(seed=0, dmin=-2, nd=13):
    left, right, vl, vr = _pair(seed)
    okl, okr = S._window_ok(vl, 3), S._window_ok(vr, 3)
    a, b = np.where(vl, left, 0).astype(np.float32), np.where(vr, right, 0).astype(np.float32)
    return a, b, okl, okr, dmin, nd


@native
def test_census_and_cost_are_the_reference_bit_for_bit():
    a, b, okl, okr, dmin, nd = _volume()
    cl, cr = nat.census(a, okl), nat.census(b, okr)
    assert np.array_equal(cl, S._census(a, okl, 3)) and np.array_equal(cr, S._census(b, okr, 3))
    for d0, n in ((dmin, nd), (40, 30), (-80, 20), (0, 16)):  # ranges partly or wholly outside the image too
        cost = nat.census_cost(cl, okl, cr, okr, d0, n, 48)
        assert cost.shape[2] == nat.lanes(n) and cost.shape[2] % 16 == 0
        assert np.array_equal(cost[:, :, :n], S._cost_volume(cl, okl, cr, okr, d0, n, 48))


@native
@pytest.mark.parametrize("paths", [8, 5, 4])
@pytest.mark.parametrize("plain", [False, True])
def test_aggregation_is_the_reference_where_p2_is_whole(paths, plain):
    """With p2 <= p1 + 1 the edge-adaptive P2 is p1 + 1 everywhere, a whole number: the int16 paths then add up to
    exactly the reference's float32 sums, on every path set, with AVX2 or the portable step."""
    a, b, okl, okr, dmin, nd = _volume(seed=3)
    cost = nat.census_cost(nat.census(a, okl), okl, nat.census(b, okr), okr, dmin, nd, 48)
    ref = S._aggregate(cost[:, :, :nd].astype(np.uint16), a, S._PATHS[paths], 8.0, 9.0, 1)
    got = nat.aggregate(cost, a, nd, paths, 8.0, 9.0, plain=plain)
    assert np.array_equal(got[:, :, :nd], ref)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:  # the two scans on two threads, summed
        assert np.array_equal(nat.aggregate(cost, a, nd, paths, 8.0, 9.0, pool, plain)[:, :, :nd], ref)


@native
@pytest.mark.parametrize("subpixel", ["equiangular", "parabola"])
def test_winners_and_checks_are_the_reference(subpixel):
    a, b, okl, okr, dmin, nd = _volume(seed=4)
    cost = nat.census_cost(nat.census(a, okl), okl, nat.census(b, okr), okr, dmin, nd, 48)
    Sv = nat.aggregate(cost, a, nd, 8, 8.0, 9.0)
    disp, conf = nat.select(Sv, okl, okr, dmin, nd, 0.05, subpixel == "equiangular", 1.0)
    Sr = np.ascontiguousarray(Sv[:, :, :nd]).astype(np.float32)
    rd, rc = S._winners(Sr, okl, dmin, 0.05, subpixel == "equiangular")
    rd = S._lr_check(rd, S._right_winners(Sr, dmin), okr, 1.0)
    rc[~np.isfinite(rd)] = 0.0
    assert np.array_equal(np.isfinite(disp), np.isfinite(rd)) and np.isfinite(disp).mean() > 0.5
    assert np.allclose(disp, rd, atol=1e-5, equal_nan=True)
    assert np.allclose(conf, rc, atol=1e-5)


@native
@pytest.mark.parametrize("paths", [8, 5])
def test_native_disparities_match_the_reference(paths):
    """With the default penalties the C kernel rounds the edge-adaptive P2 to whole units: near-ties may flip, so
    the stated tolerance is: the same pixels kept (99.5 %), and 97 % of the disparities equal within 0.01 px, none
    more than half a pixel apart."""
    left, right, vl, vr = _pair(seed=5, shape=(120, 160))
    kw = dict(valid_left=vl, valid_right=vr, paths=paths)
    d_nat = sgm(left, right, (0, 16), kernel="native", **kw).disparity
    d_ref = sgm(left, right, (0, 16), kernel="reference", **kw).disparity
    fn, fr = np.isfinite(d_nat), np.isfinite(d_ref)
    assert (fn == fr).mean() > 0.995 and fr.mean() > 0.6
    diff = np.abs(d_nat - d_ref)[fn & fr]
    assert (diff <= 0.01).mean() > 0.97 and diff.max() < 0.5


def _ncc_brute(left, right, okl, okr, dmin, nd, half=3, cmax=48):
    rows, cols = left.shape
    out = np.full((rows, cols, nd), cmax, np.uint8)
    for y in range(half, rows - half):
        for x in range(half, cols - half):
            if not okl[y, x]:
                continue
            w = left[y - half:y + half + 1, x - half:x + half + 1].astype(np.float64).ravel()
            for k in range(nd):
                xr = x - (dmin + k)
                if not (0 <= xr < cols and okr[y, xr]):
                    continue
                v = right[y - half:y + half + 1, xr - half:xr + half + 1].astype(np.float64).ravel()
                wz, vz = w - w.mean(), v - v.mean()
                den = np.sqrt((wz @ wz) * (vz @ vz))
                r = wz @ vz / den if (wz @ wz) / w.size > 1e-6 and (vz @ vz) / v.size > 1e-6 else 0.0
                out[y, x, k] = np.rint(0.5 * cmax * (1.0 - r))
    return out


def test_ncc_cost_is_a_brute_force_ncc():
    left, right, vl, vr = _pair(seed=6, shape=(24, 40))
    right = 0.7 * right + 30.0  # NCC ignores a gain and an offset
    left[5:12, 5:12] = 100.0  # a flat window: correlation 0
    okl, okr = S._window_ok(vl, 3), S._window_ok(vr, 3)
    for dmin, nd in ((-3, 12), (30, 15)):
        want = _ncc_brute(left, right, okl, okr, dmin, nd)
        got = [ncc_cost(left, right, okl, okr, dmin, nd)]
        if nat.BUILT:
            got.append(ncc_cost_native(left, right, okl, okr, dmin, nd, n=2)[:, :, :nd])
        for g in got:
            assert np.abs(g.astype(int) - want).max() <= 1  # a rounding at .5 may go either way
            assert (g == want).mean() > 0.99


@pytest.mark.parametrize("kernel", ["reference", pytest.param("native", marks=native)])
def test_ncc_sgm_finds_a_known_shift_under_gain_and_offset(kernel):
    left = _texture((100, 140), seed=7)
    rows, cols = left.shape
    xx, yy = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    right = 1.3 * cv2.remap(left, xx + np.float32(4.25), yy, cv2.INTER_CUBIC) - 20.0
    d = sgm(left, right, (0, 9), cost="ncc", kernel=kernel).disparity[15:-15, 15:-15]
    assert np.isfinite(d).mean() > 0.97
    assert abs(np.nanmedian(d) - 4.25) < 0.1
    assert np.nanmean(np.abs(d - 4.25) > 1) < 0.01


def test_bad_options():
    left = _texture((30, 40))
    with pytest.raises(ConfigError, match="cost"):
        sgm(left, left, (0, 4), cost="sad")
    with pytest.raises(ConfigError, match="kernel"):
        sgm(left, left, (0, 4), kernel="gpu")
    with pytest.raises(ConfigError, match="paths"):
        sgm(left, left, (0, 4), paths=6)
    with pytest.raises(ConfigError, match="p1"):
        sgm(left, left, (0, 4), p1=10, p2=5)


def test_without_the_extension_the_reference_runs(monkeypatch):
    monkeypatch.setattr(nat, "AVAILABLE", False)
    left, right, vl, vr = _pair(seed=8)
    called = []
    real = S._aggregate
    monkeypatch.setattr(S, "_aggregate", lambda *a: called.append(1) or real(*a))
    d = sgm(left, right, (0, 12), valid_left=vl, valid_right=vr)
    assert called and np.isfinite(d.disparity).mean() > 0.5
    if not nat.BUILT:
        with pytest.raises(ConfigError, match="not built"):
            sgm(left, right, (0, 12), kernel="native")
