"""Seed network vs classical baseline on drawn ellipses, and inference time per 1440x1080 image.

Figures on DRAWN ELLIPSES (benchmarks/seed_ellipses.py), not on sorghum images: they show the
machinery works end to end and what it costs, not how well seeds are found on panicles.

    PYTHONPATH=src:benchmarks python benchmarks/bench_seeds.py --out runs/bench_seeds

1. writes a labelled folder of ``--train`` + 2 validation images and one of ``--test`` images
   (360x270, seeds at the 1440x1080 scale, 10-20 px long);
2. trains the seed network with ``phenoskel sorghum seeds train``'s code for ``--epochs``;
3. scores network (120x90 tiles and whole image) and baseline on the test images;
4. times the three on a 1440x1080 image (4x4 test images side by side), ``--repeats`` times.

Prints a table and writes ``<out>/bench.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from seed_ellipses import draw_seed_image, write_ellipse_folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/bench_seeds"))
    parser.add_argument("--train", type=int, default=10)
    parser.add_argument("--test", type=int, default=10)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--crops-per-epoch", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()

    import torch

    from phenoskel.sorghum.seed_data import find_seed_images
    from phenoskel.sorghum.seed_eval import evaluate_seeds, make_segmenter
    from phenoskel.sorghum.seed_model import load_seed_checkpoint
    from phenoskel.sorghum.seed_train import SeedTrainConfig, train_seeds

    if args.threads:
        torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    train_dir = write_ellipse_folder(args.out / "train", count=args.train + 2, first_seed=0)
    test_dir = write_ellipse_folder(args.out / "test", count=args.test, first_seed=1000)
    config = SeedTrainConfig(images=args.train, val_images=2, epochs=args.epochs, crops_per_epoch=args.crops_per_epoch)
    trained = train_seeds(find_seed_images(train_dir), args.out / "run", config=config)
    model, meta = load_seed_checkpoint(trained.checkpoint)
    test = find_seed_images(test_dir)
    rows = {}
    for label, segmenter in (
        ("network, 120x90 tiles", make_segmenter("network", model=model, meta=meta, mode="tiles")),
        ("network, whole image", make_segmenter("network", model=model, meta=meta, mode="whole")),
        ("baseline", make_segmenter("baseline")),
    ):
        result = evaluate_seeds(test, segmenter)
        s = result.scores
        rows[label] = {k: getattr(s, k) for k in ("instance_f1", "precision", "recall", "mean_iou", "count_mae", "touching_f1", "ece")}
        rows[label]["seconds_per_360x270"] = result.seconds_per_image

    # one 1440x1080 image: 4x4 drawn images side by side
    big = np.concatenate([np.concatenate([draw_seed_image(2000 + 4 * r + c)[0] for c in range(4)], axis=1) for r in range(4)], axis=0)
    assert big.shape == (1080, 1440, 3)
    for label, segmenter in (
        ("network, 120x90 tiles", make_segmenter("network", model=model, meta=meta, mode="tiles")),
        ("network, whole image", make_segmenter("network", model=model, meta=meta, mode="whole")),
        ("baseline", make_segmenter("baseline")),
    ):
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            segmenter(big)
            times.append(time.perf_counter() - start)
        rows[label]["seconds_per_1440x1080"] = float(np.median(times))

    summary = {
        "what": "drawn ellipses (benchmarks/seed_ellipses.py), not sorghum images",
        "train_images": args.train, "test_images": args.test, "epochs": args.epochs, "crops_per_epoch": args.crops_per_epoch,
        "training_minutes": trained.seconds / 60, "best_val_f1": trained.best_val_f1, "best_epoch": trained.best_epoch,
        "torch_threads": torch.get_num_threads(), "rows": rows,
    }  # fmt: skip
    (args.out / "bench.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"trained {trained.seconds / 60:.1f} min on {args.train} drawn images, best val F1 {trained.best_val_f1:.3f} (epoch {trained.best_epoch})")
    print(f"{'method':<24}{'F1':>7}{'prec':>7}{'rec':>7}{'mIoU':>7}{'cntMAE':>8}{'touchF1':>9}{'ECE':>7}{'s/1440x1080':>13}")
    for label, r in rows.items():
        print(
            f"{label:<24}{r['instance_f1']:7.3f}{r['precision']:7.3f}{r['recall']:7.3f}{r['mean_iou']:7.3f}"
            f"{r['count_mae']:8.1f}{r['touching_f1']:9.3f}{r['ece']:7.3f}{r['seconds_per_1440x1080']:13.2f}"
        )


if __name__ == "__main__":
    main()
