"""End to end on a rendered synthetic scene (geoortho.synthetic): images, camera files, DSM with buildings, ODM GCPs.

The cameras are perturbed (0.5 m, 0.3 degrees), then ``geoortho adjust IMAGE... -o OUTDIR`` finds tie points in the
rendered images, adjusts with the scene's gcp_list.txt and check points, and writes camera files. Rendering the scene
takes most of a minute, so the test is ``-m slow``.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from geoortho.cli import build_cli
from geoortho.synthetic.perturb import perturbed_cameras

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from geoortho.synthetic import SceneConfig, make_scene, write_scene

    out = tmp_path_factory.mktemp("scene")
    sc = make_scene(SceneConfig(seed=1, n_images=4, workers=1, supersample=1, n_check=12))
    return sc, write_scene(sc, out), out


def test_cli_block_on_a_rendered_scene(scene, tmp_path):
    images = perturbed_cameras(scene[1]["images"], tmp_path)
    checks = Path(scene[1]["check_control"])
    out = tmp_path / "adjusted"
    r = CliRunner().invoke(build_cli(), [
        "adjust", *images, "--dem", str(scene[1]["dsm"]), "--dem-vertical", "ellipsoid", "--gcp",
        str(scene[1]["gcp_list"]), "--gcp-sigma", "0.02,0.02", "--gcp-sigma-px", "0.3", "--checkpoints", str(checks),
        "--gps-sigma", "1,1,1", "--tie-sigma", "0.5", "-o", str(out)])
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "report.json").read_text())
    gsd = 0.2
    # the floor: the same check points intersected with the true cameras (their image measurements have 0.3 px of
    # noise, and the base/height ratio is 0.15, so heights of two-ray points scatter by decimetres)
    floor = _truth_check_errors(scene, checks)
    after = rep["check_points"]["after"]
    before = rep["check_points"]["before"]
    assert before["rmse_3d_m"] > 3 * floor["rmse_3d_m"]
    assert after["rmse_horizontal_m"] < 1.5 * floor["rmse_horizontal_m"] + 0.02, (after, floor)
    assert after["rmse_up_m"] < 1.5 * floor["rmse_up_m"] + 0.05, (after, floor)
    assert rep["tie_points"]["after"]["rms_px"] < 0.3
    assert rep["gcps"]["after"]["rms_px"] < 0.5  # 0.3 px of noise per coordinate
    assert len(list(out.glob("*.camera.json"))) == 4


def _truth_check_errors(scene, checks):
    from geoortho.bundle import LocalFrame, SensorBlock, intersect_rays, read_control
    from geoortho.bundle.report import ground_stats
    from geoortho.dem import ConstantHeight
    from geoortho_frame.readers import read_camera_json

    names = sorted(scene[1]["images"])
    truth = [read_camera_json(scene[1]["images"][n].replace(".tif", ".camera.json")) for n in names]
    c = read_control(checks)
    frame = LocalFrame(float(np.mean(c.lon)), float(np.mean(c.lat)), float(np.mean(c.h)))
    sb = SensorBlock(truth, frame)
    cam = np.array([names.index(i.replace(".tif", "")) for i in c.obs_image])
    seen = np.bincount(c.obs_point, minlength=len(c)) >= 2
    pts, ok = intersect_rays(sb, sb.initial_cameras(), cam, c.obs_point, c.obs_xy, len(c),
                             ConstantHeight(float(np.mean(c.h))))
    err = pts - frame.from_geodetic(c.lon, c.lat, c.h)
    return ground_stats(err[seen & ok])
