"""``geoortho demo`` end to end on a small block, its exit code, and one-line errors of ``demo`` and ``synth``."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GEOORTHO = [sys.executable, "-m", "geoortho.cli"] if not (ROOT / ".venv/bin/geoortho").exists() else [
    str(ROOT / ".venv/bin/geoortho")]


def run(*args, timeout=300):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(GEOORTHO + list(args), capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    # the DSM step needs a block (2 small along-strip images give 0.23 m: above its mark); CI's default demo runs it
    p = run("demo", str(out), "--images", "2", "--size", "160", "120", "--no-stereo")
    return out, p


@pytest.mark.slow
def test_demo_runs_end_to_end(demo):
    out, p = demo
    assert p.returncode == 0, p.stderr
    assert "[1/7]" in p.stderr and "[6/7]" in p.stderr and "[7/7]" in p.stderr, "progress is shown"
    assert "px RMS" in p.stdout and "accuracy" in p.stdout
    for f in ("scene/dsm.tif", "scene/truth_ortho.tif", "scene/images/IMG_000.tif", "scene/images/IMG_000.camera.json",
              "orthos/IMG_000.tif", "orthos/IMG_001.tif", "mosaic.tif", "accuracy.html", "accuracy.json",
              "checkpoints_measured.csv", "demo.json", "batch/job.yaml", "batch/out/orthomosaic/orthomosaic.tif",
              "batch/out/report/report.html", "batch/out/stac/catalog.json", "batch/out/journal.jsonl"):
        assert (out / f).is_file(), f
    d = json.loads((out / "demo.json").read_text())
    assert d["ok"] and not d["problems"]
    for o in d["orthos"].values():
        assert o["windows"] >= 5 and o["rms_px"] <= 0.1
    assert d["mosaic"]["rms_px"] <= 0.2
    # the ghost area before and after, against the renderer's truth, and the true-ortho mosaic beside the plain one
    assert "ghost pixels (painted from a roof): plain" in p.stderr and "true-ortho mosaic:" in p.stderr
    g = d["ghosts"]
    assert g["plain_px"] > 50 and g["masked_px"] <= 0.01 * g["plain_px"]
    t = d["mosaic"]["true_mosaic"]
    assert t["near_walls_mae_dn"]["true"] < t["near_walls_mae_dn"]["plain"]
    assert t["seen_by_no_image"]["index_code"] == 254 and (out / "true_orthos/IMG_000.quality.tif").is_file()
    assert d["batch"]["rms_px"] <= 0.2 and d["batch"]["tasks"] >= 2 + 1 + 1 + 1  # 2 orthos, seams, tiles, assembly
    assert d["accuracy"]["n"] >= 3 and d["accuracy"]["rmse_h_m"] < 0.2 * 0.2
    assert "[7/7] DSM from the images skipped" in p.stderr and not d["stereo"]
    assert "<html" in (out / "accuracy.html").read_text().lower()
    assert not list(out.rglob(".*geoortho-tmp*"))  # geoortho.atomic temporaries


@pytest.mark.slow
def test_the_documented_accuracy_command_runs_on_the_demo_s_files(demo, tmp_path):
    """docs/demo.md's `geoortho accuracy` line, as written there (demo-out -> this demo's folder), without --crs."""
    out, p = demo
    assert p.returncode == 0, p.stderr
    text = (ROOT / "docs" / "demo.md").read_text()
    start = text.index("geoortho accuracy --checkpoints demo-out/scene/check.csv")
    args = text[start:text.index("```", start)].replace("\\\n", " ").split()
    assert "--crs" not in args
    args = [a.replace("demo-out", str(out)) for a in args[1:]]
    r = run(*args)
    assert r.returncode == 0, r.stderr
    assert (out / "accuracy-cli.html").is_file() and "PASS" in r.stdout


def test_demo_fails_when_a_figure_misses_its_mark(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from geoortho.cli import build_cli
    from geoortho.synthetic import tour

    monkeypatch.setattr(tour, "MAX_ORTHO_RMS_PX", -1.0)
    r = CliRunner().invoke(build_cli(), ["demo", str(tmp_path / "again"), "--images", "1", "--size", "96", "80",
                                         "--no-mosaic", "--no-report"])
    assert r.exit_code == 1, r.output
    assert "FAILED" in r.output


@pytest.mark.parametrize("command", ["demo", "synth"])
def test_output_that_is_a_file_is_a_one_line_error(tmp_path, command):
    f = tmp_path / "taken"
    f.write_text("x")
    p = run(command, str(f), "--images", "1", "--size", "64", "64")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("geoortho: error:")]
    assert len(lines) == 1 and "taken" in lines[0]


def test_synth_writes_a_scene_the_cli_can_orthorectify(tmp_path):
    out = tmp_path / "s"
    p = run("synth", str(out), "--images", "1", "--size", "96", "72", "--no-buildings", "--seed", "4",
            "--supersample", "1", "--checks", "3", "--gcps", "2")
    assert p.returncode == 0, p.stderr
    assert (out / "scene.json").is_file() and (out / "gcp_list.txt").is_file()
    q = run("ortho", str(out / "images/IMG_000.tif"), "-o", str(tmp_path / "o.tif"), "--dem", str(out / "dsm.tif"),
            "--dem-vertical", "ellipsoid")
    assert q.returncode == 0, q.stderr
    assert (tmp_path / "o.tif").is_file()
