"""``skeletonize``: the steps of thesis Sec. 5.3.2 in the order of Fig. 5.2.

    points -> downsample -> locally connected graph -> MST per cluster -> close MST cycles
           -> detect loop points -> remove barbs -> get topology -> get lines along topology
              (with junctions slid to the crotch between rounds) -> extend tips
           -> radius estimation -> [one-sided view offset] -> [bridge along masks]
           -> [bridge gaps] -> [drop short clusters] -> Skeleton
"""

from __future__ import annotations

import numpy as np

from phenoskel.progress import StageTimer
from phenoskel.skeleton import barbs, bridge, crotch, cycles, graph, lines, radius, tips, topology, view
from phenoskel.skeleton.config import SkeletonConfig
from phenoskel.skeleton.skeleton import Skeleton, skeleton_from_segments


def skeletonize(points: np.ndarray, config: SkeletonConfig | None = None, *, mask_views=None) -> Skeleton:
    """Skeletonize a cane point cloud (thesis Sec. 5.3.2).

    Parameters
    ----------
    points : (N, 3) float array, metres
        A segmented cane/cordon cloud; at least 2 finite points.
    config : SkeletonConfig, optional
        Defaults to ``SkeletonConfig()`` (thesis values plus the improvements listed in
        ``config.py``, lengths for vines); ``SkeletonConfig.thesis()`` switches the improvements
        off; ``phenoskel.skeleton.scale.auto_config(points)`` scales the lengths to any plant. Both share
        our choices where the thesis gives no method (axis contraction after downsampling,
        the spring term and box of the line fit).
    mask_views : sequence of phenoskel.skeleton.bridge.MaskView, optional
        Posed 2D masks of the plant (a stereo pipeline's cane masks). With ``bridge_gaps``,
        gaps the masks show as plant are bridged first (:func:`bridge.bridge_along_masks`),
        then the direction-based bridging runs on the ends left.

    Returns
    -------
    Skeleton
        Nodes with radii, edges with cluster ids; ``stage_seconds`` holds the time per step.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, 0.5, 3000); a = rng.uniform(0, 2 * np.pi, 3000)
    >>> cane = np.column_stack([t, 0.006 * np.cos(a), 0.006 * np.sin(a)])
    >>> skeletonize(cane).n_clusters
    1
    """
    config = config or SkeletonConfig()
    points = _validate(points)
    timer = StageTimer("skeleton")

    with timer("downsample"):
        nodes = graph.downsample(points, voxel_size=config.voxel_size)
        nodes = graph.contract_nodes(
            nodes, radius=config.contraction_radius, iterations=config.contraction_iterations,
            min_spread=config.contraction_min_spread,
        )
        # Contracted nodes crowd onto the axes; merge them back to one per voxel.
        nodes = graph.downsample(nodes, voxel_size=config.voxel_size)
    with timer("locally_connected_graph"):
        local = graph.locally_connected_graph(nodes, radius_search=config.radius_search)
        node_cluster = graph.clusters(local)
    with timer("mst"):
        tree = graph.mst_path(local)
        forest = graph.root_forest(tree)
    with timer("close_mst_cycles"):
        closing = cycles.close_mst_cycles(
            local, tree, forest, min_graph_distance=config.loop_min_graph_distance,
            nodes=nodes if config.close_leaf_to_any else None, max_angle_deg=config.loop_max_angle_deg,
        )
    with timer("remove_barbs"):
        loop_points = barbs.detect_loop_points(closing, len(nodes))
        kept = barbs.remove_barbs(forest, loop_points, barb_length=config.barb_length)
        kept &= _large_clusters(node_cluster, config.min_cluster_nodes)
        smooth = _smooth_graph_edges(forest.parent, kept, closing)
    with timer("get_topology"):
        paths = topology.get_topology(smooth, len(nodes))
    # The line fit, the tips and the radii all work on one fixed subset of the points.
    fit_points = _subsample(points, config.max_fit_points)
    with timer("get_lines_along_topology"):
        fitted = _fit_lines(fit_points, nodes, paths, node_cluster, config)
    if config.tip_max_extension > 0:
        with timer("extend_tips"):
            fitted = tips.extend_tips(
                fit_points, fitted, lateral=_near_line(config),
                max_extension=config.tip_max_extension, max_step=config.voxel_size / 2,
            )
    # Segments the fit left without a cylinder radius were fitted point-to-line.
    point_to_line = ~np.isfinite(fitted.radius)
    with timer("radius_estimation"):
        fitted = _estimate_radii(fit_points, fitted, config)
    if config.view_direction is not None:
        with timer("one_sided_view"):
            fitted = view.offset_one_sided_view(fitted, point_to_line, view_direction=config.view_direction)
    if config.bridge_gaps and mask_views:
        with timer("bridge_along_masks"):
            fitted = bridge.bridge_along_masks(
                fitted, mask_views, max_gap=config.mask_bridge_max_gap,
                max_angle_deg=config.mask_bridge_max_angle_deg, min_support=config.mask_bridge_min_support,
                min_views=config.mask_bridge_min_views,
            )
    if config.bridge_gaps:
        with timer("bridge_gaps"):
            fitted = bridge.bridge_gaps(
                fitted, max_gap=config.bridge_max_gap, max_angle_deg=config.bridge_max_angle_deg
            )
    if config.min_cluster_length > 0 and len(fitted.segments):
        fitted = _drop_short_clusters(fitted, config.min_cluster_length)
        if len(fitted.segments) == 0:
            raise ValueError(f"no skeleton found: every cluster is shorter than min_cluster_length ({config.min_cluster_length} m)")
    return skeleton_from_segments(fitted.endpoints, fitted.segments, fitted.radius, timer.seconds)


def _drop_short_clusters(fitted: lines.Lines, min_length: float) -> lines.Lines:
    """Segments of clusters whose total length is at least ``min_length``."""
    length = np.linalg.norm(fitted.endpoints[fitted.segments[:, 1]] - fitted.endpoints[fitted.segments[:, 0]], axis=1)
    labels, cluster = np.unique(fitted.cluster, return_inverse=True)
    keep = np.bincount(cluster, weights=length, minlength=len(labels))[cluster] >= min_length
    return lines.Lines(fitted.endpoints, fitted.segments[keep], fitted.radius[keep], fitted.cluster[keep])


def _validate(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points)).any(axis=1).sum())
        raise ValueError(f"points contain {bad} rows with NaN or infinite coordinates")
    if len(points) < 2:
        raise ValueError(f"points must hold at least 2 points to skeletonize, got {len(points)}")
    return points


def _large_clusters(node_cluster: np.ndarray, min_nodes: int) -> np.ndarray:
    return np.bincount(node_cluster)[node_cluster] >= min_nodes


def _smooth_graph_edges(parent: np.ndarray, kept: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Tree edges between kept nodes plus the closing edges: the graph of Fig. 5.7(a)."""
    child = np.flatnonzero((parent >= 0) & kept)
    child = child[kept[parent[child]]]
    tree_edges = np.column_stack([child, parent[child]])
    closing = closing[kept[closing[:, 0]] & kept[closing[:, 1]]]
    return np.concatenate([tree_edges, closing]).astype(np.int64)


def _fit_lines(fit_points, nodes, paths, node_cluster, config: SkeletonConfig) -> lines.Lines:
    initial = lines.initial_lines(nodes, paths, node_cluster, segment_length=config.segment_length)
    if len(initial.segments) == 0:
        raise ValueError(
            "no skeleton found: every cluster is smaller than min_cluster_nodes "
            f"({config.min_cluster_nodes}) downsampled nodes; the cloud may be too sparse "
            f"for voxel_size={config.voxel_size} m and radius_search={config.radius_search} m"
        )
    fit = dict(max_batch_endpoints=config.max_batch_endpoints, max_iterations=config.max_iterations,
               radius_bounds=(config.min_radius, config.max_radius), tension=config.line_tension,
               max_shift=config.max_endpoint_shift, bending=config.line_bending)
    spacing = config.voxel_size / 2
    # Node contraction pulls cane tips in by a few cm; a wider first association lets the
    # fit reach the tip points again.
    segment_of_point, _ = lines.associate_points(
        fit_points, initial, max_distance=2 * config.radius_search, spacing=spacing
    )
    fitted = lines.get_lines_along_topology(fit_points, segment_of_point, initial, objective="point_to_line", **fit)
    for _ in range(config.fit_rounds - 1):
        # Re-associate the points to the fitted lines, slide the junctions to the crotch, then
        # fit again; with the cylinder objective each round also fits the axes and radii of
        # thick segments.
        segment_of_point, _ = lines.associate_points(
            fit_points, fitted, max_distance=config.radius_search, spacing=spacing
        )
        if config.crotch_max_slide > 0:
            slid = crotch.slide_junctions(
                fit_points, fitted, segment_of_point, max_slide=config.crotch_max_slide, step=spacing,
                scale=_near_line(config), segment_length=config.segment_length,
            )
            if len(slid.segments) > len(fitted.segments):  # every move splits a segment
                fitted = slid
                segment_of_point, _ = lines.associate_points(
                    fit_points, fitted, max_distance=config.radius_search, spacing=spacing
                )
        fitted = lines.get_lines_along_topology(
            fit_points, segment_of_point, fitted, objective=config.line_objective,
            cylinder_min_radius=config.cylinder_min_radius, robust_scale=config.robust_scale,
            robust_per_spread=config.robust_per_spread, **fit,
        )
    return fitted


def _near_line(config: SkeletonConfig) -> float:
    """How near a line a point must lie to count as on it, for the crotch slide and the tips."""
    return 2 * (config.robust_scale or config.voxel_size / 2)


def _estimate_radii(fit_points, fitted: lines.Lines, config: SkeletonConfig) -> lines.Lines:
    segment_of_point, distance = lines.associate_points(
        fit_points, fitted, max_distance=config.radius_search, spacing=config.voxel_size / 2
    )
    r = radius.estimate_radii(
        fitted.segments, fitted.cluster, segment_of_point, distance,
        radius_prior=config.radius_prior, prior_weight=config.prior_weight,
        smoothing_weight=config.smoothing_weight,
    )
    r = np.clip(r, config.min_radius, config.max_radius)
    return lines.Lines(fitted.endpoints, fitted.segments, r, fitted.cluster)


def _subsample(points: np.ndarray, limit: int) -> np.ndarray:
    if len(points) <= limit:
        return points
    # Fixed seed: the same cloud always gives the same skeleton.
    keep = np.random.default_rng(0).choice(len(points), size=limit, replace=False)
    return points[np.sort(keep)]

