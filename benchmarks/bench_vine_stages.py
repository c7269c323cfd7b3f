"""Where the visible cane centreline is lost in the vine pipeline, stage by stage.

Runs :func:`phenoskel.vine.pipeline.run_vine` on generated scans and prints, per vine and as
a mean, the visibility ceiling (share of the true centreline some view sees in its true
depth buffer) and the share of that visible part still covered after each stage: labelled
cane, stereo (true poses), registered, dilation, far-view filter, cane cloud, skeleton
(recall@1cm); then the skeleton's F1 against the visible part, clusters, radius error and
the pipeline's wall and CPU time.

With ``--labels model`` the shipped UNet's class maps are computed once per vine and reused
for every ``--config`` given, so settings compare on the same masks (passed to the pipeline
as given labels, with the model's mask width bias for the mask radii).

Usage::

    phenoskel synth vines --count 3 --seed 0 --out data/skel/tune
    python benchmarks/bench_vine_stages.py data/skel/tune/vine_0000 ... --labels model \\
        [--config A.yaml --config B.yaml] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

STAGES = ("visible_centreline", "labelled", "stereo", "registered", "dilation", "far_view", "cane_cloud", "skeleton")
SCORES = ("f1@5mm_visible", "f1@1cm_visible", "f1@2cm_visible", "f1@1cm", "components", "radius_relative_error")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scans", nargs="+", type=Path, help="Generated vine scan folders.")
    parser.add_argument("--labels", choices=("model", "given"), default="model")
    parser.add_argument("--config", action="append", default=[], help="Vine pipeline config file (repeat to compare); none = defaults.")
    parser.add_argument("--json", type=Path, help="Write every row here.")
    args = parser.parse_args()

    from phenoskel.config import read_config
    from phenoskel.vine.pipeline import MODEL_MASK_WIDTH_BIAS_PX, VinePipelineConfig, load_scan

    configs = [("defaults", VinePipelineConfig())] + [(c, read_config(c, VinePipelineConfig)) for c in args.config]
    if args.config:
        configs = configs[1:]
    rows = []
    for path in args.scans:
        scan = load_scan(path)
        segmentation_s = 0.0
        if args.labels == "model":
            scan, segmentation_s = _with_model_labels(scan)
        for name, config in configs:
            config = dataclasses.replace(config, labels="given", overlays=False)
            if args.labels == "model" and config.mask_width_bias_px is None:
                config = dataclasses.replace(config, mask_width_bias_px=MODEL_MASK_WIDTH_BIAS_PX)
            row = run_one(scan, config)
            row.update(scan=path.name, config=name, labels=args.labels, segmentation_s=segmentation_s)
            row["total_s"] += segmentation_s
            rows.append(row)
            print(_line(row), flush=True)
    print()
    for name, _ in configs:
        print(_mean_line(name, [r for r in rows if r["config"] == name]))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def run_one(scan, config) -> dict:
    """One pipeline run; the truth's stage shares and skeleton scores plus wall and CPU time."""
    from phenoskel.vine.pipeline import run_vine

    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = run_vine(scan, config)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    truth = result.phenotypes["truth"]
    row = {"visible_centreline": truth["cane_cloud"]["visible_centreline"], **truth["visible_stages"]}
    row.update({k: truth["skeleton"].get(k, float("nan")) for k in SCORES})
    row["coverage_all"] = truth["cane_cloud"]["centreline_coverage"]
    row["clusters"] = result.phenotypes["clusters"]
    row["total_s"] = result.timings["total"]
    row["wall_s"], row["cpu_s"] = wall, cpu
    row["stage_s"] = {k: v for k, v in result.timings.items() if k not in ("total",)}
    return row


def _with_model_labels(scan):
    """The scan with every frame's class map replaced by the shipped UNet's prediction."""
    from phenoskel.vine.pipeline import VinePipelineConfig, segment_frames

    t0 = time.perf_counter()
    maps = segment_frames(scan, VinePipelineConfig(labels="model"))
    seconds = time.perf_counter() - t0
    frames = [dataclasses.replace(f, class_map=m) for f, m in zip(scan.frames, maps)]
    return dataclasses.replace(scan, frames=frames), seconds


def _line(row) -> str:
    stages = " ".join(f"{row[s]:.3f}" for s in STAGES)
    return (f"{row['scan']} {row['config']}: stages {stages} | F1v 5mm/1cm/2cm {row['f1@5mm_visible']:.3f} "
            f"{row['f1@1cm_visible']:.3f} {row['f1@2cm_visible']:.3f} | clusters {row['clusters']} | "
            f"radius err {row['radius_relative_error']:.2f} | {row['total_s']:.1f} s pipeline, {row['cpu_s']:.1f} s CPU")


def _mean_line(name, rows) -> str:
    mean = {k: float(np.mean([r[k] for r in rows])) for k in (*STAGES, *SCORES, "clusters", "total_s", "cpu_s")}
    mean.update(scan=f"mean of {len(rows)}", config=name, radius_relative_error=float(np.median([r["radius_relative_error"] for r in rows])))
    return _line(mean)


if __name__ == "__main__":
    main()
