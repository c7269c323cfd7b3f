"""Data-size sweep of the seed network: F1 against the number of labelled training images.

    PYTHONPATH=src:benchmarks python benchmarks/bench_seed_sweep.py DATASET --out runs/seed_sweep \\
        [--sizes 2 5 10 50] [--holdout species panicle] [--epochs 30] [--max-test 40] [--val-every 1] [--width 8]

DATASET is a labelled seed folder or a dataset of panicle scans (docs/sorghum_seeds.md). For
each hold-out kind, whole species (or whole panicles) are set aside as the test set
(:func:`phenoskel.sorghum.seed_data.held_out_split`); for each size ``n`` the network is
trained on ``n`` images spread over the remaining species (plus 2 validation images) and
scored on at most ``--max-test`` test images (spread over the held-out groups), next to the
classical baseline on the same images. Prints a table and writes ``<out>/sweep.json`` and
``<out>/sweep.png``; each run's checkpoint stays in ``<out>/<holdout>_<n>/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--out", type=Path, default=Path("runs/seed_sweep"))
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 5, 10, 50])
    parser.add_argument("--holdout", nargs="+", default=["species", "panicle"], choices=["species", "panicle"])
    parser.add_argument("--fraction", type=float, default=0.2, help="share of species / panicles held out")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--crops-per-epoch", type=int, default=128)
    parser.add_argument("--val-every", type=int, default=1, help="validate every N epochs")
    parser.add_argument("--width", type=int, default=8, help="UNet width")
    parser.add_argument("--contact-weight", type=float, default=0.0)
    parser.add_argument("--max-test", type=int, default=40)
    parser.add_argument("--mode", default="whole", choices=["tiles", "whole"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)

    from phenoskel.sorghum.seed_data import describe, find_seed_images, held_out_split, spread_over_species
    from phenoskel.sorghum.seed_eval import evaluate_seeds, make_segmenter
    from phenoskel.sorghum.seed_model import load_seed_checkpoint
    from phenoskel.sorghum.seed_train import SeedTrainConfig, train_seeds

    samples = find_seed_images(args.dataset)
    print(f"{args.dataset}: {describe(samples)}")
    base_config = SeedTrainConfig(
        epochs=args.epochs, crops_per_epoch=args.crops_per_epoch, val_every=args.val_every, width=args.width,
        contact_weight=args.contact_weight, seed=args.seed, split_seed=args.seed, device=args.device,
    )  # fmt: skip
    rows = []
    for by in args.holdout:
        split = held_out_split(samples, by=by, fraction=args.fraction, seed=args.seed)
        test = spread_over_species(split.test, args.max_test, seed=args.seed)
        baseline = evaluate_seeds(test, make_segmenter("baseline")).scores
        print(f"held out {by}: {split.held_out}; pool {describe(split.pool)}; test {describe(test)}", flush=True)
        for n in args.sizes:
            if n + 1 > len(split.pool):
                print(f"  n={n}: skipped, the pool has {len(split.pool)} images")
                continue
            config = dataclasses.replace(base_config, images=n, val_images=min(2, len(split.pool) - n))
            cpu = time.process_time()
            trained = train_seeds(split.pool, args.out / f"{by}_{n}", config=config, progress=False)
            cpu = time.process_time() - cpu
            model, meta = load_seed_checkpoint(trained.checkpoint, device=args.device)
            scores = evaluate_seeds(test, make_segmenter("network", model=model, meta=meta, mode=args.mode)).scores
            row = {
                "holdout": by, "held_out": split.held_out, "images": n, "test_images": len(test),
                "instance_f1": scores.instance_f1, "precision": scores.precision, "recall": scores.recall,
                "mean_iou": scores.mean_iou, "count_mae": scores.count_mae, "touching_f1": scores.touching_f1, "ece": scores.ece,
                "baseline_f1": baseline.instance_f1, "baseline_count_mae": baseline.count_mae, "baseline_touching_f1": baseline.touching_f1,
                "training_minutes": trained.seconds / 60, "training_cpu_minutes": cpu / 60,
                "best_epoch": trained.best_epoch, "epochs": config.epochs,
            }  # fmt: skip
            rows.append(row)
            _write(args, base_config, rows)  # after every run, so a cut sweep keeps its rows
            print(f"  n={n:>3}  F1 {row['instance_f1']:.3f}  count MAE {row['count_mae']:.1f}  touching F1 {row['touching_f1']:.3f}  ECE {row['ece']:.3f}  (baseline F1 {row['baseline_f1']:.3f}; {cpu / 60:.1f} CPU min)", flush=True)
    _write(args, base_config, rows)
    _plot(rows, args.out / "sweep.png")
    print(f"wrote {args.out / 'sweep.json'} and {args.out / 'sweep.png'}")


def _write(args, base_config, rows: list[dict]) -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps({"dataset": str(args.dataset), "config": base_config.to_dict(), "rows": rows}, indent=2) + "\n")


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for k, by in enumerate(sorted({r["holdout"] for r in rows})):
        mine = sorted((r for r in rows if r["holdout"] == by), key=lambda r: r["images"])
        ax.plot([r["images"] for r in mine], [r["instance_f1"] for r in mine], "o-", color=f"C{k}", label=f"network, held-out {by}")
        ax.axhline(mine[0]["baseline_f1"], color=f"C{k}", ls="--", lw=1, label=f"baseline, held-out {by}")
    ax.set(xscale="log", xlabel="labelled training images", ylabel="instance F1 at IoU 0.5", ylim=(0, 1))
    sizes = sorted({r["images"] for r in rows})
    ax.set_xticks(sizes, [str(n) for n in sizes])  # the sizes run, not log-scale powers of ten
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=120)


if __name__ == "__main__":
    main()
