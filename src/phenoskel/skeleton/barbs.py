"""Detect loop points and remove barbs (thesis Sec. 5.3.2, Figs. 5.6-5.7a)."""

from __future__ import annotations

import numpy as np

from phenoskel.skeleton.graph import RootedForest


def detect_loop_points(closing_edges: np.ndarray, n_nodes: int) -> np.ndarray:
    """Mask (M,) of loop points: nodes where a closed cycle meets itself.

    Directing the closed graph from the root, the head of each re-added edge receives two
    incoming edges; which end is the head depends on the direction chosen, so both ends of
    every closing edge are loop points here. Both loop halves are then protected.
    """
    mask = np.zeros(n_nodes, dtype=bool)
    mask[np.asarray(closing_edges, dtype=np.int64).ravel()] = True
    return mask


def remove_barbs(
    forest: RootedForest, loop_points: np.ndarray, *, barb_length: float, max_passes: int = 5
) -> np.ndarray:
    """Mask (M,) of nodes kept after removing barbs shorter than ``barb_length`` (delta_b).

    A barb is a side branch: the subtree below a child of a branching node whose downstream
    edge length (its edges plus the edge up to the branching node) is below ``barb_length``.
    Edges ending at loop points count ``barb_length`` extra, so loop halves are never eroded.
    Removing barbs can expose new ones (a barb carrying twigs), so passes repeat until none
    is left. Cane tips are kept: only side branches are removed, never the end of a path.
    """
    weight = forest.weight + np.where(loop_points, barb_length, 0.0)
    levels = forest.levels()
    kept = np.ones(len(forest.parent), dtype=bool)
    for _ in range(max_passes):
        barb_roots = _barb_roots(forest.parent, weight * kept, kept, levels, barb_length)
        if not barb_roots.any():
            break
        kept &= ~_descendants(forest.parent, barb_roots, levels)
    return kept


def _barb_roots(parent, weight, kept, levels, barb_length) -> np.ndarray:
    downstream = np.zeros(len(parent))
    for level in reversed(levels):
        np.add.at(downstream, parent[level], downstream[level] + weight[level])
    children = np.bincount(parent[kept & (parent >= 0)], minlength=len(parent))
    has_parent = parent >= 0
    branching_parent = np.zeros(len(parent), dtype=bool)
    branching_parent[has_parent] = children[parent[has_parent]] >= 2
    return kept & branching_parent & (downstream + weight < barb_length)


def _descendants(parent, roots, levels) -> np.ndarray:
    marked = roots.copy()
    for level in levels:
        marked[level] |= marked[parent[level]]
    return marked
