"""Global registration of the views by ICP on seed landmarks and a pose graph (Sec. 3.3.2).

"Instead we choose a limited set of high-quality points in the cloud and run ICP only on those
points [...] The set of good seeds from image I_i are then used as node P_i in the pose graph,
and pose graph optimization is performed using the Levenberg-Marquardt algorithm."

- **Edges** (:func:`pose_graph_edges`): each view to the next ``ring_neighbours`` views along its
  ring (``ring`` for the next one, ``skip`` beyond), the last views of a closed ring to its
  first ones (``loop``: the loop closure round the panicle), and each view to the
  ``between_neighbours`` views of the next ring nearest its angle (``between``).
- **Pairwise ICP** on the landmark points of the two views (:func:`phenoskel.registration.align_icp`,
  point-to-plane, coarse to fine), started from the relative pose prior (refined by the mask
  shift of :mod:`phenoskel.sorghum.shift_prior` where given). An edge is kept when enough of
  the source points found a partner: a share of them (``min_fitness``) or a number
  (``min_inliers``, for the band where the two rings of a long head overlap); its information
  matrix is Open3D's from the correspondences.
- **Pose graph**: Open3D's ``PoseGraph`` with the views as nodes (initialised at their priors)
  and the kept edges, optimised by ``global_optimization`` with Levenberg-Marquardt. ``ring``
  edges are certain; ``loop``, ``skip`` and ``between`` edges are uncertain, so its line
  process prunes those that disagree with the rest (``edge_prune_threshold``).
- **Without the final optimisation** (the *No Final Optimize* ablation): the pairwise ICP
  transforms are chained from the first view along a spanning tree of the kept edges (ring
  edges first, then one edge to the next ring), :func:`chain_poses`.

Views in no kept edge, or in a part of the graph cut off from the first view's, keep their
prior moved by the correction of the nearest registered view on their ring (``registered``
says which views were registered).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from phenoskel.geometry import invert_pose
from phenoskel.registration import ICPConfig

EDGE_KINDS = ("ring", "loop", "skip", "between")


def seed_icp_config() -> ICPConfig:
    """ICP sized for seed landmarks: priors a few mm off, stereo points 0.2-0.5 mm apart (ours)."""
    return ICPConfig(max_correspondence_distance=0.001, max_iterations=30, voxel_size=0.0005,
                     normal_radius=0.002, scales=(4.0, 2.0, 1.0))


@dataclass(frozen=True)
class SeedRegistrationConfig:
    """Pairwise ICP and pose-graph options (lengths in metres; the numbers are ours)."""

    icp: ICPConfig = field(default_factory=seed_icp_config)
    ring_neighbours: int = 2  # edges to the next 1..k views on the ring (1: neighbours only)
    between_neighbours: int = 2  # edges to the views of the next ring nearest in angle
    min_fitness: float = 0.3  # share of source points with a partner for the edge to count
    # ... or this many source points with a partner (finest ICP level): the two rings of a long
    # head overlap on a band only, a small share of each view but many points
    min_inliers: int = 300
    min_points: int = 100  # views with fewer landmark points take part in no edge
    max_correspondence_distance: float = 0.001  # of the pose graph's line process (Open3D option)
    edge_prune_threshold: float = 0.25  # uncertain edges with a lower line-process weight are pruned
    preference_loop_closure: float = 1.0  # weight of the uncertain edges against the ring edges
    # Kinematic prior edges: for every pair of the graph, the arm's relative pose
    # inv(T_target) @ T_source as a certain edge with information prior_weight * diag(1 / (2 s_r^2)
    # x 3, 1 / (2 s_t^2) x 3) from the rig's stated per-view noise (the 2: both views' noise).
    # Open3D's ICP information is per unit residual variance, so prior_weight is in m^2: the
    # variance one ICP correspondence stands for. 0 = no prior edges (the thesis's graph); 1e-6
    # lowered pose and rotation errors on all 8 generated panicles tried (docs/sorghum_reconstruction.md).
    prior_weight: float = 1e-6  # ours
    prior_translation_sigma: float = 0.0004  # per-view translation noise of the priors, m (the rig's)
    prior_rotation_sigma: float = 0.0005  # per-view rotation noise of the priors, rad (the rig's)

    def __post_init__(self) -> None:
        if self.ring_neighbours < 1 or self.between_neighbours < 0:
            raise ValueError("SeedRegistrationConfig: ring_neighbours must be >= 1 and between_neighbours >= 0")
        if not 0 <= self.min_fitness <= 1 or self.min_points < 3 or self.min_inliers < 3:
            raise ValueError("SeedRegistrationConfig: min_fitness must lie in [0, 1], min_points and min_inliers be >= 3")
        if not self.max_correspondence_distance > 0 or not 0 <= self.edge_prune_threshold <= 1:
            raise ValueError("SeedRegistrationConfig: max_correspondence_distance > 0 and edge_prune_threshold in [0, 1] needed")
        if self.prior_weight < 0 or not (self.prior_translation_sigma > 0 and self.prior_rotation_sigma > 0):
            raise ValueError("SeedRegistrationConfig: prior_weight must be >= 0 and the prior sigmas > 0")


@dataclass(frozen=True)
class Edge:
    """A pair of views (positions into the kept views) registered to each other."""

    source: int
    target: int
    kind: str


@dataclass
class EdgeResult:
    """Pairwise ICP of one edge: ``transformation`` takes source camera points to target camera points."""

    edge: Edge
    transformation: np.ndarray
    fitness: float
    inlier_rmse: float
    accepted: bool
    pruned: bool = False
    information: np.ndarray | None = None
    inliers: int = 0  # source points with a partner at the finest ICP level

    def to_dict(self, names: list[str] | None = None) -> dict:
        name = (lambda i: names[i]) if names is not None else (lambda i: i)
        return {"source": name(self.edge.source), "target": name(self.edge.target), "kind": self.edge.kind,
                "fitness": round(self.fitness, 4), "inliers": self.inliers, "inlier_rmse_mm": round(1000 * self.inlier_rmse, 4),
                "accepted": self.accepted, "pruned": self.pruned}


@dataclass
class SeedRegistration:
    """Registered poses (world-from-camera, one per kept view) and what led to them."""

    poses: np.ndarray
    edges: list[EdgeResult]
    registered: np.ndarray  # (K,) bool: the view's pose comes from the graph, not its prior
    optimised: bool
    seconds: dict[str, tuple[float, float]] = field(default_factory=dict)  # step -> (wall, CPU) seconds

    def summary(self) -> dict:
        kept = [e for e in self.edges if e.accepted]
        return {"edges": len(self.edges), "edges_accepted": len(kept),
                "edges_pruned": sum(e.pruned for e in kept), "views_registered": int(self.registered.sum()),
                "optimised": self.optimised,
                **{f"edges_{k}": sum(e.edge.kind == k for e in kept) for k in EDGE_KINDS}}


def pose_graph_edges(rings: list[np.ndarray], closed: list[bool], angles: np.ndarray, *,
                     ring_neighbours: int = 2, between_neighbours: int = 2) -> list[Edge]:
    """The edges of the pose graph of a (double) ring.

    Parameters
    ----------
    rings : list of (n,) int arrays
        Positions of each ring's views, in angular order (lower ring first).
    closed : list of bool
        Whether each ring goes all the way round (its last view neighbours its first).
    angles : (K,) array
        Angle of every view round the panicle axis, radians.
    ring_neighbours, between_neighbours : int

    Examples
    --------
    >>> rings = [np.arange(4), np.arange(4, 8)]
    >>> angles = np.tile(np.arange(4) * np.pi / 2, 2)
    >>> edges = pose_graph_edges(rings, [True, True], angles, ring_neighbours=1, between_neighbours=1)
    >>> [(e.source, e.target, e.kind) for e in edges][:5]
    [(0, 1, 'ring'), (1, 2, 'ring'), (2, 3, 'ring'), (3, 0, 'loop'), (4, 5, 'ring')]
    >>> sum(e.kind == "between" for e in edges)
    4
    """
    edges = []
    for members, is_closed in zip(rings, closed):
        n = len(members)
        for k in range(n):
            for step in range(1, ring_neighbours + 1):
                j = k + step
                if j >= n and (not is_closed or n <= step):
                    continue
                kind = "ring" if step == 1 and j < n else "loop" if step == 1 else "skip"
                edges.append(Edge(int(members[k]), int(members[j % n]), kind))
    for lower, upper in zip(rings[:-1], rings[1:]):
        if not len(upper):
            continue
        for k in lower:
            distance = np.abs(np.angle(np.exp(1j * (angles[upper] - angles[k]))))
            for j in np.argsort(distance, kind="stable")[:between_neighbours]:
                edges.append(Edge(int(k), int(upper[j]), "between"))
    return edges


def register_views(
    points: list[np.ndarray],
    priors: np.ndarray,
    edges: list[Edge],
    *,
    init: dict[tuple[int, int], np.ndarray] | None = None,
    config: SeedRegistrationConfig | None = None,
    optimise: bool = True,
    reference: int = 0,
    pairwise: list[EdgeResult] | None = None,
) -> SeedRegistration:
    """Pairwise ICP on every edge, then the pose graph (or the chain without optimisation).

    Parameters
    ----------
    points : list of (N_i, 3) arrays
        Each view's registration points in its own camera frame (its landmark seed points).
    priors : (K, 4, 4) array
        Pose priors, world-from-camera.
    edges : list of Edge
    init : dict (source, target) -> (4, 4), optional
        Starting relative transforms of ICP (source camera to target camera); default the
        priors' ``inv(T_target) @ T_source``.
    config : SeedRegistrationConfig, optional
    optimise : bool
        Optimise the pose graph (True) or chain the pairwise transforms (False).
    reference : int
        The view that keeps its prior (the gauge).
    pairwise : list of EdgeResult, optional
        The pairwise ICP of ``edges`` from an earlier call with the same points, starts and ICP
        options: only the pose graph (or the chain) runs. Copied, never changed.

    Returns
    -------
    SeedRegistration
    """
    config = config or SeedRegistrationConfig()
    priors = np.asarray(priors, dtype=float)
    if priors.ndim != 3 or priors.shape[1:] != (4, 4) or len(priors) != len(points):
        raise ValueError(f"register_views: need one (4, 4) prior per view, got {priors.shape} for {len(points)} views")
    clock = time.perf_counter(), time.process_time()
    if pairwise is not None:
        if [r.edge for r in pairwise] != list(edges):
            raise ValueError("register_views: pairwise results are not for the given edges")
        results = [dataclasses.replace(r, pruned=False) for r in pairwise]
    else:
        results = _pairwise_all(_Prepared(points, config), priors, edges, init, config)
    seconds = {"pairwise_icp": (time.perf_counter() - clock[0], time.process_time() - clock[1])}
    clock = time.perf_counter(), time.process_time()
    graph_nodes = _component(len(points), [r for r in results if r.accepted], reference)
    if optimise:
        poses = _optimise(priors, results, graph_nodes, reference, config)
    else:
        poses = chain_poses(priors, results, graph_nodes, reference)
    registered = np.zeros(len(points), bool)
    registered[graph_nodes] = True
    seconds["pose_graph"] = (time.perf_counter() - clock[0], time.process_time() - clock[1])
    return SeedRegistration(_fill_unregistered(poses, priors, registered), results, registered, optimise, seconds)


class _Prepared:
    """Each view's points voxelised and with normals at every ICP scale, made once per view
    (a view takes part in several edges)."""

    def __init__(self, points: list[np.ndarray], config: SeedRegistrationConfig) -> None:
        self.points, self.config, self.clouds = points, config, {}

    def __len__(self) -> int:
        return len(self.points)

    def count(self, view: int) -> int:
        return len(self.points[view])

    def scales(self, view: int) -> list:
        if view not in self.clouds:
            import open3d as o3d

            icp = self.config.icp
            levels = []
            for scale in icp.scales:
                cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(self.points[view], float)))
                if icp.voxel_size > 0:
                    cloud = cloud.voxel_down_sample(icp.voxel_size * scale)
                cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=icp.normal_radius * scale,
                                                                            max_nn=icp.normal_max_neighbors))
                levels.append(cloud)
            self.clouds[view] = levels
        return self.clouds[view]


def _pairwise_all(prepared: _Prepared, priors, edges: list[Edge], init, config: SeedRegistrationConfig) -> list[EdgeResult]:
    """ICP of every edge, the edges side by side on the process's threads.

    Each ICP runs on one Open3D thread, so its sum, and hence its pose, is the same on every
    run (:func:`phenoskel.registration.icp._open3d_threads`); Open3D releases the GIL, so
    edges on two threads take half the time with the same results. The views' clouds and
    normals are made first, on all threads.
    """
    from concurrent.futures import ThreadPoolExecutor

    from phenoskel.registration.icp import _open3d_threads
    from phenoskel.threads import threads_in_use

    for view in sorted({v for e in edges for v in (e.source, e.target)}):
        if prepared.count(view) >= config.min_points:
            prepared.scales(view)
    with _open3d_threads(1), ThreadPoolExecutor(max_workers=min(threads_in_use(), max(1, len(edges)))) as pool:
        return list(pool.map(lambda edge: _pairwise(prepared, priors, edge, init, config), edges))


def _pairwise(prepared: _Prepared, priors, edge: Edge, init, config: SeedRegistrationConfig) -> EdgeResult:
    """ICP of one edge, coarse to fine as :func:`phenoskel.registration.align_icp` does, on the
    views' prepared clouds (made before: :func:`_pairwise_all`), under a one-thread Open3D."""
    import open3d as o3d

    s, t = edge.source, edge.target
    start = (init or {}).get((s, t))
    if start is None:
        start = invert_pose(priors[t]) @ priors[s]
    if prepared.count(s) < config.min_points or prepared.count(t) < config.min_points:
        return EdgeResult(edge, start, 0.0, 0.0, False)
    reg = o3d.pipelines.registration
    icp = config.icp
    criteria = reg.ICPConvergenceCriteria(relative_fitness=icp.relative_fitness, relative_rmse=icp.relative_rmse,
                                          max_iteration=icp.max_iterations)
    estimation = (reg.TransformationEstimationPointToPlane() if icp.method == "point_to_plane"
                  else reg.TransformationEstimationPointToPoint())
    transformation = np.asarray(start, float)
    levels = list(zip(icp.scales, prepared.scales(s), prepared.scales(t)))
    for scale, source, target in levels:
        result = reg.registration_icp(source, target, icp.max_correspondence_distance * scale, transformation,
                                      estimation, criteria)
        transformation = np.asarray(result.transformation, float).copy()
    inliers = round(result.fitness * len(levels[-1][1].points))
    accepted = result.fitness >= config.min_fitness or inliers >= config.min_inliers
    information = None
    if accepted:
        information = np.asarray(reg.get_information_matrix_from_point_clouds(
            prepared.scales(s)[-1], prepared.scales(t)[-1], icp.max_correspondence_distance * icp.scales[-1],
            transformation))
    return EdgeResult(edge, transformation, float(result.fitness), float(result.inlier_rmse), accepted,
                      information=information, inliers=inliers)


def _component(count: int, accepted: list[EdgeResult], reference: int) -> np.ndarray:
    """Views joined to ``reference`` by accepted edges."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not accepted:
        return np.array([reference])
    rows = [r.edge.source for r in accepted]
    cols = [r.edge.target for r in accepted]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(count, count))
    _, labels = connected_components(graph, directed=False)
    return np.flatnonzero(labels == labels[reference])


def _optimise(priors, results: list[EdgeResult], nodes: np.ndarray, reference: int,
              config: SeedRegistrationConfig) -> np.ndarray:
    import open3d as o3d

    reg = o3d.pipelines.registration
    local = {int(v): k for k, v in enumerate(nodes)}
    graph = reg.PoseGraph()
    for v in nodes:
        graph.nodes.append(reg.PoseGraphNode(priors[v]))
    in_graph = []
    for r in results:
        if r.accepted and r.edge.source in local and r.edge.target in local:
            graph.edges.append(reg.PoseGraphEdge(local[r.edge.source], local[r.edge.target], r.transformation,
                                                 r.information, uncertain=r.edge.kind != "ring"))
            in_graph.append(r)
    if config.prior_weight > 0:
        information = config.prior_weight * np.diag([0.5 / config.prior_rotation_sigma ** 2] * 3
                                                     + [0.5 / config.prior_translation_sigma ** 2] * 3)
        pairs = {(r.edge.source, r.edge.target) for r in results}
        for s, t in sorted(pairs):
            if s in local and t in local:
                graph.edges.append(reg.PoseGraphEdge(local[s], local[t], invert_pose(priors[t]) @ priors[s],
                                                     information, uncertain=False))
    poses = priors.copy()
    if not in_graph:
        return poses
    option = reg.GlobalOptimizationOption(
        max_correspondence_distance=config.max_correspondence_distance,
        edge_prune_threshold=config.edge_prune_threshold,
        preference_loop_closure=config.preference_loop_closure,
        reference_node=local[reference],
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                                reg.GlobalOptimizationConvergenceCriteria(), option)
    # only uncertain edges can be pruned; the certain prior edges of the same pairs do not count
    kept = {(int(e.source_node_id), int(e.target_node_id)) for e in graph.edges if e.uncertain}
    for r in in_graph:
        r.pruned = r.edge.kind != "ring" and (local[r.edge.source], local[r.edge.target]) not in kept
    for v, node in zip(nodes, graph.nodes):
        poses[v] = np.asarray(node.pose)
    return poses


def chain_poses(priors: np.ndarray, results: list[EdgeResult], nodes: np.ndarray, reference: int) -> np.ndarray:
    """Poses from chaining the pairwise transforms from ``reference`` (no optimisation).

    A breadth-first walk over the accepted edges, ring edges before the others, so that each
    ring is walked along itself and joined to the next ring by one edge.
    """
    poses = priors.copy()
    order = {"ring": 0, "between": 1, "loop": 2, "skip": 3}
    accepted = sorted((r for r in results if r.accepted), key=lambda r: order.get(r.edge.kind, 9))
    known = {reference}
    changed = True
    while changed:
        changed = False
        for r in accepted:
            s, t = r.edge.source, r.edge.target
            if s in known and t not in known:  # T_s = T_t @ X  ->  T_t = T_s @ inv(X)
                poses[t] = poses[s] @ invert_pose(r.transformation)
            elif t in known and s not in known:
                poses[s] = poses[t] @ r.transformation
            else:
                continue
            known.add(t if s in known else s)
            changed = True
            break  # restart: ring edges keep priority over the others
    return poses


def _fill_unregistered(poses: np.ndarray, priors: np.ndarray, registered: np.ndarray) -> np.ndarray:
    """Unregistered views take their prior moved by the correction of the nearest registered view."""
    out = poses.copy()
    done = np.flatnonzero(registered)
    if len(done) == 0:
        return out
    for v in np.flatnonzero(~registered):
        n = done[np.argmin(np.abs(done - v))]
        out[v] = poses[n] @ invert_pose(priors[n]) @ priors[v]
    return out
