"""The provider on the Pleiades pair over La Reunion (RPCs in GeoTIFF tags, s2p's DSM; see its SOURCE.md): two
orthos on overlapping halves of the DSM (as docs/mosaic.md makes them), their mosaic, the adjustment, footprints and
points, each against the same geoortho command line or GDAL's published values."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from qgis_fixtures import Recorder, cli, read_json, run_alg
from rasters import assert_one_grid, assert_same_raster, describe

pytestmark = pytest.mark.pleiades
#: Halves of the DSM's extent (x 359746 .. 360106.5, y 7651553.5 .. 7651923, EPSG:32740) overlapping by 160 m.
BOUNDS = {"img_01": (359746.0, 7651554.0, 360006.0, 7651923.0), "img_02": (359846.0, 7651554.0, 360106.0, 7651923.0)}


def params(pleiades, name, out):
    x0, y0, x1, y1 = BOUNDS[name]
    return {"INPUT": str(pleiades / f"{name}.tif"), "DEM": str(pleiades / "dsm_s2p.tif"), "DEM_VERTICAL": 1,
            "CRS": "EPSG:32740", "RESOLUTION": 1.0, "EXTENT": f"{x0},{x1},{y0},{y1} [EPSG:32740]", "OUTPUT": str(out)}


def cli_ortho(pleiades, name, out):
    cli("ortho", pleiades / f"{name}.tif", "--dem", pleiades / "dsm_s2p.tif", "--dem-vertical", "ellipsoid",
        "--crs", "EPSG:32740", "--res", "1", "--bounds", *BOUNDS[name], "-o", out, "-q")


@pytest.fixture(scope="module")
def orthos(pleiades, tmp_path_factory):
    d = tmp_path_factory.mktemp("pleiades")
    out = {}
    for name in BOUNDS:
        feedback = Recorder()
        run_alg("orthorectify", params(pleiades, name, d / f"{name}.tif"), feedback)
        assert feedback.progress[-1] == 100 and feedback.progress == sorted(feedback.progress)
        out[name] = d / f"{name}.tif"
    return out


def test_orthos_are_the_cli_runs(pleiades, orthos, tmp_path):
    for name, path in orthos.items():
        cli_ortho(pleiades, name, tmp_path / f"{name}.tif")
        d = assert_same_raster(path, tmp_path / f"{name}.tif")
        assert d["epsg"] == "32740" and d["layout"] == "COG" and d["geotransform"][1] == 1.0
        assert d["geotransform"][0] == BOUNDS[name][0] and d["size"] == (260, 369)
        assert 0.5 < (d["mask"] > 0).mean() < 1.0  # the DSM's NaN holes are masked, not filled


def test_mosaic_of_the_pair(orthos, tmp_path):
    feedback = Recorder()
    result = run_alg("mosaic", {"INPUTS": [str(p) for p in orthos.values()], "OUTPUT": str(tmp_path / "m.tif")},
                     feedback)
    cli("mosaic", *orthos.values(), "-o", tmp_path / "c.tif")
    d = assert_same_raster(tmp_path / "m.tif", tmp_path / "c.tif")
    assert d["size"] == (360, 369) and d["layout"] == "COG"
    index = describe(result["INDEX"])["pixels"][0]
    assert {0, 1} <= set(np.unique(index))
    assert json.loads(result["REPORT"])["sole_source"] is None  # a real seam between the two
    assert feedback.progress[-1] == 100


def test_orthorectify_many_the_pair(pleiades, tmp_path):
    """Both images as one batch job on one 1 m grid: the orthos `geoortho ortho IMG... --outdir` writes."""
    images = [str(pleiades / "img_01.tif"), str(pleiades / "img_02.tif")]
    feedback = Recorder()
    result = run_alg("orthorectifymany", {"INPUTS": images, "DEM": str(pleiades / "dsm_s2p.tif"), "DEM_VERTICAL": 1,
                                          "CRS": "EPSG:32740", "RESOLUTION": 1.0, "WORKERS": 1,
                                          "OUTPUT": str(tmp_path / "job")}, feedback)
    cli("ortho", *images, "--outdir", tmp_path / "cli", "--dem", pleiades / "dsm_s2p.tif", "--dem-vertical",
        "ellipsoid", "--crs", "EPSG:32740", "--res", "1", "-q")
    ds = assert_one_grid(result["ORTHOS"])
    assert ds[0]["epsg"] == "32740" and ds[0]["geotransform"][1] == 1.0
    for path in result["ORTHOS"]:
        assert_same_raster(path, tmp_path / "cli" / os.path.basename(path))
    assert feedback.progress == [33.33, 66.67, 100.0]  # the two orthos, then their STAC items' task


def test_adjust_the_pair(pleiades, tmp_path):
    images = [str(pleiades / "img_01.tif"), str(pleiades / "img_02.tif")]
    terrain = {"DEM": str(pleiades / "dsm_s2p.tif"), "DEM_VERTICAL": 1}
    result = run_alg("adjust", {"INPUTS": images, **terrain, "OUTPUT": str(tmp_path / "adj")})
    cli("adjust", *images, "--dem", pleiades / "dsm_s2p.tif", "--dem-vertical", "ellipsoid", "-o", tmp_path / "c")
    ours, theirs = read_json(result["REPORT"]), read_json(tmp_path / "c" / "report.json")
    assert ours["tie_points"] == theirs["tie_points"]
    assert result["TIE_RMS_PX"] == theirs["tie_points"]["after"]["rms_px"] < theirs["tie_points"]["before"]["rms_px"]


def test_transform_matches_gdal_published_values(pleiades):
    """SOURCE.md: GDAL's RPC transformer maps img_01 pixel (0, 0) at h = 1295 m to lon 55.648189, lat -21.229634,
    and pixel (512, 512) to lon 55.650684, lat -21.231992."""
    from qgis.core import QgsFeature, QgsGeometry, QgsPoint, QgsVectorLayer
    layer = QgsVectorLayer("Point?field=id:integer", "px", "memory")
    for i, (c, r) in enumerate([(0.0, 0.0), (512.0, 512.0)]):
        f = QgsFeature(layer.fields())
        f.setAttributes([i])
        f.setGeometry(QgsGeometry(QgsPoint(c, -r)))
        layer.dataProvider().addFeature(f)
    out = run_alg("transformpoints", {"INPUT": layer, "IMAGE": str(pleiades / "img_01.tif"), "DIRECTION": 1,
                                      "HEIGHT": 1295.0, "OUTPUT": "memory:"})["OUTPUT"]
    got = [[f["lon"], f["lat"]] for f in out.getFeatures()]
    assert np.allclose(got, [[55.648189, -21.229634], [55.650684, -21.231992]], atol=2e-6)


def test_footprints_hold_the_orthos(pleiades, orthos):
    """On a constant height near the DSM's (its 88.7 % valid cover does not reach the images' borders)."""
    from qgis.core import QgsCoordinateReferenceSystem, QgsCoordinateTransform, QgsPointXY, QgsProject
    result = run_alg("footprints", {"INPUTS": [str(pleiades / "img_01.tif"), str(pleiades / "img_02.tif")],
                                    "HEIGHT": 2320.0, "OUTPUT": "memory:"})
    feats = list(result["OUTPUT"].getFeatures())
    assert len(feats) == 2 and all(f.geometry().area() > 0 for f in feats)
    to_wgs = QgsCoordinateTransform(QgsCoordinateReferenceSystem("EPSG:32740"),
                                    QgsCoordinateReferenceSystem("EPSG:4326"), QgsProject.instance())
    # the centre of each ortho's extent lies in its image's footprint
    for f, (x0, y0, x1, y1) in zip(feats, BOUNDS.values()):
        centre = to_wgs.transform(QgsPointXY((x0 + x1) / 2, (y0 + y1) / 2))
        assert f.geometry().contains(centre)


def test_accuracy_of_the_pair_at_s2p_matches(pleiades, tmp_path):
    """s2p's unit_matches_from_rpc.txt: 125 pixel pairs of img_01 / img_02 that see one ground point, at 5 known
    heights (rows 25 k .. 25 k + 24 at linspace(-20, 2610, 5)[k], SOURCE.md). Through Transform points each image's
    pixel becomes a ground point at that height, and Accuracy grades img_02's against img_01's: the pair's RPCs agree
    to s2p's matching (0.057 px at most, about 3 cm), and the figures are geoortho accuracy's on the CLI's points."""
    from qgis.core import QgsFeature, QgsGeometry, QgsPoint, QgsVectorLayer
    rows = [[float(v) for v in ln.split()] for ln in (pleiades / "unit_matches_from_rpc.txt").read_text().splitlines()]
    heights = np.repeat(np.linspace(-20, 2610, 5), 25)
    grounds, files = {}, {}
    for name, cols in (("img_01", (0, 1)), ("img_02", (2, 3))):
        layer = QgsVectorLayer("Point?field=id:string&field=h:double", name, "memory")
        feats = []
        for k, (row, h) in enumerate(zip(rows, heights)):
            f = QgsFeature(layer.fields())
            f.setAttributes([f"M{k:03d}", float(h)])
            f.setGeometry(QgsGeometry(QgsPoint(row[cols[0]], -row[cols[1]])))
            feats.append(f)
        layer.dataProvider().addFeatures(feats)
        grounds[name] = run_alg("transformpoints", {"INPUT": layer, "IMAGE": str(pleiades / f"{name}.tif"),
                                                    "DIRECTION": 1, "Z_FIELD": "h", "OUTPUT": "memory:"})["OUTPUT"]
        stdin = "".join(f"{r[cols[0]]!r} {r[cols[1]]!r} {h!r}\n" for r, h in zip(rows, heights))
        out = cli("transform", pleiades / f"{name}.tif", input=stdin).stdout.split("\n")
        files[name] = tmp_path / f"{name}.csv"
        files[name].write_text("id,x,y,z\n" + "".join(f"M{k:03d},{ln.replace(' ', ',')}\n"
                                                       for k, ln in enumerate(out) if ln.strip()))
        (tmp_path / f"{name}.prj").write_text('GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,'
                                              '298.257223563]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]'
                                              ',AUTHORITY["EPSG","4326"]]')
    result = run_alg("accuracy", {"CHECKPOINTS": grounds["img_01"], "CHECKPOINTS_ID": "id",
                                  "MEASURED": grounds["img_02"], "MEASURED_ID": "id", "GSD": 0.5,
                                  "REPORT_HTML": str(tmp_path / "r.html"), "REPORT_JSON": str(tmp_path / "r.json")})
    cli("accuracy", "--checkpoints", files["img_01"], "--measured", files["img_02"], "--gsd", "0.5",
        "--report", tmp_path / "c.html", "--json", tmp_path / "c.json", check=False)
    theirs = read_json(tmp_path / "c.json")
    assert result["N"] == theirs["n"] == 125
    for key in ("RMSE_X_M", "RMSE_Y_M", "RMSE_H_M", "RMSE_V_M"):
        assert result[key] == pytest.approx(theirs[key.lower()[:-2]], abs=1e-6), key
    assert result["RMSE_H_M"] < 0.03 and result["RMSE_V_M"] < 1e-6
