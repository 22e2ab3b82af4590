"""Where a batch job's tasks run: Dask distributed, a LocalCluster by default or a scheduler the user names.

The default ``LocalCluster`` is sized to the machine: one worker process per core, one task at a time per worker,
and the thread pools inside a task (OpenBLAS, OpenMP, numba, GDAL's block cache) limited per worker before the worker
process starts, so the workers together never oversubscribe the cores. Its scheduler, workers and dashboard listen on
127.0.0.1 only: a Dask scheduler runs whatever code its clients send, so an open scheduler port is a remote shell.
A remote scheduler is reached over TLS (``tls://`` addresses with the job's certificates); see docs/batch.md.
"""

from __future__ import annotations

import contextlib
import os

from ..errors import ConfigError


def worker_environment(threads: int, gdal_cache_mb: int = 256) -> dict:
    """Environment of a worker process: thread pools of the C libraries sized to ``threads``."""
    t = str(max(1, int(threads)))
    return {"OMP_NUM_THREADS": t, "OPENBLAS_NUM_THREADS": t, "MKL_NUM_THREADS": t, "NUMBA_NUM_THREADS": t,
            "GDAL_CACHEMAX": str(int(gdal_cache_mb)), "GDAL_NUM_THREADS": t}


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def security_from(settings: dict):
    """A :class:`distributed.security.Security` from the job's ``cluster.security`` (None without one)."""
    sec = settings.get("security") or {}
    if not any(sec.values()):
        return None
    from distributed.security import Security

    return Security(tls_ca_file=sec["ca_file"], tls_client_cert=sec["cert"], tls_client_key=sec["key"],
                    require_encryption=True)


@contextlib.contextmanager
def scratch_directory(path: str | None = None):
    """The LocalCluster's scratch folder (Dask's ``temporary-directory``: the scheduler's and workers' spill and
    lock files): ``path`` (created) or a new temporary folder; removed with all it holds on exit, so no
    ``dask-scratch-space/scheduler-*`` folder outlives the job (after kill -9, a resume reuses ``path``)."""
    import shutil
    import tempfile

    if path is None:
        path = tempfile.mkdtemp(prefix="geoortho-dask-")
    else:
        os.makedirs(path, exist_ok=True)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _exit_now():
    import sys

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(0)


def _quick_exit():
    """A worker plugin: a LocalCluster's worker process, once its worker has closed, exits at once instead of tearing
    its interpreter down (1-5 s on a loaded machine, where the nanny waits 4 s and then kills it with a warning,
    "Worker process still alive after 4.0 seconds, killing"). Its tasks' outputs are on disk by then (written,
    closed and renamed by the tasks); it has nothing else to write."""
    from distributed import WorkerPlugin

    class QuickExit(WorkerPlugin):
        name = "geoortho-quick-exit"

        def teardown(self, worker):
            import atexit

            atexit.register(_exit_now)  # registered last, run first: after the worker and its threads stopped

    return QuickExit()


#: Dask's own monitoring, slowed for the LocalCluster: the workers' statistical profiler (a stack sample of every
#: thread each 10 ms, for the dashboard's profile page: off), the event-loop tick (20 ms -> 1 s), the system monitor
#: (0.5 -> 2 s) and the memory monitor (0.1 -> 1 s; the nannies run in the client's process). An idle two-worker
#: cluster took 0.11 of a core with Dask's defaults, 0.015 with these: on a machine with a core per worker that
#: time is taken from the tasks (the dashboard still shows the tasks, memory and CPU, at these intervals).
QUIET_MONITORS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                  "distributed.admin.system-monitor.interval": "2s", "distributed.worker.memory.monitor-interval": "1s"}


@contextlib.contextmanager
def client_for(scheduler: str | None, *, workers: int | None = None, security=None, scratch: str | None = None):
    """A Dask client: to ``scheduler`` when given, else to a new loopback-only LocalCluster (closed on exit) whose
    scratch files go to ``scratch`` (default a temporary folder), removed on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        if not str(scheduler).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise ConfigError(f"a scheduler address looks like tls://host:8786, got {scheduler!r}",
                              field="--scheduler")
        if str(scheduler).startswith("tls://") and security is None and not dask.config.get(
                "distributed.comm.tls.ca-file", None):
            raise ConfigError(f"the scheduler {scheduler} needs TLS certificates: ca_file, cert and key in the job "
                              "(or Dask's distributed.comm.tls configuration)", field="cluster.security")
        try:
            client = Client(scheduler, security=security, timeout="20s")
        except OSError as exc:
            raise ConfigError(f"cannot reach the scheduler {scheduler} ({exc})", field="--scheduler") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or default_workers()
    env = worker_environment(1)
    with scratch_directory(scratch) as tmp, dask.config.set({
            "temporary-directory": tmp,
            "distributed.worker.daemon": False,  # tasks may start their own process pools
            "distributed.nanny.pre-spawn-environ": env,
            "distributed.admin.system-monitor.gil.enabled": False,
            **QUIET_MONITORS,
            "distributed.logging.distributed": "error"}):
        # the scheduler's HTTP server (the dashboard where bokeh is installed, else /health and metrics) on a free
        # loopback port, never a fixed one another cluster may hold
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0", protocol="tcp://", silence_logs=50,
                               worker_dashboard_address="127.0.0.1:0", local_directory=tmp)
        try:
            client = Client(cluster)
            try:
                client.register_plugin(_quick_exit())
                yield client
            finally:
                client.close()
        finally:
            cluster.close()
