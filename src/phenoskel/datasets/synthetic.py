"""The on-disk scan format of phenoskel (written for synthetic vines, readable for any scan).

One folder per scan (see docs/scan_format.md for the full description)::

    <scan>/scan.json                 name, kind ("vine" or "panicle"), frame list, metadata;
                                     written last (marks completion)
    <scan>/ground_truth.npz          vine scans: canes and cordon (centrelines, radii, parents,
                                     sources), pruning weights (kg); synthetic scans only
    <scan>/panicle_truth.npz         panicle scans: seeds (centres, axes, masses), counts,
                                     per-view visibility; synthetic scans only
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

A dataset is a folder of scans plus ``dataset.csv``, one row per scan with its pruning weight
(vines) or its seed counts and weights (panicles). Readers tell the two kinds apart by the
``kind`` field of scan.json (absent in older files: "vine").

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
import shutil
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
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
from phenoskel.datasets.scan import (
    Branch,
    Frame,
    PanicleGroundTruth,
    Scan,
    VineGroundTruth,
    frame_from_files,
)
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
PANICLE_DATASET_COLUMNS = (
    "scan",
    "seed",
    "species",
    "background",
    "frames",
    "seed_count",
    "visible_seeds",
    "hidden_seeds",
    "counted_seeds",
    "seed_weight_g",
    "panicle_weight_g",
    "thousand_kernel_weight_g",
    "head_length_m",
    "label",
)
PANICLE_TRUTH = "panicle_truth.npz"
FRAME_MAPS = ("class_map", "instance_map", "depth", "disparity")  # the optional per-frame maps read_scan can read
# Overlay colours of the contact sheet (RGB), by class id.
CLASS_COLOURS = np.array(
    [[0, 0, 0], [255, 60, 40], [60, 120, 255], [230, 230, 40], [60, 220, 60], [220, 60, 220]], dtype=np.uint8
)


def write_scan(scan: Scan, folder: str | Path, *, contact_sheet: bool = True) -> Path:
    """Write ``scan`` into ``folder`` atomically: everything goes into ``.<folder>.partial``,
    which replaces ``folder`` once complete. Frame names become folder names, so a name that
    :func:`phenoskel.outputs.safe_output_name` would change (``/``, ``..``, ...) is refused."""
    with ScanWriter(folder) as writer:
        for frame in scan.frames:
            writer.add_frame(frame)
        return writer.finish(scan, contact_sheet=make_contact_sheet(scan) if contact_sheet else None)


class ScanWriter:
    """Write a scan folder frame by frame, for scans too large to hold in memory.

    Frames go into ``.<folder>.partial``; :meth:`finish` writes the ground truth, the contact
    sheet and scan.json (last), then swaps it in for ``folder``. Leaving the ``with`` block on an
    error removes the partial folder.

    Each frame's files are written by a background thread while the caller renders the next
    one (PNG encoding releases the GIL); at most ``max_pending`` frames wait in memory, and an
    error in writing one is raised by the next :meth:`add_frame` or by :meth:`finish`. The
    frame's arrays must not be changed after they are added.

    Examples
    --------
    >>> import tempfile
    >>> from phenoskel.geometry import PinholeCamera, StereoRig
    >>> rig = StereoRig(PinholeCamera.from_fov(width=8, height=6, hfov_deg=60), baseline=0.1)
    >>> image = np.zeros((6, 8, 3), np.uint8)
    >>> folder = Path(tempfile.mkdtemp()) / "streamed"
    >>> with ScanWriter(folder) as writer:
    ...     writer.add_frame(Frame("f0", image, image, rig, np.eye(4)))
    ...     _ = writer.finish(Scan("streamed", []))
    >>> read_scan(folder).frames[0].name
    'f0'
    """

    def __init__(self, folder: str | Path, *, max_pending: int = 2) -> None:
        if max_pending < 1:
            raise ValueError(f"{folder}: max_pending must be at least 1, got {max_pending}")
        self.folder = Path(folder)
        self.partial = self.folder.with_name(f".{self.folder.name}.partial")  # hidden: never taken for a scan
        self.frame_names: list[str] = []
        self.finished = False
        self.max_pending = max_pending
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()

    def __enter__(self) -> ScanWriter:
        if self.partial.exists():
            shutil.rmtree(self.partial)
        (self.partial / "frames").mkdir(parents=True)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scan-writer")
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if exc_type is not None and self.partial.exists():
            shutil.rmtree(self.partial, ignore_errors=True)

    def _drain(self, keep: int) -> None:
        """Wait until at most ``keep`` frames are still being written; re-raise their errors."""
        while len(self._pending) > keep:
            self._pending.popleft().result()

    def add_frame(self, frame: Frame) -> None:
        from phenoskel.outputs import safe_output_name

        if safe_output_name(frame.name) != frame.name:
            raise ValueError(f"{self.folder}: frame name {frame.name!r} cannot be a folder name")
        if frame.name in self.frame_names:
            raise ValueError(f"{self.folder}: frame name {frame.name!r} written twice")
        self.frame_names.append(frame.name)
        if self._pool is None:  # used without ``with``: write in the caller's thread
            _write_frame(frame, self.partial / "frames" / frame.name)
            return
        self._drain(self.max_pending - 1)
        self._pending.append(self._pool.submit(_write_frame, frame, self.partial / "frames" / frame.name))

    def finish(self, scan: Scan, *, contact_sheet: np.ndarray | None = None) -> Path:
        """Write ``scan``'s ground truth and index (its frames are the ones added), rename."""
        self._drain(0)
        if isinstance(scan.ground_truth, PanicleGroundTruth):
            _write_panicle_truth(scan.ground_truth, self.partial / PANICLE_TRUTH)
        elif scan.ground_truth is not None:
            _write_ground_truth(scan.ground_truth, self.partial / "ground_truth.npz")
        if contact_sheet is not None:
            write_png(self.partial / "contact_sheet.png", contact_sheet)
        write_json(
            self.partial / "scan.json",
            {"format": FORMAT, "version": VERSION, "name": scan.name, "kind": scan.kind, "frames": self.frame_names,
             "metadata": scan.metadata},
        )
        from phenoskel.outputs import swap_in

        swap_in(self.partial, self.folder)
        shutil.rmtree(self.partial, ignore_errors=True)  # the old folder, when one was swapped out
        self.finished = True
        return self.folder


def is_complete_scan(folder: str | Path) -> bool:
    """True when ``folder`` holds a completely written scan (its scan.json exists)."""
    return (Path(folder) / "scan.json").is_file()


def read_scan(folder: str | Path, *, labels: bool = True, frames=None, maps=None) -> Scan:
    """Read a scan written by :func:`write_scan` (a vine or a panicle scan, told by the
    ``kind`` of its scan.json).

    Parameters
    ----------
    folder : path
    labels : bool
        Also read class/instance maps, true depth and disparity when present.
    frames : iterable of str, optional
        Read only these frames (in the scan's order); a name the scan does not list is an
        error. The ground truth is read whole.
    maps : iterable of str, optional
        With ``labels``, read only these of the frames' maps (``"class_map"``,
        ``"instance_map"``, ``"depth"``, ``"disparity"``); default all. A pipeline that never
        looks at a map need not decode it.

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
    listed = scan_frame_folders(folder, index)
    if frames is not None:
        wanted = set(frames)
        unknown = sorted(wanted - {name for name, _ in listed})
        if unknown:
            raise ValueError(f"{folder / 'scan.json'}: lists no frame {unknown[0]!r}")
        listed = [(name, path) for name, path in listed if name in wanted]
    if maps is not None and not set(maps) <= set(FRAME_MAPS):
        raise ValueError(f"read_scan: maps must be among {FRAME_MAPS}, got {sorted(set(maps) - set(FRAME_MAPS))}")
    frames = [_read_frame(path, name, labels=labels, maps=maps) for name, path in listed]
    truth = None
    truth_name = PANICLE_TRUTH if index.kind == "panicle" else "ground_truth.npz"
    truth_path = confine(folder, truth_name)
    if truth_path.is_file():
        truth = read_panicle_truth(truth_path) if index.kind == "panicle" else read_ground_truth(truth_path)
    return Scan(index.name or folder.name, frames, truth, index.metadata, kind=index.kind)


def scan_kind(folder: str | Path) -> str:
    """What a phenoskel scan folder holds, from its scan.json: "vine" (also for files written
    before the field existed) or "panicle"."""
    return read_scan_index(folder).kind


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

    def build(data) -> VineGroundTruth:
        return VineGroundTruth(
            _unpack_branches(data, "cane"),
            _unpack_branches(data, "cordon"),
            float(data["pruning_weight_kg"]),
            float(data["pruning_weight_true_kg"]),
            json.loads(str(data["metadata_json"])),
        )

    return _read_truth_npz(path, build, what="ground-truth file")


def _read_truth_npz(path: str | Path, build, *, what: str):
    """``build(np.load(path))``; any failure of a missing, damaged or foreign file is one
    ValueError (FileNotFoundError when missing) naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            return build(data)
    except Exception as exc:  # zip, zlib, numpy and the arrays' own checks raise many types for a bad file
        raise ValueError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None


def dataset_row(scan: Scan) -> dict:
    """The dataset-table row of one scan (vine or panicle columns, by ``scan.kind``)."""
    if scan.kind == "panicle":
        return panicle_dataset_row(scan)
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


def panicle_dataset_row(scan: Scan) -> dict:
    """The dataset-table row (``PANICLE_DATASET_COLUMNS``) of one panicle scan."""
    truth = scan.ground_truth
    if not isinstance(truth, PanicleGroundTruth):
        raise ValueError(f"scan {scan.name!r}: a panicle dataset row needs a PanicleGroundTruth")
    meta = truth.metadata
    return {
        "scan": scan.name,
        "seed": meta.get("seed", ""),
        "species": truth.species,
        "background": scan.metadata.get("background", meta.get("background", "")),
        "frames": len(truth.view_names),
        "seed_count": truth.seed_count,
        "visible_seeds": truth.visible_seeds,
        "hidden_seeds": truth.hidden_seeds,
        "counted_seeds": truth.counted_seeds,
        "seed_weight_g": round(truth.seed_weight_g, 3),
        "panicle_weight_g": round(truth.panicle_weight_g, 3),
        "thousand_kernel_weight_g": round(meta["thousand_kernel_weight_g"], 2) if "thousand_kernel_weight_g" in meta else "",
        "head_length_m": round(meta["head_length_m"], 4) if "head_length_m" in meta else "",
        "label": meta.get("label", ""),
    }


def write_dataset_table(rows: list[dict], path: str | Path, *, columns: tuple[str, ...] = DATASET_COLUMNS) -> None:
    """Write the dataset table as CSV, atomically: ``DATASET_COLUMNS`` (vines) by default,
    ``PANICLE_DATASET_COLUMNS`` for panicles."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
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


def _read_frame(folder: Path, name: str, *, labels: bool, maps=None) -> Frame:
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
            if (maps is None or field in maps) and (folder / file_name).is_file():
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


_PANICLE_ARRAYS = ("seed_centres", "seed_rotations", "seed_semi_axes", "seed_mass_g", "glume_cover", "lost",
                   "view_poses", "camera_matrix")


def _write_panicle_truth(truth: PanicleGroundTruth, path: Path) -> None:
    import json

    arrays = {name: np.asarray(getattr(truth, name)) for name in _PANICLE_ARRAYS}
    arrays["seed_ids"] = truth.seed_ids.astype(np.int64)
    arrays["image_size"] = np.array(truth.image_size, dtype=np.int64)
    arrays["view_names"] = np.array(truth.view_names, dtype=str)
    if truth.seed_pixels is not None:
        arrays["seed_pixels"] = np.asarray(truth.seed_pixels, dtype=np.uint32)
    if truth.visible is not None:
        arrays["visible"] = np.asarray(truth.visible, dtype=bool)
    summary = {
        "species": truth.species,
        "seed_count": truth.seed_count,
        "visible_seeds": truth.visible_seeds,
        "counted_seeds": truth.counted_seeds,
        "husks_counted": truth.husks_counted,
        "seed_weight_g": truth.seed_weight_g,
        "panicle_weight_g": truth.panicle_weight_g,
    }
    arrays["summary_json"] = np.array(json.dumps(summary))
    arrays["metadata_json"] = np.array(json.dumps(truth.metadata))
    with atomic.atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def read_panicle_truth(path: str | Path) -> PanicleGroundTruth:
    """Read a ``panicle_truth.npz`` (see docs/scan_format.md)."""
    import json

    def build(data) -> PanicleGroundTruth:
        summary = json.loads(str(data["summary_json"]))
        return PanicleGroundTruth(
            species=summary["species"],
            **{name: data[name] for name in _PANICLE_ARRAYS},
            husks_counted=int(summary["husks_counted"]),
            panicle_weight_g=float(summary["panicle_weight_g"]),
            view_names=[str(v) for v in data["view_names"]],
            image_size=tuple(int(v) for v in data["image_size"]),
            seed_pixels=data["seed_pixels"] if "seed_pixels" in data else None,
            visible=data["visible"] if "visible" in data else None,
            metadata=json.loads(str(data["metadata_json"])),
        )

    return _read_truth_npz(path, build, what="panicle ground-truth file")
