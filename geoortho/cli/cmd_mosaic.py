"""``geoortho mosaic``: many orthos into one seamless COG, a source-index layer and seamline polygons."""

from __future__ import annotations

import json
import os
import sys

import click

from .options import creation_options, overwrite_option, res_option, threads_option


#: Thread-count variables of the BLAS libraries numpy may load (OpenBLAS, and OpenMP builds of it or of MKL).
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def _one_blas_thread() -> None:
    """One BLAS thread for the mosaic, unless the user set the count: the mosaic calls no BLAS routine large
    enough to gain from threads, and OpenBLAS starts its whole pool when numpy is imported (0.06 s of wall time
    and 0.15 s of CPU on the 2-core machine, a tenth of a small mosaic). Only before numpy's first import (after it,
    the variables no longer matter)."""
    if "numpy" in sys.modules:
        return
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")


@click.command("mosaic")
@click.argument("orthos", metavar="ORTHO...", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Mosaic COG; MOSAIC.index.tif and MOSAIC.seamlines.gpkg are written beside it (unless --no-index, --no-seamlines).")
@click.option("--seamlines", type=click.Path(dir_okay=False), default=None,
              help="Seamline GeoPackage (e.g. an edited MOSAIC.seamlines.gpkg) to use instead of computing seams.")
@click.option("--blend", type=click.Choice(["none", "feather", "multiband"]), default="multiband", show_default=True)
@click.option("--balance", type=click.Choice(["none", "gain"]), default="gain", show_default=True,
              help="Per-image, per-band gain and offset solved from all overlaps.")
@click.option("--dsm", type=click.Path(dir_okay=False), default=None,
              help="DSM (metres) so seams run along the ground, not across roofs.")
@click.option("--seams", "seam_mode", type=click.Choice(["cut", "nadir"]), default="cut", show_default=True,
              help="cut: graph-cut seams; nadir: most-nadir partition only.")
@click.option("--feather-width", type=float, default=16.0, show_default=True, help="Feather width, pixels.")
@click.option("--levels", type=int, default=5, show_default=True, help="Multiband pyramid levels.")
@click.option("--seam-band", "band_m", type=float, default=None,
              help="How far seams may move from the most-nadir partition, ground units (default 48 pixels).")
@click.option("--view-angle-band", type=int, default=None,
              help="1-based band of every ortho holding its view angle (degrees); left out of the mosaic.")
@click.option("--model", "models", multiple=True, type=click.Path(dir_okay=False),
              help="Sensor model of each ortho (repeat, in ORTHO order): seams prefer the smallest view angle.")
@click.option("--quality-layers", "quality_mode", type=click.Choice(["auto", "none"]), default="auto",
              show_default=True,
              help="True-ortho mosaic from the orthos' quality layers (ortho --quality; auto: the files the orthos "
                   "name): seams prefer visible, near-nadir sources; ground no image sees gets index code 254.")
@click.option("--quality-layer", "quality_files", multiple=True, type=click.Path(dir_okay=False),
              help="Quality file of each ortho (repeat, in ORTHO order) instead of the ones the orthos name.")
@res_option("Mosaic pixel size, ground units (default: the finest of the orthos).")
@click.option("--crs", default=None, help="Mosaic CRS (default the first ortho's).")
@click.option("--max-seam-pixels", type=int, default=4_000_000, show_default=True,
              help="Above this size seams are computed on a decimated grid.")
@click.option("--tile-size", type=int, default=512, show_default=True,
              help="Render tile (pixels): memory is one tile and its blending halo per overlapping ortho per worker.")
@threads_option
@click.option("--no-quality", is_flag=True, help="Skip the seam mismatch and visibility measurements.")
@click.option("--no-index", is_flag=True, help="Do not write MOSAIC.index.tif (the source-index layer).")
@click.option("--no-seamlines", is_flag=True, help="Do not write MOSAIC.seamlines.gpkg (the seam polygons).")
@click.option("-q", "--quiet", is_flag=True, help="No progress on standard error.")
@creation_options
@click.option("--allow-large", is_flag=True, help="Allow a mosaic grid of more than 2^31 pixels.")
@overwrite_option
@click.pass_obj
def command(registry, orthos, output, seamlines, blend, balance, dsm, seam_mode, feather_width, levels, band_m,
            view_angle_band, models, quality_mode, quality_files, resolution_m, crs, max_seam_pixels, tile_size,
            threads, no_quality, no_index, no_seamlines, quiet, creation_options, allow_large, overwrite):
    """Mosaic ORTHO... into MOSAIC and print a JSON report (gains, seam mismatch in ground units, seam visibility).

    Each ORTHO must overlap at least one other, and be given once; when their footprints cover less than a quarter
    of the mosaic grid, a warning says so. Memory is bounded by --max-seam-pixels (the seam grid) and --tile-size
    x --threads, not by the mosaic's size; progress (seam blocks refined, tiles rendered) goes to standard error.
    BLAS runs on one thread (OPENBLAS_NUM_THREADS and OMP_NUM_THREADS are 1 unless set).
    """
    _one_blas_thread()
    from ..mosaic import MosaicConfig, mosaic  # the engine loads only to run (``--help`` does not need it)
    from ..mosaic.parallel import StderrProgress

    config = MosaicConfig(blend=blend, feather_width_px=feather_width, levels=levels, balance=balance,
                          seams=seam_mode, band_m=band_m, max_seam_pixels=max_seam_pixels, tile_size=tile_size,
                          view_angle_band=view_angle_band, threads=threads)
    if models and len(models) != len(orthos):
        raise click.UsageError(f"--model given {len(models)} times for {len(orthos)} orthos: give one per ortho")
    if quality_files and len(quality_files) != len(orthos):
        raise click.UsageError(f"--quality-layer given {len(quality_files)} times for {len(orthos)} orthos: give one "
                               "per ortho")
    if quality_files and quality_mode == "none":
        raise click.UsageError("--quality-layer and --quality-layers none contradict each other")
    result = mosaic(list(orthos), output, seamlines=seamlines, blend=blend, balance=balance, dsm=dsm,
                    seams=seam_mode, config=config, crs=crs, resolution_m=resolution_m, quality=not no_quality,
                    creation_options=creation_options, allow_large=allow_large, overwrite=overwrite,
                    models=[registry.open_sensor(m) for m in models] if models else None,
                    progress=None if quiet else StderrProgress(),
                    quality_layers=list(quality_files) if quality_files else quality_mode,
                    write_index=not no_index, write_seamlines=not no_seamlines)
    click.echo(json.dumps(result.describe(), indent=2))
