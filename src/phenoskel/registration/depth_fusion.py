"""Coloured clouds from depth maps, fused into the world frame at given poses.

The depth-map counterpart of :func:`phenoskel.stereo.disparity_to_points`: a view's depth map
(z, metres) is lifted to points in its camera frame once (:func:`depth_to_points`), and the
views are moved into the world by any set of poses (:func:`fuse_views`). Lifting once and
posing many times is what the pose-noise validation of the alpha-beta metric needs (Sec. 3.4,
Fig. 3.12): the same true depth fused at many perturbed poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phenoskel.geometry import check_pose


@dataclass(frozen=True)
class ViewPoints:
    """One view's surface points in its camera frame: ``points`` (M, 3) metres, ``colours``
    (M, 3) uint8 and the ``pixels`` (M, 2) (u, v) they came from."""

    points: np.ndarray
    colours: np.ndarray
    pixels: np.ndarray


def depth_to_points(depth: np.ndarray, image: np.ndarray, camera_matrix: np.ndarray, *, stride: int = 1,
                    mask: np.ndarray | None = None) -> ViewPoints:
    """Lift every ``stride``-th pixel (both axes) with a depth to a coloured camera-frame point.

    Parameters
    ----------
    depth : (H, W) float array
        z of the surface seen at each pixel, metres; NaN or <= 0 = none.
    image : (H, W, 3) uint8 array
        Colours of the pixels.
    camera_matrix : (3, 3) array
        Pinhole intrinsics, pixels (no distortion).
    stride : int
        Keep pixels whose row and column are multiples of this.
    mask : (H, W) bool array, optional
        Only these pixels.

    Returns
    -------
    ViewPoints

    Examples
    --------
    >>> K = np.array([[100.0, 0, 1], [0, 100.0, 1], [0, 0, 1]])
    >>> depth = np.full((3, 3), np.nan); depth[1, 1] = 2.0; depth[0, 2] = 1.0
    >>> v = depth_to_points(depth, np.zeros((3, 3, 3), np.uint8), K)
    >>> v.points.tolist()
    [[0.01, -0.01, 1.0], [0.0, 0.0, 2.0]]
    """
    depth = np.asarray(depth, dtype=np.float64)
    image = np.asarray(image)
    K = np.asarray(camera_matrix, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_to_points: depth must be (H, W), got shape {depth.shape}")
    if image.shape != depth.shape + (3,):
        raise ValueError(f"depth_to_points: image must be {depth.shape + (3,)} like the depth, got {image.shape}")
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"depth_to_points: camera_matrix must be (3, 3) with positive focal lengths, got {K.tolist()}")
    if int(stride) < 1:
        raise ValueError(f"depth_to_points: stride must be >= 1, got {stride!r}")
    keep = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != depth.shape:
            raise ValueError(f"depth_to_points: mask must be {depth.shape}, got {mask.shape}")
        keep &= mask
    grid = np.zeros_like(keep)
    grid[::stride, ::stride] = True
    rows, cols = np.nonzero(keep & grid)
    z = depth[rows, cols]
    y = (rows - K[1, 2]) / K[1, 1]
    x = (cols - K[0, 2] - K[0, 1] * y) / K[0, 0]
    points = np.stack([x * z, y * z, z], axis=1)
    return ViewPoints(points, image[rows, cols].astype(np.uint8), np.stack([cols, rows], axis=1))


def fuse_views(views: list[ViewPoints], poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame union of camera-frame view points at the given world-from-camera poses.

    Returns
    -------
    points : (N, 3) float array
    colours : (N, 3) uint8 array
    view : (N,) int array
        Index of the view each point came from.

    Examples
    --------
    >>> v = ViewPoints(np.array([[0.0, 0, 1]]), np.array([[9, 9, 9]], np.uint8), np.zeros((1, 2), int))
    >>> T = np.eye(4); T[0, 3] = 0.5
    >>> fuse_views([v, v], np.stack([np.eye(4), T]))[0].tolist()
    [[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]]
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (len(views), 4, 4):
        raise ValueError(f"fuse_views: poses must be ({len(views)}, 4, 4) for {len(views)} views, got {poses.shape}")
    if len(views) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64)
    check_pose(poses, name="fuse_views: poses")
    points = np.concatenate([np.einsum("ij,nj->ni", T[:3, :3], v.points) + T[:3, 3] for v, T in zip(views, poses)])
    colours = np.concatenate([v.colours for v in views])
    view = np.repeat(np.arange(len(views)), [len(v.points) for v in views])
    return points, colours, view
