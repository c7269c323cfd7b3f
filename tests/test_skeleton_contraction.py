"""Axis contraction of the downsampled nodes (ours, before the graph of Sec. 5.3.2)."""

import numpy as np
import pytest

from phenoskel.skeleton.graph import contract_nodes


def _noisy(nodes, seed=0):
    return nodes + np.random.default_rng(seed).normal(0, 0.0015, nodes.shape)


def test_stopping_thin_nodes_keeps_a_bent_cane_on_its_arc():
    # 1 cm nodes on a cane bent with an 8 cm radius: every step without stopping pulls the
    # nodes toward the inside of the bend.
    angle = np.arange(0, np.pi, 0.01 / 0.08)
    arc = _noisy(np.column_stack([0.08 * np.cos(angle), 0.08 * np.sin(angle), 0 * angle]))

    def off_arc(nodes):
        return np.abs(np.linalg.norm(nodes[:, :2], axis=1) - 0.08)

    stopped = contract_nodes(arc, radius=0.025, iterations=20, min_spread=0.003)
    free = contract_nodes(arc, radius=0.025, iterations=20)
    assert off_arc(stopped).max() < 0.005
    assert np.median(off_arc(free)) > 0.01


def test_stopping_thin_nodes_keeps_two_crossing_canes_apart():
    t = np.arange(-0.15, 0.15, 0.01)
    angle = np.radians(25)
    a = np.column_stack([t, 0 * t, 0 * t])
    b = np.column_stack([t * np.cos(angle), t * np.sin(angle), 0 * t + 0.006])
    nodes = _noisy(np.concatenate([a, b]))
    normal_b = np.array([-np.sin(angle), np.cos(angle), 0.0])

    def off_axis(out):
        return np.r_[np.abs(out[: len(t), 1]), np.abs(out[len(t):] @ normal_b)]

    stopped = off_axis(contract_nodes(nodes, radius=0.025, iterations=20, min_spread=0.003))
    free = off_axis(contract_nodes(nodes, radius=0.025, iterations=20))
    assert np.mean(stopped > 0.005) < 0.3
    assert np.mean(free > 0.005) > 0.6


def test_thick_tube_still_collapses_onto_its_axis():
    # A 2 cm cordon seen all around: its nodes' spread stays above min_spread until they
    # reach the axis.
    angle = np.linspace(0, 2 * np.pi, 13)[:-1]
    ring = 0.02 * np.column_stack([0 * angle, np.cos(angle), np.sin(angle)])
    tube = _noisy(np.concatenate([ring + [x, 0, 0] for x in np.arange(0, 0.3, 0.01)]))
    out = contract_nodes(tube, radius=0.025, iterations=20, min_spread=0.003)
    middle = (out[:, 0] > 0.05) & (out[:, 0] < 0.25)
    assert np.median(np.linalg.norm(out[middle, 1:], axis=1)) < 0.006


def test_zero_iterations_and_single_node_return_the_input():
    nodes = np.array([[0.0, 0.0, 0.0]])
    assert contract_nodes(nodes, radius=0.025, iterations=5, min_spread=0.003) is nodes
    many = _noisy(np.zeros((5, 3)))
    assert contract_nodes(many, radius=0.025, iterations=0) is many


def test_config_stopping_is_an_improvement_and_validated():
    from phenoskel.skeleton import SkeletonConfig

    assert SkeletonConfig().contraction_min_spread == 0.003
    assert SkeletonConfig.thesis().contraction_min_spread == 0.0
    assert SkeletonConfig.thesis().contraction_iterations == 10
    with pytest.raises(ValueError, match="contraction_min_spread"):
        SkeletonConfig(contraction_min_spread=-0.001)
