"""``geoortho batch``: a whole block from one job file (``geoortho batch JOB.yaml``), and ``batch init``."""

from __future__ import annotations

import json
import sys

import click

from .options import overwrite_option


class _JobGroup(click.Group):
    """``geoortho batch JOB.yaml ...`` runs the job; ``geoortho batch init ...`` writes a starter job file."""

    def resolve_command(self, ctx, args):
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["run", *args]
        return super().resolve_command(ctx, args)

    def format_usage(self, ctx, formatter):
        formatter.write_usage("geoortho batch", "JOB.yaml [OPTIONS] | init JOB.yaml IMAGE... [OPTIONS]")


@click.group("batch", cls=_JobGroup)
def command():
    """Batch orthomosaic production from one job file: plan -> adjust -> DSM -> orthos -> mosaic -> accuracy -> report,
    resumable, on Dask distributed (a loopback-only LocalCluster by default). See docs/batch.md.

    \b
    geoortho batch JOB.yaml -o OUTDIR [--workers N | --scheduler tls://host:8786] [--resume | --rerun-from STAGE]
    geoortho batch init JOB.yaml IMAGE... [--dem DEM --dem-vertical geoid] [--gcp F] [--checkpoints F]
    """


def _job_errors(exc) -> None:
    for line in exc.lines():
        click.echo(f"geoortho: error: {line}", err=True)
    sys.exit(2)


@command.command("run")
@click.argument("job_path", metavar="JOB.yaml", type=click.Path(dir_okay=False))
@click.option("-o", "--outdir", default=None, type=click.Path(file_okay=False),
              help="Output folder (default: geoortho-batch beside the job file).")
@click.option("--scheduler", default=None, help="Dask scheduler address (tls://host:8786) instead of a LocalCluster.")
@click.option("--workers", type=click.IntRange(1), default=None,
              help="LocalCluster worker processes (default: one per core).")
@click.option("--resume", is_flag=True, help="Finish a job in OUTDIR: only tasks not in its journal run.")
@click.option("--rerun-from", type=click.Choice(["adjust", "dsm", "ortho", "seams", "mosaic", "accuracy", "report"]),
              default=None,
              help="Rerun this stage and every later one (earlier finished tasks are kept).")
@click.option("--dry-run", is_flag=True, help="Print the plan (stages, tasks, output sizes) as JSON; run nothing.")
@click.option("--progress", "progress_kind", type=click.Choice(["auto", "json", "plain", "bars", "none"]),
              default="auto", show_default=True,
              help="Progress on standard error: bars on a terminal, plain lines otherwise, or JSON lines.")
@overwrite_option
def run_command(job_path, outdir, scheduler, workers, resume, rerun_from, dry_run, progress_kind, overwrite):
    """Run the job JOB.yaml."""
    from ..batch import JobError, load_job, run
    from ..batch.progress import renderer

    if resume and rerun_from:
        raise click.UsageError("give --resume or --rerun-from, not both")
    try:
        job = load_job(job_path)
    except JobError as exc:
        _job_errors(exc)
    show = renderer(None if progress_kind == "auto" else progress_kind)
    try:
        result = run(job, outdir, scheduler=scheduler, workers=workers, resume=resume, rerun_from=rerun_from,
                     dry_run=dry_run, overwrite=overwrite, progress=None if dry_run else show)
    finally:
        getattr(show, "close", lambda: None)()
    if dry_run:
        click.echo(json.dumps({"plan": result.plan, **result.outputs}, indent=1))
        return
    click.echo(json.dumps({"outdir": result.outdir, "ran": len(result.ran), "cached": len(result.cached),
                           "outputs": result.outputs,
                           "seconds": {k: round(v, 2) for k, v in result.seconds.items()}}, indent=1))


@command.command("init")
@click.argument("job_path", metavar="JOB.yaml", type=click.Path(dir_okay=False))
@click.argument("images", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--dem", default=None, type=click.Path(exists=True, dir_okay=False), help="DEM raster.")
@click.option("--dem-vertical", type=click.Choice(["ellipsoid", "geoid"]), default=None)
@click.option("--geoid-grid", default=None, type=click.Path(exists=True, dir_okay=False))
@click.option("--height", "height_m", type=float, default=None, help="Constant terrain height (m, ellipsoid).")
@click.option("--gcp", default=None, type=click.Path(exists=True, dir_okay=False), help="GCP file.")
@click.option("--checkpoints", default=None, type=click.Path(exists=True, dir_okay=False), help="Check points.")
@overwrite_option
def init_command(job_path, images, dem, dem_vertical, geoid_grid, height_m, gcp, checkpoints, overwrite):
    """Write a starter job file JOB.yaml for IMAGE... with every key and its default, commented."""
    from ..atomic import check_outputs, write_text
    from ..batch import starter_job

    check_outputs([job_path], inputs=[*images, dem, geoid_grid, gcp, checkpoints], overwrite=overwrite)
    write_text(job_path, starter_job(job_path, images, dem=dem, dem_vertical=dem_vertical, geoid_grid=geoid_grid,
                                     height_m=height_m, gcp=gcp, checkpoints=checkpoints))
    click.echo(f"geoortho batch init: wrote {job_path} ({len(images)} images)", err=True)
