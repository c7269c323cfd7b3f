"""Seed network (whole image and 120x90 tiles) vs classical baseline on generated panicles.

    PYTHONPATH=src python benchmarks/bench_seed_panicles.py DATASET [DATASET ...] --out runs/bench_seed_panicles \\
        [--checkpoint src/phenoskel/data/seed_unet.pt] [--per-panicle 8] [--threads 1] [--modes whole tiles] [--scale 1]

DATASET is a dataset of panicle scans written by ``phenoskel synth panicles`` (or one scan, or a
labelled seed folder). From every panicle ``--per-panicle`` views are scored (spread over both
rings); images the checkpoint was trained or validated on are left out. For each method: F1,
precision, recall at IoU 0.5, mean IoU, count error, touching-seed F1, ECE, and the time per
image, wall and CPU (``time.process_time``; the wall time is an upper bound on a shared machine).
``--scale 2`` enlarges each view 2x before the network (``make_segmenter(scale=...)``; for 720x540 views).
Prints a table and writes ``<out>/bench.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("datasets", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_seed_panicles"))
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped seed model")
    parser.add_argument("--per-panicle", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--modes", nargs="+", default=["whole", "tiles"], choices=["whole", "tiles"])
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--scale", type=float, default=1.0, help="enlarge each view by this factor before the network")
    args = parser.parse_args()

    import numpy as np
    import torch

    from phenoskel.sorghum.seed_data import describe, find_seed_images, read_seed_pair
    from phenoskel.sorghum.seed_eval import make_segmenter
    from phenoskel.sorghum.seed_metrics import seed_scores
    from phenoskel.sorghum.seed_model import DEFAULT_CHECKPOINT, load_seed_checkpoint

    torch.set_num_threads(args.threads)
    checkpoint = args.checkpoint or DEFAULT_CHECKPOINT
    _, meta = load_seed_checkpoint(checkpoint)
    seen = set(meta.get("train_images", [])) | set(meta.get("val_images", []))
    samples = []
    for dataset in args.datasets:
        found = [s for s in find_seed_images(dataset) if s.name not in seen]
        for panicle in sorted({s.panicle for s in found}):
            views = sorted((s for s in found if s.panicle == panicle), key=lambda s: s.name)
            step = max(1, len(views) // args.per_panicle)
            samples.extend(views[::step][: args.per_panicle])
    print(f"scoring {describe(samples)} (species {sorted({s.species for s in samples})})", flush=True)
    pairs = [read_seed_pair(s) for s in samples]
    methods = {f"network, {mode}": make_segmenter("network", checkpoint=checkpoint, mode=mode, scale=args.scale) for mode in args.modes}
    if not args.no_baseline:
        methods["baseline"] = make_segmenter("baseline")
    rows = {}
    for label, segmenter in methods.items():
        segmenter(pairs[0][0])  # warm-up (first-call allocations)
        predictions, wall, cpu = [], [], []
        for image, _ in pairs:
            t, c = time.perf_counter(), time.process_time()
            predictions.append(segmenter(image))
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        truths = [t for _, t in pairs]
        s = seed_scores(truths, predictions, names=[x.name for x in samples])
        every = seed_scores(truths, predictions, min_true_area=1)
        rows[label] = {
            **{k: getattr(s, k) for k in ("instance_f1", "precision", "recall", "mean_iou", "count_mae", "count_bias", "touching_f1", "ece")},
            "instance_f1_all_true_seeds": every.instance_f1,
            "wall_s_per_image": float(np.median(wall)), "cpu_s_per_image": float(np.median(cpu)),
            "per_species_f1": _per_species(samples, truths, predictions),
        }  # fmt: skip
        r = rows[label]
        print(f"{label:<18} F1 {r['instance_f1']:.3f} (all true seeds {r['instance_f1_all_true_seeds']:.3f}) prec {r['precision']:.3f} "
              f"rec {r['recall']:.3f} mIoU {r['mean_iou']:.3f} count MAE {r['count_mae']:.1f} touching F1 {r['touching_f1']:.3f} "
              f"ECE {r['ece']:.3f}  {r['cpu_s_per_image']:.2f} s CPU, {r['wall_s_per_image']:.2f} s wall per image", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {
        "datasets": [str(d) for d in args.datasets], "checkpoint": str(checkpoint), "images": describe(samples),
        "image_names": [s.name for s in samples], "torch_threads": torch.get_num_threads(), "scale": args.scale, "rows": rows,
    }  # fmt: skip
    (args.out / "bench.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {args.out / 'bench.json'}")


def _per_species(samples, truths, predictions) -> dict[str, float]:
    from phenoskel.sorghum.seed_metrics import seed_scores

    out = {}
    for species in sorted({s.species for s in samples}):
        idx = [i for i, s in enumerate(samples) if s.species == species]
        out[species] = seed_scores([truths[i] for i in idx], [predictions[i] for i in idx]).instance_f1
    return out


if __name__ == "__main__":
    main()
