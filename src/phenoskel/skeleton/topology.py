"""Get topology (thesis Sec. 5.3.2, Fig. 5.7b).

Only junction and leaf nodes are kept; each run of mid-nodes between them becomes one
topological edge, a single stretch of cane.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra


def get_topology(edges: np.ndarray, n_nodes: int) -> list[np.ndarray]:
    """Topological edges of an undirected graph, as ordered node paths.

    Parameters
    ----------
    edges : (E, 2) int
        The smooth graph after barb removal (tree edges plus closing edges).
    n_nodes : int
        Number of nodes; nodes without edges are ignored.

    Returns
    -------
    list of (P_i,) int arrays
        Each path runs from a junction or leaf, through mid-nodes, to a junction or leaf.

    Notes
    -----
    The thesis directs the graph and, at a loop point with two incoming edges, reverses the
    shorter loop half so the collapsed edge runs from one junction to the other (Fig. 5.7b).
    Working on the undirected graph gives the same paths directly: a loop point has degree
    two, so it is a mid-node of the path between the junctions. A cycle with no junction at
    all (a ring) is anchored at one of its nodes and returned as a closed path.

    Examples
    --------
    A Y: three arms meeting at node 0.

    >>> paths = get_topology(np.array([[0, 1], [1, 2], [0, 3], [3, 4], [0, 5]]), 6)
    >>> sorted(len(p) for p in paths)
    [2, 3, 3]
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    degree = np.bincount(edges.ravel(), minlength=n_nodes)
    is_topo = (degree > 0) & (degree != 2)
    is_topo[_ring_anchors(edges, degree, is_topo, n_nodes)] = True
    is_mid = degree == 2
    is_mid &= ~is_topo

    direct = edges[is_topo[edges[:, 0]] & is_topo[edges[:, 1]]]
    paths = [pair for pair in direct]
    paths.extend(_chains_through_mid_nodes(edges, is_topo, is_mid, n_nodes))
    return paths


def _ring_anchors(edges, degree, is_topo, n_nodes) -> np.ndarray:
    """One node per connected component that has no junction or leaf."""
    graph = _graph(edges, n_nodes)
    labels = connected_components(graph, directed=False)[1]
    used = degree > 0
    has_topo = np.zeros(labels.max() + 1, dtype=bool)
    has_topo[labels[is_topo]] = True
    ring_nodes = np.flatnonzero(used & ~has_topo[labels])
    return ring_nodes[np.unique(labels[ring_nodes], return_index=True)[1]]


def _chains_through_mid_nodes(edges, is_topo, is_mid, n_nodes) -> list[np.ndarray]:
    inner = edges[is_mid[edges[:, 0]] & is_mid[edges[:, 1]]]
    labels = connected_components(_graph(inner, n_nodes), directed=False)[1]

    # Attachments: (topo node, mid node) edges; every chain has exactly two.
    attach = edges[is_topo[edges[:, 0]] ^ is_topo[edges[:, 1]]]
    flip = is_mid[attach[:, 0]]
    attach[flip] = attach[flip][:, ::-1]
    attach = attach[np.argsort(labels[attach[:, 1]], kind="stable")]
    if len(attach) == 0:
        return []
    starts, ends = attach[0::2], attach[1::2]

    # Order the mid nodes of each chain by hops from its start.
    hops = dijkstra(
        _graph(inner, n_nodes), directed=False, indices=starts[:, 1], unweighted=True, min_only=True
    )
    mids = np.flatnonzero(is_mid)
    mids = mids[np.lexsort((hops[mids], labels[mids]))]
    chain_of = labels[mids]
    bounds = np.flatnonzero(np.r_[True, chain_of[1:] != chain_of[:-1], True])
    by_chain = {chain_of[lo]: mids[lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:])}
    return [
        np.concatenate([[start[0]], by_chain[labels[start[1]]], [end[0]]])
        for start, end in zip(starts, ends)
    ]


def _graph(edges, n_nodes):
    ones = np.ones(len(edges))
    return coo_matrix((ones, (edges[:, 0], edges[:, 1])), shape=(n_nodes, n_nodes)).tocsr()
