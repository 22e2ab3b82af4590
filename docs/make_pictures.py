"""Regenerate every picture in docs/ from the commands the docs give, as they are written there.

A picture whose page gives the commands that make it has a ``<!-- picture: NAME -->`` marker in that page, followed by
a fenced ``sh`` block: this script runs that block as written (one ``bash -euo pipefail`` script, in a scratch folder,
with ``GEOORTHO_TEST_DATA`` set and the project's ``.venv/bin`` first on ``PATH``), then draws the picture from the
files the commands wrote (the per-picture code is in ``docs/picturegen/``). So the docs' commands and the pictures
cannot drift apart. Pictures the docs say were made through the Python API are made here through the same calls.
Pictures that need the shared data (``../shared/data`` or ``$GEOORTHO_TEST_DATA``) or a tool (gdal-bin, chromium)
are skipped, with the reason, when it is absent. tests/test_docs_pictures.py runs this script into a scratch folder
and compares every picture with the committed one (``--check`` does the same here).

Run::

    .venv/bin/python docs/make_pictures.py --list                     # the pictures, their pages, cost, needs
    .venv/bin/python docs/make_pictures.py                            # redraw every picture into docs/
    .venv/bin/python docs/make_pictures.py --only mosaic-toledo.png   # one picture (repeatable)
    .venv/bin/python docs/make_pictures.py --outdir /tmp/p --check    # draw elsewhere, compare with docs/

The QGIS pictures (qgis-toolbox.png, qgis-dialog.png, qgis-dialog-log.png, qgis-mosaic.jpg) are drawn inside QGIS
by qgis/make_pictures.py (``scripts/test-qgis`` environment); ``--list`` shows them, this script does not draw them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
for p in (str(ROOT), str(DOCS)):
    if p not in sys.path:
        sys.path.insert(0, p)


def data_dir() -> Path:
    return Path(os.environ.get("GEOORTHO_TEST_DATA", ROOT.parent / "shared" / "data")).resolve()


@dataclass(frozen=True)
class Picture:
    """One docs picture: the page that shows it, the function drawing it into ``out`` from a scratch ``work``
    folder, what it needs, and whether it is slow (minutes: ``--only`` it, tests mark it slow)."""

    name: str
    page: str
    make: Callable[[Path, Path], dict] | None
    data: tuple[str, ...] = ()
    tools: tuple[str, ...] = ()
    slow: bool = False
    note: str = ""
    max_diff: float = 2.0  # mean absolute difference (0-255) from the committed picture, at 96 columns

    def missing(self) -> str | None:
        """Why this picture cannot be drawn here, or None."""
        if self.make is None:
            return self.note
        for d in self.data:
            if not (data_dir() / d).exists():
                return f"shared data {data_dir() / d} not found (set GEOORTHO_TEST_DATA)"
        for t in self.tools:
            if shutil.which(t) is None:
                return f"{t} not installed ({TOOL_PACKAGES.get(t, t)})"
        return None


TOOL_PACKAGES = {"gdal_fillnodata.py": "Debian gdal-bin", "chromium": "Debian chromium"}


def documented_block(page: Path, picture: str) -> str:
    """The text of the ``sh`` block after ``<!-- picture: {picture} -->`` in ``page``."""
    text = Path(page).read_text()
    m = re.search(rf"<!-- picture: {re.escape(picture)} -->\s*```sh\n(.*?)```", text, re.S)
    if m is None:
        raise SystemExit(f"{page}: no '<!-- picture: {picture} -->' marker followed by a ```sh block")
    return m.group(1)


def documented_commands(page: Path, picture: str) -> list[str]:
    """The command lines of that block (continuations joined, comments dropped)."""
    lines = documented_block(page, picture).replace("\\\n", " ").splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith("#")]


def command_env() -> dict:
    return dict(os.environ, GEOORTHO_TEST_DATA=str(data_dir()), GEOORTHO_SOURCE=str(ROOT), PYTHONWARNINGS="ignore",
                PATH=f"{ROOT / '.venv' / 'bin'}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}"
                     f"{os.environ.get('PATH', '')}")


def run_documented(page: str, picture: str, work: Path) -> None:
    """Run the page's block for ``picture`` in ``work``, as written; SystemExit with its error when it fails."""
    block = documented_block(DOCS / page, picture)
    work.mkdir(parents=True, exist_ok=True)
    print(f"[{picture}] running the commands of docs/{page} in {work}:\n" +
          "".join(f"  $ {ln}\n" for ln in block.strip().splitlines()), end="", flush=True)
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=work, env=command_env(),
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    (work / "commands.stdout").write_text(r.stdout)
    (work / "commands.stderr").write_text(r.stderr)
    if r.returncode != 0:
        raise SystemExit(f"[{picture}] the commands of docs/{page} failed ({r.returncode}):\n"
                         f"{r.stderr.strip()[-3000:]}")


def _registry() -> list[Picture]:
    from picturegen import accuracy, batch, bundle, demo, frame, mosaic, occlusion

    qgis = "drawn inside QGIS by qgis/make_pictures.py (the qgis engineer's; scripts/test-qgis environment)"
    return [
        Picture("mosaic-synthetic.png", "mosaic.md", mosaic.synthetic, note="the synthetic block, Python API"),
        Picture("mosaic-pleiades.png", "mosaic.md", mosaic.pleiades, data=("pleiades-reunion-pair",),
                tools=("gdal_fillnodata.py",), note="2 orthos on the s2p DSM, 2 mosaics"),
        Picture("mosaic-toledo.png", "mosaic.md", mosaic.toledo, data=("toledo-dji/images",), slow=True,
                note="47 orthos and their mosaic (several minutes)"),
        Picture("toledo-footprints.png", "frame.md", frame.footprints, data=("toledo-dji/images",),
                note="geoortho frame-footprints from EXIF"),
        Picture("bundle-toledo-orthos.png", "bundle.md", bundle.orthos, data=("toledo-dji/images",),
                note="tie points and adjustment of 4 Toledo images, orthos before/after"),
        Picture("batch-toledo.jpg", "batch.md", batch.toledo, data=("toledo-dji/images",), slow=True,
                note="geoortho batch of the 47 Toledo images (about 10 minutes)"),
        Picture("batch-toledo-gcp.jpg", "batch.md", batch.toledo_gcp,
                data=("toledo-dji/images", "toledo-dji/source_gcp"), slow=True, note="examples/toledo/job.yaml: the 47 Toledo images with the gcp_list (about 25 minutes)"),
        Picture("demo-mosaic.jpg", "demo.md", demo.mosaic, slow=True, note="geoortho demo (about a minute)"),
        Picture("accuracy-report.png", "accuracy.md", accuracy.report, tools=("chromium",),
                note="accuracy.assess + write_report, screenshot by headless Chromium"),
        Picture("occlusion-synthetic.png", "ortho.md", occlusion.synthetic, note="one synthetic frame, Python API"),
        Picture("occlusion-pleiades.png", "ortho.md", occlusion.pleiades, data=("pleiades-reunion-pair",),
                note="2 orthos with --occlusion mask --quality on the s2p DSM"),
        Picture("true-mosaic-synthetic.jpg", "ortho.md", occlusion.true_mosaic, slow=True,
                note="benchmarks/true_mosaic.py's mosaics (about a minute)"),
        Picture("qgis-toolbox.png", "qgis.md", None, note=qgis),
        Picture("qgis-dialog.png", "qgis.md", None, note=qgis),
        Picture("qgis-dialog-log.png", "qgis.md", None, note=qgis),
        Picture("qgis-mosaic.jpg", "qgis.md", None, note=qgis),
    ]


PICTURES = {p.name: p for p in _registry()}


def make(name: str, outdir: Path, work: Path | None = None) -> dict:
    """Draw picture ``name`` into ``outdir``; its figures (what the page quotes) and how long it took.
    ``{"skipped": reason}`` when it cannot be drawn here."""
    pic = PICTURES[name]
    why = pic.missing()
    if why:
        return {"skipped": why}
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="geoortho-picture-") as tmp:
        w = Path(work) / Path(name).stem if work else Path(tmp)
        w.mkdir(parents=True, exist_ok=True)
        figures = pic.make(w, Path(outdir) / name) or {}
    return {"picture": str(Path(outdir) / name), "seconds": round(time.perf_counter() - t, 1), **figures}


def check(name: str, outdir: Path) -> dict:
    """The picture drawn into ``outdir`` against the committed one in docs/ (see picturegen.common.difference)."""
    from picturegen.common import difference

    d = difference(Path(outdir) / name, DOCS / name)
    d["ok"] = d["size"] == d["reference_size"] and d["mean_abs_diff"] <= PICTURES[name].max_diff
    d["max_diff"] = PICTURES[name].max_diff
    return d


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("Run::")[1])
    ap.add_argument("--list", action="store_true", help="list the pictures and exit")
    ap.add_argument("--only", action="append", metavar="NAME", help="draw only this picture (repeatable)")
    ap.add_argument("--outdir", "--out", type=Path, default=DOCS, help="where the pictures go (default: docs/)")
    ap.add_argument("--work", type=Path, default=None, help="keep the commands' files here (a folder per picture)")
    ap.add_argument("--check", action="store_true", help="compare each picture with docs/NAME; exit 1 if one differs")
    ap.add_argument("--skip-slow", action="store_true", help="leave out the pictures marked slow")
    args = ap.parse_args(argv)
    if args.list:
        for p in PICTURES.values():
            why = p.missing()
            state = ("slow" if p.slow else "quick") if p.make else "not drawn here"
            print(f"{p.name:26s} docs/{p.page:12s} {state:15s} {p.note}"
                  + (f" [cannot be drawn here: {why}]" if why and p.make else ""))
        return {}
    names = args.only or [n for n, p in PICTURES.items() if p.make is not None and not (args.skip_slow and p.slow)]
    if args.check and args.outdir.resolve() == DOCS:
        ap.error("--check compares with docs/: give --outdir another folder")
    unknown = [n for n in names if n not in PICTURES]
    if unknown:
        ap.error(f"unknown picture {', '.join(unknown)} (see --list)")
    results, bad = {}, []
    for name in names:
        r = make(name, args.outdir, args.work)
        if "skipped" not in r and args.check:
            r["check"] = check(name, args.outdir)
            bad += [] if r["check"]["ok"] else [name]
        results[name] = r
        print(f"{name}: {json.dumps(r, default=str)}", flush=True)
    if bad:
        print(f"differ from docs/: {', '.join(bad)}", file=sys.stderr)
        raise SystemExit(1)
    return results


if __name__ == "__main__":
    main()
