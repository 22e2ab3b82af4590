"""``geoortho rectify IMG1 IMG2 -o OUTDIR``: a frame pair rectified so that corresponding points share a row.

Writes to OUTDIR, all together or nothing (:func:`geoortho.atomic.output_set`):

* ``NAME1_rect.tif``, ``NAME2_rect.tif``: the rectified images (the inputs' bands and dtype, no georeference: the
  transforms are their geometry; an internal mask says where they have pixels);
* ``transforms.json``: what maps an original pixel (GDAL convention) to a rectified one: the rectified cameras (common
  rotation in ECEF, focal length, principal points, centres) or the two homographies and the fundamental matrix;
* ``report.json``: the residual vertical disparity of tie points not used to build the rectification (median and 95th
  percentile of its absolute value), each image's distortion measures, and, for ``--method uncalibrated``, the same
  measures of OpenCV's ``stereoRectifyUncalibrated`` on the same points.

The models come from the images (EXIF/XMP, camera JSON beside them), from ``--model FILE`` given once per image, or
from an adjustment's ``--models OUTDIR/models.json`` (a pair adjusted first rectifies best: see docs/stereo.md).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import click
import numpy as np

from ..errors import ConfigError, InputFileError
from .options import ModelChoice, check_outputs, overwrite_option, require_folder


def _read(path):
    import rasterio

    from ..raster import open_ungeoreferenced

    try:
        with open_ungeoreferenced(path) as ds:
            data = ds.read()
            valid = ds.dataset_mask() > 0
    except rasterio.errors.RasterioIOError as exc:
        raise InputFileError(f"cannot read the image ({' '.join(str(exc).split())})", path=path) from None
    return data, valid


def _write_image(path, data, valid):
    import rasterio

    from ..atomic import atomic_output
    from ..raster import open_ungeoreferenced

    profile = dict(driver="GTiff", width=data.shape[2], height=data.shape[1], count=data.shape[0],
                   dtype=data.dtype.name, tiled=True, blockxsize=256, blockysize=256, compress="deflate")
    with atomic_output(path, mkdir=False) as tmp:
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), open_ungeoreferenced(tmp, "w", **profile) as dst:
            dst.write(data)
            dst.write_mask(np.where(valid, 255, 0).astype(np.uint8))


def _models(registry, images, model_files, manifest):
    if model_files and manifest:
        raise ConfigError("give --model FILE (once per image) or --models MANIFEST, not both", field="--model")
    if model_files and len(model_files) != 2:
        raise ConfigError(f"--model is given once per image (twice), got {len(model_files)}", field="--model")
    choices = ([ModelChoice(model_file=f) for f in model_files] if model_files
               else [ModelChoice(manifest_path=manifest)] * 2)
    return [c.open(registry, img) for c, img in zip(choices, images)]


def _finite(obj):
    """The report with NaN (a measure that could not be computed) as null: JSON has no NaN."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _summary(report, method):
    vd = report["vertical_disparity"]
    lines = [f"rectify: {method}: vertical disparity of {vd['n']} independent tie points: median "
             f"{vd['median_abs_px']:.3f} px, p95 {vd['p95_abs_px']:.3f} px, max {vd['max_abs_px']:.3f} px"]
    for k, m in enumerate(report["distortion"], 1):
        lines.append(f"rectify: image {k}: orthogonality {m['orthogonality_deg']:.3f} deg, aspect "
                     f"{m['aspect_ratio']:.4f}, area {m['area_ratio']:.4f}, midline ratio {m['midline_ratio']:.4f}")
    if "opencv" in report:
        cv = report["opencv"]
        lines.append(f"rectify: OpenCV stereoRectifyUncalibrated on the same points: vertical disparity median "
                     f"{cv['vertical_disparity']['median_abs_px']:.3f} px, p95 "
                     f"{cv['vertical_disparity']['p95_abs_px']:.3f} px")
        for k, m in enumerate(cv["distortion"], 1):
            lines.append(f"rectify: OpenCV image {k}: orthogonality {m['orthogonality_deg']:.3f} deg, aspect "
                         f"{m['aspect_ratio']:.4f}, area {m['area_ratio']:.4f}, midline ratio "
                         f"{m['midline_ratio']:.4f}")
    return "\n".join(lines)


@click.command("rectify")
@click.argument("image1", type=click.Path(dir_okay=False))
@click.argument("image2", type=click.Path(dir_okay=False))
@click.option("-o", "--outdir", required=True, type=click.Path(),
              help="Output folder (made if missing; a non-empty one needs --overwrite).")
@click.option("--method", type=click.Choice(["calibrated", "uncalibrated"]), default="calibrated",
              show_default=True, help="From the two frame models (lens distortion removed in the same "
                                      "resampling), or from tie points alone (fundamental matrix, least-distorting "
                                      "homographies from Loop-Zhang and Hartley starts).")
@click.option("--model", "model_files", multiple=True, type=click.Path(dir_okay=False),
              help="An image's sensor model from FILE, once per image in the images' order (e.g. OUTDIR/NAME."
                   "camera.json written by 'adjust -o'); the pixels still come from the images.")
@click.option("--models", "manifest", type=click.Path(), default=None,
              help="An adjustment's OUTDIR/models.json (or OUTDIR): both images' adjusted models.")
@click.option("-r", "--resampling", type=click.Choice(["nearest", "linear", "cubic"]), default="linear",
              show_default=True, help="Resampling kernel of the rectified images.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON instead of summary lines.")
@overwrite_option
@click.pass_obj
def command(registry, image1, image2, outdir, method, model_files, manifest, resampling, as_json, overwrite):
    """Rectify a frame pair (epipolar resampling): corresponding points end on the same row.

    Writes OUTDIR/NAME1_rect.tif, OUTDIR/NAME2_rect.tif, OUTDIR/transforms.json and OUTDIR/report.json (the
    residual vertical disparity of tie points not used to build the rectification, median and p95, and each image's
    distortion measures: orthogonality and aspect of the rectified axes, area change).
    """
    from ..atomic import output_set, write_json
    from ..stereo import rectify_pair

    images = [image1, image2]
    for p in images:
        if not os.path.isfile(p):
            raise InputFileError("no such image", path=p)
    require_folder(outdir)
    names = [Path(p).stem for p in images]
    if names[0] == names[1]:
        names = [f"{n}_{k}" for k, n in enumerate(names, 1)]
    out = Path(outdir)
    files = [out / f"{n}_rect.tif" for n in names] + [out / "transforms.json", out / "report.json"]
    models = None
    if method == "calibrated":
        models = _models(registry, images, model_files, manifest)
    elif model_files or manifest:
        raise ConfigError("--model/--models are for --method calibrated (the uncalibrated method uses none)",
                          field="--method")
    check_outputs(files, inputs=images + list(model_files) + ([manifest] if manifest else []), overwrite=overwrite)
    (d1, v1), (d2, v2) = _read(image1), _read(image2)
    pair = rectify_pair(d1, d2, *(models or (None, None)), method=method, valid1=v1, valid2=v2,
                        interpolation=resampling)
    transforms = {"images": [os.path.abspath(p) for p in images], "outputs": [f.name for f in files[:2]],
                  "pixel_convention": "GDAL (centre of the first pixel at (0.5, 0.5)), original and rectified",
                  "image_sizes": [[d.shape[2], d.shape[1]] for d in (d1, d2)], **pair.transforms}
    out.mkdir(parents=True, exist_ok=True)
    with output_set():
        for f, data, valid in zip(files[:2], pair.images, pair.valid):
            _write_image(f, data, valid)
        write_json(files[2], _finite(transforms))
        write_json(files[3], _finite({"method": method, "images": transforms["images"], **pair.report}))
    click.echo(json.dumps(pair.report, indent=2) if as_json else _summary(pair.report, method))
