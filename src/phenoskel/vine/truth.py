"""Truth checks of the vine pipeline on scans with ground truth (beyond the thesis).

The thesis had no 3D truth; synthetic scans do. Three checks, one per stage:

- registration: pose error of the priors and of the refined poses against the true poses,
  both absolute and after the one rigid motion of the whole scan that no image can observe;
- fusion: distance of the fused cane points to the true cane surfaces, and how much of the
  true centrelines has a cane point near it;
- skeleton: :func:`phenoskel.skeleton.metrics.score_skeleton` against the true
  centrelines.

And the ceiling above them all: the share of the true centrelines that at least one view
sees in its true depth buffer (:func:`centreline_visibility`), with the share of that visible
part still covered after each stage of the pipeline (:func:`stage_coverage`) and the
skeleton's recall against it (:func:`visible_scores`), so that every lost metre of cane is
put down to one stage: not visible, not labelled cane, not matched by stereo, misplaced by
registration, removed by a filter, or lost in the skeleton.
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
    from phenoskel.skeleton.metrics import sample_polylines

    samples, sample_radius = sample_polylines(centrelines, radii, spacing)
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


def centreline_visibility(
    samples: np.ndarray,
    sample_radius: np.ndarray,
    cameras,
    poses: np.ndarray,
    depths,
    *,
    max_depth: float = np.inf,
    tolerance: float = 0.005,
    window: int = 1,
) -> np.ndarray:
    """Which view sees which centreline sample, from the views' true depth buffers.

    A sample at depth z with radius r is seen by a view when it projects into the image, lies
    within ``max_depth`` of the camera, and a pixel within ``window`` pixels of its projection
    has a true depth between z - r - ``tolerance`` (the cane's own front surface) and
    z + ``tolerance``: nothing nearer stands in front of it. The window lets a cane one
    pixel wide count where its centreline falls between pixel centres.

    Parameters
    ----------
    samples : (N, 3) float
        Centreline samples, world frame (e.g. :func:`phenoskel.skeleton.metrics.sample_polylines`).
    sample_radius : (N,) float
    cameras : sequence of PinholeCamera, one per view
    poses : (V, 4, 4) float
        True world-from-camera poses.
    depths : sequence of (H, W) float
        True depth z of each view, metres, NaN where nothing was hit.

    Returns
    -------
    (V, N) bool

    Examples
    --------
    A sample 1 m in front of a camera, with a wall 0.5 m in front of it or none:

    >>> from phenoskel.geometry import PinholeCamera
    >>> camera = PinholeCamera.from_fov(width=8, height=8, hfov_deg=60)
    >>> free = np.full((8, 8), np.nan, np.float32); free[3:5, 3:5] = 0.997
    >>> wall = np.full((8, 8), 0.5, np.float32)
    >>> centreline_visibility(np.array([[0.0, 0, 1]]), np.array([0.003]), [camera] * 2,
    ...                       np.stack([np.eye(4)] * 2), [free, wall]).ravel().tolist()
    [True, False]
    """
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    sample_radius = np.asarray(sample_radius, dtype=float).reshape(-1)
    if len(sample_radius) != len(samples):
        raise ValueError(f"centreline_visibility: {len(samples)} samples but {len(sample_radius)} radii")
    if not len(cameras) == len(poses) == len(depths):
        raise ValueError(f"centreline_visibility: {len(cameras)} cameras, {len(poses)} poses and {len(depths)} depth maps")
    seen = np.zeros((len(poses), len(samples)), dtype=bool)
    for v, (camera, pose, depth) in enumerate(zip(cameras, poses, depths)):
        if depth is None:
            continue
        rows, cols, z, inside = _pixels(camera, pose, samples, max_depth)
        with np.errstate(invalid="ignore"):
            for d_row, d_col, pick in _window(rows, cols, inside, depth.shape, window):
                observed = np.asarray(depth)[rows[pick] + d_row, cols[pick] + d_col]
                near_enough = (observed >= z[pick] - sample_radius[pick] - tolerance) & (observed <= z[pick] + tolerance)
                seen[v, pick] |= near_enough
    return seen


def labelled_in_view(
    samples: np.ndarray,
    seen: np.ndarray,
    cameras,
    poses: np.ndarray,
    masks,
    *,
    window: int = 1,
) -> np.ndarray:
    """(N,) bool: a sample lands on a mask pixel (within ``window``) in a view that sees it.

    ``seen`` is :func:`centreline_visibility`'s (V, N) answer and ``masks`` one (H, W) bool
    mask per view (the cane pixels the pipeline used), so the share of visible samples this
    leaves out is what segmentation lost.
    """
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    hit = np.zeros(len(samples), dtype=bool)
    for v, (camera, pose, mask) in enumerate(zip(cameras, poses, masks)):
        rows, cols, _, inside = _pixels(camera, pose, samples, np.inf)
        inside &= seen[v]
        for d_row, d_col, pick in _window(rows, cols, inside, mask.shape, window):
            hit[pick] |= np.asarray(mask)[rows[pick] + d_row, cols[pick] + d_col]
    return hit


def stage_coverage(
    samples: np.ndarray,
    sample_radius: np.ndarray,
    visible: np.ndarray,
    stages: dict[str, np.ndarray],
    *,
    tolerance: float = 0.005,
) -> dict[str, float]:
    """Share of the visible centreline with a point of each stage within radius + ``tolerance``.

    ``stages`` maps a stage name to its (M, 3) points (world frame, aligned like the truth);
    the answer keeps the order of ``stages``. The same coverage test as
    :func:`cloud_to_truth`'s ``centreline_coverage``, restricted to the ``visible`` samples.

    Examples
    --------
    >>> samples = np.c_[np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)]
    >>> visible = samples[:, 0] <= 0.5 + 1e-9
    >>> stage_coverage(samples, np.full(11, 0.003), visible, {"stereo": samples[:3]})
    {'stereo': 0.5}
    """
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    visible = np.asarray(visible, dtype=bool)
    target = samples[visible]
    limit = np.asarray(sample_radius, dtype=float)[visible] + tolerance
    shares = {}
    for name, points in stages.items():
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(target) == 0:
            shares[name] = float("nan")
        elif len(points) == 0:
            shares[name] = 0.0
        else:
            d, _ = cKDTree(points).query(target, distance_upper_bound=float(limit.max()) + 1e-9)
            shares[name] = float(np.mean(d <= limit))
    return shares


def visible_scores(skeleton, samples: np.ndarray, visible: np.ndarray, *, spacing: float = 0.002,
                   tolerances=(0.005, 0.01, 0.02)) -> dict[str, float]:
    """Skeleton recall against the visible centreline, precision against the whole truth.

    A skeleton point on a hidden part of a true cane (a bridge across an occlusion) is right,
    so precision keeps every true sample; recall asks only for what a view could see.
    Keys ``recall@1cm_visible``, ``precision@1cm_visible`` (= the plain precision),
    ``f1@1cm_visible``, for 5 mm, 1 cm and 2 cm.
    """
    from phenoskel.skeleton.metrics import sample_skeleton

    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    visible = np.asarray(visible, dtype=bool)
    points, _ = sample_skeleton(skeleton, spacing)
    scores = {}
    for tau in tolerances:
        label = f"{tau * 1000:g}mm" if tau < 0.01 else f"{tau * 100:g}cm"
        if len(points) == 0 or not visible.any():
            precision = recall = 0.0
        else:
            d_sk, _ = cKDTree(samples).query(points, distance_upper_bound=tau * 1.001)
            d_true, _ = cKDTree(points).query(samples[visible], distance_upper_bound=tau * 1.001)
            precision, recall = float(np.mean(d_sk <= tau)), float(np.mean(d_true <= tau))
        scores[f"precision@{label}_visible"] = precision
        scores[f"recall@{label}_visible"] = recall
        scores[f"f1@{label}_visible"] = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return scores


def skeleton_to_truth(skeleton, centrelines: list[np.ndarray], radii: list[np.ndarray]) -> dict[str, float]:
    """The skeletonization issue's ground-truth metrics as a flat dict."""
    from phenoskel.skeleton.metrics import score_skeleton

    return score_skeleton(skeleton, centrelines, radii).as_row()


def _pixels(camera, pose, samples, max_depth):
    """Rounded pixel of every sample in a posed camera, its depth, and whether it is in view."""
    from phenoskel.geometry import project_points

    uv, z = project_points(camera, pose, samples)
    with np.errstate(invalid="ignore"):
        inside = camera.in_image(uv) & (z > 0) & (z <= max_depth)
    cols = np.where(inside, np.rint(np.nan_to_num(uv[:, 0])), 0).astype(np.int64)
    rows = np.where(inside, np.rint(np.nan_to_num(uv[:, 1])), 0).astype(np.int64)
    return rows, cols, z, inside


def _window(rows, cols, inside, shape, window):
    """(d_row, d_col, indices of the in-view samples whose shifted pixel is in the image)."""
    for d_row in range(-window, window + 1):
        for d_col in range(-window, window + 1):
            ok = inside & (rows + d_row >= 0) & (rows + d_row < shape[0]) & (cols + d_col >= 0) & (cols + d_col < shape[1])
            yield d_row, d_col, np.flatnonzero(ok)


def _mean_transform(transforms: np.ndarray) -> np.ndarray:
    rotvec = np.mean([axis_angle_from_rotation(T[:3, :3]) for T in transforms], axis=0)
    return make_pose(rotation_from_axis_angle(rotvec), transforms[:, :3, 3].mean(axis=0))
