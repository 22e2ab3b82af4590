"""geoortho.synthetic.perturb: the starting cameras an adjustment of a synthetic scene begins from (shared by
tests/test_bundle_scene.py and benchmarks/block_scenes.py)."""

import numpy as np
import pytest

from geoortho.bundle import LocalFrame
from geoortho.plugins import load_plugins
from geoortho.synthetic import drone_block, frame_model
from geoortho.synthetic.perturb import perturbed_cameras


@pytest.fixture
def truth(tmp_path):
    """Three true cameras written as a scene writes them: ``images/NAME.tif`` with ``NAME.camera.json`` beside it."""
    reg = load_plugins()
    folder = tmp_path / "images"
    folder.mkdir()
    specs = drone_block((500_000.0, 4_600_000.0), "EPSG:32617", 100.0, n_images=3, seed=1)
    images, models = {}, {}
    for sp in specs:
        path = folder / f"{sp.name}.tif"
        path.write_bytes(b"pixels of " + sp.name.encode())           # copied, never read
        models[sp.name] = frame_model(sp, registry=reg)
        reg.write_model(models[sp.name], folder / sp.name, image=path)
        images[sp.name] = str(path)
    return images, models


def test_poses_moved_within_bounds_and_reproducibly(truth, tmp_path):
    images, models = truth
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    out = perturbed_cameras(images, a)
    assert out == [str(a / f"{n}.tif") for n in sorted(images)]
    perturbed_cameras(images, b)
    reg = load_plugins()
    for name in sorted(images):
        assert (a / f"{name}.tif").read_bytes() == (b"pixels of " + name.encode())
        assert (a / f"{name}.camera.json").read_bytes() == (b / f"{name}.camera.json").read_bytes()
        start = reg.open_sensor(a / f"{name}.tif")                     # the sidecar is found beside the copy
        true = models[name]
        lon, lat, h = true.centre_geodetic
        lf = LocalFrame(float(lon), float(lat), float(h))
        moved = lf.from_geodetic(*(np.atleast_1d(v) for v in start.centre_geodetic))[0]
        assert np.all(np.abs(moved) <= 0.5) and np.linalg.norm(moved) > 0.01, moved
        # a tilt of at most 0.3 degrees about each axis turns the optical axis by at most ~0.52 degrees
        ray = [np.array(m.pose.rotation, dtype=float).T @ [0.0, 0.0, 1.0] for m in (true, start)]
        angle = np.degrees(np.arccos(np.clip(np.dot(*ray) / np.linalg.norm(ray[0]) / np.linalg.norm(ray[1]), -1, 1)))
        assert 0 < angle < 0.53, angle


def test_seed_changes_the_perturbation(truth, tmp_path):
    images, _ = truth
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    perturbed_cameras(images, a, seed=3)
    perturbed_cameras(images, b, seed=4)
    name = sorted(images)[0]
    assert (a / f"{name}.camera.json").read_text() != (b / f"{name}.camera.json").read_text()
