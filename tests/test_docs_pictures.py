"""Every picture in docs/ comes from the commands the docs give: docs/make_pictures.py runs them (the ``sh`` block
after each ``<!-- picture: NAME -->`` marker, as written) into a scratch folder, and each picture it draws must have
the committed picture's size and nearly its content (mean absolute difference at 96 columns). Plus: a mosaic whose
inputs share one footprint says that one input supplies every pixel, which, and why.

The pictures marked slow in make_pictures run ``-m slow``; the three that take minutes of a whole Toledo block
(mosaic-toledo.png, batch-toledo.jpg, batch-toledo-gcp.jpg) only with GEOORTHO_HEAVY_PICTURES=1
(``python docs/make_pictures.py --only NAME --outdir DIR --check`` is the same check).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio

from conftest import need

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def make_pictures():
    if "make_pictures" in sys.modules:
        return sys.modules["make_pictures"]
    spec = importlib.util.spec_from_file_location("make_pictures", DOCS / "make_pictures.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["make_pictures"] = mod
    spec.loader.exec_module(mod)
    return mod


MP = make_pictures()
HEAVY = {"mosaic-toledo.png", "batch-toledo.jpg", "batch-toledo-gcp.jpg"}
DRAWN = [n for n, p in MP.PICTURES.items() if p.make is not None]
QUICK = [n for n in DRAWN if not MP.PICTURES[n].slow]
SLOW = [n for n in DRAWN if MP.PICTURES[n].slow]


def geoortho(*args, cwd):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-c", "from geoortho.cli import main; main()", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=cwd)


def _regenerates(name, tmp_path):
    r = MP.make(name, tmp_path / "pictures", tmp_path / "work")
    if "skipped" in r:
        pytest.skip(f"{name}: {r['skipped']}")
    out = Path(r["picture"])
    assert out.is_file() and out.stat().st_size > 5_000
    d = MP.check(name, tmp_path / "pictures")
    assert d["size"] == d["reference_size"], d
    assert d["mean_abs_diff"] <= MP.PICTURES[name].max_diff, (
        f"{name}: the documented commands no longer draw docs/{name} ({d}); if the change is intended, redraw it "
        f"with `python docs/make_pictures.py --only {name}` and update the figures its page quotes")
    return r


def test_every_docs_picture_has_a_generator():
    on_disk = {p.name for p in DOCS.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg")}
    assert on_disk == set(MP.PICTURES), on_disk ^ set(MP.PICTURES)
    shown = set()
    for page in DOCS.glob("*.md"):
        shown |= set(re.findall(r"!\[[^\]]*\]\(([^)]+\.(?:png|jpg))\)", page.read_text(), re.S))
    readme = (ROOT / "README.md").read_text()
    shown |= {Path(p).name for p in re.findall(r"\]\((docs/[^)]+\.(?:png|jpg))\)", readme)}
    assert shown <= set(MP.PICTURES), shown - set(MP.PICTURES)
    for name, pic in MP.PICTURES.items():  # each shown on its page; command-made ones carry their marker
        assert f"({name})" in (DOCS / pic.page).read_text(), (name, pic.page)


def test_the_markers_give_the_commands_the_pictures_come_from():
    cmds = MP.documented_commands(DOCS / "mosaic.md", "mosaic-pleiades.png")
    assert any(c.startswith("geoortho mosaic pl_01.tif pl_02.tif -o pl_mosaic.tif") for c in cmds)
    assert any(c.startswith("geoortho ortho") for c in MP.documented_commands(DOCS / "mosaic.md", "mosaic-toledo.png"))
    footprints = MP.documented_commands(DOCS / "frame.md", "toledo-footprints.png")
    assert footprints[-1].startswith("geoortho frame-footprints")
    assert "geoortho batch job.yaml" in MP.documented_block(DOCS / "batch.md", "batch-toledo.jpg")
    toledo_gcp = MP.documented_block(DOCS / "batch.md", "batch-toledo-gcp.jpg")
    assert "examples/toledo/job.yaml" in toledo_gcp and "geoortho batch toledo-job.yaml" in toledo_gcp
    assert MP.documented_commands(DOCS / "demo.md", "demo-mosaic.jpg")[0].startswith("geoortho demo demo-out")


def test_the_list_names_every_picture_and_an_unknown_one_is_refused():
    r = subprocess.run([sys.executable, str(DOCS / "make_pictures.py"), "--list"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert all(name in r.stdout for name in MP.PICTURES)
    r = subprocess.run([sys.executable, str(DOCS / "make_pictures.py"), "--only", "nope.png"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "unknown picture nope.png" in r.stderr


def test_the_comparison_tells_a_different_picture(tmp_path, data_dir):
    """The footprints drawn at another height, or without one of the 48 frames, are not docs/toledo-footprints.png."""
    images = sorted(need(data_dir / "toledo-dji" / "images").glob("*.JPG"))
    for name, args in (("h30.png", [*images, "--height", "30"]), ("n47.png", [*images[1:], "--height", "2.4"])):
        r = geoortho("frame-footprints", *args, "-o", name, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        from picturegen.common import difference

        d = difference(tmp_path / name, DOCS / "toledo-footprints.png")
        limit = MP.PICTURES["toledo-footprints.png"].max_diff
        assert d["size"] == d["reference_size"] and d["mean_abs_diff"] > 2 * limit, (name, d)


@pytest.mark.parametrize("name", QUICK)
def test_the_documented_commands_draw_the_picture(name, tmp_path):
    _regenerates(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_the_documented_commands_draw_the_slow_picture(name, tmp_path):
    if name in HEAVY and os.environ.get("GEOORTHO_HEAVY_PICTURES") != "1":
        pytest.skip(f"{name} takes minutes: GEOORTHO_HEAVY_PICTURES=1, or python docs/make_pictures.py --only {name} "
                    "--outdir DIR --check")
    r = _regenerates(name, tmp_path)
    if name == "mosaic-pleiades.png":  # both orthos supply pixels, with a seam the blending hides
        assert r["sole_source"] is None and r["sources"] == [0, 1]
        assert r["seam_visibility"] < 0.5 * r["seam_visibility_cut"]
        assert r["seam_mismatch_m"]["points"] > 0


def test_a_mosaic_of_one_footprint_says_which_input_supplies_every_pixel(tmp_path, data_dir):
    d = data_dir / "pleiades-reunion-pair"
    for i in ("01", "02"):
        r = geoortho("ortho", need(d / f"img_{i}.tif"), "-o", f"o{i}.tif", "--height", "2320", "--res", "4", "-q",
                     "--bounds", "359746", "7651553.5", "360106.5", "7651923", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    r = geoortho("mosaic", "o01.tif", "o02.tif", "-o", "m.tif", "--no-quality", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "supplies every pixel" in ln]
    assert len(lines) == 1 and lines[0].startswith("geoortho: warning: mosaic: o01.tif supplies every pixel")
    s = json.loads(r.stdout)["sole_source"]
    assert s["index"] == 0 and s["preferred"] == "tied" and s["covered"] == {"o02.tif": 1.0}
    assert "--model" in s["why"]
    # with the sensor models, the more nadir image (img_02, 8.3 vs 8.8 degrees off nadir) wins, for that reason
    r = geoortho("mosaic", "o01.tif", "o02.tif", "-o", "n.tif", "--no-quality", "--model", d / "img_01.tif",
                 "--model", d / "img_02.tif", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)["sole_source"]
    assert s["index"] == 1 and s["preferred"] == "strictly" and "more nadir" in s["why"]
    with rasterio.open(tmp_path / "n.index.tif") as ds:
        labels = ds.read(1)[ds.dataset_mask() > 0]
    assert np.unique(labels).tolist() == [1]
