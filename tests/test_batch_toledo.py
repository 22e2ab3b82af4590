"""examples/toledo/job.yaml: it validates, and its control / check-point split is the one docs/batch.md's Toledo
section gives (its table between the ``toledo-split`` markers: each point's role and its marks in the job's images).
The job itself (25 minutes here) is run by ``docs/make_pictures.py --only batch-toledo-gcp.jpg``."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import need

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]


def _documented_split() -> dict:
    text = (ROOT / "docs" / "batch.md").read_text()
    m = re.search(r"<!-- toledo-split -->(.*?)<!-- /toledo-split -->", text, re.S)
    assert m, "docs/batch.md: no toledo-split table"
    rows = {}
    for line in m.group(1).splitlines():
        cells = [c.strip(" `") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0] and not set(cells[0]) <= set("-") and cells[0] != "point":
            rows[cells[0]] = (cells[1], int(cells[2]))
    return rows


def test_the_toledo_job_validates_and_splits_its_points_as_the_docs_say(data_dir, monkeypatch, tmp_path):
    from geoortho.batch import load_job
    from geoortho.batch.control import block_control
    from geoortho.bundle.control import read_control
    from geoortho.dem import ConstantHeight

    folder = need(data_dir / "toledo-dji")
    need(folder / "source_gcp" / "gcp_list.txt")
    monkeypatch.setenv("GEOORTHO_TEST_DATA", str(data_dir))
    job = load_job(ROOT / "examples" / "toledo" / "job.yaml")
    names = {os.path.splitext(os.path.basename(p))[0] for p in job.images}
    assert len(names) == 47 and all(n.startswith("DJI_") for n in names)
    s = job.settings
    assert s["adjust"]["enabled"] and s["accuracy"]["horizontal_only"] and s["accuracy"]["mark_tolerance_m"] == 10
    ctl = block_control(s["control"], str(tmp_path), ConstantHeight(2.4),
                        horizontal_checks=s["accuracy"]["horizontal_only"])
    assert ctl["gcp_sigma_m"] == (1.0, 1.0, math.inf) and ctl["gcp_pixel_scale"] == 0.5
    pts = read_control(ctl["derived"])
    in_job = np.array([os.path.splitext(i)[0] in names for i in pts.obs_image])
    split = {pid[:4] if pid.startswith("HV") else pid: (kind, int(np.sum(in_job & (pts.obs_point == k))))
             for k, (pid, kind) in enumerate(zip(pts.ids, pts.kind))}
    documented = _documented_split()
    # HV02 has no name in the file: it is named by its coordinates (docs: "HV02")
    split["HV02"] = split.pop("274915.887_4603307.715_400.000")
    assert split == {k: ({"check point": "check", "GCP": "gcp"}[v[0]], v[1]) for k, v in documented.items()}
    # the heights are placeholders (400 m): every point starts on the terrain, its marks at the images' scale
    assert (pts.h == 2.4).all()
    scaled = [ln.split() for ln in (folder / "gcp_list_epsg32617_scaled.txt").read_text().splitlines()
              if ln.strip() and not ln.startswith("#")]
    assert np.allclose(sorted(map(tuple, pts.obs_xy)), sorted((float(r[5]), float(r[6])) for r in scaled), atol=1e-3)
