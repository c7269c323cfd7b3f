"""Far-view filter for fused multi-view clouds (thesis Sec. 5.3.1).

"Since stereo depth error goes up quadratically with distance, we check regions seen by
multiple cameras and discard points that come from significantly more distant (and therefore
less trustworthy) viewpoints." (Sec. 5.3.1)

A region is a voxel and its 26 neighbours (so a surface split by a voxel face is still one
region). In every region the nearest viewing distance among its points sets the standard;
points seen from more than ``distance_ratio`` times that distance are discarded. Regions seen
from one distance only (one camera, or cameras equally far) keep every point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FarViewConfig:
    """Options of :func:`far_view_mask`. The thesis says "significantly more distant" without
    numbers; ours: a ratio of 1.5 (2.25 times the depth error, Sec. 5.3.1's quadratic law) in
    regions of 3 x 3 x 3 voxels of 1 cm, large enough that a farther view's copy of a surface,
    displaced by its own depth error, still falls in the same region.
    """

    voxel_size: float = 0.01  # region = this voxel and its neighbours, metres (ours)
    distance_ratio: float = 1.5  # "significantly more distant" (ours)

    def __post_init__(self) -> None:
        if not self.voxel_size > 0:
            raise ValueError(f"FarViewConfig.voxel_size must be > 0, got {self.voxel_size!r}")
        if not self.distance_ratio >= 1:
            raise ValueError(f"FarViewConfig.distance_ratio must be >= 1, got {self.distance_ratio!r}")


def far_view_mask(
    points: np.ndarray,
    view_distance: np.ndarray,
    *,
    config: FarViewConfig | None = None,
) -> np.ndarray:
    """Boolean mask of the points to keep after discarding far-view points.

    Parameters
    ----------
    points : (N, 3) array
        Fused points in the world frame, metres.
    view_distance : (N,) array
        Distance from each point to the camera that measured it, metres.
    config : FarViewConfig, optional

    Returns
    -------
    keep : (N,) bool array

    Examples
    --------
    >>> pts = np.array([[0.0, 0, 0], [0.001, 0, 0], [1.0, 0, 0]])
    >>> far_view_mask(pts, np.array([0.8, 2.0, 2.0])).tolist()
    [True, False, True]
    """
    config = config or FarViewConfig()
    points = np.asarray(points, dtype=float)
    view_distance = np.asarray(view_distance, dtype=float)
    if points.size == 0:
        return np.zeros(0, dtype=bool)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"far_view_mask: points must be (N, 3), got shape {points.shape}")
    if view_distance.shape != (len(points),):
        raise ValueError(f"far_view_mask: view_distance must be ({len(points)},), got {view_distance.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(view_distance))):
        raise ValueError("far_view_mask: points and view_distance must be finite (drop NaN points first)")
    if np.any(view_distance <= 0):
        raise ValueError("far_view_mask: view_distance must be > 0 metres")
    cells = np.floor(points / config.voxel_size).astype(np.int64)
    cells -= cells.min(axis=0) - 1  # >= 1, so neighbours' codes stay unique and non-negative
    size = cells.max(axis=0) + 2
    codes, voxel = np.unique(_encode(cells, size), return_inverse=True)
    voxels = _decode(codes, size)
    nearest = np.full(len(voxels), np.inf)
    np.minimum.at(nearest, voxel, view_distance)
    return view_distance <= config.distance_ratio * _neighbourhood_min(voxels, nearest, size)[voxel]


def _neighbourhood_min(voxels: np.ndarray, values: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Minimum of ``values`` over each voxel and its 26 neighbours (voxels: unique cells >= 1)."""
    codes = _encode(voxels, size)
    order = np.argsort(codes)
    codes, sorted_values = codes[order], values[order]
    result = values.copy()
    for offset in np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1]), -1).reshape(-1, 3):
        wanted = _encode(voxels + offset, size)
        index = np.clip(np.searchsorted(codes, wanted), 0, len(codes) - 1)
        found = codes[index] == wanted
        result[found] = np.minimum(result[found], sorted_values[index[found]])
    return result


def _encode(cells: np.ndarray, size: np.ndarray) -> np.ndarray:
    return (cells[:, 0] * size[1] + cells[:, 1]) * size[2] + cells[:, 2]


def _decode(codes: np.ndarray, size: np.ndarray) -> np.ndarray:
    z = codes % size[2]
    y = (codes // size[2]) % size[1]
    return np.stack([codes // (size[1] * size[2]), y, z], axis=1)
