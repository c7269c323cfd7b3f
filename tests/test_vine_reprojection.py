"""Tests of phenoskel.vine.reprojection: reprojection IoU and the Fig. 5.9 overlay (Sec. 5.4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, look_at, make_pose
from phenoskel.vine.reprojection import (
    FALSE_COLOR,
    MATCH_COLOR,
    MISSED_COLOR,
    ReprojectionConfig,
    mask_iou,
    overlay_image,
    render_segments,
    reprojection_iou,
)
from phenoskel.datasets.io import write_png

CAMERA = PinholeCamera.from_fov(width=160, height=120, hfov_deg=45)
POSE = look_at([0.0, -0.6, 0.0], [0.0, 0.0, 0.0])


def _canes():
    """Polyline centrelines with radii (metres): three canes crossing the view."""
    t = np.linspace(0, 1, 12)[:, None]
    return [
        (np.c_[-0.2 + 0.4 * t[:, 0], 0.02 * t[:, 0], 0.05 + 0.03 * np.sin(4 * t[:, 0])], 0.006),
        (np.c_[-0.05 + 0.1 * t[:, 0], -0.02 * t[:, 0], -0.15 + 0.3 * t[:, 0]], 0.005),
        (np.c_[0.1 + 0.05 * t[:, 0], 0.05 * t[:, 0], -0.15 + 0.2 * t[:, 0]], 0.004),
    ]


def _segments(canes, offset=(0.0, 0.0, 0.0)):
    start = np.concatenate([c[:-1] for c, _ in canes]) + offset
    end = np.concatenate([c[1:] for c, _ in canes]) + offset
    radius = np.concatenate([np.full(len(c) - 1, r) for c, r in canes])
    return start, end, radius


def _true_cane_mask(canes):
    """Pixels whose ray passes within a cane's radius of its centreline (exact, per pixel)."""
    rays = CAMERA.pixel_rays().reshape(-1, 3) @ POSE[:3, :3].T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    origin = POSE[:3, 3]
    hit = np.zeros(len(rays), dtype=bool)
    for start, end, radius in zip(*_segments(canes)):
        hit |= _ray_segment_distance(origin, rays, start, end) <= radius
    return hit.reshape(CAMERA.height, CAMERA.width)


def _ray_segment_distance(origin, rays, a, b):
    # Sample the segment densely; exact enough at 0.1 mm steps for a test oracle.
    s = np.linspace(0, 1, 64)[:, None]
    points = a + s * (b - a)
    rel = points - origin
    along = rel @ rays.T
    dist2 = (rel**2).sum(axis=1)[:, None] - np.clip(along, 0, None) ** 2
    return np.sqrt(np.clip(dist2, 0, None)).min(axis=0)


@pytest.fixture(scope="module")
def labels():
    canes = _canes()
    class_map = _true_cane_mask(canes).astype(np.uint8)
    class_map[:, :10][class_map[:, :10] == 0] = 3  # a post strip on the left: ignored by the IoU
    return canes, class_map


def test_true_centrelines_reproject_with_high_iou(labels):
    canes, class_map = labels
    result = reprojection_iou(*_segments(canes), CAMERA, POSE, class_map)
    assert result.iou > 0.85
    assert result.union >= result.intersection > 500
    assert result.model_mask.shape == class_map.shape


def test_iou_drops_when_skeleton_is_shifted(labels):
    canes, class_map = labels
    exact = reprojection_iou(*_segments(canes), CAMERA, POSE, class_map).iou
    shifted = reprojection_iou(*_segments(canes, offset=(0.02, 0.0, 0.02)), CAMERA, POSE, class_map).iou
    assert shifted < 0.5 * exact


def test_camera_search_absorbs_shifts_up_to_5mm(labels):
    canes, class_map = labels
    segments = _segments(canes, offset=(0.004, 0.0, 0.0))
    fixed = reprojection_iou(*segments, CAMERA, POSE, class_map, config=ReprojectionConfig(max_shift=0.0))
    searched = reprojection_iou(*segments, CAMERA, POSE, class_map)
    assert searched.iou > fixed.iou + 0.2
    assert abs(np.abs(searched.shift).max() - 0.004) <= 0.0011


def test_mask_iou_ignores_other_classes():
    class_map = np.array([[0, 1, 1, 2, 3, 4, 5]])
    model = np.array([[False, True, False, True, True, True, True]])
    assert mask_iou(model, class_map) == (0.5, 1, 2)
    assert np.isnan(mask_iou(np.zeros((1, 2), bool), np.array([[0, 2]]))[0])
    with pytest.raises(ValueError, match="differ in shape"):
        mask_iou(np.zeros((2, 2), bool), np.zeros((2, 3)))


def test_render_segments_edge_cases():
    empty = render_segments(np.empty((0, 3)), np.empty((0, 3)), np.empty(0), CAMERA, POSE)
    assert empty.shape == (120, 160) and not empty.any()
    behind = render_segments(np.array([[0, -1.0, 0]]), np.array([[0.1, -1.0, 0]]), np.array([0.01]), CAMERA, POSE)
    assert not behind.any()
    # a segment crossing the camera plane is clipped, not drawn through infinity
    crossing = render_segments(np.array([[0, -1.0, 0]]), np.array([[0, 0.5, 0]]), np.array([0.005]), CAMERA, POSE)
    assert crossing[59:61, 79:81].all() and crossing.sum() < crossing.size // 2
    with pytest.raises(ValueError, match="radius must be"):
        render_segments(np.zeros((2, 3)), np.ones((2, 3)), np.ones(3), CAMERA, POSE)
    with pytest.raises(ValueError, match="NaN"):
        render_segments(np.full((1, 3), np.nan), np.ones((1, 3)), np.ones(1), CAMERA, POSE)


def test_render_radius_scales_with_depth():
    near = render_segments(np.array([[-0.05, 0, 0.5]]), np.array([[0.05, 0, 0.5]]), np.array([0.005]), CAMERA, np.eye(4))
    far = render_segments(np.array([[-0.05, 0, 1.0]]), np.array([[0.05, 0, 1.0]]), np.array([0.005]), CAMERA, np.eye(4))
    assert near.sum() == pytest.approx(4 * far.sum(), rel=0.35)


def test_reprojection_rejects_wrong_size_class_map(labels):
    canes, _ = labels
    with pytest.raises(ValueError, match="class map"):
        reprojection_iou(*_segments(canes), CAMERA, POSE, np.zeros((10, 10)))


def test_overlay_colours_follow_fig_5_9(tmp_path):
    class_map = np.array([[1, 1, 0, 3]])
    model = np.array([[True, False, True, True]])
    rgb = overlay_image(model, class_map)
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 0]) == MATCH_COLOR
    assert tuple(rgb[0, 1]) == MISSED_COLOR
    assert tuple(rgb[0, 2]) == FALSE_COLOR
    assert tuple(rgb[0, 3]) not in (MATCH_COLOR, MISSED_COLOR, FALSE_COLOR)
    path = tmp_path / "overlay.png"
    write_png(path, rgb)
    import cv2

    back = cv2.imread(str(path))[..., ::-1]
    np.testing.assert_array_equal(back, rgb)
    assert [p.name for p in tmp_path.iterdir()] == ["overlay.png"]


def test_shift_moves_camera_in_its_own_frame():
    start, end, radius = np.array([[-0.1, 0, 1.0]]), np.array([[0.1, 0, 1.0]]), np.array([0.004])
    moved = render_segments(start, end, radius, CAMERA, make_pose(np.eye(3), [0, 0.05, 0]))
    rows = np.nonzero(moved.any(axis=1))[0]
    assert rows.mean() < 59.5 - 5  # camera moved down (+y), the cane appears higher
