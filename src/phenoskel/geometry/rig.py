"""Rectified stereo rigs: baseline, disparity <-> depth, and the right camera's pose.

After rectification both cameras share the intrinsics ``K`` and the right camera sits at
``+baseline`` metres along the left camera's x axis, so ``depth = fx * baseline / disparity``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phenoskel.geometry.camera import PinholeCamera
from phenoskel.geometry.pose import make_pose


@dataclass(frozen=True)
class StereoRig:
    """A rectified stereo pair.

    Parameters
    ----------
    camera : PinholeCamera
        Intrinsics shared by the rectified left and right images.
    baseline : float
        Distance between the optical centres, metres (> 0).

    Examples
    --------
    >>> rig = StereoRig(PinholeCamera.from_fov(width=640, height=480, hfov_deg=60), baseline=0.1)
    >>> float(rig.disparity_to_depth(rig.depth_to_disparity(1.5)))
    1.5
    """

    camera: PinholeCamera
    baseline: float

    def __post_init__(self) -> None:
        if not np.isfinite(self.baseline) or self.baseline <= 0:
            raise ValueError(f"StereoRig: baseline must be a positive number of metres, got {self.baseline}")

    @property
    def T_left_right(self) -> np.ndarray:
        """Pose of the right camera in the left camera's frame."""
        return make_pose(np.eye(3), [self.baseline, 0.0, 0.0])

    def right_pose(self, T_world_left: np.ndarray) -> np.ndarray:
        """World-from-camera pose of the right camera given the left one."""
        return np.asarray(T_world_left, dtype=float) @ self.T_left_right

    def depth_to_disparity(self, depth):
        """Disparity in pixels for depth in metres; 0 where depth is not positive."""
        depth = np.asarray(depth, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(depth > 0, self.camera.fx * self.baseline / depth, 0.0)

    def disparity_to_depth(self, disparity):
        """Depth in metres for disparity in pixels; NaN where disparity is not positive."""
        disparity = np.asarray(disparity, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(disparity > 0, self.camera.fx * self.baseline / disparity, np.nan)

    def depth_error_per_disparity_pixel(self, depth):
        """How far one pixel of disparity error moves a point at ``depth``: z^2 / (f b), metres.

        This quadratic growth is why Sec. 5.3.1 discards points seen from farther viewpoints.
        """
        depth = np.asarray(depth, dtype=float)
        return depth**2 / (self.camera.fx * self.baseline)

    def scaled(self, factor: float) -> StereoRig:
        return StereoRig(self.camera.scaled(factor), self.baseline)
