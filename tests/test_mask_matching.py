"""Matching along the cane mask: a gap in SGBM's disparity on a constructed cane is filled at the
right depth; ambiguous, flat and out-of-range cases stay empty; bad inputs."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, StereoRig
from phenoskel.mask_matching import MaskMatchConfig, match_along_mask

RIG = StereoRig(PinholeCamera.from_fov(width=120, height=80, hfov_deg=60.0), baseline=0.1)
H, W = 80, 120


def cane_pair(disparity, *, centre=lambda y: 60.0 + 0.15 * (y - 40), sigma=0.8, rng=0):
    """A 2 px cane (Gaussian profile along x, bark-like brightness along it) on a dark, noisy
    background; the right image holds it ``disparity`` px to the left. Returns left, right and
    the left cane mask."""
    generator = np.random.default_rng(rng)
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    bark = 150 + 60 * np.sin(ys / 3.0) + 20 * np.cos(ys / 1.3)  # texture along the cane
    def draw(shift):
        profile = np.exp(-0.5 * ((xs - centre(ys) + shift) / sigma) ** 2)
        return np.clip(8 + bark * profile + generator.normal(0, 1.5, (H, W)), 0, 255).astype(np.uint8)
    left, right = draw(0.0), draw(disparity)
    mask = np.abs(xs - centre(ys)) <= 1.0
    return left, right, mask


def test_a_gap_along_the_cane_mask_is_filled_at_the_right_depth():
    true_disparity = 14.3
    left, right, mask = cane_pair(true_disparity)
    sgbm = np.where(mask, np.float32(true_disparity), np.float32(0.0))
    valid = mask.copy()
    gap = np.zeros_like(mask)
    gap[20:45] = True
    valid[gap] = False
    sgbm[gap] = 0.0
    disparity, found = match_along_mask(left, right, sgbm, valid, mask, min_disparity=4, max_disparity=60)
    filled = gap & mask
    assert found[filled].mean() > 0.9
    assert np.median(np.abs(disparity[filled & found] - true_disparity)) < 0.2
    depth = RIG.disparity_to_depth(disparity[filled & found])
    assert np.median(np.abs(depth - RIG.disparity_to_depth(true_disparity))) < 0.02 * RIG.disparity_to_depth(true_disparity)
    # SGBM's valid pixels and everything off the mask are left as they were
    np.testing.assert_array_equal(disparity[valid], sgbm[valid])
    assert not found[~mask].any()


def test_two_alike_canes_on_a_row_are_ambiguous_and_left_out():
    left_a, right_a, _ = cane_pair(10.0, centre=lambda y: 50.0 + 0 * y)
    left_b, right_b, mask_b = cane_pair(10.0, centre=lambda y: 75.0 + 0 * y)
    left, right = np.maximum(left_a, left_b), np.maximum(right_a, right_b)
    # canes without texture along them, twice on each row: the right cane's window matches both
    # (disparity 10 and 35)
    left[:], right[:] = left[40], right[40]
    none = np.zeros((H, W), bool)
    _, found = match_along_mask(left, right, np.zeros((H, W), np.float32), none, mask_b, min_disparity=0, max_disparity=48)
    assert not found.any()


def test_a_cane_along_the_rows_or_out_of_range_finds_no_match():
    ys, xs = np.mgrid[0:H, 0:W]
    left = np.where(np.abs(ys - 40) <= 1, 200, 8).astype(np.uint8)  # parallel to the epipolar lines
    _, found = match_along_mask(left, left.copy(), np.zeros((H, W), np.float32), np.zeros((H, W), bool),
                                np.abs(ys - 40) <= 1, min_disparity=0, max_disparity=30)
    assert not found[:, 10:-10].any()
    left, right, mask = cane_pair(40.0)
    _, found = match_along_mask(left, right, np.zeros((H, W), np.float32), np.zeros((H, W), bool), mask,
                                min_disparity=2, max_disparity=30)
    assert found.mean() < 0.01


def test_nothing_to_match_returns_copies_unchanged():
    left, right, mask = cane_pair(12.0)
    disparity = np.where(mask, np.float32(12.0), np.float32(0.0))
    out, found = match_along_mask(left, right, disparity, mask.copy(), mask, min_disparity=0, max_disparity=30)
    np.testing.assert_array_equal(out, disparity)
    np.testing.assert_array_equal(found, mask)
    out, found = match_along_mask(left, right, disparity, mask.copy(), np.zeros_like(mask), min_disparity=0, max_disparity=30)
    assert out is not disparity and (found == mask).all()


def test_bad_inputs_are_refused_by_name():
    left, right, mask = cane_pair(12.0)
    zeros, none = np.zeros((H, W), np.float32), np.zeros((H, W), bool)
    with pytest.raises(ValueError, match="must all be"):
        match_along_mask(left, right[:, :-1], zeros, none, mask, min_disparity=0, max_disparity=30)
    with pytest.raises(ValueError, match="bool"):
        match_along_mask(left, right, zeros, none, mask.astype(np.uint8), min_disparity=0, max_disparity=30)
    with pytest.raises(ValueError, match="min_disparity"):
        match_along_mask(left, right, zeros, none, mask, min_disparity=20, max_disparity=10)
    with pytest.raises(ValueError, match="uint8"):
        match_along_mask(left.astype(float), right, zeros, none, mask, min_disparity=0, max_disparity=30)
    with pytest.raises(ValueError, match="window"):
        MaskMatchConfig(window=4)
    with pytest.raises(ValueError, match="min_correlation"):
        MaskMatchConfig(min_correlation=1.5)


def test_a_lone_match_off_any_cane_run_is_dropped():
    left, right, mask = cane_pair(14.3)
    blob_left = (slice(9, 12), slice(19, 21))
    left[blob_left] = np.array([[180, 120], [90, 200], [150, 60]], np.uint8)
    right[9:12, 19 - 14:21 - 14] = left[blob_left]  # the same speck, 14 px to the left
    mask[blob_left] = True
    none = np.zeros((H, W), bool)
    kept = {}
    for min_region in (0, 10):
        _, found = match_along_mask(left, right, np.zeros((H, W), np.float32), none, mask, min_disparity=4, max_disparity=60,
                                    config=MaskMatchConfig(min_region=min_region))
        kept[min_region] = found
    assert kept[0][blob_left].sum() >= 4 and not kept[10][blob_left].any()
    assert kept[10][20:60].sum() > 0.9 * kept[0][20:60].sum()  # the cane itself is one long region
    with pytest.raises(ValueError, match="min_region"):
        MaskMatchConfig(min_region=-1)


def _view_of(camera, pose, points):
    """A MaskView whose mask and depth show ``points`` (each as one pixel)."""
    from phenoskel.geometry import project_points
    from phenoskel.skeleton.bridge import MaskView

    uv, z = project_points(camera, pose, points)
    mask = np.zeros((camera.height, camera.width), bool)
    depth = np.full(mask.shape, np.nan, np.float32)
    rows, cols = np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)
    mask[rows, cols], depth[rows, cols] = True, z
    return MaskView(camera, pose, mask, depth)


def test_a_point_is_kept_when_another_view_measures_it_and_dropped_when_none_does():
    from phenoskel.geometry import make_pose
    from phenoskel.mask_matching import confirmed_in_views

    camera = RIG.camera
    poses = [make_pose(np.eye(3), [x, 0.0, 0.0]) for x in (0.0, 0.2)]
    cane = np.array([[0.05, 0.02, 1.0]])
    views = [_view_of(camera, pose, cane) for pose in poses]
    # the right point, and a wrong match 30 cm farther along the first view's ray
    wrong = cane * 1.3
    points = np.vstack([cane, wrong])
    kept = confirmed_in_views(points, np.array([0, 0]), views, window=1)
    assert kept.tolist() == [True, False]
    # a view never confirms its own points; a depth off by more than the tolerance is no confirmation
    assert not confirmed_in_views(cane, np.array([0]), views[1:], window=1).any()
    assert not confirmed_in_views(cane + [0, 0, 0.05], np.array([0]), views, window=1, depth_tolerance=0.03).any()
    assert confirmed_in_views(cane, np.array([0]), views, min_views=2).tolist() == [False]
    with pytest.raises(ValueError, match="view indices"):
        confirmed_in_views(points, np.array([0]), views)
    with pytest.raises(ValueError, match="min_views"):
        confirmed_in_views(points, np.array([0, 0]), views, min_views=0)
