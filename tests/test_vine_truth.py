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


def _depth_buffer(camera, pose, cane, radius, board=None):
    """True depth of a camera looking at a cane (its front surface) and an optional board
    (x range, at world y = -0.4, i.e. 40 cm in front of the cane for these cameras)."""
    from phenoskel.geometry import project_points

    depth = np.full((camera.height, camera.width), np.nan, np.float32)
    t = np.linspace(0, 1, 4000)[:, None]
    samples = cane[0] + t * (cane[1] - cane[0])
    uv, z = project_points(camera, pose, samples)
    cols, rows = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    ok = camera.in_image(uv)
    depth[rows[ok], cols[ok]] = z[ok] - radius
    if board is not None:
        corners = np.array([[board[0], -0.4, 0.9], [board[1], -0.4, 1.1]])
        uv, zb = project_points(camera, pose, corners)
        u0, u1 = np.sort(np.rint(uv[:, 0]).astype(int))
        v0, v1 = np.sort(np.rint(uv[:, 1]).astype(int))
        depth[max(v0, 0):v1 + 1, max(u0, 0):u1 + 1] = zb.mean()
    return depth


def test_visibility_ceiling_on_a_constructed_occlusion():
    from phenoskel.geometry import PinholeCamera
    from phenoskel.skeleton import skeleton_from_segments
    from phenoskel.skeleton.metrics import sample_polylines
    from phenoskel.vine.truth import centreline_visibility, labelled_in_view, stage_coverage, visible_scores

    camera = PinholeCamera.from_fov(width=400, height=200, hfov_deg=60)
    cane = np.array([[-0.3, 0.0, 1.0], [0.3, 0.0, 1.0]])
    radius = 0.004
    samples, sample_radius = sample_polylines([cane], [np.full(2, radius)])
    front = look_at([0.0, -1.0, 1.0], [0.0, 0.0, 1.0])
    aside = look_at([0.6, -1.0, 1.0], [0.3, 0.0, 1.0])
    board = (-0.06, 0.06)  # 40 cm before the cane, 60 cm from the front camera: hides its middle 20 cm
    depth_front = _depth_buffer(camera, front, cane, radius, board)
    seen = centreline_visibility(samples, sample_radius, [camera], front[None], [depth_front])
    hidden = np.abs(samples[:, 0]) < 0.1
    assert seen.shape == (1, len(samples))
    assert seen[0].mean() == pytest.approx(2 / 3, abs=0.02)
    assert not seen[0][np.abs(samples[:, 0]) < 0.09].any() and seen[0][np.abs(samples[:, 0]) > 0.11].all()
    # A second view from the side looks behind the board: more of the cane is visible.
    depth_aside = _depth_buffer(camera, aside, cane, radius, board)
    both = centreline_visibility(samples, sample_radius, [camera] * 2, np.stack([front, aside]), [depth_front, depth_aside])
    assert both.any(axis=0).mean() > seen[0].mean() + 0.05
    # Beyond max_depth a view sees nothing; a missing depth buffer sees nothing either.
    assert not centreline_visibility(samples, sample_radius, [camera], front[None], [depth_front], max_depth=0.5).any()
    with pytest.raises(ValueError, match="cameras"):
        centreline_visibility(samples, sample_radius, [camera], np.stack([front, aside]), [depth_front])

    visible = seen[0]
    # Segmentation: a mask covering only the left half of the image labels the left visible part.
    mask = np.zeros((camera.height, camera.width), bool)
    mask[:, : camera.width // 2] = True
    labelled = labelled_in_view(samples, seen, [camera], front[None], [mask])
    assert labelled[visible].mean() == pytest.approx(0.5, abs=0.03) and not labelled[~visible].any()
    # Stage coverage counts the visible part only: points on the hidden middle do not count.
    on_hidden = samples[hidden]
    on_left = samples[(samples[:, 0] < -0.1)]
    shares = stage_coverage(samples, sample_radius, visible, {"hidden only": on_hidden, "left": on_left, "none": np.empty((0, 3))})
    # (only the visible samples within radius + 5 mm of the board's edges)
    assert shares["hidden only"] == pytest.approx(2 * 0.009 / 0.4, abs=0.01)
    assert shares["left"] == pytest.approx(0.5, abs=0.03) and shares["none"] == 0.0
    # A skeleton of the visible parts has full recall against the visible centreline, less
    # against all of it; a bridge across the hidden middle is not a false positive.
    ends = np.array([[-0.3, 0, 1.0], [-0.095, 0, 1.0], [0.095, 0, 1.0], [0.3, 0, 1.0]])
    parts = skeleton_from_segments(ends, [[0, 1], [2, 3]], [radius] * 2)
    scores = visible_scores(parts, samples, visible)
    assert scores["recall@1cm_visible"] == pytest.approx(1.0)
    assert scores["precision@1cm_visible"] == pytest.approx(1.0)
    bridged = skeleton_from_segments(ends, [[0, 1], [1, 2], [2, 3]], [radius] * 3)
    assert visible_scores(bridged, samples, visible)["f1@5mm_visible"] == pytest.approx(1.0)
    empty = skeleton_from_segments(np.empty((0, 3)), np.empty((0, 2), int), np.empty(0))
    assert visible_scores(empty, samples, visible)["f1@1cm_visible"] == 0.0
