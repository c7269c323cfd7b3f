"""Baselines return the same Skeleton type and find a simple cane."""

import numpy as np
import pytest

from phenoskel.skeleton.baselines import LaplacianConfig, adtree_skeleton, laplacian_skeleton
from phenoskel.synth.cane_sampling import sample_cane_surfaces
from phenoskel.skeleton import Skeleton
from phenoskel.skeleton.metrics import score_skeleton

LINE = [np.array([[0, 0, 0.0], [0, 0.0, 0.4]])]
RADII = [np.full(2, 0.006)]


@pytest.fixture(scope="module")
def cane():
    return sample_cane_surfaces(LINE, RADII, n_points=2000, noise=0.001, gap_fraction=0, rng=0)[0]


def test_adtree_single_tree_with_allometric_radii(cane):
    sk = adtree_skeleton(cane)
    assert isinstance(sk, Skeleton) and sk.n_clusters == 1
    assert score_skeleton(sk, LINE, RADII).f1[0.02] > 0.9
    # Radius shrinks away from the root (the lowest point).
    low, high = sk.edge_radius[np.argmin(sk.nodes[sk.edges[:, 0], 2])], sk.edge_radius[np.argmax(sk.nodes[sk.edges[:, 0], 2])]
    assert low > high


def test_laplacian_contraction_two_nearest_neighbours_fixed_radius(cane):
    sk = laplacian_skeleton(cane, LaplacianConfig(iterations=2))
    assert isinstance(sk, Skeleton)
    assert np.all(sk.edge_radius == LaplacianConfig().radius)
    degree = np.bincount(sk.edges.ravel(), minlength=len(sk.nodes))
    assert degree.min() >= 1
    assert score_skeleton(sk, LINE, RADII).f1[0.02] > 0.8


@pytest.mark.parametrize("fn", [adtree_skeleton, laplacian_skeleton])
def test_baselines_reject_bad_input(fn):
    with pytest.raises(ValueError):
        fn(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        fn(np.full((10, 3), np.nan))
