"""Truth checks of the vine pipeline on scans with ground truth (beyond the thesis).

The thesis had no 3D truth; synthetic scans do. Three checks, one per stage:

- registration: pose error of the priors and of the refined poses against the true poses,
  both absolute and after the one rigid motion of the whole scan that no image can observe;
- fusion: distance of the fused cane points to the true cane surfaces, and how much of the
  true centrelines has a cane point near it;
- skeleton: :func:`phenoskel.skeleton.metrics.score_skeleton` against the true
  centrelines.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from phenoskel.geometry import axis_angle_from_rotation, invert_pose, make_pose, pose_error, rotation_from_axis_angle


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Mean rotation (degrees) and translation (mm) errors of (N, 4, 4) poses against the truth.

    ``*_aligned`` values are measured after moving the whole estimate by the mean rigid
    correction (registration fixes poses relative to each other, not in the world).
    """
    estimate = np.asarray(estimate, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if estimate.shape != truth.shape or estimate.shape[1:] != (4, 4):
        raise ValueError(f"pose_errors: need two (N, 4, 4) stacks of the same size, got {estimate.shape} and {truth.shape}")
    aligned = scan_alignment(estimate, truth) @ estimate
    absolute = np.array([pose_error(e, t) for e, t in zip(estimate, truth)])
    relative = np.array([pose_error(e, t) for e, t in zip(aligned, truth)])
    return {
        "rotation_deg": float(absolute[:, 0].mean()),
        "translation_mm": float(1000 * absolute[:, 1].mean()),
        "rotation_deg_aligned": float(relative[:, 0].mean()),
        "translation_mm_aligned": float(1000 * relative[:, 1].mean()),
    }


def scan_alignment(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The mean rigid correction (4, 4) taking the estimated poses toward the true ones."""
    return _mean_transform(np.asarray(truth, float) @ invert_pose(np.asarray(estimate, float)))


def cloud_to_truth(
    points: np.ndarray,
    centrelines: list[np.ndarray],
    radii: list[np.ndarray],
    *,
    spacing: float = 0.002,
    tolerance: float = 0.005,
) -> dict[str, float]:
    """Distances (mm) of cane points to the true cane surfaces and coverage of the centrelines.

    ``surface_*_mm``: | distance to the nearest centreline sample - its radius |;
    ``within_tolerance``: share of points within ``tolerance`` of a true surface;
    ``centreline_coverage``: share of centreline samples with a point within radius + tolerance.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    samples, sample_radius = _sample(centrelines, radii, spacing)
    if len(points) == 0 or len(samples) == 0:
        nan = float("nan")
        return {"points": len(points), "surface_median_mm": nan, "surface_p90_mm": nan,
                "within_tolerance": nan, "centreline_coverage": 0.0 if len(samples) else nan}
    d, nearest = cKDTree(samples).query(points)
    surface = np.abs(d - sample_radius[nearest])
    d_back, _ = cKDTree(points).query(samples)
    return {
        "points": len(points),
        "surface_median_mm": float(1000 * np.median(surface)),
        "surface_p90_mm": float(1000 * np.percentile(surface, 90)),
        "within_tolerance": float(np.mean(surface <= tolerance)),
        "centreline_coverage": float(np.mean(d_back <= sample_radius + tolerance)),
    }


def skeleton_to_truth(skeleton, centrelines: list[np.ndarray], radii: list[np.ndarray]) -> dict[str, float]:
    """The skeletonization issue's ground-truth metrics as a flat dict."""
    from phenoskel.skeleton.metrics import score_skeleton

    return score_skeleton(skeleton, centrelines, radii).as_row()


def _sample(centrelines, radii, spacing):
    points, rad = [], []
    for line, r in zip(centrelines, radii):
        line = np.asarray(line, dtype=float)
        r = np.asarray(r, dtype=float)
        for a, b, ra, rb in zip(line[:-1], line[1:], r[:-1], r[1:]):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
            t = (np.arange(n) / n)[:, None]
            points.append(a + t * (b - a))
            rad.append(ra + t[:, 0] * (rb - ra))
    if not points:
        return np.empty((0, 3)), np.empty(0)
    return np.concatenate(points), np.concatenate(rad)


def _mean_transform(transforms: np.ndarray) -> np.ndarray:
    rotvec = np.mean([axis_angle_from_rotation(T[:3, :3]) for T in transforms], axis=0)
    return make_pose(rotation_from_axis_angle(rotvec), transforms[:, :3, 3].mean(axis=0))
