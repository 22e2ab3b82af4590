import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The tests inside real QGIS run in QGIS's own Python (scripts/test-qgis, tests/qgis/pytest.ini), not here.
collect_ignore = ["qgis"]

#: Every RPC in the shared data, relative to it (the GDAL agreement and kernel tests run on all of them).
RPC_FILES = [
    "rpc-files/rpc_IKONOS.txt",
    "rpc-files/20191015_073816_ssc1d3_0011_basic_l1a_panchromatic_dn_RPC.TXT",
    "rpc-files/rpc_PLANET_L1A.txt",
    "rpc-files/rpc_PLANET_L1B.txt",
    "rpc-files/rpc_PLEIADES.xml",
    "rpc-files/rpc_SPOT6.xml",
    "rpc-files/rpc_WV2.xml",
    "rpc-files/rpc_WV3.xml",
    "rpc-files/JAX_068_001_RGB.json",
    "rpc-files/gdal-autotest/rpc_vrt_QB02_rpc.txt",
    "rpc-files/gdal-autotest/transformer_11_rpc.txt",
    "rpc-files/gdal-autotest/transformer_15_rpc.txt",
    "pleiades-reunion-pair/img_01.tif",
    "pleiades-reunion-pair/img_02.tif",
]


def shared_data_dir() -> Path:
    return Path(os.environ.get("GEOORTHO_TEST_DATA", ROOT.parent / "shared" / "data")).resolve()


@pytest.fixture(scope="session")
def data_dir() -> Path:
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"shared test data not found at {d} (set GEOORTHO_TEST_DATA)")
    return d


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"test data file missing: {path}")
    return path


@pytest.fixture(scope="module")
def batch_block(tmp_path_factory):
    """The synthetic block the batch tests run whole jobs on (``tests/test_batch.py``, ``tests/test_batch_stereo.py``):
    seed 5, four 240 x 180 images, 8 GCPs and 16 check points, rendered and written once per test module.
    ``(scene, the paths write_scene wrote, the folder holding its ``scene/``)``."""
    from geoortho.synthetic.scene import SceneConfig, make_scene, write_scene

    sc = make_scene(SceneConfig(seed=5, n_images=4, width=240, height=180, supersample=1, workers=1, n_check=16,
                                n_gcp=8))
    out = tmp_path_factory.mktemp("batch-scene")
    return sc, write_scene(sc, out / "scene"), out


def write_job(folder: Path, job: dict, **over) -> Path:
    """``folder/job.yaml`` (the folder made if needed): ``job`` with each section of ``over`` merged into it (a dict
    updates that section's keys, anything else replaces the section). The batch tests' job files."""
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    for k, v in over.items():
        job[k] = {**job.get(k, {}), **v} if isinstance(v, dict) else v
    p = folder / "job.yaml"
    p.write_text(yaml.safe_dump(job))
    return p


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the batch tests' separate Dask schedulers)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_processes(procs) -> None:
    """SIGTERM to each process, the last started first; killed after 20 s if it has not exited."""
    import subprocess

    for pr in procs[::-1]:
        pr.terminate()
    for pr in procs:
        try:
            pr.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pr.kill()
            pr.wait()


def raster_digest(path) -> bytes:
    """A raster's pixels and first band's mask, to compare two outputs."""
    import rasterio

    with rasterio.open(path) as ds:
        return ds.read().tobytes() + ds.read_masks(1).tobytes()
