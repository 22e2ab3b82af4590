"""The batch engine (geoortho.batch, `geoortho batch`): job validation, planning, the journal, and whole jobs on a
real Dask LocalCluster (and on a scheduler and workers started as separate processes, as on a cluster)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rasterio
import yaml

pytest.importorskip("distributed")

from geoortho.batch import JobError, load_job, run  # noqa: E402
from geoortho.batch.schema import defaults, schema_json  # noqa: E402
from geoortho.cli import main  # noqa: E402
from conftest import free_port, raster_digest, stop_processes, write_job  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GEOORTHO = [sys.executable, "-m", "geoortho.cli"] if not (Path(sys.executable).parent / "geoortho").exists() \
    else [str(Path(sys.executable).parent / "geoortho")]


@pytest.fixture(scope="module")
def scene(batch_block):
    """The batch tests' synthetic block (tests/conftest.py)."""
    return batch_block


def _job(scene, folder: Path, **over) -> Path:
    sc, paths, _ = scene
    job = {"images": [str(Path(p)) for p in paths["images"].values()],
           "terrain": {"dem": str(paths["dsm"]), "dem_vertical": "ellipsoid", "dsm": str(paths["dsm"])},
           "output": {"res": sc.config.gsd_m},
           "mosaic": {"blend": "feather"},
           "cluster": {"workers": 2}}
    return write_job(folder, job, **over)


class _Result:
    def __init__(self, code, out, err):
        self.exit_code, self.stdout, self.stderr = code, out, err


def _cli(capsys, *args) -> _Result:
    """The CLI in this process, through its error boundary (exit code, standard output and error)."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return _Result(code, out, err)


# --- the job file ------------------------------------------------------------------------------------------------

def test_published_schema_is_the_code_schema():
    assert (ROOT / "docs" / "batch-job.schema.json").read_text() == schema_json()


def test_bad_job_file_gives_one_line_per_error_naming_the_key(tmp_path, capsys):
    p = tmp_path / "job.yaml"
    p.write_text(yaml.safe_dump({"images": ["nothing-*.tif"], "ortho": {"max_error_px": -1, "resamplign": "x"},
                                 "mosaic": {"blend": "soft"}, "terrain": {"height_m": 10}}))
    r = _cli(capsys, *["batch", str(p), "-o", str(tmp_path / "out")])
    assert r.exit_code == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    keys = ["mosaic.blend", "ortho.max_error_px", "ortho.resamplign", "images.0"]
    assert len(lines) == len(keys), lines
    for line, key in zip(sorted(lines), sorted(keys)):
        assert line.startswith(f"geoortho: error: {p}: "), line
    for key in keys:
        assert any(f": {key}: " in ln for ln in lines), (key, lines)
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


def test_yaml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "job.yaml"
    p.write_text("images: [a.tif\nterrain: {height_m: 3}\n")
    with pytest.raises(JobError) as e:
        load_job(p)
    assert "line" in str(e.value) and str(p) in str(e.value)


def test_init_writes_every_key_with_its_default_and_loads_back(scene, tmp_path, capsys):
    _, paths, _ = scene
    images = list(paths["images"].values())
    job = tmp_path / "job.yaml"
    r = _cli(capsys, *["batch", "init", str(job), *images, "--dem",
                                                        str(paths["dsm"]), "--dem-vertical", "ellipsoid"])
    assert r.exit_code == 0, r.stderr
    text = job.read_text()
    for section, values in defaults().items():
        assert f"{section}:" in text
        if isinstance(values, dict):
            for k in values:
                assert f"  {k}:" in text, k
    loaded = load_job(job)
    assert loaded.images == tuple(sorted(images))
    assert loaded.settings["terrain"]["dem_vertical"] == "ellipsoid"
    again = _cli(capsys, *["batch", "init", str(job), *images, "--height", "3"])
    assert again.exit_code == 2 and "--overwrite" in again.stderr


def test_dry_run_prints_the_plan(scene, tmp_path, capsys):
    p = _job(scene, tmp_path)
    r = _cli(capsys, *["batch", str(p), "-o", str(tmp_path / "o"), "--dry-run"])
    assert r.exit_code == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["plan"]["images"] == 4 and d["plan"]["res"] == pytest.approx(scene[0].config.gsd_m)
    stages = [t["stage"] for t in d["tasks"]]
    names = [t["name"] for t in d["tasks"] if t["stage"] == "seams"]
    assert stages.count("ortho") == 4 and names[:3] == ["grid", "layers-000-of-001", "seams"], names
    assert stages.count("mosaic") >= 3  # the tile blocks, the seam measures, the assembly
    assert names[3:] and all(n.startswith("refine-") for n in names[3:]), names  # the seams' refinement parts
    assert d["tasks"][-1]["name"] == "orthomosaic" and d["tasks"][-1]["stage"] == "mosaic"
    # the orthos' STAC items: a task after the layer tasks (it starts with the seams task), before the seams
    order = [t["name"] for t in d["tasks"]]
    assert [t["stage"] for t in d["tasks"] if t["name"].startswith("stac-")] == ["report"]
    assert order.index("layers-000-of-001") < order.index("stac-000-of-001") < order.index("seams")
    rows, cols = d["plan"]["mosaic_shape"]
    assert 100 < rows < 5000 and 100 < cols < 5000
    assert not (tmp_path / "o").exists()


# --- whole jobs ----------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def finished(scene, tmp_path_factory):
    """One whole job (adjust with GCPs and check points, orthos, mosaic, accuracy) on a 2-worker LocalCluster."""
    _, paths, _ = scene
    folder = tmp_path_factory.mktemp("batch-job")
    p = _job(scene, folder, adjust={"enabled": True, "gps_sigma_m": None},
             control={"gcp": str(paths["gcp_list"]), "checkpoints": str(paths["check_control"])})
    events = []
    result = run(load_job(p), folder / "out", progress=events.append)
    return p, folder / "out", result, events


def test_whole_job_products(finished, scene):
    from rio_cogeo.cogeo import cog_validate

    p, out, result, events = finished
    stages = [k.split("-")[0] for k in result.ran]
    assert (stages.count("adjust"), stages.count("ortho"), stages.count("accuracy")) == (1, 4, 1) \
        and stages.count("seams") >= 2 and stages.count("mosaic") >= 3 and not result.cached
    mosaic = out / "orthomosaic" / "orthomosaic.tif"
    valid, errors, _ = cog_validate(str(mosaic))
    assert valid, errors
    orthos = sorted((out / "orthophotos").glob("*.tif"))
    assert len(orthos) == 4
    with rasterio.open(orthos[0]) as a, rasterio.open(mosaic) as m:
        assert a.crs == m.crs and a.res == pytest.approx(m.res)
        # on one pixel lattice: origins differ by whole pixels
        dx = (a.transform.c - m.transform.c) / a.res[0]
        assert abs(dx - round(dx)) < 1e-6
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["stages"]["accuracy"]["n"] >= 5
    acc = rep["stages"]["accuracy"]["assessment"]
    assert acc["rmse_h"] < 3 * scene[0].config.gsd_m  # the adjusted block's check points, metres
    html = (out / "report" / "report.html").read_text()
    for part in ("Footprints", "Seam map", "Stage times", "Job settings", "<svg", "data:image/png;base64"):
        assert part in html
    cat = json.loads((out / "stac" / "catalog.json").read_text())
    assert cat["type"] == "Catalog" and len([link for link in cat["links"] if link["rel"] == "item"]) == 5
    made = {n: f for r in result.results.values() for n, f in (r.get("written") or {}).items()}  # STAC tasks
    assert set(made) == {o.stem for o in orthos}
    linked = {os.path.abspath(link["href"]) for link in cat["links"] if link["rel"] == "item"}
    assert {os.path.abspath(f) for f in made.values()} < linked
    item = json.loads(Path(made[orthos[0].stem]).read_text())
    assert (Path(made[orthos[0].stem]).parent / item["assets"]["data"]["href"]).resolve() == orthos[0].resolve()
    item = json.loads(next((out / "stac").rglob("orthomosaic.json")).read_text())
    assert "proj:code" in item["properties"] or "proj:epsg" in item["properties"]
    assert any("raster" in e for e in item["stac_extensions"])
    fr = [e for e in events if e["event"] == "task_finished"]
    assert [e["done"] for e in fr] == list(range(1, len(result.ran) + 1)) and fr[-1]["fraction"] == 1.0
    assert events[-1]["event"] == "job_finished"


def test_ortho_task_equals_the_ortho_command(finished, scene, tmp_path):
    """An ortho made by the batch job is the one `geoortho ortho` makes with the adjusted model on the same grid."""
    p, out, result, _ = finished
    first = sorted((out / "orthophotos").glob("*.tif"))[0]
    name = first.stem
    image = next(v for k, v in scene[1]["images"].items() if k == name)
    model = json.loads((out / "adjust" / "report.json").read_text())["outputs"]["models"]
    model = next(m for m in model if Path(m).name.startswith(name + "."))
    with rasterio.open(first) as ds:
        b = ds.bounds
        res = ds.res[0]
    import geoortho

    m = geoortho.open_sensor(model)
    ref = tmp_path / "ref.tif"
    geoortho.orthorectify(m, ref, image=image, dem=str(scene[1]["dsm"]), dem_vertical="ellipsoid", crs="utm",
                          resolution_m=res)
    with rasterio.open(ref) as r:
        assert r.bounds == pytest.approx(b)
    assert raster_digest(ref) == raster_digest(first)


def test_resume_reruns_nothing_and_a_changed_option_only_its_dependants(finished):
    p, out, result, _ = finished
    again = run(load_job(p), out, resume=True)
    assert not again.ran and len(again.cached) == len(result.ran)
    before = {f: raster_digest(f) for f in (out / "orthophotos").glob("*.tif")}
    changed = run(load_job(p, overrides={"mosaic": {"blend": "multiband"}}), out, resume=True)
    stages = sorted({k.split("-")[0] for k in changed.ran})
    assert stages == ["accuracy", "mosaic"], stages  # the tiles and their assembly, not the seams
    assert {f: raster_digest(f) for f in (out / "orthophotos").glob("*.tif")} == before


def test_existing_job_folder_needs_resume_or_overwrite(finished, capsys):
    p, out, _, _ = finished
    r = _cli(capsys, *["batch", str(p), "-o", str(out), "--progress", "none"])
    assert r.exit_code == 2 and "--resume" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _listening(pid) -> set:
    import psutil

    try:
        conns = psutil.Process(pid).net_connections(kind="inet")
    except psutil.Error:
        return set()
    return {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}


def test_the_default_cluster_listens_on_loopback_only():
    """Every port of the default LocalCluster (scheduler, its HTTP server, workers, nannies) is on 127.0.0.1."""
    import psutil

    from geoortho.batch.cluster import client_for

    before = _listening(os.getpid())
    with client_for(None, workers=2) as c:
        info = c.scheduler_info()
        assert c.scheduler.address.startswith("tcp://127.0.0.1:")
        assert len(info["workers"]) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
        workers = list(c.run(os.getpid).values())
        nannies = {psutil.Process(w).ppid() for w in workers}
        ports = _listening(os.getpid()) - before
        for pid in [*workers, *nannies]:
            ports |= _listening(pid)
        assert len(ports) >= 5, ports  # scheduler + its HTTP server + 2 workers + 2 nannies (+ worker HTTP)
        assert {ip for ip, _ in ports} == {"127.0.0.1"}, ports


def test_the_default_cluster_keeps_its_scratch_files_in_a_folder_removed_at_exit(tmp_path):
    """The scheduler's and workers' scratch (Dask's dask-scratch-space) in the job's folder, gone with the cluster."""
    from geoortho.batch.cluster import client_for

    scratch = tmp_path / "work" / "dask"
    with client_for(None, workers=1, scratch=str(scratch)) as c:
        dirs = c.run(lambda dask_worker: dask_worker.local_directory)
        assert all(str(d).startswith(str(scratch)) for d in dirs.values()), dirs
        assert any(scratch.iterdir())
    assert not scratch.exists()


@pytest.mark.slow
def test_job_on_separate_scheduler_and_worker_processes(scene, tmp_path):
    """As on a real cluster: `dask scheduler` and two `dask worker` processes, the job given --scheduler."""
    dask_exe = Path(sys.executable).parent / "dask"
    port = free_port()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([str(dask_exe), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2)
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask_exe), "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                           "--host", "127.0.0.1", "--no-dashboard", "--no-nanny"], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        p = _job(scene, tmp_path / "remote")
        r = subprocess.run([*GEOORTHO, "batch", str(p), "-o", str(tmp_path / "remote" / "out"), "--scheduler",
                            f"tcp://127.0.0.1:{port}", "--progress", "json"], capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr
        events = [json.loads(ln) for ln in r.stderr.splitlines() if ln.startswith("{")]
        assert events[-1]["event"] == "job_finished"
        local = tmp_path / "local"
        run(load_job(_job(scene, local)), local / "out")
        for f in (local / "out" / "orthophotos").glob("*.tif"):
            assert raster_digest(f) == raster_digest(tmp_path / "remote" / "out" / "orthophotos" / f.name)
    finally:
        stop_processes(procs)


def _wait_for(pred, timeout=300.0, step=0.2):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(step)
    return False


@pytest.mark.slow
def test_kill_the_whole_job_then_resume(scene, tmp_path):
    """kill -9 of the job midway; --resume redoes only what had not finished, and the outputs equal a clean run's."""
    # a quarter of the GSD, so each ortho takes long enough (16x the pixels) for the kill to land midway
    p = _job(scene, tmp_path, mosaic={"enabled": False}, cluster={"workers": 1},
             output={"res": scene[0].config.gsd_m / 4})
    out = tmp_path / "out"
    proc = subprocess.Popen([*GEOORTHO, "batch", str(p), "-o", str(out), "--progress", "json"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    journal = out / "journal.jsonl"
    assert _wait_for(lambda: journal.exists() and len(journal.read_text().splitlines()) >= 1, step=0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(journal.read_text().splitlines())
    assert done < 4, "the job finished before it could be killed"
    r = subprocess.run([*GEOORTHO, "batch", str(p), "-o", str(out), "--resume", "--progress", "json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["cached"] == done and summary["ran"] == 5 - done  # of 4 orthos and the STAC task of their items
    clean = tmp_path / "clean"
    run(load_job(p), clean)
    for f in (clean / "orthophotos").glob("*.tif"):
        assert raster_digest(f) == raster_digest(out / "orthophotos" / f.name)
    assert not [f for f in out.rglob("*") if ".geoortho-tmp-" in f.name]


@pytest.mark.slow
def test_kill_a_worker_midway(scene, tmp_path):
    """kill -9 of a worker process while it runs a task: Dask reruns it elsewhere; the outputs equal a clean run's."""
    import psutil
    from distributed import Client, LocalCluster

    p = _job(scene, tmp_path, mosaic={"enabled": False})
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cl, \
            Client(cl) as c:
        pids = list(c.run(os.getpid).values())
        events = []

        def kill_on_first(e):
            events.append(e)
            if e["event"] == "task_finished" and e["done"] == 1:
                os.kill(pids[0], signal.SIGKILL)

        result = run(load_job(p), tmp_path / "out", client=c, progress=kill_on_first)
        assert not psutil.pid_exists(pids[0]) or psutil.Process(pids[0]).status() == psutil.STATUS_ZOMBIE
    assert len(result.ran) == 5  # the 4 orthos and the STAC task of their items
    clean = tmp_path / "clean"
    run(load_job(p), clean)
    for f in (clean / "orthophotos").glob("*.tif"):
        assert raster_digest(f) == raster_digest(tmp_path / "out" / "orthophotos" / f.name)


def test_an_unreadable_image_stops_the_job_with_one_line(scene, tmp_path, capsys):
    _, paths, _ = scene
    broken = tmp_path / "imgs"
    broken.mkdir()
    for src in list(paths["images"].values())[:2]:
        shutil.copy(src, broken / Path(src).name)
        shutil.copy(Path(src).with_suffix(".camera.json"), broken / (Path(src).stem + ".camera.json"))
    p = _job(scene, tmp_path, images=[str(broken / "*.tif")], mosaic={"enabled": False}, cluster={"workers": 1})
    first = sorted(broken.glob("*.tif"))[0]
    first.write_bytes(b"not a tiff")
    r = _cli(capsys, "batch", p, "-o", tmp_path / "o", "--progress", "none")
    assert r.exit_code == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and str(first) in r.stderr and "Traceback" not in r.stderr
    # what finished before the failure is whole (and journalled, for --resume once the image is fixed); nothing
    # half-written or temporary is left
    for f in (tmp_path / "o").rglob("*"):
        assert ".geoortho-tmp-" not in f.name, f
        if f.suffix == ".tif":
            raster_digest(f)


def test_ortho_of_several_images_equals_the_batch_orthos(scene, tmp_path, capsys):
    """`geoortho ortho IMG... --outdir DIR` (one process, no job file) puts every image on the batch job's grid."""
    _, paths, _ = scene
    images = list(paths["images"].values())
    res = scene[0].config.gsd_m
    r = _cli(capsys, "ortho", *images, "--outdir", tmp_path / "many", "--dem", paths["dsm"], "--dem-vertical",
             "ellipsoid", "--res", res, "-q")
    assert r.exit_code == 0, r.stderr
    p = _job(scene, tmp_path / "job", mosaic={"enabled": False})
    run(load_job(p), tmp_path / "job" / "out")
    made = sorted((tmp_path / "many").glob("*.tif"))
    assert [f.name for f in made] == sorted(f"{Path(i).stem}.tif" for i in images)
    for f in made:
        assert raster_digest(f) == raster_digest(tmp_path / "job" / "out" / "orthophotos" / f.name)
    again = _cli(capsys, "ortho", *images, "--outdir", tmp_path / "many", "--height", "100")
    assert again.exit_code == 2 and "--overwrite" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    both = _cli(capsys, "ortho", *images, "-o", tmp_path / "x.tif", "--height", "100")
    assert both.exit_code == 2 and "--outdir" in both.stderr


def test_stac_items_written_by_tasks_make_the_same_catalog(tmp_path):
    """The STAC tasks write their orthos' items (report.write_items) and the client links them: the catalog and
    the items are those the client writes when it makes every item itself (pystac's own catalog)."""
    import numpy as np
    from rasterio.transform import from_origin

    from geoortho.batch import report

    paths = {}
    for k, name in enumerate(("IMG_000", "IMG_001", "orthomosaic")):
        paths[name] = str(tmp_path / f"{name}.tif")
        with rasterio.open(paths[name], "w", driver="GTiff", width=20, height=10, count=1, dtype="uint8",
                           crs="EPSG:32630", transform=from_origin(500000 + 10 * k, 4400000, 1.0, 1.0)) as ds:
            ds.write(np.full((1, 10, 20), 10 + k, np.uint8))
    items = {n: report.stac_item(p, n) for n, p in paths.items()}
    whole = report.stac_items(paths, str(tmp_path / "a"), items)
    by_task = report.write_items({n: paths[n] for n in ("IMG_000", "IMG_001")}, str(tmp_path / "b"), items)
    parts = report.stac_items(paths, str(tmp_path / "b"), items, dict(zip(("IMG_000", "IMG_001"), by_task)))
    assert [Path(p).relative_to(tmp_path / "a") for p in whole] == [Path(p).relative_to(tmp_path / "b")
                                                                   for p in parts]
    for a, b in zip(whole, parts):
        assert Path(a).read_text().replace(str(tmp_path / "a"), "X") == \
            Path(b).read_text().replace(str(tmp_path / "b"), "X"), a
