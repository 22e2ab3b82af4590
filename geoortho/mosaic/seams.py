"""Seamlines: which source image each ground pixel comes from. Two steps, both on the *seam grid* (the mosaic grid,
or a decimated copy of it for mosaics too large to label at full resolution):

1. :func:`initial_labels`: each pixel goes to the valid image that sees it most nearly from above: the lowest
   view angle when a view-angle band is given, else the smallest distance to the image's footprint centre (a
   nadir proxy for orthos from frame cameras), normalized by the footprint's radius.
2. :func:`optimize_labels`: the seams move, inside a band around the initial ones, to a minimum of the energy

   .. math:: E(L) = \\sum_p w_n\\,\\mathrm{nadir}_{L_p}(p) + \\sum_{p \\sim q,\\ L_p \\ne L_q} V_{pq}(L_p, L_q)

   where the seam cost of a 4-neighbour edge is
   ``w_c * d + w_h * min(hag, h_sat) / h_sat + w_0``: ``d`` is the mean absolute difference of the two images'
   normalized intensities and intensity gradients at p and q, and ``hag`` the height above ground from a DSM, so
   that seams avoid both radiometric and geometric disagreement and run along the ground instead of across roofs.
   The minimum is found by alpha-expansion graph cuts (Boykov, Veksler and Zabih 2001), each binary step solved
   exactly as a minimum s-t cut (:mod:`.mincut`: Boykov-Kolmogorov max-flow) after Kolmogorov and Zabih's
   reparametrization (non-metric edge costs are truncated to keep each step submodular).

Label arrays are int32 with ``-1`` where no image is valid. Shapes are ``(rows, cols)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import filters  # scipy.ndimage's values, without importing SciPy
from .arrays import grown_box, zero_invalid
from .distance import edt32, edt64, nearest_indices
from .expansion import FeatureStack, _mean_abs, cut, edge_costs  # noqa: F401 (the cut's API, here)



@dataclass
class Layer:
    """One source image on the seam grid.

    Attributes
    ----------
    index : int
        The source's label.
    row_off, col_off : int
        Position of the arrays on the seam grid.
    data : ndarray, float32, (bands, rows, cols)
        Radiometrically balanced values, 0 where invalid.
    valid : ndarray, bool, (rows, cols)
    nadir : ndarray, float32, (rows, cols), optional
        Preference cost: view angle in degrees / 45, or distance to the footprint centre / footprint radius.
    """

    index: int
    row_off: int
    col_off: int
    data: np.ndarray
    valid: np.ndarray
    nadir: np.ndarray | None = None
    features: np.ndarray | None = None

    @property
    def shape(self):
        return self.valid.shape

    def slices(self):
        r, c = self.valid.shape
        return slice(self.row_off, self.row_off + r), slice(self.col_off, self.col_off + c)


@dataclass(frozen=True)
class SeamWeights:
    """Weights of the seam energy (dimensionless; intensities are normalized by the block's robust spread).

    Attributes
    ----------
    radiometric : float
        ``w_c``, per unit of normalized intensity/gradient difference.
    height : float
        ``w_h``, for an edge on a roof at least ``height_saturation_m`` above ground.
    height_saturation_m : float
    length : float
        ``w_0``, per seam edge: keeps seams short and smooth.
    nadir : float
        ``w_n``, per pixel per unit of nadir cost: keeps seams near the initial (most nadir) partition.
    """

    radiometric: float = 1.0
    height: float = 4.0
    height_saturation_m: float = 2.5
    length: float = 0.05
    nadir: float = 0.02

    def __post_init__(self):
        for k in ("radiometric", "height", "height_saturation_m", "length", "nadir"):
            v = getattr(self, k)
            if not (v >= 0 and np.isfinite(v)):
                raise ConfigError(f"seam weight {k} must be finite and >= 0, got {v!r}")
        if self.height_saturation_m <= 0:
            raise ConfigError("seam weight height_saturation_m must be > 0")


def footprint_nadir_cost(valid: np.ndarray) -> np.ndarray:
    """Distance of each pixel to the centroid of ``valid``, divided by the radius of a disc of the same area."""
    out = np.full(valid.shape, np.inf, np.float32)
    rows = np.count_nonzero(valid, axis=1)
    n = int(rows.sum())
    if n == 0:
        return out
    # the mean row and column of the valid pixels: integer sums, exact, so the same floats as np.nonzero's means
    cols = np.count_nonzero(valid, axis=0)
    # (numpy float64 scalars, as the means were: the distances below are float64)
    r0 = np.float64(np.dot(np.arange(rows.size, dtype=np.int64), rows.astype(np.int64))) / n + 0.5
    c0 = np.float64(np.dot(np.arange(cols.size, dtype=np.int64), cols.astype(np.int64))) / n + 0.5
    radius = max(1.0, np.sqrt(n / np.pi))
    r = (np.arange(valid.shape[0], dtype=np.float32) + 0.5 - r0)[:, None]
    c = (np.arange(valid.shape[1], dtype=np.float32) + 0.5 - c0)[None, :]
    out[...] = np.sqrt(r * r + c * c) / radius
    return out


def view_angle_nadir_cost(view_angle_deg: np.ndarray) -> np.ndarray:
    """Nadir cost from a view-angle band (degrees off nadir): ``angle / 45``."""
    return (np.asarray(view_angle_deg, np.float32) / 45.0).astype(np.float32)


def initial_labels(layers: list[Layer], shape) -> np.ndarray:
    """The most-nadir partition: each pixel to the valid layer with the lowest ``nadir`` cost (-1 where none)."""
    best = np.full(shape, np.inf, np.float32)
    labels = np.full(shape, -1, np.int32)
    for ly in layers:
        sl = ly.slices()
        cost = np.where(ly.valid, ly.nadir, np.inf)
        better = cost < best[sl]
        best[sl][better] = cost[better]
        labels[sl][better] = ly.index
    return labels


def coverage_count(layers: list[Layer], shape) -> np.ndarray:
    """How many layers are valid at each pixel."""
    n = np.zeros(shape, np.int16)
    for ly in layers:
        n[ly.slices()] += ly.valid
    return n


def label_boundaries(labels: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour of another valid label (both sides of a seam are marked)."""
    b = np.zeros(labels.shape, bool)
    h = (labels[:, 1:] != labels[:, :-1]) & (labels[:, 1:] >= 0) & (labels[:, :-1] >= 0)
    v = (labels[1:, :] != labels[:-1, :]) & (labels[1:, :] >= 0) & (labels[:-1, :] >= 0)
    b[:, 1:] |= h
    b[:, :-1] |= h
    b[1:, :] |= v
    b[:-1, :] |= v
    return b


def seam_band(labels: np.ndarray, coverage: np.ndarray, band_px: float) -> np.ndarray:
    """Pixels within ``band_px`` of a seam and seen by at least two images: where seams may move.

    The distances are computed on the seams' bounding box grown by ``band_px`` (every seam pixel is in it, so its
    distances within ``band_px`` are the whole array's; nothing outside it is that near a seam)."""
    b = label_boundaries(labels)
    box = grown_box(b, int(math.ceil(band_px)) + 1)
    if box is None:
        return b
    out = np.zeros(labels.shape, bool)
    if band_px <= DILATED_BAND_PX:
        near = _dilated(b[box], band_px)
    else:
        t = band_threshold(band_px)
        d = edt64(~b[box]) if t is None else edt32(~b[box])
        near = d <= (band_px if t is None else t)
    out[box] = near & (coverage[box] >= 2)
    return out


#: Bands at most this wide (pixels) are found by a dilation with the disk of integer offsets within the band
#: (the same pixels as the distance transform: some seam pixel at a squared distance ``n <= band_px**2``), a few
#: times faster for the refinement's narrow bands.
DILATED_BAND_PX = 4.0


def _dilated(mask: np.ndarray, radius: float) -> np.ndarray:
    """Pixels within Euclidean distance ``radius`` of a True pixel of ``mask``."""
    import cv2

    r = int(math.floor(radius))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = (yy * yy + xx * xx <= radius * radius).astype(np.uint8)
    return cv2.dilate(mask.view(np.uint8), disk, borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)


def band_threshold(band_px: float):
    """The float32 ``t`` for which ``edt32(mask) <= t`` is exactly ``edt64(mask) <= band_px`` (None beyond 2048 px).

    ``edt64`` is ``sqrt(n)`` of the integer squared distance ``n``, ``edt32`` its correctly rounded float32, a strictly
    increasing function of ``n`` under 2048 px; so both tests select ``n <= n_max``, the largest ``n`` with
    ``sqrt(n) <= band_px``, and ``t`` is ``edt32``'s value there: the float64 distances (and their conversion, a third
    of the band's time) are not needed.
    """
    b = float(band_px)
    if not 0.0 <= b < 2048.0:
        return None
    n = math.floor(b * b)
    while math.sqrt(n + 1) <= b:
        n += 1
    while n > 0 and math.sqrt(n) > b:
        n -= 1
    return np.float32(math.sqrt(n))


def height_above_ground(dsm: np.ndarray, ground_window_px: int) -> np.ndarray:
    """Height above ground of a DSM, ground estimated by a morphological opening (min then max filter).

    Parameters
    ----------
    dsm : ndarray, float, (rows, cols)
        Surface heights in metres (any vertical datum: only differences are used); NaN in holes.
    ground_window_px : int
        Opening window, a little larger than the largest building, in pixels.

    Returns
    -------
    ndarray, float32
        Metres above the estimated ground, >= 0; 0 in holes.
    """
    source_dtype = np.asarray(dsm).dtype
    dsm = np.asarray(dsm, np.float64)
    holes = ~np.isfinite(dsm)
    if holes.all():
        return np.zeros(dsm.shape, np.float32)
    filled = dsm
    if holes.any():
        idx = nearest_indices(holes)
        filled = dsm[tuple(idx)]
    size = max(3, int(ground_window_px) | 1)
    # the opening selects values: heights that are float32 (read_dsm's) open in float32, OpenCV's fast path (5x),
    # to the same values
    src = filled.astype(np.float32) if source_dtype == np.float32 else filled
    ground = filters.maximum_filter(filters.minimum_filter(src, size), size).astype(np.float64)
    ground = filters.uniform_filter(ground, max(3, size // 4))
    hag = np.clip(filled - ground, 0, None)
    zero_invalid(hag, ~holes)
    return hag.astype(np.float32)


def compute_features(layers: list[Layer], scale: float | None = None) -> float:
    """Attach normalized intensity and gradient features to each layer; returns the normalization scale."""
    if scale is None:
        vals = np.concatenate([ly.data[:, ly.valid].ravel()[::17] for ly in layers if ly.valid.any()] or [[1.0]])
        q1, q9 = np.percentile(vals, [10, 90]) if vals.size else (0.0, 1.0)
        scale = float(q9 - q1) or 1.0
    for ly in layers:
        norm = ly.data / scale
        mean = norm.mean(axis=0)
        gx = filters.sobel(mean, 1) / 8.0
        gy = filters.sobel(mean, 0) / 8.0
        # gradients are unreliable next to invalid pixels
        inner = filters.binary_erosion(ly.valid, 1)
        zero_invalid(gx, inner)
        zero_invalid(gy, inner)
        ly.features = np.concatenate([norm, 2.0 * gx[None], 2.0 * gy[None]]).astype(np.float32)
    return scale


def mean2x2(a: np.ndarray) -> np.ndarray:
    """Means of the 2 x 2 blocks of the last two axes (both even) of a C-ordered float32 array: numpy's
    ``a.reshape(..., H2, 2, W2, 2).mean(axis=(-3, -1))`` to the bit, five times faster. numpy's sum is
    ``(a + b) + (c + d)`` (each row's pair first), or ``((a + b) + c) + d`` when the blocks form one column (its
    iterator then joins the axes), and its division is in float64 (``tests/test_mosaic_cut.py``)."""
    a00, a01, a10, a11 = a[..., 0::2, 0::2], a[..., 0::2, 1::2], a[..., 1::2, 0::2], a[..., 1::2, 1::2]
    s = a00 + a01
    if a.shape[-1] == 2:
        s += a10
        s += a11
    else:
        s += a10 + a11
    return np.true_divide(s, np.intp(4), out=s, casting="unsafe")


def _half_layer(ly: Layer) -> Layer:
    """A layer on the grid twice as coarse: 2 x 2 means of features and nadir, valid where all four are."""
    pr, pc = ly.row_off % 2, ly.col_off % 2
    h, w = ly.shape
    H2, W2 = -(-(pr + h) // 2), -(-(pc + w) // 2)
    k = ly.features.shape[0]
    valid = np.zeros((2 * H2, 2 * W2), bool)
    valid[pr:pr + h, pc:pc + w] = ly.valid
    feat = np.zeros((k, 2 * H2, 2 * W2), np.float32)
    feat[:, pr:pr + h, pc:pc + w] = ly.features
    nadir = np.full((2 * H2, 2 * W2), np.inf, np.float32)
    nadir[pr:pr + h, pc:pc + w] = ly.nadir
    vc = valid[0::2, 0::2] & valid[0::2, 1::2] & valid[1::2, 0::2] & valid[1::2, 1::2]
    fc = mean2x2(feat)
    with np.errstate(invalid="ignore"):
        nc = mean2x2(nadir)
    nc[~vc] = np.inf
    return Layer(ly.index, ly.row_off // 2, ly.col_off // 2, fc, vc, nc, fc)


def _half_max(a: np.ndarray) -> np.ndarray:
    H2, W2 = -(-a.shape[0] // 2), -(-a.shape[1] // 2)
    p = np.full((2 * H2, 2 * W2), -np.inf, np.float32)
    p[: a.shape[0], : a.shape[1]] = a
    # the 2 x 2 blocks' maxima by slices (a maximum selects: reshape(...).max(axis=(1, 3))'s values, 5x faster)
    return np.maximum(np.maximum(p[0::2, 0::2], p[0::2, 1::2]), np.maximum(p[1::2, 0::2], p[1::2, 1::2]))


def valid_or(labels, layers, fallback):
    """``labels`` where the labelled layer is valid, ``fallback`` elsewhere: an array, or a function giving it
    (called only when some pixel needs it)."""
    ok = np.zeros(labels.shape, bool)
    for ly in layers:
        sl = ly.slices()
        ok[sl] |= (labels[sl] == ly.index) & ly.valid
    if ok.all():
        return labels.astype(np.int32)
    return np.where(ok, labels, fallback() if callable(fallback) else fallback).astype(np.int32)


def halved(labels, layers, hag, weights):
    """The cut's problem on a grid twice as coarse: ``(layers, labels, hag, weights)`` there (2 x 2 means of the
    features and nadir costs, valid where all four pixels are; the labels' even pixels, the most-nadir valid layer
    where that one is not; the heights' 2 x 2 maxima; the nadir weight doubled)."""
    import dataclasses

    coarse = [_half_layer(ly) for ly in layers]
    cshape = (-(-labels.shape[0] // 2), -(-labels.shape[1] // 2))
    clab = valid_or(labels[::2, ::2], coarse, lambda: initial_labels(coarse, cshape))
    chag = None if hag is None else _half_max(hag)
    return coarse, clab, chag, dataclasses.replace(weights, nadir=2 * weights.nadir)


def doubled(labels: np.ndarray, shape) -> np.ndarray:
    """Labels of a grid twice as coarse on the full grid of ``shape`` (each pixel its 2 x 2 cell's)."""
    return labels.take(np.arange(shape[0]) // 2, axis=0).take(np.arange(shape[1]) // 2, axis=1)


def optimize_labels(labels: np.ndarray, layers: list[Layer], *, hag: np.ndarray | None = None,
                    band_px: float = 32.0, weights: SeamWeights = SeamWeights(), cycles: int = 2,
                    max_band_pixels: int = 40_000, refine_px: float = 3.0) -> np.ndarray:
    """Move seams to low-cost paths by alpha-expansion (see the module docstring).

    Parameters
    ----------
    labels : ndarray, int32, (rows, cols)
        Initial labels on the seam grid (e.g. :func:`initial_labels`); not modified.
    layers : list of Layer
        With ``features`` (:func:`compute_features`) and ``nadir``.
    hag : ndarray, float, (rows, cols), optional
        Height above ground in metres on the seam grid.
    band_px : float
        How far (seam-grid pixels) a seam may move from the initial one.
    cycles : int
        Passes over all labels.

    Returns
    -------
    ndarray, int32
    """
    labels = labels.copy()
    coverage = coverage_count(layers, labels.shape)
    band = seam_band(labels, coverage, band_px)
    if not band.any():
        return labels
    if band.sum() > max_band_pixels and min(labels.shape) >= 64 and band_px >= 4 * refine_px:
        # banded multi-resolution cut: solve on a grid twice as coarse, then refine in a narrow band
        coarse, clab, chag, cw = halved(labels, layers, hag, weights)
        clab = optimize_labels(clab, coarse, hag=chag, band_px=band_px / 2, weights=cw, cycles=cycles,
                               max_band_pixels=max_band_pixels, refine_px=refine_px)
        labels = valid_or(doubled(clab, labels.shape), layers, labels)
        band = seam_band(labels, coverage, refine_px)
        if not band.any():
            return labels
    return cut(labels, layers, hag, band, weights, cycles)


def seam_energy(labels, layers, hag=None, weights: SeamWeights = SeamWeights()) -> float:
    """The energy :func:`optimize_labels` minimizes (for tests and diagnostics)."""
    stack = FeatureStack(layers)
    e = 0.0
    rr, cc = np.nonzero(labels >= 0)
    e += weights.nadir * stack.nadir(labels[rr, cc], rr, cc).sum()
    R, C = labels.shape
    for dr, dc in ((0, 1), (1, 0)):
        pr, pc = np.nonzero(np.ones((R - dr, C - dc), bool))
        qr, qc = pr + dr, pc + dc
        lp, lq = labels[pr, pc], labels[qr, qc]
        m = (lp != lq) & (lp >= 0) & (lq >= 0)
        e += edge_costs(stack, lp[m], lq[m], (pr[m], pc[m]), (qr[m], qc[m]), hag, weights).sum()
    return float(e)
