"""``geoortho demo OUTDIR``: the tour. A synthetic drone block is made, orthorectified, mosaicked and assessed against
its known truth; the exit code says whether the figures met their marks."""

from __future__ import annotations

import sys

import click

from .options import overwrite_option


@click.command("demo")
@click.argument("outdir", type=click.Path(), default="demo-out", required=False)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the synthetic scene.")
@click.option("--images", "n_images", type=click.IntRange(1, 36), default=6, show_default=True,
              help="Frames in the drone block.")
@click.option("--size", "size", type=(click.IntRange(64, 2000), click.IntRange(64, 2000)), default=(400, 300),
              show_default=True, metavar="W H", help="Image size in pixels.")
@click.option("--buildings/--no-buildings", default=True, show_default=True, help="Buildings on the DSM.")
@click.option("--mosaic/--no-mosaic", default=True, show_default=True, help="Mosaic the orthos.")
@click.option("--report/--no-report", default=True, show_default=True, help="Write the accuracy report.")
@click.option("--batch/--no-batch", default=True, show_default=True,
              help="Run the same block as one batch job (geoortho batch) on a Dask LocalCluster.")
@click.option("--stereo/--no-stereo", default=True, show_default=True,
              help="Make a DSM from the images themselves (stereo pairs) and true orthos on it, against the truth.")
@overwrite_option
def command(outdir, seed, n_images, size, buildings, mosaic, report, batch, stereo, overwrite):
    """Make a synthetic drone block in OUTDIR (default demo-out), orthorectify every image onto the DSM, mosaic
    the orthos, measure every product against the true orthophoto, and write an accuracy report.

    Exit code 0 when every ortho is within 0.1 px RMS of the truth (and the mosaic within 0.2 px), 1 otherwise.
    An OUTDIR that is not empty is refused unless --overwrite (then the demo's files in it are replaced).
    """
    from ..synthetic.tour import run_demo

    from .options import require_folder

    require_folder(outdir)
    res = run_demo(outdir, seed=seed, n_images=n_images, width=size[0], height=size[1], buildings=buildings,
                   mosaic=mosaic, report=report, batch=batch, stereo=stereo, echo=lambda s: click.echo(s, err=True),
                   overwrite=overwrite)
    rms = [o["rms_px"] for o in res.orthos.values()]
    click.echo("")
    click.echo(f"geoortho demo: {len(rms)} orthos, misregistration against the truth {max(rms):.3f} px RMS at worst "
               f"(mark {0.1} px); {res.seconds['total']:.1f} s wall, {res.seconds['cpu']:.1f} s CPU")
    if res.mosaic:
        click.echo(f"  mosaic      {res.mosaic['path']}  ({res.mosaic['rms_px']:.3f} px RMS)")
    if res.accuracy:
        click.echo(f"  accuracy    {res.accuracy['report']}  (RMSE_H {res.accuracy['rmse_h_m'] * 100:.2f} cm, "
                   f"{res.accuracy['n']} check points)")
    if res.batch:
        click.echo(f"  batch       {res.batch['report']}  (mosaic {res.batch['rms_px']:.3f} px RMS, "
                   f"{res.batch['tasks']} tasks)")
    if res.stereo:
        d = res.stereo["against_truth"]
        worst = max(o["rms_px"] for o in res.stereo["orthos"].values())
        click.echo(f"  stereo DSM  {res.stereo['dsm']}  (median |dh| {d['median_abs_dh_m']:.3f} m on open ground, "
                   f"completeness {d['completeness']:.1%}; true orthos on it {worst:.3f} px RMS at worst)")
    click.echo(f"  orthos      {res.outdir / 'orthos'}")
    click.echo(f"  scene       {res.outdir / 'scene'}  (truth_ortho.tif, dsm.tif, images/, gcp.csv, check.csv)")
    click.echo(f"  figures     {res.outdir / 'demo.json'}")
    if not res.ok:
        for p in res.problems:
            click.echo(f"geoortho demo: FAILED: {p}", err=True)
        sys.exit(1)
