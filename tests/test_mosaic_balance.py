"""The balance's grouped (vectorized) robust fit against the straightforward one it replaced: one ``np.median`` per
pair (three per pair and band), one 4 x 4 block per pair. The answers must be the same to the bit."""

import numpy as np
import pytest

from geoortho.mosaic import balance


def _reference_solve(samples, images, bands, prior=1e-6, reject_sigma=3.0):
    """The per-pair loops: each pair's MAD rejection with ``np.median``, each pair's normal equations on its own."""
    gain, offset = np.ones((images, bands)), np.zeros((images, bands))
    for band in range(bands):
        pairs = {k: (v[0][band].astype(np.float64), v[1][band].astype(np.float64)) for k, v in samples.items()}
        scale = np.median(np.abs(np.concatenate([np.r_[a[::7], b[::7]] for a, b in pairs.values()]))) or 1.0
        pairs = {k: (a / scale, b / scale) for k, (a, b) in pairs.items()}
        sol = _reference_band(pairs, images, prior)
        kept = {}
        for (i, j), (a, b) in pairs.items():
            r = sol[2 * i] * a + sol[2 * i + 1] - sol[2 * j] * b - sol[2 * j + 1]
            mad = 1.4826 * np.median(np.abs(r - np.median(r))) or np.inf
            ok = np.abs(r - np.median(r)) <= reject_sigma * mad
            if ok.sum() >= 16:
                kept[(i, j)] = (a[ok], b[ok])
        sol = _reference_band(kept, images, prior)
        g, o = sol[0::2], sol[1::2] * scale
        s_, t_ = np.mean(1.0 / g), -np.mean(o / g)
        gain[:, band], offset[:, band] = s_ * g, s_ * o + t_
    return gain, offset


def _reference_band(pairs, images, prior):
    n = 2 * images
    K = np.zeros((n + 2, n + 2))
    for (i, j), (a, b) in pairs.items():
        idx = np.array([2 * i, 2 * i + 1, 2 * j, 2 * j + 1])
        sa, sb, sab = a.sum(), b.sum(), (a * b).sum()
        M = np.array([[(a * a).sum(), sa, -sab, -sa], [sa, a.size, -sb, -a.size],
                      [-sab, -sb, (b * b).sum(), sb], [-sa, -a.size, sb, b.size]]) * (1.0 / a.size)
        np.add.at(K, (np.repeat(idx, 4), np.tile(idx, 4)), M.ravel())
    K[np.arange(n), np.arange(n)] += prior
    g = np.full(images, 1.0 / images)
    K[n, 0:n:2] += g
    K[0:n:2, n] += g
    K[n + 1, 1:n:2] += g
    K[1:n:2, n + 1] += g
    f = np.zeros(n + 2)
    f[0:n:2] = prior
    f[n] = 1.0
    return np.linalg.solve(K, f)[:n]


def _block_samples(images=9, bands=2, seed=0):
    """Overlap samples of a 3 x 3 block: pairs of many sizes (odd and even, some too small once outliers go), cars
    and clouds in some, one pair of constant residual (MAD 0) and one that loses all but a few samples."""
    rng = np.random.default_rng(seed)
    G = 1 + rng.uniform(-0.2, 0.2, (images, bands))
    O = rng.uniform(-10, 10, (images, bands))
    out = {}
    for i in range(images):
        for j in range(i + 1, images):
            if abs(i // 3 - j // 3) > 1 or abs(i % 3 - j % 3) > 1:
                continue
            n = int(rng.integers(17, 400))
            t = rng.uniform(20, 200, n)
            xa = G[i][:, None] * t + O[i][:, None] + rng.normal(0, 0.5, (bands, n))
            xb = G[j][:, None] * t + O[j][:, None] + rng.normal(0, 0.5, (bands, n))
            if (i + j) % 3 == 0:
                xb[:, : n // 5] += 60  # a car, a cloud
            out[(i, j)] = (xa.astype(np.float32), xb.astype(np.float32))
    # MAD 0: one repeated value on each side, so the pair's residual is constant (nothing rejected)
    out[(0, 8)] = (np.full((bands, 40), 50, np.float32), np.full((bands, 40), 55, np.float32))
    # 20 samples, 6 of them a car: 14 survive, fewer than 16, and the pair is dropped
    t = rng.uniform(20, 200, 20)
    xa = G[2][:, None] * t + O[2][:, None]
    xb = G[6][:, None] * t + O[6][:, None] + rng.normal(0, 0.5, (bands, 20))
    xb[:, :6] += 250
    out[(2, 6)] = (xa.astype(np.float32), xb.astype(np.float32))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dense", [True, False])
def test_grouped_solve_equals_the_per_pair_loops_to_the_bit(seed, dense, monkeypatch):
    samples = _block_samples(seed=seed)
    if not dense:
        monkeypatch.setattr(balance, "MAX_DENSE_UNKNOWNS", 0)  # the sparse solve
    got = balance.solve(samples, 9, 2)
    gain, offset = _reference_solve(samples, 9, 2)
    if dense:
        assert np.array_equal(got.gain, gain) and np.array_equal(got.offset, offset)
    else:  # the same equations, solved sparse
        np.testing.assert_allclose(got.gain, gain, rtol=1e-12)
        np.testing.assert_allclose(got.offset, offset, rtol=0, atol=1e-9)


def test_rejection_drops_the_outliers_and_pairs_left_with_fewer_than_16():
    rng = np.random.default_rng(4)
    sizes = [41, 20, 30]
    a = rng.uniform(0.2, 2.0, sum(sizes))
    b = a + rng.normal(0, 0.01, a.size)
    b[:8] += 1.0  # pair 0: a car in 8 of 41 samples
    b[41:47] += 1.0  # pair 1: 6 of 20, leaving 14
    # pair 2: noise only
    pairs = balance._Pairs(a, b, sizes, [0, 0, 1], [1, 2, 2])
    sol = np.tile([1.0, 0.0], 3)  # identity gains: the residuals are a - b
    ok = balance._inliers(pairs, sol, 3.0)
    assert not ok[:8].any() and ok[8:41].all()
    assert not ok[41:47].any() and ok[47:61].all()
    kept = pairs.kept(ok)
    assert ok[61:].sum() >= 28
    assert kept.sizes.tolist() == [33, int(ok[61:].sum())] and kept.j.tolist() == [1, 2]  # pair 1 dropped
    # a constant residual: MAD 0, nothing rejected
    same = balance._Pairs(a[:20], a[:20] - 0.5, [20], [0], [1])
    assert balance._inliers(same, sol, 3.0).all()


def test_group_medians_are_numpys_medians():
    rng = np.random.default_rng(5)
    sizes = rng.integers(1, 60, 300)
    sizes[:3] = [1, 2, 3]
    values = np.round(rng.normal(0, 3, int(sizes.sum())), 1)  # many ties
    values[int(sizes[:10].sum()) + 2] = np.nan  # group 10 holds a NaN
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    with np.errstate(invalid="ignore"):
        want = np.array([np.median(values[s:s + n]) for s, n in zip(starts, sizes)])
    got = balance.group_medians(values, sizes)
    assert np.isnan(got[10]) and np.isnan(want[10])
    assert np.array_equal(got, want, equal_nan=True)
