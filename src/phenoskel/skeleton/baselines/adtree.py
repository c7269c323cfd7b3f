"""AdTree-style single-tree baseline (Du et al. 2019; the thesis's AdTree baseline, Sec. 5.4.2).

Not AdTree itself: its idea, written over our building blocks. All points are assumed to
belong to one plant, so a single minimum spanning tree over the Delaunay graph of the
downsampled points is grown from the root (the lowest point); short branches are removed and
radii follow an allometric rule, thick at the root and thinning with the length carried
downstream. Both assumptions are the ones the thesis found wrong for vines (Sec. 5.4.2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import Delaunay

from phenoskel.skeleton import barbs, topology
from phenoskel.skeleton.graph import RootedForest, downsample, graph_from_edges
from phenoskel.skeleton.lines import initial_lines
from phenoskel.skeleton.skeleton import Skeleton, skeleton_from_segments


@dataclass(frozen=True)
class AdTreeConfig:
    """Parameters of :func:`adtree_skeleton`. Lengths in metres."""

    voxel_size: float = 0.01  # downsampling before the Delaunay graph (ours)
    branch_length: float = 0.03  # branches carrying less length are removed (= delta_b)
    segment_length: float = 0.04  # output segment length along each branch (ours)
    root_radius_search: float = 0.1  # points this close to the root measure its radius
    allometry_exponent: float = 0.5  # r = r_root (L / L_root) ** exponent (pipe model)


def adtree_skeleton(points: np.ndarray, config: AdTreeConfig | None = None) -> Skeleton:
    """One tree over all points, rooted at the lowest point, with allometric radii.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, 0.4, 2000); a = rng.uniform(0, 2 * np.pi, 2000)
    >>> cane = np.column_stack([0.006 * np.cos(a), 0.006 * np.sin(a), t])
    >>> adtree_skeleton(cane).n_clusters
    1
    """
    config = config or AdTreeConfig()
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 5 or not np.isfinite(points).all():
        raise ValueError(f"points must be a finite (N, 3) array with N >= 5, got shape {points.shape}")
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    nodes = downsample(points, voxel_size=config.voxel_size)
    tree = minimum_spanning_tree(graph_from_edges(nodes, _delaunay_edges(nodes)))
    tree = tree + tree.T
    root = int(np.argmin(nodes[:, 2]))
    forest = _rooted_at(tree, root)
    seconds["tree"] = time.perf_counter() - start

    start = time.perf_counter()
    kept = barbs.remove_barbs(forest, np.zeros(len(nodes), bool), barb_length=config.branch_length)
    child = np.flatnonzero((forest.parent >= 0) & kept)
    edges = np.column_stack([child, forest.parent[child]])
    paths = topology.get_topology(edges, len(nodes))
    lines = initial_lines(nodes, paths, np.zeros(len(nodes), np.int64), segment_length=config.segment_length)
    downstream = _downstream_length(forest, kept)
    radius = _allometric_radii(points, nodes, kept, lines, downstream, root, config)
    seconds["branches_and_radii"] = time.perf_counter() - start
    return skeleton_from_segments(lines.endpoints, lines.segments, radius, seconds)


def _delaunay_edges(nodes: np.ndarray) -> np.ndarray:
    simplices = Delaunay(nodes).simplices
    pairs = np.concatenate([simplices[:, [a, b]] for a in range(4) for b in range(a + 1, 4)])
    return np.unique(np.sort(pairs, axis=1), axis=0)


def _rooted_at(tree, root: int) -> RootedForest:
    from scipy.sparse.csgraph import breadth_first_order, dijkstra

    _, parent = breadth_first_order(tree, root, directed=False)
    depth = dijkstra(tree, indices=root)
    hops = dijkstra(tree, indices=root, unweighted=True).astype(np.int64)
    parent = np.where(parent < 0, -1, parent)
    weight = np.where(parent >= 0, depth - depth[np.maximum(parent, 0)], 0.0)
    return RootedForest(parent, weight, depth, hops)


def _downstream_length(forest: RootedForest, kept: np.ndarray) -> np.ndarray:
    downstream = np.zeros(len(forest.parent))
    weight = forest.weight * kept
    for level in reversed(forest.levels()):
        np.add.at(downstream, forest.parent[level], downstream[level] + weight[level])
    return downstream


def _allometric_radii(points, nodes, kept, lines, downstream, root, config) -> np.ndarray:
    from scipy.spatial import cKDTree

    near = points[np.linalg.norm(points - nodes[root], axis=1) < config.root_radius_search]
    centred = near - near.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0] if len(near) >= 3 else np.array([0, 0, 1.0])
    r_root = float(np.median(np.linalg.norm(centred - np.outer(centred @ axis, axis), axis=1))) if len(near) else 0.005
    # Each segment carries the downstream length of the kept node nearest its midpoint.
    middle = lines.endpoints[lines.segments].mean(axis=1)
    kept_ids = np.flatnonzero(kept)
    carried = downstream[kept_ids[cKDTree(nodes[kept_ids]).query(middle)[1]]]
    return r_root * (np.maximum(carried, 1e-6) / max(downstream[root], 1e-6)) ** config.allometry_exponent
