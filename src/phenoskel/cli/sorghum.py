"""``phenoskel sorghum ...`` commands (thesis Ch. 3); ``sorghum seeds`` is the seed instance
segmentation of Sec. 3.3.1: train the network, score it against the classical baseline, segment
scans; ``sorghum batch`` runs the panicle pipeline over a dataset and ``sorghum regress`` fits
its counts to the truth (Sec. 3.6)."""

from __future__ import annotations

import math

from pathlib import Path
from typing import Literal, Optional

import typer

from phenoskel.cli._common import EXECUTOR_HELP, SCHEDULER_HELP, WORKERS_HELP, Device, Executor, report_batch, user_errors

app = typer.Typer(help="Sorghum panicles (thesis Ch. 3).", no_args_is_help=True)

# The fixed choices of the options, as the library names them (tests hold the two equal):
Ablation = Literal["none", "no-shift", "no-final-opt", "full-cloud-icp", "kinematics"]  # sorghum.pipeline.ABLATIONS
SeedSource = Literal["auto", "model", "baseline", "truth"]  # sorghum.pipeline.SEED_SOURCES
Method = Literal["network", "baseline"]  # sorghum.seed_eval.METHODS
Mode = Literal["whole", "tiles"]  # sorghum.seed_tiles.MODES
TruthCount = Literal["truth.seed_count", "truth.counted_seeds"]

_CONFIG_HELP = ("Pipeline settings, YAML or JSON, nested like SorghumConfig (start from "
                "'phenoskel config show sorghum'); options given on the command line override it.")
_CHECKPOINT_HELP = "Seed model weights (.pt) with its .json beside it; default: the seed model shipped with phenoskel."
_FORCE_HELP = "Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."
_SCALE_HELP = "Enlarge each image by this factor before the network (the seed ids come back at the image's size). Default: the model's training image width over the first image's (the shipped model learnt from 1440x1080 views, so 720x540 views get 2; docs/sorghum_seeds.md)."
_MIRRORS_HELP = "Average the network's maps over 1, 2 (with the left-right mirror image) or 4 mirror images (also up-down and both; that many forward passes). Default: as the checkpoint's decoding was chosen (4 for the shipped model; docs/sorghum_seeds.md)."
_MODE_HELP = "'whole': one pass over the lit part of the image (default: as accurate, faster on a CPU); 'tiles': 120x90 tiles decoded one by one and merged by IoU / confidence (Sec. 3.3.1)."
_ABLATION_HELP = (
    "Fig. 3.14 ablation: 'none' (ours), 'no-shift' (no mask-shift refinement of the priors), 'no-final-opt' "
    "(pairwise ICP chained, no pose-graph optimisation), 'full-cloud-icp' (ICP on the full clouds instead of "
    "seed points), 'kinematics' (the arm's pose priors only)."
)
_SEEDS_HELP = (
    "Seed instances: 'model' (the shipped seed model, or --checkpoint), 'baseline' (classical threshold + "
    "watershed), 'truth' (the scan's own seed-instance masks; generated scans). Default 'auto': the model when "
    "it is shipped, else the baseline; result.json records which."
)


@app.command("run")
def run_command(
    scan: Path = typer.Argument(..., help="Panicle scan folder (phenoskel scan format, or a real panicle folder)."),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder: new, empty or an earlier 'sorghum run' result (replaced atomically)."),
    ablation: Optional[Ablation] = typer.Option(None, "--ablation", help=_ABLATION_HELP + " Default: none."),
    seeds: Optional[SeedSource] = typer.Option(None, "--seeds", help=_SEEDS_HELP),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Seed model weights (.pt) with its .json beside it, for --seeds model; default: the shipped seed model."),
    spacing: Optional[float] = typer.Option(None, "--spacing", help="Kept views about this far apart along each ring, metres (Sec. 3.3: 5 cm, the default)."),
    figures: Optional[bool] = typer.Option(None, "--figures/--no-figures", help="Write the pose-error and seed-scatter figures (default: on)."),
    config_file: Optional[Path] = typer.Option(None, "--config", help=_CONFIG_HELP),
    threads: Optional[int] = typer.Option(None, help="CPU threads of the seed network (torch) and the metric's cone renders (numba); default: one per core. 1 costs the least CPU when other jobs share the cores."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
) -> None:
    """Reconstruct one panicle (Sec. 3.3): kept views, seed landmarks, mask-shift priors, ICP and pose
    graph; writes OUT/result.json, the colour and seed clouds, seed centres and figures."""
    with user_errors():
        from phenoskel.outputs import check_out
        from phenoskel.sorghum.pipeline import COMMAND, run_panicle_scan

        if threads is not None:
            from phenoskel.threads import set_threads

            set_threads(threads)  # first: a bad count is refused before anything runs
        check_out(out, command=COMMAND, inputs=[scan, checkpoint, config_file], force=force)
        config = _config(config_file, seeds=seeds, ablation=ablation, checkpoint=checkpoint, spacing=spacing,
                         figures=figures)
        result = run_panicle_scan(scan, out, config, force=force)
        from phenoskel.cli._common import warn

        for message in result.result.get("warnings", []):
            warn(f"{scan}: {message}")
        r = result.result
        line = (f"{result.scan}: {len(result.view_names)} views kept of {r['views']['views_in_scan']}, "
                f"{r['seed_points']['total']['landmarks']} landmark seeds, ablation {result.ablation}, "
                f"seeds {result.seeds_source}, {result.timings['total']:.1f} s")
        typer.echo(line)
        truth = r.get("truth", {})
        if "pose_error_mm_median" in truth:
            typer.echo(f"pose error vs truth: median {truth['pose_error_mm_median']:.3f} mm, "
                       f"{truth['rotation_mrad_median']:.3f} mrad (priors {truth['prior_pose_error_mm_median']:.3f} mm, "
                       f"{truth['prior_rotation_mrad_median']:.3f} mrad)")
        scatter = truth.get("seed_scatter_mm_median", "absent")
        if scatter is None or (isinstance(scatter, float) and not math.isfinite(scatter)):
            typer.echo("seed-centre scatter: no true seed is matched in two kept views")
        elif scatter != "absent":
            typer.echo(f"seed-centre scatter: median {truth['seed_scatter_mm_median']:.3f} mm "
                       f"(priors {truth['seed_scatter_prior_mm_median']:.3f} mm)")
        typer.echo(f"result: {out / 'result.json'}; clouds: {out / 'clouds'}/panicle.ply, seeds.ply")


seeds = typer.Typer(
    help="Seed instance segmentation (Sec. 3.3.1): a UNet with seed / boundary / centre-distance heads "
    "decoded by markers + watershed, 120x90-tile inference, and a classical baseline.",
    no_args_is_help=True,
)
app.add_typer(seeds, name="seeds")

_DATA_HELP = (
    "Labelled seed images: DATA/images/<name>.png (RGB) + DATA/instances/<name>.png (uint16 seed ids, "
    "0 = no seed), optional DATA/groups.csv '<name>,<species>,<panicle>'; or a phenoskel scan folder "
    "or a dataset of scans whose frames have instance.png (docs/sorghum_seeds.md)."
)


@seeds.command("train")
def train_command(
    data: Path = typer.Argument(..., help=_DATA_HELP),
    out: Path = typer.Option(Path("runs/seeds"), "--out", "-o", help="Output folder: model.pt/.json (best validation F1), history.json, scores.json of the validation images."),
    config: Optional[Path] = typer.Option(None, help="JSON training config (a model.json's 'train_config' or a plain dict)."),
    images: Optional[int] = typer.Option(None, help="Training images, spread evenly over the species (Sec. 3.3.1: 10)."),
    val_images: Optional[int] = typer.Option(None, help="Validation images, from the rest (default 2)."),
    width: Optional[int] = typer.Option(None, help="Channels of the UNet's first level (default 8)."),
    depth: Optional[int] = typer.Option(None, help="UNet down-samplings (default 3)."),
    epochs: Optional[int] = typer.Option(None, help="Training epochs (default 30)."),
    crops_per_epoch: Optional[int] = typer.Option(None, help="Random training crops per epoch."),
    batch_size: Optional[int] = typer.Option(None, help="Crops per optimisation step."),
    crop_size: Optional[int] = typer.Option(None, help="Side of the square training crops, pixels."),
    lr: Optional[float] = typer.Option(None, help="Initial AdamW learning rate."),
    contact_weight: Optional[float] = typer.Option(None, help="Extra loss weight of the pixels where two seeds meet (default 0 = off)."),
    val_every: Optional[int] = typer.Option(None, help="Validate (and keep the best weights) every N epochs (default 1)."),
    init_checkpoint: Optional[Path] = typer.Option(None, help="Fine-tune: start from this seed model.pt (same width and depth) instead of random weights."),
    seed: Optional[int] = typer.Option(None, help="Seed of initialisation and crops (runs are reproducible)."),
    split_seed: Optional[int] = typer.Option(None, help="Seed of the choice of training and validation images."),
    photometric: Optional[bool] = typer.Option(None, "--photometric/--no-photometric", help="Colour jitter (off by default, Sec. 4.3.2)."),
    device: Optional[Device] = typer.Option(None, help="'auto' (CUDA when present, else CPU; the default), 'cpu' or 'cuda'."),
    threads: Optional[int] = typer.Option(None, help="CPU threads for torch (default: torch's choice)."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Train the seed network on a few labelled images; prints the validation scores."""
    with user_errors():
        import dataclasses
        import json

        from phenoskel.outputs import check_out, resumable_folder
        from phenoskel.sorghum.seed_data import describe, find_seed_images
        from phenoskel.sorghum.seed_train import SeedTrainConfig, train_seeds

        inputs = [data, config, init_checkpoint]
        check_out(out, command="sorghum seeds train", inputs=inputs, force=force)
        _set_threads(threads)
        base = SeedTrainConfig()
        if config is not None:
            try:
                loaded = json.loads(config.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"training config {config} is not valid JSON ({exc})") from None
            base = SeedTrainConfig.from_dict(loaded.get("train_config", loaded))
        overrides = {
            "images": images, "val_images": val_images, "width": width, "depth": depth, "epochs": epochs,
            "crops_per_epoch": crops_per_epoch, "batch_size": batch_size, "crop_size": crop_size, "learning_rate": lr,
            "contact_weight": contact_weight, "val_every": val_every,
            "init_checkpoint": None if init_checkpoint is None else str(init_checkpoint), "seed": seed, "split_seed": split_seed, "photometric": photometric, "device": device,
        }  # fmt: skip
        cfg = dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})
        samples = find_seed_images(data)
        typer.echo(f"{data}: {describe(samples)}")
        out = resumable_folder(out, command="sorghum seeds train", inputs=inputs, force=force)
        result = train_seeds(samples, out, config=cfg)
        typer.echo(f"trained on {len(result.train_images)} images, validated on {len(result.val_images)} ({result.seconds / 60:.1f} min)")
        typer.echo(f"best validation instance F1 {result.best_val_f1:.3f} at epoch {result.best_epoch}")
        typer.echo(f"checkpoint: {result.checkpoint} (+ .json)")


@seeds.command("tune")
def tune_command(
    data: Path = typer.Argument(..., help=_DATA_HELP),
    checkpoint: Optional[Path] = typer.Option(None, help=_CHECKPOINT_HELP),
    images: Optional[int] = typer.Option(None, help="Use this many of the labelled images not trained on, spread over species and panicles (default: all)."),
    mirrors: int = typer.Option(4, "--mirrors", help="Tune on maps averaged over 1, 2 or 4 mirror images (default 4), and record that the model infers so."),
    out: Path = typer.Option(Path("runs/seeds_tuned"), "--out", "-o", help="Folder for model.pt (the same weights) and model.json (the new decoding)."),
    threads: Optional[int] = typer.Option(None, help="CPU threads for torch (default: torch's choice)."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Choose a seed model's decoding thresholds and calibration again on other labelled images
    (the images it was trained on are left out); writes a checkpoint with the new decoding."""
    with user_errors():
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.sorghum.seed_data import find_seed_images
        from phenoskel.sorghum.seed_model import resolve_checkpoint
        from phenoskel.sorghum.seed_train import retune_checkpoint

        inputs = [data, checkpoint]
        check_out(out, command="sorghum seeds tune", inputs=inputs, force=force)
        _set_threads(threads)
        if images is not None and images < 1:
            raise ValueError(f"--images must be between 1 and the number of labelled images, got {images}")
        mirrors = _mirrors(mirrors, {})
        samples = find_seed_images(data)
        with result_folder(out, command="sorghum seeds tune", inputs=inputs, force=force) as folder:
            _, decode, scores = retune_checkpoint(resolve_checkpoint(checkpoint), samples, folder, images=images, mirrors=mirrors)
        typer.echo(f"tuned on {scores.images} images of {data}; decoding: foreground {decode.foreground_threshold}, marker {decode.marker_threshold}, "
                   f"absorb {decode.absorb_area}, min area {decode.min_area}; {scores.summary()}")
        typer.echo(f"checkpoint: {out / 'model.pt'} (+ .json)")


@seeds.command("eval")
def eval_command(
    data: Path = typer.Argument(..., help=_DATA_HELP),
    checkpoint: Optional[Path] = typer.Option(None, help=_CHECKPOINT_HELP),
    method: Method = typer.Option("network", help="'network' (the seed model) or 'baseline' (threshold + distance + watershed)."),
    mode: Mode = typer.Option("whole", help=_MODE_HELP),
    scale: Optional[float] = typer.Option(None, "--scale", help=_SCALE_HELP),
    mirrors: Optional[int] = typer.Option(None, "--mirrors", help=_MIRRORS_HELP),
    baseline: bool = typer.Option(True, "--baseline/--no-baseline", help="With --method network, also score the classical baseline on the same images (under 'baseline' in scores.json)."),
    include_training: bool = typer.Option(False, "--include-training", help="Also score the images the checkpoint was trained, validated or tuned on (left out by default)."),
    out: Path = typer.Option(Path("runs/seeds_eval"), "--out", "-o", help="Folder for scores.json, reliability.png, counts.png and an overlay of the first image."),
    threads: Optional[int] = typer.Option(None, help="CPU threads for torch (default: torch's choice); 1 is fastest when other jobs share the cores."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Instance precision / recall / F1 at IoU 0.5, mean IoU, count error, touching-seed F1 and
    confidence calibration; writes OUT/scores.json and figures."""
    with user_errors():
        from phenoskel.datasets.io import write_png
        from phenoskel.sorghum.seed_data import describe, find_seed_images, read_seed_pair
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.sorghum.seed_eval import evaluate_seeds, make_segmenter, overlay
        from phenoskel.sorghum.seed_metrics import write_seed_report

        inputs = [data, checkpoint]
        check_out(out, command="sorghum seeds eval", inputs=inputs, force=force)
        _set_threads(threads)
        samples = find_seed_images(data)
        extra: dict = {"data": str(data), "method": method}
        if method == "network":
            model, meta = _load_model(checkpoint)
            if not include_training:
                seen = set(meta.get("train_images", [])) | set(meta.get("val_images", [])) | set(meta.get("tuned_on", []))
                samples = [s for s in samples if s.name not in seen]
                if not samples:
                    raise ValueError(f"every image of {data} was used to train or tune {_checkpoint(checkpoint)}; pass --include-training to score them anyway")
            scale = _seed_scale(scale, meta, samples[0].image_path)
            mirrors = _mirrors(mirrors, meta)
            segmenter = make_segmenter("network", model=model, meta=meta, mode=mode, scale=scale, mirrors=mirrors)
            extra.update(checkpoint=str(_checkpoint(checkpoint)), mode=mode, scale=scale, mirrors=mirrors)
        else:
            segmenter = make_segmenter(method)
        result = evaluate_seeds(samples, segmenter, progress=True, desc=f"scoring {method}")
        extra.update(images_scored=describe(samples), seconds_per_image=result.seconds_per_image)
        typer.echo(f"{method} on {describe(samples)}: {result.scores.summary()}")
        if method == "network" and baseline:
            base = evaluate_seeds(samples, make_segmenter("baseline"), desc="scoring baseline")
            extra["baseline"] = {**{k: v for k, v in base.scores.to_dict().items() if k != "per_image"}, "seconds_per_image": base.seconds_per_image}
            typer.echo(f"baseline: {base.scores.summary()}")
        with result_folder(out, command="sorghum seeds eval", inputs=inputs, force=force) as folder:
            written = write_seed_report(result.scores, folder, extra=extra, title=method)
            image, truth = read_seed_pair(samples[0])
            written.append(write_png(folder / "overlay.png", overlay(image, result.predictions[0], truth=truth)))
        typer.echo(f"wrote {', '.join(str(out / p.name) for p in written)}")


@seeds.command("predict")
def predict_command(
    scan: Path = typer.Argument(..., help="A phenoskel scan folder, a dataset of scans, or a folder of images (or with an images/ subfolder)."),
    out: Path = typer.Option(Path("runs/seeds_predict"), "--out", "-o", help="Output folder: <name>.png (uint16 seed ids), <name>.json (per-seed confidence, area, centroid, bbox), <name>_overlay.png, seeds.json (counts); built as .<name>.partial and renamed when complete."),
    checkpoint: Optional[Path] = typer.Option(None, help=_CHECKPOINT_HELP),
    method: Method = typer.Option("network", help="'network' or 'baseline'."),
    mode: Mode = typer.Option("whole", help=_MODE_HELP),
    scale: Optional[float] = typer.Option(None, "--scale", help=_SCALE_HELP),
    mirrors: Optional[int] = typer.Option(None, "--mirrors", help=_MIRRORS_HELP),
    device: Device = typer.Option("auto", help="'auto' (CUDA when present), 'cpu' or 'cuda'."),
    threads: Optional[int] = typer.Option(None, help="CPU threads for torch (default: torch's choice)."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Segment the seeds of every image (every frame's left image of a scan)."""
    with user_errors():
        from phenoskel.sorghum.seed_data import find_unlabelled_images
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.sorghum.seed_eval import make_segmenter, write_predictions

        inputs = [scan, checkpoint]
        check_out(out, command="sorghum seeds predict", inputs=inputs, force=force)
        _set_threads(threads)
        images = find_unlabelled_images(scan)
        meta = {"method": method}
        if method == "network":
            model, model_meta = _load_model(checkpoint, device=device)
            scale = _seed_scale(scale, model_meta, images[0][1])
            mirrors = _mirrors(mirrors, model_meta)
            segmenter = make_segmenter("network", model=model, meta=model_meta, mode=mode, scale=scale, mirrors=mirrors)
            meta.update(checkpoint=str(_checkpoint(checkpoint)), mode=mode, scale=scale, mirrors=mirrors)
        else:
            segmenter = make_segmenter(method)
        with result_folder(out, command="sorghum seeds predict", inputs=inputs, force=force) as folder:
            written = write_predictions(images, segmenter, folder, meta=meta)
        typer.echo(f"wrote {len(written)} seed instance maps to {out}")


@app.command("batch")
def batch_command(
    dataset: Path = typer.Argument(..., help="Folder of panicle scan folders (with dataset.csv for the truth columns)."),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder: one subfolder per panicle plus counts.csv/.parquet; new, empty or an earlier 'sorghum batch' result (resumed)."),
    workers: int = typer.Option(1, "--workers", help=WORKERS_HELP),
    executor: Executor = typer.Option("processes", "--executor", help=EXECUTOR_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    config_file: Optional[Path] = typer.Option(None, "--config", help=_CONFIG_HELP),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP + " Also recompute panicles finished with other settings."),
) -> None:
    """Run the panicle pipeline (Sec. 3.3) on every scan of DATASET; finished panicles are
    skipped, failures reported; one table row per panicle with its seed count and truth."""
    with user_errors():
        from phenoskel.batch import SORGHUM, run_crop_batch
        from phenoskel.outputs import check_out

        check_out(out, command=SORGHUM.command, inputs=[dataset, config_file], force=force)
        config = None if config_file is None else _config(config_file)  # None: the crop's defaults
        checkpoint = None if config is None else config.checkpoint
        result = run_crop_batch(SORGHUM, dataset, out, config=config, inputs=[config_file, checkpoint], workers=workers,
                                executor=executor, scheduler=scheduler, force=force)
        report_batch(result, out / (SORGHUM.table_name + '.csv'))


@app.command("regress")
def regress_command(
    table: Path = typer.Argument(..., help="Counts table of 'sorghum batch' (CSV or Parquet): seed_count, truth.seed_count, truth.seed_weight_g, [seed_volume_cm3, seed_packing, count_2d_0..3, count_2d_whole]."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for regression.json/.csv and the figures (new, empty or an earlier 'sorghum regress' result; replaced atomically)."),
    repeats: int = typer.Option(10, "--repeats", help="Random 75/25 train/test splits (Sec. 3.6: 10)."),
    truth: TruthCount = typer.Option("truth.seed_count", "--truth", help="Column of the true count: truth.seed_count (the true total) or truth.counted_seeds (the hand count)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the splits."),
    predict: Path = typer.Option(None, "--predict", help="A counts table of other panicles (no truth needed): their seed count and seed weight by these fits, into DIR/predictions.csv."),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Count vs true count and vs seed weight (Fig. 3.15, 3.16), seed volume (count and measured
    seed size) vs seed weight, both corrected for hidden seeds by the seed packing, and 2D vs 3D
    counts (Fig. 3.17, 3.18) when the table has 2D counts: R^2 of the fit and R^2 / RMSE over
    random 75/25 splits. With --predict, the fits of TABLE (hand-counted panicles) give the
    seed count and weight of the panicles of another table."""
    with user_errors():
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.sorghum.regression import RegressionConfig, write_report
        from phenoskel.vine.pruning import read_table

        command = "sorghum regress"
        inputs = [table] + ([predict] if predict is not None else [])
        check_out(out, command=command, inputs=inputs, force=force)
        data = read_table(table)
        others = read_table(predict) if predict is not None else None
        config = RegressionConfig(repeats=repeats, seed=seed, truth_count=truth)
        with result_folder(out, command=command, inputs=inputs, force=force) as folder:
            summary = write_report(data, folder, config=config, where=str(table), to_predict=others,
                                   to_predict_where=str(predict))
        for key in ("count", "count_packing", "weight", "weight_volume", "weight_volume_packing"):
            fit = summary.get(key)
            if fit:
                typer.echo(f"{fit['name']}: {fit['panicles']} panicles, R^2 {fit['r2_fit']:.3f} (test {fit['r2_mean']:.3f} "
                           f"+- {fit['r2_std']:.3f}), test RMSE {fit['rmse_mean']:.4g}")
        two = summary.get("count_2d", {})
        if "skipped" in two:
            typer.echo(f"2D vs 3D: skipped ({two['skipped']})")
        else:
            typer.echo(f"2D vs 3D on {two['panicles']} panicles whole in four views: test R^2 3D {two['three_d']['r2_mean']:.3f}, "
                       f"2D {two['two_d']['r2_mean']:.3f}; median spread of the four 2D estimates {100 * two['spread_median']:.0f} %")
        if summary["rows_dropped"]:
            typer.echo(f"left out (not ok or missing values): {', '.join(summary['rows_dropped'][:10])}")
        figures = sorted(p.name for p in out.glob("*.png"))
        typer.echo(f"report: {out}/regression.json, regression.csv, {', '.join(figures)}")
        if predict is not None:
            p = summary["predictions"]
            typer.echo(f"predictions for {p['panicles']} panicles of {predict} ({p['with_count']} with a count, "
                       f"{p['with_weight']} with a weight): {out}/predictions.csv")


def _config(config_file: Path | None, *, seeds: str | None = None, ablation: str | None = None,
            checkpoint: Path | None = None, spacing: float | None = None, figures: bool | None = None):
    """The config file's settings (or the defaults), then the options given on the command line."""
    import dataclasses

    from phenoskel.config import read_config
    from phenoskel.sorghum.pipeline import SorghumConfig

    config = SorghumConfig() if config_file is None else read_config(config_file, SorghumConfig)
    if spacing is not None and not spacing > 0:
        raise ValueError(f"--spacing must be a positive number of metres, got {spacing}")
    given = {"seeds": seeds, "ablation": ablation, "figures": figures,
             "checkpoint": None if checkpoint is None else str(checkpoint)}
    config = dataclasses.replace(config, **{k: v for k, v in given.items() if v is not None})
    if spacing is not None:
        config = dataclasses.replace(config, views=dataclasses.replace(config.views, spacing=spacing))
    return config


def _set_threads(threads: int | None) -> None:
    if threads is not None:
        if threads < 1:
            raise ValueError(f"--threads must be >= 1, got {threads}")
        import torch

        torch.set_num_threads(threads)


def _checkpoint(path: Path | None) -> Path:
    from phenoskel.sorghum.seed_model import DEFAULT_CHECKPOINT

    return DEFAULT_CHECKPOINT if path is None else path


def _load_model(path: Path | None, *, device: str = "cpu"):
    from phenoskel.sorghum.seed_model import load_seed_checkpoint, resolve_checkpoint

    return load_seed_checkpoint(resolve_checkpoint(path), device=device)


def _mirrors(mirrors: int | None, meta: dict) -> int:
    """``--mirrors``, checked, or the checkpoint's own."""
    from phenoskel.sorghum.seed_model import MIRRORS, checkpoint_mirrors, is_mirror_count

    if mirrors is None:
        return checkpoint_mirrors(meta)
    if not is_mirror_count(mirrors):
        raise ValueError(f"--mirrors must be one of {', '.join(map(str, MIRRORS))}, got {mirrors}")
    return mirrors


def _seed_scale(scale: float | None, meta: dict, first_image) -> float:
    """``scale``, or the one :func:`phenoskel.sorghum.seed_model.seed_scale_for` gives the
    first image's width."""
    if scale is not None:
        return scale
    from phenoskel.sorghum.seed_data import read_seed_image
    from phenoskel.sorghum.seed_model import seed_scale_for

    return seed_scale_for(meta, read_seed_image(first_image).shape[1])
