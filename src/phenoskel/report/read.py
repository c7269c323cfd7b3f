"""Read what ``vine run``, ``vine batch``, ``sorghum run``, ``sorghum batch``, ``vine
pruning-weight`` and ``sorghum regress`` wrote into plain values for the report.

A results folder is recognised by its manifest (:data:`phenoskel.outputs.MANIFEST`); a folder
copied without its hidden files is recognised by its result file (``phenotypes.json``,
``result.json``, ``phenotypes.csv``, ``counts.csv``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from phenoskel.outputs import output_path, read_manifest, safe_output_name

# command -> (crop, what it is): the results a report is made of.
RUNS = {"vine run": "vine", "sorghum run": "sorghum"}
BATCHES = {"vine batch": "vine", "sorghum batch": "sorghum"}
ANALYSES = ("vine pruning-weight", "sorghum regress")

# The file each result writes last (its presence marks it complete), by command.
RESULT_FILES = {"vine run": "phenotypes.json", "sorghum run": "result.json",
                "vine batch": "phenotypes.csv", "sorghum batch": "counts.csv"}

# Values shown beside each scan's name in a batch, in this order, where present.
HEADLINE = {
    "vine": ("skeleton_length", "iou_mean", "clusters", "pruning_weight", "pruning_weight_predicted_kg"),
    "sorghum": ("seed_count", "views.views_kept", "seed_points.total.landmarks", "truth.seed_count",
                "truth.visible_seeds"),
}

# Captions of the figures the commands write (file name -> caption).
CAPTIONS = {
    "skeleton.png": "Skeleton seen from the top, the front and the side, coloured by cluster (Sec. 5.3.2)",
    "pose_error.png": "Pose error of each view against the truth, kinematic prior and registered (Sec. 3.5)",
    "seed_scatter.png": "Scatter of each true seed's centres across views, prior and registered (Sec. 3.5)",
    "residuals.png": "Fig. 5.13: measured against out-of-fold predicted pruning weight",
    "drop_one.png": "Fig. 5.14: R^2 of the model with one variable dropped",
    "count_fit.png": "Fig. 3.15: 3D count against the true seed count",
    "weight_fit.png": "Fig. 3.16: 3D count against the seed weight",
    "count_2d_vs_3d.png": "Fig. 3.17: 2D and 3D counts against the true seed count",
    "count_2d_spread.png": "Fig. 3.18: spread of the four 2D estimates of each panicle",
}
TEXT_CAPTIONS = {
    "table_5_1.txt": "Table 5.1: R^2 and RMSE of each method over the random train/test splits",
    "drop_one.txt": "Fig. 5.14 as numbers: the model with one variable dropped",
}
OVERLAY_CAPTION = "Fig. 5.9 overlay {frame}: IoU {iou} (green: model on cane, orange: cane missed, red: model on background)"


@dataclass
class Figure:
    """A PNG a command wrote, with its caption; ``kind`` is ``"overlay"`` (a camera image) or ``"plot"``."""

    path: Path
    caption: str
    kind: str = "plot"
    score: float | None = None  # an overlay's IoU: a batch shows the lowest and the highest


@dataclass
class Layer:
    """One thing the 3D view draws: a cloud (``"points"``) or the skeleton (``"segments"``)."""

    name: str
    kind: str
    path: Path
    color: str
    size: float = 1.5
    share: float = 1.0  # the part of the point budget a cloud may take at most (of what it has)


@dataclass
class Run:
    """One scan's result: ``values`` (flat phenotypes), ``truth`` (flat truth checks), figures, 3D layers."""

    name: str
    crop: str
    folder: Path
    values: dict
    truth: dict
    timings: dict
    figures: list[Figure]
    layers: list[Layer]
    settings_hash: str | None = None
    warnings: list[str] = field(default_factory=list)


@dataclass
class Analysis:
    """A ``vine pruning-weight`` or ``sorghum regress`` result: figures, text tables, CSV tables."""

    command: str
    folder: Path
    figures: list[Figure]
    texts: list[tuple[str, str]]  # (caption, content)
    tables: list[tuple[str, list[str], list[list]]]  # (file name, columns, rows)


@dataclass
class Batch:
    """A batch: its table (columns, rows of dicts), the scans' results and analyses found in it."""

    crop: str
    folder: Path
    table_name: str
    columns: list[str]
    rows: list[dict]
    runs: dict[str, Run]
    timings: list[dict]


def results_kind(folder: str | os.PathLike) -> str:
    """The command whose result ``folder`` is: ``"vine run"``, ``"vine batch"``, ``"sorghum run"``
    or ``"sorghum batch"``; ``ValueError`` naming the folder when it is none of them.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "counts.csv").write_text("scan,status\\n")
    >>> results_kind(folder)
    'sorghum batch'
    """
    folder = Path(folder)
    if not folder.exists():
        raise FileNotFoundError(f"{folder}: results folder not found")
    if not folder.is_dir():
        raise ValueError(f"{folder} is a file; name the results folder of a run or a batch")
    manifest = read_manifest(folder) or {}
    command = manifest.get("command")
    if command in RESULT_FILES:
        if not (folder / RESULT_FILES[command]).is_file():
            raise ValueError(f"{folder}: a 'phenoskel {command}' result without its {RESULT_FILES[command]} "
                             "(still running, or it failed)")
        return command
    if command is not None:
        also = " (it can join one with --analysis)" if command in ANALYSES else ""
        raise ValueError(f"{folder}: a 'phenoskel {command}' result; the report is made of the result of "
                         f"vine run, vine batch, sorghum run or sorghum batch{also}")
    for command, name in RESULT_FILES.items():
        if (folder / name).is_file():
            return command
    raise ValueError(f"{folder}: not a results folder (no phenotypes.json, result.json, phenotypes.csv or "
                     "counts.csv; expected the --out of vine run, vine batch, sorghum run or sorghum batch)")


def read_run(folder: str | os.PathLike, *, command: str | None = None) -> Run:
    """The result of one ``vine run`` or ``sorghum run`` in ``folder``."""
    folder = Path(folder)
    command = command or results_kind(folder)
    crop = RUNS[command]
    result = _read_json(folder / RESULT_FILES[command])
    flat = _flat_result(result)
    values = {k: v for k, v in flat.items() if not k.startswith(("truth.", "timings."))}  # timings: a table of their own
    truth = {k: v for k, v in flat.items() if k.startswith("truth.")}
    timings = _read_json(folder / "timings.json") if (folder / "timings.json").is_file() else result.get("timings", {})
    manifest = read_manifest(folder) or {}
    name = str(result.get("scan", folder.name))
    if crop == "vine":
        figures, layers = _vine_figures(folder, result), _vine_layers(folder)
    else:
        figures, layers = _sorghum_figures(folder), _sorghum_layers(folder)
    warnings = [str(w) for w in result.get("warnings", [])] if isinstance(result.get("warnings"), list) else []
    return Run(name, crop, folder, values, truth, _flat_numbers(timings), figures, layers,
               manifest.get("settings_hash"), warnings)


def read_batch(folder: str | os.PathLike, *, command: str | None = None) -> Batch:
    """A ``vine batch`` or ``sorghum batch`` result: its table and each finished scan's result."""
    import pandas as pd

    folder = Path(folder)
    command = command or results_kind(folder)
    crop = BATCHES[command]
    table_path = folder / RESULT_FILES[command]
    try:
        table = pd.read_csv(table_path, keep_default_na=True)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{table_path}: empty table; expected the header line of a batch table") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValueError(f"{table_path}: not a readable table ({' '.join(str(exc).split())[:200]})") from None
    if "scan" not in table.columns:
        raise ValueError(f"{table_path}: no 'scan' column; expected the table of a batch")
    rows = [{k: _plain(v) for k, v in row.items()} for row in table.to_dict("records")]
    runs = {}
    for row in rows:
        scan = str(row["scan"])
        sub = folder / safe_output_name(scan)  # a folder directly inside the batch, whatever the table says
        if row.get("status", "ok") == "ok" and (sub / RESULT_FILES[_run_of(crop)]).is_file():
            runs[scan] = read_run(sub, command=_run_of(crop))
    timings = []
    if (folder / "timings.csv").is_file():
        try:
            timings = [{k: _plain(v) for k, v in r.items()} for r in pd.read_csv(folder / "timings.csv").to_dict("records")]
        except (pd.errors.EmptyDataError, pd.errors.ParserError):
            timings = []
    return Batch(crop, folder, table_path.stem, [str(c) for c in table.columns], rows, runs, timings)


def find_analyses(folder: str | os.PathLike) -> list[Path]:
    """``vine pruning-weight`` and ``sorghum regress`` results directly inside ``folder``, by name."""
    folder = Path(folder)
    return [p for p in sorted(folder.iterdir()) if p.is_dir() and (read_manifest(p) or {}).get("command") in ANALYSES]


def read_analysis(folder: str | os.PathLike) -> Analysis:
    """A ``vine pruning-weight`` or ``sorghum regress`` result; ``ValueError`` for anything else."""
    import pandas as pd

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: analysis folder not found")
    command = (read_manifest(folder) or {}).get("command")
    if command not in ANALYSES:
        raise ValueError(f"{folder}: not a 'vine pruning-weight' or 'sorghum regress' result (its manifest names "
                         f"{command!r})")
    figures = [Figure(p, CAPTIONS.get(p.name, p.stem.replace("_", " "))) for p in _pngs(folder)]
    texts = [(TEXT_CAPTIONS.get(p.name, p.name), p.read_text(encoding="utf-8", errors="replace"))
             for p in sorted(folder.glob("*.txt"))]
    tables = []
    for path in sorted(folder.glob("*.csv")):
        try:
            table = pd.read_csv(path)
        except (pd.errors.EmptyDataError, pd.errors.ParserError):
            continue
        tables.append((path.name, [str(c) for c in table.columns],
                       [[_plain(v) for v in row] for row in table.itertuples(index=False)]))
    return Analysis(command, folder, figures, texts, tables)


# --- vines ----------------------------------------------------------------------------------

def _vine_figures(folder: Path, result: dict) -> list[Figure]:
    """The Fig. 5.9 overlays in the frames' order, then the skeleton figure."""
    ious = result.get("iou_per_image") if isinstance(result.get("iou_per_image"), dict) else {}
    figures, seen = [], set()
    for frame, iou in ious.items():
        path = output_path(folder / "figures", str(frame), prefix="overlay_", suffix=".png")
        if path.is_file():
            score = float(iou) if isinstance(iou, (int, float)) else None
            figures.append(Figure(path, OVERLAY_CAPTION.format(frame=frame, iou=_fmt(score)), "overlay", score))
            seen.add(path.name)
    for path in sorted((folder / "figures").glob("overlay_*.png")):  # overlays of frames without an IoU
        if path.name not in seen:
            figures.append(Figure(path, OVERLAY_CAPTION.format(frame=path.stem[len("overlay_"):], iou="-"), "overlay"))
    if (folder / "skeleton" / "skeleton.png").is_file():
        figures.append(Figure(folder / "skeleton" / "skeleton.png", CAPTIONS["skeleton.png"]))
    return figures


def _vine_layers(folder: Path) -> list[Layer]:
    layers = [Layer("cane", "points", folder / "clouds" / "cane.ply", "#d9a441"),
              Layer("cordon", "points", folder / "clouds" / "cordon.ply", "#8c5a3c", share=0.3),
              Layer("skeleton", "segments", folder / "skeleton" / "segments.csv", "cluster", size=4)]
    return [layer for layer in layers if layer.path.is_file()]


# --- sorghum --------------------------------------------------------------------------------

def _sorghum_figures(folder: Path) -> list[Figure]:
    return [Figure(p, CAPTIONS.get(p.name, p.stem.replace("_", " "))) for p in _pngs(folder / "figures")]


def _sorghum_layers(folder: Path) -> list[Layer]:
    layers = [Layer("panicle", "points", folder / "clouds" / "panicle.ply", "rgb"),
              Layer("seed points", "points", folder / "clouds" / "seeds.ply", "#e8702a", share=0.25),
              Layer("seed sites", "points", folder / "seed_sites.ply", "#d62728", size=4, share=0.25)]
    return [layer for layer in layers if layer.path.is_file()]


# --- helpers --------------------------------------------------------------------------------

def _run_of(crop: str) -> str:
    return next(command for command, c in RUNS.items() if c == crop)


def _read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def _flat_result(result: dict) -> dict:
    """One row of scalar values with dotted keys, as the batch table has them."""
    from phenoskel.batch import _flatten  # the batch table's own flattening: a run reads like its table row

    flat = _flatten(result)
    flat.pop("scan", None)
    return {k: _plain(v) for k, v in flat.items()}


def _flat_numbers(values: dict) -> dict:
    return {k: v for k, v in _flat_result(values).items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def _pngs(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.png")) if folder.is_dir() else []


def _plain(value):
    """numpy and pandas scalars as Python values; NaN stays NaN (a missing value)."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    return value


def _fmt(value) -> str:
    return "-" if value is None or value != value else f"{value:.3f}"
