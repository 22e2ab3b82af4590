"""The batch job's products beside the rasters: STAC items, ``report/report.json`` and one HTML report.

The HTML page is self-contained (inline SVG and embedded PNGs): the image footprints on the output grid, the
adjustment's tie-point residuals per image and the check points' horizontal errors, the mosaic's seam map (its
source index), the DSM stage's figures and a hillshade of the DSM (with ``dsm.enabled``), the time of each stage,
the ASPRS statement, and the exact job settings, so the run can be reproduced.
"""

from __future__ import annotations

import base64
import html
import json
import os

import numpy as np
import yaml

from ..atomic import write_text

_PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                     [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)


def stac_item(path: str, name: str, *, media_type: str | None = None, properties: dict | None = None) -> dict:
    """The STAC item of one product (projection and raster extensions, through rio-stac), as a dict: made by the
    task that wrote the product (in parallel), linked into the catalog by :func:`stac_items`. ``media_type``:
    the asset's (default a COG's); ``properties``: added to the item's (title, description)."""
    import pystac
    from rio_stac import create_stac_item

    return create_stac_item(path, id=name, asset_name="data", asset_roles=["data"], properties=properties,
                            asset_media_type=media_type or pystac.MediaType.COG, with_proj=True,
                            with_raster=True).to_dict()


#: The catalog of a job's products (its id and description)
CATALOG = ("geoortho-batch", "Products of a geoortho batch job")


def write_items(products: dict, stac_dir: str, items: dict | None = None) -> list[str]:
    """Each product's STAC item (``items[name]`` when its task made it, else made here) written where the job's
    catalog in ``stac_dir`` links it (``NAME/NAME.json``, its links to the catalog, its asset relative), as
    :func:`stac_items` writes them: a STAC task writes its orthos' items, so the client only links them."""
    import pystac

    catalog = pystac.Catalog(id=CATALOG[0], description=CATALOG[1])
    for name, path in products.items():
        made = (items or {}).get(name)
        catalog.add_item(pystac.Item.from_dict(made or stac_item(path, name)))
    catalog.normalize_hrefs(stac_dir)
    written = []
    for item in catalog.get_items():
        item.assets["data"].href = os.path.relpath(products[item.id], os.path.dirname(item.get_self_href()))
        write_text(item.get_self_href(), json.dumps(item.to_dict(), indent=1))
        written.append(item.get_self_href())
    return written


def stac_items(paths: dict, stac_dir: str, items: dict | None = None, written: dict | None = None) -> list[str]:
    """A STAC item per product and a catalog linking them: the items of ``written`` (name -> its item file, by
    :func:`write_items`) are linked as they are, the others written first (``items[name]`` when its task made it,
    else made here). Returns the catalog's path, then the items' in the order of ``paths``."""
    import pystac

    written = dict(written or {})
    todo = {n: p for n, p in paths.items() if n not in written}
    written.update(zip(todo, write_items(todo, stac_dir, items)))
    catalog = pystac.Catalog(id=CATALOG[0], description=CATALOG[1])
    catalog.normalize_hrefs(stac_dir)
    d = catalog.to_dict()  # its links: root, then self; the items' go between, as pystac's own catalog has them
    links = [link for link in d["links"] if link["rel"] != "self"]
    links += [{"rel": "item", "href": os.path.abspath(written[n]), "type": pystac.MediaType.GEOJSON} for n in paths]
    d["links"] = links + [link for link in d["links"] if link["rel"] == "self"]
    write_text(catalog.get_self_href(), json.dumps(d, indent=1))
    return [catalog.get_self_href(), *(written[n] for n in paths)]


def _svg_footprints(plan, width=520) -> str:
    xmin, ymin, xmax, ymax = plan.bounds
    s = width / max(xmax - xmin, ymax - ymin, 1e-9)
    h = (ymax - ymin) * s
    polys = []
    for k, im in enumerate(plan.images):
        x, y = np.asarray(im.footprint[0]), np.asarray(im.footprint[1])
        pts = " ".join(f"{(a - xmin) * s:.1f},{(ymax - b) * s:.1f}" for a, b in zip(x, y))
        c = "#%02x%02x%02x" % tuple(_PALETTE[k % len(_PALETTE)])
        polys.append(f'<polygon points="{pts}" fill="{c}" fill-opacity="0.08" stroke="{c}"><title>'
                     f'{html.escape(os.path.basename(im.image))}</title></polygon>')
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h:.0f}" '
            f'style="border:1px solid #ccc">{"".join(polys)}</svg>')


def _svg_bars(rows, width=520) -> str:
    """Horizontal bars of (label, before, after) tie-point RMS (px)."""
    if not rows:
        return "<p>No adjustment in this job.</p>"
    top = max(max(b or 0, a or 0) for _, b, a in rows) or 1.0
    bar_h, out = 12, []
    for i, (label, b, a) in enumerate(rows):
        y = i * (bar_h + 4)
        out.append(f'<text x="0" y="{y + 10}" font-size="10">{html.escape(label)}</text>')
        for v, c, dy in ((b, "#bbb", 0), (a, "#1f77b4", 6)):
            if v is not None:
                out.append(f'<rect x="160" y="{y + dy}" width="{(width - 200) * v / top:.1f}" height="6" fill="{c}"/>')
        out.append(f'<text x="{width - 36}" y="{y + 10}" font-size="10">{(a or 0):.2f}</text>')
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{len(rows) * (bar_h + 4)}">'
            f'{"".join(out)}</svg><p>Tie-point RMS per image, px: grey before, blue after.</p>')


def _svg_errors(points, width=300, what="Check-point horizontal errors") -> str:
    if not points:
        return "<p>No check points.</p>"
    d = np.array([[p["dx"] or 0.0, p["dy"] or 0.0] for p in points], float)
    r = max(float(np.abs(d).max()) * 1.2, 1e-3)
    s = width / (2 * r)
    dots = "".join(f'<circle cx="{(x + r) * s:.1f}" cy="{(r - y) * s:.1f}" r="3" fill="#d62728">'
                   f'<title>{html.escape(str(p["id"]))}: {100 * np.hypot(x, y):.1f} cm</title></circle>'
                   for (x, y), p in zip(d, points))
    axes = (f'<line x1="0" y1="{width / 2}" x2="{width}" y2="{width / 2}" stroke="#ccc"/>'
            f'<line x1="{width / 2}" y1="0" x2="{width / 2}" y2="{width}" stroke="#ccc"/>')
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{width}" style="border:1px solid '
            f'#ccc">{axes}{dots}</svg><p>{what} (x east, y north), half-width '
            f'{100 * r:.1f} cm.</p>')


def _seam_png(index_path: str, max_side: int = 520) -> str:
    import cv2
    import rasterio

    with rasterio.open(index_path) as ds:
        f = max(1, int(np.ceil(max(ds.width, ds.height) / max_side)))
        idx = ds.read(1, out_shape=(max(1, ds.height // f), max(1, ds.width // f)))
        nodata = ds.nodata
    rgb = _PALETTE[np.mod(idx.astype(np.int64), len(_PALETTE))]
    if nodata is not None:
        rgb[idx == nodata] = 255
    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    return f'<img alt="seam map" src="data:image/png;base64,{base64.b64encode(png.tobytes()).decode()}"/>'


def _dsm_png(path: str, max_side: int = 520) -> str:
    """The DSM's heights as a small picture: a hillshade (sun in the north-west) tinted by height, holes white."""
    import cv2
    import rasterio

    with rasterio.open(path) as ds:
        f = max(1, int(np.ceil(max(ds.width, ds.height) / max_side)))
        h = ds.read(1, out_shape=(max(1, ds.height // f), max(1, ds.width // f))).astype(np.float64)
        cell = abs(ds.transform.a) * ds.width / h.shape[1]
    ok = np.isfinite(h)
    if not ok.any():
        return "<p>No cell of the DSM has a height.</p>"
    z = np.where(ok, h, np.nanmedian(h))
    gy, gx = np.gradient(z, cell)  # per row (southward) and per column (eastward)
    # the surface normal (-dz/dx, -dz/dy_north, 1) against the sun (azimuth 315, altitude 45 degrees)
    shade = np.clip((0.5 * gx + 0.5 * gy + np.sqrt(0.5)) / np.sqrt(1 + gx * gx + gy * gy), 0, 1)
    lo, hi = np.percentile(h[ok], [2, 98])
    tint = cv2.applyColorMap(np.clip(255 * (z - lo) / max(hi - lo, 1e-6), 0, 255).astype(np.uint8),
                             cv2.COLORMAP_VIRIDIS).astype(np.float64)
    rgb = (tint * (0.35 + 0.65 * shade[..., None])).astype(np.uint8)
    rgb[~ok] = 255
    _, png = cv2.imencode(".png", rgb)
    return (f'<img alt="DSM hillshade" src="data:image/png;base64,{base64.b64encode(png.tobytes()).decode()}"/>'
            f'<p>Hillshade tinted by height ({lo:.1f} .. {hi:.1f} m above the ellipsoid, 2-98 %); white: no '
            f'pair matched.</p>')


def _dsm_section(d: dict) -> str:
    """The DSM stage's part of the report: its completeness, layers and pairs, and a preview."""
    if not d or not d.get("dsm"):
        return ""
    lay = d.get("layers") or {}
    pct = (lambda v: f"{100 * v:.1f} %" if isinstance(v, (int, float)) else "-")
    pair = (lambda v: f"{v[0]:.3g} / {v[1]:.3g}" if v else "-")
    rows = {"DSM": d["dsm"], "grid (rows, cols), cell": f"{d.get('shape')}, {d.get('res', 0):g}",
            "cells with a height": f"{lay.get('cells_with_height', '-')} of {lay.get('cells', '-')} "
                                   f"({pct(lay.get('completeness'))} of the grid)",
            "completeness inside the data": f"{pct(lay.get('completeness_inside_data'))} "
                                            f"({lay.get('cells_hole_filled', 0)} cells of holes)",
            "count (points per cell): median / p90": pair(lay.get("count_median_p90")),
            "spread (m): median / p90": pair(lay.get("spread_m_median_p90")),
            "cells by number of pairs": ", ".join(f"{k}: {v}" for k, v in (lay.get("cells_by_pairs") or {}).items()),
            "heights 5-95 % (m, ellipsoid)": pair(lay.get("height_m_p5_p95")),
            "cells rejected by the agreement test": d.get("cells_rejected_by_agreement", "-")}
    head = "<tr><th>pair</th><th>ranges</th><th>cost</th><th>matched</th><th>cells</th><th>B/H</th></tr>"
    bh = {" + ".join(c["images"]): c.get("base_to_height") for c in ((d.get("choice") or {}).get("pairs") or [])}
    body = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v.get('ranges', '-')))}</td>"
        f"<td>{html.escape(str(v.get('cost', '-')))}</td><td>{pct(v.get('matched_fraction'))}</td>"
        f"<td>{v.get('cells_with_height', '-')}</td><td>{_m(bh.get(k))}</td></tr>"
        for k, v in (d.get("pairs_used") or {}).items())
    body += "".join(f"<tr><td>{html.escape(k)}</td><td colspan=5>failed: {html.escape(str(v))}</td></tr>"
                    for k, v in (d.get("failed") or {}).items())
    preview = _dsm_png(d["dsm"]) if os.path.exists(d["dsm"]) else "<p>The DSM file is missing.</p>"
    return (f'<h2>DSM</h2><div class="row"><div><table>{_rows(rows)}</table><h3>Pairs used</h3><table>{head}{body}'
            f'</table></div><div>{preview}</div></div>')


def _rows(d: dict) -> str:
    return "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in d.items())


def _how_measured(acc: dict) -> str:
    if not acc:
        return "-"
    how = acc.get("measured") or "intersected by the adjustment"
    return how + ("; horizontally only (their heights are unknown: no vertical figures)"
                  if acc.get("horizontal_only") else "")


def _statement(acc: dict) -> str:
    """The assessment's Edition 2 statements (the ASPRS wording), one paragraph."""
    e = acc.get("edition2") or {}
    return " ".join(e.get("statements") or ()) or e.get("statement") or e.get("horizontal") or "-"


def _m(v) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) else "-"


def _accuracy_rows(res: dict) -> dict:
    """The summary's check-point rows: the figures with every mark and, after the mark test, without the flagged
    marks (which are named)."""
    acc = res.get("assessment") or {}
    rows = {"check points": res.get("why") or acc.get("n", "-"), "check points measured": _how_measured(res),
            "RMSE_H (m)" + (", every mark" if res.get("mark_test") else ""): _m(acc.get("rmse_h")),
            "ASPRS statement" + (", every mark" if res.get("mark_test") else ""): _statement(acc)}
    test = res.get("mark_test")
    if test:
        wf = res.get("without_flagged") or {}
        a = wf.get("assessment") or {}
        rows[f"marks flagged (tolerance {test['tolerance_m']:g} m)"] = "; ".join(
            f"{m['point']} in {m['image']} ({m['status']}, {m['from_median_m']} m from its point's median)"
            for m in test["flagged"]) or "none"
        left = f" ({', '.join(wf['left_out'])} left out: no unflagged mark)" if wf.get("left_out") else ""
        rows["RMSE_H (m), flagged marks left out"] = f"{_m(a.get('rmse_h'))} over {wf.get('n', 0)} points{left}"
        rows["ASPRS statement, flagged marks left out"] = _statement(a)
    return rows


def render_html(job, plan, results: dict, seconds: dict) -> str:
    adj = results.get("adjust") or {}
    acc = (results.get("accuracy") or {}).get("assessment") or {}
    mos = results.get("mosaic") or {}
    tie_rows = []
    if adj.get("report") and os.path.exists(adj["report"]):
        with open(adj["report"], encoding="utf-8") as f:
            rep = json.load(f)
        tie_rows = [(i["image"], i["tie_before"].get("rms_px"), i["tie_after"].get("rms_px")) for i in rep["images"]]
    summary = {"images": len(plan.images), "output CRS": plan.crs_name, "pixel size": f"{plan.res:g} {plan.unit}",
               "mosaic": mos.get("mosaic", "-"), "mosaic shape (rows, cols)": mos.get("shape", "-"),
               "seam mismatch RMS (m)": (mos.get("seam_mismatch_m") or {}).get("rms_m", "-"),
               **_accuracy_rows(results.get("accuracy") or {})}
    times = {k: f"{v:.1f} s (summed over tasks)" if k not in ("plan", "total") else f"{v:.1f} s"
             for k, v in seconds.items()}
    wf = ((results.get("accuracy") or {}).get("without_flagged") or {}).get("assessment") or {}
    kept = (f'<div>{_svg_errors(wf.get("points") or [], what="The same, flagged marks left out")}</div>'
            if wf else "")
    seam = _seam_png(mos["index"]) if mos.get("index") and os.path.exists(mos["index"]) else "<p>No mosaic.</p>"
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>geoortho batch report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}th{{text-align:left;padding-right:1em}}
pre{{background:#f6f6f6;padding:1em;overflow:auto}}.row{{display:flex;gap:2em;flex-wrap:wrap}}</style></head><body>
<h1>geoortho batch report</h1><table>{_rows(summary)}</table>
<h2>Footprints</h2><div class="row"><div>{_svg_footprints(plan)}</div><div><h3>Seam map</h3>{seam}</div></div>
{_dsm_section(results.get("dsm"))}
<h2>Adjustment</h2><div class="row"><div>{_svg_bars(tie_rows)}</div><div>{_svg_errors(acc.get("points") or [])}</div>{kept}</div>
<h2>Stage times</h2><table>{_rows(times)}</table>
<h2>Job settings</h2><pre>{html.escape(yaml.safe_dump(job.settings, sort_keys=False))}</pre>
</body></html>
"""


def write_products(job, plan, tasks, results: dict, out: dict, seconds: dict) -> dict:
    """STAC items, report.json and report.html; returns the products' paths."""
    by_stage: dict = {}
    for t in tasks:
        r = results.get(t.key)
        if r is not None and t.stage != "ortho" and not t.intermediate and t.summary:
            by_stage[t.stage] = r
    orthos = {t.name: results[t.key]["path"] for t in tasks if t.stage == "ortho" and t.key in results}
    written, items = {}, {}  # the orthos' items, written by the STAC tasks (any missing is made here)
    for t in tasks:
        if t.func == "stac" and t.key in results:
            written.update(results[t.key].get("written") or {})
    rasters = dict(orthos)
    if "mosaic" in by_stage:
        rasters["orthomosaic"] = by_stage["mosaic"]["mosaic"]
        items["orthomosaic"] = by_stage["mosaic"].get("stac")
    if (by_stage.get("dsm") or {}).get("dsm"):
        rasters["dsm"] = by_stage["dsm"]["dsm"]
        items["dsm"] = by_stage["dsm"].get("stac")
    stac = stac_items(rasters, out["stac"], items, written) if rasters else []
    report_json = os.path.join(out["report"], "report.json")
    report_html = os.path.join(out["report"], "report.html")
    summary = {"plan": plan.describe(), "seconds": {k: round(v, 3) for k, v in seconds.items()},
               "stages": {k: {kk: vv for kk, vv in v.items() if kk != "outputs"} for k, v in by_stage.items()},
               "orthos": orthos, "stac": stac[:1]}
    write_text(report_json, json.dumps(summary, indent=1, default=str))
    write_text(report_html, render_html(job, plan, by_stage, seconds))
    return {"report": report_html, "report_json": report_json, "orthos": out["orthos"],
            "mosaic": by_stage.get("mosaic", {}).get("mosaic"), "stac": stac[0] if stac else None,
            "accuracy": by_stage.get("accuracy", {}).get("html")}
