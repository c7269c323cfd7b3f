"""Tests of phenoskel.vine.truth: the pipeline's ground-truth checks."""

from __future__ import annotations

import numpy as np
import pytest

from phenoskel.geometry import look_at, make_pose, rotation_from_axis_angle
from phenoskel.vine.truth import cloud_to_truth, pose_errors, scan_alignment


def test_pose_errors_separate_a_common_offset_from_relative_error():
    truth = np.stack([look_at([x, -1.0, 1.5], [x, 0.0, 1.5]) for x in (0.0, 0.5, 1.0)])
    offset = make_pose(np.eye(3), [0.01, 0.0, 0.0])
    shifted = offset @ truth  # the whole scan moved by 1 cm: invisible to registration
    errors = pose_errors(shifted, truth)
    assert errors["translation_mm"] == pytest.approx(10.0)
    assert errors["translation_mm_aligned"] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(scan_alignment(shifted, truth), np.linalg.inv(offset), atol=1e-12)
    wobbly = shifted.copy()
    wobbly[1] = make_pose(rotation_from_axis_angle([0, 0, 0.01]), [0, 0, 0]) @ wobbly[1]
    assert pose_errors(wobbly, truth)["rotation_deg_aligned"] > 0.1
    with pytest.raises(ValueError, match="same size"):
        pose_errors(truth[:2], truth)


def test_cloud_to_truth_measures_surface_distance_and_coverage():
    line = [np.array([[0.0, 0, 0], [1.0, 0, 0]])]
    radius = [np.array([0.005, 0.005])]
    x = np.linspace(0, 0.5, 200)
    on_surface = np.c_[x, np.full_like(x, 0.005), np.zeros_like(x)]  # covers half the cane
    checks = cloud_to_truth(on_surface, line, radius)
    assert checks["points"] == 200
    assert checks["surface_median_mm"] == pytest.approx(0.0, abs=0.1)  # centreline sampled every 2 mm
    assert checks["within_tolerance"] == 1.0
    assert checks["centreline_coverage"] == pytest.approx(0.5, abs=0.02)
    far = cloud_to_truth(on_surface + [0, 0.02, 0], line, radius)
    assert far["surface_median_mm"] == pytest.approx(20.0, abs=0.1) and far["within_tolerance"] == 0.0
    empty = cloud_to_truth(np.empty((0, 3)), line, radius)
    assert empty["points"] == 0 and empty["centreline_coverage"] == 0.0 and np.isnan(empty["surface_median_mm"])
