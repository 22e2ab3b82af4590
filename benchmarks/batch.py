"""Batch benchmark: the whole-job engine on Dask distributed, on a synthetic block large enough to matter.

    .venv/bin/python benchmarks/batch.py                      # 200 images, every figure
    .venv/bin/python benchmarks/batch.py --images 40 --plan-images 2000 --repeat 1   # a quick look
    .venv/bin/python benchmarks/batch.py --repeat 1 --scene /tmp/block200   # render the block once, reuse it after

Figures (medians of ``--repeat`` runs, one and two workers in turn; the machine's load average is printed, since it
is shared):

- ``wall 1 worker`` / ``wall 2 workers``: the job (orthos of every image, the seams, the mosaic's tile blocks and
  their assembly) on a LocalCluster of one and of two worker processes, each stage's wall time, and the parallel
  efficiency ``T1 / (2 T2)`` of the ortho stage, of the mosaic's tiles and of the whole job (goal >= 0.8), and what
  the load on a shared machine changes least: the workers' occupancy (their task time over workers x wall), the
  ratio of the orthos' task time and of the workers' CPU time on two workers to one (1.0 when nothing else ran);
- ``scheduler overhead``: wall time per task of 1,000 tasks that do nothing, submitted like the job's (goal < 50 ms);
- ``peak memory per worker``: the largest peak RSS of a worker process over the job (goal < 1.5 GB);
- ``plan 10,000 images``: planning (footprints and the common grid) of a simulated 10,000-image block, time and
  peak memory (goal < 30 s, < 2 GB);
- ``resume after kill -9``: the job killed when half of its orthos are journalled, then ``--resume``: how many tasks
  were redone (goal: only those in flight when it was killed).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
GEOORTHO = str(Path(sys.executable).parent / "geoortho")


#: The synthetic block's settings (``--scene DIR`` reuses a block rendered with them)
BLOCK = dict(seed=11, width=200, height=150, supersample=1, buildings=False, n_check=0, n_gcp=0, radiometry=True)


def make_block(folder: Path, n: int) -> dict:
    """The synthetic block of ``n`` images in ``folder`` (rendered, or reused when ``folder`` holds one of these
    settings): its images' glob, its DSM and its pixel size."""
    import json

    from geoortho.synthetic.scene import SceneConfig, make_scene, write_scene

    meta = folder / "scene.json"
    cfg = json.loads(meta.read_text())["config"] if meta.exists() else {}
    if cfg.get("n_images") != n or any(cfg.get(k) != v for k, v in BLOCK.items()):
        t0 = time.perf_counter()
        sc = make_scene(SceneConfig(n_images=n, workers=os.cpu_count() or 1, **BLOCK))
        write_scene(sc, folder)
        print(f"scene: {n} images of 200 x 150 px rendered in {time.perf_counter() - t0:.1f} s")
        cfg = json.loads(meta.read_text())["config"]
    else:
        print(f"scene: {n} images of 200 x 150 px reused from {folder}")
    return {"images": str(folder / "images" / "*.tif"), "dsm": str(folder / "dsm.tif"), "gsd_m": cfg["gsd_m"]}


#: The seams refined in blocks of 512 px (mosaic.seam_block; geoortho mosaic's default is 1024): this block's
#: 1075 x 1020 px mosaic is then 6 refine tasks, not one of 1024 x 1020 px and a sliver (the same CPU time, measured)
SEAM_BLOCK = 512


def job_file(work: Path, block: dict, workers: int, *, mosaic=True, seam_block=SEAM_BLOCK) -> Path:
    job = {"images": [block["images"]],
           "terrain": {"dem": block["dsm"], "dem_vertical": "ellipsoid"},
           "output": {"res": block["gsd_m"]},
           "mosaic": {"enabled": mosaic, "blend": "feather", "seam_block": seam_block},
           "cluster": {"workers": workers}}
    p = work / f"job-{workers}.yaml"
    p.write_text(yaml.safe_dump(job))
    return p


def _cpu() -> float:
    """CPU seconds of this process so far (user and system)."""
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def run_job(job: Path, out: Path, workers: int) -> dict:
    """One run on a fresh LocalCluster of ``workers`` processes (started before the clock, as a cluster is there
    before a job): wall times of the job and of each stage, and the workers' peak RSS."""
    from distributed import Client

    from geoortho.batch import load_job, run
    from geoortho.batch.cluster import client_for

    with client_for(None, workers=workers) as c:
        assert isinstance(c, Client)
        last = {}

        def note(e):
            if e["event"] == "job_started":
                last["start"] = time.perf_counter()
            elif e["event"] == "task_finished":
                last[e["stage"]] = time.perf_counter()
                if e["stage"] == "mosaic" and e["name"].startswith("tiles-"):
                    last["tiles"] = last["mosaic"]
                if e["name"] == "seams":
                    last["seam_plan"] = last["seams"]

        cpu0, workers0 = _cpu(), c.run(_cpu)
        t0 = time.perf_counter()
        r = run(load_job(job), out, client=c, overwrite=True, progress=note)
        wall = time.perf_counter() - t0
        cpu1, workers1 = _cpu(), c.run(_cpu)
        peaks = c.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    # each stage's wall time: from the end of the one before (all its tasks wait for it) to its last task's end
    ends = [("ortho", last["ortho"] - last["start"]), ("seams", last["seams"] - last["ortho"]),
            ("seam_plan", last["seam_plan"] - last["ortho"]), ("refine", last["seams"] - last["seam_plan"]),
            ("tiles", last["tiles"] - last["seams"]), ("assembly", last["mosaic"] - last["tiles"]),
            ("client", wall - (last["mosaic"] - last["start"]))]
    busy = sum(v for k, v in r.seconds.items() if k not in ("plan", "total"))
    stac = sum(v.get("seconds", 0.0) for v in r.results.values() if "written" in v)
    kinds = {}  # task time by kind of task (a task's key is stage-name-digest)
    for k, v in r.results.items():
        name = k.split("-")[1].split("_")[0]
        kind = {"stac": "STAC", "seam": "measures"}.get(name, "ortho" if k.startswith("ortho-") else name)
        kinds[kind] = kinds.get(kind, 0.0) + float(v.get("seconds", 0.0))
    return {"wall": wall, **{f"{k}_wall": v for k, v in ends}, "plan": r.seconds.get("plan", 0.0),
            "occupancy": busy / (workers * wall), "client_cpu": cpu1 - cpu0,
            "worker_cpu": sum(workers1[w] - workers0[w] for w in workers1),
            "ortho": r.seconds.get("ortho", 0.0), "mosaic": r.seconds.get("seams", 0.0) + r.seconds.get("mosaic", 0.0),
            "stac": stac, **{f"kind:{k}": v for k, v in kinds.items()},
            "peak_worker_bytes": max(peaks.values()), "tasks": len(r.ran)}


def _noop(*args):
    return {"ok": True}


def scheduler_overhead(n: int = 1000) -> float:
    from geoortho.batch.cluster import client_for

    with client_for(None, workers=2) as c:
        c.submit(_noop, pure=False).result()  # warm
        t0 = time.perf_counter()
        fs = [c.submit(_noop, i, pure=False) for i in range(n)]
        c.gather(fs)
        return (time.perf_counter() - t0) / n


def plan_simulated(n: int) -> tuple[float, int]:
    """Plan a simulated n-image block (the frame plugin's models, 12 Mpx drone frames over flat ground, built in
    memory as camera files would give them): seconds and peak RSS of the planning process."""
    code = f"""
import resource, time, sys
sys.path.insert(0, {str(ROOT)!r})
from geoortho.synthetic.block import drone_block
from geoortho.synthetic.scene import frame_model
from geoortho.dem import ConstantHeight
from geoortho.batch.plan import plan_models
specs = drone_block((500000.0, 4400000.0), "EPSG:32630", 100.0, n_images={n}, width=4000, height=3000,
                    gsd_m=0.03, focal_px=3000.0)
models = [frame_model(s) for s in specs]  # the frame plugin's models, as from camera files
t0 = time.perf_counter()
p = plan_models([s.name for s in specs], models, [None] * len(models), ConstantHeight(100.0))
dt = time.perf_counter() - t0
print(dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, p.describe()["mosaic_shape"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[0]), int(out[1])


def resume_after_kill(job: Path, out: Path, n_orthos: int) -> dict:
    proc = subprocess.Popen([GEOORTHO, "batch", str(job), "-o", str(out), "--progress", "none", "--overwrite"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    journal = out / "journal.jsonl"
    while proc.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= n_orthos // 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(journal.read_text().splitlines())
    t0 = time.perf_counter()
    r = subprocess.run([GEOORTHO, "batch", str(job), "-o", str(out), "--resume", "--progress", "none"],
                       capture_output=True, text=True, check=True)
    s = json.loads(r.stdout)
    return {"journalled_before_kill": done, "cached": s["cached"], "redone": s["ran"],
            "resume_wall": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--plan-images", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scene", help="folder of the synthetic block: reused when it holds one of --images images, "
                    "else rendered into it (default: rendered into a temporary folder)")
    a = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory(prefix="geoortho-bench-batch-") as tmp:
        work = Path(tmp)
        block = make_block(Path(a.scene) if a.scene else work / "scene", a.images)
        walls = {}
        from geoortho.batch import load_job
        from geoortho.batch.plan import make_plan

        from geoortho import __version__
        from geoortho.batch.graph import build_graph

        warm = load_job(job_file(work, block, 1))  # the client's imports and plugins, before any clock
        build_graph(warm, make_plan(warm), work / "warm", version=__version__)
        runs = {1: [], 2: []}
        for k in range(a.repeat):  # one and two workers in turn, so a shared machine's load drifts over both
            for workers in (1, 2):
                runs[workers].append(run_job(job_file(work, block, workers), work / f"out-{workers}", workers))
                print(f"  run {k + 1} on {workers} worker(s): {runs[workers][-1]['wall']:.1f} s (load average "
                      f"{os.getloadavg()[0]:.2f})", flush=True)
        for workers in (1, 2):
            walls[workers] = {k: statistics.median(r[k] for r in runs[workers]) for k in runs[workers][0]}
            w = walls[workers]
            print(f"wall {workers} worker(s): {w['wall']:.1f} s (plan {w['plan']:.1f} s, orthos {w['ortho_wall']:.1f} "
                  f"s, seams {w['seams_wall']:.1f} s (their plan {w['seam_plan_wall']:.1f} s, refinement "
                  f"{w['refine_wall']:.1f} s), tiles {w['tiles_wall']:.1f} s, assembly {w['assembly_wall']:.1f} s, "
                  f"in the client before and after the tasks {w['client_wall']:.1f} s); "
                  f"{w['tasks']:.0f} tasks ({w['ortho']:.1f} task-s of orthos, {w['mosaic']:.1f} of mosaic, "
                  f"{w['stac']:.1f} of the orthos' STAC items); CPU "
                  f"{w['worker_cpu']:.1f} s in the workers, {w['client_cpu']:.1f} s in the client and scheduler; "
                  f"peak worker RSS {w['peak_worker_bytes'] / 2**20:.0f} MB")
        print("task time by kind, 1 worker / 2 workers (s): " + ", ".join(
            f"{k[5:]} {walls[1][k]:.1f} / {walls[2].get(k, 0.0):.1f}" for k in walls[1] if k.startswith("kind:")))
        print("parallel efficiency T1 / (2 T2) on 2 workers (goal >= 0.8):")
        for k, what in (("ortho_wall", "ortho stage"), ("refine_wall", "seam refinement"),
                        ("tiles_wall", "mosaic tiles"), ("wall", "whole job")):
            print(f"  {what:15s} {walls[1][k]:7.1f} s / {walls[2][k]:7.1f} s = {walls[1][k] / (2 * walls[2][k]):.2f}")
        serial = sum(walls[2][k] for k in ("seam_plan_wall", "assembly_wall", "client_wall"))
        print(f"  (serial on 2 workers: the seams' plan {walls[2]['seam_plan_wall']:.1f} s and the assembly "
              f"{walls[2]['assembly_wall']:.1f} s, one task each, and the client's plan, journal and report "
              f"{walls[2]['client_wall']:.1f} s: {serial:.1f} s in all)")
        print(f"  worker occupancy (task time / (workers x wall)): 1 worker {walls[1]['occupancy']:.2f}, 2 workers "
              f"{walls[2]['occupancy']:.2f} (the share of the workers' time in tasks: what load on the machine "
              "changes least)")
        print(f"  ortho task time on 2 workers / on 1: {walls[2]['ortho'] / walls[1]['ortho']:.2f} (1.0 when each "
              "worker has a core of its own; above it, the workers shared the cores with other work)")
        r = (walls[2]["ortho"] + walls[2]["mosaic"] + walls[2]["stac"]) / (walls[1]["ortho"] + walls[1]["mosaic"]
                                                                          + walls[1]["stac"])
        print(f"  whole job = (occupancy 2 / occupancy 1) / (task time 2 / task time 1) = "
              f"{walls[2]['occupancy'] / walls[1]['occupancy']:.2f} / {r:.2f} (an identity: the first the graph's "
              "and the scheduler's part, the second what the two workers' sharing of the machine cost their tasks)")
        print(f"  the workers' CPU time on 2 workers / on 1: {walls[2]['worker_cpu'] / walls[1]['worker_cpu']:.2f} "
              "(the same work: above 1.0, what sharing the cores and memory cost them)")
        ov = statistics.median(scheduler_overhead() for _ in range(a.repeat))
        print(f"scheduler overhead: {ov * 1000:.2f} ms per task (goal < 50 ms)")
        dt, peak = plan_simulated(a.plan_images)
        print(f"plan {a.plan_images} images: {dt:.1f} s, peak {peak / 2**30:.2f} GB (goal < 30 s, < 2 GB)")
        job = job_file(work, block, 2, mosaic=False)
        r = resume_after_kill(job, work / "out-kill", a.images)
        total = r["cached"] + r["redone"]  # the orthos and the STAC tasks of their items
        print(f"resume after kill -9: {r['journalled_before_kill']} tasks journalled before the kill, "
              f"{r['cached']} reused, {r['redone']} not finished ran, "
              f"{r['journalled_before_kill'] - r['cached']} finished ones redone (of {total}: {a.images} orthos "
              f"and {total - a.images} STAC tasks); resume took {r['resume_wall']:.1f} s")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
