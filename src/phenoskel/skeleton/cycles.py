"""Close MST cycles (thesis Sec. 5.3.2, Fig. 5.5).

Where canes drape over each other the locally connected graph has loops; the MST breaks each
loop, leaving two leaves one locally connected step apart. Re-adding that step heals the cane.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from phenoskel.skeleton.graph import RootedForest, edge_list


def close_mst_cycles(
    graph: csr_matrix,
    tree: csr_matrix,
    forest: RootedForest,
    *,
    min_graph_distance: float,
    nodes: np.ndarray | None = None,
    max_angle_deg: float = 45.0,
) -> np.ndarray:
    """Locally connected edges to re-add between MST leaves, (C, 2) int.

    An edge of ``graph`` qualifies when both ends are leaves of ``tree`` and their distance
    along the tree (before closure) is at least ``min_graph_distance`` (delta_l, metres), so
    that neighbouring barbs do not close into tiny loops. Each leaf closes at most one loop,
    shortest edge first.

    With ``nodes`` given (an addition to the thesis), a leaf may also close onto a non-leaf
    node, as long as the closing edge continues the leaf's own direction within
    ``max_angle_deg``. The MST breaks a loop at its longest edge, and where two canes merge
    the far side of that edge is often a mid-node of the other cane, not a leaf.

    Examples
    --------
    A ring with a 2 cm break: its tips are 2 cm apart but 60 cm apart along the chain.

    >>> from phenoskel.skeleton.graph import (
    ...     locally_connected_graph, mst_path, root_forest)
    >>> t = np.linspace(0, 2 * np.pi - 0.2, 80)
    >>> nodes = np.column_stack([0.1 * np.cos(t), 0.1 * np.sin(t), 0 * t])
    >>> g = locally_connected_graph(nodes, radius_search=0.025)
    >>> tree = mst_path(g)
    >>> close_mst_cycles(g, tree, root_forest(tree), min_graph_distance=0.1).shape
    (1, 2)
    """
    degree = np.diff(tree.indptr)
    candidates = edge_list(graph)
    if nodes is None:
        leaf_pairs = candidates[(degree[candidates[:, 0]] == 1) & (degree[candidates[:, 1]] == 1)]
    else:
        leaf_pairs = _continuing_edges(candidates, degree, forest, nodes, max_angle_deg)
    if len(leaf_pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    apart = _tree_distance(forest, leaf_pairs[:, 0], leaf_pairs[:, 1]) >= min_graph_distance
    leaf_pairs = leaf_pairs[apart]
    if len(leaf_pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    lengths = np.asarray(graph[leaf_pairs[:, 0], leaf_pairs[:, 1]]).ravel()
    return _each_leaf_once(leaf_pairs[np.argsort(lengths, kind="stable")])


def _tree_distance(forest: RootedForest, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Path length between node pairs of the same tree, via binary-lifting LCA."""
    ancestors = [np.where(forest.parent >= 0, forest.parent, np.arange(len(forest.parent)))]
    while (1 << len(ancestors)) <= forest.hops.max(initial=0):
        ancestors.append(ancestors[-1][ancestors[-1]])
    deep, shallow = a.copy(), b.copy()
    swap = forest.hops[deep] < forest.hops[shallow]
    deep[swap], shallow[swap] = b[swap], a[swap]
    lift = forest.hops[deep] - forest.hops[shallow]
    for level, up in enumerate(ancestors):
        step = (lift >> level) & 1 == 1
        deep[step] = up[deep[step]]
    for up in reversed(ancestors):
        differ = up[deep] != up[shallow]
        deep[differ], shallow[differ] = up[deep[differ]], up[shallow[differ]]
    lca = np.where(deep == shallow, deep, ancestors[0][deep])
    return forest.depth[a] + forest.depth[b] - 2.0 * forest.depth[lca]


def _continuing_edges(candidates, degree, forest, nodes, max_angle_deg) -> np.ndarray:
    """(leaf, other) edges pointing on from the leaf, away from its MST neighbour."""
    both = np.concatenate([candidates, candidates[:, ::-1]])
    both = both[degree[both[:, 0]] == 1]
    leaf, other = both[:, 0], both[:, 1]
    # A leaf's MST neighbour is its parent, or its only child when it is the root.
    neighbour = forest.parent.copy()
    is_child = forest.parent >= 0
    roots = np.flatnonzero(~is_child & (degree == 1))
    child_of = np.full(len(nodes), -1)
    child_of[forest.parent[is_child]] = np.flatnonzero(is_child)
    neighbour[roots] = child_of[roots]
    outward = nodes[leaf] - nodes[neighbour[leaf]]
    step = nodes[other] - nodes[leaf]
    cos = np.einsum("ij,ij->i", outward, step) / np.maximum(
        np.linalg.norm(outward, axis=1) * np.linalg.norm(step, axis=1), 1e-12
    )
    keep = (cos >= np.cos(np.radians(max_angle_deg))) & (other != neighbour[leaf])
    return both[keep]


def _each_leaf_once(pairs: np.ndarray) -> np.ndarray:
    """Keep pairs in order, skipping any pair whose leaf already closed a loop."""
    used: set[int] = set()
    keep = []
    for index, (i, j) in enumerate(pairs.tolist()):
        if i not in used and j not in used:
            used.update((i, j))
            keep.append(index)
    return pairs[keep].reshape(-1, 2)
