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

from phenoskel.pointcloud import voxel_indices

CANE, CORDON = 1, 2  # class ids, Sec. 4.1

THESIS_FEATURES = ("cane_voxels", "cordon_voxels", "pole_distance", "skeleton_length", "cane_pixels")
UNHELPFUL_FEATURES = ("brightness", "skeleton_2d_pixels")  # dropped by Lasso, Sec. 5.5.1
ALL_FEATURES = THESIS_FEATURES + UNHELPFUL_FEATURES + ("cane_area",)


@dataclass(frozen=True)
class FeatureConfig:
    """Options of :func:`pruning_features`."""

    voxel_size: float = 0.02  # cane and cordon voxels at 2 cm, Sec. 5.5.1

    def __post_init__(self) -> None:
        if not self.voxel_size > 0:
            raise ValueError(f"FeatureConfig.voxel_size must be > 0, got {self.voxel_size!r}")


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
    return features
