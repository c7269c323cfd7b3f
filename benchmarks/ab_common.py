"""Shared pieces of the alpha-beta metric benchmarks (bench_ab_noise.py, bench_ab_operators.py).

A synthetic panicle scan (``phenoskel synth panicles``) holds each view's true depth, true pose
and true seed-instance mask. The benchmarks fuse the TRUE depth of the kept views at poses
perturbed by the noise of Fig. 3.12 (translation N(0, scale x 0.4 mm), rotation N(0, scale x
0.5 mrad) per axis), and score the cloud with the scan's true seed masks as the seed instances:
the metric is measured apart from stereo and segmentation errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phenoskel.datasets.io import read_calibration, read_image, read_label, read_pose
from phenoskel.datasets.synthetic import depth_from_mm, read_scan_index, scan_frame_folders
from phenoskel.geometry import perturb_pose, pose_error
from phenoskel.registration.depth_fusion import ViewPoints, depth_to_points

TRANSLATION_SIGMA = 0.4e-3  # metres per unit of noise scale (Fig. 3.12)
ROTATION_SIGMA = 0.5e-3  # radians per unit of noise scale (Fig. 3.12)


@dataclass
class PanicleViews:
    """The kept views of one panicle scan: names, left images, true seed masks, true poses,
    the camera matrix and each view's true-depth points in its camera frame."""

    name: str
    species: str
    names: list[str]
    images: list[np.ndarray]
    seeds: list[np.ndarray]
    poses: np.ndarray
    camera_matrix: np.ndarray
    views: list[ViewPoints]


def kept_views(names: list[str], *, per_ring: int) -> list[int]:
    """Indices of ``per_ring`` views evenly spread round each ring (Sec. 3.3: the views 5 cm
    apart, about 85 of the 150; 43 per ring of a 0.34 m radius). All when a ring has fewer."""
    rings: dict[str, list[int]] = {}
    for k, name in enumerate(names):
        rings.setdefault(name.rsplit("_", 1)[0], []).append(k)
    keep = []
    for members in rings.values():
        if len(members) <= per_ring:
            keep += members
        else:
            keep += [members[int(j)] for j in np.unique(np.round(np.linspace(0, len(members), per_ring, endpoint=False)).astype(int))]
    return sorted(keep)


def load_panicle(folder: str | Path, *, per_ring: int = 43, stride: int = 1) -> PanicleViews:
    """Read the kept views of a synthetic panicle scan and lift their true depth.

    Only the left image, seed-instance mask, true depth and true pose of each kept view are
    read (a full 1440x1080 scan does not fit in memory as Frames)."""
    folder = Path(folder)
    index = read_scan_index(folder)
    frames = scan_frame_folders(folder, index)
    keep = kept_views([name for name, _ in frames], per_ring=per_ring)
    names, images, seeds, poses, views = [], [], [], [], []
    K = None
    for k in keep:
        name, path = frames[k]
        rig = read_calibration(path / "calibration.json")
        K = rig.camera.K
        image = read_image(path / "left.png")
        depth = depth_from_mm(read_label(path / "depth.png", dtype=np.uint16))
        names.append(name)
        images.append(image)
        seeds.append(read_label(path / "instance.png", dtype=np.uint16))
        poses.append(read_pose(path / "pose_true.json"))
        views.append(depth_to_points(depth, image, K, stride=stride))
    species = str(index.metadata.get("species", "")) if isinstance(index.metadata, dict) else ""
    return PanicleViews(folder.name, species, names, images, seeds, np.stack(poses), K, views)


def noisy_poses(poses: np.ndarray, scale: float, rng: np.random.Generator) -> np.ndarray:
    """Each pose right-multiplied by its own random motion of the Fig. 3.12 noise at ``scale``."""
    if scale == 0:
        return np.array(poses, dtype=float)
    return np.stack([perturb_pose(T, rotation_sigma=scale * ROTATION_SIGMA, translation_sigma=scale * TRANSLATION_SIGMA,
                                  rng=rng) for T in poses])


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per view rotation error (mrad) and translation error (mm)."""
    pairs = [pose_error(a, b) for a, b in zip(estimate, truth)]
    return np.radians([p[0] for p in pairs]) * 1e3, np.array([p[1] for p in pairs]) * 1e3
