"""Load a plain real-scan folder: images + calibration + poses, labels optional.

Two layouts are recognised (see docs/scan_format.md).

Generic layout, one rectified stereo rig::

    <dir>/calibration.json (or .yaml)  OpenCV-style, see phenoskel.datasets.io
    <dir>/poses.json                   {"<frame>": 4x4 world-from-left-camera, metres, ...}
    <dir>/left/<frame>.png             rectified left images
    <dir>/right/<frame>.png            rectified right images (same file names)
    <dir>/labels/<frame>.png           uint8 class ids of the left image (optional)
    <dir>/disparity/<frame>.npy        float32 left disparity in pixels (optional)

Lab layout of the original vineyard tooling: two pairs, cam0/cam1 and cam2/cam3::

    <dir>/rectified_cam{0,1,2,3}_images/<i>.png
    <dir>/disparities_cams01/<i>.npy, <dir>/disparities_cams23/<i>.npy   (optional)
    <dir>/calibration.json (or .yaml)  {"cams01": {...}, "cams23": {...}}, one OpenCV-style
                                       block per pair, as in the generic layout
    <dir>/poses.json                   {"cams01": {"<i>": 4x4, ...}, "cams23": {...}}
    <dir>/labels_cam0/<i>.png, <dir>/labels_cam2/<i>.png                (optional)

Frames are named ``cams01_<i>`` and ``cams23_<i>``; the left camera of each pair is the even one.

Panicle layout (:func:`read_panicle_folder`): the generic layout, plus what a sorghum scan
carries (Sec. 3.2: stereo images, depth, camera poses, human-labelled seed segmentations,
panicle weights, hand counts)::

    <dir>/depth/<frame>.png            uint16 depth of the left image in mm, 0 = none (optional)
    <dir>/depth/<frame>.npy            or float32 depth in metres, NaN or <= 0 = none
    <dir>/seeds/<frame>.png            uint16 seed instances of the left image, 0 = not a seed
                                       or not labelled; only some frames need one (optional)
    <dir>/panicle.json                 measured facts, e.g. {"species": ..., "seed_count": ...,
                                       "seed_weight_g": ..., "panicle_weight_g": ...} (optional)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from phenoskel.datasets.io import read_calibration, read_image, read_json, read_label, read_pose
from phenoskel.datasets.scan import Frame, Scan, frame_from_files

LAB_PAIRS = (("cams01", 0, 1), ("cams23", 2, 3))
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def read_folder(folder: str | Path, *, name: str | None = None) -> Scan:
    """Read a real-scan folder in the generic or the lab layout (detected from its contents).

    Parameters
    ----------
    folder : path
    name : str, optional
        Scan name; the folder name by default.

    Raises
    ------
    FileNotFoundError
        When the folder, its calibration or its poses file is missing.
    ValueError
        When an image is unreadable or truncated, or calibration/poses are malformed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: scan folder not found")
    if (folder / "rectified_cam0_images").is_dir():
        frames = _lab_frames(folder)
        layout = "lab"
    else:
        frames = _generic_frames(folder)
        layout = "generic"
    if not frames:
        raise ValueError(f"{folder}: no stereo frames found ({layout} layout)")
    return Scan(name or folder.name, frames, None, {"source": str(folder), "layout": layout})


def read_panicle_folder(folder: str | Path, *, name: str | None = None) -> Scan:
    """Read a real sorghum panicle folder (the generic layout plus depth, seed labels and
    ``panicle.json``; see the module docstring).

    Frames carry ``depth`` (metres, NaN = none) and ``disparity`` where given, and the seed
    labels as ``instance_map``. The measured facts of ``panicle.json`` go to
    ``scan.metadata["panicle"]``; there is no exact ground truth. The scan's kind is "panicle".

    Raises
    ------
    FileNotFoundError
        When the folder, its calibration, its poses or a right image is missing.
    ValueError
        When a file is unreadable or malformed, or an image has the wrong size.
    """
    from phenoskel.datasets.synthetic import depth_from_mm

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: scan folder not found")

    def extras(stem: str) -> dict:
        fields = {}
        png, npy = folder / "depth" / f"{stem}.png", folder / "depth" / f"{stem}.npy"
        if png.is_file():
            fields["depth"] = depth_from_mm(read_label(png, dtype=np.uint16))
        elif npy.is_file():
            depth = _optional_npy(npy)
            depth[~(depth > 0)] = np.nan
            fields["depth"] = depth
        seeds = folder / "seeds" / f"{stem}.png"
        if seeds.is_file():
            fields["instance_map"] = read_label(seeds, dtype=np.uint16)
        return fields

    frames = _generic_frames(folder, extras)
    if not frames:
        raise ValueError(f"{folder}: no stereo frames found (panicle layout)")
    metadata = {"source": str(folder), "layout": "panicle"}
    if (folder / "panicle.json").is_file():
        facts = read_json(folder / "panicle.json")
        if not isinstance(facts, dict):
            raise ValueError(f"{folder / 'panicle.json'}: expected a JSON object of measured facts")
        metadata["panicle"] = facts
    return Scan(name or folder.name, frames, None, metadata, kind="panicle")


def _calibration_path(folder: Path) -> Path:
    for candidate in ("calibration.json", "calibration.yaml", "calibration.yml"):
        if (folder / candidate).is_file():
            return folder / candidate
    raise FileNotFoundError(f"{folder / 'calibration.json'}: calibration file not found (nor .yaml/.yml)")


def _generic_frames(folder: Path, extras=None) -> list[Frame]:
    calibration = _calibration_path(folder)
    rig = read_calibration(calibration)
    poses_path = folder / "poses.json"
    poses = read_json(poses_path)
    if not (folder / "left").is_dir():
        raise FileNotFoundError(f"{folder / 'left'}: folder of left images not found")
    frames = []
    for left_path in _images(folder / "left"):
        stem = left_path.stem
        if stem not in poses:
            raise ValueError(f"{poses_path}: no pose for frame {stem!r}")
        frames.append(
            frame_from_files(
                calibration,
                name=stem,
                left=read_image(left_path),
                right=read_image(_same_name(folder / "right", left_path)),
                rig=rig,
                T_world_left=read_pose(poses_path, stem),
                class_map=_optional_label(folder / "labels" / f"{stem}.png"),
                disparity=_optional_npy(folder / "disparity" / f"{stem}.npy"),
                **(extras(stem) if extras else {}),
            )
        )
    return frames


def _lab_frames(folder: Path) -> list[Frame]:
    calibration = _calibration_path(folder)
    poses_path = folder / "poses.json"
    poses = read_json(poses_path)
    frames = []
    for pair, left_cam, right_cam in LAB_PAIRS:
        left_dir = folder / f"rectified_cam{left_cam}_images"
        if not left_dir.is_dir():
            continue
        rig = read_calibration(calibration, pair)
        if pair not in poses:
            raise ValueError(f"{poses_path}: no poses for pair {pair!r}")
        for left_path in _images(left_dir):
            index = left_path.stem
            if index not in poses[pair]:
                raise ValueError(f"{poses_path}: no pose for {pair} image {index!r}")
            frames.append(
                frame_from_files(
                    calibration,
                    name=f"{pair}_{index}",
                    left=read_image(left_path),
                    right=read_image(_same_name(folder / f"rectified_cam{right_cam}_images", left_path)),
                    rig=rig,
                    T_world_left=np.array(poses[pair][index], dtype=float),
                    class_map=_optional_label(folder / f"labels_cam{left_cam}" / f"{index}.png"),
                    disparity=_optional_npy(folder / f"disparities_{pair}" / f"{index}.npy"),
                )
            )
    return frames


def _images(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    # Numeric names (0.png, 1.png, ..., 10.png) sort by number, others by name.
    return sorted(files, key=lambda p: (0, int(p.stem), "") if p.stem.isdigit() else (1, 0, p.stem))


def _same_name(folder: Path, left_path: Path) -> Path:
    path = folder / left_path.name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: right image for {left_path} not found")
    return path


def _optional_label(path: Path) -> np.ndarray | None:
    return read_label(path) if path.is_file() else None


def _optional_npy(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        return np.load(path, allow_pickle=False).astype(np.float32)
    except (ValueError, OSError) as exc:
        raise ValueError(f"{path}: not a readable .npy disparity ({exc})") from None
