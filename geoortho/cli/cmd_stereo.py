"""``geoortho stereo IMG1 IMG2 [IMG3 ...] -o DSM.tif``: a DSM from the images themselves.

Rectifies the pair from its models (``geoortho rectify``'s calibrated method), matches it densely (census + SGM,
sub-pixel refinement, left-right check), triangulates through the models and grids the points: ``DSM.tif`` has three
bands, the per-cell median height in metres above the models' ellipsoid (NaN without points), the number of points and
their spread (median absolute deviation, metres); tagged ``VERTICAL_REFERENCE=ellipsoid`` (give
``--dem-vertical ellipsoid`` when using it as a DEM). Frame pairs are rectified as a whole; pushbroom and RPC pairs
(models that are not central projections) in epipolar tiles (``geoortho.stereo.satellite``). With three or more
images the pairs are chosen from the models (overlap, base-to-height ratio, a cap per image), each matched, and all
fused into one DSM (``geoortho.stereo.fusion``); ``--dem`` predicts the disparity ranges from a DEM
(``geoortho.stereo.ranges``) instead of from the tie points alone, ``--ranges pyramid`` from a coarser level of the
pair; ``--cost ncc`` matches with NCC instead of census.
"""

from __future__ import annotations

import os

import click
import numpy as np

from ..errors import ConfigError, InputFileError
from .cmd_rectify import _finite, _read
from .options import ModelChoice, check_outputs, overwrite_option, res_option, terrain_options

def _satellite_line(s):
    line = (f"stereo: {s['tiles']} epipolar tiles, stated vertical disparity max {s['stated_vertical_max_px']:.3f} px"
            f"; {s['points']} points, {s['cells_with_height']} of {s['cells']} cells with a height; matched "
            f"{s['matched_fraction']:.1%} of the rectified pixels; ranges {s['ranges']}, cost volume "
            f"{s['cost_volume'] / 1e6:.1f} M")
    if s.get("tiles_corrected"):
        line += (f"; pointing correction {s['shift_px'][0]:.2f}..{s['shift_px'][1]:.2f} px, tie points after it: "
                 f"worst tile median {s['worst_tile_after_median_abs_px']:.3f} px, p95 "
                 f"{s['worst_tile_after_p95_abs_px']:.3f} px")
        if "worst_tile_holdout_p95_abs_px" in s:  # independent tie points (held out of the correction's fit)
            line += (f", held out: median {s['worst_tile_holdout_median_abs_px']:.3f} px, p95 "
                     f"{s['worst_tile_holdout_p95_abs_px']:.3f} px")
    return line


def _models(registry, images, model_files, manifest):
    if model_files and manifest:
        raise ConfigError("give --model FILE (once per image) or --models MANIFEST, not both", field="--model")
    if model_files and len(model_files) != len(images):
        raise ConfigError(f"--model is given once per image ({len(images)} times), got {len(model_files)}",
                          field="--model")
    choices = ([ModelChoice(model_file=f) for f in model_files] if model_files
               else [ModelChoice(manifest_path=manifest)] * len(images))
    return [c.open(registry, img) for c, img in zip(choices, images)]


def _check_args(images, resolution_m, dem_margin_m, max_pairs, min_overlap, min_bh):
    if len(images) < 2:
        raise ConfigError(f"stereo takes two or more images, got {len(images)}", field="IMAGES")
    for p in images:
        if not os.path.isfile(p):
            raise InputFileError("no such image", path=p)
    if len({os.path.realpath(p) for p in images}) != len(images):
        raise ConfigError("an image is given twice", field="IMAGES")
    if resolution_m is not None and not (np.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"--res must be a positive number of metres, got {resolution_m}", field="--res")
    if not (np.isfinite(dem_margin_m) and dem_margin_m >= 0):
        raise ConfigError(f"--dem-margin must be >= 0 m, got {dem_margin_m}", field="--dem-margin")
    if max_pairs < 1:
        raise ConfigError(f"--max-pairs-per-image must be at least 1, got {max_pairs}", field="--max-pairs-per-image")
    if not 0 <= min_overlap < 1:
        raise ConfigError(f"--min-overlap must be in [0, 1), got {min_overlap}", field="--min-overlap")
    if not 0 <= min_bh < 1:
        raise ConfigError(f"--min-base-to-height must be in [0, 1), got {min_bh}", field="--min-base-to-height")


def _pair_lines(summary, images):
    names = [os.path.basename(p) for p in images]
    for p in summary["pairs"]:
        i, j = p["images"]
        what = "selected" if p["selected"] else "not used"
        line = f"stereo: pair {names[i]} + {names[j]}: {what}: {p['reason']}"
        if p.get("failed"):
            line += f"; {p['failed']}"
        elif "points" in p:
            line += f"; {p['points']} points, {p.get('cells_with_height', 0)} cells"
        yield line


def _frame_line(summary):
    vd = summary["rectification"]["vertical_disparity"]
    line = (f"stereo: {summary['points']} points, {summary['cells_with_height']} of {summary['cells']} cells "
            f"with a height at {summary['resolution_m']:.3g} m; matched {summary['matched_fraction']:.1%} of the "
            f"rectified pixels; vertical disparity of tie points median {vd['median_abs_px']:.3f} px, p95 "
            f"{vd['p95_abs_px']:.3f} px")
    if "dem_ranges" in summary:
        r = summary["dem_ranges"]
        line += (f"; disparities from the DEM {summary['disparity_range'][0]}..{summary['disparity_range'][1]} px "
                 f"in {len(r['tiles'])} tiles (tie points: {summary['tie_disparity_range'][0]}.."
                 f"{summary['tie_disparity_range'][1]} px)")
    if "pyramid" in summary:
        r = summary["pyramid"]
        line += (f"; disparities from the x{r['factor']} level {summary['disparity_range'][0]}.."
                 f"{summary['disparity_range'][1]} px in {len(r['tiles'])} tiles, median block width "
                 f"{r.get('median_width_px', float('nan')):.0f} px (tie points: {summary['tie_disparity_range'][0]}.."
                 f"{summary['tie_disparity_range'][1]} px)")
    return line + f"; cost volume {summary['cost_volume'] / 1e6:.1f} M"


def _run(images, models, terrain, resolution_m, grid_crs, matching, fusion, max_pairs, min_overlap, min_bh):
    from ..stereo.fusion import fused_dsm, satellite_pair_dsm
    from ..stereo.pipeline import stereo_dsm
    from ..stereo.satellite import is_central

    data = [_read(p) for p in images]
    satellite = not all(is_central(m) for m in models)
    if len(images) > 2:
        return "fused", fused_dsm([d for d, _ in data], models, valids=[v for _, v in data], resolution_m=resolution_m,
                                  crs=grid_crs, dem=terrain, fusion=fusion, max_pairs_per_image=max_pairs,
                                  min_overlap=min_overlap, base_to_height=(min_bh, 1.0), **matching)
    (d1, v1), (d2, v2) = data
    if satellite:
        return "satellite", satellite_pair_dsm(d1, d2, *models, resolution_m=resolution_m, crs=grid_crs, valid1=v1,
                                               valid2=v2, dem=terrain, **matching)
    return "frame", stereo_dsm(d1, d2, *models, resolution_m=resolution_m, crs=grid_crs, valid1=v1, valid2=v2,
                               dem=terrain, **matching)


def _matching(terrain, ranges, pyramid_factor, cost, dem_margin_m, margin_px, n_images, satellite):
    """The pairs' matching options (``stereo_dsm``'s, ``satellite_pair_dsm``'s) from the command line's."""
    if ranges == "dem" and terrain is None:
        raise ConfigError("--ranges dem needs --dem DEM or --height H", field="--ranges")
    if margin_px is not None and margin_px < 0:
        raise ConfigError(f"--disparity-margin must be >= 0 px, got {margin_px}", field="--disparity-margin")
    out = {"ranges": ranges, "pyramid_factor": pyramid_factor, "dem_margin_m": dem_margin_m,
           "sgm_options": {"cost": cost}}
    if margin_px is not None:
        if satellite:
            raise ConfigError("--disparity-margin is for frame pairs (satellite tiles' ranges come from heights)",
                              field="--disparity-margin")
        if n_images > 2:
            raise ConfigError("--disparity-margin is for a pair (two images)", field="--disparity-margin")
        out["margin_px"] = margin_px
    return out


@click.command("stereo")
@click.argument("images", nargs=-1, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="The DSM GeoTIFF to write.")
@click.option("--model", "model_files", multiple=True, type=click.Path(dir_okay=False),
              help="An image's sensor model from FILE, once per image in the images' order.")
@click.option("--models", "manifest", type=click.Path(), default=None,
              help="An adjustment's OUTDIR/models.json (or OUTDIR): the images' adjusted models.")
@res_option("DSM cell size in metres (default: twice the first image's GSD; satellite images: their GSD).")
@click.option("--crs", default=None, help="DSM CRS (default: the UTM zone of the images).")
@terrain_options
@click.option("--dem-margin", "dem_margin_m", type=float, default=5.0, show_default=True, metavar="M",
              help="With --dem/--height: the DEM's heights widened by M metres each side before they are projected "
                   "into disparity ranges.")
@click.option("--ranges", type=click.Choice(["full", "dem", "pyramid"]), default=None,
              help="Disparity ranges: the tie points' one for the whole pair (full; the default without --dem), per "
                   "block from the DEM (dem; the default with --dem/--height), or per block from the pair reduced "
                   "--pyramid-factor times and matched over the tie points' range (pyramid: coarse to fine).")
@click.option("--pyramid-factor", type=click.Choice(["2", "4"]), default="4", show_default=True,
              help="--ranges pyramid: the coarse level's reduction.")
@click.option("--cost", type=click.Choice(["census", "ncc"]), default="census", show_default=True,
              help="Matching cost: census 7 x 7 (Hamming) or zero-mean NCC 7 x 7 (lower sub-pixel error, more "
                   "errors over 1 px, twice the time).")
@click.option("--disparity-margin", "margin_px", type=int, default=None, metavar="PX",
              help="Two frame images: widening of the tie points' disparity range on each side (default 4 px).")
@click.option("--fusion", type=click.Choice(["points", "dsms"]), default=None,
              help="Three or more images: fuse all pairs' points (per-cell median; the default for frame images) or "
                   "the pairs' DSMs (per-cell median with an agreement test; the default, and the only one, for "
                   "satellite images).")
@click.option("--max-pairs-per-image", "max_pairs", type=int, default=2, show_default=True, metavar="N",
              help="Three or more images: an image is in at most N of the chosen pairs.")
@click.option("--min-overlap", type=float, default=0.3, show_default=True, metavar="F",
              help="Three or more images: a pair needs this fraction of each image seen by the other.")
@click.option("--min-base-to-height", "min_bh", type=float, default=0.05, show_default=True, metavar="F",
              help="Three or more images: a pair needs at least this base-to-height ratio (short bases give less "
                   "precise heights; raising it leaves out along-strip pairs, and the ground only they see).")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the run's summary (rectification report, disparity ranges, pairs, counts) as JSON.")
@overwrite_option
@click.pass_obj
def command(registry, images, output, model_files, manifest, resolution_m, crs, terrain, dem_margin_m, ranges,
            pyramid_factor, cost, margin_px, fusion, max_pairs, min_overlap, min_bh, report_path, overwrite):
    """The DSM of two or more frame or satellite (RPC, pushbroom) images from their images and models (rectify,
    census + SGM, triangulate, grid; three or more: pairs chosen from the models, fused).

    Writes DSM.tif: band 1 the median height (metres above the ellipsoid; NaN where nothing was matched), band 2
    the point count, band 3 the spread (MAD, metres). --dem DEM (with --dem-vertical / --geoid-grid as for
    ortho) predicts the disparity ranges from the DEM instead of the tie points alone; --ranges pyramid from a
    coarser level of the pair.
    """
    from ..crs import as_crs

    _check_args(images, resolution_m, dem_margin_m, max_pairs, min_overlap, min_bh)
    grid_crs = as_crs(crs, what="--crs") if crs is not None else None
    models = _models(registry, list(images), model_files, manifest)
    from ..stereo.satellite import is_central

    matching = _matching(terrain, ranges, int(pyramid_factor), cost, dem_margin_m, margin_px, len(images),
                         not all(is_central(m) for m in models))
    outputs = [output] + ([report_path] if report_path else [])
    extra = list(model_files) + ([manifest] if manifest else []) + list(getattr(terrain, "paths", []) or [])
    check_outputs(outputs, inputs=list(images) + extra, overwrite=overwrite)
    kind, (dsm, summary) = _run(images, models, terrain, resolution_m, grid_crs, matching, fusion, max_pairs,
                                min_overlap, min_bh)
    from ..atomic import output_set, write_json

    with output_set():
        from ..stereo.dsmfile import write_dsm

        write_dsm(output, dsm.grid, {"height_ellipsoid_m": dsm.height, "count": dsm.count, "spread_m": dsm.spread})
        if report_path:
            write_json(report_path, _finite({"images": [os.path.abspath(p) for p in images], **summary}))
    if kind == "satellite":
        line = _satellite_line(summary)
        if "tile_heights_from_dem_m" in summary:
            hs = np.array(summary["tile_heights_from_dem_m"])
            line += f"; tile heights from the DEM {hs[:, 0].min():.1f}..{hs[:, 1].max():.1f} m"
        click.echo(line)
    elif kind == "frame":
        click.echo(_frame_line(summary))
    else:
        for line in _pair_lines(summary, images):
            click.echo(line)
        click.echo(f"stereo: {summary['pairs_used']} pairs fused ({summary['fusion']}): {summary['points']} points, "
                   f"{summary['cells_with_height']} of {summary['cells']} cells with a height at "
                   f"{summary['resolution_m']:.3g} m")
