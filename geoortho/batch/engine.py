"""Running a batch job: plan, submit the tasks to Dask, journal what finishes, write the report.

:func:`run` is ``geoortho batch JOB.yaml`` and ``geoortho.batch.run(job, ...)``. A task whose key is in the journal
with its outputs in place is not run again (``resume``); ``rerun_from`` forces a stage and every later one. Bad input
inside a task stops the job with that task's one-line message (no retries); a lost worker's tasks are rescheduled by
Dask and any other exception is retried ``cluster.retries`` times.
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass

from ..errors import ConfigError, GeoorthoError, OutputError
from .graph import STAGES, build_graph, downstream, layout
from .journal import Journal


class TaskError(GeoorthoError):
    """A task of the job failed on bad input (its one-line message, with the stage and name)."""


@dataclass
class BatchResult:
    outdir: str
    plan: dict
    results: dict
    ran: list
    cached: list
    seconds: dict
    outputs: dict


def _check_outdir(out: dict, *, resume: bool, rerun_from, overwrite: bool, dry_run: bool):
    if dry_run:
        return
    root = out["root"]
    if os.path.exists(root) and not os.path.isdir(root):
        raise OutputError("exists and is not a folder", path=root)
    has_job = os.path.exists(out["journal"])
    if has_job and not (resume or rerun_from or overwrite):
        raise OutputError("holds a batch job already: give --resume to finish it, --rerun-from STAGE, or "
                          "--overwrite to redo it", path=root)
    if not has_job and os.path.isdir(root) and os.listdir(root) and not overwrite:
        raise OutputError("is not empty and holds no batch job: give --overwrite to write into it", path=root)
    if has_job and overwrite and not (resume or rerun_from):
        os.remove(out["journal"])


def run(job, outdir=None, *, scheduler=None, workers=None, resume=False, rerun_from=None, dry_run=False,
        overwrite=False, progress=None, client=None) -> BatchResult:
    """Run a batch job (a :class:`~geoortho.batch.job.Job` or a job file path) into ``outdir``.

    ``progress``: a callable taking each event (see :mod:`geoortho.batch.progress`). ``client``: an existing Dask
    client (else ``scheduler`` or a new LocalCluster of ``workers`` processes).
    """
    from .. import __version__
    from .cluster import client_for, default_workers, security_from
    from .job import Job, load_job
    from .plan import make_plan

    t0 = time.perf_counter()
    emit = progress or (lambda e: None)
    job = job if isinstance(job, Job) else load_job(job)
    if rerun_from is not None and rerun_from not in STAGES:
        raise ConfigError(f"unknown stage {rerun_from!r} (one of {', '.join(STAGES)})", field="--rerun-from")
    outdir = outdir or os.path.join(job.folder, "geoortho-batch")
    out = layout(outdir)
    _check_outdir(out, resume=resume, rerun_from=rerun_from, overwrite=overwrite, dry_run=dry_run)
    cl = job.settings["cluster"]
    graph = dict(version=__version__, cores=os.cpu_count() or 1)
    if dry_run:
        plan = make_plan(job)
        tasks = build_graph(job, plan, outdir, **graph)
        return BatchResult(outdir, plan.describe(), {}, [t.key for t in tasks], [], {"plan": plan.seconds},
                           {"tasks": [{"stage": t.stage, "name": t.name, "key": t.key, "deps": list(t.deps)}
                                      for t in tasks]})
    sched = scheduler or cl["scheduler"]
    scratch = os.path.join(out["root"], "work", "dask")  # the LocalCluster's, removed at exit
    created = [d for d in (out["root"], os.path.dirname(scratch)) if not os.path.exists(d)]
    ctx = _borrowed(client) if client is not None else client_for(
        sched, workers=workers or cl["workers"] or default_workers(), security=security_from(cl), scratch=scratch)
    with _tidy(created), ctx as c:
        _warm_up(c)  # the workers import the engines and load the plugins while this process plans
        plan = make_plan(job)
        tasks = build_graph(job, plan, outdir, **graph)
        journal = _start(job, plan, tasks, out, emit)
        link = _dashboard(c)
        if link:
            emit({"event": "dashboard", "url": link})
        forced = downstream(tasks, rerun_from) if rerun_from else set()
        results, ran, cached = _execute(c, tasks, journal, forced, emit, retries=cl["retries"])
    _remove_intermediate(tasks, results)
    from .report import write_products

    seconds = _stage_seconds(tasks, results, plan.seconds)
    outputs = write_products(job, plan, tasks, results, out, seconds)
    seconds["total"] = time.perf_counter() - t0
    emit({"event": "job_finished", "seconds": round(seconds["total"], 3), "outputs": outputs,
          "ran": len(ran), "cached": len(cached)})
    return BatchResult(out["root"], plan.describe(), results, ran, cached, seconds, outputs)


class _tidy:
    """On exit, the folders in ``created`` (made for the cluster's scratch) removed again when empty, last first."""

    def __init__(self, created):
        self.created = created

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for d in reversed(self.created):
            try:
                os.rmdir(d)
            except OSError:
                pass
        return False


def _start(job, plan, tasks, out, emit) -> Journal:
    """The output folders, the job's settings and its journal; the ``job_started`` event."""
    for d in (out["root"], out["orthos"], os.path.dirname(out["mosaic"]), out["report"]):
        os.makedirs(d, exist_ok=True)
    _write_job_copy(job, out["job"])
    stages = {s: sum(1 for t in tasks if t.stage == s) for s in STAGES if any(t.stage == s for t in tasks)}
    emit({"event": "job_started", "outdir": out["root"], "stages": stages, "tasks": len(tasks),
          "plan_seconds": round(plan.seconds, 3)})
    return Journal(out["journal"])


def _warm_up(client):
    """A task on every worker, not waited for: its imports and plugin loading, done while the client plans (never
    raises: without it the first tasks load what they need themselves)."""
    from distributed import fire_and_forget

    from .tasks import warm_up

    try:
        for w in client.scheduler_info()["workers"]:
            fire_and_forget(client.submit(warm_up, pure=False, workers=[w], allow_other_workers=False,
                                          key=f"warm-up-{uuid.uuid4().hex[:12]}"))
    except Exception:  # noqa: BLE001 (a worker going away, a scheduler refusing: nothing lost)
        pass


def _dashboard(client) -> str | None:
    """The Dask dashboard's address, when the scheduler serves one (bokeh installed)."""
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return None
    try:
        return client.dashboard_link
    except (KeyError, AttributeError):
        return None


class _borrowed:
    def __init__(self, client):
        self.client = client

    def __enter__(self):
        return self.client

    def __exit__(self, *exc):
        return False


def to_run(tasks, journal, forced) -> set:
    """Keys of the tasks to run: those not finished (or forced), those after them, and the intermediate ones
    (the mosaic's tile blocks) whose files are gone but which a task to run needs.

    A finished job whose tile files were removed reruns nothing: the mosaic made from them is journalled with the
    same key.
    """
    run = set()
    for t in tasks:
        if t.intermediate:
            done = t.key in journal.entries
        else:
            done = journal.finished(t.key) is not None
        if t.key in forced or not done or any(d in run for d in t.deps):
            run.add(t.key)
    needed_by = {}
    for t in tasks:
        for d in t.deps:
            needed_by.setdefault(d, []).append(t.key)
    for t in reversed(tasks):
        if t.intermediate and t.key not in run and journal.finished(t.key) is None \
                and any(u in run for u in needed_by.get(t.key, ())):
            run.add(t.key)
    return run


def _execute(client, tasks, journal, forced, emit, *, retries: int):
    from distributed import as_completed

    from .tasks import run_task

    nonce = uuid.uuid4().hex[:8]
    by_dask_key, futures, results = {}, {}, {}
    ran, cached = [], []
    total = len(tasks)
    run = to_run(tasks, journal, forced)
    for t in tasks:
        if t.key not in run:
            entry = journal.entries[t.key]
            results[t.key] = entry["result"]
            cached.append(t.key)
            emit(_finished(t, entry["result"], True, len(results), total))
            continue
        deps = [futures.get(d, results.get(d)) for d in t.deps]
        after = [futures[d] for d in t.after if d in futures]  # waited for, their results not used
        f = client.submit(run_task, t.func, t.kwargs, t.threads, *deps, key=f"{t.key}-{nonce}", pure=False,
                          retries=retries, priority=t.priority, **({"after": after} if after else {}))
        futures[t.key] = f
        by_dask_key[f.key] = t
    try:
        for f, res in as_completed(list(futures.values()), with_results=True):  # results with the completions
            t = by_dask_key[f.key]
            if "error" in res:
                if res.get("skipped"):
                    continue
                raise TaskError(res["error"], field=f"{t.stage} {t.name}")
            journal.record(t.key, t.stage, t.name, res, res.get("seconds", 0.0))
            results[t.key] = res
            ran.append(t.key)
            emit(_finished(t, res, False, len(results), total))
    except BaseException:
        client.cancel(list(futures.values()), force=True)
        raise
    return results, ran, cached


def _remove_intermediate(tasks, results):
    """The tile blocks' files, once every task that needs them has finished (never raises)."""
    for t in tasks:
        if t.intermediate and t.key in results:
            for p in results[t.key].get("outputs", []):
                try:
                    os.remove(p)
                except OSError:
                    pass


def _finished(t, res, cached, done, total) -> dict:
    return {"event": "task_finished", "stage": t.stage, "name": t.name, "key": t.key,
            "seconds": round(float(res.get("seconds", 0.0)), 3), "cached": cached, "done": done, "total": total,
            "fraction": round(done / max(total, 1), 4)}


def _stage_seconds(tasks, results, plan_seconds) -> dict:
    out = {"plan": plan_seconds}
    for t in tasks:
        r = results.get(t.key) or {}
        out[t.stage] = out.get(t.stage, 0.0) + float(r.get("seconds", 0.0))
    return out


def _write_job_copy(job, path):
    import yaml

    from ..atomic import write_text

    write_text(path, "# The exact settings of this run (defaults filled in, paths absolute).\n"
               + yaml.safe_dump(job.settings, sort_keys=False))
