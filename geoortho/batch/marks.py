"""Do a point's image marks agree? A per-mark blunder test on the ground positions the images give a point.

Each mark (an image observation of a control or check point) is taken through its image's adjusted model onto the
orthos' terrain (:func:`geoortho.batch.accuracy.plotted_marks`): the ground position that image gives the point.
The marks of one point must agree with each other to within the marking precision and the relief displacement of
the terrain's height error, whatever the point's stated coordinates are; a mark that does not marks another feature
(or belongs to another image). Such a mark is a blunder of the mark, not an error of the product, so the accuracy
stage reports the check-point figures both with every mark and with the flagged marks left out, and lists them.

The test (:func:`check_marks`) never looks at the stated coordinates, so it cannot favour marks that happen to land
near them:

1. A point with three marks or more in the job's images: its position is the median (per axis) of its marks; a
   mark farther than the tolerance from it is an **outlier**, the others are **consistent**.
2. A point with two marks: they are consistent when they lie within the tolerance of their midpoint (at most twice
   the tolerance apart). When they do not, and exactly one of the two images has an outlier at a point decided in
   step 1 (control points included), that image's mark is the **outlier** and the other one is **untested** (no
   other mark to test it against); otherwise both are **undecided** (and left out with the flagged marks).
3. A point with one mark: **untested**.
"""

from __future__ import annotations

import math

import numpy as np

#: Mark statuses left out of the "flagged marks excluded" figures.
FLAGGED = ("outlier", "undecided")

RULE = ("a mark is flagged when it lies farther than the tolerance from the median (per axis) of its point's marks "
        "in the job's images (three marks or more); of two marks farther apart than twice the tolerance, the one in "
        "an image with an outlier at such a point is the outlier, else both are undecided (flagged); one mark: "
        "untested. The stated coordinates are not used.")

_EARTH_M = 6_371_008.8


def _metres(lon, lat, lon0, lat0):
    """East, north metres from (lon0, lat0) (local equirectangular: ample for a tolerance of metres)."""
    k = math.pi / 180.0 * _EARTH_M
    return (np.asarray(lon) - lon0) * k * math.cos(math.radians(lat0)), (np.asarray(lat) - lat0) * k


def check_marks(marks: list[dict], tolerance_m: float) -> list[dict]:
    """The test of the module docstring on ``marks`` (dicts with ``point``, ``image``, ``lon``, ``lat``: each mark's
    ground position, degrees). Returns a copy of each mark with ``status`` (``consistent``, ``outlier``,
    ``undecided``, ``untested``) and ``from_median_m``, its distance from its point's median position (None for a
    single mark)."""
    if not tolerance_m > 0:
        raise ValueError(f"the mark tolerance must be positive, got {tolerance_m!r}")
    out = [dict(m) for m in marks]
    by_point: dict = {}
    for k, m in enumerate(out):
        by_point.setdefault(m["point"], []).append(k)
    pairs = []
    for ks in by_point.values():
        lon = np.array([out[k]["lon"] for k in ks], float)
        lat = np.array([out[k]["lat"] for k in ks], float)
        e, n = _metres(lon, lat, float(np.median(lon)), float(np.median(lat)))
        d = np.hypot(e - np.median(e), n - np.median(n))
        for k, dk in zip(ks, d):
            out[k]["from_median_m"] = round(float(dk), 3) if len(ks) > 1 else None
            if len(ks) == 1:
                out[k]["status"] = "untested"
            elif len(ks) == 2:
                out[k]["status"] = "consistent" if dk <= tolerance_m else None  # decided below
            else:
                out[k]["status"] = "consistent" if dk <= tolerance_m else "outlier"
        if len(ks) == 2 and out[ks[0]]["status"] is None:
            pairs.append(ks)
    suspect = {m["image"] for m in out if m["status"] == "outlier"}
    for ks in pairs:
        bad = [k for k in ks if out[k]["image"] in suspect]
        if len(bad) == 1:
            for k in ks:
                out[k]["status"] = "outlier" if k == bad[0] else "untested"
        else:
            for k in ks:
                out[k]["status"] = "undecided"
    return out


def default_tolerance_m(gsd_m: float) -> float:
    """The tolerance when the job gives none: 50 ground pixels (7.5 m at 0.15 m), far above a marking error of a few
    pixels and the relief displacement of a few metres of terrain-height error, far below a mark on another
    feature across the frame."""
    return 50.0 * float(gsd_m)
