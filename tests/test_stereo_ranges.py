"""Disparity ranges per block (``geoortho.stereo.ranges``): coarse to fine from a coarser level of the pair
(``pyramid_disparity_blocks``), and ``match``, which runs the whole range, the DEM's blocks or the pyramid's."""

import numpy as np
import pytest

from geoortho.errors import ConfigError
from geoortho.stereo.ranges import match, pyramid_disparity_blocks


def _two_shifts(rows=128, half=256, seed=4):
    """A pair whose left half has disparity +10 and right half -30 (``x_right = x_left - d``), on a texture smooth
    enough to survive the reduction (blurred noise)."""
    import cv2

    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (rows, 2 * half + 120)).astype(np.float32), (0, 0), 1.2)
    left = np.zeros((rows, 2 * half), np.float32)
    right = np.zeros((rows, 2 * half), np.float32)
    left[:, :half], right[:, :half] = tex[:, 40:40 + half], tex[:, 50:50 + half]  # d = +10
    left[:, half:], right[:, half:] = tex[:, 60 + half:60 + 2 * half], tex[:, 30 + half:30 + 2 * half]  # d = -30
    return left, right


@pytest.mark.parametrize("factor", [2, 4])
def test_pyramid_blocks_bracket_each_half_s_disparity(factor):
    left, right = _two_shifts()
    blocks, info = pyramid_disparity_blocks(left, right, (-40, 20), factor=factor, block_px=32)
    assert info["factor"] == factor and info["coarse_matched_fraction"] > 0.5, info
    assert info["coarse_range"][0] * factor <= -40 and info["coarse_range"][1] * factor >= 20
    lo, hi = blocks.lo, blocks.hi
    assert lo.shape == (4, 16)
    # away from the step (blocks 7 and 8 and their neighbours), each half's blocks hold its disparity only
    assert (lo[:, :6] <= 10).all() and (hi[:, :6] >= 10).all() and (lo[:, :6] > -30).all()
    assert (lo[:, 10:] <= -30).all() and (hi[:, 10:] >= -30).all() and (hi[:, 10:] < 10).all()
    assert np.nanmedian(hi - lo) <= 6 * factor  # the margin (2 x factor each side) and the coarse errors
    assert np.nanmin(lo) >= -40 and np.nanmax(hi) <= 20  # inside the whole range


def test_pyramid_gives_the_full_range_s_disparities_with_a_smaller_cost_volume():
    """A wide range (-80..60, what a pair with unknown relief needs) around two local ones: the tiles search the
    local ones (plus their context), the result is the full range's."""
    left, right = _two_shifts(rows=256, half=512)
    full, how_full = match(left, right, (-80, 60))
    pyr, how = match(left, right, (-80, 60), ranges="pyramid")
    assert how_full["cost_volume"] == left.size * 141
    assert how["cost_volume"] < 0.6 * how_full["cost_volume"], (how["cost_volume"], how_full["cost_volume"])
    assert len(how["pyramid"]["tiles"]) == 4 and how["pyramid"]["factor"] == 4
    both = np.isfinite(full) & np.isfinite(pyr)
    assert both.sum() > 0.9 * np.isfinite(full).sum()
    assert (np.abs(full - pyr)[both] < 0.01).mean() > 0.99
    assert np.nanmedian(pyr[:, 40:470]) == pytest.approx(10, abs=0.05)
    assert np.nanmedian(pyr[:, 550:990]) == pytest.approx(-30, abs=0.05)


def test_match_checks_its_options():
    left, right = _two_shifts(rows=32, half=64)
    with pytest.raises(ConfigError, match="unknown ranges 'coarse'"):
        match(left, right, (-40, 20), ranges="coarse")
    with pytest.raises(ConfigError, match="needs a DEM"):
        match(left, right, (-40, 20), ranges="dem")
    with pytest.raises(ConfigError, match="factor must be 2 or 4"):
        match(left, right, (-40, 20), ranges="pyramid", pyramid_factor=3)
    with pytest.raises(ConfigError, match="multiple of the factor"):
        match(left, right, (-40, 20), ranges="pyramid", block_px=30)
