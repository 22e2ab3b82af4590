"""Bad input and cancellation through processing.run(): the CLI's one line in a QgsProcessingException, and
nothing left behind by a cancelled run."""

from __future__ import annotations

import json
import os

import pytest
from qgis_fixtures import Recorder, cli, run_alg


def dem(block):
    return {"DEM": str(block / "dsm.tif"), "DEM_VERTICAL": 1}


def test_bad_input_raises_the_cli_message(block, tmp_path):
    from qgis.core import QgsProcessingException
    out = tmp_path / "o.tif"
    # a DEM is no image: no sensor model
    with pytest.raises(QgsProcessingException) as caught:
        run_alg("orthorectify", {"INPUT": str(block / "dsm.tif"), "HEIGHT": 0.0, "OUTPUT": str(out)})
    done = cli("ortho", block / "dsm.tif", "--height", "0", "-o", tmp_path / "c.tif", check=False)
    assert done.returncode == 2
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("geoortho: error: ") and str(caught.value) == line
    assert os.listdir(tmp_path) == []


def test_bad_transform_points_raise_the_cli_message(block, tmp_path):
    """geoortho's own refusal (a model file that is not one), not a message the provider made up."""
    from qgis.core import QgsProcessingException
    bad = tmp_path / "bad.camera.json"
    bad.write_text('{"format": "nonsense"}')
    with pytest.raises(QgsProcessingException) as caught:
        run_alg("orthorectify", {"INPUT": str(block / "images" / "IMG_000.tif"), "MODEL": str(bad), **dem(block),
                                 "OUTPUT": str(tmp_path / "o.tif")})
    done = cli("ortho", block / "images" / "IMG_000.tif", "--model", bad, "--dem", block / "dsm.tif",
               "--dem-vertical", "ellipsoid", "-o", tmp_path / "c.tif", check=False)
    assert done.returncode == 2 and str(caught.value) == done.stderr.strip().splitlines()[-1]
    assert sorted(os.listdir(tmp_path)) == ["bad.camera.json"]


def test_missing_executable_is_named(block, tmp_path, monkeypatch):
    from qgis.core import QgsProcessingException
    monkeypatch.setenv("GEOORTHO_EXE", str(tmp_path / "nowhere" / "geoortho"))
    with pytest.raises(QgsProcessingException, match="GEOORTHO_EXE names .*not an executable"):
        run_alg("orthorectify", {"INPUT": str(block / "images" / "IMG_000.tif"), **dem(block),
                                 "OUTPUT": str(tmp_path / "o.tif")})


def test_cancel_stops_geoortho_and_leaves_nothing(block, tmp_path):
    """Cancelled at the first progress event of a run of 24 work units: SIGTERM, no output, no temporary."""
    from qgis.core import QgsProcessingException
    feedback = Recorder(cancel_at=0.1)
    out = tmp_path / "o.tif"
    with pytest.raises(QgsProcessingException, match="cancelled"):
        run_alg("orthorectify", {"INPUT": str(block / "images" / "IMG_000.tif"), **dem(block), "RESOLUTION": 0.01,
                                 "MAX_ERROR_PX": 0.0, "OUTPUT": str(out)}, feedback)
    assert 0 < max(feedback.progress) < 100
    assert os.listdir(tmp_path) == []


def test_cancel_keeps_an_output_that_existed_before(block, tmp_path):
    """Replacing an output QGIS asked about (the provider passes --overwrite), then cancelling: the old file stays."""
    from qgis.core import QgsProcessingException
    out = tmp_path / "o.tif"
    out.write_bytes(b"the old output")
    with pytest.raises(QgsProcessingException, match="cancelled"):
        run_alg("orthorectify", {"INPUT": str(block / "images" / "IMG_000.tif"), **dem(block), "RESOLUTION": 0.01,
                                 "MAX_ERROR_PX": 0.0, "OUTPUT": str(out)}, Recorder(cancel_at=0.1))
    assert out.read_bytes() == b"the old output" and os.listdir(tmp_path) == ["o.tif"]


def test_cancel_of_many_removes_what_the_job_added(block, tmp_path):
    """Two of the folder's images (a pattern) into a folder that holds a file: the job is run with --overwrite
    (QGIS asked), cancelled after its first ortho: SIGTERM to the job, everything it added removed, the file kept."""
    feedback = Recorder(cancel_at=30)
    from qgis.core import QgsProcessingException
    out = tmp_path / "job"
    out.mkdir()
    (out / "notes.txt").write_text("the user's")
    with pytest.raises(QgsProcessingException, match="cancelled"):
        run_alg("orthorectifymany", {"FOLDER": str(block / "images"), "PATTERN": "IMG_00[01].tif", **dem(block),
                                     "RESOLUTION": 0.05, "WORKERS": 1, "OUTPUT": str(out)}, feedback)
    assert "--overwrite" in feedback.commands[0]
    # the two orthos and the task writing their STAC items (stage report)
    assert any(line.startswith("batch: 3 tasks (ortho 2, report 1)") for line in feedback.info)
    assert 30 <= max(feedback.progress) < 100
    assert os.listdir(out) == ["notes.txt"] and os.listdir(tmp_path) == ["job"]


def test_bad_input_of_many_raises_the_cli_message(block, tmp_path):
    """A DEM among the images: the batch job's own line (the same job run by geoortho batch), nothing written."""
    from qgis.core import QgsProcessingException
    images = [str(block / "images" / "IMG_000.tif"), str(block / "dsm.tif")]
    with pytest.raises(QgsProcessingException) as caught:
        run_alg("orthorectifymany", {"INPUTS": images, **dem(block), "OUTPUT": str(tmp_path / "job")})
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"images": images, "terrain": {"dem": str(block / "dsm.tif"),
                                                             "dem_vertical": "ellipsoid"}}))
    done = cli("batch", job, "-o", tmp_path / "c", check=False)
    assert done.returncode == 2
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("geoortho: error: ") and "dsm.tif" in line and str(caught.value) == line
    assert sorted(os.listdir(tmp_path)) == ["job.json"]
