"""Run the vine pipeline over every scan of a dataset: resumable, one table, failures isolated.

    phenoskel vine batch DATASET --out DIR [--workers N]

- DIR is a resumable result folder (:func:`phenoskel.outputs.resumable_folder`): new, empty,
  or an earlier ``vine batch`` result; never the dataset or a folder inside or around it.
- Every scan folder under DATASET (phenoskel scan format, or a real-scan folder) gets its own
  results folder ``DIR/<scan>``, written atomically by :func:`phenoskel.vine.pipeline.run_scan`.
- A scan is finished when its results folder holds a ``phenotypes.json`` and was computed
  with the same settings (the settings hash in its manifest, see
  :func:`phenoskel.vine.pipeline.pipeline_settings`); finished scans are not recomputed, so
  a killed batch resumes where it stopped (a half-written ``.<scan>.partial`` is redone).
- Results computed with other settings are refused, naming the difference, unless ``force``
  is given: then they are recomputed. The table never mixes settings.
- A scan that fails is reported with its reason; the others go on.
- ``DIR/phenotypes.csv`` and ``DIR/phenotypes.parquet``: one row per scan, with the measured
  pruning weight when the dataset knows it (``dataset.csv`` or the scan's ground truth) and
  the settings hash; ``DIR/timings.csv``: seconds per stage of each scan (kept out of the
  phenotype table, which is byte-identical for the same scans and settings).
- ``workers > 1`` runs scans in local processes (``concurrent.futures``).
"""

from __future__ import annotations

import json
import os
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from phenoskel.atomic import atomic_path
from phenoskel.outputs import read_manifest, resumable_folder
from phenoskel.vine.pipeline import RESULT_FILE, VinePipelineConfig, pipeline_settings, run_scan, settings_hash

COMMAND = "vine batch"
TABLE_NAME = "phenotypes"
TIMINGS_NAME = "timings.csv"


@dataclass
class BatchResult:
    """Outcome of :func:`run_batch`: the table and which scans were computed, skipped, failed."""

    table: object  # pandas.DataFrame
    computed: list[str]
    skipped: list[str]
    failed: dict[str, str]


def find_scans(dataset: str | os.PathLike) -> list[Path]:
    """Scan folders directly under ``dataset``, sorted by name.

    A scan folder holds a ``scan.json`` (phenoskel format), a calibration file (generic
    real-scan layout) or ``rectified_cam0_images`` (lab layout).
    """
    dataset = Path(dataset)
    if not dataset.is_dir():
        raise FileNotFoundError(f"{dataset}: dataset folder not found")
    markers = ("scan.json", "calibration.json", "calibration.yaml", "calibration.yml", "rectified_cam0_images")
    scans = [p for p in sorted(dataset.iterdir()) if p.is_dir() and not p.name.startswith(".")
             and any((p / m).exists() for m in markers)]
    if not scans:
        raise ValueError(f"{dataset}: no scan folders found (folders with scan.json or a calibration file)")
    return scans


def is_finished(result_folder: str | os.PathLike, settings: str | None = None) -> bool:
    """True when ``result_folder`` holds a complete pipeline result (of the settings hash
    ``settings`` when given, see :func:`phenoskel.vine.pipeline.settings_hash`)."""
    folder = Path(result_folder)
    if not (folder / RESULT_FILE).is_file():
        return False
    return settings is None or (read_manifest(folder) or {}).get("settings_hash") == settings


def settings_difference(old: dict, new: dict) -> list[str]:
    """``"key: old -> new"`` for every setting (dotted keys) that differs between two
    :func:`phenoskel.vine.pipeline.pipeline_settings`.

    Examples
    --------
    >>> settings_difference({"labels": "given", "icp": {"scales": [4, 2]}}, {"labels": "model", "icp": {"scales": [4, 2]}})
    ["labels: 'given' -> 'model'"]
    """
    old, new = _flatten(old), _flatten(new)
    return [f"{key}: {old.get(key)!r} -> {new.get(key)!r}" for key in sorted(set(old) | set(new))
            if old.get(key) != new.get(key)]


def run_batch(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    *,
    config: VinePipelineConfig | None = None,
    workers: int = 1,
    pruning_model=None,
    progress: bool = True,
    only: list[str] | None = None,
    force: bool = False,
) -> BatchResult:
    """Run the pipeline on every unfinished scan of ``dataset`` and write the phenotype table.

    Parameters
    ----------
    dataset, out : path
        Folder of scans; folder of results (created).
    config : VinePipelineConfig, optional
    workers : int
        1 runs scans one after the other in this process; more uses that many processes.
    pruning_model : PruningModel, optional
        Adds each scan's predicted pruning weight.
    progress : bool
        Show a progress bar.
    only : list of str, optional
        Restrict the batch (and the table) to these scan names.
    force : bool
        Replace ``out`` when it is another command's result, and recompute scans finished
        with other settings (without it, such scans stop the batch before any work).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    config = config or VinePipelineConfig()
    scans = find_scans(dataset)
    _measured_weights(Path(dataset))  # a bad dataset.csv fails now, not after every scan ran
    if only is not None:
        unknown = sorted(set(only) - {s.name for s in scans})
        if unknown:
            raise ValueError(f"{dataset}: no scan folder(s) {unknown}")
        scans = [s for s in scans if s.name in set(only)]
    settings = pipeline_settings(config, pruning_model)
    digest = settings_hash(settings)
    out = resumable_folder(out, command=COMMAND, inputs=[dataset, config.checkpoint], force=force)
    stale = [s.name for s in scans if is_finished(out / s.name) and not is_finished(out / s.name, digest)]
    if stale and not force:
        old = (read_manifest(out / stale[0]) or {}).get("settings", {})
        change = "; ".join(settings_difference(old, settings)) or "no settings recorded"
        more = f" (and {len(stale) - 1} more)" if len(stale) > 1 else ""
        raise ValueError(f"{out / stale[0]}{more} was computed with other settings ({change}); "
                         "use another --out, or --force to recompute")
    skipped = [s.name for s in scans if is_finished(out / s.name, digest)]
    todo = [s for s in scans if s.name not in skipped]
    failed: dict[str, str] = {}
    computed: list[str] = []
    with _progress_bar(len(scans), len(skipped), enabled=progress) as advance:
        for name, error in _run_all(todo, out, config, workers, pruning_model):
            if error is None:
                computed.append(name)
            else:
                failed[name] = error
            advance(name, error)
    table = _table(scans, out, failed, dataset, digest)
    _write_table(table, out)
    _write_timings(scans, out, table)
    return BatchResult(table, sorted(computed), skipped, failed)


def _run_all(todo, out, config, workers, pruning_model):
    """Yield ``(scan name, error message or None)`` as scans finish."""
    model = None if pruning_model is None else pruning_model.to_dict()
    if workers == 1:
        for scan in todo:
            yield scan.name, _run_one(scan, out / scan.name, config, model)
        return
    # Workers start fresh ("spawn"): the numba renderer's OpenMP runtime is not fork-safe.
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_run_one, scan, out / scan.name, config, model): scan.name for scan in todo}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except Exception as exc:  # the worker process itself died
                yield futures[future], f"{type(exc).__name__}: {exc}"


def _run_one(scan: Path, result_folder: Path, config: VinePipelineConfig, model: dict | None) -> str | None:
    """Run one scan; return None on success or the reason it failed (never raises)."""
    from phenoskel.vine.pruning import PruningModel

    try:
        run_scan(scan, result_folder, config, pruning_model=None if model is None else PruningModel.from_dict(model))
        return None
    except Exception as exc:  # one bad scan must not stop the batch
        return f"{type(exc).__name__}: {exc}"


def _table(scans: list[Path], out: Path, failed: dict[str, str], dataset, digest: str):
    import pandas as pd

    measured = _measured_weights(Path(dataset))
    rows = []
    for scan in scans:
        row = {"scan": scan.name, "status": "failed" if scan.name in failed else "missing", "error": failed.get(scan.name, "")}
        if scan.name not in failed and is_finished(out / scan.name, digest):
            phenotypes = _flatten(json.loads((out / scan.name / RESULT_FILE).read_text()))
            phenotypes["scan_name"] = phenotypes.pop("scan", scan.name)  # the folder name is the key
            row.update(phenotypes)
            row["status"] = "ok"
            row["settings"] = digest
        if scan.name in measured:
            row["pruning_weight"] = measured[scan.name]
        elif "truth.pruning_weight_kg" in row:
            row["pruning_weight"] = row["truth.pruning_weight_kg"]
        rows.append(row)
    return pd.DataFrame(rows)


def _write_timings(scans: list[Path], out: Path, table) -> None:
    """Seconds per stage of each scan in the table, beside it (timings differ run to run)."""
    import pandas as pd

    ok = set(table.loc[table["status"] == "ok", "scan"])
    rows = []
    for scan in scans:
        path = out / scan.name / "timings.json"
        if scan.name in ok and path.is_file():
            rows.append({"scan": scan.name, **json.loads(path.read_text())})
    with atomic_path(out / TIMINGS_NAME) as tmp:
        pd.DataFrame(rows, columns=None if rows else ["scan"]).to_csv(tmp, index=False)


def _flatten(phenotypes: dict) -> dict:
    """One table row: scalar phenotypes, skeleton summary and truth checks as dotted columns."""
    row = {}
    for key, value in phenotypes.items():
        if key == "iou_per_image":
            continue
        if isinstance(value, dict):
            for sub, inner in _flatten(value).items():
                row[f"{key}.{sub}"] = inner
        else:
            row[key] = value
    return row


def _measured_weights(dataset: Path) -> dict[str, float]:
    """Pruning weights (kg) from ``dataset.csv`` when it has them (validated by
    :func:`phenoskel.datasets.read_dataset_table`: errors name the row and column)."""
    from phenoskel.datasets import read_dataset_table
    from phenoskel.datasets.schema import DatasetRow, validate

    path = dataset / "dataset.csv"
    if not path.is_file():
        return {}
    weights = {}
    for number, row in enumerate(read_dataset_table(dataset), start=1):
        column = "pruning_weight_kg" if "pruning_weight_kg" in row else "pruning_weight"
        checked = validate(DatasetRow, {"scan": row["scan"], "pruning_weight_kg": row.get(column) or ""}, path,
                           context=f"row {number}: column {column}: ")
        weight = checked.pruning_weight_kg
        if weight is not None and weight == weight:  # NaN: not measured
            weights[row["scan"]] = weight
    return weights


def _write_table(table, out: Path) -> None:
    for suffix, write in ((".csv", lambda t, p: t.to_csv(p, index=False)), (".parquet", lambda t, p: t.to_parquet(p, index=False))):
        path = out / f"{TABLE_NAME}{suffix}"
        with atomic_path(path) as tmp:
            write(table, tmp)


class _progress_bar:
    """A rich progress bar over scans; a no-op when disabled."""

    def __init__(self, total: int, done: int, *, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, done, enabled

    def __enter__(self):
        if not self.enabled:
            return lambda name, error: None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(TextColumn("scans"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                                 TextColumn("{task.description}"))
        self.progress.start()
        self.task = self.progress.add_task("", total=self.total, completed=self.done)

        def advance(name: str, error: str | None) -> None:
            if error is not None:
                self.progress.console.print(f"[red]failed[/red] {name}: {error}")
            self.progress.update(self.task, advance=1, description=name)

        return advance

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.progress.stop()
