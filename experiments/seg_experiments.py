"""Reproduce the cane-segmentation results of thesis Ch. 4 on generated vines.

Two steps::

    # 1. a labelled set: left images + class maps of generated, rendered vines
    python experiments/seg_experiments.py make-data --out data/generated/seg_vines --vines 36
    #    (the test vines again at the sensor's full size, for Fig. 4.8 with multi-pixel canes:
    #    make-data --out data/generated/seg_vines_test4x --scale 4 --vine-seeds 1033, then
    #    phenoskel seg eval data/generated/seg_vines_test4x --split all)

    # 2. Fig. 4.5 (four models), Fig. 4.7 (augmentation ablation), Table 4.1 (per-class F1 of
    #    the best model) and Fig. 4.8 (dilation for precision); JSON + PNG under --out
    python experiments/seg_experiments.py run --data data/generated/seg_vines --out results/seg

``run`` trains every network of the comparisons with the same short CPU schedule
(``--epochs``); Table 4.1 and Fig. 4.8 use ``--final-run``, a finished run of the default
config (the one that produced the shipped checkpoint), or else the best comparison run. All
numbers are on the test split (10 % of the images, by vine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from phenoskel.segmentation import CANE, CLASS_NAMES
from phenoskel.segmentation.augment import AugmentConfig
from phenoskel.segmentation.data import find_labelled_images, split_by_vine
from phenoskel.segmentation.dilation import dilation_sweep, plot_dilation_sweep, rows_to_dicts
from phenoskel.segmentation.infer import predict_labelled
from phenoskel.atomic import write_json
from phenoskel.segmentation.metrics import save_figure, segmentation_scores, write_scores
from phenoskel.segmentation.train import TrainConfig, load_checkpoint, train

MODEL_WIDTHS = {"unet": 8, "fcn": 8, "bisenet": 8, "segformer": 16}  # ~0.3-0.5 M parameters each
ABLATIONS = {  # Fig. 4.7: none, one augmentation at a time, all geometric (the default)
    "none": AugmentConfig.none(),
    "rotation": dataclasses.replace(AugmentConfig.none(), rotation=True),
    "resize": dataclasses.replace(AugmentConfig.none(), resize=True),
    "cutout": dataclasses.replace(AugmentConfig.none(), cutout=True),
    "photometric": dataclasses.replace(AugmentConfig.none(), photometric=True),
    "geometric": AugmentConfig(),
}


def make_data(out: Path, *, vines: int, positions: int, seed: int, scale: int = 1, vine_seeds: list[int] | None = None) -> None:
    """Render ``vines`` generated vines and write images/ + labels/ (left camera of each frame).

    ``scale`` multiplies the default 612 x 512 image size (2: 1224 x 1024, 4: the sensor's
    2448 x 2048). ``vine_seeds`` renders exactly those vines instead of seeds ``seed`` ..
    ``seed + vines - 1``; each keeps the lighting it has in the full set, so a test split can be
    rendered again at a higher resolution.
    """
    import cv2

    from phenoskel.progress import track
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine

    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    base = SliderRigConfig()
    rig = SliderRigConfig(positions=positions, width=base.width * scale, height=base.height * scale)
    offsets = range(vines) if vine_seeds is None else [v - seed for v in vine_seeds]
    for i in track(offsets, what="rendering vines"):
        name = f"vine{seed + i:04d}"
        if len(list((out / "labels").glob(f"{name}_*.png"))) == 2 * positions:
            continue  # already rendered by an earlier, interrupted call
        lighting = "day" if i % 3 == 2 else "night"  # Fig. 4.3: mostly flash at night, some daylight
        scan = scan_vine(generate_vine(seed=seed + i), rig, seed=seed + i, lighting=lighting, name=name)
        for frame in scan.frames:
            cv2.imwrite(str(out / "images" / f"{name}_{frame.name}.png"), cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(out / "labels" / f"{name}_{frame.name}.png"), frame.class_map)
    write_json(out / "generation.json", {"vines": vines, "vine_seeds": vine_seeds, "positions": positions, "seed": seed, "scale": scale, "rig": dataclasses.asdict(rig)})


def run(
    data: Path, out: Path, *, epochs: int, crops_per_epoch: int, augment_crops_per_epoch: int, final_run: Path | None, parts: set[str],
    val_every: int = 1,
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    samples = find_labelled_images(data)
    base = TrainConfig(epochs=epochs, crops_per_epoch=crops_per_epoch, val_every=val_every)
    split = split_by_vine(samples, fractions=base.split_fractions, seed=base.split_seed)
    print(f"{len(samples)} images: {len(split.train)} train / {len(split.val)} val / {len(split.test)} test")
    cache: dict[str, dict] = {}

    def test_scores(name: str, run_dir: Path) -> dict:
        model, meta = load_checkpoint(run_dir / "model.pt")
        config = TrainConfig.from_dict(meta["train_config"])
        truths, predictions = predict_labelled(model, split.test, tile=config.val_tile, overlap=config.val_overlap)
        scores = segmentation_scores(truths, predictions)
        write_scores(scores, run_dir, stem="scores_test")
        history = json.loads((run_dir / "history.json").read_text())
        print(f"{name:>24}: test macro-F1 {scores.macro_f1:.3f}, cane F1 {scores.f1[CANE]:.3f}")
        cache[name] = {"truths": truths, "predictions": predictions}
        return {"name": name, "config": meta["train_config"], "best_epoch": history["best"]["epoch"], "test": scores.to_dict()}

    def train_and_test(name: str, config: TrainConfig) -> dict:
        run_dir = out / "runs" / name
        start = time.time()
        train(samples, run_dir, config=config)  # resumes / skips a finished run
        return {**test_scores(name, run_dir), "minutes": (time.time() - start) / 60}

    results_by_name: dict[str, dict] = {}
    if "models" in parts or "augment" in parts:
        results_by_name["unet"] = train_and_test("unet", dataclasses.replace(base, model="unet", width=MODEL_WIDTHS["unet"]))
    if "models" in parts:
        for name in ("fcn", "bisenet", "segformer"):
            results_by_name[name] = train_and_test(name, dataclasses.replace(base, model=name, width=MODEL_WIDTHS[name]))
        results = [results_by_name[n] for n in ("unet", "fcn", "bisenet", "segformer")]
        write_json(out / "fig4_5_models.json", {"epochs": epochs, "crops_per_epoch": crops_per_epoch, "results": results})
        _bar_chart(results, out / "fig4_5_models.png", title=f"Fig. 4.5: the four models, {epochs} epochs (test split)")
    if "augment" in parts:
        results = []
        ablation_base = dataclasses.replace(base, crops_per_epoch=augment_crops_per_epoch)
        for name, augment in ABLATIONS.items():
            if name == "geometric" and ablation_base == base:  # the default, already trained as "unet"
                results.append({**results_by_name["unet"], "name": name})
                continue
            results.append({**train_and_test(f"augment_{name}", dataclasses.replace(ablation_base, augment=augment)), "name": name})
            write_json(out / "fig4_7_augmentations.json", {"epochs": epochs, "crops_per_epoch": augment_crops_per_epoch, "results": results})
        _bar_chart(results, out / "fig4_7_augmentations.png", title=f"Fig. 4.7: UNet augmentations, {epochs} epochs of {augment_crops_per_epoch} crops (test split)")
    if final_run is not None:
        results_by_name["final"] = test_scores("final", final_run)
    if not results_by_name:
        return
    best_name = "final" if final_run is not None else max(results_by_name, key=lambda n: results_by_name[n]["test"]["macro_f1"])
    best = results_by_name[best_name]
    table = {"run": best_name, "class_names": list(CLASS_NAMES), **{k: best["test"][k] for k in ("f1", "precision", "recall", "macro_f1")}}
    write_json(out / "table4_1_per_class_f1.json", table)
    print(f"Table 4.1 ({best_name}):")
    print("  ".join(f"{n:>10}" for n in CLASS_NAMES))
    print("  ".join(f"{f:>10.3f}" for f in best["test"]["f1"]))
    if "dilation" in parts:
        rows = dilation_sweep(cache[best_name]["truths"], cache[best_name]["predictions"])
        write_json(out / "fig4_8_dilation.json", {"run": best_name, "rows": rows_to_dicts(rows)})
        plot_dilation_sweep(rows, out / "fig4_8_dilation.png")
        for row in rows:
            label = f"{row.k} px" if row.k is not None else "original"
            print(f"  dilation {label:>8}: cane precision {row.precision_mean:.3f} +- {row.precision_std:.3f}, kept {row.kept_fraction:.3f}")


def _bar_chart(results: list[dict], path: Path, *, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["name"] for r in results]
    macro = [r["test"]["macro_f1"] for r in results]
    cane = [r["test"]["f1"][CANE] for r in results]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(names)), 3.5))
    ax.bar(x - 0.2, macro, 0.4, label="macro-F1")
    ax.bar(x + 0.2, cane, 0.4, label="cane F1")
    for xi, (m, c) in enumerate(zip(macro, cane)):
        ax.text(xi - 0.2, m + 0.01, f"{m:.2f}", ha="center", fontsize=7)
        ax.text(xi + 0.2, c + 0.01, f"{c:.2f}", ha="center", fontsize=7)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylim(0, 1.08)
    ax.set_ylabel("F1 on test images")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    make = sub.add_parser("make-data", help="render a labelled set of generated vines")
    make.add_argument("--out", type=Path, default=Path("data/generated/seg_vines"))
    make.add_argument("--vines", type=int, default=36)
    make.add_argument("--positions", type=int, default=3, help="slider stops per vine (2 pairs each)")
    make.add_argument("--seed", type=int, default=1000)
    make.add_argument("--scale", type=int, default=1, help="image size factor: 1 = 612x512, 2 = 1224x1024, 4 = 2448x2048")
    make.add_argument("--vine-seeds", type=int, nargs="+", default=None, help="render only these vines (e.g. the test split's), same lighting as in the full set")
    go = sub.add_parser("run", help="train and evaluate; writes Fig. 4.5, 4.7, 4.8 and Table 4.1")
    go.add_argument("--data", type=Path, default=Path("data/generated/seg_vines"))
    go.add_argument("--out", type=Path, default=Path("results/seg"))
    go.add_argument("--epochs", type=int, default=12, help="epochs of every comparison run (same schedule for all)")
    go.add_argument("--crops-per-epoch", type=int, default=TrainConfig.crops_per_epoch)
    go.add_argument("--augment-crops-per-epoch", type=int, default=None, help="crops per epoch of the ablation runs (default: --crops-per-epoch)")
    go.add_argument("--final-run", type=Path, default=None, help="finished default-config run folder: Table 4.1 and Fig. 4.8 use it")
    go.add_argument("--val-every", type=int, default=1, help="validate every N epochs (and after the last); raise it for 1224x1024 images")
    go.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 avoids oversubscription on shared cores)")
    go.add_argument("--parts", default="models,augment,dilation", help="comma list of models, augment, dilation")
    args = parser.parse_args()
    if args.command == "make-data":
        make_data(args.out, vines=args.vines, positions=args.positions, seed=args.seed, scale=args.scale, vine_seeds=args.vine_seeds)
    else:
        import torch

        torch.set_num_threads(args.threads)
        run(args.data, args.out, epochs=args.epochs, crops_per_epoch=args.crops_per_epoch,
            augment_crops_per_epoch=args.augment_crops_per_epoch or args.crops_per_epoch, final_run=args.final_run, parts=set(args.parts.split(",")), val_every=args.val_every)


if __name__ == "__main__":
    main()
