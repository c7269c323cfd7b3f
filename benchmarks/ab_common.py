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
    stride: int = 1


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
    return PanicleViews(folder.name, species, names, images, seeds, np.stack(poses), K, views, stride)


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


def noise_run(panicle: PanicleViews, scale: float, repeat: int, *, config, seed: int = 0,
              cache: Path | None = None) -> dict:
    """Fuse the panicle's true depth at poses perturbed at ``scale`` and score it.

    Draw ``repeat`` uses the same random motions at every scale (common random numbers: the
    scales differ only by their size). Returns the metric's scores, the per-view pose errors,
    timings and every patch pair; with ``cache``, a run already stored there is read back
    instead (``<cache>/<panicle>_v<views>_st<stride>_s<scale>_r<repeat>.npz``; a change of the
    metric's code or configuration needs a fresh cache folder).
    """
    import time
    import zlib

    from phenoskel import atomic
    from phenoskel.registration.depth_fusion import fuse_views
    from phenoskel.sorghum.ab_metrics import alpha_beta_scores

    path = None
    if cache is not None:
        path = Path(cache) / f"{run_name(panicle.name, len(panicle.images), panicle.stride, scale)}_r{repeat}.npz"
        if path.is_file():
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
    rng = np.random.default_rng([seed, repeat, zlib.crc32(panicle.name.encode())])
    poses = noisy_poses(panicle.poses, scale, rng)
    points, colours, _ = fuse_views(panicle.views, poses)
    wall, cpu = time.perf_counter(), time.process_time()
    scores = alpha_beta_scores(points=points, colours=colours, images=panicle.images, camera_matrix=panicle.camera_matrix,
                               poses=poses, seed_instances=panicle.seeds, config=config)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    rotation, translation = pose_errors(poses, panicle.poses)
    run = {
        "scale": np.float64(scale), "repeat": np.int64(repeat), "points": np.int64(len(points)),
        "views": np.int64(len(panicle.images)), "ab_mse": np.float64(scores.ab_mse), "ab_ssim": np.float64(scores.ab_ssim),
        "image_mse": scores.image_mse, "image_ssim": scores.image_ssim, "seed_view": scores.seed_view,
        "seed_id": scores.seed_id, "seed_mse": scores.seed_mse, "seed_ssim": scores.seed_ssim,
        "seed_coverage": scores.seed_coverage, "rotation_mrad": rotation, "translation_mm": translation,
        "wall_s": np.float64(wall), "cpu_s": np.float64(cpu),
    }
    if scores.patches:
        run["real"] = np.stack([p.real for p in scores.patches])
        run["rendered"] = np.stack([p.rendered for p in scores.patches])
        run["circle"] = scores.patches[0].circle
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic.atomic_path(path) as tmp:
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, **run)
    return run


def run_name(panicle: str, views: int, stride: int, scale: float) -> str:
    """Cache name of a noise run (without the draw)."""
    return f"{panicle}_v{views}_st{stride}_s{scale:g}"


def panicle_folders(roots: list[Path]) -> list[Path]:
    """The complete panicle scans (folders with a scan.json) under the given dataset roots or
    scan folders, in name order."""
    found = []
    for root in roots:
        root = Path(root)
        if (root / "scan.json").is_file():
            found.append(root)
        else:
            found += sorted(p for p in root.iterdir() if (p / "scan.json").is_file())
    return found
