"""Procedural seedlings: sizes, a connected true graph, determinism, bad arguments."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from phenoskel.synth.seedlings import generate_seedling


@pytest.mark.parametrize("kind", ["tomato", "maize"])
def test_seedling_has_a_connected_true_graph_near_its_points(kind):
    plant = generate_seedling(3, kind=kind)
    nodes, edges = plant.truth_graph()
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(nodes),) * 2)
    assert connected_components(graph, directed=False)[0] == 1  # leaves branch off shared nodes
    assert 0.001 <= plant.stem_radius <= 0.003
    # ``height`` sets the plant's size; maize leaves droop and spread sideways.
    assert 0.4 * plant.height < np.ptp(plant.points, axis=0).max() < 2.2 * plant.height
    assert plant.total_length() > plant.height
    # Every point lies on a stem, petiole or blade: within a leaf's half width of the graph.
    from scipy.spatial import cKDTree

    dense = np.concatenate([np.linspace(nodes[a], nodes[b], 20) for a, b in edges])
    distance, _ = cKDTree(dense).query(plant.points)
    assert distance.max() < 0.05 * plant.height + 0.004


def test_seedling_is_deterministic_and_takes_sizes():
    a, b = generate_seedling(5, kind="maize"), generate_seedling(5, kind="maize")
    assert np.array_equal(a.points, b.points)
    small = generate_seedling(0, kind="tomato", height=0.03, spacing=0.0003)
    assert small.height == 0.03 and small.spacing == 0.0003


def test_seedling_bad_arguments():
    with pytest.raises(ValueError, match="kind"):
        generate_seedling(0, kind="wheat")
    with pytest.raises(ValueError, match="height"):
        generate_seedling(0, height=-1.0)
