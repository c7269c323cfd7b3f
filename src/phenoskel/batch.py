"""Run a crop's pipeline over every scan of a dataset: resumable, one table, failures isolated.

    phenoskel vine batch DATASET --out DIR [--workers N] [--executor processes|dask] [--scheduler ADDRESS]
    phenoskel sorghum batch DATASET --out DIR [--workers N] [--executor processes|dask] [--scheduler ADDRESS]

One machinery for both crops; a crop supplies a :class:`CropBatch`: its per-scan runner, the
settings that shape a result, the result file that marks a finished scan, the table's name and
what ``dataset.csv`` adds to each row (:data:`VINE`, :data:`SORGHUM`).

- DIR is a resumable result folder (:func:`phenoskel.outputs.resumable_folder`): new, empty,
  or an earlier result of the same batch command; never the dataset or a folder inside or
  around it.
- Every scan folder under DATASET (phenoskel scan format, or a real-scan folder) gets its own
  results folder ``DIR/<scan>``, written atomically by the crop's runner
  (:func:`phenoskel.vine.pipeline.run_scan`, :func:`phenoskel.sorghum.pipeline.run_panicle_scan`).
- A scan is finished when its results folder holds the crop's result file (``phenotypes.json``,
  ``result.json``) and was computed with the same settings (the settings hash in its manifest,
  :func:`phenoskel.outputs.settings_hash` of the crop's settings); finished scans are not
  recomputed, so a killed batch resumes where it stopped (a half-written ``.<scan>.partial``
  is redone).
- Results computed with other settings are refused, naming the difference, unless ``force``
  is given: then they are recomputed. The table never mixes settings.
- A scan that fails is reported with its reason; the others go on.
- ``DIR/<table>.csv`` and ``DIR/<table>.parquet``: one row per scan (``phenotypes`` for vines,
  with the measured pruning weight when the dataset knows it; ``counts`` for panicles, with
  the truth columns of ``dataset.csv`` as ``truth.<column>``) and the settings hash;
  ``DIR/timings.csv``: seconds per stage of each scan (kept out of the table, which is
  byte-identical for the same scans and settings).
- The executor (:data:`EXECUTORS`) runs the scans: ``processes`` runs them one after the other
  in this process (``workers=1``) or in that many local processes (``concurrent.futures``);
  ``dask`` hands them to a dask.distributed cluster, a ``LocalCluster`` of ``workers``
  single-threaded worker processes, or the running scheduler at ``scheduler`` (its workers
  must see DATASET and DIR at the same paths and have phenoskel installed). A worker that dies
  while it runs a scan is replaced and the scan runs again elsewhere (the scheduler's
  ``allowed-failures`` times, then the scan is reported failed); every task first checks
  whether its scan is finished, so a rerun never recomputes a finished scan, and the rerun
  scan's half-written ``.<scan>.partial`` is replaced. Both executors give the same table.
  Every worker runs on its share of its host's cores (:mod:`phenoskel.threads`); on a running
  scheduler's cluster the share assumes one worker process per host (``dask worker``'s default).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import uuid
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from phenoskel.atomic import atomic_path
from phenoskel.outputs import read_manifest, remove_swap_leftovers, resumable_folder, settings_hash
from phenoskel.threads import share_cores

TIMINGS_NAME = "timings.csv"
EXECUTORS = ("processes", "dask")
# Seconds to wait for a dask scheduler: long enough for a busy one, short enough that a wrong
# address is reported before the user gives up.
SCHEDULER_TIMEOUT = 10.0


@dataclass(frozen=True)
class CropBatch:
    """What a crop supplies to the batch machinery. The callables must be module-level
    functions (worker processes receive them by reference).

    Attributes
    ----------
    crop : str, e.g. ``"vine"``.
    command : str, the batch command recorded in DIR's manifest, e.g. ``"vine batch"``.
    result_file : str, written last into a scan's results folder: its presence marks the scan done.
    table_name : str, stem of the table files.
    run : ``run(scan_path, result_folder, config, options) -> None``; raises on failure.
    settings : ``settings(config, options) -> dict`` of plain JSON values, everything that
        shapes a result; its :func:`~phenoskel.outputs.settings_hash` must be the
        ``settings_hash`` the runner records in each result's manifest.
    measured : ``measured(dataset) -> {scan: {column: value}}``, what ``dataset.csv`` adds to
        the rows; raises ``ValueError`` naming the row and column on a bad table (called
        before any scan runs).
    finish_row : ``finish_row(row, measured) -> row``, adds the measured columns to a row.
    default_config : ``default_config() -> config`` used when none is given.
    """

    crop: str
    command: str
    result_file: str
    table_name: str
    run: Callable
    settings: Callable
    measured: Callable
    finish_row: Callable
    default_config: Callable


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


def is_finished(result_folder: str | os.PathLike, settings: str | None = None, *, result_file: str = "phenotypes.json") -> bool:
    """True when ``result_folder`` holds a complete pipeline result (``result_file``; of the
    settings hash ``settings`` when given, see :func:`phenoskel.outputs.settings_hash`)."""
    folder = Path(result_folder)
    if not (folder / result_file).is_file():
        return False
    return settings is None or (read_manifest(folder) or {}).get("settings_hash") == settings


def settings_difference(old: dict, new: dict) -> list[str]:
    """``"key: old -> new"`` for every setting (dotted keys) that differs between two
    settings dicts (:func:`phenoskel.vine.pipeline.pipeline_settings`, ...).

    Examples
    --------
    >>> settings_difference({"labels": "given", "icp": {"scales": [4, 2]}}, {"labels": "model", "icp": {"scales": [4, 2]}})
    ["labels: 'given' -> 'model'"]
    """
    old, new = _flatten(old, table=False), _flatten(new, table=False)
    return [f"{key}: {old.get(key)!r} -> {new.get(key)!r}" for key in sorted(set(old) | set(new))
            if old.get(key) != new.get(key)]


def run_batch(
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    *,
    config=None,
    workers: int = 1,
    executor: str = "processes",
    scheduler: str | None = None,
    pruning_model=None,
    progress: bool = True,
    only: list[str] | None = None,
    force: bool = False,
) -> BatchResult:
    """Run the vine pipeline on every unfinished scan of ``dataset`` and write the phenotype table.

    Parameters
    ----------
    dataset, out : path
        Folder of scans; folder of results (created).
    config : VinePipelineConfig, optional
    workers : int
        Worker processes: with ``executor="processes"`` 1 runs scans one after the other in
        this process and more uses that many processes; with ``"dask"`` and no scheduler, the
        workers of the LocalCluster (with a scheduler, its cluster's workers run the scans).
    executor : {"processes", "dask"}
        Who runs the scans (:data:`EXECUTORS`); ``"dask"`` needs ``pip install 'phenoskel[dask]'``.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``), only with ``"dask"``; an
        unreachable one is an ``OSError`` naming it after :data:`SCHEDULER_TIMEOUT` seconds.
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
    config = config or VINE.default_config()
    options = None if pruning_model is None else pruning_model.to_dict()
    return run_crop_batch(VINE, dataset, out, config=config, options=options, inputs=[config.checkpoint],
                          workers=workers, executor=executor, scheduler=scheduler, progress=progress, only=only,
                          force=force)


def run_crop_batch(
    crop: CropBatch,
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    *,
    config=None,
    options=None,
    inputs=(),
    workers: int = 1,
    executor: str = "processes",
    scheduler: str | None = None,
    progress: bool = True,
    only: list[str] | None = None,
    force: bool = False,
) -> BatchResult:
    """Run ``crop``'s pipeline on every unfinished scan of ``dataset`` and write its table.

    ``config`` and ``options`` (plain, picklable values) go to the crop's runner and settings;
    ``inputs`` are further files the batch reads (a checkpoint), checked against ``out``. The
    other parameters are those of :func:`run_batch`.

    Examples
    --------
    >>> result = run_crop_batch(SORGHUM, "data/generated/panicles", "results/panicles",
    ...                         executor="dask", workers=2)  # doctest: +SKIP
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise ValueError(f"a scheduler ({scheduler}) needs the dask executor")
    config = crop.default_config() if config is None else config
    scans = find_scans(dataset)
    measured = crop.measured(Path(dataset))  # a bad dataset.csv fails now, not after every scan ran
    if only is not None:
        unknown = sorted(set(only) - {s.name for s in scans})
        if unknown:
            raise ValueError(f"{dataset}: no scan folder(s) {unknown}")
        scans = [s for s in scans if s.name in set(only)]
    settings = crop.settings(config, options)
    digest = settings_hash(settings)
    out = resumable_folder(out, command=crop.command, inputs=[dataset, *inputs], force=force)

    def finished(name: str, wanted: str | None = None) -> bool:
        return is_finished(out / name, wanted, result_file=crop.result_file)

    stale = [s.name for s in scans if finished(s.name) and not finished(s.name, digest)]
    if stale and not force:
        old = (read_manifest(out / stale[0]) or {}).get("settings", {})
        change = "; ".join(settings_difference(old, settings)) or "no settings recorded"
        more = f" (and {len(stale) - 1} more)" if len(stale) > 1 else ""
        raise ValueError(f"{out / stale[0]}{more} was computed with other settings ({change}); "
                         "use another --out, or --force to recompute")
    skipped = [s.name for s in scans if finished(s.name, digest)]
    for name in skipped:  # a worker killed right after swapping a --force result in leaves the old one hidden
        remove_swap_leftovers(out / name)
    todo = [s for s in scans if s.name not in skipped]
    failed: dict[str, str] = {}
    computed: list[str] = []
    with _progress_bar(len(scans), len(skipped), enabled=progress) as advance:
        for name, error in _run_all(crop, todo, out, config, options, digest, workers=workers, executor=executor,
                                    scheduler=scheduler):
            if error is None:
                computed.append(name)
            else:
                failed[name] = error
            advance(name, error)
    table = _table(crop, scans, out, failed, measured, digest)
    _write_table(table, out, crop.table_name)
    _write_timings(scans, out, table)
    return BatchResult(table, sorted(computed), skipped, failed)


def _run_all(crop, todo, out, config, options, digest, *, workers, executor, scheduler):
    """Yield ``(scan name, error message or None)`` as scans finish."""
    tasks = [(crop, scan, out / scan.name, config, options, digest) for scan in todo]
    if not tasks:
        return
    if executor == "dask":
        yield from _run_dask(tasks, workers=workers, scheduler=scheduler)
    elif workers == 1:
        for task in tasks:
            yield task[1].name, _run_one(*task)
    else:
        yield from _run_processes(tasks, workers=workers)


def _run_processes(tasks, *, workers):
    # Workers start fresh ("spawn"): the numba renderer's OpenMP runtime is not fork-safe. Each
    # takes its share of the cores (phenoskel.threads): threads beyond the cores only spin.
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=share_cores, initargs=(workers,)) as pool:
        futures = {pool.submit(_run_one, *task): task[1].name for task in tasks}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except Exception as exc:  # the worker process itself died
                yield futures[future], f"{type(exc).__name__}: {exc}"


def _absolute_checkpoint(config):
    """``config`` with its ``checkpoint`` (a path, or None for the shipped model) made absolute."""
    checkpoint = getattr(config, "checkpoint", None)
    if checkpoint is None or not dataclasses.is_dataclass(config):
        return config
    return dataclasses.replace(config, checkpoint=str(Path(checkpoint).resolve()))


def _run_dask(tasks, *, workers, scheduler):
    """Run the tasks on a dask.distributed cluster. The scheduler reruns the task of a worker
    that dies; ``retries`` stays 0 because a task never raises (a failing scan returns its
    reason, and would fail the same way again)."""
    with _dask_client(workers=workers, scheduler=scheduler) as client:
        from dask.distributed import as_completed as dask_completed

        # Absolute paths: a worker's working folder is not this process's. A fresh key per
        # task: two batches on one shared scheduler never share a result.
        local_processes = workers if scheduler is None else 1  # a remote host's worker count is not known here
        futures = {client.submit(_run_on_dask_worker, local_processes, crop, scan.resolve(), folder,
                                 _absolute_checkpoint(config), options, digest,
                                 key=f"phenoskel_{crop.crop}-{scan.name}-{uuid.uuid4().hex}"): scan.name
                   for crop, scan, folder, config, options, digest in tasks}
        for future in dask_completed(futures, loop=client.loop):
            name = futures.pop(future)
            try:
                error = future.result()
            except Exception as exc:  # KilledWorker: every worker that tried it died
                error = f"{type(exc).__name__}: {_first_line(exc)}"
            future.release()  # the answer is read: nothing for a dying worker to lose
            yield name, error


def _run_on_dask_worker(processes: int, *task) -> str | None:
    """:func:`_run_one` on this worker's share of its host's cores (``processes`` worker
    processes there, each with its task threads). Set per task: numba's thread count belongs to
    the calling thread, and a dask worker runs tasks on its own threads."""
    _share_worker_cores(processes)
    return _run_one(*task)


def _share_worker_cores(processes: int) -> int:
    """Set and return this dask task's threads: host cores // (worker processes x their threads)."""
    from dask.distributed import get_worker

    return share_cores(processes * get_worker().state.nthreads)


@contextlib.contextmanager
def _dask_client(*, workers, scheduler):
    """A client of a new LocalCluster (``workers`` single-threaded processes, no dashboard)
    or of the scheduler at ``scheduler``; closed (and the LocalCluster stopped) on exit."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ValueError("the dask executor needs dask.distributed: pip install 'phenoskel[dask]'") from None
    if scheduler is None:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster, set_as_default=False) as client:
            yield client
        return
    _probe_scheduler(scheduler)
    with Client(scheduler, timeout=SCHEDULER_TIMEOUT, set_as_default=False) as client:
        yield client


def _probe_scheduler(address: str) -> None:
    """Raise ``OSError`` naming ``address`` unless a dask scheduler answers there. A bare
    connection first: a ``Client`` that fails to connect hangs the interpreter's exit."""
    import asyncio

    from distributed.comm import connect

    async def handshake():
        comm = await connect(address, timeout=SCHEDULER_TIMEOUT)
        await comm.close()

    try:
        asyncio.run(handshake())
    except (OSError, ValueError, TypeError) as exc:  # refused, timed out, or not an address
        raise OSError(f"dask scheduler {address} is unreachable ({_first_line(exc)})") from None
    except Exception as exc:  # most often something answered, but not in dask's protocol
        raise OSError(f"dask scheduler {address}: no dask handshake ({type(exc).__name__}: {_first_line(exc)}); "
                      "is a dask scheduler listening there?") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _run_one(crop: CropBatch, scan: Path, result_folder: Path, config, options, digest: str) -> str | None:
    """Run one scan unless its result is already there with these settings (a task that an
    executor runs again after a worker died may find it finished); return None on success or
    the reason it failed (never raises)."""
    if is_finished(result_folder, digest, result_file=crop.result_file):
        return None
    try:
        crop.run(scan, result_folder, config, options)
        return None
    except Exception as exc:  # one bad scan must not stop the batch
        return f"{type(exc).__name__}: {exc}"


def _table(crop: CropBatch, scans: list[Path], out: Path, failed: dict[str, str], measured: dict, digest: str):
    import pandas as pd

    rows = []
    for scan in scans:
        row = {"scan": scan.name, "status": "failed" if scan.name in failed else "missing", "error": failed.get(scan.name, "")}
        if scan.name not in failed and is_finished(out / scan.name, digest, result_file=crop.result_file):
            phenotypes = _flatten(json.loads((out / scan.name / crop.result_file).read_text()))
            phenotypes["scan_name"] = phenotypes.pop("scan", scan.name)  # the folder name is the key
            row.update(phenotypes)
            row["status"] = "ok"
            row["settings"] = digest
        rows.append(crop.finish_row(row, measured.get(scan.name, {})))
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


_NOT_IN_TABLE = ("iou_per_image", "per_view", "per_seed", "timings", "timings_cpu")  # per-image detail stays in the result files; seconds go to timings.csv


def _flatten(phenotypes: dict, *, table: bool = True) -> dict:
    """Dotted keys of a nested dict. ``table``: one table row of scalar phenotypes, skeleton
    summary and truth checks (lists and per-view / per-seed detail stay in the result files);
    otherwise every value (settings)."""
    row = {}
    for key, value in phenotypes.items():
        if table and (key in _NOT_IN_TABLE or isinstance(value, list)):
            continue
        if isinstance(value, dict):
            for sub, inner in _flatten(value, table=table).items():
                row[f"{key}.{sub}"] = inner
        else:
            row[key] = value
    return row


def _write_table(table, out: Path, name: str) -> None:
    for suffix, write in ((".csv", lambda t, p: t.to_csv(p, index=False)), (".parquet", lambda t, p: t.to_parquet(p, index=False))):
        path = out / f"{name}{suffix}"
        with atomic_path(path) as tmp:
            write(table, tmp)


# --- vines (Ch. 5) --------------------------------------------------------------------------

def _vine_run(scan: Path, result_folder: Path, config, options) -> None:
    from phenoskel.vine.pipeline import run_scan
    from phenoskel.vine.pruning import PruningModel

    run_scan(scan, result_folder, config, pruning_model=None if options is None else PruningModel.from_dict(options))


def _vine_settings(config, options) -> dict:
    from phenoskel.vine.pipeline import pipeline_settings
    from phenoskel.vine.pruning import PruningModel

    return pipeline_settings(config, None if options is None else PruningModel.from_dict(options))


def _vine_config():
    from phenoskel.vine.pipeline import VinePipelineConfig

    return VinePipelineConfig()


def _vine_measured(dataset: Path) -> dict[str, dict]:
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
            weights[row["scan"]] = {"pruning_weight": weight}
    return weights


def _vine_row(row: dict, measured: dict) -> dict:
    if "pruning_weight" in measured:
        row["pruning_weight"] = measured["pruning_weight"]
    elif "truth.pruning_weight_kg" in row:
        row["pruning_weight"] = row["truth.pruning_weight_kg"]
    return row


VINE = CropBatch(crop="vine", command="vine batch", result_file="phenotypes.json", table_name="phenotypes",
                 run=_vine_run, settings=_vine_settings, measured=_vine_measured, finish_row=_vine_row,
                 default_config=_vine_config)
COMMAND = VINE.command
TABLE_NAME = VINE.table_name


# --- sorghum panicles (Ch. 3) ---------------------------------------------------------------

# Columns of a panicle dataset.csv copied into the count table as ``truth.<column>``.
SORGHUM_TRUTH_COLUMNS = ("species", "seed_count", "visible_seeds", "hidden_seeds", "counted_seeds", "seed_weight_g",
                         "panicle_weight_g", "thousand_kernel_weight_g", "head_length_m")


def _sorghum_run(scan: Path, result_folder: Path, config, options) -> None:
    from phenoskel.sorghum.pipeline import run_panicle_scan  # the reconstruction of Sec. 3.3

    run_panicle_scan(scan, result_folder, config)


def _sorghum_settings(config, options) -> dict:
    from phenoskel.sorghum.pipeline import pipeline_settings

    return pipeline_settings(config)


def _sorghum_config():
    from phenoskel.sorghum.pipeline import SorghumConfig

    return SorghumConfig()


def _sorghum_measured(dataset: Path) -> dict[str, dict]:
    """The truth columns of ``dataset.csv`` (:data:`SORGHUM_TRUTH_COLUMNS`), numbers where
    they are numbers; a cell that is neither empty nor a number is an error naming it."""
    from phenoskel.datasets import read_dataset_table

    path = dataset / "dataset.csv"
    if not path.is_file():
        return {}
    found = {}
    for number, row in enumerate(read_dataset_table(dataset), start=1):
        values = {}
        for column in SORGHUM_TRUTH_COLUMNS:
            cell = (row.get(column) or "").strip()
            if column == "species" or not cell:
                if cell:
                    values[f"truth.{column}"] = cell
                continue
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{path}: row {number}: column {column}: {cell!r} is not a number") from None
            if not math.isfinite(value):
                continue
            values[f"truth.{column}"] = int(value) if value.is_integer() and column != "seed_weight_g" else value
        found[row["scan"]] = values
    return found


def _sorghum_row(row: dict, measured: dict) -> dict:
    # A result's own truth (e.g. truth.visible_seeds: seen in a kept view) outranks the
    # dataset table's (seen in any view of the scan).
    return {**row, **{k: v for k, v in measured.items() if k not in row}}


SORGHUM = CropBatch(crop="sorghum", command="sorghum batch", result_file="result.json", table_name="counts",
                    run=_sorghum_run, settings=_sorghum_settings, measured=_sorghum_measured, finish_row=_sorghum_row,
                    default_config=_sorghum_config)


@contextlib.contextmanager
def _progress_bar(total: int, done: int, *, enabled: bool):
    """A bar over scans (:mod:`phenoskel.progress`); yields ``advance(name, error)``."""
    from phenoskel.progress import progress_bar

    with progress_bar(total, what="scans", done=done, enabled=enabled) as bar:

        def advance(name: str, error: str | None) -> None:
            if error is not None:
                bar.print(f"failed {name}: {error}")
            bar.advance(note=name)

        yield advance
