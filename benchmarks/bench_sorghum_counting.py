"""The 3D seed count, the regression and 2D vs 3D (Sec. 3.3.3, 3.6) on generated panicles, with
per-view seed centres simulated from the truth (tests/_seed_sim.py) in place of the
reconstruction pipeline.

    python benchmarks/sorghum_counting_data.py --out /work/data/counting --count 60   # the truth
    python benchmarks/bench_sorghum_counting.py --data /work/data/counting --out /tmp/counting [--noise 1 2]
        [--limit N] [--count-config '{"sigma": 0.0008, "nms_radius": 0.0015}']

Per panicle: simulated centres of all kept views (CentreNoise scaled by --noise: registration
0.4 mm + 0.5 mrad per view, detection 0.3 mm, 5 % misses, 2 % merges, 2 % false detections at
scale 1), the count, the count against the visible seeds, site precision / recall and the miss
causes. Then ``counts.csv`` (the table ``phenoskel sorghum batch`` writes, with the 2D counts of
the truth masks) and the Sec. 3.6 report of :func:`phenoskel.sorghum.regression.write_report`
into OUT/noise_<s>/, the same with the classical baseline's 2D counts into OUT/noise_<s>/baseline_2d/,
and the Fig. 3.7-3.9 figure of the first panicle.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=Path("/work/data/counting"))
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--noise", type=float, nargs="+", default=[1.0])
    parser.add_argument("--limit", type=int, default=None, help="Only the first N panicles.")
    parser.add_argument("--count-config", default="{}", help='CountConfig overrides as JSON, e.g. \'{"sigma": 0.0008}\'.')
    args = parser.parse_args()

    import pandas as pd

    from _seed_sim import CentreNoise, simulate_centres
    from phenoskel.batch import _sorghum_measured
    from phenoskel.datasets import read_panicle_truth
    from phenoskel.sorghum.count_2d import panicle_counts_2d, result_entry
    from phenoskel.sorghum.counting import CountConfig, count_seeds, plot_counting
    from phenoskel.sorghum.regression import write_report
    from phenoskel.sorghum.site_truth import MISS_CAUSES, site_truth

    folders = sorted(p for p in args.data.glob("panicle_*") if (p / "panicle_truth.npz").is_file())[: args.limit]
    measured = _sorghum_measured(args.data)
    import json

    config = CountConfig.from_dict({**CountConfig().to_dict(), **json.loads(args.count_config)})
    print(f"{len(folders)} panicles from {args.data}; count settings {config.resolved()}")
    for scale in args.noise:
        noise = CentreNoise().scaled(scale)
        out = args.out / f"noise_{scale:g}"
        (out / "baseline_2d").mkdir(parents=True, exist_ok=True)
        rows, rows_baseline, walls, cpus = [], [], [], []
        print(f"\nnoise scale {scale:g}: {noise}")
        print(f"{'panicle':<13}{'species':<18}{'seeds':>6}{'visible':>8}{'count':>7}{'err %':>7}{'P':>6}{'R vis':>7}  misses "
              + " ".join(c[:6] for c in MISS_CAUSES) + "  dup spur   s")
        for index, folder in enumerate(folders):
            truth = read_panicle_truth(folder / "panicle_truth.npz")
            sim = simulate_centres(truth, noise=noise, rng=np.random.default_rng([index, int(scale * 100)]))
            start, cpu = time.perf_counter(), time.process_time()
            result = count_seeds(sim.centres, views=sim.view, config=config)
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
            scores = site_truth(result, truth, sim.centres, detection_seed=sim.seed)
            error = 100.0 * (result.count - truth.visible_seeds) / truth.visible_seeds
            print(f"{folder.name:<13}{truth.species:<18}{truth.seed_count:>6}{truth.visible_seeds:>8}{result.count:>7}"
                  f"{error:>+7.1f}{scores.precision:>6.2f}{scores.visible_recall:>7.2f}  "
                  + " ".join(f"{scores.misses[c]:>6}" for c in MISS_CAUSES)
                  + f"  {scores.false_sites['duplicate']:>4} {scores.false_sites['spurious']:>4} {walls[-1]:>5.1f}", flush=True)
            if index == 0:
                plot_counting(result, sim.centres, out / f"counting_{folder.name}.png", truth=truth.seed_centres,
                              title=f"{folder.name} ({truth.species}), simulated centres, noise scale {scale:g}")
            views = np.load(folder / "views_2d.npz")
            names = [str(n) for n in views["names"]]
            base = {"scan": folder.name, "status": "ok", "seed_count": result.count, "error_vs_visible_pct": error,
                    "precision": scores.precision, "visible_recall": scores.visible_recall,
                    **{f"misses.{k}": v for k, v in scores.misses.items()},
                    **{f"false_sites.{k}": v for k, v in scores.false_sites.items()}, **measured.get(folder.name, {})}
            rows.append({**base, **result_entry(panicle_counts_2d(list(views["truth"]), names))})
            baseline = result_entry(panicle_counts_2d(list(views["baseline"]), names))
            baseline["count_2d_whole"] = rows[-1]["count_2d_whole"]  # whole-ness from the true masks
            rows_baseline.append({**base, **baseline})
        table = pd.DataFrame(rows)
        table.to_csv(out / "counts.csv", index=False)
        pd.DataFrame(rows_baseline).to_csv(out / "baseline_2d" / "counts.csv", index=False)
        within = np.abs(table["error_vs_visible_pct"]) <= 5.0
        print(f"\n|count - visible| <= 5 % of visible: {int(within.sum())} of {len(table)} panicles; "
              f"error vs visible median {table['error_vs_visible_pct'].median():+.1f} %, "
              f"range {table['error_vs_visible_pct'].min():+.1f} .. {table['error_vs_visible_pct'].max():+.1f} %")
        print("per species: mean error vs visible %, precision, visible recall")
        for species, group in table.groupby("truth.species"):
            print(f"  {species:<18}{len(group):>3}{group['error_vs_visible_pct'].mean():>+8.1f}{group['precision'].mean():>7.3f}"
                  f"{group['visible_recall'].mean():>7.3f}")
        print(f"count time per panicle: median {np.median(walls):.1f} s wall, {np.median(cpus):.1f} s CPU "
              f"(max {max(walls):.1f} s wall)")
        for label, folder_out, data in (("truth masks", out, table), ("classical baseline", out / "baseline_2d", pd.DataFrame(rows_baseline))):
            try:
                summary = write_report(data, folder_out)
            except ValueError as exc:
                print(f"regression ({label} 2D): refused: {exc}")
                continue
            c, w, two = summary["count"], summary["weight"], summary["count_2d"]
            if label == "truth masks":
                print(f"count vs true count: R^2 {c['r2_fit']:.3f} (test {c['r2_mean']:.3f} +- {c['r2_std']:.3f}), "
                      f"RMSE {c['rmse_mean']:.0f} seeds, {c['panicles']} panicles")
                from phenoskel.sorghum.regression import cross_validate

                seen = cross_validate(data["seed_count"].to_numpy(float), data["truth.visible_seeds"].to_numpy(float),
                                      name="count vs visible seeds")
                print(f"count vs visible seeds: R^2 {seen.r2_fit:.3f} (test {seen.r2.mean():.3f}), RMSE {seen.rmse.mean():.0f}")
                print(f"count vs seed weight: R^2 {w['r2_fit']:.3f} (test {w['r2_mean']:.3f} +- {w['r2_std']:.3f}), "
                      f"RMSE {w['rmse_mean']:.1f} g")
            if "skipped" in two:
                from phenoskel.sorghum.count_2d import compare_2d_3d

                every = compare_2d_3d(data, require_whole=False).to_dict()
                print(f"2D vs 3D ({label} 2D counts), all {every['panicles']} panicles (heads cut by the image edge "
                      f"included, not the thesis's rule): test R^2 3D {every['three_d']['r2_mean']:.3f}, "
                      f"2D {every['two_d']['r2_mean']:.3f} (gain {every['r2_gain_3d_over_2d']:+.3f}); spread median "
                      f"{100 * every['spread_median']:.0f} %")
                print(f"2D vs 3D ({label}): skipped: {two['skipped']}")
            else:
                print(f"2D vs 3D ({label} 2D counts), {two['panicles']} panicles whole in four views: "
                      f"test R^2 3D {two['three_d']['r2_mean']:.3f}, 2D {two['two_d']['r2_mean']:.3f} "
                      f"(gain {two['r2_gain_3d_over_2d']:+.3f}); fit R^2 3D {two['three_d']['r2_fit']:.3f}, "
                      f"2D {two['two_d']['r2_fit']:.3f}, four views {two['four_views']['r2_fit']:.3f}; "
                      f"spread of the four 2D estimates median {100 * two['spread_median']:.0f} %, max {100 * two['spread_max']:.0f} %")


if __name__ == "__main__":
    main()
