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

from phenoskel.datasets.io import parse_pose, read_calibration, read_class_map, read_disparity, read_image, read_json, read_label, read_npy
from phenoskel.datasets.scan import Frame, Scan, frame_from_files
from phenoskel.datasets.schema import confine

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

    def extras(stem: str, files: dict) -> dict:
        fields = {}
        png, npy = f"depth/{stem}.png", f"depth/{stem}.npy"
        if (folder / png).is_file():
            files["depth"] = confine(folder, png)
            fields["depth"] = depth_from_mm(read_label(files["depth"], dtype=np.uint16))
        elif (folder / npy).is_file():
            files["depth"] = confine(folder, npy)
            depth = read_npy(files["depth"], what="depth")
            if depth.ndim != 2 or depth.dtype.kind not in "fiu":
                raise ValueError(f"{files['depth']}: expected an (H, W) array of depths in metres, got shape {depth.shape} {depth.dtype}")
            depth = depth.astype(np.float32)
            depth[~(depth > 0)] = np.nan
            fields["depth"] = depth
        seeds = f"seeds/{stem}.png"
        if (folder / seeds).is_file():
            files["instance_map"] = confine(folder, seeds)
            fields["instance_map"] = read_label(files["instance_map"], dtype=np.uint16)
        return fields

    frames = _generic_frames(folder, extras)
    if not frames:
        raise ValueError(f"{folder}: no stereo frames found (panicle layout)")
    metadata = {"source": str(folder), "layout": "panicle"}
    if (folder / "panicle.json").is_file():
        facts = read_json(confine(folder, "panicle.json"), what="panicle facts")
        if not isinstance(facts, dict):
            raise ValueError(f"{folder / 'panicle.json'}: expected a JSON object of measured facts")
        metadata["panicle"] = facts
    return Scan(name or folder.name, frames, None, metadata, kind="panicle")


def _calibration_path(folder: Path) -> Path:
    for candidate in ("calibration.json", "calibration.yaml", "calibration.yml"):
        if (folder / candidate).is_file():
            return confine(folder, candidate)
    raise FileNotFoundError(f"{folder / 'calibration.json'}: calibration file not found (nor .yaml/.yml)")


def _poses(folder: Path) -> tuple[Path, dict]:
    path = confine(folder, "poses.json")
    poses = read_json(path, what="poses file")
    if not isinstance(poses, dict):
        raise ValueError(f"{path}: expected a JSON object of poses by frame name, got {type(poses).__name__}")
    return path, poses


def _generic_frames(folder: Path, extras=None) -> list[Frame]:
    calibration = _calibration_path(folder)
    rig = read_calibration(calibration)
    poses_path, poses = _poses(folder)
    if not (folder / "left").is_dir():
        raise FileNotFoundError(f"{folder / 'left'}: folder of left images not found")
    frames = []
    for left_path in _images(folder, "left"):
        stem = left_path.stem
        if stem not in poses:
            raise ValueError(f"{poses_path}: no pose for frame {stem!r}")
        files = {"left": left_path, "right": _same_name(folder, "right", left_path)}
        optional = _optional(folder, files, class_map=f"labels/{stem}.png", disparity=f"disparity/{stem}.npy")
        frames.append(
            frame_from_files(
                calibration,
                files=files,
                name=stem,
                left=read_image(left_path),
                right=read_image(files["right"]),
                rig=rig,
                T_world_left=parse_pose(poses[stem], f"{poses_path} [{stem!r}]"),
                **optional,
                **(extras(stem, files) if extras else {}),
            )
        )
    return frames


def _lab_frames(folder: Path) -> list[Frame]:
    calibration = _calibration_path(folder)
    poses_path, poses = _poses(folder)
    frames = []
    for pair, left_cam, right_cam in LAB_PAIRS:
        left_dir = f"rectified_cam{left_cam}_images"
        if not (folder / left_dir).is_dir():
            continue
        rig = read_calibration(calibration, pair)
        if not isinstance(poses.get(pair), dict):
            raise ValueError(f"{poses_path}: no poses for pair {pair!r} (expected {{\"{pair}\": {{\"<i>\": 4x4, ...}}}})")
        for left_path in _images(folder, left_dir):
            index = left_path.stem
            if index not in poses[pair]:
                raise ValueError(f"{poses_path}: no pose for {pair} image {index!r}")
            files = {"left": left_path, "right": _same_name(folder, f"rectified_cam{right_cam}_images", left_path)}
            optional = _optional(folder, files, class_map=f"labels_cam{left_cam}/{index}.png",
                                 disparity=f"disparities_{pair}/{index}.npy")
            frames.append(
                frame_from_files(
                    calibration,
                    files=files,
                    name=f"{pair}_{index}",
                    left=read_image(left_path),
                    right=read_image(files["right"]),
                    rig=rig,
                    T_world_left=parse_pose(poses[pair][index], f"{poses_path} [{pair!r}][{index!r}]"),
                    **optional,
                )
            )
    return frames


def _images(folder: Path, sub: str) -> list[Path]:
    files = [confine(folder, f"{sub}/{p.name}") for p in (folder / sub).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    # Numeric names (0.png, 1.png, ..., 10.png) sort by number, others by name.
    return sorted(files, key=lambda p: (0, int(p.stem), "") if p.stem.isdigit() else (1, 0, p.stem))


def _same_name(folder: Path, sub: str, left_path: Path) -> Path:
    path = folder / sub / left_path.name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: right image for {left_path} not found")
    return confine(folder, f"{sub}/{left_path.name}")


def _optional(folder: Path, files: dict, **relative: str) -> dict:
    """Read the optional class map and disparity that exist; record their files in ``files``."""
    readers = {"class_map": read_class_map, "disparity": read_disparity}
    arrays = {}
    for field, name in relative.items():
        if (folder / name).is_file():
            files[field] = confine(folder, name)
            arrays[field] = readers[field](files[field])
    return arrays
