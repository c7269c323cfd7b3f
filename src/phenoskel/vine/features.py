"""Pruning-weight features of a vine scan (thesis Sec. 5.5.1).

The five variables of the thesis's model:

- ``cane_voxels``: filled voxels of the cane cloud at 2 cm;
- ``cordon_voxels``: filled voxels of the cordon cloud at 2 cm;
- ``pole_distance``: average distance from the robot to the central pole (metres);
- ``skeleton_length``: sum of the skeleton's line segments (metres);
- ``cane_pixels``: total number of pixels segmented as cane;

the two the thesis's Lasso found unhelpful, kept for that analysis:

- ``brightness``: mean grey level (0-255) of the vine (cane and cordon) pixels;
- ``skeleton_2d_pixels``: pixels of the 2D skeletons of the cane masks;

and the input of the Kicherer et al. baseline of Table 5.1:

- ``cane_area``: metric area of the cane pixels, square metres (each pixel covers
  ``(z / fx) * (z / fy)`` at its depth ``z``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from phenoskel.classes import CANE, CORDON
from phenoskel.pointcloud import voxel_indices

THESIS_FEATURES = ("cane_voxels", "cordon_voxels", "pole_distance", "skeleton_length", "cane_pixels")
UNHELPFUL_FEATURES = ("brightness", "skeleton_2d_pixels")  # dropped by Lasso, Sec. 5.5.1
OWN_SPACE_FEATURES = ("own_cane_voxels", "own_skeleton_length")
# phenoskel's model: the thesis's five with cane voxels and skeleton length kept to the vine's own space.
PHENOSKEL_FEATURES = ("own_cane_voxels", "cordon_voxels", "pole_distance", "own_skeleton_length", "cane_pixels")
ALL_FEATURES = THESIS_FEATURES + UNHELPFUL_FEATURES + ("cane_area",) + OWN_SPACE_FEATURES


@dataclass(frozen=True)
class FeatureConfig:
    """Options of :func:`pruning_features`."""

    voxel_size: float = 0.02  # cane and cordon voxels at 2 cm, Sec. 5.5.1
    own_space_half_width: float = 1.22  # metres: half the 8 ft vine spacing of Sec. 4.2

    def __post_init__(self) -> None:
        if not self.voxel_size > 0:
            raise ValueError(f"FeatureConfig.voxel_size must be > 0, got {self.voxel_size!r}")
        if not self.own_space_half_width > 0:
            raise ValueError(f"FeatureConfig.own_space_half_width must be > 0, got {self.own_space_half_width!r}")


def filled_voxels(points: np.ndarray, *, voxel_size: float = 0.02) -> int:
    """Number of filled voxels of side ``voxel_size`` metres (0 for an empty cloud).

    Examples
    --------
    >>> filled_voxels(np.array([[0.0, 0, 0], [0.005, 0, 0], [0.05, 0, 0]]))
    2
    """
    points = np.asarray(points, dtype=float)
    if points.size == 0:
        return 0
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"filled_voxels: points must be (N, 3), got shape {points.shape}")
    return int(len(voxel_indices(points, voxel_size)[1]))


def pole_distance(post_ranges: Sequence[np.ndarray]) -> float:
    """Average robot-to-pole distance: the mean over frames of each frame's median distance
    (metres) to the points it labelled post. Frames without post points are skipped; NaN if none.

    Examples
    --------
    >>> pole_distance([np.array([1.0, 1.2, 1.1]), np.array([]), np.array([0.9])])
    1.0
    """
    medians = [float(np.median(r)) for r in map(np.asarray, post_ranges) if r.size and np.isfinite(r).any()]
    return float(np.mean(medians)) if medians else float("nan")


def _points3(points: np.ndarray | None) -> np.ndarray:
    """(N, 3) float array; None or empty input gives (0, 3)."""
    return np.empty((0, 3)) if points is None else np.asarray(points, dtype=float).reshape(-1, 3)


def row_axis(camera_centres: np.ndarray | None) -> np.ndarray:
    """Unit vector along the row: the main direction of the slider's camera centres, (N, 3)
    metres; the world x axis when they do not spread (under 1 cm) or there is one frame.

    Examples
    --------
    >>> row_axis(np.array([[0.0, 0, 1], [0.5, 0, 1], [1.0, 0.01, 1]])).round(2).tolist()
    [1.0, 0.01, 0.0]
    """
    centres = _points3(camera_centres)
    if len(centres) < 2 or np.ptp(centres, axis=0).max() < 0.01:
        return np.array([1.0, 0.0, 0.0])
    _, _, vt = np.linalg.svd(centres - centres.mean(axis=0), full_matrices=False)
    axis = vt[0]
    return axis if axis[np.argmax(np.abs(axis))] > 0 else -axis


def pole_position(post_points: np.ndarray | None, fallback_points: np.ndarray) -> np.ndarray:
    """Where the vine's pole stands: the median of the points labelled post, else (no post
    seen) the median of ``fallback_points`` (the cordon, centred on the trunk of a bilateral
    cordon); NaNs when both are empty."""
    for points in map(_points3, (post_points, fallback_points)):
        if len(points):
            return np.median(points, axis=0)
    return np.full(3, np.nan)


def own_space_mask(points: np.ndarray, pole: np.ndarray, axis: np.ndarray, half_width: float) -> np.ndarray:
    """True for points within ``half_width`` metres of ``pole`` along the row ``axis``
    (all True when the pole is unknown).

    Examples
    --------
    >>> own_space_mask(np.array([[0.0, 0, 0], [1.0, 5, 0], [1.5, 0, 0]]), np.zeros(3), np.array([1.0, 0, 0]), 1.22).tolist()
    [True, True, False]
    """
    points = _points3(points)
    if not np.isfinite(pole).all():
        return np.ones(len(points), dtype=bool)
    return np.abs((points - pole) @ axis) <= half_width


def image_features(class_maps: Sequence[np.ndarray], images: Sequence[np.ndarray]) -> dict[str, float]:
    """``cane_pixels``, ``brightness`` and ``skeleton_2d_pixels`` summed over the images.

    Parameters
    ----------
    class_maps : sequence of (H, W) int arrays
        Class ids (1 cane, 2 cordon) of each image.
    images : sequence of (H, W, 3) uint8 arrays
        The (left) images the class maps belong to.
    """
    from skimage.morphology import skeletonize

    if len(class_maps) != len(images):
        raise ValueError(f"image_features: {len(class_maps)} class maps for {len(images)} images")
    cane_pixels = skeleton_pixels = 0
    vine_sum = vine_count = 0.0
    for i, (labels, image) in enumerate(zip(class_maps, images)):
        labels = np.asarray(labels)
        image = np.asarray(image)
        if image.shape[:2] != labels.shape:
            raise ValueError(f"image_features: image {i} is {image.shape[:2]}, its class map {labels.shape}")
        cane = labels == CANE
        vine = cane | (labels == CORDON)
        cane_pixels += int(cane.sum())
        skeleton_pixels += int(skeletonize(cane).sum()) if cane.any() else 0
        grey = image.reshape(labels.shape + (-1,)).astype(float).mean(axis=-1)
        vine_sum += float(grey[vine].sum())
        vine_count += float(vine.sum())
    return {
        "cane_pixels": float(cane_pixels),
        "brightness": vine_sum / vine_count if vine_count else float("nan"),
        "skeleton_2d_pixels": float(skeleton_pixels),
    }


def cane_area(class_maps: Sequence[np.ndarray], depths: Sequence[np.ndarray], fx: float, fy: float) -> float:
    """Metric area (m^2) of the cane pixels: each covers ``(z / fx) (z / fy)`` at depth ``z``.

    Cane pixels without a depth take the median depth of the image's other cane pixels (and
    are left out if the image has none).
    """
    total = 0.0
    for labels, depth in zip(class_maps, depths):
        cane = np.asarray(labels) == CANE
        z = np.asarray(depth, dtype=float)[cane]
        known = np.isfinite(z) & (z > 0)
        if not known.any():
            continue
        z = np.where(known, z, np.median(z[known]))
        total += float(np.sum(z * z)) / (fx * fy)
    return total


def pruning_features(
    *,
    cane_points: np.ndarray,
    cordon_points: np.ndarray,
    post_ranges: Sequence[np.ndarray],
    skeleton_length: float,
    class_maps: Sequence[np.ndarray],
    images: Sequence[np.ndarray],
    depths: Sequence[np.ndarray],
    fx: float,
    fy: float,
    post_points: np.ndarray | None = None,
    camera_centres: np.ndarray | None = None,
    skeleton_segments: tuple[np.ndarray, np.ndarray] | None = None,
    config: FeatureConfig | None = None,
) -> dict[str, float]:
    """Every feature of :data:`ALL_FEATURES` for one scan.

    Parameters
    ----------
    cane_points, cordon_points : (N, 3) arrays
        Fused cane and cordon clouds, world frame, metres.
    post_ranges : sequence of (K_i,) arrays
        Per frame, the distances (metres) from the camera to its post points.
    skeleton_length : float
        Total length of the skeleton's segments, metres.
    class_maps, images, depths : sequences, one per frame
        Class ids, left images and depth maps (metres, NaN where unknown).
    fx, fy : float
        Focal lengths of the images, pixels.
    post_points : (K, 3) array, optional
        Fused points labelled post, world frame; locate the pole for the own-space features.
    camera_centres : (F, 3) array, optional
        Registered camera centres; their spread gives the row direction.
    skeleton_segments : (start, end) pair of (S, 3) arrays, optional
        The skeleton's segments; a segment counts to the own space by its midpoint.
    """
    config = config or FeatureConfig()
    features = {
        "cane_voxels": float(filled_voxels(cane_points, voxel_size=config.voxel_size)),
        "cordon_voxels": float(filled_voxels(cordon_points, voxel_size=config.voxel_size)),
        "pole_distance": pole_distance(post_ranges),
        "skeleton_length": float(skeleton_length),
    }
    features.update(image_features(class_maps, images))
    features["cane_area"] = cane_area(class_maps, depths, fx, fy)
    pole = pole_position(post_points, cordon_points)
    axis = row_axis(camera_centres)
    cane = _points3(cane_points)
    own = own_space_mask(cane, pole, axis, config.own_space_half_width)
    features["own_cane_voxels"] = float(filled_voxels(cane[own], voxel_size=config.voxel_size))
    start, end = map(_points3, skeleton_segments or (None, None))
    inside = own_space_mask((start + end) / 2, pole, axis, config.own_space_half_width)
    features["own_skeleton_length"] = float(np.linalg.norm(end - start, axis=1)[inside].sum())
    return features
