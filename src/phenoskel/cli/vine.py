"""``phenoskel vine ...`` commands: pipeline on one scan, batch over a dataset, pruning weight."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

import typer

from phenoskel.cli._common import EXECUTOR_HELP, SCHEDULER_HELP, WORKERS_HELP, Executor, report_batch, user_errors, warn

app = typer.Typer(help="Grapevine pipeline (thesis Ch. 5).", no_args_is_help=True)

Labels = Literal["model", "given"]  # VinePipelineConfig.labels
_LABELS_HELP = "Class masks: 'model' (segmentation model) or 'given' (the scan's own labels, for ablation)."
_CHECKPOINT_HELP = "Segmentation checkpoint (.pt with its .json); default: the shipped UNet."
_MODEL_HELP = "A pruning-weight model saved by 'vine pruning-weight --save-model': adds a predicted weight."
_CONFIG_HELP = ("Pipeline settings, YAML or JSON, nested like VinePipelineConfig (start from "
                "'phenoskel config show vine'); options given on the command line override it.")
_FORCE_HELP = "Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."


@app.command("run")
def run(
    scan: Path = typer.Argument(..., help="Scan folder (phenoskel scan format or a real-scan folder)."),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder: new, empty or an earlier 'vine run' result (replaced atomically)."),
    labels: Optional[Labels] = typer.Option(None, "--labels", help=_LABELS_HELP + " Default: model."),
    checkpoint: Path = typer.Option(None, "--checkpoint", help=_CHECKPOINT_HELP),
    model: Path = typer.Option(None, "--model", help=_MODEL_HELP),
    overlays: bool = typer.Option(None, "--overlays/--no-overlays", help="Write a Fig. 5.9 overlay per image (default: on)."),
    config_file: Path = typer.Option(None, "--config", help=_CONFIG_HELP),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Run the vine pipeline of Fig. 5.2 on one scan: fused clouds, skeleton, IoU, phenotypes."""
    with user_errors():
        from phenoskel.outputs import check_out
        from phenoskel.vine.pipeline import COMMAND, run_scan

        check_out(out, command=COMMAND, inputs=[scan, checkpoint, model, config_file], force=force)
        config = _config(config_file, labels=labels, checkpoint=checkpoint, overlays=overlays)
        result = run_scan(scan, out, config, pruning_model=_load_model(model), force=force)
        p = result.phenotypes
        typer.echo(f"{result.scan}: {p['clusters']} skeleton clusters, mean reprojection IoU {p['iou_mean']:.3f}, "
                   f"skeleton length {p['skeleton_length']:.2f} m, {result.timings['total']:.1f} s")
        if "pruning_weight_predicted_kg" in p:
            typer.echo(f"predicted pruning weight: {p['pruning_weight_predicted_kg']:.3f} kg")
        typer.echo(f"phenotypes: {out / 'phenotypes.json'}")
        typer.echo(f"skeleton:   {out / 'skeleton'}/ (skeleton.ply, segments.csv, skeleton.swc)")
        typer.echo(f"clouds:     {out / 'clouds'}/cane.ply, cordon.ply")
        if config.overlays:
            typer.echo(f"overlays:   {out / 'figures'}/overlay_<frame>.png")


@app.command("batch")
def batch(
    dataset: Path = typer.Argument(..., help="Folder of scan folders."),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder: one subfolder per scan plus phenotypes.csv/.parquet; new, empty or an earlier 'vine batch' result (resumed)."),
    workers: int = typer.Option(1, "--workers", help=WORKERS_HELP),
    executor: Executor = typer.Option("processes", "--executor", help=EXECUTOR_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    labels: Optional[Labels] = typer.Option(None, "--labels", help=_LABELS_HELP + " Default: model."),
    checkpoint: Path = typer.Option(None, "--checkpoint", help=_CHECKPOINT_HELP),
    model: Path = typer.Option(None, "--model", help=_MODEL_HELP),
    overlays: bool = typer.Option(None, "--overlays/--no-overlays", help="Write a Fig. 5.9 overlay per image (default: on)."),
    config_file: Path = typer.Option(None, "--config", help=_CONFIG_HELP),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP + " Also recompute scans finished with other settings."),
) -> None:
    """Run the pipeline on every scan of DATASET; finished scans are skipped, failures reported."""
    with user_errors():
        from phenoskel.batch import COMMAND, run_batch
        from phenoskel.outputs import check_out

        check_out(out, command=COMMAND, inputs=[dataset, checkpoint, model, config_file], force=force)
        config = _config(config_file, labels=labels, checkpoint=checkpoint, overlays=overlays)
        result = run_batch(dataset, out, config=config, workers=workers, executor=executor,
                           scheduler=scheduler, pruning_model=_load_model(model), force=force)
        report_batch(result, out / 'phenotypes.csv')


def _config(config_file: Path | None, *, labels: str | None, checkpoint: Path | None, overlays: bool | None):
    """The config file's settings (or the defaults), then the options given on the command line."""
    import dataclasses

    from phenoskel.config import read_config
    from phenoskel.vine.pipeline import VinePipelineConfig

    config = VinePipelineConfig() if config_file is None else read_config(config_file, VinePipelineConfig)
    if checkpoint is not None and not Path(checkpoint).is_file():
        raise FileNotFoundError(f"segmentation checkpoint {checkpoint} does not exist")
    given = {"labels": labels, "checkpoint": None if checkpoint is None else str(checkpoint), "overlays": overlays}
    return dataclasses.replace(config, **{k: v for k, v in given.items() if v is not None})


def _load_model(path: Path | None):
    if path is None:
        return None
    from phenoskel.vine.pruning import PruningModel

    return PruningModel.load(path)


@app.command("pruning-weight")
def pruning_weight(
    table: Path = typer.Argument(..., help="Phenotype table (CSV or Parquet) with a pruning_weight column (kg)."),
    out: Path = typer.Option(None, "--out", "-o", help="Folder for the report, figures and JSON (new, empty or an earlier 'vine pruning-weight' result; replaced atomically)."),
    save_model: Path = typer.Option(None, "--save-model", help="Write the model fitted on all rows (JSON)."),
    model: Path = typer.Option(None, "--model", help="Apply a saved model to the table instead of fitting."),
    folds: int = typer.Option(100, "--folds", help="Random 70/30 splits (Sec. 5.5.2: 100)."),
    seed: int = typer.Option(0, "--seed"),
    force: bool = typer.Option(False, "--force", help=_FORCE_HELP),
) -> None:
    """Fit and assess the pruning-weight model of Sec. 5.5 (Table 5.1, Fig. 5.13, Fig. 5.14)."""
    with user_errors():
        from phenoskel.outputs import check_out, check_out_file
        from phenoskel.vine import pruning

        if out is not None:
            check_out(out, command=_PRUNING_COMMAND, inputs=[table, model], force=force)
        if save_model is not None:
            check_out_file(save_model, inputs=[table, model], option="--save-model")
        data = pruning.read_table(table)
        if model is not None:
            saved = pruning.PruningModel.load(model)
            data, dropped = pruning.complete_rows(data, saved.features)
            _warn_dropped(table, dropped)
            _apply_model(saved, data, out, inputs=[table, model], force=force)
            return
        config = pruning.PruningConfig(folds=folds, seed=seed)
        report = pruning.pruning_report(data, config=config)
        _warn_dropped(table, report.rows_dropped)
        typer.echo(f"{report.rows_used} vines ({len(report.rows_dropped)} left out for missing values), "
                   f"{config.folds} random 70/30 splits\n")
        typer.echo(pruning.format_table_5_1(report.methods))
        typer.echo("\nLasso coefficients (kg per std; 0 = not selected):")
        for name, coef in report.lasso.items():
            typer.echo(f"  {name:<20}{coef:+.4f}")
        typer.echo("\nDrop one variable (Fig. 5.14):\n" + pruning.format_drop_one(report.methods["Ours"], report.drop_one))
        weights = ", ".join(f"{n}: {c:.3f}" for n, c in zip(report.model.features, report.model.coef))
        typer.echo(f"\nModel weights (z-scored): {{{weights}}}")
        if out is not None:
            from phenoskel.outputs import result_folder

            with result_folder(out, command=_PRUNING_COMMAND, inputs=[table, model], force=force) as folder:
                pruning.write_report(report, data, folder, config=config)
            typer.echo(f"report: {out}/table_5_1.txt, residuals.png, drop_one.png, report.json")
        if save_model is not None:
            report.model.save(save_model)
            typer.echo(f"model: {save_model}")


_PRUNING_COMMAND = "vine pruning-weight"


def _warn_dropped(table: Path, dropped: list[str]) -> None:
    if dropped:
        shown = ", ".join(dropped[:10]) + (f" and {len(dropped) - 10} more" if len(dropped) > 10 else "")
        warn(f"{table}: {len(dropped)} rows left out for missing or non-finite values: {shown}")


def _apply_model(model, data, out: Path | None, *, inputs, force: bool) -> None:
    predicted = model.predict(data)
    names = data["scan"].astype(str) if "scan" in data.columns else data.index.astype(str)
    table = data.assign(predicted_pruning_weight=predicted)[[*([c for c in ["scan"] if c in data.columns]), "predicted_pruning_weight"]]
    for name, value in zip(names, predicted):
        typer.echo(f"{name}\t{value:.3f} kg")
    if out is not None:
        from phenoskel.atomic import atomic_path
        from phenoskel.outputs import result_folder

        with result_folder(out, command=_PRUNING_COMMAND, inputs=inputs, force=force) as folder:
            with atomic_path(folder / "predictions.csv") as tmp:
                table.to_csv(tmp, index=False)
        typer.echo(f"predictions: {out / 'predictions.csv'}")
