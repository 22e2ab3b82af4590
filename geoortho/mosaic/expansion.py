"""The seam energy's alpha-expansion moves (:func:`geoortho.mosaic.seams.optimize_labels` calls :func:`cut`).

Each move of label ``alpha`` lets the pixels of the band that ``alpha`` sees switch to it, solved exactly as a minimum
s-t cut (:mod:`.mincut`) after Kolmogorov and Zabih's reparametrization. A move changes only pixels of its own
*reach* (the band's pixels that its layer sees) and reads the labels there and one pixel around; two moves whose
reaches neither overlap nor touch are independent, so they are solved as one graph (two components: the same cut of
each as alone, to the bit). :func:`cut` therefore groups the labels once into classes of mutually independent ones
(a greedy colouring of their reaches, in label order) and runs each class as one move: a large block's 200 labels in
a dozen graphs per pass instead of 200 small ones, most of whose time was the set-up. Labels whose reach is empty
cannot move anything and are left out. The order of the moves is the classes' (a pass over all labels still expands
each exactly once), so the labels are not those of the label-by-label order, but an equally good local minimum (the
energy is checked against it in the tests).

Each move runs in the C extension ``geoortho.mosaic._cut`` (:func:`_solve_native`: the move's graph, its costs and
its minimum cut in one call, the same arithmetic as :func:`_solve_move` operation by operation, and the same side of
the minimum cut: the labels are those of the numpy path to the bit, ``tests/test_mosaic_cut.py``); the numpy path
with PyMaxflow's max-flow is the reference, and the fallback without a C compiler at install or with
``GEOORTHO_NATIVE=0``.
"""

from __future__ import annotations

import os

import numpy as np

from .mincut import min_cut

try:
    from . import _cut
except ImportError:  # pragma: no cover - built without a C compiler
    _cut = None

#: True when the moves run in ``geoortho.mosaic._cut`` rather than in numpy and PyMaxflow.
NATIVE = _cut is not None and os.environ.get("GEOORTHO_NATIVE", "1") != "0"


class FeatureStack:
    """Every layer's features, validity and nadir cost in flat pixel-major arrays, gathered at any seam-grid pixels
    by one fancy index (no per-label grouping): the cut's inner loop.

    The layers' ``features`` become views into the stack (same values, ``(k, rows, cols)``), so the cut holds one
    copy. A last row, invalid with zero features, stands for label -1 and for pixels outside a layer's box.
    """

    def __init__(self, layers):
        k = layers[0].features.shape[0]
        sizes = [ly.valid.size for ly in layers]
        self.n = int(sum(sizes))
        self.features = np.zeros((self.n + 1, k), np.float32)
        self.valid = np.zeros(self.n + 1, bool)
        self.nadir_cost = np.zeros(self.n + 1, np.float32)
        top = max(ly.index for ly in layers)
        self.lut = np.full(top + 2, len(layers), np.int64)  # label + 1 -> position; -1 (and gaps) -> the last row
        # per position (one more: the sentinel, an empty box at the last row)
        self.ro = np.zeros(len(layers) + 1, np.int64)
        self.co = np.zeros(len(layers) + 1, np.int64)
        self.h = np.zeros(len(layers) + 1, np.int64)
        self.w = np.zeros(len(layers) + 1, np.int64)
        self.base = np.full(len(layers) + 1, self.n, np.int64)
        at = 0
        for j, ly in enumerate(layers):
            h, w = ly.shape
            self.lut[ly.index + 1] = j
            self.ro[j], self.co[j], self.h[j], self.w[j], self.base[j] = ly.row_off, ly.col_off, h, w, at
            block = self.features[at:at + h * w].reshape(h, w, k)
            block[...] = np.moveaxis(ly.features, 0, -1)
            ly.features = block.transpose(2, 0, 1)  # a view: the layer's own array can go
            self.valid[at:at + h * w] = ly.valid.ravel()
            if ly.nadir is not None:
                self.nadir_cost[at:at + h * w] = ly.nadir.ravel()
            at += h * w

    def _flat(self, lab, rr, cc):
        j = self.lut[np.asarray(lab) + 1]
        r = rr - self.ro[j]
        c = cc - self.co[j]
        inside = (r >= 0) & (c >= 0) & (r < self.h[j]) & (c < self.w[j])
        return np.where(inside, self.base[j] + r * self.w[j] + c, self.n)

    def gather(self, lab, rr, cc):
        """Features ``(n, k)`` and validity ``(n,)`` of layers ``lab`` at seam-grid pixels ``(rr, cc)``."""
        flat = self._flat(lab, rr, cc)
        return np.take(self.features, flat, axis=0), self.valid[flat]  # take: 2 to 3 times faster on rows

    def nadir(self, lab, rr, cc):
        """Nadir cost (float64) of layers ``lab`` at ``(rr, cc)``; 0 for label -1."""
        return self.nadir_cost[self._flat(lab, rr, cc)].astype(np.float64)


def _mean_abs(fa, fb):
    """Mean over the features (columns) of ``|fa - fb|``, float32: the same sums and division as numpy's ``mean``
    over the first axis of features stored band-major (so the labels do not change by a rounding)."""
    d = np.abs(fa - fb)
    s = d[:, 0].copy()
    for j in range(1, d.shape[1]):
        s += d[:, j]
    return np.true_divide(s, np.intp(d.shape[1]), out=s, casting="unsafe")


def _diff(stack, la, lb, rr, cc):
    fa, oka = stack.gather(la, rr, cc)
    fb, okb = stack.gather(lb, rr, cc)
    return np.where(oka & okb, _mean_abs(fa, fb), np.nan)


def edge_costs(stack, la, lb, p, q, hag, weights):
    """Seam cost of cutting between labels ``la`` (at p's side) and ``lb`` on edges p-q (0 where equal)."""
    dp = _diff(stack, la, lb, *p)
    dq = _diff(stack, la, lb, *q)
    both = np.stack([dp, dq])
    n = np.sum(np.isfinite(both), axis=0)
    d = np.where(n > 0, np.nansum(both, axis=0) / np.maximum(n, 1), 1.0)
    cost = weights.radiometric * d + weights.length
    if hag is not None:
        h = 0.5 * (hag[p] + hag[q])
        cost = cost + weights.height * np.minimum(h, weights.height_saturation_m) / weights.height_saturation_m
    cost = np.where((la == lb) | (la < 0) | (lb < 0), 0.0, cost)
    return cost


def _combine(dp, dq, lx, ly, h, weights):
    """Seam cost of edges from the differences at their two ends (NaN where either label is invalid there)."""
    both = np.stack([dp, dq])
    n = np.sum(np.isfinite(both), axis=0)
    d = np.where(n > 0, np.nansum(both, axis=0) / np.maximum(n, 1), 1.0)
    cost = weights.radiometric * d + weights.length
    if h is not None:
        cost = cost + weights.height * np.minimum(h, weights.height_saturation_m) / weights.height_saturation_m
    return np.where((lx == ly) | (lx < 0) | (ly < 0), 0.0, cost)


def _pair_cost(at, x, y, lx, ly, h, weights):
    """:func:`edge_costs` from features gathered in advance (``at[(name, end)] = (features, valid)``)."""
    ds = []
    for e in ("P", "Q"):
        (fx, okx), (fy, oky) = at[(x, e)], at[(y, e)]
        ds.append(np.where(okx & oky, _mean_abs(fx, fy), np.nan))
    return _combine(ds[0], ds[1], lx, ly, h, weights)


def _move_costs(stack: FeatureStack, Lp, La, Lq, P, Q, h, weights, known):
    """Seam costs of edges P-Q for an alpha-expansion (``La`` the alpha of each edge): ``A`` between their labels
    ``Lp`` and ``Lq``, ``B`` between ``Lp`` and alpha, ``C`` between alpha and ``Lq``.

    Where ``Lp == Lq`` (all but the seam edges), ``A`` is 0, ``C`` is ``B`` (the cost is symmetric, to the bit),
    and each end's difference is the one between its own label and alpha at that pixel: ``known = (dp, kp, dq, kq)``
    gives it where ``kp`` (``kq``), computed once per pixel; only the other ends, and the seam edges, gather
    features here."""
    dp, kp, dq, kq = known
    seam = Lp != Lq
    ends = []
    for d, k, pt in ((dp, kp, P), (dq, kq, Q)):
        d = d.copy()
        m = ~seam & ~k
        d[m] = _diff(stack, Lp[m], La[m], pt[0][m], pt[1][m])
        ends.append(d)
    B = _combine(ends[0], ends[1], Lp, La, h, weights)
    A, C = np.zeros(B.shape, B.dtype), B.copy()
    s = np.flatnonzero(seam)
    if s.size:
        Ps, Qs = (P[0][s], P[1][s]), (Q[0][s], Q[1][s])
        sub = {(n, e): stack.gather(lab[s], *pt) for n, lab in (("p", Lp), ("a", La), ("q", Lq))
               for e, pt in (("P", Ps), ("Q", Qs))}
        hs = None if h is None else h[s]
        A[s] = _pair_cost(sub, "p", "q", Lp[s], Lq[s], hs, weights)
        B[s] = _pair_cost(sub, "p", "a", Lp[s], La[s], hs, weights)
        C[s] = _pair_cost(sub, "a", "q", La[s], Lq[s], hs, weights)
    return A, B, C


def _box(ly):
    return ly.row_off, ly.col_off, ly.row_off + ly.shape[0], ly.col_off + ly.shape[1]


class _Scratch:
    """Per-pixel maps of the move being built (the alpha a pixel may switch to, its graph node), -1 where none;
    allocated once per cut and reset only where a move set them, so a move costs its own pixels, not the grid."""

    def __init__(self, shape):
        self.alpha = np.full(shape, -1, np.int32)
        self.node = np.full(shape, -1, np.int64)


def _reach(labels, band, ly):
    """The pixels (seam-grid rows and columns) that layer ``ly``'s move may switch: in the band, valid in ``ly``,
    labelled, and not ``ly`` already."""
    r0, c0, r1, c1 = _box(ly)
    L = labels[r0:r1, c0:c1]
    rr, cc = np.nonzero(band[r0:r1, c0:c1] & ly.valid & (L != ly.index) & (L >= 0))
    return rr + r0, cc + c0


def _expand(labels, band, alphas, stack: FeatureStack, hag, weights, scratch: _Scratch):
    """Alpha-expansion moves of the layers ``alphas``, whose reaches neither overlap nor touch, as one graph;
    updates ``labels`` in place, returns pixels switched."""
    parts = [(*_reach(labels, band, ly), ly.index) for ly in alphas]
    ar = np.concatenate([p[0] for p in parts])
    ac = np.concatenate([p[1] for p in parts])
    n_act = ar.size
    if n_act == 0:
        return 0
    la = np.repeat(np.array([p[2] for p in parts], labels.dtype), [p[0].size for p in parts])
    amap, node = scratch.alpha, scratch.node
    amap[ar, ac] = la
    node[ar, ac] = np.arange(n_act)
    native = NATIVE and labels.dtype == np.int32 and labels.flags.c_contiguous and (
        hag is None or (hag.dtype == np.float32 and hag.flags.c_contiguous and hag.shape == labels.shape))
    try:
        return (_solve_native if native else _solve_move)(labels, ar, ac, la, amap, node, stack, hag, weights)
    finally:
        amap[ar, ac] = -1
        node[ar, ac] = -1


def _solve_native(labels, ar, ac, la, amap, node, stack, hag, weights):
    """:func:`_solve_move` in C (labels int32 and heights above ground float32, C-ordered, as the cut makes them)."""
    w = weights
    return _cut.solve_move(labels.shape[0], labels.shape[1], stack.features.shape[1], labels,
                           np.ascontiguousarray(ar, np.int64), np.ascontiguousarray(ac, np.int64),
                           np.ascontiguousarray(la, np.int32), amap, node, stack.features, stack.valid,
                           stack.nadir_cost, stack.lut, stack.ro, stack.co, stack.h, stack.w, stack.base, hag,
                           float(w.radiometric), float(w.length), float(w.height), float(w.height_saturation_m),
                           float(w.nadir))


def _solve_move(labels, ar, ac, la, amap, node, stack, hag, weights):
    """One move's graph, built by numpy passes over its edges, cut by :func:`.mincut.min_cut`: the reference."""
    n_act = ar.size
    lp = labels[ar, ac]
    delta = weights.nadir * (stack.nadir(la, ar, ac) - stack.nadir(lp, ar, ac))
    # each active pixel's difference between its own label and its alpha, once (shared by its edges)
    own = _diff(stack, lp, la, ar, ac)
    us, vs, ks = [], [], []
    H, W = labels.shape
    for dr, dc in ((0, 1), (1, 0)):
        # edges (p, p + d) with p or p + d active, enumerated from the active pixels only
        fwd = (ar + dr < H) & (ac + dc < W)
        p1r, p1c = ar[fwd], ac[fwd]
        back = (ar - dr >= 0) & (ac - dc >= 0)
        p2r, p2c = ar[back] - dr, ac[back] - dc
        keep2 = amap[p2r, p2c] < 0  # already counted from p when p is active
        pr = np.concatenate([p1r, p2r[keep2]])
        pc = np.concatenate([p1c, p2c[keep2]])
        if pr.size == 0:
            continue
        P = (pr, pc)
        Q = (pr + dr, pc + dc)
        h = None if hag is None else 0.5 * (hag[P] + hag[Q])
        alpha_p, alpha_q = amap[P], amap[Q]
        ap, aq = alpha_p >= 0, alpha_q >= 0
        alpha = np.where(ap, alpha_p, alpha_q)  # both ends active: the same alpha (reaches apart)
        npn, nqn = node[P], node[Q]
        known = (own[npn], ap, own[nqn], aq)  # node -1 (a fixed end) reads a value it does not use
        A, B, Cc = _move_costs(stack, labels[P], alpha, labels[Q], P, Q, h, weights, known)
        m = ap & ~aq  # q fixed at its label
        np.add.at(delta, npn[m], Cc[m] - A[m])
        m = ~ap & aq  # p fixed
        np.add.at(delta, nqn[m], B[m] - A[m])
        m = ap & aq
        A2 = np.minimum(A[m], B[m] + Cc[m])
        np.add.at(delta, npn[m], Cc[m] - A2)
        np.add.at(delta, nqn[m], -Cc[m])
        K = B[m] + Cc[m] - A2
        us.append(npn[m])
        vs.append(nqn[m])
        ks.append(K)
    switch = min_cut(n_act, np.concatenate(us) if us else np.zeros(0, np.int64),
                      np.concatenate(vs) if vs else np.zeros(0, np.int64),
                      np.concatenate(ks) if ks else np.zeros(0), delta)
    labels[ar[switch], ac[switch]] = la[switch]
    return int(switch.sum())


def _dilated(mask):
    """``mask`` and its 4-neighbours, one pixel larger on each side."""
    out = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), bool)
    out[1:-1, 1:-1] = mask
    out[:-2, 1:-1] |= mask
    out[2:, 1:-1] |= mask
    out[1:-1, :-2] |= mask
    out[1:-1, 2:] |= mask
    return out


def classes(layers, band, *, batched: bool = True) -> list[list]:
    """The layers in classes of mutually independent moves, in label order: a greedy colouring of their reaches (the
    band's pixels that each sees), each layer in the first class whose reaches, grown by a pixel, it does not meet.
    Layers that reach no pixel are left out. ``batched=False``: one layer per class (the label-by-label order)."""
    out, taken = [], []  # per class: its layers and its grown reaches (one pixel wider than the band)
    for ly in layers:
        r0, c0, r1, c1 = _box(ly)
        reach = band[r0:r1, c0:c1] & ly.valid
        if not reach.any():
            continue
        k = 0
        while batched and k < len(out) and (taken[k][r0 + 1:r1 + 1, c0 + 1:c1 + 1] & reach).any():
            k += 1
        if not batched or k == len(out):
            out.append([])
            taken.append(np.zeros((band.shape[0] + 2, band.shape[1] + 2), bool))
            k = len(out) - 1
        out[k].append(ly)
        taken[k][r0:r1 + 2, c0:c1 + 2] |= _dilated(reach)
    return out


def cut(labels, layers, hag, band, weights, cycles, *, batched: bool = True):
    """Alpha-expansion over every layer, ``cycles`` passes (fewer when nothing changes), within ``band``; in place.

    ``batched``: independent moves as one graph (:func:`classes`); False, label by label."""
    stack = FeatureStack(layers)
    groups = classes(layers, band, batched=batched)
    scratch = _Scratch(labels.shape)
    for _ in range(int(cycles)):
        changed = 0
        for group in groups:
            changed += _expand(labels, band, group, stack, hag, weights, scratch)
        if changed == 0:
            break
    return labels
