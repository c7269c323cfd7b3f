"""Locally connected graph and MST path (thesis Sec. 5.3.2, first part, Figs. 5.3-5.4).

Graphs are ``scipy.sparse`` matrices over the downsampled nodes with Euclidean edge lengths;
networkx was measured 30-45x slower on graphs of this size.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

# csgraph treats stored zeros as missing edges; coincident nodes still need their edge.
_MIN_EDGE = 1e-9


def downsample(points: np.ndarray, *, voxel_size: float) -> np.ndarray:
    """Centroids of the points in each occupied voxel of side ``voxel_size`` (metres).

    Voxel keys are packed into one integer, which makes ``np.unique`` several times faster
    than the row-wise ``np.unique(axis=0)`` of ``phenoskel.pointcloud.voxel_indices``.

    Examples
    --------
    >>> downsample(np.array([[0.0, 0, 0], [0.001, 0, 0], [0.1, 0, 0]]), voxel_size=0.01).shape
    (2, 3)
    """
    keys = np.floor(points / voxel_size).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    packed = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(packed, return_inverse=True, return_counts=True)
    sums = np.column_stack([np.bincount(inverse, points[:, k], len(counts)) for k in range(3)])
    return sums / counts[:, None]


def contract_nodes(nodes: np.ndarray, *, radius: float, iterations: int, min_spread: float = 0.0) -> np.ndarray:
    """Pull every node onto the local cane axis, ``iterations`` times.

    Not in the thesis, which leaves the downsampling open. Points of a thick cane or cordon
    lie on a tube surface; an MST over the surface wanders around it and its many nearby
    leaves close into spurious loops. Each step moves a node toward the mean of its
    neighbours within ``radius``, but only across the local principal direction, so tubes
    collapse onto their axes while canes keep their length and do not break into clumps.
    Lines are still fitted to the original points.

    ``min_spread`` > 0 (metres) stops a node for good once the RMS distance of its
    neighbours across the principal direction is below it: the node is on a thin cane's
    axis, and further steps would only pull it toward a cane 1-3 cm away (the two merge
    into one line between them) or toward the inside of a bend. Thick canes, the cordon
    and the trunk keep contracting; only moving nodes are averaged, so late steps are cheap.

    Examples
    --------
    >>> ring = np.array([[0.0, np.cos(a), np.sin(a)] for a in np.linspace(0, 6, 12)]) * 0.01
    >>> tube = np.concatenate([ring + [x, 0, 0] for x in np.arange(0, 0.1, 0.01)])
    >>> contracted = contract_nodes(tube, radius=0.025, iterations=10)
    >>> bool(np.abs(contracted[:, 1:]).max() < np.abs(tube[:, 1:]).max())
    True
    """
    if iterations == 0 or len(nodes) < 2:
        return nodes
    centre = nodes.mean(axis=0)
    nodes = nodes - centre
    upper = [(a, b) for a in range(3) for b in range(a, 3)]
    axis = np.ones((len(nodes), 3)) / np.sqrt(3.0)
    moving = np.arange(len(nodes))
    for _ in range(iterations):
        average = _neighbour_average(nodes, moving, radius)
        mean = average @ nodes
        moments = average @ np.column_stack([nodes[:, a] * nodes[:, b] for a, b in upper])
        covariance = np.empty((len(moving), 3, 3))
        for k, (a, b) in enumerate(upper):
            covariance[:, a, b] = covariance[:, b, a] = moments[:, k] - mean[:, a] * mean[:, b]
        direction = _principal_direction(covariance, axis[moving])
        axis[moving] = direction
        step = mean - nodes[moving]
        step -= np.einsum("ij,ij->i", step, direction)[:, None] * direction
        if min_spread > 0:
            across = np.trace(covariance, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", direction, covariance, direction)
            still = across > min_spread**2
            moving, step = moving[still], step[still]
            if len(moving) == 0:
                break
        nodes[moving] += step
    return nodes + centre


def _principal_direction(covariance: np.ndarray, start: np.ndarray, steps: int = 6) -> np.ndarray:
    """Leading eigenvector of each 3x3 matrix by power iteration from ``start``.

    Warm-started from the previous contraction step, a few products match ``eigh`` where
    the direction is defined and cost a tenth of it.
    """
    axis = start
    for _ in range(steps):
        axis = np.einsum("nij,nj->ni", covariance, axis)
        axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
    return axis


def _neighbour_average(nodes: np.ndarray, rows: np.ndarray, radius: float) -> csr_matrix:
    """(len(rows), M) row-stochastic matrix averaging each node of ``rows`` with all nodes
    within ``radius`` (itself included)."""
    # Every pair within radius, each node with itself included (distance 0).
    pairs = cKDTree(nodes[rows]).sparse_distance_matrix(cKDTree(nodes), radius, output_type="ndarray")
    row, col = pairs["i"], pairs["j"]
    count = np.bincount(row, minlength=len(rows))
    # Grouped by row (column order within a row is free), CSR built directly: the COO
    # route sorts the indices of every row, which cost a fifth of the contraction.
    order = np.argsort(row)
    indptr = np.r_[0, np.cumsum(count)]
    return csr_matrix((1.0 / count[row[order]], col[order], indptr), shape=(len(rows), len(nodes)))


def locally_connected_graph(nodes: np.ndarray, *, radius_search: float) -> csr_matrix:
    """Connect every pair of nodes closer than ``radius_search`` (r_s) with a k-d tree.

    Returns a symmetric (M, M) CSR matrix of Euclidean edge lengths.
    """
    pairs = cKDTree(nodes).query_pairs(radius_search, output_type="ndarray")
    return _symmetric_graph(nodes, pairs)


def clusters(graph: csr_matrix) -> np.ndarray:
    """Connected-cluster label of every node, (M,) int."""
    return connected_components(graph, directed=False)[1]


def mst_path(graph: csr_matrix) -> csr_matrix:
    """Kruskal minimum spanning forest (one tree per cluster), symmetric CSR."""
    tree = minimum_spanning_tree(graph).tocoo()
    return _symmetric_from_coo(tree.row, tree.col, tree.data, graph.shape[0])


def edge_list(graph: csr_matrix) -> np.ndarray:
    """Undirected edges (E, 2) of a symmetric graph, each once with i < j."""
    coo = graph.tocoo()
    keep = coo.row < coo.col
    return np.column_stack([coo.row[keep], coo.col[keep]])


def graph_from_edges(nodes: np.ndarray, edges: np.ndarray) -> csr_matrix:
    """Symmetric CSR graph over ``nodes`` with Euclidean lengths on ``edges`` (E, 2)."""
    return _symmetric_graph(nodes, np.asarray(edges, dtype=np.int64).reshape(-1, 2))


def _symmetric_graph(nodes: np.ndarray, pairs: np.ndarray) -> csr_matrix:
    lengths = np.linalg.norm(nodes[pairs[:, 0]] - nodes[pairs[:, 1]], axis=1)
    return _symmetric_from_coo(pairs[:, 0], pairs[:, 1], lengths, len(nodes))


def _symmetric_from_coo(rows, cols, lengths, size: int) -> csr_matrix:
    lengths = np.maximum(lengths, _MIN_EDGE)
    matrix = coo_matrix(
        (np.concatenate([lengths, lengths]), (np.concatenate([rows, cols]), np.concatenate([cols, rows]))),
        shape=(size, size),
    )
    return matrix.tocsr()


class RootedForest:
    """A spanning forest rooted at one end of each tree's longest path.

    Attributes
    ----------
    parent : (M,) int, -1 at roots
    weight : (M,) float, length of the edge to the parent (0 at roots)
    depth : (M,) float, path length from the root
    hops : (M,) int, number of edges from the root
    """

    def __init__(self, parent: np.ndarray, weight: np.ndarray, depth: np.ndarray, hops: np.ndarray):
        self.parent, self.weight, self.depth, self.hops = parent, weight, depth, hops

    def levels(self) -> list[np.ndarray]:
        """Non-root nodes grouped by hop depth, shallowest first."""
        order = np.argsort(self.hops, kind="stable")
        counts = np.bincount(self.hops, minlength=int(self.hops.max(initial=0)) + 1)
        groups = np.split(order, np.cumsum(counts)[:-1])
        return groups[1:]


def root_forest(tree: csr_matrix) -> RootedForest:
    """Root every tree of a spanning forest at one end of its longest path.

    Rooting at a path end (a real cane tip, not the tip of a barb) makes the downstream
    lengths used by barb removal independent of node order. Two single-source searches from
    a virtual node joined to one node per tree find that end (exact on trees).
    """
    labels = clusters(tree)
    first = np.unique(labels, return_index=True)[1]
    distance = _from_virtual_root(tree, first)[0]
    far = _argmax_per_label(distance, labels)
    depth, parent = _from_virtual_root(tree, far)
    hops = _from_virtual_root(tree, far, unweighted=True)[0].astype(np.int64)
    parent = np.where(np.isin(np.arange(tree.shape[0]), far), -1, parent)
    weight = np.where(parent >= 0, depth - depth[np.maximum(parent, 0)], 0.0)
    return RootedForest(parent, weight, depth, hops)


def _from_virtual_root(tree: csr_matrix, roots: np.ndarray, unweighted: bool = False):
    from scipy.sparse import bmat
    from scipy.sparse.csgraph import dijkstra

    size = tree.shape[0]
    link = coo_matrix((np.full(len(roots), _MIN_EDGE), (np.zeros(len(roots), int), roots)), shape=(1, size))
    augmented = bmat([[None, link], [link.T, tree]], format="csr")
    distance, predecessor = dijkstra(augmented, indices=0, unweighted=unweighted, return_predecessors=True)
    # Drop the virtual node (index 0): roots then have predecessor -1.
    return distance[1:], predecessor[1:] - 1


def _argmax_per_label(values: np.ndarray, labels: np.ndarray) -> np.ndarray:
    order = np.lexsort((values, labels))
    last = np.r_[labels[order][1:] != labels[order][:-1], True]
    return order[last]
