"""geoortho.accuracy.coregistration and ``geoortho accuracy coreg`` on synthetic orthos with a known shift.

Ortho B is ortho A's texture shifted exactly (Fourier shift of a periodic, band-limited texture), so the true shift is
known to machine precision at every pixel: B(x + d) = A(x).
"""

import json

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from geoortho.accuracy.coregistration import REASONS, coregistration
from geoortho.cli import main
from geoortho.errors import ConfigError


def texture(n=384, blur_px=1.5, seed=0):
    """A periodic random texture, Gaussian-blurred to ``blur_px`` (about the sharpness of a 0.5 m Pleiades ortho)."""
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(n, n)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
    return np.real(np.fft.ifft2(f * np.exp(-2 * (np.pi * k * blur_px) ** 2))) * 400 + 1000


def shifted(img, dx, dy):
    """``img`` with its content displaced by (+dx, +dy) pixels (x = columns): out(x + d) = img(x)."""
    ky = np.fft.fftfreq(img.shape[0])[:, None]
    kx = np.fft.fftfreq(img.shape[1])[None, :]
    return np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2j * np.pi * (kx * dx + ky * dy))))


@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(1)
    a0 = texture()
    d = (0.31, -0.22)
    a = a0 + rng.normal(0, 2.0, a0.shape)
    b = shifted(a0, *d) + rng.normal(0, 2.0, a0.shape)
    return a, b, d


def test_a_known_shift_is_recovered_in_every_window(pair):
    a, b, d = pair
    rep = coregistration(a, b, 64)
    assert rep.kept.all() and rep.reason.size == 121  # 11 x 11 half-overlapping windows
    err = np.hypot(rep.dx - d[0], rep.dy - d[1])
    print(f"\nknown shift {d}: max error {err.max():.4f} px, mean ({rep.dx.mean() - d[0]:+.4f}, "
          f"{rep.dy.mean() - d[1]:+.4f}) px, median sigma {np.median(rep.sigma_px):.4f} px")
    assert err.max() < 0.02
    assert abs(rep.dx.mean() - d[0]) < 0.005 and abs(rep.dy.mean() - d[1]) < 0.005
    s = rep.stats()
    assert s["n"] == 121 and s["median_px"] == pytest.approx(np.hypot(*d), abs=0.01)
    assert s["median_px"] <= s["p90_px"] <= s["p99_px"] <= s["max_px"]
    # the stated precision is honest: the errors' spread is of the order of the standard errors
    assert 0.3 < np.std(rep.dx - d[0]) / np.median(rep.sigma_px) < 3


def test_the_precision_is_honest_when_the_noise_is_correlated():
    """Noise correlated between neighbouring pixels (as after resampling) has fewer independent samples; the
    standard errors are inflated for it, so they still describe the scatter of the errors."""
    import cv2

    rng = np.random.default_rng(11)
    a0 = texture(448, seed=12)
    d = (0.4, 0.15)

    def noise():
        return cv2.GaussianBlur(rng.normal(0, 30.0, a0.shape), (0, 0), 1.0)

    rep = coregistration(a0 + noise(), shifted(a0, *d) + noise(), 64, step=64, max_sigma_px=np.inf)
    assert rep.kept.all()
    scatter = np.std(np.r_[rep.dx - d[0], rep.dy - d[1]])
    per_axis = np.median(rep.sigma_px) / np.sqrt(1.3)  # sigma_px is the major semi-axis, a little above per axis
    print(f"\ncorrelated noise: error scatter {scatter:.4f} px, stated per-axis sigma about {per_axis:.4f} px")
    assert 0.6 < scatter / per_axis < 1.6


def test_phase_correlation_alone_is_biased_and_the_least_squares_step_removes_it(pair):
    a, b, d = pair
    rep = coregistration(a, b, 64)
    # cv2.phaseCorrelate's sub-pixel peak leans towards whole pixels; it only starts the least-squares matching
    assert abs(np.mean(rep.pc_dx) - d[0]) > 3 * abs(np.mean(rep.dx) - d[0])


def test_several_pixels_and_the_sign_convention():
    a0 = texture(256, seed=3)
    b = shifted(a0, 2.4, 1.7)
    rep = coregistration(a0, b, 64)
    assert rep.kept.all()
    np.testing.assert_allclose(rep.dx, 2.4, atol=0.02)
    np.testing.assert_allclose(rep.dy, 1.7, atol=0.02)
    back = coregistration(b, a0, 64)  # swapping A and B flips the sign
    np.testing.assert_allclose(back.dx, -2.4, atol=0.02)


def test_masks_are_honoured(pair):
    a, b, d = pair
    rng = np.random.default_rng(7)
    holes = rng.random(a.shape) < 0.11  # scattered one-pixel holes, as in a DSM rasterised from a point cloud
    holes[40:120, 200:300] = True  # and a large one
    va = vb = ~holes
    junk_a, junk_b = np.where(holes, 0.0, a), np.where(holes, 60000.0, b)  # nodata values that must not count
    rep = coregistration(junk_a, junk_b, 64, valid_a=va, valid_b=vb)
    k = rep.kept
    assert set(rep.reason[~k]) == {"mask"}
    assert k.sum() >= 100
    err = np.hypot(rep.dx[k] - d[0], rep.dy[k] - d[1])
    assert err.max() < 0.02
    assert (rep.used[k] < 0.9).all()  # the holes (and B's samples next to them) were left out
    # NaN and numpy masked arrays are masks too
    nan_b = np.where(holes, np.nan, b)
    rep2 = coregistration(np.ma.masked_array(a, holes), nan_b, 64)
    np.testing.assert_allclose(rep2.dx[k], rep.dx[k], atol=1e-9)
    # without the masks, the nodata values wreck the measurement
    bad = coregistration(junk_a, junk_b, 64)
    assert not (bad.kept & (np.hypot(bad.dx - d[0], bad.dy - d[1]) < 0.02)).sum() > 0.5 * k.sum()


def test_unreliable_windows_are_screened_with_their_reason():
    a0 = texture(320, seed=4)
    rng = np.random.default_rng(5)
    a = a0 + rng.normal(0, 2.0, a0.shape)
    b = shifted(a0, 0.2, 0.1) + rng.normal(0, 2.0, a0.shape)
    b[0:96, 0:96] = texture(320, seed=9)[0:96, 0:96]  # B shows something else there (an occlusion, a change)
    a[224:, 224:] = 1000.0 + rng.normal(0, 2.0, (96, 96))  # no texture, only noise
    b[224:, 224:] = 1000.0 + rng.normal(0, 2.0, (96, 96))
    va = np.ones(a.shape, bool)
    va[:96, 224:] = False
    rep = coregistration(a, b, 64, valid_a=va)

    def at(col, row):
        return rep.reason[np.flatnonzero((rep.col == col) & (rep.row == row))[0]]

    assert at(32, 32) in ("ncc", "diverged")
    assert at(288, 288) in ("precision", "ncc", "diverged")
    assert at(288, 32) == "mask"
    assert at(160, 160) == ""
    k = rep.kept
    err = np.hypot(rep.dx - 0.2, rep.dy - 0.1)
    clear = (rep.col - 32 >= 96) & (rep.col + 32 <= 224) | (rep.row - 32 >= 96) & (rep.row + 32 <= 224)
    assert err[k & clear].max() < 0.02
    assert err[k].max() < 0.05  # windows partly over the changed or flat patches, kept: mildly affected
    assert sum(rep.screened.values()) == (~k).sum() and set(rep.screened) == set(REASONS)
    assert "screened:" in rep.summary()
    d = rep.as_dict()
    json.dumps(d, allow_nan=False)
    assert d["windows_tried"] == rep.reason.size and len(d["windows"]) == rep.reason.size


@pytest.mark.parametrize("kwargs, field", [
    (dict(window=8), "window"),
    (dict(window=1000), "window"),
    (dict(min_ncc=1.5), "min_ncc"),
    (dict(max_sigma_px=0), "max_sigma_px"),
    (dict(step=0), "step"),
])
def test_bad_settings(kwargs, field):
    a = texture(128)
    with pytest.raises(ConfigError) as exc:
        coregistration(a, a, **kwargs)
    assert exc.value.field == field


def test_different_shapes_are_refused():
    a = texture(128)
    with pytest.raises(ConfigError, match="not the same grid"):
        coregistration(a, a[:100])


# ---------------------------------------------------------------- CLI


def _write(path, data, *, transform=None, crs="EPSG:32740", nodata=0):
    transform = transform or from_origin(359746.0, 7651923.0, 0.5, 0.5)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype="uint16", crs=crs, transform=transform, nodata=nodata) as ds:
        ds.write(np.clip(np.rint(data), 1, 65535).astype(np.uint16) * (data > 0), 1)
    return path


def _run(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(["accuracy", "coreg", *map(str, args)])
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_cli_measures_and_writes_json(tmp_path, capsys, pair):
    a, b, d = pair
    b = b.copy()
    b[:30, :] = 0  # nodata: masked through the file's nodata
    fa, fb = _write(tmp_path / "a.tif", a), _write(tmp_path / "b.tif", b)
    js = tmp_path / "coreg.json"
    code, out, err = _run(capsys, fa, fb, "--json", js, "--max-shift-px", 0.5)
    assert code == 0, err
    assert "windows of 64 px kept" in out and "PASS" in out and "in metres" in out
    rep = json.loads(js.read_text())
    assert rep["screened"]["mask"] == 11  # the first row of windows overlaps the nodata rows
    assert rep["stats"]["median_px"] == pytest.approx(np.hypot(*d), abs=0.02)  # uint16 rounding
    assert rep["stats_m"]["median_m"] == pytest.approx(0.5 * rep["stats"]["median_px"])
    assert rep["passed"] is True and rep["pixel_size_m"] == 0.5
    assert len(rep["windows"]) == rep["windows_tried"]


def test_cli_criterion_failed_exits_1(tmp_path, capsys, pair):
    a, b, _ = pair
    fa, fb = _write(tmp_path / "a.tif", a), _write(tmp_path / "b.tif", b)
    code, out, _ = _run(capsys, fa, fb, "--max-shift-px", 0.2, "--window", 96)
    assert code == 1 and "FAIL" in out and "windows of 96 px" in out


@pytest.mark.parametrize("case, words", [
    ("transform", "b.tif: grid: grid (shape"),
    ("shape", "b.tif: grid: grid (shape"),
    ("crs", "b.tif: crs: CRS differs"),
    ("window", "a.tif: window: window 1000 px is larger"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, pair, case, words):
    a, b, _ = pair
    fa = _write(tmp_path / "a.tif", a)
    args = []
    if case == "transform":
        fb = _write(tmp_path / "b.tif", b, transform=from_origin(359746.5, 7651923.0, 0.5, 0.5))
    elif case == "shape":
        fb = _write(tmp_path / "b.tif", b[:-1])
    elif case == "crs":
        fb = _write(tmp_path / "b.tif", b, crs="EPSG:32640")
    else:
        fb = _write(tmp_path / "b.tif", b)
        args = ["--window", 1000]
    js = tmp_path / "coreg.json"
    code, out, err = _run(capsys, fa, fb, "--json", js, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err
    assert words in lines[0]
    assert not js.exists() and [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_the_checkpoint_mode_still_needs_its_options(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["accuracy", "--gsd", "0.05"])
    assert exc.value.code == 2 and "Missing option '--checkpoints'" in capsys.readouterr().err
