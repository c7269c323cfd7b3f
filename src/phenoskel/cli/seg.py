"""``phenoskel seg ...`` commands: train, evaluate and run the cane segmentation (Ch. 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

import typer

from phenoskel.cli._common import Device, user_errors
from phenoskel.classes import CLASS_NAMES, IGNORE_INDEX

app = typer.Typer(
    help="Cane segmentation (thesis Ch. 4): train a network on labelled images, evaluate its "
    "per-class F1, segment folders of images.",
    no_args_is_help=True,
)

_DATA_HELP = (
    "Labelled-image folder: DATA/images/<name>.png (RGB) + DATA/labels/<name>.png (uint8 class "
    f"ids {', '.join(f'{i} {name}' for i, name in enumerate(CLASS_NAMES))}; {IGNORE_INDEX} ignored), optional "
    "DATA/groups.csv '<name>,<vine>' (else the vine is the name before the first '_'). A folder "
    "of scans written by 'phenoskel synth vines' works too."
)
_CHECKPOINT_HELP = "Model weights (.pt) with a .json beside it; default: the UNet shipped with phenoskel."
# The fixed choices of the options (phenoskel.segmentation.train checks them too).
Preset = Literal["cpu", "gpu"]
Model = Literal["unet", "fcn", "bisenet", "segformer"]  # the cane networks of Sec. 4.3.1
Schedule = Literal["poly", "cosine"]
Weighting = Literal["sqrt_inverse", "none"]
Centring = Literal["image", "class"]
Split = Literal["test", "val", "train", "all"]
_FORCE_HELP = "Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."


@app.command("train")
def train_command(
    data: Path = typer.Argument(..., help=_DATA_HELP),
    out: Path = typer.Option(Path("runs/seg"), "--out", "-o", help="Output folder: model.pt/.json (best validation macro-F1), resume.pt, history.json; new, empty or an earlier 'seg train' run."),
    preset: Preset = typer.Option("cpu", help="Starting settings: 'cpu' (narrow UNet, < 30 min on 2 cores) or 'gpu' (wide UNet, 125 epochs, Sec. 4.3.1)."),
    config: Optional[Path] = typer.Option(None, help="JSON training config (a model.json's 'train_config' or a plain dict); replaces --preset."),
    model: Optional[Model] = typer.Option(None, help="Architecture (Sec. 4.3.1; default unet)."),
    width: Optional[int] = typer.Option(None, help="Channels of the network's first level."),
    unet_depth: Optional[int] = typer.Option(None, help="UNet down-samplings (default 4); 5 doubles the context each pixel's label sees."),
    epochs: Optional[int] = typer.Option(None, help="Training epochs."),
    crops_per_epoch: Optional[int] = typer.Option(None, help="Random training crops per epoch."),
    batch_size: Optional[int] = typer.Option(None, help="Crops per optimisation step."),
    crop_size: Optional[int] = typer.Option(None, help="Side of the square training crops, pixels."),
    lr: Optional[float] = typer.Option(None, help="Initial AdamW learning rate."),
    lr_schedule: Optional[Schedule] = typer.Option(None, help="Learning-rate decay: 'poly' (power 0.9) or 'cosine'."),
    val_every: Optional[int] = typer.Option(None, help="Validate every N epochs (and after the last); the best validated epoch is kept. Raise it for large images."),
    ema_decay: Optional[float] = typer.Option(None, help="> 0: validate and save a moving average of the weights with this decay per step (e.g. 0.99); 0 = off."),
    init_checkpoint: Optional[Path] = typer.Option(None, help="Fine-tune: start from this model.pt (same model and width) instead of random weights."),
    seed: Optional[int] = typer.Option(None, help="Seed of initialisation and crops (runs are reproducible)."),
    split_seed: Optional[int] = typer.Option(None, help="Seed of the 70/20/10 train/val/test split by vine."),
    train_images: Optional[int] = typer.Option(None, help="Train on this many of the train split's images, spread over its vines (the thesis trained on 64, Sec. 4.3.1); default all."),
    patience: Optional[int] = typer.Option(None, help="Stop after this many validations without a new best validation macro-F1 (the run has settled); default: run every epoch."),
    dice_weight: Optional[float] = typer.Option(None, help="Weight of the Dice term next to weighted cross-entropy; 0 = CE only."),
    class_weighting: Optional[Weighting] = typer.Option(None, help="Cross-entropy class weights: 'sqrt_inverse' (1/sqrt(frequency)) or 'none'."),
    rare_class_prob: Optional[float] = typer.Option(None, help="Chance that a training crop is centred on a non-background pixel (0-1)."),
    crop_centring: Optional[Centring] = typer.Option(None, help="How a centred crop's class is drawn: 'image' (a class of a random image) or 'class' (a random class of the set, then an image showing it: rare classes such as the sign get centred as often as canes)."),
    rotation: Optional[bool] = typer.Option(None, "--rotation/--no-rotation", help="Random rotation augmentation (Sec. 4.3.2)."),
    resize: Optional[bool] = typer.Option(None, "--resize/--no-resize", help="Random resize augmentation, scale 0.5-2 (Sec. 4.3.2)."),
    cutout: Optional[bool] = typer.Option(None, "--cutout/--no-cutout", help="Random cutout augmentation (Sec. 4.3.2)."),
    photometric: Optional[bool] = typer.Option(None, "--photometric/--no-photometric", help="Brightness/contrast/saturation/hue jitter (off by default: it hurt in Sec. 4.3.2)."),
    device: Optional[Device] = typer.Option(None, help="'auto' (CUDA when present, else CPU; the default), 'cpu' or 'cuda'."),
    resume: bool = typer.Option(True, "--resume/--no-resume", help="Continue an interrupted run found in --out."),
    threads: Optional[int] = typer.Option(None, help="CPU threads for torch (default: torch's choice); 1 is fastest when other jobs share the cores."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Train a segmentation network from scratch; prints the validation and test scores."""
    with user_errors():
        import dataclasses
        import json

        from phenoskel.outputs import check_out, resumable_folder

        inputs = [data, config, init_checkpoint]
        check_out(out, command="seg train", inputs=inputs, force=force)
        import torch

        if threads is not None:
            torch.set_num_threads(threads)
        from phenoskel.segmentation.data import find_labelled_images
        from phenoskel.segmentation.train import TrainConfig, gpu_config, train

        if config is not None:
            data_dict = json.loads(config.read_text())
            base = TrainConfig.from_dict(data_dict.get("train_config", data_dict))
        else:
            base = TrainConfig() if preset == "cpu" else gpu_config()
        overrides = {
            "model": model, "width": width, "unet_depth": unet_depth, "epochs": epochs, "crops_per_epoch": crops_per_epoch,
            "batch_size": batch_size, "crop_size": crop_size, "learning_rate": lr, "lr_schedule": lr_schedule, "ema_decay": ema_decay,
            "val_every": val_every, "train_images": train_images, "patience": patience,
            "init_checkpoint": None if init_checkpoint is None else str(init_checkpoint), "seed": seed,
            "split_seed": split_seed, "dice_weight": dice_weight, "class_weighting": class_weighting, "rare_class_prob": rare_class_prob,
            "crop_centring": crop_centring, "device": device,
        }  # fmt: skip
        augment = {"rotation": rotation, "resize": resize, "cutout": cutout, "photometric": photometric}
        cfg = dataclasses.replace(
            base,
            **{k: v for k, v in overrides.items() if v is not None},
            augment=dataclasses.replace(base.augment, **{k: v for k, v in augment.items() if v is not None}),
        )
        samples = find_labelled_images(data)
        out = resumable_folder(out, command="seg train", inputs=inputs, force=force)
        result = train(samples, out, config=cfg, resume=resume)
        typer.echo(f"best validation macro-F1 {result.best_val_macro_f1:.3f} at epoch {result.best_epoch} ({result.seconds / 60:.1f} min)")
        typer.echo(f"checkpoint: {result.checkpoint} (+ .json)")
        _evaluate_and_report(result.checkpoint, samples, split="test", split_seed=cfg.split_seed, out=out, tile=cfg.val_tile, overlap=cfg.val_overlap, dilation=True)


@app.command("eval")
def eval_command(
    data: Path = typer.Argument(..., help=_DATA_HELP),
    checkpoint: Optional[Path] = typer.Option(None, help=_CHECKPOINT_HELP),
    split: Split = typer.Option("test", help="Which images to score: 'test', 'val', 'train' (the 70/20/10 split by vine) or 'all'."),
    split_seed: Optional[int] = typer.Option(None, help="Seed of the split; default: the one the checkpoint was trained with."),
    out: Path = typer.Option(Path("runs/seg_eval"), "--out", "-o", help="Folder for scores_<split>.json, the confusion-matrix PNG and the dilation sweep; new, empty or an earlier 'seg eval' folder (other splits' files are kept)."),
    tile: int = typer.Option(640, help="Inference tile side, pixels."),
    overlap: int = typer.Option(64, help="Overlap of neighbouring tiles, pixels."),
    dilation: bool = typer.Option(True, "--dilation/--no-dilation", help="Also sweep dilation for precision, k = 1..6 px (Sec. 4.4, Fig. 4.8)."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Per-class precision, recall and F1, macro-F1 (Table 4.1 layout) and the confusion matrix."""
    with user_errors():
        from phenoskel.outputs import check_out, resumable_folder
        from phenoskel.segmentation.data import find_labelled_images

        inputs = [data, _checkpoint(checkpoint)]
        check_out(out, command="seg eval", inputs=inputs, force=force)
        samples = find_labelled_images(data)
        out = resumable_folder(out, command="seg eval", inputs=inputs, force=force)
        _evaluate_and_report(_checkpoint(checkpoint), samples, split=split, split_seed=split_seed, out=out, tile=tile, overlap=overlap, dilation=dilation)


@app.command("predict")
def predict_command(
    images: Path = typer.Argument(..., help="Folder of images to segment (or a folder with an images/ subfolder)."),
    out: Path = typer.Option(Path("runs/seg_predict"), "--out", "-o", help="Output folder: <name>.png class ids, <name>_color.png, optional <name>_prob.npy and <name>_cane.png; new, empty or an earlier 'seg predict' result (replaced atomically)."),
    checkpoint: Optional[Path] = typer.Option(None, help=_CHECKPOINT_HELP),
    tile: int = typer.Option(640, help="Inference tile side, pixels; the image is covered by overlapping tiles."),
    overlap: int = typer.Option(64, help="Overlap of neighbouring tiles, pixels."),
    probabilities: bool = typer.Option(False, "--probabilities", help="Also write the class probabilities, float16 (6, H, W) .npy."),
    dilate: Optional[int] = typer.Option(None, help="Also write <name>_cane.png, the cane mask after dilation for precision by this many px (Sec. 4.4; 3 in the thesis)."),
    device: Device = typer.Option("auto", help="'auto' (CUDA when present), 'cpu' or 'cuda'."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Segment every image of a folder at full resolution by overlapping tiles."""
    with user_errors():
        import cv2
        import numpy as np

        from phenoskel.datasets.io import write_png
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.classes import CANE
        from phenoskel.segmentation.dilation import dilate_for_precision
        from phenoskel.segmentation.infer import find_images, predict_folder
        from phenoskel.segmentation.train import load_checkpoint

        inputs = [images, _checkpoint(checkpoint)]
        check_out(out, command="seg predict", inputs=inputs, force=force)
        found = find_images(images)
        model, _ = load_checkpoint(_checkpoint(checkpoint), device=device)
        with result_folder(out, command="seg predict", inputs=inputs, force=force) as folder:
            written = predict_folder(model, found, folder, tile=tile, overlap=overlap, save_probabilities=probabilities)
            if dilate is not None:
                for path in written:
                    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
                    cane = dilate_for_precision(labels == CANE, k=dilate)
                    write_png(path.with_name(f"{path.stem}_cane.png"), cane.astype(np.uint8) * 255)
        typer.echo(f"wrote {len(written)} label maps to {out}")


def _checkpoint(path: Path | None) -> Path:
    from phenoskel.segmentation import DEFAULT_CHECKPOINT

    return DEFAULT_CHECKPOINT if path is None else path


def _evaluate_and_report(checkpoint, samples, *, split, split_seed, out, tile, overlap, dilation) -> None:
    from phenoskel.segmentation.data import split_by_vine
    from phenoskel.segmentation.dilation import dilation_sweep, plot_dilation_sweep, rows_to_dicts
    from phenoskel.segmentation.infer import predict_labelled
    from phenoskel.atomic import write_json
    from phenoskel.segmentation.metrics import segmentation_scores, write_scores
    from phenoskel.segmentation.train import load_checkpoint

    model, meta = load_checkpoint(checkpoint)
    if split == "all":
        chosen = samples
    else:
        train_config = meta.get("train_config", {})
        seed = split_seed if split_seed is not None else train_config.get("split_seed", 0)
        fractions = tuple(train_config.get("split_fractions", (0.7, 0.2, 0.1)))
        chosen = split_by_vine(samples, fractions=fractions, seed=seed).get(split)
    if not chosen:
        raise ValueError(f"the {split} split is empty; use more vines or --split all")
    truths, predictions = predict_labelled(model, chosen, tile=tile, overlap=overlap)
    scores = segmentation_scores(truths, predictions)
    json_path, png_path = write_scores(scores, out, stem=f"scores_{split}")
    typer.echo(f"{split} set, {len(chosen)} images:\n{scores.table()}")
    typer.echo(f"wrote {json_path} and {png_path}")
    if dilation:
        rows = dilation_sweep(truths, predictions)
        write_json(Path(out) / f"dilation_{split}.json", {"split": split, "rows": rows_to_dicts(rows)})
        plot_dilation_sweep(rows, Path(out) / f"dilation_{split}.png")
        typer.echo("dilation for precision (cane precision, kept fraction):")
        for row in rows:
            typer.echo(f"  {('%d px' % row.k) if row.k is not None else 'original':>8}  {row.precision_mean:.3f} +- {row.precision_std:.3f}  {row.kept_fraction:.3f}")
