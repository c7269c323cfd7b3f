"""The Skeleton result and its exports: PLY (vertex + edge), segments CSV, SWC, three views."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phenoskel.atomic import atomic_path, save_figure, write_text


@dataclass
class Skeleton:
    """A skeletal graph with radii. Lengths in metres.

    Attributes
    ----------
    nodes : (M, 3) float
        Node positions x, y, z.
    radius : (M,) float
        Node radius: the mean radius of the edges meeting there.
    edges : (E, 2) int
        Node index pairs; each edge is one line segment of the skeleton.
    edge_radius : (E,) float
    edge_cluster : (E,) int
        Connected-cluster id of each edge, 0 .. n_clusters - 1.
    stage_seconds : dict
        Wall time per pipeline stage (empty for skeletons read from disk).
    """

    nodes: np.ndarray
    radius: np.ndarray
    edges: np.ndarray
    edge_radius: np.ndarray
    edge_cluster: np.ndarray
    stage_seconds: dict[str, float] = field(default_factory=dict)

    def scaled(self, factor: float) -> "Skeleton":
        """The same skeleton with every coordinate and radius times ``factor`` (a change of units)."""
        return Skeleton(self.nodes * factor, self.radius * factor, self.edges, self.edge_radius * factor,
                        self.edge_cluster, dict(self.stage_seconds))

    @property
    def edge_length(self) -> np.ndarray:
        """(E,) length of every edge."""
        return np.linalg.norm(self.nodes[self.edges[:, 1]] - self.nodes[self.edges[:, 0]], axis=1)

    @property
    def n_clusters(self) -> int:
        return int(len(np.unique(self.edge_cluster)))

    @property
    def total_length(self) -> float:
        return float(self.edge_length.sum())

    @property
    def n_junctions(self) -> int:
        return int((np.bincount(self.edges.ravel(), minlength=len(self.nodes)) >= 3).sum())

    def summary(self) -> dict[str, float]:
        return {
            "segments": len(self.edges),
            "clusters": self.n_clusters,
            "junctions": self.n_junctions,
            "total_length_m": round(self.total_length, 4),
        }


def skeleton_from_segments(
    endpoints: np.ndarray, segments: np.ndarray, segment_radius: np.ndarray, stage_seconds=None
) -> Skeleton:
    """Build a Skeleton from line segments: drops unused endpoints, labels clusters."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    used, inverse = np.unique(segments.ravel(), return_inverse=True)
    edges = inverse.reshape(-1, 2)
    nodes = np.asarray(endpoints, dtype=float)[used].reshape(-1, 3)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(nodes),) * 2)
    labels = connected_components(graph, directed=False)[1]
    edge_radius = np.asarray(segment_radius, dtype=float)
    degree = np.bincount(edges.ravel(), minlength=len(nodes))
    radius_sum = np.bincount(edges.ravel(), np.repeat(edge_radius, 2), minlength=len(nodes))
    node_radius = radius_sum / np.maximum(degree, 1)
    cluster = np.unique(labels[edges[:, 0]], return_inverse=True)[1] if len(edges) else np.zeros(0, np.int64)
    return Skeleton(nodes, node_radius, edges, edge_radius, cluster.ravel(), dict(stage_seconds or {}))


def write_skeleton(skeleton: Skeleton, out_dir: str | Path, *, png: bool = True, units: str = "m") -> dict[str, Path]:
    """Write ``skeleton.ply``, ``segments.csv``, ``skeleton.swc`` (and ``skeleton.png``).

    ``units`` names the units of the skeleton's coordinates; the PLY (a ``comment units``
    line) and the SWC header record it.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "ply": write_ply(skeleton, out_dir / "skeleton.ply", units=units),
        "csv": write_segments_csv(skeleton, out_dir / "segments.csv"),
        "swc": write_swc(skeleton, out_dir / "skeleton.swc", units=units),
    }
    if png:
        paths["png"] = save_three_views(skeleton, out_dir / "skeleton.png")
    return paths


def write_ply(skeleton: Skeleton, path: str | Path, *, units: str = "m") -> Path:
    """Binary PLY with ``vertex`` (x, y, z, radius) and ``edge`` (vertex1, vertex2) elements.

    The header carries ``comment units <units>``.
    """
    from plyfile import PlyData, PlyElement

    vertex = np.empty(len(skeleton.nodes), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("radius", "f8")])
    for i, name in enumerate("xyz"):
        vertex[name] = skeleton.nodes[:, i]
    vertex["radius"] = skeleton.radius
    edge = np.empty(len(skeleton.edges), dtype=[("vertex1", "i4"), ("vertex2", "i4")])
    edge["vertex1"], edge["vertex2"] = skeleton.edges[:, 0], skeleton.edges[:, 1]
    data = PlyData([PlyElement.describe(vertex, "vertex"), PlyElement.describe(edge, "edge")],
                   comments=[f"units {units}"])
    with atomic_path(path) as tmp:
        data.write(str(tmp))
    return Path(path)


def read_ply(path: str | Path) -> Skeleton:
    """Read a skeleton written by :func:`write_ply` (edge radius = mean of its node radii)."""
    from plyfile import PlyData

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"skeleton file not found: {path}")
    data = PlyData.read(str(path))
    names = [e.name for e in data.elements]
    if "vertex" not in names or "edge" not in names:
        raise ValueError(f"{path}: a skeleton PLY needs 'vertex' and 'edge' elements, found {names}")
    v, e = data["vertex"], data["edge"]
    nodes = np.column_stack([v["x"], v["y"], v["z"]]).astype(float)
    edges = np.column_stack([e["vertex1"], e["vertex2"]]).astype(np.int64)
    radius = np.asarray(v["radius"], dtype=float)
    skeleton = skeleton_from_segments(nodes, edges, radius[edges].mean(axis=1) if len(edges) else [])
    # Keep the stored node order and radii (skeleton_from_segments drops isolated nodes only).
    if len(skeleton.nodes) == len(nodes):
        skeleton.radius = radius
    return skeleton


def write_segments_csv(skeleton: Skeleton, path: str | Path) -> Path:
    """One row per edge: start_x..z, end_x..z, radius, length, cluster (the skeleton's units)."""
    start, end = skeleton.nodes[skeleton.edges[:, 0]], skeleton.nodes[skeleton.edges[:, 1]]
    table = np.column_stack([start, end, skeleton.edge_radius, skeleton.edge_length, skeleton.edge_cluster])
    header = "start_x,start_y,start_z,end_x,end_y,end_z,radius,length,cluster"
    fmt = ["%.6f"] * 8 + ["%d"]
    with atomic_path(path) as tmp:
        np.savetxt(tmp, table, fmt=fmt, delimiter=",", header=header, comments="")
    return Path(path)


def write_swc(skeleton: Skeleton, path: str | Path, *, units: str = "m") -> Path:
    """SWC (id type x y z radius parent), one tree per cluster rooted at its lowest node.

    SWC holds trees only: edges that close cycles are listed as ``# cycle_edge i j`` comment
    lines (SWC ids) so no connection is lost.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    n = len(skeleton.nodes)
    edges = skeleton.edges
    graph = coo_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(n, n)).tocsr()
    parent = np.full(n, -2, dtype=np.int64)
    order: list[int] = []
    for root in _lowest_node_per_component(skeleton):
        nodes, pred = breadth_first_order(graph, int(root), directed=False)
        parent[nodes] = pred[nodes]
        parent[root] = -1
        order.extend(nodes.tolist())
    swc_id = np.zeros(n, dtype=np.int64)
    swc_id[order] = np.arange(1, len(order) + 1)
    tree_pairs = {(int(min(c, p)), int(max(c, p))) for c, p in enumerate(parent) if p >= 0}
    lines = [f"# SWC written by phenoskel: id type x y z radius parent (units: {units})"]
    for a, b in edges.tolist():
        if (min(a, b), max(a, b)) not in tree_pairs:
            lines.append(f"# cycle_edge {swc_id[a]} {swc_id[b]}")
    for node in order:
        x, y, z = skeleton.nodes[node]
        parent_id = swc_id[parent[node]] if parent[node] >= 0 else -1
        lines.append(f"{swc_id[node]} 0 {x:.6f} {y:.6f} {z:.6f} {skeleton.radius[node]:.6f} {parent_id}")
    text = "\n".join(lines) + "\n"
    return write_text(path, text)


def save_three_views(skeleton: Skeleton, path: str | Path, *, points: np.ndarray | None = None) -> Path:
    """PNG with top (x-y), front (x-z) and side (y-z) views, line width following the radius."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    colors = plt.cm.tab20(skeleton.edge_cluster % 20) if len(skeleton.edges) else None
    for ax, (i, j), title in zip(axes, [(0, 1), (0, 2), (1, 2)], ["top (x-y)", "front (x-z)", "side (y-z)"]):
        if points is not None and len(points):
            ax.scatter(points[:, i], points[:, j], s=0.2, c="0.75", linewidths=0)
        segments = skeleton.nodes[skeleton.edges][:, :, [i, j]]
        width = 0.5 + 400.0 * skeleton.edge_radius
        ax.add_collection(LineCollection(segments, colors=colors, linewidths=width))
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.autoscale()
    fig.suptitle(f"{len(skeleton.edges)} segments, {skeleton.n_clusters} clusters, {skeleton.total_length:.2f} m")
    fig.tight_layout()
    return save_figure(fig, path, dpi=120, format="png")


def _lowest_node_per_component(skeleton: Skeleton) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(skeleton.nodes)
    graph = coo_matrix((np.ones(len(skeleton.edges)), tuple(skeleton.edges.T)), shape=(n, n))
    labels = connected_components(graph, directed=False)[1]
    order = np.lexsort((skeleton.nodes[:, 2], labels))
    first = np.r_[True, labels[order][1:] != labels[order][:-1]]
    return order[first]
