"""Skeletonizers side by side on the stereo-fused cane clouds a user has (thesis Sec. 5.3.2, 5.4).

For each generated vine scan the vine pipeline runs once (shipped UNet labels by default,
the pipeline's defaults) up to its cane cloud; then every method skeletonizes that same
cloud and is scored against the truth, the cloud first moved by the scan's mean rigid pose
correction (as ``vine run``'s truth checks do):

- ``phenoskel, pipeline``: the pipeline's own skeleton (with its mask-guided bridging, mask
  radii and 15 cm cluster filter);
- ``phenoskel``: ``skeletonize(cloud, config.skeleton)`` without the masks;
- ``phenoskel thesis``: ``SkeletonConfig.thesis()`` (as published: no cluster filter, so its
  component count is the thesis's own);
- ``AdTree-style`` and ``Laplacian`` (``phenoskel.skeleton.baselines``; the Laplacian runs on
  a fixed random subset of at most ``--laplacian-points`` points, as it is cubic in memory).

Scores: F1 at 5 mm / 1 cm / 2 cm against the centreline some view sees (recall on the visible
part, precision on the whole truth), the plain F1@1cm, components, median radius error and
the seconds of each method on the same cloud. The load average is printed with each vine.

Usage::

    phenoskel synth vines --count 3 --seed 7 --out data/skel/held
    python benchmarks/bench_skeleton_fused.py data/skel/held/vine_000{0,1,2} [--labels given] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

COLUMNS = ("f1@5mm_visible", "f1@1cm_visible", "f1@2cm_visible", "f1@1cm", "components", "radius_relative_error")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scans", nargs="+", type=Path, help="Generated vine scan folders.")
    parser.add_argument("--labels", choices=("model", "given"), default="model")
    parser.add_argument("--laplacian-points", type=int, default=30_000)
    parser.add_argument("--no-laplacian", action="store_true")
    parser.add_argument("--json", type=Path, help="Write every row here.")
    args = parser.parse_args()

    from bench_vine_stages import _with_model_labels
    from phenoskel.vine.pipeline import MODEL_MASK_WIDTH_BIAS_PX, VinePipelineConfig, load_scan, run_vine

    rows = []
    for path in args.scans:
        scan = load_scan(path)
        config = dataclasses.replace(VinePipelineConfig(), labels="given", overlays=False)
        if args.labels == "model":
            scan, _ = _with_model_labels(scan)
            config = dataclasses.replace(config, mask_width_bias_px=MODEL_MASK_WIDTH_BIAS_PX)
        start = time.perf_counter()
        result = run_vine(scan, config)
        print(f"{path.name}: pipeline {time.perf_counter() - start:.1f} s, cane cloud {len(result.cane)} points "
              f"(load average {os.getloadavg()[0]:.1f})", flush=True)
        for row in compare(scan, result, config, args):
            row.update(scan=path.name, labels=args.labels)
            rows.append(row)
            print("  " + _line(row), flush=True)
    print()
    for method in dict.fromkeys(r["method"] for r in rows):
        chosen = [r for r in rows if r["method"] == method]
        mean = {k: float(np.mean([r[k] for r in chosen])) for k in (*COLUMNS, "seconds")}
        print(_line({"method": f"{method} (mean of {len(chosen)})", **mean}))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


def compare(scan, result, config, args) -> list[dict]:
    """Every method on the pipeline's cane cloud, scored against the (visible) truth."""
    from phenoskel.geometry import transform_points
    from phenoskel.skeleton import SkeletonConfig, skeletonize
    from phenoskel.skeleton.baselines import adtree_skeleton, laplacian_skeleton
    from phenoskel.skeleton.metrics import sample_polylines
    from phenoskel.vine.truth import centreline_visibility, scan_alignment, skeleton_to_truth, visible_scores

    truth_poses = np.stack([f.T_world_left_true for f in scan.frames])
    motion = scan_alignment(result.poses, truth_poses)
    centrelines, radii = scan.ground_truth.centrelines()
    samples, sample_radius = sample_polylines(centrelines, radii)
    visible = centreline_visibility(samples, sample_radius, [f.rig.camera for f in scan.frames], truth_poses,
                                    [f.depth for f in scan.frames], max_depth=config.max_depth).any(axis=0)
    cloud = transform_points(motion, result.cane.points)
    subset = cloud
    if len(cloud) > args.laplacian_points:
        subset = cloud[np.sort(np.random.default_rng(0).choice(len(cloud), args.laplacian_points, replace=False))]
    methods = {
        "phenoskel, pipeline": None,
        "phenoskel": lambda: skeletonize(cloud, config.skeleton),
        "phenoskel thesis": lambda: skeletonize(cloud, SkeletonConfig.thesis()),
        "AdTree-style": lambda: adtree_skeleton(cloud),
    }
    if not args.no_laplacian:
        methods["Laplacian"] = lambda: laplacian_skeleton(subset)
    rows = []
    for name, run in methods.items():
        start = time.perf_counter()
        if run is None:
            skeleton = dataclasses.replace(result.skeleton, nodes=transform_points(motion, result.skeleton.nodes))
            seconds = result.timings.get("skeleton", float("nan"))
        else:
            skeleton = run()
            seconds = time.perf_counter() - start
        scores = {**skeleton_to_truth(skeleton, centrelines, radii), **visible_scores(skeleton, samples, visible)}
        rows.append({"method": name, "seconds": seconds, **{k: scores[k] for k in COLUMNS}})
    return rows


def _line(row) -> str:
    return (f"{row['method']:<28s} F1 visible 5mm/1cm/2cm {row['f1@5mm_visible']:.3f} {row['f1@1cm_visible']:.3f} "
            f"{row['f1@2cm_visible']:.3f} | F1@1cm {row['f1@1cm']:.3f} | components {row['components']:.0f} | "
            f"radius err {row['radius_relative_error']:.2f} | {row['seconds']:.1f} s")


if __name__ == "__main__":
    main()
