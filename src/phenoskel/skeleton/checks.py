"""Sanity checks of a cloud before skeletonization: clouds whose skeleton is likely wrong.

``skeletonize`` returns a skeleton for any cloud, a flat plane included (hundreds of
segments). These checks say when the answer is probably meaningless, so the command line can
warn instead of printing it as if it were a plant.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> plane = np.c_[rng.uniform(0, 1, (500, 2)), np.zeros(500)]
>>> [w.split(":")[0] for w in cloud_warnings(plane, SkeletonConfig())]
['flat cloud']
"""

from __future__ import annotations

import numpy as np

from phenoskel.skeleton.config import SkeletonConfig

MIN_POINTS = 50  # fewer points than this make a handful of voxels, not a plant (ours)
FLAT_RATIO = 0.01  # thinnest spread / middle spread below this: a plane, not a plant (ours)
# The extent of a plant in voxels of SkeletonConfig.voxel_size: 0.5 and 5000 voxels are 5 mm
# and 50 m at the default 1 cm, far outside any vine; such a cloud is in other units (ours).
MIN_EXTENT_VOXELS = 0.5
MAX_EXTENT_VOXELS = 5000.0
# A point farther than this many robust extents (the 1st-99th percentile box's largest side)
# outside that box is a far outlier: a stray return, not part of the plant (ours).
OUTLIER_EXTENTS = 1.0
# Median (second / first principal spread) of 16-point neighbourhoods below this: the points
# lie on lines, with no surface around a branch (a polyline, not a scan) (ours).
LINE_RATIO = 0.05


def cloud_warnings(points: np.ndarray, config: SkeletonConfig) -> list[str]:
    """Reasons the skeleton of ``points`` is likely wrong; empty when the cloud looks like a plant.

    Parameters
    ----------
    points : (N, 3) float array
        The cloud, in the units of ``config`` (metres).
    config : SkeletonConfig
        Its ``voxel_size`` is the length scale the extent is compared with.

    Returns
    -------
    list of str
        One line each: too few points, far outliers, a flat (planar) cloud, points on lines
        with no surface, an extent that suggests other units than the config's.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"cloud_warnings: expected (N, 3) points, got shape {points.shape}")
    warnings = []
    if len(points) < MIN_POINTS:
        warnings.append(f"too few points: {len(points)} (< {MIN_POINTS}); the skeleton is unlikely to mean anything")
        if len(points) < 4:
            return warnings
    low, high = np.percentile(points, 1, axis=0), np.percentile(points, 99, axis=0)
    robust = float(np.max(high - low))
    outside = np.max(np.maximum(low - points, points - high), axis=1)
    far = outside > OUTLIER_EXTENTS * robust
    if far.any():
        warnings.append(
            f"far outliers: {int(far.sum())} points lie more than {OUTLIER_EXTENTS * robust:.4g} outside the box of the "
            f"rest (up to {float(outside.max()):.4g}); the extent and units checks use the rest, the skeleton "
            "may hold them as separate clusters"
        )
        points = points[~far]
    extent = float(np.max(np.ptp(points, axis=0)))
    voxel = config.voxel_size
    if extent > MAX_EXTENT_VOXELS * voxel:
        warnings.append(
            f"units: the cloud spans {extent:.4g} (> {MAX_EXTENT_VOXELS * voxel:g}) but the skeleton settings are in "
            f"metres (voxel_size {voxel:g}); a cloud in millimetres needs scaling by 0.001, or a --config in its units"
        )
    elif extent < MIN_EXTENT_VOXELS * voxel:
        warnings.append(
            f"units: the cloud spans only {extent:.4g} (< {MIN_EXTENT_VOXELS * voxel:g}) with voxel_size {voxel:g} m; "
            "is it in other units than metres?"
        )
    sample = points if len(points) <= 100_000 else points[np.random.default_rng(0).choice(len(points), 100_000, replace=False)]
    spread = np.linalg.svd(sample - sample.mean(axis=0), compute_uv=False) / np.sqrt(len(sample))
    if spread[1] > 0 and spread[2] < FLAT_RATIO * spread[1]:
        warnings.append(
            f"flat cloud: its thinnest spread is {spread[2] / spread[1]:.2g} of the next (a plane, not a plant); "
            "the skeleton's segments follow no branches"
        )
    elif _line_like(sample):
        warnings.append(
            "points on lines: neighbourhoods of 16 points have almost no spread across their line (a polyline or "
            "a one-pixel-wide scan, not a surface around branches); the skeleton follows the points but radii mean nothing"
        )
    return warnings


def _line_like(sample: np.ndarray) -> bool:
    from scipy.spatial import cKDTree

    if len(sample) < 16:
        return False
    probe = sample[np.random.default_rng(1).choice(len(sample), min(len(sample), 500), replace=False)]
    _, index = cKDTree(sample).query(probe, k=16)
    neighbours = sample[index]
    centred = neighbours - neighbours.mean(axis=1, keepdims=True)
    variance = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", centred, centred))
    ratio = np.sqrt(np.maximum(variance[:, 1], 0) / np.maximum(variance[:, 2], 1e-300))
    return bool(np.median(ratio) < LINE_RATIO)
