"""Least-squares matching (geoortho/stereo/lsm.py) against synthetic truth: a textured image warped by a known affine
with sub-pixel shifts and noise."""

import numpy as np
import pytest
from scipy import ndimage

from geoortho.stereo.lsm import lsm_refine, robust_mean


def _texture(shape=(260, 260), seed=0):
    rng = np.random.default_rng(seed)
    return 1000.0 + 300.0 * ndimage.gaussian_filter(rng.normal(size=shape), 1.6) / 0.18


def _warp(img, A, t, noise, seed=1):
    """image 2 with I2(A x + t) = I1(x) (GDAL pixels), plus Gaussian noise: image 2 sampled back through the
    inverse map by a cubic spline."""
    Ai = np.linalg.inv(A)
    rows, cols = img.shape
    v, u = np.mgrid[0:rows, 0:cols] + 0.5
    x = Ai[0, 0] * (u - t[0]) + Ai[0, 1] * (v - t[1])
    y = Ai[1, 0] * (u - t[0]) + Ai[1, 1] * (v - t[1])
    out = ndimage.map_coordinates(img, [y - 0.5, x - 0.5], order=3, mode="reflect")
    return out + np.random.default_rng(seed).normal(0, noise, out.shape)


A = np.array([[1.03, 0.04], [-0.02, 0.98]])
T = np.array([3.37, -2.81])


@pytest.fixture(scope="module")
def pair():
    a = _texture()
    rng = np.random.default_rng(4)
    xy1 = rng.uniform(60, 200, (120, 2))
    return a, _warp(a, A, T, noise=5.0), xy1, xy1 @ A.T + T


def test_lsm_recovers_the_shift_to_hundredths_with_an_honest_precision(pair):
    a, b, xy1, truth = pair
    start = truth + np.random.default_rng(2).uniform(-0.6, 0.6, truth.shape)  # a pixel-level match to start from
    res = lsm_refine(a, b, xy1, start, jacobian=np.eye(2), half_size=10)
    assert res.ok.mean() > 0.95
    true2 = res.xy1 @ A.T + T  # the template centres (pixel centres) mapped by the truth
    err = (res.xy2 - true2)[res.ok]
    assert np.sqrt((err ** 2).mean()) < 0.02 and np.abs(err).max() < 0.06
    # the formal precision is the right size: the errors over the standard errors about 1 (noise is white here)
    z = err / np.sqrt(np.stack([res.cov2[res.ok, 0, 0], res.cov2[res.ok, 1, 1]], axis=1))
    assert 0.6 < z.std() < 1.6
    assert np.all(res.ncc[res.ok] > 0.95)


def test_lsm_along_the_epipolar_direction_keeps_the_rows(pair):
    """With the affine changed along image 2's epipolar direction only, a shift across it is still measured."""
    a, b, xy1, truth = pair
    res = lsm_refine(a, b, xy1, truth + [0.4, 0.3], jacobian=A, along=A[:, 0] / np.linalg.norm(A[:, 0]),
                     half_size=10)
    err = (res.xy2 - (res.xy1 @ A.T + T))[res.ok]
    assert res.ok.mean() > 0.95 and np.sqrt((err ** 2).mean()) < 0.02


def test_lsm_rejects_what_it_cannot_match(pair):
    a, b, xy1, truth = pair
    flat = np.full_like(b, 1000.0)
    assert not lsm_refine(a, flat, xy1[:10], truth[:10]).ok.any()  # no texture in image 2
    far = lsm_refine(a, b, xy1[:10], truth[:10] + [6.0, 0.0], half_size=10)  # started 6 px off
    assert not np.any(far.ok & (np.hypot(*(far.xy2 - (far.xy1 @ A.T + T)).T) > 0.1))
    edge = lsm_refine(a, b, np.array([[3.0, 3.0]]), np.array([[3.0 * 1.03 + T[0], 3.0]]), half_size=10)
    assert not edge.ok.any()  # the template does not fit in image 1
    empty = lsm_refine(a, b, np.zeros((0, 2)), np.zeros((0, 2)))
    assert empty.xy2.shape == (0, 2) and empty.ok.shape == (0,)


def test_robust_mean_weights_scales_and_rejects():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.02, 0.06, 400)
    v = 0.7 + rng.normal(0, 2.0 * s)  # the formal precisions are half the true spread
    v[:12] += 1.0  # outliers
    mean, se, inl, scale = robust_mean(v, s)
    assert not inl[:12].any() and inl[12:].mean() > 0.98
    assert 1.6 < scale < 2.4
    assert abs(mean - 0.7) < 4 * se and se < 0.01


def test_lsm_quadratic_along_the_lines_keeps_relief_out_of_the_rows():
    """Relief that is not a plane inside a template (a displacement along the epipolar direction x varying as
    1.5 sin(x / 9) cos(y / 11) px) leaks into the rows of an affine match through the texture's diagonal structure;
    a quadratic along the lines (``along_degree=2``) keeps it out: the rows' error 4 times smaller."""
    a = _texture()
    rows, cols = a.shape
    ty = -0.37

    def d(x, y):
        return 1.5 * np.sin(x / 9.0) * np.cos(y / 11.0)

    v, u = np.mgrid[0:rows, 0:cols] + 0.5
    y, x = v - ty, u.copy()
    for _ in range(30):  # image 2 at (u, v) shows image 1 at (x, v - ty) with x + d(x, y) = u
        x = u - d(x, y)
    b = ndimage.map_coordinates(a, [y - 0.5, x - 0.5], order=3, mode="reflect")
    b = b + np.random.default_rng(1).normal(0, 5.0, a.shape)
    c1 = np.floor(np.random.default_rng(4).uniform(60, 200, (150, 2))) + 0.5
    truth = np.column_stack([c1[:, 0] + d(*c1.T), c1[:, 1] + ty])
    e = 1e-4  # the local affine to start from: d's derivatives
    J = np.zeros((150, 2, 2))
    J[:, 0, 0] = 1 + (d(c1[:, 0] + e, c1[:, 1]) - d(c1[:, 0] - e, c1[:, 1])) / (2 * e)
    J[:, 0, 1] = (d(c1[:, 0], c1[:, 1] + e) - d(c1[:, 0], c1[:, 1] - e)) / (2 * e)
    J[:, 1, 1] = 1.0
    rms = {}
    for deg in (1, 2):
        res = lsm_refine(a, b, c1, truth + [0.3, 0.2], jacobian=J, along=np.array([1.0, 0.0]), half_size=10,
                         along_degree=deg)
        assert res.ok.mean() > 0.95
        rms[deg] = np.sqrt(np.mean((res.xy2 - truth)[res.ok, 1] ** 2))
    assert rms[2] < 0.015 and rms[1] > 3 * rms[2]
