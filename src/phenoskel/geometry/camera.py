"""Pinhole cameras: intrinsics, projection and back-projection.

Frames follow OpenCV: x right, y down, z forward (metres). Pixel coordinates (u, v) have their
origin at the centre of the top-left pixel, u along columns, v along rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from phenoskel.geometry.pose import invert_pose, transform_points


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a pinhole camera.

    Parameters
    ----------
    K : (3, 3) array
        Camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    width, height : int
        Image size in pixels.
    distortion : (5,) array, optional
        OpenCV ``k1, k2, p1, p2, k3``; zeros (the default) for rectified images.

    Examples
    --------
    >>> cam = PinholeCamera.from_fov(width=640, height=480, hfov_deg=60.0)
    >>> uv, z = cam.project(np.array([[0.0, 0.0, 2.0]]))
    >>> uv.round(1).tolist(), z.tolist()
    ([[319.5, 239.5]], [2.0])
    """

    K: np.ndarray
    width: int
    height: int
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"PinholeCamera: K must be (3, 3) with positive focal lengths, got {K.tolist()}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"PinholeCamera: image size must be positive, got {self.width}x{self.height}")
        dist = np.zeros(5)
        given = np.asarray(self.distortion, dtype=float).ravel()
        dist[: min(5, given.size)] = given[:5]
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "distortion", dist)

    @classmethod
    def from_fov(cls, *, width: int, height: int, hfov_deg: float) -> PinholeCamera:
        """Square-pixel camera with the principal point at the image centre."""
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        K = np.array([[f, 0, (width - 1) / 2.0], [0, f, (height - 1) / 2.0], [0, 0, 1.0]])
        return cls(K=K, width=width, height=height)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0))

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera for an image resized by ``factor`` (e.g. 0.5 halves both sides)."""
        K = self.K.copy()
        K[:2, :2] *= factor
        K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
        return PinholeCamera(K, round(self.width * factor), round(self.height * factor), self.distortion)

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) camera-frame points to (N, 2) pixels; also return their depth z.

        Points with z <= 0 get NaN pixels.
        """
        p = _as_points(points_cam, "project")
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.where(z > 0, p[:, 0] / z, np.nan)
            yn = np.where(z > 0, p[:, 1] / z, np.nan)
        if self.has_distortion:
            xn, yn = _distort(xn, yn, self.distortion)
        uv = np.stack([self.fx * xn + self.cx, self.fy * yn + self.cy], axis=1)
        return uv, z

    def backproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Lift (N, 2) pixels with (N,) depths (z, metres) to (N, 3) camera-frame points."""
        uv = np.asarray(uv, dtype=float)
        depth = np.asarray(depth, dtype=float)
        if uv.ndim != 2 or uv.shape[1] != 2 or depth.shape != (uv.shape[0],):
            raise ValueError(f"backproject: expected (N, 2) pixels and (N,) depths, got {uv.shape} and {depth.shape}")
        xn = (uv[:, 0] - self.cx) / self.fx
        yn = (uv[:, 1] - self.cy) / self.fy
        if self.has_distortion:
            xn, yn = _undistort(xn, yn, self.distortion)
        return np.stack([xn * depth, yn * depth, depth], axis=1)

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) ray directions with z = 1 through every pixel centre (distortion ignored)."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        x = (u - self.cx) / self.fx
        y = (v - self.cy) / self.fy
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of pixels that fall inside the image."""
        u, v = uv[:, 0], uv[:, 1]
        return (u > -0.5) & (v > -0.5) & (u < self.width - 0.5) & (v < self.height - 0.5)


def project_points(
    camera: PinholeCamera, T_world_cam: np.ndarray, points_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points through a posed camera: returns (N, 2) pixels and (N,) depths."""
    return camera.project(transform_points(invert_pose(T_world_cam), points_world))


def _as_points(points: np.ndarray, where: str) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{where}: expected (N, 3) points, got shape {points.shape}")
    return points


def _distort(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def _undistort(xd: np.ndarray, yd: np.ndarray, d: np.ndarray, iterations: int = 10):
    # Fixed-point iteration, as OpenCV's undistortPoints; converges for moderate distortion.
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        xe, ye = _distort(x, y, d)
        x, y = x + (xd - xe), y + (yd - ye)
    return x, y
