"""Point-cloud filters: voxel downsampling and outlier removal.

Each filter has an array form returning a boolean mask or indices (for callers that carry
their own per-point data) and accepts a :class:`PointCloud` for convenience.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from phenoskel.pointcloud.cloud import PointCloud


def voxel_indices(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Assign each point to a voxel of side ``voxel_size`` metres.

    Returns
    -------
    inverse : (N,) int array
        Voxel index of every point, in ``0 .. n_voxels - 1``.
    counts : (n_voxels,) int array
        Points per voxel. ``len(counts)`` is the number of filled voxels, the
        "cane voxels" / "cordon voxels" feature of Sec. 5.5.1 at ``voxel_size=0.02``.
    """
    points = np.asarray(points, dtype=float)
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel_size must be a positive number of metres, got {voxel_size}")
    if len(points) == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    keys = np.floor(points / voxel_size).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 2.0**62:
        # One integer per voxel, ordered as the rows of ``keys`` would be (x, then y, then z):
        # a 1-D unique is many times faster than np.unique(axis=0) on millions of points.
        codes = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(codes, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return inverse.ravel(), counts


def voxel_downsample(cloud: PointCloud, voxel_size: float) -> PointCloud:
    """One point per filled voxel: the centroid, the mean colour, and for each attribute the
    value of the point nearest that centroid (so class and instance ids stay valid labels).

    Examples
    --------
    >>> c = PointCloud(np.array([[0.0, 0, 0], [0.001, 0, 0], [1.0, 0, 0]]))
    >>> len(voxel_downsample(c, 0.01))
    2
    """
    inverse, counts = voxel_indices(cloud.points, voxel_size)
    n = len(counts)
    if n == 0:
        return cloud.select(np.zeros(0, dtype=bool))
    centroids = np.stack([np.bincount(inverse, weights=cloud.points[:, k], minlength=n) for k in range(3)], axis=1)
    centroids /= counts[:, None]
    colors = None
    if cloud.colors is not None:
        sums = np.stack([np.bincount(inverse, weights=cloud.colors[:, k].astype(float), minlength=n) for k in range(3)], axis=1)
        colors = np.round(sums / counts[:, None]).astype(np.uint8)
    attributes = {}
    if cloud.attributes:
        representative = _nearest_to_centroid(cloud.points, centroids, inverse)
        attributes = {k: v[representative] for k, v in cloud.attributes.items()}
    return PointCloud(centroids, colors, attributes)


def _nearest_to_centroid(points: np.ndarray, centroids: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points - centroids[inverse], axis=1)
    # One stable sort by voxel, then distance (a fraction below 1): several times faster than
    # np.lexsort((d, inverse)) on millions of points, in the same order.
    order = np.argsort(inverse + d / (2.0 * d.max() + 1e-300), kind="stable")
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return order[first]


def radius_outlier_mask(points: np.ndarray, *, radius: float, min_neighbors: int, workers: int = 1) -> np.ndarray:
    """True for points with at least ``min_neighbors`` other points within ``radius`` metres;
    the neighbours counted on ``workers`` threads (scipy's ``query_ball_point``)."""
    points = np.asarray(points, dtype=float)
    if radius <= 0 or min_neighbors < 0:
        raise ValueError(f"radius must be > 0 and min_neighbors >= 0, got {radius}, {min_neighbors}")
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    counts = cKDTree(points).query_ball_point(points, r=radius, return_length=True, workers=int(workers))
    return (counts - 1) >= min_neighbors


def statistical_outlier_mask(points: np.ndarray, *, neighbors: int = 20, std_ratio: float = 2.0) -> np.ndarray:
    """True for inliers: mean distance to the ``neighbors`` nearest points is below
    the cloud's mean of that distance plus ``std_ratio`` standard deviations."""
    points = np.asarray(points, dtype=float)
    if neighbors < 1 or std_ratio <= 0:
        raise ValueError(f"neighbors must be >= 1 and std_ratio > 0, got {neighbors}, {std_ratio}")
    if len(points) <= neighbors:
        return np.ones(len(points), dtype=bool)
    d, _ = cKDTree(points).query(points, k=neighbors + 1)
    mean_d = d[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def remove_radius_outliers(cloud: PointCloud, *, radius: float, min_neighbors: int) -> PointCloud:
    """Cloud form of :func:`radius_outlier_mask`."""
    return cloud.select(radius_outlier_mask(cloud.points, radius=radius, min_neighbors=min_neighbors))


def remove_statistical_outliers(cloud: PointCloud, *, neighbors: int = 20, std_ratio: float = 2.0) -> PointCloud:
    """Cloud form of :func:`statistical_outlier_mask`."""
    return cloud.select(statistical_outlier_mask(cloud.points, neighbors=neighbors, std_ratio=std_ratio))
