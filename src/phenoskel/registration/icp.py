"""ICP between two point clouds, point-to-plane by default (thesis Sec. 5.3.1).

The thesis fine-tunes the camera poses given by the robot's kinematics "by running Iterative
Closest Point (ICP) between frames"; point-to-plane ICP was measured far more reliable on the
vine scans than point-to-point, because thin canes give a point-to-point objective
many equally good sliding solutions while the plane term locks the surfaces together.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class ICPConfig:
    """Options of :func:`align_icp`. Lengths in metres.

    Sec. 5.3.1 names the method (ICP after a kinematic prior) but gives no parameters; the
    defaults below are ours, sized for the pose-prior error of a slider (centimetres between
    the two camera pairs) and the 2-5 mm stereo noise of the vine scans. ICP runs once per
    entry of ``scales``, each starting where the previous one ended, with the correspondence
    distance, voxel size and normal radius multiplied by that entry: the coarse passes pull
    in offsets of several centimetres, the last one is precise.
    """

    max_correspondence_distance: float = 0.01  # pairs farther apart are outliers (ours)
    max_iterations: int = 20  # ICP iterations per scale (ours)
    voxel_size: float = 0.005  # both clouds are voxel-downsampled first (ours); 0 = off
    normal_radius: float = 0.015  # neighbourhood of the target normals (ours)
    scales: tuple[float, ...] = (4.0, 2.0, 1.0)  # coarse to fine: distances, voxels, normal radius times these
    method: Literal["point_to_plane", "point_to_point"] = "point_to_plane"  # point-to-point for comparison
    normal_max_neighbors: int = 30
    relative_fitness: float = 1e-6  # convergence criteria of Open3D
    relative_rmse: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("max_correspondence_distance", "normal_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ICPConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.voxel_size < 0:
            raise ValueError(f"ICPConfig.voxel_size must be >= 0, got {self.voxel_size!r}")
        if self.max_iterations < 1 or self.normal_max_neighbors < 3:
            raise ValueError("ICPConfig: max_iterations must be >= 1 and normal_max_neighbors >= 3")
        if self.method not in ("point_to_plane", "point_to_point"):
            raise ValueError(f"ICPConfig.method must be 'point_to_plane' or 'point_to_point', got {self.method!r}")
        if not self.scales or any(not s > 0 for s in self.scales):
            raise ValueError(f"ICPConfig.scales must be positive numbers, coarse to fine, got {self.scales!r}")


@dataclass(frozen=True)
class ICPResult:
    """Outcome of one ICP run.

    Attributes
    ----------
    transformation : (4, 4) array
        Rigid transform taking the source points onto the target (``target ~ T @ source``).
    fitness : float
        Fraction of source points with a target point within the correspondence distance.
    inlier_rmse : float
        RMS distance of those inlier pairs, metres (point-to-point distance, as Open3D reports).
    num_correspondences : int
    """

    transformation: np.ndarray
    fitness: float
    inlier_rmse: float
    num_correspondences: int


def align_icp(
    source: np.ndarray,
    target: np.ndarray,
    *,
    init: np.ndarray | None = None,
    config: ICPConfig | None = None,
) -> ICPResult:
    """Align ``source`` to ``target`` with ICP (Open3D), point-to-plane unless ``config.method`` says otherwise.

    Parameters
    ----------
    source, target : (N, 3), (M, 3) arrays
        Points in metres, same frame.
    init : (4, 4) array, optional
        Starting transform of the source (identity by default).
    config : ICPConfig, optional

    Returns
    -------
    ICPResult
        With fitness 0 and ``transformation == init`` when either cloud is too small to align.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> target = rng.uniform(-0.2, 0.2, (2000, 3)) * [1, 1, 0.02]
    >>> result = align_icp(target + [0.0, 0.0, 0.005], target)
    >>> bool(abs(result.transformation[2, 3] + 0.005) < 1e-3)
    True
    """
    config = config or ICPConfig()
    source = _as_points(source, "source")
    target = _as_points(target, "target")
    init = np.eye(4) if init is None else np.asarray(init, dtype=float)
    if init.shape != (4, 4) or not np.all(np.isfinite(init)):
        raise ValueError(f"align_icp: init must be a finite (4, 4) matrix, got shape {init.shape}")
    if len(source) < 3 or len(target) < 3:
        return ICPResult(init.copy(), 0.0, 0.0, 0)
    return _run_open3d(source, target, init, config)


def _run_open3d(source: np.ndarray, target: np.ndarray, init: np.ndarray, config: ICPConfig) -> ICPResult:
    import open3d as o3d

    reg = o3d.pipelines.registration
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=config.relative_fitness,
        relative_rmse=config.relative_rmse,
        max_iteration=config.max_iterations,
    )
    estimation = (reg.TransformationEstimationPointToPlane() if config.method == "point_to_plane"
                  else reg.TransformationEstimationPointToPoint())
    transformation = init
    for scale in config.scales:
        src = _to_open3d(source, config.voxel_size * scale)
        tgt = _to_open3d(target, config.voxel_size * scale)
        tgt.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius * scale, max_nn=config.normal_max_neighbors)
        )
        with _open3d_threads(1):
            result = reg.registration_icp(
                src, tgt, config.max_correspondence_distance * scale, transformation,
                estimation, criteria,
            )
        transformation = result.transformation
    return ICPResult(
        transformation=np.asarray(result.transformation, dtype=float).copy(),
        fitness=float(result.fitness),
        inlier_rmse=float(result.inlier_rmse),
        num_correspondences=int(len(result.correspondence_set)),
    )


@contextlib.contextmanager
def _open3d_threads(count: int) -> Iterator[None]:
    """Limit Open3D's TBB threads inside the block, restoring the previous limit after.

    ``registration_icp`` sums its normal equations and inlier residuals in a TBB parallel
    reduction whose order depends on thread scheduling, so the same clouds gave poses that
    differed by up to 0.6 mm between runs (and a few skeleton clusters more or less); with
    one thread the sum, and hence the pose, is the same on every run. Voxel downsampling and
    normal estimation are per point and stay parallel.
    """
    import open3d as o3d

    previous = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(count)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(previous)


def _to_open3d(points: np.ndarray, voxel_size: float):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return cloud.voxel_down_sample(voxel_size) if voxel_size > 0 else cloud


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.size == 0:
        return points.reshape(0, 3)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"align_icp: {name} must be (N, 3) points, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"align_icp: {name} contains NaN or infinite coordinates")
    return points
