"""Ablations of the panicle reconstruction over several panicles (Sec. 3.5, Fig. 3.14).

Runs the reconstruction of :mod:`phenoskel.sorghum.pipeline` on each panicle scan with every
ablation and prints one row per (panicle, ablation): alpha-beta-MSE and -SSIM, the median
pose error of the kept views against the truth (after one rigid alignment of the whole set),
the seed-centre scatter, and the CPU seconds. Each scan is read, segmented and matched by
stereo once (:func:`prepare_panicle`); the ablations share that, and ``no-final-opt`` and
``full-cloud-icp`` take over the mask shifts / pairwise ICP of ``none`` where they would compute
the same (``reconstruct_panicle(reuse=)``). Every scan is prepared first, then each ablation
runs on all of them, so a run cut short leaves whole ablations. ``cpu_s`` of a row is what the ablation costs on
its own: load, the shared stages and its own stages, the taken-over ones at their measured CPU.

At the end: per ablation the mean over panicles with its 95 % confidence interval
(Student t), the Spearman rank correlation of each metric with the true pose error over all
(panicle, ablation) runs and within each panicle, the CPU seconds per stage, and optionally a
figure (mean and CI per ablation, one point per panicle).

``--prior-weights`` also runs ``none`` with kinematic prior edges in the pose graph
(``SeedRegistrationConfig.prior_weight``) at each weight, on the pairwise ICP of ``none``.

    python benchmarks/bench_sorghum_reconstruction.py SCAN [SCAN ...] [--seeds model]
        [--ablations none,no-shift,...] [--spacing 0.05] [--json rows.json] [--figure fig.png]
        [--prior-weights 1e-7,1e-6]
    python benchmarks/bench_sorghum_reconstruction.py --from-json rows.json [more.json ...] --figure fig.png
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

METRICS = (("ab_mse", "alpha-beta-MSE"), ("ab_ssim", "alpha-beta-SSIM"), ("pose_error_mm_median", "pose error, mm"),
           ("rotation_mrad_median", "rotation error, mrad"), ("seed_scatter_mm_median", "seed-centre scatter, mm"),
           ("cpu_s", "CPU s"))
TRUTH_KEYS = ("pose_error_mm_median", "rotation_mrad_median", "pose_error_mm_mean", "rotation_mrad_mean",
              "prior_pose_error_mm_median", "prior_rotation_mrad_median", "seed_scatter_mm_median",
              "seed_scatter_prior_mm_median")
LEVER_M = 0.3  # displacement at the panicle of a rotation error: the ring's 0.34 m, as bench_ab_noise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scans", nargs="*")
    parser.add_argument("--seeds", default="model")
    parser.add_argument("--ablations", default="none,no-shift,no-final-opt,full-cloud-icp,kinematics",
                        help="in this order; may hold prior=W entries (none with prior edges of weight W)")
    parser.add_argument("--spacing", type=float, default=0.05)
    parser.add_argument("--prior-weights", default="", help="comma-separated prior_weight values to try on 'none'")
    parser.add_argument("--json", default=None, help="write the rows to this JSON file (after every row)")
    parser.add_argument("--from-json", nargs="+", default=None,
                        help="summarise the rows of earlier --json files instead of running")
    parser.add_argument("--figure", default=None, help="write the ablation figure (PNG) here")
    parser.add_argument("--title", default="", help="figure title suffix (e.g. the resolution)")
    args = parser.parse_args()
    if args.from_json:
        rows = []
        for name in args.from_json:
            with open(name) as f:
                rows += json.load(f)
    else:
        rows = run(args)
    summary = summarise(rows)
    print_summary(summary)
    if args.figure:
        figure(rows, summary, args.figure, title=args.title)


def run(args) -> list[dict]:
    from phenoskel.sorghum.pipeline import SorghumConfig, load_panicle_scan, prepare_panicle, reconstruct_panicle

    config = SorghumConfig(seeds=args.seeds, figures=False)
    config = dataclasses.replace(config, views=dataclasses.replace(config.views, spacing=args.spacing))
    ablations = args.ablations.split(",")
    weights = [float(w) for w in args.prior_weights.split(",") if w]
    rows = []
    print(f"{'scan':<14}{'ablation':<22}{'views':>6}{'ab_mse':>8}{'ab_ssim':>8}{'pose mm':>8}{'mrad':>7}"
          f"{'scatter':>8}{'cpu s':>7}{'own cpu':>8}  stages (CPU s)")
    # every scan prepared first, then each ablation on all scans: a run cut short has whole ablations
    scans = []
    for path in args.scans:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        scan = load_panicle_scan(path, config.views)
        load = (time.perf_counter() - wall0, time.process_time() - cpu0)
        scans.append((path, load, prepare_panicle(scan, config), {}))
    # prior=W entries may also stand in --ablations, to run them before the costly ablations
    for ablation in ablations + [f"prior={w:g}" for w in weights if f"prior={w:g}" not in ablations]:
        for path, load, prepared, done in scans:
            run_config, reuse = config, None
            if ablation.startswith("prior="):
                reuse = done.get("none")
                registration = dataclasses.replace(config.registration, prior_weight=float(ablation[6:]))
                run_config = dataclasses.replace(config, registration=registration, ablation="none")
            elif ablation in ("no-final-opt", "full-cloud-icp"):
                run_config, reuse = dataclasses.replace(config, ablation=ablation), done.get("none")
            else:
                run_config = dataclasses.replace(config, ablation=ablation)
            cpu = time.process_time()
            result = reconstruct_panicle(prepared, run_config, reuse=reuse)
            own_cpu = time.process_time() - cpu
            if ablation == "none":
                done[ablation] = result
            rows.append(_row(path, ablation, result, load, own_cpu))
            _print_row(rows[-1])
            if args.json:
                with open(args.json, "w") as f:
                    json.dump(rows, f, indent=1)
    return rows


def _row(path, ablation, result, load, own_cpu) -> dict:
    truth = result.result.get("truth", {})
    cpu = {"load": load[1], **result.cpu_timings}
    cpu["total"] = cpu["total"] + load[1]
    wall = {"load": load[0], **result.timings}
    wall["total"] = wall["total"] + load[0]
    row = {"scan": path, "panicle": result.scan, "ablation": ablation, "views": len(result.view_names),
           "resolution": list(result.views[0].labels.shape[::-1]), "seeds": result.seeds_source,
           "ab_mse": result.result["ab_mse"], "ab_ssim": result.result["ab_ssim"],
           "cpu_s": cpu["total"], "wall_s": wall["total"], "own_cpu_s": own_cpu,
           "cpu_stages": cpu, "wall_stages": wall, "reused": result.result.get("timings_reused", []),
           "shift_prior": result.result.get("shift_prior"), "registration": result.result.get("registration"),
           **{k: truth.get(k) for k in TRUTH_KEYS}}
    return row


def _print_row(row: dict) -> None:
    stages = " ".join(f"{k} {v:.1f}" for k, v in row["cpu_stages"].items() if k != "total")
    print(f"{row['panicle']:<14}{row['ablation']:<22}{row['views']:>6}{_f(row['ab_mse'], 4):>8}{_f(row['ab_ssim'], 4):>8}"
          f"{_f(row['pose_error_mm_median']):>8}{_f(row['rotation_mrad_median']):>7}"
          f"{_f(row['seed_scatter_mm_median']):>8}{row['cpu_s']:>7.0f}{row['own_cpu_s']:>8.0f}  {stages}", flush=True)


def pose_error(row: dict) -> float:
    """A run's true pose error as one number: median translation + LEVER_M x median rotation, mm."""
    return row["pose_error_mm_median"] + LEVER_M * row["rotation_mrad_median"]


def summarise(rows: list[dict]) -> dict:
    """Means with 95 % CIs per ablation, rank correlations of the metrics with the true pose error."""
    from scipy.stats import spearmanr

    from phenoskel.sorghum.ab_metrics import mean_confidence_interval

    ablations = list(dict.fromkeys(r["ablation"] for r in rows))
    table = {}
    for ablation in ablations:
        mine = [r for r in rows if r["ablation"] == ablation]
        table[ablation] = {key: mean_confidence_interval([r[key] for r in mine]) for key, _ in METRICS}
    # paired by panicle: ablation minus ours, which the spread between panicles does not blur
    ours = {r["panicle"]: r for r in rows if r["ablation"] == "none"}
    paired = {}
    for ablation in ablations:
        mine = [r for r in rows if r["ablation"] == ablation and r["panicle"] in ours]
        paired[ablation] = {key: mean_confidence_interval([r[key] - ours[r["panicle"]][key] for r in mine])
                            for key, _ in METRICS}
    main = [r for r in rows if not r["ablation"].startswith("prior=") and r["pose_error_mm_median"] is not None]
    correlation = {}
    for key in ("ab_mse", "ab_ssim", "seed_scatter_mm_median"):
        entry = {}
        for name, target in (("pose", pose_error), ("translation", lambda r: r["pose_error_mm_median"]),
                             ("rotation", lambda r: r["rotation_mrad_median"])):
            entry[f"pooled_vs_{name}"] = float(spearmanr([target(r) for r in main], [r[key] for r in main])[0])
            within = []
            for panicle in dict.fromkeys(r["panicle"] for r in main):
                mine = [r for r in main if r["panicle"] == panicle]
                if len(mine) > 2:
                    within.append(float(spearmanr([target(r) for r in mine], [r[key] for r in mine])[0]))
            entry[f"within_vs_{name}"] = within
        correlation[key] = entry
    stages = {}
    for ablation in ablations:
        mine = [r for r in rows if r["ablation"] == ablation]
        keys = dict.fromkeys(k for r in mine for k in r["cpu_stages"])
        stages[ablation] = {k: float(np.mean([r["cpu_stages"].get(k, 0.0) for r in mine])) for k in keys}
    return {"table": table, "paired": paired, "correlation": correlation, "cpu_stages": stages, "runs": len(main),
            "panicles": len({r["panicle"] for r in rows})}


def _print_rows(rows: dict, *, signed: bool) -> None:
    sign = "+" if signed else ""
    for ablation, entry in rows.items():
        cells = []
        for key, _ in METRICS:
            mean, low, high, n = entry[key]
            digits = 4 if key.startswith("ab_") else 0 if key == "cpu_s" else 2
            cells.append(f"{mean:{sign}.{digits}f} [{low:{sign}.{digits}f}, {high:{sign}.{digits}f}]")
        print(f"| `{ablation}` | {entry['ab_mse'][3]} | " + " | ".join(cells) + " |")


def print_summary(summary: dict) -> None:
    print(f"\nmean [95 % CI] over {summary['panicles']} panicles")
    print("| ablation | n | " + " | ".join(label for _, label in METRICS) + " |")
    print("|---|---:|" + "---:|" * len(METRICS))
    _print_rows(summary["table"], signed=False)
    print("\nablation minus ours, paired by panicle: mean [95 % CI]")
    _print_rows(summary["paired"], signed=True)
    print(f"\nSpearman over {summary['runs']} runs (pooled) and within each panicle (over its ablations)")
    for key, entry in summary["correlation"].items():
        parts = []
        for name in ("pose", "translation", "rotation"):
            within = entry[f"within_vs_{name}"]
            parts.append(f"{name}: pooled {entry[f'pooled_vs_{name}']:+.3f}, within mean "
                         f"{np.mean(within) if within else float('nan'):+.3f} ({', '.join(f'{w:+.2f}' for w in within)})")
        print(f"{key}: " + "; ".join(parts))
    print("\nCPU s per stage (mean over panicles)")
    for ablation, stages in summary["cpu_stages"].items():
        print(f"{ablation:<22}" + " ".join(f"{k} {v:.1f}" for k, v in stages.items()))


def figure(rows: list[dict], summary: dict, path: str, *, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    ablations = [a for a in summary["table"] if not a.startswith("prior=")]
    panicles = list(dict.fromkeys(r["panicle"] for r in rows))
    colours = plt.cm.tab10(np.arange(len(panicles)) % 10)
    keys = [k for k, _ in METRICS if k != "cpu_s"]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.3 * len(keys), 3.8))
    for ax, key in zip(axes, keys):
        for x, ablation in enumerate(ablations):
            mean, low, high, n = summary["table"][ablation][key]
            ax.errorbar([x], [mean], yerr=[[mean - low], [high - mean]] if n > 1 else None, fmt="s", color="k",
                        capsize=4, zorder=3)
            for c, panicle in zip(colours, panicles):
                values = [r[key] for r in rows if r["ablation"] == ablation and r["panicle"] == panicle]
                ax.scatter(x + np.linspace(-0.25, 0.25, len(panicles))[panicles.index(panicle)] * np.ones(len(values)),
                           values, s=12, color=c, alpha=0.8, zorder=2,
                           label=panicle if (x == 0 and ax is axes[0]) else None)
        ax.set_xticks(range(len(ablations)), ablations, rotation=40, ha="right", fontsize=8)
        ax.set_title(dict(METRICS)[key], fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, loc="best")
    fig.suptitle(f"Ablations: mean and 95 % CI over {len(panicles)} panicles, one point per panicle {title}",
                 fontsize=10)
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=90, format="png")


def _f(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


if __name__ == "__main__":
    main()
