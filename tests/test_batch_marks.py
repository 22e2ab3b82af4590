"""The per-mark blunder test of horizontal-only check points (geoortho.batch.marks) and the accuracy stage's two
figures, with every mark and with the flagged marks left out (docs/batch.md, Toledo)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from geoortho.batch.marks import check_marks, default_tolerance_m

# one degree of latitude, metres (the module's sphere)
DEG = math.pi / 180.0 * 6_371_008.8


def _mark(point, image, east_m, north_m):
    return {"point": point, "image": image, "lon": 10.0 + east_m / (DEG * math.cos(math.radians(45.0))),
            "lat": 45.0 + north_m / DEG}


def _status(out):
    return {(m["point"], m["image"]): m["status"] for m in out}


def test_marks_against_their_points_median():
    marks = [_mark("A", "i1", 0, 0), _mark("A", "i2", 1.5, -1), _mark("A", "i3", 100, -150),  # i3 is off
             _mark("B", "i3", 60, 0), _mark("B", "i4", 0, 0),      # two disagree; i3 has an outlier at A
             _mark("C", "i1", 0, 0), _mark("C", "i2", 0, 40),      # two disagree; no evidence either way
             _mark("D", "i4", 3, 4), _mark("D", "i2", -3, -4),     # two within the tolerance of their midpoint
             _mark("E", "i1", 500, 500)]                           # one mark
    out = check_marks(marks, 10.0)
    assert _status(out) == {("A", "i1"): "consistent", ("A", "i2"): "consistent", ("A", "i3"): "outlier",
                            ("B", "i3"): "outlier", ("B", "i4"): "untested",
                            ("C", "i1"): "undecided", ("C", "i2"): "undecided",
                            ("D", "i4"): "consistent", ("D", "i2"): "consistent", ("E", "i1"): "untested"}
    d = {(m["point"], m["image"]): m["from_median_m"] for m in out}
    assert d[("A", "i1")] == pytest.approx(math.hypot(1.5, 1.0), abs=0.01)  # the median is (1.5, -1)
    assert d[("A", "i3")] == pytest.approx(math.hypot(98.5, 149.0), abs=0.05)
    assert d[("D", "i4")] == pytest.approx(5.0, abs=0.01) and d[("E", "i1")] is None
    assert [m["lon"] for m in out] == [m["lon"] for m in marks]  # a copy, marks unchanged
    # a tolerance wider than every disagreement flags nothing
    assert set(_status(check_marks(marks, 200.0)).values()) == {"consistent", "untested"}
    assert default_tolerance_m(0.15) == pytest.approx(7.5)
    with pytest.raises(ValueError, match="tolerance"):
        check_marks(marks, 0.0)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from geoortho.synthetic.scene import SceneConfig, make_scene, write_scene

    sc = make_scene(SceneConfig(seed=5, n_images=4, width=240, height=180, supersample=1, workers=1, n_check=0,
                                n_gcp=10))
    return sc, write_scene(sc, tmp_path_factory.mktemp("batch-marks-scene") / "scene")


@pytest.mark.slow  # 20-90 s on the shared machine: the scene's rendering, and each mark marched alone down its ray
def test_a_blundered_mark_is_flagged_and_both_figures_given(scene, tmp_path):
    """One check-point mark moved by 40 px (8 m at 0.2 m, another feature): flagged as an outlier with its offset,
    the figure with every mark carries it, the figure without flagged marks is that of exact marks."""
    from geoortho.batch.accuracy import grade_checkpoints
    from geoortho.bundle.control import read_control
    from geoortho.dem import open_dem

    sc, paths = scene
    c = read_control(paths["gcp_list"], kind="check")
    counts = np.bincount(c.obs_point, minlength=len(c))
    k = int(np.flatnonzero(counts[c.obs_point] >= 3)[0])  # a mark of a point seen in three images or more
    pid, image = c.ids[int(c.obs_point[k])], c.obs_image[k]
    lines = Path(paths["gcp_list"]).read_text().splitlines()
    rows = [i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")][1:]  # after the CRS line
    f = lines[rows[k]].split()
    assert f[5] == image
    f[3] = repr(float(f[3]) + 40.0)
    lines[rows[k]] = " ".join(f)
    gcp = tmp_path / "gcp_list.txt"
    gcp.write_text("\n".join(lines) + "\n")
    report = tmp_path / "adjust-report.json"
    report.write_text(json.dumps({"check_points": {"points": []}}))
    gsd = sc.config.gsd_m
    r = grade_checkpoints(str(gcp), "EPSG:4979", str(report), str(tmp_path / "acc.json"), crs="EPSG:32631",
                          options={"horizontal_only": True, "mark_tolerance_m": 10 * gsd}, gsd_m=gsd,
                          plotted=(sc.models, open_dem(paths["dsm"], vertical="ellipsoid")))
    flagged = r["mark_test"]["flagged"]
    assert [(m["point"], m["image"], m["status"]) for m in flagged] == [(pid, image, "outlier")]
    assert flagged[0]["from_median_m"] > 30 * gsd and math.hypot(flagged[0]["dx"], flagged[0]["dy"]) > 30 * gsd
    assert r["mark_test"]["tolerance_m"] == 10 * gsd and "stated coordinates are not used" in r["mark_test"]["rule"]
    wf = r["without_flagged"]
    assert wf["n"] == r["n"] == len(c) and wf["left_out"] == []
    assert wf["assessment"]["rmse_h"] < 3 * gsd < r["assessment"]["rmse_h"]
    assert Path(wf["json"]).name == "acc-without-flagged.json" and Path(wf["html"]).exists()
    assert {o["status"] for o in r["observations"][pid]} == {"consistent", "outlier"}
    # the job report's summary rows: both figures, both ASPRS statements, the flagged mark named
    from geoortho.batch.report import _accuracy_rows

    rows = _accuracy_rows(r)
    flagged_row = next(v for k, v in rows.items() if k.startswith("marks flagged (tolerance"))
    assert f"{pid} in {image} (outlier" in flagged_row
    assert float(rows["RMSE_H (m), every mark"]) == pytest.approx(r["assessment"]["rmse_h"], abs=1e-3)
    assert rows["RMSE_H (m), flagged marks left out"].endswith(f"over {len(c)} points")
    for k in ("ASPRS statement, every mark", "ASPRS statement, flagged marks left out"):
        assert "tested as required by ASPRS Positional Accuracy Standards" in rows[k], rows[k]
