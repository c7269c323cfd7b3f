"""Pose error and timings of the panicle reconstruction per ablation (Sec. 3.5, Fig. 3.14).

Runs :func:`phenoskel.sorghum.pipeline.run_panicle` on each generated panicle scan with every
ablation and prints one table row per (panicle, ablation): the median pose error of the kept
views against the truth (after one rigid alignment of the whole set), the seed-centre
scatter, and the wall and CPU seconds of each stage. Each scan's views are read once and
segmented once per ablation (the segmenter is deterministic).

    python benchmarks/bench_sorghum_reconstruction.py /work/data/pan_full/panicle_0000 [...]
        [--seeds truth|baseline|model] [--ablations none,kinematics,...] [--spacing 0.05] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def main() -> None:
    from phenoskel.sorghum.pipeline import ABLATIONS, SorghumConfig, load_panicle_scan, run_panicle

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scans", nargs="+")
    parser.add_argument("--seeds", default="truth")
    parser.add_argument("--ablations", default=",".join(ABLATIONS))
    parser.add_argument("--spacing", type=float, default=0.05)
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args()
    config = SorghumConfig(seeds=args.seeds, figures=False)
    config = dataclasses.replace(config, views=dataclasses.replace(config.views, spacing=args.spacing))
    rows = []
    header = (f"{'scan':<14}{'ablation':<16}{'views':>6}{'pose mm':>9}{'mrad':>7}{'prior mm':>9}{'mrad':>7}"
              f"{'scatter mm':>11}{'prior':>7}{'wall s':>8}{'cpu s':>7}  stages (wall s)")
    print(header)
    for path in args.scans:
        start = time.perf_counter()
        scan = load_panicle_scan(path, config.views)
        load = time.perf_counter() - start
        for ablation in args.ablations.split(","):
            cpu = time.process_time()
            result = run_panicle(scan, config, ablation=ablation)
            cpu = time.process_time() - cpu
            truth = result.result.get("truth", {})
            row = {"scan": path, "ablation": ablation, "views": len(result.view_names), "load_s": load,
                   "cpu_s": cpu, "timings": result.timings,
                   **{k: truth.get(k) for k in ("pose_error_mm_median", "rotation_mrad_median",
                                                "prior_pose_error_mm_median", "prior_rotation_mrad_median",
                                                "seed_scatter_mm_median", "seed_scatter_prior_mm_median")}}
            rows.append(row)
            stages = " ".join(f"{k} {v:.1f}" for k, v in result.timings.items() if k != "total")
            print(f"{result.scan:<14}{ablation:<16}{row['views']:>6}{_f(row['pose_error_mm_median']):>9}"
                  f"{_f(row['rotation_mrad_median']):>7}{_f(row['prior_pose_error_mm_median']):>9}"
                  f"{_f(row['prior_rotation_mrad_median']):>7}{_f(row['seed_scatter_mm_median']):>11}"
                  f"{_f(row['seed_scatter_prior_mm_median']):>7}{result.timings['total']:>8.1f}{cpu:>7.1f}  "
                  f"load {load:.1f} {stages}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


def _f(value) -> str:
    return "-" if value is None else f"{value:.2f}"


if __name__ == "__main__":
    main()
