"""Block benchmark: ``geoortho adjust`` (tie points + bundle adjustment, end to end) against COLMAP (pycolmap: SIFT
extraction, exhaustive or spatial matching, incremental mapping), same images, same run.

    .venv/bin/python benchmarks/block.py --all                         # issue 14's figures, one run (see docs/adjust.md)
    .venv/bin/python benchmarks/block.py --smoke                       # 6 Toledo images, 12- and 24-image blocks
    .venv/bin/python benchmarks/block.py --toledo --colmap spatial     # the Toledo DJI block (47 images)
    .venv/bin/python benchmarks/block.py --synthetic 50,100,200,400    # synthetic blocks (flat), both tools, exponents
    .venv/bin/python benchmarks/block.py --synthetic 400 --synthetic-colmap spatial --colmap-first
    .venv/bin/python benchmarks/block.py --solver-scaling 100,200,400,800,1600   # the solver alone, sparse vs dense

Every tool runs as a child process: wall time, CPU time (user + system) and peak memory as the child's own maximum
resident set (``os.wait4``); on a shared machine the CPU time is the steadier figure. geoortho runs twice into the
same output folder: the second run reads its features from the cache (``OUTDIR/.cache/features``; on Toledo only
unless ``--rerun all``). The synthetic blocks (``benchmarks/block_scenes.py``) are :func:`geoortho.synthetic.drone_block`
cameras over a flat textured ground (``--scene flat``, the default: one remap per image) or the rendered scene with
relief and buildings (``--scene rendered``: slow to make, no check-point truth file). Figures: wall time, peak RSS,
final reprojection RMS (geoortho: tie points after the adjustment; COLMAP: every observation of its largest model),
images registered, and on the synthetic blocks the check-point RMSE, horizontal and vertical, against the truth,
computed one way for both tools (``benchmarks/checkpoints.py``): the rays of the check points' true image
observations through each tool's cameras (geoortho: its adjusted models, georeferenced; COLMAP: its largest model,
aligned to the block's ENU frame by the Umeyama similarity of its camera centres onto the GPS priors, and in the
JSON also by its triangulated GCPs), intersected in least squares, never fitted. The time exponent is the
least-squares slope of log(time) on log(images) over the synthetic sizes each tool ran.

COLMAP is not a geoortho dependency: install it in its own environment
(``python -m venv /tmp/colmap-venv && /tmp/colmap-venv/bin/pip install pycolmap``, or ``pip install
'geoortho[bench]'``) and point ``--colmap-python`` at it; ``benchmarks/block_colmap.py`` runs there and imports
nothing from geoortho. Its spatial matcher needs GPS priors: the Toledo JPEGs carry them in EXIF; on the synthetic
blocks the benchmark writes the starting camera centres (the ones geoortho gets as GPS with ``--gps-sigma 1,1,1``) to
COLMAP's database as Cartesian pose priors. On the synthetic blocks COLMAP runs ``--synthetic-colmap`` (default
spatial and exhaustive), spatial up to ``--colmap-max-images`` (400) and exhaustive up to
``--colmap-exhaustive-max-images`` (100: n (n - 1) / 2 pairs, 79800 at 400 images). Both tools extract at most
``--max-features`` SIFT features per image on Toledo (default 4000, geoortho's default) and
``--synthetic-max-features`` on the synthetic blocks (default 1000; COLMAP's extraction log reports more,
2145 on a 400 x 300 frame of the 400-image block: its keypoints may carry several orientations).

The machine is shared: the load average is printed with the figures (``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))   # block_scenes.py, checkpoints.py
TOLEDO_H = 3.4          # ground height in the DJI altitude datum (tests/test_bundle_toledo.py)

from block_scenes import (colmap_check, colmap_inputs, flat_block, geoortho_check,  # noqa: E402
                          synthetic_block, toledo)


# -- child processes ------------------------------------------------------------------------------------------------

def run_child(cmd, *, log_path=None, env=None) -> dict:
    """Run ``cmd``; wall time (s), the child's peak RSS (MB), return code and its standard output."""
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=out, env=env, text=True)
    stdout = p.stdout.read()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    if log_path:
        out.close()
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_mb": usage.ru_maxrss / 1024.0,
            "returncode": p.returncode, "stdout": stdout}


def geoortho_exe() -> list:
    exe = Path(sys.executable).with_name("geoortho")
    return [str(exe)] if exe.exists() else [sys.executable, "-c", "from geoortho.cli import script_main; "
                                                                  "script_main()"]


def overwrite_flag() -> list:
    """``--overwrite`` where ``geoortho adjust`` has it (a rerun writes into the same folder)."""
    h = subprocess.run(geoortho_exe() + ["adjust", "--help"], capture_output=True, text=True).stdout
    return ["--overwrite"] if "--overwrite" in h else []


def run_geoortho(images, outdir: Path, extra, *, log_dir: Path, tag: str, rerun: bool = True, after=None) -> list:
    """One run into a fresh ``outdir`` and, with ``rerun``, a second one into it (features from the cache);
    ``after(outdir)``: more figures of each run (a dict), read from its outputs."""
    shutil.rmtree(outdir, ignore_errors=True)
    runs = []
    for k in (1, 2) if rerun else (1,):
        r = run_child(geoortho_exe() + ["adjust", *map(str, images), "-o", str(outdir), *extra,
                                        *(overwrite_flag() if k == 2 else [])],
                      log_path=log_dir / f"{tag}-geoortho-{k}.log")
        if r["returncode"] != 0:
            raise SystemExit(f"geoortho failed ({tag}, run {k}): see {log_dir / f'{tag}-geoortho-{k}.log'}")
        rep = json.loads((outdir / "report.json").read_text())
        ck = rep["check_points"]["after"]
        tm = rep.get("timing", {})
        tie = tm.get("tie_points", {})
        runs.append({"tool": "geoortho" + (" (rerun, cached)" if k == 2 else ""), "wall_s": r["wall_s"],
                     "cpu_s": r["cpu_s"], "peak_rss_mb": r["peak_rss_mb"], "rms_px": rep["tie_points"]["after"]["rms_px"],
                     "registered": rep["images_count"], "observations": rep["tie_points"]["observations"],
                     "pairs": len(rep.get("tie_point_pairs", [])),
                     "report_check_3d_m": ck.get("rmse_3d_m") if ck.get("n") else None,
                     **({"extract_s": tie.get("features_s"),
                         "match_s": sum(tie.get(k, 0.0) for k in ("pairs_s", "matching_s", "tracks_s", "refining_s")),
                         "map_s": tm.get("adjustment_s")} if tie else {}),
                     **(after(outdir) if after else {})})
    return runs


def run_colmap(python, image_dir: Path, names, matcher: str, work: Path, *, max_features: int, log_dir: Path,
               tag: str, inputs=None):
    """COLMAP (``benchmarks/block_colmap.py`` in the pycolmap environment) on ``names``; ``inputs``: extra files for
    its OUT folder (``priors.csv``, ``observations.csv``: text)."""
    out = work / f"colmap-{matcher}"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    (out / "names.txt").write_text("\n".join(names) + "\n")
    for fname, text in (inputs or {}).items():
        (out / fname).write_text(text)
    r = run_child([python, str(Path(__file__).with_name("block_colmap.py")), str(image_dir), str(out), matcher,
                   str(max_features)], log_path=log_dir / f"{tag}-colmap-{matcher}.log")
    if r["returncode"] != 0:
        return {"tool": f"COLMAP {matcher}", "error": f"failed: see {log_dir / f'{tag}-colmap-{matcher}.log'}"}
    d = json.loads(r["stdout"].strip().splitlines()[-1])
    return {"tool": f"COLMAP {matcher}", "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "peak_rss_mb": r["peak_rss_mb"],
            "out": str(out), **d}


# -- the solver alone on strip layouts (no images) ----------------------------------------------------------------

def strip_problem(n_cameras: int, seed: int = 0):
    """BAL cameras in strips of 20, 40 m above 8 x 12 m spacing, looking down; ground points seen within 15 m of a
    camera's nadir (about 14 cameras a point); poses perturbed, a prior on every pose (the gauge); intrinsics fixed."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from geoortho.adjust import Prior, Problem
    from geoortho.adjust.bal import BALCameraModel

    rng = np.random.default_rng(seed)
    k = np.arange(n_cameras)
    centres = np.column_stack([(k % 20) * 8.0, (k // 20) * 12.0, np.full(n_cameras, 40.0)])
    cams = np.zeros((n_cameras, 9))
    cams[:, 3:6] = -centres
    cams[:, 6] = 500.0
    lo, hi = centres[:, :2].min(axis=0) - 10.0, centres[:, :2].max(axis=0) + 10.0
    npts = int(40 * n_cameras)
    pts = np.column_stack([rng.uniform(lo[0], hi[0], npts), rng.uniform(lo[1], hi[1], npts), rng.uniform(-2, 2, npts)])
    from scipy.spatial import cKDTree

    near = cKDTree(centres[:, :2]).query_ball_point(pts[:, :2], 15.0)
    pi = np.concatenate([np.full(len(v), i) for i, v in enumerate(near)]).astype(np.intp)
    ci = np.concatenate([np.asarray(v, np.intp) for v in near])
    seen = np.bincount(pi, minlength=npts)
    keep = seen[pi] >= 2
    pi, ci = pi[keep], ci[keep]
    model = BALCameraModel()
    obs = model.project(cams, pts, ci, pi) + rng.normal(0, 0.5, (ci.size, 2))
    start = cams.copy()
    start[:, :3] += rng.normal(0, 0.002, (n_cameras, 3))
    start[:, 3:6] += rng.normal(0, 0.2, (n_cameras, 3))
    fixed = np.zeros((n_cameras, 9), bool)
    fixed[:, 6:] = True
    sigma = np.r_[[0.01] * 3, [0.5] * 3, [np.inf] * 3] * np.ones((n_cameras, 9))
    return Problem(cameras=start, points=pts + rng.normal(0, 0.1, pts.shape), cam_idx=ci, pt_idx=pi, observed=obs,
                   model=model, fixed_camera_params=fixed, camera_prior=Prior(mean=start.copy(), sigma=sigma))


def solver_worker(n_cameras, method):
    sys.path.insert(0, str(ROOT))
    from geoortho.adjust import SolverOptions, solve

    problem = strip_problem(int(n_cameras))
    t = time.perf_counter()
    res = solve(problem, SolverOptions(max_iterations=5, function_tolerance=0.0, linear_solver=method))
    wall = time.perf_counter() - t
    print(json.dumps({"cameras": problem.n_cameras, "points": problem.n_points,
                      "observations": problem.n_observations, "iterations": res.iterations,
                      "s_per_iteration": wall / max(res.iterations, 1), "final_cost": res.final_cost}))


def solver_scaling(sizes, methods, log_dir: Path):
    rows = []
    for method in methods:
        for n in sizes:
            if method == "dense" and n > 400:
                continue
            r = run_child([sys.executable, __file__, "--worker", "solver", str(n), method],
                          log_path=log_dir / f"solver-{method}-{n}.log")
            d = json.loads(r["stdout"].strip().splitlines()[-1])
            rows.append({"method": method, **d, "peak_rss_mb": r["peak_rss_mb"]})
            print(f"  solver {method:6s} {d['cameras']:5d} cameras, {d['observations']:8d} observations: "
                  f"{d['s_per_iteration']:.3f} s / iteration, {r['peak_rss_mb']:.0f} MB", flush=True)
        sel = [r for r in rows if r["method"] == method]
        if len(sel) >= 2:
            print(f"  solver {method}: time exponent {exponent([r['cameras'] for r in sel], [r['s_per_iteration'] for r in sel]):.2f}, "
                  f"memory exponent {exponent([r['cameras'] for r in sel], [r['peak_rss_mb'] for r in sel]):.2f}",
                  flush=True)
    return rows


# -- report ---------------------------------------------------------------------------------------------------------

def median_rows(rows_by_repeat):
    """Medians over the repeats of each tool's figures."""
    out = []
    for group in zip(*rows_by_repeat):
        row = dict(group[0])
        for k in ("wall_s", "cpu_s", "peak_rss_mb", "extract_s", "match_s", "map_s"):
            vals = [g[k] for g in group if g.get(k) is not None]
            if vals:
                row[k] = statistics.median(vals)
        out.append(row)
    return out


#: The table's columns: (title, width, row -> text). Stages: geoortho's features / matching (pairs, guided
#: matching, tracks, NCC refinement) / adjustment; COLMAP's feature extraction / matching / incremental mapping.
def _num(key, nd=1):
    return lambda r, peer: "" if r.get(key) is None else f"{r[key]:.{nd}f}"


def _ratio(key):
    return lambda r, peer: "" if not peer or r.get(key) is None or not peer.get(key) else f"{r[key] / peer[key]:.2f}"


COLUMNS = (("tool", 28, lambda r, peer: r["tool"]), ("features s", 10, _num("extract_s")),
           ("matching s", 10, _num("match_s")), ("adjust/map s", 12, _num("map_s")), ("wall s", 7, _num("wall_s")),
           ("CPU s", 7, _num("cpu_s")), ("wall/peer", 9, _ratio("wall_s")), ("CPU/peer", 8, _ratio("cpu_s")),
           ("peak MB", 7, _num("peak_rss_mb", 0)), ("RMS px", 6, _num("rms_px", 3)),
           ("pairs", 6, lambda r, peer: str(r.get("pairs", ""))),
           ("images", 6, lambda r, peer: str(r.get("registered", ""))), ("check H m", 9, _num("check_h_m", 3)),
           ("check V m", 9, _num("check_v_m", 3)))


def table(rows) -> list:
    """The figures of one scene as lines of a fixed-width table; the ratios are to the peer (the first COLMAP row,
    else the first row)."""
    peer = next((r for r in rows if r["tool"].startswith("COLMAP") and "error" not in r), None) or rows[0]
    lines = ["  " + " ".join(f"{t:>{w}}" if i else f"{t:<{w}}" for i, (t, w, _) in enumerate(COLUMNS))]
    for r in rows:
        if "error" in r:
            lines.append(f"  {r['tool']:<28} {r['error']}")
            continue
        lines.append("  " + " ".join(f"{f(r, peer):>{w}}" if i else f"{f(r, peer):<{w}}"
                                     for i, (_, w, f) in enumerate(COLUMNS)))
    return lines


def alignment_lines(rows) -> list:
    """COLMAP's check points by either alignment: the GPS priors (the table's) and its triangulated GCPs."""
    return [f"  {r['tool']}: aligned by the GPS priors (the table; its camera centres {r['align_gps_rms_m']:.3f} m RMS "
            f"from them), or by its {r['align_gcps']} triangulated GCPs: check H {r['check_gcp_h_m']:.3f} m, "
            f"V {r['check_gcp_v_m']:.3f} m" for r in rows if r.get("check_gcp_n")]


def scaling_table(sizes, scenes, rerun=False) -> list:
    """The synthetic blocks, one section per tool (geoortho's first run, each COLMAP matcher): one line per size,
    then the fitted exponents (least-squares slope of log(figure) on log(images)) of the wall time, the CPU time,
    each stage and the peak memory, over the sizes the tool ran."""
    lines = ["synthetic blocks: time and memory against the number of images"]
    tools = ["geoortho"] + (["geoortho (rerun, cached)"] if rerun else []) + sorted(
        {r["tool"] for rows in scenes for r in rows if r["tool"].startswith("COLMAP")})
    for tool in tools:
        got = [(n, r) for n, rows in zip(sizes, scenes) for r in rows if r["tool"] == tool and "error" not in r]
        if not got:
            continue
        lines += [f"  {tool}", f"  {'images':>6} {'features s':>10} {'matching s':>10} {'adjust s':>8} {'wall s':>7} "
                  f"{'CPU s':>7} {'peak MB':>7} {'RMS px':>6} {'check H m':>9} {'check V m':>9}"]
        for n, r in got:
            lines.append(f"  {n:>6} {_num('extract_s')(r, None):>10} {_num('match_s')(r, None):>10} "
                         f"{_num('map_s')(r, None):>8} {r['wall_s']:>7.1f} {r['cpu_s']:>7.1f} {r['peak_rss_mb']:>7.0f} "
                         f"{_num('rms_px', 3)(r, None):>6} {_num('check_h_m', 3)(r, None):>9} "
                         f"{_num('check_v_m', 3)(r, None):>9}")
        if len(got) < 2:
            continue
        ns = [n for n, _ in got]
        fits = [(name, [r.get(key) for _, r in got]) for name, key in
                (("wall", "wall_s"), ("CPU", "cpu_s"), ("features", "extract_s"), ("matching", "match_s"),
                 ("adjustment/mapping", "map_s"), ("peak RSS", "peak_rss_mb"))]
        lines.append(f"  exponents over {', '.join(map(str, ns))} images: " + ", ".join(
            f"{name} {exponent(ns, v):.2f}" for name, v in fits if all(x for x in v)))
    return lines


def exponent(sizes, times) -> float:
    import numpy as np

    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def measure(name, images, extra, args, work, log_dir, *, colmap_matchers, max_features, image_dir=None, rerun=True,
            folder=None):
    """Every tool on one scene, ``args.repeat`` times; medians. ``folder``: a synthetic block's (its truth.json):
    COLMAP gets its GPS priors, and both tools' check points are intersected from their cameras."""
    per_repeat = []
    for _ in range(args.repeat):
        ours = lambda: run_geoortho(images, work / f"{name}-geoortho", extra, log_dir=log_dir, tag=name,  # noqa: E731
                                    rerun=rerun, after=geoortho_check(images, folder) if folder else None)
        rows = [] if args.colmap_first else ours()
        peers = []
        for matcher in colmap_matchers:
            r = run_colmap(args.colmap_python, image_dir or images[0].parent, [p.name for p in images], matcher,
                           work / name, max_features=max_features, log_dir=log_dir, tag=name,
                           inputs=colmap_inputs(folder) if folder else None)
            peers.append(colmap_check(r, folder) if folder else r)
            print(f"{name}: {r['tool']} done ({r.get('wall_s', 0):.0f} s)", flush=True)
        per_repeat.append((ours() if args.colmap_first else rows) + peers)
    rows = median_rows(per_repeat)
    load = os.getloadavg()
    print(f"{name}: {len(images)} images (load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}, "
          f"{len(os.sched_getaffinity(0))} cores)", flush=True)
    print("\n".join(table(rows) + alignment_lines(rows)), flush=True)
    return rows


def print_tables(paths) -> None:
    """The tables of ``--json`` files of earlier runs, and the synthetic sizes' scaling over all of them."""
    scenes = {}
    for path in paths:
        d = json.loads(Path(path).read_text())
        load = d.pop("load", None)
        for name, rows in d.items():
            if name != "solver":
                scenes[name] = rows
                print(f"{name} ({path}; load average at its end {' '.join(f'{v:.1f}' for v in load or [])})")
                print("\n".join(table(rows) + alignment_lines(rows)))
    sizes = sorted(int(k.split("-")[1]) for k in scenes if k.startswith("synthetic-"))
    if len(sizes) >= 2:
        print("\n".join(scaling_table(sizes, [scenes[f"synthetic-{n}"] for n in sizes])))


def _colmap_python() -> str:
    import importlib.util

    return sys.executable if importlib.util.find_spec("pycolmap") else "/tmp/colmap-venv/bin/python"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--toledo", action="store_true", help="the Toledo DJI block (47 images)")
    ap.add_argument("--synthetic", default="", help="comma list of synthetic block sizes, e.g. 50,100,200,400")
    ap.add_argument("--scene", choices=("flat", "rendered"), default="flat",
                    help="synthetic blocks: flat textured ground (one remap per image) or the rendered scene "
                         "with relief and buildings (geoortho.synthetic.make_scene; slow to make)")
    ap.add_argument("--colmap", default="spatial", help="COLMAP matchers on Toledo: spatial, exhaustive, or none")
    ap.add_argument("--synthetic-colmap", default="spatial,exhaustive",
                    help="COLMAP matchers on the synthetic blocks (spatial: from the blocks' GPS priors), or none")
    ap.add_argument("--colmap-max-images", type=int, default=400,
                    help="COLMAP spatial on the synthetic blocks up to this size")
    ap.add_argument("--colmap-exhaustive-max-images", type=int, default=100,
                    help="COLMAP exhaustive on the synthetic blocks up to this size (n (n - 1) / 2 pairs: 79800 at "
                         "400 images)")
    ap.add_argument("--colmap-python", default=os.environ.get("COLMAP_PYTHON") or _colmap_python(),
                    help="a Python with pycolmap (default: this one if it has it, else /tmp/colmap-venv)")
    ap.add_argument("--max-features", type=int, default=4000,
                    help="SIFT features per image on Toledo, for geoortho and COLMAP alike")
    ap.add_argument("--synthetic-max-features", type=int, default=1000,
                    help="the same on the synthetic blocks (400 x 300 px)")
    ap.add_argument("--all", action="store_true",
                    help="everything issue 14 asks for in one run: --toledo --colmap spatial --synthetic "
                         "50,100,200,400 (COLMAP exhaustive on the synthetic blocks up to --colmap-max-images)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--colmap-first", action="store_true",
                    help="on each scene run COLMAP before geoortho (a long run's slowest part first)")
    ap.add_argument("--solver-scaling", default="",
                    help="comma list of camera counts: the solver alone on strip layouts (dense up to 400, sparse)")
    ap.add_argument("--rerun", choices=("toledo", "all"), default="toledo",
                    help="where geoortho also runs a second time with cached features (default: Toledo only)")
    ap.add_argument("--smoke", action="store_true", help="6 Toledo images and a 12-image synthetic block, quickly")
    ap.add_argument("--workdir", default="/tmp/geoortho-block-bench")
    ap.add_argument("--json", dest="json_path", default=None, help="also write the figures here")
    ap.add_argument("--tables", default="", metavar="JSON[,JSON]",
                    help="run nothing: print the tables of earlier runs' --json files (runs of different sizes started "
                         "together: the synthetic sizes of all of them, and the exponents over them)")
    ap.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)
    if args.all:
        args.toledo = True
        args.synthetic = args.synthetic or "50,100,200,400"
    if args.worker:
        return solver_worker(*args.worker[1:])
    if args.tables:
        return print_tables(args.tables.split(","))
    work = Path(args.workdir)
    log_dir = work / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    matchers = [] if args.colmap == "none" else [m for m in args.colmap.split(",") if m]
    synth_matchers = [] if args.synthetic_colmap == "none" else [m for m in args.synthetic_colmap.split(",") if m]
    if (matchers or synth_matchers) and not Path(args.colmap_python).exists():
        print(f"no pycolmap environment at {args.colmap_python}: COLMAP left out", flush=True)
        matchers = synth_matchers = []
    results = {}
    if args.solver_scaling:
        results["solver"] = solver_scaling([int(v) for v in args.solver_scaling.split(",")], ("sparse", "dense"),
                                           log_dir)
    if args.toledo or args.smoke:
        imgs = toledo(6 if args.smoke else None)
        name = "toledo-smoke" if args.smoke else "toledo"
        results[name] = measure(name, imgs, ["--height", str(TOLEDO_H), "--max-features", str(args.max_features)],
                                args, work, log_dir, colmap_matchers=matchers, max_features=args.max_features)
    sizes = [12, 24] if args.smoke and not args.synthetic else [int(s) for s in args.synthetic.split(",") if s]
    rerun = args.rerun == "all"
    for n in sizes:
        images, extra = (flat_block if args.scene == "flat" else synthetic_block)(n, work)
        extra = extra + ["--max-features", str(args.synthetic_max_features)]
        limit = {"spatial": args.colmap_max_images, "exhaustive": args.colmap_exhaustive_max_images}
        cm = [m for m in synth_matchers if n <= limit.get(m, 0)]
        folder = Path(images[0]).parent.parent
        rows = measure(f"synthetic-{n}", images, extra, args, work, log_dir, colmap_matchers=cm, rerun=rerun,
                       max_features=args.synthetic_max_features,
                       folder=folder if (folder / "truth.json").exists() else None)
        results[f"synthetic-{n}"] = rows
        if args.json_path:                                   # after each scene: a long run's finished part is kept
            Path(args.json_path).write_text(json.dumps({**results, "load": os.getloadavg()}, indent=2))
    if len(sizes) >= 2:
        print("\n".join(scaling_table(sizes, [results[f"synthetic-{n}"] for n in sizes], rerun)), flush=True)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps({**results, "load": os.getloadavg()}, indent=2))


if __name__ == "__main__":
    main()
