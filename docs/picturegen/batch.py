"""docs/batch.md's picture: the Toledo orthomosaic of one batch job (the page's job file and command)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import read_rgb, save


def toledo(work: Path, out: Path) -> dict:
    """The job's orthomosaic at a third of its size, white where no image sees the ground."""
    from make_pictures import run_documented

    run_documented("batch.md", out.name, work)
    mosaic = work / "out" / "orthomosaic" / "orthomosaic.tif"
    rgb, v = read_rgb(mosaic, decimate=3)
    rgb[~v] = 255
    save(out, rgb, quality=90)
    rep = work / "out" / "report" / "report.json"
    figures = json.loads(rep.read_text()) if rep.exists() else {}
    return {k: figures[k] for k in ("adjustment", "mosaic", "stages") if k in figures}


#: Toledo's gcp_list names every point but HV02, which the reader names by its coordinates
NAMES = {"274915.887_4603307.715_400.000": "HV02"}


def toledo_gcp(work: Path, out: Path) -> dict:
    """examples/toledo/job.yaml's orthomosaic (the gcp_list's points used horizontally) at a third of its size,
    with the points drawn: a yellow cross and name at each stated position, a green dot where each unflagged mark
    puts the point (its image's adjusted model onto the orthos' terrain), a red ring at a flagged mark inside."""
    import cv2
    import rasterio
    from pyproj import Transformer

    from make_pictures import run_documented

    run_documented("batch.md", out.name, work)
    mosaic = work / "out" / "orthomosaic" / "orthomosaic.tif"
    f = 3
    rgb, v = read_rgb(mosaic, decimate=f)
    rgb[~v] = 255
    rep = json.loads((work / "out" / "report" / "report.json").read_text())
    acc = rep["stages"]["accuracy"]
    with rasterio.open(mosaic) as ds:
        inv, crs = ~ds.transform, ds.crs
    to_grid = Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def pixel(x, y):
        c, r = inv * (x, y)
        return int(round(c / f)), int(round(r / f))

    img = np.ascontiguousarray(rgb)
    stated = {}
    for m in acc["mark_test"]["marks"]:
        x, y = to_grid.transform(m["lon"], m["lat"])
        stated[m["point"]] = (x - m["dx"], y - m["dy"], m["kind"])
        flagged = m["status"] in ("outlier", "undecided")
        cv2.circle(img, pixel(x, y), 7 if flagged else 3, (220, 0, 0) if flagged else (0, 200, 0), 2, cv2.LINE_AA)
    for pid, (x, y, kind) in stated.items():
        c, r = pixel(x, y)
        cv2.drawMarker(img, (c, r), (255, 220, 0), cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
        text = f"{NAMES.get(pid, pid)} ({'check' if kind == 'check' else 'GCP'})"
        cv2.putText(img, text, (c + 8, r - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (c + 8, r - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 220, 0), 1, cv2.LINE_AA)
    h = img.shape[0]
    cv2.rectangle(img, (0, h - 68), (250, h), (40, 40, 40), -1)
    for k, text in enumerate(("yellow +: stated position", "green dot: where a mark puts it",
                              "red ring: a flagged mark")):
        cv2.putText(img, text, (8, h - 52 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
    save(out, img, quality=88)
    wf = acc.get("without_flagged") or {}
    return {"seconds": rep.get("seconds"), "mosaic": rep["stages"].get("mosaic", {}).get("shape"),
            "rmse_h_every_mark": (acc.get("assessment") or {}).get("rmse_h"),
            "rmse_h_without_flagged": (wf.get("assessment") or {}).get("rmse_h"),
            "flagged": acc["mark_test"]["flagged"]}
