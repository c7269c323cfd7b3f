"""Known-answer tests of skeletonize (thesis Sec. 5.3.2) on small synthetic canes."""

import numpy as np
import pytest

from phenoskel.synth.cane_sampling import sample_cane_surfaces
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.topology import get_topology


def _cloud(lines, radius, n_points, **kwargs):
    radii = [np.full(len(line), radius) for line in lines]
    kwargs.setdefault("gap_fraction", 0.0)
    return sample_cane_surfaces([np.asarray(l, float) for l in lines], radii, n_points=n_points, rng=0, **kwargs)[0]


def _degrees(skeleton):
    return np.bincount(skeleton.edges.ravel(), minlength=len(skeleton.nodes))


def test_straight_noisy_cylinder_is_one_cane_with_its_radius():
    points = _cloud([[[0, 0, 1.0], [0.6, 0, 1.0]]], 0.008, 4000, noise=0.0015)
    skeleton = skeletonize(points)
    degree = _degrees(skeleton)
    assert skeleton.n_clusters == 1
    assert (degree >= 3).sum() == 0 and (degree == 1).sum() == 2  # one topological segment
    assert abs(skeleton.total_length - 0.6) < 0.03
    assert abs(np.median(skeleton.edge_radius) - 0.008) < 0.0008  # within 10 %
    assert np.abs(skeleton.nodes[:, 1:] - [0, 1.0]).max() < 0.004


def test_one_sided_view_cylinder_fit_finds_the_axis_and_thesis_fit_does_not():
    # A cordon-thick cane (15 mm) seen from one side only.
    points = _cloud([[[0, 0, 1.0], [0.6, 0, 1.0]]], 0.015, 4000, noise=0.001, view_direction=[0, 1.0, 0])
    offset = {}
    for name, config in [("cylinder", SkeletonConfig()), ("thesis", SkeletonConfig.thesis())]:
        nodes = skeletonize(points, config).nodes
        offset[name] = np.median(np.hypot(nodes[:, 1], nodes[:, 2] - 1.0))
    assert offset["cylinder"] < 0.002
    assert offset["thesis"] > 0.006  # pulled toward the seen side (~0.64 r)


def test_y_has_one_junction():
    stem = [[0, 0, 0.0], [0, 0, 0.3]]
    left = [[0, 0, 0.3], [-0.2, 0, 0.55]]
    right = [[0, 0, 0.3], [0.2, 0, 0.55]]
    skeleton = skeletonize(_cloud([stem, left, right], 0.005, 5000))
    degree = _degrees(skeleton)
    junctions = skeleton.nodes[degree >= 3]
    assert len(junctions) == 1
    assert np.linalg.norm(junctions[0] - [0, 0, 0.3]) < 0.03
    assert (degree == 1).sum() == 3


def test_torus_cycle_is_kept():
    angle = np.linspace(0, 2 * np.pi, 200)
    ring = np.column_stack([0.15 * np.cos(angle), 0.15 * np.sin(angle), np.ones_like(angle)])
    skeleton = skeletonize(_cloud([ring], 0.005, 4000), SkeletonConfig.thesis())
    degree = _degrees(skeleton)
    assert skeleton.n_clusters == 1
    assert len(skeleton.edges) == len(skeleton.nodes)  # one cycle: E = V
    assert (degree == 2).all()


def test_two_canes_touching_twice_keep_their_loop():
    x = np.linspace(-0.3, 0.3, 121)
    low = np.column_stack([x, np.zeros_like(x), np.full_like(x, 1.0)])
    # Bows away 8 cm between two contacts 40 cm apart.
    high = np.column_stack([x, np.zeros_like(x), 1.011 + 0.08 * np.clip(1 - (x / 0.2) ** 2, 0, None)])
    skeleton = skeletonize(_cloud([low, high], 0.005, 6000))
    assert skeleton.n_clusters == 1
    cycles = len(skeleton.edges) - len(skeleton.nodes) + 1
    assert cycles >= 1


def test_two_parallel_canes_4cm_apart_are_two_clusters():
    a = [[0, 0, 1.0], [0.5, 0, 1.0]]
    b = [[0, 0.04, 1.0], [0.5, 0.04, 1.0]]
    skeleton = skeletonize(_cloud([a, b], 0.005, 4000))
    assert skeleton.n_clusters == 2
    assert skeleton.n_junctions == 0


def test_gap_is_bridged_only_when_enabled():
    a = [[0, 0, 1.0], [0.3, 0, 1.0]]
    b = [[0.36, 0, 1.0], [0.66, 0, 1.0]]  # 6 cm gap, in line
    points = _cloud([a, b], 0.005, 4000)
    assert skeletonize(points, SkeletonConfig.thesis()).n_clusters == 2
    assert skeletonize(points).n_clusters == 1


def test_side_by_side_ends_are_not_bridged():
    a = [[0, 0, 1.0], [0.3, 0, 1.0]]
    b = [[0.3, 0.06, 1.0], [0.0, 0.06, 1.0]]  # ends 6 cm apart but side by side, not in line
    assert skeletonize(_cloud([a, b], 0.005, 4000)).n_clusters == 2


def test_stage_times_are_recorded():
    skeleton = skeletonize(_cloud([[[0, 0, 0.0], [0.3, 0, 0]]], 0.005, 1000))
    assert {"downsample", "mst", "close_mst_cycles", "get_topology", "radius_estimation"} <= set(skeleton.stage_seconds)
    assert all(v >= 0 for v in skeleton.stage_seconds.values())


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((0, 3)), "at least 2"),
        (np.zeros((1, 3)), "at least 2"),
        (np.array([[0.0, 0, 0], [np.nan, 0, 0], [1, 1, 1]]), "NaN"),
        (np.zeros((10, 2)), "shape"),
    ],
)
def test_bad_input_raises_clear_error(points, message):
    with pytest.raises(ValueError, match=message):
        skeletonize(points)


def test_isolated_points_give_a_clear_error():
    with pytest.raises(ValueError, match="no skeleton found"):
        skeletonize(np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]))


def test_config_rejects_bad_values_and_unknown_keys():
    with pytest.raises(ValueError, match="radius_search"):
        SkeletonConfig(radius_search=0)
    with pytest.raises(ValueError, match="line_objective"):
        SkeletonConfig(line_objective="plane")
    with pytest.raises(ValueError, match="unknown skeleton config keys: nope"):
        SkeletonConfig.from_dict({"nope": 1})
    assert SkeletonConfig.thesis().prior_weight == 1.0


def test_topology_of_a_ring_and_a_loop_at_a_junction():
    ring = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    paths = get_topology(ring, 4)
    assert len(paths) == 1 and paths[0][0] == paths[0][-1] and len(paths[0]) == 5
    # Stem 0-1, loop 1-2-3-1: the loop becomes one path from the junction back to it.
    lasso = np.array([[0, 1], [1, 2], [2, 3], [3, 1]])
    lengths = sorted(len(p) for p in get_topology(lasso, 4))
    assert lengths == [2, 4]
