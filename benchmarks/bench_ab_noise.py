"""alpha-beta-MSE and alpha-beta-SSIM against injected pose noise (thesis Fig. 3.12).

For every panicle scan given, the TRUE depth of the ~85 kept views (43 per ring) is fused at
the true poses perturbed by translations N(0, scale x 0.4 mm) and rotations N(0, scale x
0.5 mrad) per axis, and the cloud is scored with the scan's TRUE seed-instance masks as the
seed instances (the metric apart from stereo and segmentation). Draw r of every scale uses the
same random motions, scaled (common random numbers).

    PYTHONPATH=src:benchmarks python benchmarks/bench_ab_noise.py /work/data/pan_full \\
        --scales 0,1,2,4,8,16 --repeats 1 --out runs/bench_ab

Prints and writes ``<out>/noise.csv`` (one row per panicle, scale and draw),
``<out>/noise_summary.csv`` (per scale: mean and spread over panicles, monotonicity),
``<out>/noise_spearman.csv`` (rank correlations with the noise scale and the true pose error,
per panicle, and per view within each noisy cloud), ``<out>/noise.png``; each run is cached in
``<out>/runs/`` (with its patch pairs, which bench_ab_operators.py reads).
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import numpy as np

from ab_common import load_panicle, noise_run, panicle_folders


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", nargs="+", type=Path, help="synth panicles dataset folders or panicle scan folders")
    parser.add_argument("--scales", default="0,1,2,4,8,16")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--per-ring", type=int, default=43, help="views kept per ring (43: 5 cm apart, Sec. 3.3)")
    parser.add_argument("--stride", type=int, default=2, help="lift every stride-th depth pixel (both axes)")
    parser.add_argument("--limit", type=int, default=None, help="at most this many panicles per dataset")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/bench_ab"))
    args = parser.parse_args()

    from scipy.stats import spearmanr

    from phenoskel import atomic
    from phenoskel.sorghum.ab_metrics import ABConfig

    scales = [float(s) for s in args.scales.split(",")]
    folders = []
    for root in args.data:
        folders += panicle_folders([root])[: args.limit]
    config = ABConfig(keep_patches=True)
    rows, runs_by_panicle = [], {}
    for folder in folders:
        panicle = load_panicle(folder, per_ring=args.per_ring, stride=args.stride)
        key = f"{folder.parent.name}/{folder.name}"
        runs_by_panicle[key] = []
        for repeat in range(args.repeats):
            for scale in scales:
                run = noise_run(panicle, scale, repeat, config=config, seed=args.seed, cache=args.out / "runs" / folder.parent.name)
                runs_by_panicle[key].append(run)
                row = {"panicle": key, "species": panicle.species, "scale": scale, "repeat": repeat,
                       "views": int(run["views"]), "points": int(run["points"]), "seeds": len(run["seed_mse"]),
                       "ab_mse": float(run["ab_mse"]), "ab_ssim": float(run["ab_ssim"]),
                       "rotation_mrad": float(run["rotation_mrad"].mean()), "translation_mm": float(run["translation_mm"].mean()),
                       "coverage": float(run["seed_coverage"].mean()), "wall_s": float(run["wall_s"]), "cpu_s": float(run["cpu_s"])}
                rows.append(row)
                print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
        del panicle

    # per scale over panicles (each panicle's mean over its draws first: Eq. 3.2's 1/P sum_p)
    summary = []
    for scale in scales:
        per_panicle_mse = [np.mean([r["ab_mse"] for r in rows if r["panicle"] == p and r["scale"] == scale]) for p in runs_by_panicle]
        per_panicle_ssim = [np.mean([r["ab_ssim"] for r in rows if r["panicle"] == p and r["scale"] == scale]) for p in runs_by_panicle]
        summary.append({"scale": scale, "panicles": len(per_panicle_mse),
                        "ab_mse": float(np.mean(per_panicle_mse)), "ab_mse_sd": float(np.std(per_panicle_mse)),
                        "ab_ssim": float(np.mean(per_panicle_ssim)), "ab_ssim_sd": float(np.std(per_panicle_ssim))})
    mse_up = all(b["ab_mse"] > a["ab_mse"] for a, b in zip(summary, summary[1:]))
    ssim_down = all(b["ab_ssim"] < a["ab_ssim"] for a, b in zip(summary, summary[1:]))

    spearman = []
    for key, runs in list(runs_by_panicle.items()) + [("all", [r for rs in runs_by_panicle.values() for r in rs])]:
        mine = [r for r in rows if key == "all" or r["panicle"] == key]
        error = [r["translation_mm"] + 0.3 * r["rotation_mrad"] for r in mine]  # displacement at 0.3 m, mm
        entry = {"panicle": key, "runs": len(mine)}
        for metric in ("ab_mse", "ab_ssim"):
            values = [r[metric] for r in mine]
            entry[f"{metric}_vs_scale"] = float(spearmanr([r["scale"] for r in mine], values)[0])
            entry[f"{metric}_vs_pose_error"] = float(spearmanr(error, values)[0])
            # within each noisy cloud: does a view with a larger own pose error score worse?
            rhos = []
            for run in runs:
                if run["scale"] > 0:
                    own = run["translation_mm"] + 0.3 * run["rotation_mrad"]
                    image = run["image_mse" if metric == "ab_mse" else "image_ssim"]
                    ok = np.isfinite(image)
                    rhos.append(spearmanr(own[ok], image[ok])[0])
            entry[f"{metric}_per_view_vs_own_error"] = float(np.mean(rhos)) if rhos else float("nan")
        spearman.append(entry)

    timing = {"views_per_run": float(np.mean([r["views"] for r in rows])),
              "points_per_run": float(np.mean([r["points"] for r in rows])),
              "wall_s_per_run": float(np.mean([r["wall_s"] for r in rows])),
              "cpu_s_per_run": float(np.mean([r["cpu_s"] for r in rows]))}

    out = args.out
    _write_csv(out / "noise.csv", rows, atomic)
    _write_csv(out / "noise_summary.csv", summary, atomic)
    _write_csv(out / "noise_spearman.csv", spearman, atomic)
    atomic.write_json(out / "noise.json", {"panicles": list(runs_by_panicle), "summary": summary, "spearman": spearman,
                                           "mse_rises_monotonically": mse_up, "ssim_falls_monotonically": ssim_down,
                                           "timing": timing, "per_ring": args.per_ring, "stride": args.stride})
    _figure(out / "noise.png", rows, summary, list(runs_by_panicle), atomic)

    print(f"\n{len(runs_by_panicle)} panicles, {len(scales)} scales x {args.repeats} draws")
    print("| scale | ab-MSE (mean +- sd over panicles) | ab-SSIM |")
    print("|---:|---:|---:|")
    for s in summary:
        print(f"| {s['scale']:g} | {s['ab_mse']:.4f} +- {s['ab_mse_sd']:.4f} | {s['ab_ssim']:.4f} +- {s['ab_ssim_sd']:.4f} |")
    print(f"ab-MSE rises monotonically: {mse_up}; ab-SSIM falls monotonically: {ssim_down}")
    print("| panicle | runs | MSE~scale | MSE~pose error | MSE per view | SSIM~scale | SSIM~pose error | SSIM per view |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for e in spearman:
        print(f"| {e['panicle']} | {e['runs']} | {e['ab_mse_vs_scale']:.3f} | {e['ab_mse_vs_pose_error']:.3f} | "
              f"{e['ab_mse_per_view_vs_own_error']:.3f} | {e['ab_ssim_vs_scale']:.3f} | {e['ab_ssim_vs_pose_error']:.3f} | "
              f"{e['ab_ssim_per_view_vs_own_error']:.3f} |")
    print(f"timing: {timing['views_per_run']:.0f} views, {timing['points_per_run']:.3g} points: "
          f"{timing['wall_s_per_run']:.1f} s wall, {timing['cpu_s_per_run']:.1f} s CPU per metric call")


def _write_csv(path: Path, rows: list[dict], atomic) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic.write_text(path, buffer.getvalue())


def _figure(path: Path, rows: list[dict], summary: list[dict], panicles: list[str], atomic) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric, label in ((axes[0], "ab_mse", "alpha-beta-MSE (gradients)"), (axes[1], "ab_ssim", "alpha-beta-SSIM (Laplacians)")):
        for p in panicles:
            mine = [r for r in rows if r["panicle"] == p]
            scales = sorted({r["scale"] for r in mine})
            ax.plot(scales, [np.mean([r[metric] for r in mine if r["scale"] == s]) for s in scales], "o-", alpha=0.5, lw=1, label=p)
        ax.errorbar([s["scale"] for s in summary], [s[metric] for s in summary], yerr=[s[metric + "_sd"] for s in summary],
                    color="k", lw=2, capsize=3, label=f"mean of {len(panicles)}")
        ax.set_xscale("symlog", linthresh=1)
        ax.set_xlabel("noise scale (x 0.4 mm, x 0.5 mrad)")
        ax.set_title(label)
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
