"""Cane surface sampling used by the skeleton tests and benchmark."""

import numpy as np
import pytest

from phenoskel.synth.cane_sampling import sample_cane_surfaces

LINE = [np.array([[0.0, 0, 0], [1.0, 0, 0]])]


def test_points_lie_on_the_tube_with_noise():
    points, cane = sample_cane_surfaces(LINE, [np.full(2, 0.005)], n_points=5000, noise=0.0, gap_fraction=0, rng=0)
    assert points.shape == (5000, 3) and (cane == 0).all()
    np.testing.assert_allclose(np.hypot(points[:, 1], points[:, 2]), 0.005, atol=1e-9)
    noisy, _ = sample_cane_surfaces(LINE, [np.full(2, 0.005)], n_points=5000, noise=0.002, gap_fraction=0, rng=0)
    assert 0.0015 < np.std(np.hypot(noisy[:, 1], noisy[:, 2]) - 0.005) < 0.0025


def test_one_sided_view_keeps_the_facing_half():
    points, _ = sample_cane_surfaces(LINE, [np.full(2, 0.005)], n_points=2000, noise=0.0, view_direction=[0, 1.0, 0], rng=0)
    assert (points[:, 1] <= 1e-12).all()  # the camera looks along +y, so it sees y < 0


def test_gaps_leave_about_the_asked_fraction_unseen():
    line = [np.column_stack([np.linspace(0, 2, 201), np.zeros(201), np.zeros(201)])]
    points, _ = sample_cane_surfaces(line, [np.full(201, 0.005)], n_points=20000, noise=0.0, gap_fraction=0.1, rng=1)
    occupied = np.unique(np.floor(points[:, 0] / 0.01)).size / 200
    assert 0.8 < occupied < 0.97


def test_bad_input():
    with pytest.raises(ValueError, match="radius arrays"):
        sample_cane_surfaces(LINE, [], n_points=10)
    with pytest.raises(ValueError, match="cane 0"):
        sample_cane_surfaces([np.zeros((1, 3))], [np.zeros(1)], n_points=10)
    with pytest.raises(ValueError, match="n_points"):
        sample_cane_surfaces(LINE, [np.full(2, 0.005)], n_points=0)
