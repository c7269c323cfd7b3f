"""The on-disk scan format of phenoskel (written for synthetic vines, readable for any scan).

One folder per scan (see docs/scan_format.md for the full description)::

    <scan>/scan.json                 name, frame list, metadata; written last (marks completion)
    <scan>/ground_truth.npz          canes and cordon (centrelines, radii, parents, sources),
                                     pruning weights (kg); synthetic scans only
    <scan>/contact_sheet.png         left images with the label overlay, for people
    <scan>/frames/<frame>/left.png   rectified left image, 8-bit RGB
    <scan>/frames/<frame>/right.png  rectified right image
    <scan>/frames/<frame>/calibration.json   OpenCV-style K, distortion, size, baseline
    <scan>/frames/<frame>/pose_prior.json    4x4 world-from-left-camera prior, metres
    <scan>/frames/<frame>/pose_true.json     true pose (optional)
    <scan>/frames/<frame>/class.png          uint8 class ids (optional)
    <scan>/frames/<frame>/instance.png       uint16 instance ids (optional)
    <scan>/frames/<frame>/depth.png          uint16 true depth z of the left image in mm,
                                             0 = no surface or beyond 65.535 m (optional)
    <scan>/frames/<frame>/disparity.npy      float32 left disparity, pixels (optional)

A dataset is a folder of scans plus ``dataset.csv``, one row per scan with its pruning weight.

Examples
--------
>>> import tempfile
>>> from phenoskel.geometry import PinholeCamera, StereoRig
>>> rig = StereoRig(PinholeCamera.from_fov(width=8, height=6, hfov_deg=60), baseline=0.1)
>>> image = np.zeros((6, 8, 3), np.uint8)
>>> scan = Scan("tiny", [Frame("f0", image, image, rig, np.eye(4))])
>>> folder = Path(tempfile.mkdtemp()) / "tiny"
>>> _ = write_scan(scan, folder)
>>> read_scan(folder).frames[0].name
'f0'
"""

from __future__ import annotations

import csv
import io
import os
import shutil
from pathlib import Path

import numpy as np

from phenoskel import atomic
from phenoskel.datasets.io import (
    calibration_dict,
    read_calibration,
    read_class_map,
    read_disparity,
    read_image,
    read_json,
    read_label,
    read_pose,
    read_text,
    write_json,
    write_png,
    write_pose,
)
from phenoskel.datasets.scan import Branch, Frame, Scan, VineGroundTruth, frame_from_files
from phenoskel.datasets.schema import SCAN_FORMAT, SCAN_VERSION, DatasetRow, ScanIndex, confine, validate

FORMAT = SCAN_FORMAT
VERSION = SCAN_VERSION
DATASET_TABLE = "dataset.csv"
DATASET_COLUMNS = (
    "scan",
    "seed",
    "vigour",
    "lighting",
    "frames",
    "cane_count",
    "neighbour_cane_count",
    "cane_length_m",
    "pruning_weight_kg",
    "pruning_weight_true_kg",
    "has_sign",
)
# Overlay colours of the contact sheet (RGB), by class id.
CLASS_COLOURS = np.array(
    [[0, 0, 0], [255, 60, 40], [60, 120, 255], [230, 230, 40], [60, 220, 60], [220, 60, 220]], dtype=np.uint8
)


def write_scan(scan: Scan, folder: str | Path, *, contact_sheet: bool = True) -> Path:
    """Write ``scan`` into ``folder`` atomically: everything goes into ``<folder>.partial``,
    which is renamed to ``folder`` once complete. An existing ``folder`` is replaced."""
    folder = Path(folder)
    partial = folder.with_name(folder.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    (partial / "frames").mkdir(parents=True)
    for frame in scan.frames:
        _write_frame(frame, partial / "frames" / frame.name)
    if scan.ground_truth is not None:
        _write_ground_truth(scan.ground_truth, partial / "ground_truth.npz")
    if contact_sheet:
        write_png(partial / "contact_sheet.png", make_contact_sheet(scan))
    write_json(
        partial / "scan.json",
        {"format": FORMAT, "version": VERSION, "name": scan.name, "frames": [f.name for f in scan.frames], "metadata": scan.metadata},
    )
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(partial, folder)
    return folder


def is_complete_scan(folder: str | Path) -> bool:
    """True when ``folder`` holds a completely written scan (its scan.json exists)."""
    return (Path(folder) / "scan.json").is_file()


def read_scan(folder: str | Path, *, labels: bool = True) -> Scan:
    """Read a scan written by :func:`write_scan`.

    Parameters
    ----------
    folder : path
    labels : bool
        Also read class/instance maps, true depth and disparity when present.

    Raises
    ------
    FileNotFoundError
        When ``scan.json`` or a file of a listed frame is missing.
    ValueError
        When ``scan.json`` does not follow :class:`~phenoskel.datasets.schema.ScanIndex`, a
        frame name leads outside the scan, or a frame's file is unreadable; the message names
        the file (and the field).
    """
    folder = Path(folder)
    index = read_scan_index(folder)
    frames = [_read_frame(path, name, labels=labels) for name, path in scan_frame_folders(folder, index)]
    truth_path = confine(folder, "ground_truth.npz")
    truth = read_ground_truth(truth_path) if truth_path.is_file() else None
    return Scan(index.name or folder.name, frames, truth, index.metadata)


def read_scan_index(folder: str | Path) -> ScanIndex:
    """The validated ``scan.json`` of the scan folder ``folder``."""
    path = Path(folder) / "scan.json"
    return validate(ScanIndex, read_json(path, what="scan index (scan.json)"), path)


def scan_frame_folders(folder: str | Path, index: ScanIndex | None = None) -> list[tuple[str, Path]]:
    """(frame name, frame folder) of every frame of the scan, each confined to the scan."""
    folder = Path(folder)
    index = index if index is not None else read_scan_index(folder)
    source = folder / "scan.json"
    return [(name, confine(folder, f"frames/{name}", source=source, field=f"frames[{k}]"))
            for k, name in enumerate(index.frames)]


def read_ground_truth(path: str | Path) -> VineGroundTruth:
    """Read a ``ground_truth.npz`` (see :func:`write_scan`)."""
    import json

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: ground-truth file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            canes = _unpack_branches(data, "cane")
            cordon = _unpack_branches(data, "cordon")
            return VineGroundTruth(
                canes,
                cordon,
                float(data["pruning_weight_kg"]),
                float(data["pruning_weight_true_kg"]),
                json.loads(str(data["metadata_json"])),
            )
    except Exception as exc:  # zip, zlib, numpy and the arrays' own checks raise many types for a bad file
        raise ValueError(f"{path}: not a readable ground-truth file ({type(exc).__name__}: {exc})") from None


def dataset_row(scan: Scan) -> dict:
    """The dataset-table row of one scan."""
    truth, meta = scan.ground_truth, scan.metadata
    gt_meta = truth.metadata if truth is not None else {}
    return {
        "scan": scan.name,
        "seed": gt_meta.get("seed", ""),
        "vigour": round(gt_meta["vigour"], 4) if "vigour" in gt_meta else "",
        "lighting": meta.get("lighting", ""),
        "frames": len(scan.frames),
        "cane_count": gt_meta.get("cane_count", ""),
        "neighbour_cane_count": gt_meta.get("neighbour_cane_count", ""),
        "cane_length_m": round(gt_meta["cane_length_m"], 3) if "cane_length_m" in gt_meta else "",
        "pruning_weight_kg": round(truth.pruning_weight, 4) if truth is not None else "",
        "pruning_weight_true_kg": round(truth.pruning_weight_true, 4) if truth is not None else "",
        "has_sign": gt_meta.get("has_sign", ""),
    }


def write_dataset_table(rows: list[dict], path: str | Path) -> None:
    """Write the dataset table (``DATASET_COLUMNS``) as CSV, atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=DATASET_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic.write_text(path, buffer.getvalue())


def read_dataset_table(root: str | Path) -> list[dict]:
    """Rows of ``<root>/dataset.csv`` as dicts of strings.

    Every row is checked against :class:`~phenoskel.datasets.schema.DatasetRow`: ``scan``
    must be a plain folder name, the numeric columns empty or numbers. Errors name the file,
    the row (1 = the first line after the header) and the column.
    """
    path = Path(root) / DATASET_TABLE
    text = read_text(path, what="dataset table")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if reader.fieldnames is None:
            raise ValueError(f"{path}: empty file; expected a header line with the columns {', '.join(DATASET_COLUMNS)}")
        if "scan" not in reader.fieldnames:
            raise ValueError(f"{path}: no 'scan' column (header is {reader.fieldnames[:12]})")
        rows = []
        for number, row in enumerate(reader, start=1):
            if None in row:
                raise ValueError(f"{path}: row {number}: more cells than the header has columns")
            validate(DatasetRow, row, path, context=f"row {number}: column ")
            rows.append(row)
    except csv.Error as exc:
        raise ValueError(f"{path}: not a readable CSV table (line {reader.line_num}: {exc})") from None
    return rows


def make_contact_sheet(scan: Scan, *, columns: int = 7, tile_width: int = 220, alpha: float = 0.45) -> np.ndarray:
    """Left images in a grid (one row per camera pair when there are 14 frames), labels overlaid.

    Returns an (H, W, 3) uint8 RGB image; frames without labels are shown plain.
    """
    import cv2

    tiles = []
    for frame in scan.frames:
        image = frame.left.astype(np.float32)
        if frame.class_map is not None:
            labelled = frame.class_map > 0
            colour = CLASS_COLOURS[np.clip(frame.class_map, 0, len(CLASS_COLOURS) - 1)].astype(np.float32)
            image[labelled] = (1 - alpha) * image[labelled] + alpha * colour[labelled]
        h, w = frame.left.shape[:2]
        tile_height = max(1, round(h * tile_width / w))
        tile = cv2.resize(image.astype(np.uint8), (tile_width, tile_height), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, frame.name, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    if not tiles:
        raise ValueError(f"make_contact_sheet: scan {scan.name!r} has no frames")
    tile_h = max(t.shape[0] for t in tiles)
    rows = []
    for start in range(0, len(tiles), columns):
        row = [np.pad(t, ((0, tile_h - t.shape[0]), (0, 0), (0, 0))) for t in tiles[start : start + columns]]
        row += [np.zeros((tile_h, tile_width, 3), np.uint8)] * (columns - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def _write_frame(frame: Frame, folder: Path) -> None:
    folder.mkdir(parents=True)
    write_png(folder / "left.png", frame.left)
    write_png(folder / "right.png", frame.right)
    write_json(folder / "calibration.json", calibration_dict(frame.rig))
    write_pose(folder / "pose_prior.json", frame.T_world_left)
    if frame.T_world_left_true is not None:
        write_pose(folder / "pose_true.json", frame.T_world_left_true)
    if frame.class_map is not None:
        write_png(folder / "class.png", frame.class_map.astype(np.uint8))
    if frame.instance_map is not None:
        write_png(folder / "instance.png", frame.instance_map.astype(np.uint16))
    if frame.depth is not None:
        write_png(folder / "depth.png", depth_to_mm(frame.depth))
    if frame.disparity is not None:
        np.save(folder / "disparity.npy", frame.disparity.astype(np.float32))


def _read_frame(folder: Path, name: str, *, labels: bool) -> Frame:
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: frame folder not found")
    file = lambda file_name: confine(folder, file_name)  # noqa: E731  (symlinks must stay in the scan)
    files = {"left": file("left.png"), "right": file("right.png")}
    optional = {}
    if labels:
        readers = {"class_map": ("class.png", read_class_map),
                   "instance_map": ("instance.png", lambda p: read_label(p, dtype=np.uint16)),
                   "depth": ("depth.png", lambda p: depth_from_mm(read_label(p, dtype=np.uint16))),
                   "disparity": ("disparity.npy", read_disparity)}
        for field, (file_name, reader) in readers.items():
            if (folder / file_name).is_file():
                files[field] = file(file_name)
                optional[field] = reader(files[field])
    true_pose = read_pose(file("pose_true.json")) if (folder / "pose_true.json").is_file() else None
    calibration = file("calibration.json")
    return frame_from_files(
        calibration,
        files=files,
        name=name,
        left=read_image(files["left"]),
        right=read_image(files["right"]),
        rig=read_calibration(calibration),
        T_world_left=read_pose(file("pose_prior.json")),
        T_world_left_true=true_pose,
        **optional,
    )


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Depth in metres (NaN or <= 0 = none) -> uint16 millimetres (0 = none or beyond 65.535 m)."""
    mm = np.rint(np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0) * 1000.0)
    mm[(mm <= 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


def depth_from_mm(mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres with NaN where 0."""
    depth = mm.astype(np.float32) / 1000.0
    depth[mm == 0] = np.nan
    return depth


def _write_ground_truth(truth: VineGroundTruth, path: Path) -> None:
    import json

    arrays = {**_pack_branches(truth.canes, "cane"), **_pack_branches(truth.cordon, "cordon")}
    arrays["pruning_weight_kg"] = np.float64(truth.pruning_weight)
    arrays["pruning_weight_true_kg"] = np.float64(truth.pruning_weight_true)
    arrays["metadata_json"] = np.array(json.dumps(truth.metadata))
    with atomic.atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def _pack_branches(branches: list[Branch], prefix: str) -> dict[str, np.ndarray]:
    counts = [len(b.centreline) for b in branches]
    return {
        f"{prefix}_points": np.concatenate([b.centreline for b in branches]) if branches else np.zeros((0, 3)),
        f"{prefix}_radii": np.concatenate([b.radii for b in branches]) if branches else np.zeros(0),
        f"{prefix}_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        f"{prefix}_parent": np.array([b.parent for b in branches], dtype=np.int64),
        f"{prefix}_source": np.array([b.source_vine for b in branches], dtype=np.int64),
    }


def _unpack_branches(data, prefix: str) -> list[Branch]:
    points, radii, offsets = data[f"{prefix}_points"], data[f"{prefix}_radii"], data[f"{prefix}_offsets"]
    parent, source = data[f"{prefix}_parent"], data[f"{prefix}_source"]
    return [
        Branch(points[a:b], radii[a:b], int(parent[i]), int(source[i]))
        for i, (a, b) in enumerate(zip(offsets[:-1], offsets[1:]))
    ]
