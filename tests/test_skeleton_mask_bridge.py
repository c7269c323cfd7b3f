"""Mask-guided bridging (phenoskel.skeleton.bridge.bridge_along_masks) on constructed gaps."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, look_at, project_points
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.bridge import MaskView, bridge_along_masks
from phenoskel.skeleton.lines import Lines
from phenoskel.synth.cane_sampling import sample_cane_surfaces

CAMERA = PinholeCamera.from_fov(width=320, height=240, hfov_deg=60)
# One cane: 30 cm, then a 12 cm gap with a 20 deg turn (too long for direction-based bridging), then 30 cm.
A = np.array([[0.0, 0, 1.0], [0.3, 0, 1.0]])
GAP_END = A[-1] + 0.12 * np.array([np.cos(np.radians(20)), 0, np.sin(np.radians(20))])
B = np.array([GAP_END, GAP_END + 0.3 * np.array([np.cos(np.radians(20)), 0, np.sin(np.radians(20))])])
POSES = [look_at([x, -1.2, 1.1], [0.35, 0.0, 1.05]) for x in (0.1, 0.35, 0.6)]


def _mask(pose, polylines, width_px=3):
    mask = np.zeros((CAMERA.height, CAMERA.width), bool)
    for line in polylines:
        t = np.linspace(0, 1, 400)[:, None]
        samples = np.concatenate([a + t * (b - a) for a, b in zip(line[:-1], line[1:])])
        uv, _ = project_points(CAMERA, pose, samples)
        for du in range(-(width_px // 2), width_px // 2 + 1):
            for dv in range(-(width_px // 2), width_px // 2 + 1):
                u = np.clip(np.rint(uv[:, 0]).astype(int) + du, 0, CAMERA.width - 1)
                v = np.clip(np.rint(uv[:, 1]).astype(int) + dv, 0, CAMERA.height - 1)
                mask[v, u] = True
    return mask


def _cloud():
    lines = [A, B]
    return sample_cane_surfaces(lines, [np.full(2, 0.004)] * 2, n_points=5000, rng=0, gap_fraction=0.0)[0]


def _views(mask_lines, depth=None):
    return [MaskView(CAMERA, pose, _mask(pose, mask_lines), None if depth is None else depth(pose)) for pose in POSES]


def test_a_gap_the_masks_show_as_cane_is_bridged():
    points = _cloud()
    assert skeletonize(points).n_clusters == 2  # 12 cm: beyond direction-based bridging
    whole = [np.array([A[0], A[1], B[0], B[1]])]
    skeleton = skeletonize(points, mask_views=_views(whole))
    assert skeleton.n_clusters == 1
    assert "bridge_along_masks" in skeleton.stage_seconds


def test_a_gap_over_background_is_not_bridged():
    assert skeletonize(_cloud(), mask_views=_views([A, B])).n_clusters == 2


def test_thesis_mode_and_no_views_leave_the_gap():
    whole = [np.array([A[0], A[1], B[0], B[1]])]
    assert skeletonize(_cloud(), SkeletonConfig.thesis(), mask_views=_views(whole)).n_clusters == 2
    assert skeletonize(_cloud(), mask_views=[]).n_clusters == 2


def test_views_that_cannot_see_the_gap_are_not_asked():
    ends = np.array([A[0], A[1], B[0], B[1]])
    lines = Lines(ends, np.array([[0, 1], [2, 3]]), np.full(2, 0.004), np.array([0, 1]))
    options = dict(max_gap=0.15, max_angle_deg=60, min_support=0.8, min_views=2)
    whole = [ends]
    # A board 20 cm in front of the cane hides the gap in every view, and the masks show no
    # cane there: no evidence either way, no bridge.
    board = np.full((CAMERA.height, CAMERA.width), np.nan)
    board_views = []
    for pose in POSES:
        depth = board.copy()
        uv, _ = project_points(CAMERA, pose, np.linspace(A[1], B[0], 50))
        u0, u1 = int(uv[:, 0].min()) - 3, int(uv[:, 0].max()) + 4
        v0, v1 = int(uv[:, 1].min()) - 3, int(uv[:, 1].max()) + 4
        depth[v0:v1, u0:u1] = 0.8
        mask = _mask(pose, [A, B])
        board_views.append(MaskView(CAMERA, pose, mask, depth))
    assert bridge_along_masks(lines, board_views, **options).segments.shape == (2, 2)
    # Hidden in one view, shown as cane in the other two: bridged.
    shown = [MaskView(CAMERA, p, _mask(p, whole)) for p in POSES[1:]]
    assert bridge_along_masks(lines, board_views[:1] + shown, **options).segments.tolist()[-1] == [1, 2]
    # Only one view agrees: not enough.
    assert bridge_along_masks(lines, shown[:1], **options).segments.shape == (2, 2)
    # An end-to-end pair beyond the angle limit is no candidate, whatever the masks say.
    assert bridge_along_masks(lines, shown, **{**options, "max_angle_deg": 10}).segments.shape == (2, 2)


def test_mask_bridge_settings_are_checked():
    with pytest.raises(ValueError, match="mask_bridge_min_support"):
        SkeletonConfig(mask_bridge_min_support=0)
    with pytest.raises(ValueError, match="mask_bridge_max_gap"):
        SkeletonConfig(mask_bridge_max_gap=0)
    assert SkeletonConfig().scaled(0.1).mask_bridge_max_gap == pytest.approx(0.015)
