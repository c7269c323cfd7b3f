"""Benchmark of the vine pipeline on generated vines (thesis Sec. 5.4-5.5).

Runs ``phenoskel.vine.pipeline`` on the scans of a generated dataset (as many as the time
budget allows, resumable: finished scans are reused) and prints

1. wall time per vine by stage (goal: <= 60 s per vine on 2 cores at 612 x 512);
2. Table 5.1: phenoskel's linear model vs the cane-pixel-count and cane-surface-area
   baselines under the 100-fold 70/30 protocol (goal R^2 >= 0.8 and >= 0.1 above both),
   the Lasso selection, the drop-one analysis (Fig. 5.14) and a residual plot (Fig. 5.13);
3. Fig. 5.10: reprojection IoU and cluster count of phenoskel's skeleton vs the
   Laplacian-contraction and AdTree-style baselines, on the same fused cane clouds;
4. the truth checks (pose error before/after registration, cane cloud and skeleton errors).

Usage::

    .venv/bin/phenoskel synth vines --count 144 --out data/generated/vines144   # once
    .venv/bin/python benchmarks/bench_vine.py --dataset data/generated/vines144 --out results/bench_vine
    .venv/bin/python benchmarks/bench_vine.py --dataset D --out O --count 20 --time-budget 1800 --labels given
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

STAGES = ("load", "segmentation", "stereo", "registration", "fusion", "skeleton", "reprojection", "features")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", type=Path, required=True, help="Folder of generated scans (phenoskel synth vines).")
    parser.add_argument("--out", type=Path, default=Path("results/bench_vine"))
    parser.add_argument("--count", type=int, default=144, help="Use the first COUNT scans (thesis: 144).")
    parser.add_argument("--time-budget", type=float, default=float("inf"), help="Stop starting new vines after this many seconds.")
    parser.add_argument("--labels", choices=("model", "given"), default="model")
    parser.add_argument("--folds", type=int, default=100)
    parser.add_argument("--baseline-vines", type=int, default=10, help="Vines for the Fig. 5.10 comparison.")
    parser.add_argument("--no-laplacian", action="store_true", help="Skip the (slow) Laplacian baseline.")
    parser.add_argument("--registration-vines", type=int, default=5,
                        help="Vines for the point-to-plane vs point-to-point registration comparison.")
    parser.add_argument("--sections", default="timing,truth,pruning,iou,registration",
                        help="Comma-separated report sections to compute after the pipeline runs.")
    parser.add_argument("--follow", action="store_true",
                        help="Keep picking up scans a running 'phenoskel synth vines' is still writing.")
    args = parser.parse_args()

    finished, seconds = run_pipeline(args.dataset, args.out, count=args.count, labels=args.labels,
                                     budget=args.time_budget, follow=args.follow)
    print(f"\n{len(finished)} of {args.count} vines have results ({seconds:.0f} s spent in this run, labels={args.labels})")
    sections = set(args.sections.split(","))
    summary_path = args.out / "bench_vine.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary.update({"vines": len(finished), "labels": args.labels})
    if "timing" in sections:
        summary["timing"] = timing_table([args.out / n for n in finished])
    table = phenotype_table(args.dataset, args.out, finished, args.labels)
    if "truth" in sections:
        summary["truth"] = truth_table(table)
    if "pruning" in sections and len(table) >= 10:
        summary["pruning"] = pruning_section(table, args.out / "pruning", folds=args.folds)
    elif "pruning" in sections:
        print(f"\nTable 5.1 needs at least 10 vines; have {len(table)}")
    if "iou" in sections:
        summary["iou"] = iou_section(args.dataset, args.out, finished[: args.baseline_vines], laplacian=not args.no_laplacian)
    if "registration" in sections:
        summary["registration"] = registration_section(args.dataset, finished[: args.registration_vines])
    summary_path.write_text(json.dumps(summary, indent=2, default=float))
    print(f"\nsummary: {args.out / 'bench_vine.json'}")


def run_pipeline(dataset: Path, out: Path, *, count: int, labels: str, budget: float, follow: bool) -> tuple[list[str], float]:
    """Run the pipeline on unfinished scans until the budget is spent; return finished names."""
    from phenoskel.batch import COMMAND, find_scans, is_finished
    from phenoskel.outputs import resumable_folder
    from phenoskel.vine.pipeline import VinePipelineConfig, pipeline_settings, run_scan, settings_hash

    config = VinePipelineConfig(labels=labels)
    digest = settings_hash(pipeline_settings(config))
    out = resumable_folder(out, command=COMMAND, inputs=[dataset])  # the batch's folder: run_batch builds the table
    start = time.perf_counter()
    attempted: set[str] = set()
    idle_since = time.perf_counter()
    while time.perf_counter() - start < budget:
        scans = [s for s in find_scans(dataset) if (s / "scan.json").is_file()][:count]
        pending = [s for s in scans if s.name not in attempted and not is_finished(out / s.name, digest)]
        if not pending:
            if not follow or len(scans) >= count or time.perf_counter() - idle_since > 300:
                break
            time.sleep(10)  # the generator is still writing scans
            continue
        scan = pending[0]
        attempted.add(scan.name)
        try:
            result = run_scan(scan, out / scan.name, config)
            print(f"{scan.name}: {result.timings['total']:.1f} s, IoU {result.phenotypes['iou_mean']:.3f}", flush=True)
        except Exception as exc:  # report and go on, as the batch does
            print(f"{scan.name}: failed: {type(exc).__name__}: {exc}", flush=True)
        idle_since = time.perf_counter()
    else:
        print("time budget spent", flush=True)
    names = [s.name for s in find_scans(dataset)[:count] if is_finished(out / s.name, digest)]
    return names, time.perf_counter() - start


def timing_table(folders: list[Path]) -> dict:
    rows = [json.loads((f / "timings.json").read_text()) for f in folders]
    if not rows:
        return {}
    print("\nWall time per vine by stage (seconds, over %d vines)" % len(rows))
    print(f"{'stage':<14}{'mean':>8}{'median':>8}{'max':>8}")
    result = {}
    for stage in (*STAGES, "total"):
        values = np.array([r.get(stage, np.nan) for r in rows], dtype=float)
        result[stage] = {"mean": float(np.nanmean(values)), "median": float(np.nanmedian(values)), "max": float(np.nanmax(values))}
        print(f"{stage:<14}{result[stage]['mean']:>8.1f}{result[stage]['median']:>8.1f}{result[stage]['max']:>8.1f}")
    return result


def phenotype_table(dataset: Path, out: Path, finished: list[str], labels: str):
    from phenoskel.batch import run_batch
    from phenoskel.vine.pipeline import VinePipelineConfig

    # All finished with these settings: only builds the table.
    result = run_batch(dataset, out, config=VinePipelineConfig(labels=labels), only=finished, progress=False)
    table = result.table
    return table[(table["status"] == "ok") & table["pruning_weight"].notna()].reset_index(drop=True)


def truth_table(table) -> dict:
    columns = {
        "pose error prior, mm (aligned)": "truth.pose_prior.translation_mm_aligned",
        "pose error registered, mm (aligned)": "truth.pose_registered.translation_mm_aligned",
        "pose error prior, deg (aligned)": "truth.pose_prior.rotation_deg_aligned",
        "pose error registered, deg (aligned)": "truth.pose_registered.rotation_deg_aligned",
        "cane cloud to true surface, median mm": "truth.cane_cloud.surface_median_mm",
        "true centreline covered by cane points": "truth.cane_cloud.centreline_coverage",
        "true centreline visible from some frame": "truth.cane_cloud.visible_centreline",
        "visible centreline covered by cane points": "truth.cane_cloud.visible_coverage",
        "skeleton F1@1cm": "truth.skeleton.f1@1cm",
        "skeleton F1@1cm against the visible part": "truth.skeleton.f1@1cm_visible",
        "skeleton radius relative error (median)": "truth.skeleton.radius_relative_error",
        "skeleton F1@2cm": "truth.skeleton.f1@2cm",
        "skeleton median distance, m": "truth.skeleton.median_distance",
        "reprojection IoU (mean over images)": "iou_mean",
        "skeleton clusters": "clusters",
    }
    print(f"\nTruth checks (mean over {len(table)} vines)")
    result = {}
    for label, column in columns.items():
        if column in table.columns:
            result[label] = float(table[column].mean())
            print(f"  {label:<42}{result[label]:>10.3f}")
    return result


def pruning_section(table, out: Path, *, folds: int) -> dict:
    from phenoskel.vine import pruning

    config = pruning.PruningConfig(folds=folds)
    report = pruning.pruning_report(table, config=config)
    print(f"\nTable 5.1 ({report.rows_used} generated vines, {folds} random 70/30 splits)")
    print(pruning.format_table_5_1(report.methods))
    print("\nLasso coefficients (kg per std; 0 = not selected):")
    for name, coef in report.lasso.items():
        print(f"  {name:<20}{coef:+.4f}")
    print("\nDrop one variable (Fig. 5.14):\n" + pruning.format_drop_one(report.methods["Ours"], report.drop_one))
    summary = pruning.write_report(report, table, out, config=config)
    ours = summary["methods"]["Ours"]["r2_mean"]
    margin = ours - max(summary["methods"][b]["r2_mean"] for b in pruning.BASELINES)
    print(f"\ngoal R^2 >= 0.8: {'met' if ours >= 0.8 else 'NOT met'} ({ours:.3f}); "
          f"margin over the best baseline >= 0.1: {'met' if margin >= 0.1 else 'NOT met'} ({margin:+.3f})")
    print(f"figures: {out / 'residuals.png'}, {out / 'drop_one.png'}")
    return summary


def iou_section(dataset: Path, out: Path, names: list[str], *, laplacian: bool) -> dict:
    """Fig. 5.10: reprojection IoU and clusters of each method on the same fused cane clouds."""
    from phenoskel.skeleton.baselines import adtree_skeleton, laplacian_skeleton
    from phenoskel.pointcloud import read_cloud
    from phenoskel.skeleton import read_ply

    methods = {"phenoskel": None, "AdTree-style": adtree_skeleton}
    if laplacian:
        methods["Laplacian contraction"] = laplacian_skeleton
    scores = {m: {"iou": [], "clusters": [], "seconds": []} for m in methods}
    for name in names:
        folder = out / name
        cane = read_cloud(folder / "clouds" / "cane.ply").points
        views = _views(dataset / name, folder)
        for method, build in methods.items():
            start = time.perf_counter()
            skeleton = read_ply(folder / "skeleton" / "skeleton.ply") if build is None else build(cane)
            elapsed = time.perf_counter() - start
            scores[method]["iou"].append(_mean_iou(skeleton, views))
            scores[method]["clusters"].append(int(skeleton.n_clusters) if len(skeleton.edges) else 0)
            if build is not None:
                scores[method]["seconds"].append(elapsed)
    print(f"\nFig. 5.10: reprojection IoU and clusters ({len(names)} vines, same fused cane clouds)")
    print(f"{'method':<24}{'IoU mean':>10}{'IoU std':>9}{'clusters':>10}{'s/vine':>8}")
    result = {}
    for method, s in scores.items():
        if not s["iou"]:
            continue
        seconds = float(np.mean(s["seconds"])) if s["seconds"] else float("nan")
        result[method] = {"iou_mean": float(np.nanmean(s["iou"])), "iou_std": float(np.nanstd(s["iou"])),
                          "clusters_mean": float(np.mean(s["clusters"])), "seconds": seconds}
        r = result[method]
        print(f"{method:<24}{r['iou_mean']:>10.3f}{r['iou_std']:>9.3f}{r['clusters_mean']:>10.1f}{seconds:>8.1f}")
    if result:
        _plot_fig_5_10(result, out / "fig_5_10.png")
        print(f"figure: {out / 'fig_5_10.png'}")
    return result


def registration_section(dataset: Path, names: list[str]) -> dict:
    """Pose error (aligned, see docs) of the priors and of slider ICP, point-to-plane vs point-to-point."""
    from dataclasses import replace

    from phenoskel.registration import ICPConfig, SliderRegistrationConfig
    from phenoskel.vine.pipeline import VinePipelineConfig, load_scan, register_frames, stereo_frame
    from phenoskel.vine.truth import pose_errors

    config = VinePipelineConfig(labels="given")
    methods = {"point_to_plane": ICPConfig(), "point_to_point": ICPConfig(method="point_to_point")}
    rows = {"prior": [], **{m: [] for m in methods}}
    for name in names:
        scan = load_scan(dataset / name)
        frames = [stereo_frame(f, f.class_map, config) for f in scan.frames]
        truth = np.stack([f.T_world_left_true for f in scan.frames])
        for method, icp in methods.items():
            priors, registration = register_frames(scan, frames, replace(config, registration=SliderRegistrationConfig(icp=icp)))
            rows[method].append(pose_errors(registration.poses, truth))
        rows["prior"].append(pose_errors(priors, truth))
    print(f"\nRegistration (Sec. 5.3.1), pose error after aligning the whole scan, mean over {len(names)} vines")
    print(f"{'poses':<18}{'rotation (deg)':>16}{'translation (mm)':>18}")
    result = {}
    for method, errors in rows.items():
        if not errors:
            continue
        rot = float(np.mean([e["rotation_deg_aligned"] for e in errors]))
        trans = float(np.mean([e["translation_mm_aligned"] for e in errors]))
        result[method] = {"rotation_deg_aligned": rot, "translation_mm_aligned": trans}
        print(f"{method:<18}{rot:>16.3f}{trans:>18.2f}")
    return result


def _views(scan_folder: Path, result_folder: Path):
    """(camera, registered pose, class map) of every frame, as the pipeline measured the IoU."""
    import cv2

    from phenoskel.datasets.io import read_calibration

    registration = json.loads((result_folder / "registration.json").read_text())
    poses = np.array(registration["poses_registered"])
    names = json.loads((scan_folder / "scan.json").read_text())["frames"]
    views = []
    for name, pose in zip(names, poses):
        camera = read_calibration(scan_folder / "frames" / name / "calibration.json").camera
        labels = cv2.imread(str(result_folder / "masks" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        views.append((camera, pose, labels))
    return views


def _mean_iou(skeleton, views) -> float:
    from phenoskel.vine.reprojection import reprojection_iou, segments_of

    start, end, radius = segments_of(skeleton)
    values = [reprojection_iou(start, end, radius, camera, pose, labels).iou for camera, pose, labels in views]
    values = [v for v in values if np.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


def _plot_fig_5_10(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax1.bar(names, [result[n]["iou_mean"] for n in names], yerr=[result[n]["iou_std"] for n in names], capsize=3)
    ax1.set(ylabel="reprojection IoU", title="Reprojection score")
    ax2.bar(names, [result[n]["clusters_mean"] for n in names])
    ax2.set(ylabel="clusters per vine", title="Connected clusters")
    for ax in (ax1, ax2):
        ax.tick_params(axis="x", rotation=15)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
