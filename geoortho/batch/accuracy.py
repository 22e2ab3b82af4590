"""The batch job's accuracy stage: the product graded against the ASPRS standard at independent check points.

Each check point is measured through the adjusted block: its image observations are intersected with the adjusted
models (the bundle report's ``intersected - stated`` error, east/north/up metres in the block's tangent frame), which
is the position the orthos give that point on the true terrain. The errors are turned into the output CRS (rotated by
the grid's meridian convergence at each point) and graded by :func:`geoortho.accuracy.assess`, with the mosaic's
seamline mismatch when there is one.

Check points of unknown height (``accuracy.horizontal_only``) are measured as the orthos place them instead
(:func:`plotted_checkpoints`): each image observation through its adjusted model onto the orthos' terrain, averaged
per point, which needs neither the point's height nor rays that agree with each other. Each of those marks is tested
against the other marks of its point (:mod:`geoortho.batch.marks`: a mark on another feature is a blunder of the
mark, not an error of the product), and the points are graded twice, with every mark and with the flagged marks
left out; the flagged marks are listed with their offsets, never dropped silently.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np


def _enu_to_grid(crs, lon, lat, de, dn):
    """East/north offsets (metres) as offsets along the projected CRS's x/y axes, at each point."""
    from pyproj import CRS, Proj

    c = CRS.from_user_input(crs)
    if not c.is_projected:
        return de, dn
    gamma = np.radians(Proj(c).get_factors(lon, lat).meridian_convergence)
    # grid north is rotated by gamma (clockwise positive) from true north
    dx = de * np.cos(gamma) - dn * np.sin(gamma)
    dy = de * np.sin(gamma) + dn * np.cos(gamma)
    return dx, dy


def measured_checkpoints(control, report: dict, crs, *, horizontal_only: bool = False):
    """(ids, x, y, z) stated and measured in ``crs`` for every check point the adjustment measured ((ids, x, y)
    with ``horizontal_only``: heights unknown)."""
    from ..crs import transform_xy

    errors = {p["id"]: p["error_enu_m_after"] for p in report["check_points"]["points"]}
    keep = [i for i, (pid, k) in enumerate(zip(control.ids, control.kind))
            if k == "check" and pid in errors and all(v is not None and math.isfinite(v) for v in errors[pid])]
    ids = tuple(control.ids[i] for i in keep)
    if not ids:  # none measured (pyproj refuses empty arrays)
        return ((), (), ()), ((), (), ())
    lon, lat, h = control.lon[keep], control.lat[keep], control.h[keep]
    err = np.array([errors[i] for i in ids], dtype=float).reshape(-1, 3)
    x, y = transform_xy("EPSG:4326", crs, lon, lat)
    dx, dy = _enu_to_grid(crs, lon, lat, err[:, 0], err[:, 1])
    if horizontal_only:
        return (ids, x, y), (ids, x + dx, y + dy)
    return (ids, x, y, h), (ids, x + dx, y + dy, h + err[:, 2])


def plotted_marks(control, models: dict, terrain, crs) -> list[dict]:
    """Every image mark of every point (control and check) in the job's images through its image's adjusted model
    onto the orthos' terrain: where that image's ortho shows the marked pixel. One dict per mark: ``point``,
    ``kind``, ``image``, ``lon``, ``lat`` and its offset from the point's stated position in ``crs`` (``dx``,
    ``dy``). Marks in images outside the job, or whose ray misses the terrain, are left out."""
    from ..crs import transform_xy

    by_name = {}
    for image, m in models.items():
        by_name[os.path.basename(image)] = by_name[os.path.splitext(os.path.basename(image))[0]] = m
    marks = []
    for k, (i, name) in enumerate(zip(control.obs_point, control.obs_image)):
        m = by_name.get(name) or by_name.get(os.path.splitext(name)[0])
        if m is None:
            continue  # an image outside the job
        lon, lat, _ = m.image_to_ground_dem(control.obs_xy[k, 0], control.obs_xy[k, 1], terrain)
        if not (np.isfinite(lon) and np.isfinite(lat)):
            continue
        i = int(i)
        x, y = transform_xy("EPSG:4326", crs, np.array([float(lon), float(control.lon[i])]),
                            np.array([float(lat), float(control.lat[i])]))
        marks.append({"point": control.ids[i], "kind": control.kind[i], "image": name, "lon": float(lon),
                      "lat": float(lat), "dx": round(float(x[0] - x[1]), 3), "dy": round(float(y[0] - y[1]), 3)})
    return marks


def plotted_checkpoints(control, marks: list[dict], crs, *, leave_out=()):
    """Horizontal-only check points as the orthos place them: the mean of each check point's ``marks``
    (:func:`plotted_marks`) whose ``status`` is not in ``leave_out``. Returns ``(ids, x, y)`` stated and measured
    in ``crs`` and, per point, its marks (image, offset from the stated position, test status).

    Needs no height of the point and no agreement between its marks' rays (unlike the adjustment's intersection):
    what is measured is the product, as a person measuring the point in the orthos would.
    """
    from ..crs import transform_xy

    ids, sx, sy, mx, my, spread = [], [], [], [], [], []
    for i, (pid, kind) in enumerate(zip(control.ids, control.kind)):
        own = [m for m in marks if m["point"] == pid and m.get("status") not in leave_out]
        if kind != "check" or not own:
            continue
        x0, y0 = transform_xy("EPSG:4326", crs, float(control.lon[i]), float(control.lat[i]))
        ids.append(pid)
        sx.append(float(x0))
        sy.append(float(y0))
        mx.append(float(x0) + float(np.mean([m["dx"] for m in own])))
        my.append(float(y0) + float(np.mean([m["dy"] for m in own])))
        spread.append([{k: m[k] for k in ("image", "dx", "dy", "status", "from_median_m") if k in m} for m in own])
    t = tuple(ids)
    return (t, np.array(sx), np.array(sy)), (t, np.array(mx), np.array(my)), dict(zip(t, spread))


def _grade(stated, measured, out_json, *, crs, options, gsd_m, mosaic, title) -> dict:
    """:func:`geoortho.accuracy.assess` of one set of check points; its JSON and HTML beside ``out_json``."""
    from ..accuracy import assess
    from ..accuracy.report import write_report

    mismatch = ((mosaic or {}).get("seam_mismatch_m") or {}).get("rms_m")
    a = assess(stated, measured, gsd_m=gsd_m, class_cm=options.get("class_cm"), crs=crs,
               survey_rmse_h_cm=options.get("survey_rmse_h_cm"),
               seamline_mismatch_cm=None if mismatch is None else 100.0 * mismatch)
    html = out_json[:-5] + ".html" if out_json.endswith(".json") else out_json + ".html"
    write_report(a, html, out_json, title=title)
    with open(out_json, encoding="utf-8") as f:
        return {"json": out_json, "html": html, "assessment": json.load(f), "n": len(stated[0])}


def _mark_test(control, plotted, crs, options, gsd_m) -> dict:
    """Every mark plotted and tested (:mod:`geoortho.batch.marks`); the flagged ones listed."""
    from .marks import FLAGGED, RULE, check_marks, default_tolerance_m

    tol = options.get("mark_tolerance_m") or default_tolerance_m(gsd_m)
    marks = check_marks(plotted_marks(control, *plotted, crs), tol)
    flagged = [{k: m[k] for k in ("point", "kind", "image", "status", "from_median_m", "dx", "dy")}
               for m in marks if m["status"] in FLAGGED]
    return {"tolerance_m": tol, "rule": RULE, "marks": marks, "flagged": flagged}


def grade_checkpoints(checkpoints, control_crs, adjust_report_path, out_json, *, crs, options, gsd_m,
                      mosaic=None, plotted=None) -> dict:
    """Grade the check points of the control files ``checkpoints`` (points of kind ``check``: a check-point file,
    or the control CSV of held-out points); write the assessment's JSON and HTML beside ``out_json``.

    Check points of unknown height with ``plotted`` (``(models, terrain)``) are measured as the orthos place them,
    every mark tested against its point's other marks (:mod:`geoortho.batch.marks`), and graded twice: with every
    mark (``assessment``, ``out_json``) and with the flagged marks left out (``without_flagged``, its JSON
    ``*-without-flagged.json``), the flagged marks listed under ``mark_test``.
    """
    from .marks import FLAGGED
    from ..bundle.control import read_control

    with open(adjust_report_path, encoding="utf-8") as f:
        report = json.load(f)
    files = [checkpoints] if isinstance(checkpoints, str) else list(checkpoints)
    control = read_control(files[0], crs=control_crs, kind="check")
    for f in files[1:]:
        control = control.merged(read_control(f, crs=control_crs, kind="check"))
    horizontal = bool(options.get("horizontal_only"))
    spread = test = None  # each mark's offset and the mark test, when plotted
    if horizontal and plotted is not None:  # (models, terrain): the check points as the orthos place them
        test = _mark_test(control, plotted, crs, options, gsd_m)
        stated, measured, spread = plotted_checkpoints(control, test["marks"], crs)
    else:
        stated, measured = measured_checkpoints(control, report, crs, horizontal_only=horizontal)
    if not stated[0]:
        return {"outputs": [], "n": 0, "horizontal_only": horizontal, "assessment": None,
                "why": "no check point could be measured (none is seen in the job's images, or their image "
                       "observations do not intersect)"}
    kw = dict(crs=crs, options=options, gsd_m=gsd_m, mosaic=mosaic)
    out = {**_grade(stated, measured, out_json, title="Check-point accuracy of the orthomosaic", **kw),
           "horizontal_only": horizontal, "observations": spread,
           "measured": "plotted through the orthos" if spread is not None else "intersected by the adjustment"}
    out["outputs"] = [out["json"], out["html"]]
    if test is not None:
        out["mark_test"] = test
        kept = plotted_checkpoints(control, test["marks"], crs, leave_out=FLAGGED)
        out["without_flagged"] = {"n": len(kept[0][0]), "assessment": None, "points": list(kept[0][0]),
                                  "left_out": sorted(set(stated[0]) - set(kept[0][0]))}
        if kept[0][0]:
            path = (out_json[:-5] if out_json.endswith(".json") else out_json) + "-without-flagged.json"
            g = _grade(kept[0], kept[1], path, title="Check-point accuracy, flagged marks left out", **kw)
            out["without_flagged"].update(g)
            out["outputs"] += [g["json"], g["html"]]
    return out
