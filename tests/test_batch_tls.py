"""A batch job on a remote cluster over Dask's TLS, as docs/batch.md says to run one: `dask scheduler` and a
`dask worker tls://...` started as separate processes with the --tls-* options and a self-signed certificate, the
job naming the certificate files in `cluster.security` and given `--scheduler tls://127.0.0.1:PORT`; without the
certificates, one line naming cluster.security and exit 2."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import free_port, raster_digest, stop_processes, write_job

GEOORTHO = [sys.executable, "-m", "geoortho.cli"] if not (Path(sys.executable).parent / "geoortho").exists() \
    else [str(Path(sys.executable).parent / "geoortho")]
DASK = Path(sys.executable).parent / "dask"


def _certificate(folder: Path) -> dict:
    """A self-signed certificate for 127.0.0.1 (its own CA), made by the openssl command."""
    folder.mkdir(parents=True, exist_ok=True)
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    return {"ca_file": str(cert), "cert": str(cert), "key": str(key)}


def _job(scene, folder: Path, **over) -> Path:
    sc, paths, _ = scene
    images = [str(Path(p)) for p in paths["images"].values()][:2]
    job = {"images": images, "terrain": {"dem": str(paths["dsm"]), "dem_vertical": "ellipsoid"},
           "output": {"res": sc.config.gsd_m}, "mosaic": {"blend": "feather"}}
    return write_job(folder, job, **over)


@pytest.fixture(scope="module")
def scene(batch_block):
    return batch_block


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("openssl") is None, reason="the openssl command makes the test's certificate")
def test_job_over_tls_on_separate_scheduler_and_worker(scene, tmp_path):
    sec = _certificate(tmp_path / "tls")
    tls = ["--tls-ca-file", sec["ca_file"], "--tls-cert", sec["cert"], "--tls-key", sec["key"]]
    port = free_port()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", *tls], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2)
        procs.append(subprocess.Popen([str(DASK), "worker", f"tls://127.0.0.1:{port}", "--nthreads", "1", "--host",
                                       "127.0.0.1", "--no-dashboard", "--no-nanny", *tls], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = f"tls://127.0.0.1:{port}"
        # without the certificates: the job file's error, before any connection
        bare = _job(scene, tmp_path / "bare", cluster={"scheduler": address})
        r = subprocess.run([*GEOORTHO, "batch", str(bare), "-o", str(tmp_path / "bare" / "out")],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "cluster.security" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        # nor with the address given on the command line
        bare2 = tmp_path / "bare2"
        r = subprocess.run([*GEOORTHO, "batch", str(_job(scene, bare2)), "-o", str(bare2 / "out"), "--scheduler",
                            address], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "cluster.security" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "bare2" / "out").exists()
        # with them, through --scheduler
        p = _job(scene, tmp_path / "remote", cluster={"security": sec})
        r = subprocess.run([*GEOORTHO, "batch", str(p), "-o", str(tmp_path / "remote" / "out"), "--scheduler", address,
                            "--progress", "json"], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        events = [json.loads(ln) for ln in r.stderr.splitlines() if ln.startswith("{")]
        assert events[-1]["event"] == "job_finished"
        local = tmp_path / "local"
        r = subprocess.run([*GEOORTHO, "batch", str(_job(scene, local, cluster={"workers": 1})), "-o",
                            str(local / "out")], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        orthos = sorted((local / "out" / "orthophotos").glob("*.tif"))
        assert len(orthos) == 2
        for f in orthos:
            assert raster_digest(f) == raster_digest(tmp_path / "remote" / "out" / "orthophotos" / f.name)
    finally:
        stop_processes(procs)
