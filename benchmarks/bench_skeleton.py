"""Benchmark of grapevine skeletonization (thesis Sec. 5.3.2) against ground truth.

Vine clouds: ``phenoskel.synth.vines`` Concord vines (scanned vine's canes plus trunk and
cordon), their true surfaces sampled by ``phenoskel.synth.cane_sampling`` with depth noise,
gaps and (by default) only the side a stereo camera on the robot's side sees.

Wall times depend on what else runs on the machine: the load average is printed with each
run, and ``cpu_total`` (process CPU seconds) is given beside the wall time.

Two tables are printed:

1. scaling: wall time per stage, process CPU time and peak traced memory (tracemalloc, in a
   second run: tracing slows the code 2-3x) of phenoskel at each cloud size, with the
   quality metrics;
2. quality: the metrics of every method, phenoskel (improved mode, improved mode told the
   camera's viewing direction, thesis mode) and both baselines, on each vine at the
   comparison size, in the same run.

Usage::

    .venv/bin/python benchmarks/bench_skeleton.py                      # full run
    .venv/bin/python benchmarks/bench_skeleton.py --sizes 25000 50000 --seeds 0 --no-laplacian
    .venv/bin/python benchmarks/bench_skeleton.py --json results/bench_skeleton.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
import tracemalloc
from pathlib import Path

import numpy as np

from phenoskel.skeleton.baselines import adtree_skeleton, laplacian_skeleton
from phenoskel.synth.cane_sampling import sample_cane_surfaces
from phenoskel.synth.vines import generate_vine, vine_centrelines
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.metrics import score_skeleton
from phenoskel.skeleton.scale import auto_config

METRICS = ("f1@5mm", "f1@1cm", "f1@2cm", "median_distance", "radius_error", "components", "junction_f1", "length_ratio")


def vine_cloud(seed: int, n_points: int, *, one_sided: bool, noise: float, gap_fraction: float):
    """Points on the true surfaces of one synthetic vine, and its true centrelines/radii."""
    vine = generate_vine(seed=seed)
    lines, radii = vine_centrelines(vine, source_vine=0, include_cordon=True)
    view = np.array([0.0, 1.0, 0.0]) if one_sided else None  # the camera looks along +y
    points, _ = sample_cane_surfaces(
        lines, radii, n_points=n_points, noise=noise, gap_fraction=gap_fraction, view_direction=view, rng=seed + 1000
    )
    return points, lines, radii


def run_method(name: str, points: np.ndarray, trace_memory: bool):
    methods = {
        "phenoskel": lambda p: skeletonize(p, SkeletonConfig()),
        "phenoskel-thesis": lambda p: skeletonize(p, SkeletonConfig.thesis()),
        # What `phenoskel skeletonize` runs: lengths from the cloud's scale (vines keep the defaults).
        "phenoskel-auto": lambda p: skeletonize(p, auto_config(p)[0]),
        # The camera of the one-sided clouds looks along +y (see vine_cloud).
        "phenoskel-view": lambda p: skeletonize(p, SkeletonConfig(view_direction=(0.0, 1.0, 0.0))),
        "adtree-style": adtree_skeleton,
        "laplacian": laplacian_skeleton,
    }
    if trace_memory:
        tracemalloc.start()
    start, cpu = time.perf_counter(), time.process_time()
    skeleton = methods[name](points)
    seconds = time.perf_counter() - start
    skeleton.stage_seconds["cpu_total"] = time.process_time() - cpu
    peak = tracemalloc.get_traced_memory()[1] / 2**20 if trace_memory else float("nan")
    if trace_memory:
        tracemalloc.stop()
    return skeleton, seconds, peak


def scaling_table(args) -> list[dict]:
    rows = []
    # One small run first, so the first size's time does not include one-time start-up (imports
    # inside scipy and threadpoolctl, first calls): the table is the steady state.
    skeletonize(vine_cloud(args.seeds[0], 5000, one_sided=True, noise=args.noise, gap_fraction=args.gaps)[0])
    for n in args.sizes:
        points, lines, radii = vine_cloud(args.seeds[0], n, one_sided=not args.all_around, noise=args.noise, gap_fraction=args.gaps)
        for name in ("phenoskel", "phenoskel-thesis"):
            # tracemalloc slows numpy-heavy code 2-3x: time one run, trace memory in another.
            skeleton, seconds, _ = run_method(name, points, trace_memory=False)
            peak = run_method(name, points, trace_memory=True)[2]
            scores = score_skeleton(skeleton, lines, radii).as_row()
            rows.append({"method": name, "points": n, "seconds": seconds, "peak_mb": peak,
                         **{f"t_{k}": v for k, v in skeleton.stage_seconds.items()},
                         **{k: scores[k] for k in METRICS}, "load": os.getloadavg()[0]})
            print(f"  {name:<17s} {n:>7d} pts  {seconds:6.2f} s  CPU {skeleton.stage_seconds['cpu_total']:6.2f} s"
                  f"  {peak:7.1f} MB  F1@5mm {scores['f1@5mm']:.3f}  (load average {os.getloadavg()[0]:.1f})", flush=True)
    return rows


def quality_table(args) -> list[dict]:
    methods = ["phenoskel", "phenoskel-auto", *([] if args.all_around else ["phenoskel-view"]), "phenoskel-thesis", "adtree-style"]
    methods += [] if args.no_laplacian else ["laplacian"]
    rows = []
    for seed in args.seeds:
        points, lines, radii = vine_cloud(seed, args.compare_size, one_sided=not args.all_around, noise=args.noise, gap_fraction=args.gaps)
        for name in methods:
            skeleton, seconds, _ = run_method(name, points, trace_memory=False)
            scores = score_skeleton(skeleton, lines, radii).as_row()
            rows.append({"method": name, "seed": seed, "canes": len(lines), "seconds": seconds,
                         "cpu_seconds": skeleton.stage_seconds["cpu_total"], **{k: scores[k] for k in METRICS},
                         "load": os.getloadavg()[0]})
            print(f"  vine {seed} {name:<17s} {seconds:6.2f} s  F1@5mm {scores['f1@5mm']:.3f}  components {scores['components']}", flush=True)
    return rows


def print_table(rows: list[dict], columns: list[str]) -> None:
    print("| " + " | ".join(columns) + " |")
    print("|" + "|".join("---" for _ in columns) + "|")
    for row in rows:
        cells = []
        for c in columns:
            v = row.get(c, "")
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        print("| " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[25_000, 50_000, 100_000, 200_000, 400_000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--compare-size", type=int, default=50_000)
    parser.add_argument("--noise", type=float, default=0.0015, help="depth noise sigma, metres")
    parser.add_argument("--gaps", type=float, default=0.07, help="fraction of each cane unseen")
    parser.add_argument("--all-around", action="store_true", help="sample all around the canes, not one side")
    parser.add_argument("--no-laplacian", action="store_true", help="skip the slow Laplacian baseline")
    parser.add_argument("--no-scaling", action="store_true")
    parser.add_argument("--json", type=Path, help="also write all rows to this JSON file")
    args = parser.parse_args()

    view = "all around" if args.all_around else "one side (stereo)"
    print(f"# Skeleton benchmark: synth.vines, noise {args.noise * 1000:g} mm, gaps {args.gaps:.0%}, seen from {view}\n")
    results: dict[str, list[dict]] = {}
    if not args.no_scaling:
        print(f"## Scaling (vine {args.seeds[0]})", flush=True)
        results["scaling"] = scaling_table(args)
        stages = sorted({k for r in results["scaling"] for k in r if k.startswith("t_")},
                        key=lambda k: list(results["scaling"][0]).index(k) if k in results["scaling"][0] else 99)
        print()
        print_table(results["scaling"], ["method", "points", "seconds", "peak_mb", "load", *stages])
        print()
        print_table(results["scaling"], ["method", "points", *METRICS])
        print()
    print(f"## Quality at {args.compare_size} points, vines {args.seeds}", flush=True)
    results["quality"] = quality_table(args)
    print()
    print_table(results["quality"], ["method", "seed", "canes", "seconds", "cpu_seconds", "load", *METRICS])
    print()
    print("Mean over vines:")
    means = []
    for name in dict.fromkeys(r["method"] for r in results["quality"]):
        group = [r for r in results["quality"] if r["method"] == name]
        means.append({"method": name, **{k: float(np.mean([r[k] for r in group])) for k in ("seconds", "cpu_seconds", *METRICS)}})
    print_table(means, ["method", "seconds", "cpu_seconds", *METRICS])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
