"""Blending across seams, one tile (with a halo) at a time.

Modes:

- ``none``: each pixel from its labelled image.
- ``feather``: weights ramp linearly across each seam over ``width_px`` pixels (0.5 on the seam), limited to the
  pixels where each image is valid.
- ``multiband``: Burt and Adelson's multi-resolution spline: Laplacian pyramids of the images blended with Gaussian
  pyramids of their label masks, so low frequencies blend over a wide zone and fine detail over a narrow one.
  Applied near the seams only: pixels farther than ``near_px`` from a seam keep their own image, with a smooth ramp
  between the two.

:func:`feather_plain` is classic distance-to-footprint-edge feathering without seams (the baseline that OTB's
``Mosaic`` application calls feathering), for comparisons.

Arrays are float32, ``(bands, rows, cols)``; validity masks are boolean with ``True`` valid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ConfigError
from .arrays import grown_box, labels_in, zero_invalid
from .distance import edt32, nearest_indices

MODES = ("none", "feather", "multiband")


@dataclass(frozen=True)
class BlendOptions:
    """How to blend.

    Attributes
    ----------
    mode : {"none", "feather", "multiband"}
    width_px : float
        Feather width across a seam, in mosaic pixels.
    levels : int
        Pyramid levels of multiband blending (the coarsest blends over about ``2**levels`` pixels).
    """

    mode: str = "multiband"
    width_px: float = 16.0
    levels: int = 5

    def __post_init__(self):
        if self.mode not in MODES:
            raise ConfigError(f"blend must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not (self.width_px > 0 and np.isfinite(self.width_px)):
            raise ConfigError(f"feather width must be > 0 pixels, got {self.width_px!r}")
        if not (1 <= int(self.levels) <= 10):
            raise ConfigError(f"multiband levels must be in 1..10, got {self.levels!r}")

    @property
    def near_px(self) -> int:
        """Distance from a seam beyond which multiband blending leaves pixels untouched."""
        return 3 * 2 ** int(self.levels)

    @property
    def halo_px(self) -> int:
        """Context a tile needs on each side for its blend to match the untiled one.

        Multiband: ``4 * 2**levels``. A pixel's blend depends only on the window within that distance: the ramp on
        seams within ``near_px`` (``3 * 2**levels``), and the pyramids (OpenCV's 5-tap kernels, ``levels`` steps down
        and back up) on pixels within ``4 * 2**levels - 4``, border effects of a window included, given a window
        starting on a multiple of ``2**levels`` (the same samples at every level). The two reaches overlap, so the
        halo is the larger one, not their sum (224 px before, for the default 5 levels: a 512-px tile's window was
        960 px wide, now 768).
        """
        if self.mode == "none":
            return 0
        if self.mode == "feather":
            return int(np.ceil(self.width_px)) + 2
        return max(self.near_px, 4 * 2 ** int(self.levels))


def _window(item, shape):
    """``(data, valid, slices)`` of an image given on the whole tile ``(data, valid)`` or on a window of it
    ``(data, valid, (row, col))`` (the arrays' offset in the tile)."""
    if len(item) == 2:
        d, v = item
        return d, v, (slice(0, shape[0]), slice(0, shape[1]))
    d, v, (r, c) = item
    return d, v, (slice(r, r + v.shape[0]), slice(c, c + v.shape[1]))


def hard(images, labels):
    """Each pixel from its labelled image; images is a dict ``label -> (data, valid[, (row, col)])``."""
    bands = next(iter(images.values()))[0].shape[0]
    out = np.zeros((bands,) + labels.shape, np.float32)
    for i, item in images.items():
        d, _, sl = _window(item, labels.shape)
        np.copyto(out[(slice(None),) + sl], d, where=(labels[sl] == i)[None])
    return out


def blend(images: dict, labels: np.ndarray, options: BlendOptions, core=None, present=None) -> np.ndarray:
    """Blend a tile.

    Parameters
    ----------
    images : dict
        ``label -> (data (bands, rows, cols) float32, valid (rows, cols) bool)`` on the tile, for every label in
        ``labels``; or ``label -> (data, valid, (row, col))`` on a window of the tile at that offset (a source's
        footprint: memory per image is then its footprint, not the tile), every pixel labelled with the image
        inside its window.
    labels : ndarray, int, (rows, cols)
        Source label of each pixel, -1 outside the mosaic.
    core : tuple of slices, optional
        The pixels the caller keeps (a render tile within its window); multiband blending then works only where
        they need it (:func:`_multiband`). Default the whole array.
    present : list of int, optional
        The labels >= 0 in ``labels``, ascending, when the caller knows them; default counted here.

    Returns
    -------
    ndarray, float32, (bands, rows, cols)
        Zero where ``labels < 0``; with a ``core``, only its pixels are the blend's.
    """
    out = hard(images, labels)
    present = labels_in(labels) if present is None else present
    if options.mode == "none" or len(present) < 2:
        return out
    if options.mode == "feather":
        res = _feather(images, labels, present, out, options.width_px)
    else:
        res = _multiband(images, labels, present, out, options, core)
    zero_invalid(res, labels >= 0)
    return res


def _signed_distance(inside):
    """Distance to the region's edge: positive inside, negative outside (pixels)."""
    if inside.all():
        return np.full(inside.shape, np.inf, np.float32)
    if not inside.any():
        return np.full(inside.shape, -np.inf, np.float32)
    return edt32(inside) - edt32(~inside)


def _grown(sl, px, shape):
    """Slices grown by ``px`` on each side, within ``shape``."""
    return tuple(slice(max(0, a.start - px), min(n, a.stop + px)) for a, n in zip(sl, shape))


def _feather(images, labels, present, out, width_px):
    num = np.zeros_like(out)
    den = np.zeros(labels.shape, np.float32)
    for i in present:
        d, v, sl = _window(images[i], labels.shape)
        # the image's window and a ring of one pixel beyond it, where label i cannot be: the signed distances of
        # the window's pixels are the same as over the whole tile
        g = _grown(sl, 1, labels.shape)
        sd = _signed_distance(labels[g] == i)
        sd = sd[sl[0].start - g[0].start:sl[0].stop - g[0].start, sl[1].start - g[1].start:sl[1].stop - g[1].start]
        w = np.clip(0.5 + (sd - 0.5) / width_px, 0.0, 1.0) * v
        num[(slice(None),) + sl] += d * w
        den[sl] += w
    ok = den > 0
    res = out.copy()
    res[:, ok] = num[:, ok] / den[ok]
    return res


def _pyramid_sizes(shape, levels):
    sizes = [shape]
    for _ in range(levels):
        r, c = sizes[-1]
        if r < 2 or c < 2:
            break
        sizes.append(((r + 1) // 2, (c + 1) // 2))
    return sizes


def _gauss(img, sizes):
    g = [img]
    for _ in sizes[1:]:
        g.append(cv2.pyrDown(g[-1]))
    return g


def _laplace(img, sizes):
    g = _gauss(img, sizes)
    lap = []
    for k in range(len(g) - 1):
        up = cv2.pyrUp(g[k + 1], dstsize=(g[k].shape[1], g[k].shape[0]))
        lap.append(g[k] - up)
    lap.append(g[-1])
    return lap


def _collapse(lap):
    img = lap[-1]
    for k in range(len(lap) - 2, -1, -1):
        img = cv2.pyrUp(img, dstsize=(lap[k].shape[1], lap[k].shape[0])) + lap[k]
    return img


def _fill_outside(out, valid):
    """Fill pixels outside ``valid`` with the nearest valid pixel's value (so pyramids do not bleed zeros)."""
    if valid.all() or not valid.any():
        return out
    outside = ~valid
    idx = nearest_indices(outside)
    res = out.copy()
    res[:, outside] = out[:, idx[0][outside], idx[1][outside]]  # a valid pixel is its own nearest
    return res


def _seam_pixels(labels):
    """Pixels on either side of a seam between two valid labels."""
    seam = np.zeros(labels.shape, bool)
    h = labels[:, 1:] != labels[:, :-1]
    vv = labels[1:, :] != labels[:-1, :]
    h &= (labels[:, 1:] >= 0) & (labels[:, :-1] >= 0)
    vv &= (labels[1:, :] >= 0) & (labels[:-1, :] >= 0)
    seam[:, 1:] |= h
    seam[:, :-1] |= h
    seam[1:, :] |= vv
    seam[:-1, :] |= vv
    return seam


def _multiband(images, labels, present, out, options, core=None):
    """Multiband blending near the seams.

    Only the pixels within ``near_px`` of a seam change, and each depends on the pyramids within ``4 * 2**levels``
    of it (:attr:`BlendOptions.halo_px`): the pyramids are computed on the bounding box of the pixels to change
    (those of ``core`` when given) grown by that reach, starting on a multiple of the coarsest step (the same
    samples as the whole array's), not on the whole array: a tile whose seams pass near one side works on part of
    its window, one whose seams lie only in its halo skips the pyramids. Values are the whole array's to float32
    rounding (``tests/test_mosaic_units.py``)."""
    seam = _seam_pixels(labels)
    if not seam.any():  # a tile away from every seam: nothing to blend
        return out
    near = float(options.near_px)
    dist = edt32(~seam)
    need = dist < near
    if core is not None:
        kept = np.zeros(labels.shape, bool)
        kept[core] = True
        need &= kept
    box = grown_box(need, 4 * 2 ** int(options.levels), 2 ** int(options.levels))
    if box is None:  # seams only where no kept pixel is near them
        return out
    mosaic_valid = labels >= 0
    base = _fill_outside(out, mosaic_valid)[(slice(None),) + box]
    # the images labelled in the box (another's mask is zero there: it adds nothing)
    inside = labels_in(labels[box])
    res = _pyramid_blend({i: _sub(images[i], labels.shape, box) for i in inside}, labels[box], base, options)
    alpha = np.clip((near - dist[box]) / (near / 3.0), 0.0, 1.0)
    blended = out.copy()
    o = out[(slice(None),) + box]
    blended[(slice(None),) + box] = np.where(mosaic_valid[box], o + alpha * (res - o), 0)
    return blended


def _sub(item, shape, box):
    """An image given on the tile or on a window of it (:func:`_window`) as ``(data, valid, (row, col))`` on the
    part of it inside ``box`` (None when none is)."""
    d, v, sl = _window(item, shape)
    a0, b0 = max(sl[0].start, box[0].start), max(sl[1].start, box[1].start)
    a1, b1 = min(sl[0].stop, box[0].stop), min(sl[1].stop, box[1].stop)
    if a1 <= a0 or b1 <= b0:
        return None
    src = (slice(a0 - sl[0].start, a1 - sl[0].start), slice(b0 - sl[1].start, b1 - sl[1].start))
    return d[(slice(None),) + src], v[src], (a0 - box[0].start, b0 - box[1].start)


def _pyramid_blend(images, labels, base, options):
    """Burt and Adelson's blend of ``images`` (``label -> (data, valid, (row, col))`` or None) by their label masks,
    each image filled with ``base`` (the hard mosaic, filled outside it) where it has no valid pixel."""
    sizes = _pyramid_sizes(labels.shape, int(options.levels))
    # one image at a time into per-band sums: memory is the tile's pyramids, whatever the number of images
    den = None
    acc = [None] * base.shape[0]
    for i, item in images.items():
        mask = _gauss((labels == i).astype(np.float32), sizes)
        if den is None:
            den = [m.copy() for m in mask]
        else:
            for a, m in zip(den, mask):
                a += m
        for b in range(base.shape[0]):
            f = base[b].astype(np.float32, copy=True)
            if item is not None:
                d, v, (r, c) = item
                np.copyto(f[r:r + v.shape[0], c:c + v.shape[1]], d[b], where=v)
            lap = _laplace(f, sizes)
            for lk, mk in zip(lap, mask):
                lk *= mk
            if acc[b] is None:
                acc[b] = lap
            else:
                for a, p in zip(acc[b], lap):
                    a += p
    res = np.empty_like(base)
    for b in range(base.shape[0]):
        res[b] = _collapse([a / np.maximum(dn, 1e-6) for a, dn in zip(acc[b], den)])
    return res


def feather_plain(images: dict) -> tuple[np.ndarray, np.ndarray]:
    """Classic feathering without seams: weights grow with the distance to each image's footprint edge.

    Parameters
    ----------
    images : dict
        ``label -> (data, valid)`` on one grid.

    Returns
    -------
    mosaic : ndarray, float32, (bands, rows, cols)
    valid : ndarray, bool, (rows, cols)
    """
    first = next(iter(images.values()))[0]
    num = np.zeros_like(first, dtype=np.float32)
    den = np.zeros(first.shape[1:], np.float32)
    from scipy import ndimage  # a baseline for comparisons, not the mosaic's path

    for d, v in images.values():
        w = ndimage.distance_transform_edt(v).astype(np.float32)
        num += d * w
        den += w
    ok = den > 0
    out = np.zeros_like(num)
    out[:, ok] = num[:, ok] / den[ok]
    return out, ok
