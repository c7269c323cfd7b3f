"""Laplacian contraction baseline (Cao et al. 2010; the thesis's LC baseline, Sec. 5.4.2).

Points are contracted by iterating the least-squares system of Cao et al.

    [ W_L L ]        [   0   ]
    [  W_H  ] P'  =  [ W_H P ]

with the point-cloud Laplacian L and mass matrix M of ``robust-laplacian`` recomputed on the
contracted points each iteration, W_L growing by s_L and W_H_i = W_H0 sqrt(M0_i / M_i). As the
thesis evaluated it, every contracted point is then joined to its two nearest neighbours and
given one fixed radius.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import diags
from scipy.sparse.linalg import cg
from scipy.spatial import cKDTree

from phenoskel.skeleton.graph import downsample
from phenoskel.skeleton.skeleton import Skeleton, skeleton_from_segments


@dataclass(frozen=True)
class LaplacianConfig:
    """Parameters of :func:`laplacian_skeleton`. Lengths in metres."""

    voxel_size: float = 0.01  # input downsampling (ours: full resolution took 66-70 s / 50k)
    iterations: int = 3  # contraction iterations (Cao et al. stop at a volume ratio)
    # Cao et al. set W_L0 = 1e-3 sqrt(mean face area) for a cotangent Laplacian of a mesh; the
    # weak point-cloud Laplacian of robust-laplacian has other units, and that value left the
    # points where they were, so W_L0 is set directly (swept on the synthetic vines).
    initial_contraction: float = 0.1  # W_L0 (best F1 of 0.1, 1, 10 on synthetic vines)
    contraction_growth: float = 3.0  # s_L, Cao et al. 2010
    attraction: float = 1.0  # W_H0, Cao et al. 2010
    n_neighbors: int = 30  # robust-laplacian neighbourhood
    merge_distance: float = 0.004  # contracted points closer than this merge (ours)
    radius: float = 0.005  # the fixed radius of Sec. 5.4.2 (r_prior)


def laplacian_skeleton(points: np.ndarray, config: LaplacianConfig | None = None) -> Skeleton:
    """Skeleton of ``points`` (N, 3) by Laplacian contraction + 2-nearest-neighbour joining.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, 0.4, 2000); a = rng.uniform(0, 2 * np.pi, 2000)
    >>> cane = np.column_stack([t, 0.006 * np.cos(a), 0.006 * np.sin(a)])
    >>> laplacian_skeleton(cane).n_clusters >= 1
    True
    """
    import robust_laplacian

    config = config or LaplacianConfig()
    points = _validate(points)
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    nodes = downsample(points, voxel_size=config.voxel_size)
    # Work in a unit-sized frame: Cao et al.'s weights assume a normalized model.
    centre, scale = nodes.mean(axis=0), np.ptp(nodes, axis=0).max() or 1.0
    current = (nodes - centre) / scale
    laplacian, mass = robust_laplacian.point_cloud_laplacian(current, n_neighbors=config.n_neighbors)
    area0 = np.maximum(mass.diagonal(), 1e-18)
    w_l = config.initial_contraction
    w_h = np.full(len(current), config.attraction)
    for _ in range(config.iterations):
        normal = (w_l**2) * (laplacian.T @ laplacian) + diags(w_h**2)
        # The system is SPD; conjugate gradients from the current positions beat a direct solve.
        current = np.column_stack(
            [cg(normal.tocsr(), w_h**2 * current[:, k], x0=current[:, k], rtol=1e-5, maxiter=200)[0] for k in range(3)]
        )
        laplacian, mass = robust_laplacian.point_cloud_laplacian(current, n_neighbors=config.n_neighbors)
        w_l *= config.contraction_growth
        w_h = config.attraction * np.sqrt(area0 / np.maximum(mass.diagonal(), 1e-18))
    seconds["contraction"] = time.perf_counter() - start

    start = time.perf_counter()
    contracted = downsample(current * scale + centre, voxel_size=config.merge_distance)
    edges = _two_nearest_neighbour_edges(contracted)
    seconds["connect"] = time.perf_counter() - start
    return skeleton_from_segments(contracted, edges, np.full(len(edges), config.radius), seconds)


def _two_nearest_neighbour_edges(points: np.ndarray) -> np.ndarray:
    _, nearest = cKDTree(points).query(points, k=min(3, len(points)))
    nearest = nearest.reshape(len(points), -1)
    edges = np.concatenate([np.column_stack([np.arange(len(points)), nearest[:, k]]) for k in range(1, nearest.shape[1])])
    edges = np.sort(edges, axis=1)
    return np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)


def _validate(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points contain NaN or infinite coordinates")
    if len(points) < 4:
        raise ValueError(f"points must hold at least 4 points, got {len(points)}")
    return points
