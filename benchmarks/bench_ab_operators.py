"""Why gradient-MSE and Laplacian-SSIM: the patch-comparison sweep of Sec. 3.4 (Fig. 3.11, 3.13).

Every combination the thesis tried, RGB / grey x normalised / raw x intensity / gradient /
Laplacian, each compared by MSE and by SSIM, is computed on the (alpha, beta) patch pairs of
the pose-noise runs of bench_ab_noise.py (true depth fused at poses perturbed at each noise
scale, true seed masks; run that first with the same ``--out``, or pass the panicles here and
the runs are made). lambda samples the same seeds at every scale, so pair k of one scale and
pair k of another are the same seed: the responses are paired.

For each variant (12 comparisons x 2 measures), per panicle:

- ``rho``: Spearman rank correlation of the run's mean score with the noise scale, signed so
  that +1 means "worse with more noise" at every step (MSE up, SSIM down);
- ``monotone``: panicles whose mean score worsens at every step of the scales;
- ``worse@1``, ``worse@2``: fraction of seeds whose score is worse at scale 1 (2) than at 0;
- ``effect@2``: (mean at scale 2 - mean at 0) / the seeds' standard deviation at 0, signed as
  rho: the response to small noise against the seed-to-seed spread.

    PYTHONPATH=src:benchmarks python benchmarks/bench_ab_operators.py --out runs/bench_ab

Prints the table (sorted by effect@2) and writes ``<out>/operators.csv``,
``<out>/operators_patches.png`` (example pairs with their scores, Fig. 3.13) and
``<out>/operators_ops.png`` (the operator images of one pair, Fig. 3.11).
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
from pathlib import Path

import numpy as np

from ab_common import load_panicle, noise_run, panicle_folders


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", nargs="*", type=Path, help="dataset or panicle folders (runs are made when not cached)")
    parser.add_argument("--scales", default="0,1,2,4,8,16")
    parser.add_argument("--pairs", type=int, default=300, help="seed pairs per run scored in every variant (same seeds at every scale)")
    parser.add_argument("--per-ring", type=int, default=43)
    parser.add_argument("--stride", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/bench_ab"))
    args = parser.parse_args()

    from scipy.stats import spearmanr

    from phenoskel import atomic
    from phenoskel.sorghum.ab_metrics import COLOURS, MEASURES, OPERATORS, ABConfig, patch_score

    scales = [float(s) for s in args.scales.split(",")]
    runs = _runs(args, scales)  # {panicle: {scale: run}}
    variants = [(c, n, o, m) for m in MEASURES for c, n, o in itertools.product(COLOURS, (True, False), OPERATORS)]
    scores = {}  # (panicle, variant) -> (scales, pairs) array
    for panicle, by_scale in runs.items():
        pairs = min(len(by_scale[s]["real"]) for s in scales)
        pick = np.random.default_rng(args.seed).choice(pairs, size=min(args.pairs, pairs), replace=False)
        for variant in variants:
            colour, normalise, operator, measure = variant
            table = np.empty((len(scales), len(pick)))
            for a, s in enumerate(scales):
                run = by_scale[s]
                for b, k in enumerate(pick):
                    table[a, b] = patch_score(run["rendered"][k], run["real"][k], colour=colour, normalise=normalise,
                                              operator=operator, measure=measure, mask=run["circle"])
            scores[panicle, variant] = table
        print(f"{panicle}: {len(pick)} pairs x {len(scales)} scales x {len(variants)} variants", flush=True)

    rows = []
    for variant in variants:
        colour, normalise, operator, measure = variant
        sign = 1.0 if measure == "mse" else -1.0  # +: worse
        rho, monotone, worse1, worse2, effect2 = [], 0, [], [], []
        for panicle in runs:
            table = sign * scores[panicle, variant]
            means = table.mean(axis=1)
            rho.append(spearmanr(scales, means)[0])
            monotone += int(np.all(np.diff(means) > 0))
            if 1.0 in scales:
                worse1.append(np.mean(table[scales.index(1.0)] > table[0]))
            if 2.0 in scales:
                worse2.append(np.mean(table[scales.index(2.0)] > table[0]))
                spread = table[0].std()
                effect2.append((means[scales.index(2.0)] - means[0]) / spread if spread > 0 else np.nan)
        rows.append({"measure": measure, "colour": colour, "normalised": normalise, "operator": operator,
                     "thesis_choice": (colour, normalise) == ("grey", True) and (operator, measure) in (("gradient", "mse"), ("laplacian", "ssim")),
                     "panicles": len(runs), "rho": float(np.mean(rho)), "monotone": monotone,
                     "worse@1": float(np.mean(worse1)) if worse1 else float("nan"),
                     "worse@2": float(np.mean(worse2)) if worse2 else float("nan"),
                     "effect@2": float(np.nanmean(effect2)) if effect2 else float("nan"),
                     **{f"mean@{s:g}": float(np.mean([scores[p, variant][a].mean() for p in runs])) for a, s in enumerate(scales)}})
    rows.sort(key=lambda r: (r["measure"], -r["effect@2"]))

    out = args.out
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic.write_text(out / "operators.csv", buffer.getvalue())
    print(f"\n{len(runs)} panicles ({', '.join(runs)}), scales {args.scales}")
    print("| measure | colour | normalised | operator | rho | monotone | worse@1 | worse@2 | effect@2 | thesis |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['measure']} | {r['colour']} | {'yes' if r['normalised'] else 'no'} | {r['operator']} | {r['rho']:.3f} | "
              f"{r['monotone']}/{r['panicles']} | {r['worse@1']:.3f} | {r['worse@2']:.3f} | {r['effect@2']:.3f} | "
              f"{'**chosen**' if r['thesis_choice'] else ''} |")
    first = next(iter(runs.values()))
    _patch_figure(out / "operators_patches.png", first, scales, atomic, ABConfig())
    _operator_figure(out / "operators_ops.png", first, scales, atomic)


def _runs(args, scales: list[float]) -> dict:
    from phenoskel.sorghum.ab_metrics import ABConfig

    runs: dict = {}
    cache = args.out / "runs"
    if args.data:
        for folder in panicle_folders(args.data):
            panicle = load_panicle(folder, per_ring=args.per_ring, stride=args.stride)
            runs[f"{folder.parent.name}/{folder.name}"] = {
                s: noise_run(panicle, s, 0, config=ABConfig(keep_patches=True), seed=args.seed, cache=cache / folder.parent.name)
                for s in scales}
        return runs
    for path in sorted(cache.glob("*/*_s0_r0.npz")):
        name = path.name[: -len("_s0_r0.npz")]  # <panicle>_v<views>_st<stride>
        files = {s: path.parent / f"{name}_s{s:g}_r0.npz" for s in scales}
        if all(f.is_file() for f in files.values()):
            runs[f"{path.parent.name}/{name.rsplit('_v', 1)[0]}"] = {s: dict(np.load(f)) for s, f in files.items()}
    if not runs:
        raise SystemExit(f"no cached runs with all scales {scales} under {cache}: run bench_ab_noise.py first or pass panicles")
    return runs


def _patch_figure(path: Path, by_scale: dict, scales: list[float], atomic, config) -> None:
    """Fig. 3.13: image patch | render at a few scales, with the chosen metrics' scores."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    show = [s for s in (0.0, 2.0, 8.0, 16.0) if s in by_scale] or scales[:3]
    base = by_scale[scales[0]]
    seeds = np.linspace(0, len(base["real"]) - 1, 4).astype(int)
    fig, axes = plt.subplots(len(seeds), 1 + len(show), figsize=(2.0 * (1 + len(show)), 2.2 * len(seeds)))
    for row, k in enumerate(seeds):
        axes[row, 0].imshow(base["real"][k])
        axes[row, 0].set_title(f"image, view {int(base['seed_view'][k])}", fontsize=7)
        for col, s in enumerate(show, start=1):
            run = by_scale[s]
            axes[row, col].imshow(run["rendered"][k])
            axes[row, col].set_title(f"scale {s:g}: MSE {run['seed_mse'][k]:.4f}\nSSIM {run['seed_ssim'][k]:.3f}", fontsize=7)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.suptitle("alpha (image) and beta (cone render) patches; grey-normalised gradient MSE, Laplacian SSIM", fontsize=8)
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=110)
    plt.close(fig)


def _operator_figure(path: Path, by_scale: dict, scales: list[float], atomic) -> None:
    """Fig. 3.11: one pair through the operators (grey normalised)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel.sorghum.ab_metrics import patch_operator

    run = by_scale[scales[0]]
    k = len(run["real"]) // 2
    circle = run["circle"]
    fig, axes = plt.subplots(2, 5, figsize=(11, 4.6))
    for row, (label, patch) in enumerate((("image", run["real"][k]), ("render", run["rendered"][k]))):
        raw = patch_operator(patch, colour="grey", normalise=False, operator="intensity", mask=circle)[:, :, 0, 0]
        norm = patch_operator(patch, colour="grey", normalise=True, operator="intensity", mask=circle)[:, :, 0, 0]
        grad = patch_operator(patch, colour="grey", normalise=True, operator="gradient", mask=circle)[:, :, 0]
        lap = patch_operator(patch, colour="grey", normalise=True, operator="laplacian", mask=circle)[:, :, 0, 0]
        for col, (title, image, cmap) in enumerate((("RGB", patch, None), ("grey", raw, "gray"), ("grey normalised", norm, "gray"),
                                                    ("|gradient|", np.hypot(grad[..., 0], grad[..., 1]), "magma"),
                                                    ("Laplacian", lap, "coolwarm"))):
            axes[row, col].imshow(image if cmap is None else np.where(circle, image, np.nan), cmap=cmap)
            axes[row, col].set_title(f"{label}: {title}", fontsize=8)
            axes[row, col].set_axis_off()
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
