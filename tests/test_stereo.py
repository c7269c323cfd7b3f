"""SGBM stereo: depth of a rendered textured plane, points with labels, the depth check, bad inputs."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, StereoRig
from phenoskel.render.raycast import render_stereo
from phenoskel.render.scene import Appearance, Scene
from phenoskel.render.shapes import rectangle_mesh
from phenoskel.stereo import SGBMConfig, check_stereo_depth, compute_disparity, disparity_to_points

RIG = StereoRig(PinholeCamera.from_fov(width=320, height=240, hfov_deg=60.0), baseline=0.1)
SMALL = StereoRig(PinholeCamera.from_fov(width=8, height=6, hfov_deg=60.0), baseline=0.1)


def textured_plane_pair(depth=1.0):
    bark = Appearance(albedo=(0.45, 0.35, 0.25), texture="bark", texture_scale=0.01, texture_strength=0.8)
    plane = rectangle_mesh([0.0, 0.0, depth], [4.0, 0, 0], [0, 4.0, 0], class_id=3, instance_id=1, appearance=bark)
    return render_stereo(Scene([plane]), RIG, np.eye(4), rng=np.random.default_rng(0))


def test_stereo_on_a_rendered_textured_plane_recovers_depth_within_one_percent():
    pair = textured_plane_pair(1.0)
    config = SGBMConfig.for_depth_range(RIG, near=0.6, far=2.0)
    disparity, valid = compute_disparity(pair.left.rgb, pair.right.rgb, config)
    report = check_stereo_depth(disparity, valid, pair.left.depth, RIG)
    assert report["pixels"] == 320 * 240
    assert report["median_rel_error"] < 0.01
    assert report["valid_fraction"] > 0.6  # the left border (no match in the right image) is invalid
    assert disparity.dtype == np.float32 and (disparity[~valid] == 0).all()
    # Lucas-Kanade refinement removes SGBM's pull towards whole-pixel disparities on this plane.
    refined, _ = compute_disparity(pair.left.rgb, pair.right.rgb, SGBMConfig(**(config.__dict__ | {"subpixel_iterations": 2})))
    assert check_stereo_depth(refined, valid, pair.left.depth, RIG)["median_rel_error"] < 0.5 * report["median_rel_error"]


def test_refine_disparity_bad_inputs_and_invalid_pixels():
    from phenoskel.stereo import refine_disparity

    pair = textured_plane_pair(1.0)
    disparity = np.full((240, 320), 20.0, np.float32)
    valid = np.zeros((240, 320), bool)
    np.testing.assert_array_equal(refine_disparity(pair.left.rgb, pair.right.rgb, disparity, valid), disparity)
    with pytest.raises(ValueError, match="one \\(H, W\\) shape"):
        refine_disparity(pair.left.rgb, pair.right.rgb, disparity[:10], valid)
    with pytest.raises(ValueError, match="iterations"):
        refine_disparity(pair.left.rgb, pair.right.rgb, disparity, valid, window=0)


def test_for_depth_range_covers_near_and_far():
    config = SGBMConfig.for_depth_range(RIG, near=0.5, far=2.0)
    assert config.num_disparities % 16 == 0
    assert config.min_disparity <= RIG.depth_to_disparity(2.0)
    assert config.min_disparity + config.num_disparities >= RIG.depth_to_disparity(0.5)
    with pytest.raises(ValueError, match="near < far"):
        SGBMConfig.for_depth_range(RIG, near=2.0, far=1.0)


def test_disparity_to_points_carries_colour_and_labels():
    disparity = np.zeros((6, 8), dtype=np.float32)
    disparity[2, 3], disparity[4, 5], disparity[1, 1] = 4.0, 2.0, 3.0
    valid = disparity > 0
    valid[1, 1] = False  # a disparity marked invalid is dropped
    image = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    classes = np.full((6, 8), 7, dtype=np.uint8)
    classes[4, 5] = 1
    instances = np.arange(48, dtype=np.int32).reshape(6, 8)
    cloud = disparity_to_points(disparity, valid, SMALL, image=image, labels={"class": classes, "instance": instances})
    assert len(cloud) == 2
    np.testing.assert_array_equal(cloud.attributes["class"], [7, 1])
    np.testing.assert_array_equal(cloud.attributes["instance"], [2 * 8 + 3, 4 * 8 + 5])
    np.testing.assert_array_equal(cloud.colors, image[[2, 4], [3, 5]])
    fb = SMALL.camera.fx * SMALL.baseline
    np.testing.assert_allclose(cloud.points[:, 2], [fb / 4.0, fb / 2.0])
    np.testing.assert_allclose(cloud.points[0, 0], (3 - SMALL.camera.cx) / SMALL.camera.fx * fb / 4.0)


def test_disparity_to_points_edge_cases():
    nothing = disparity_to_points(np.zeros((6, 8)), np.zeros((6, 8), dtype=bool), SMALL)
    assert len(nothing) == 0 and nothing.colors is None
    nan = np.full((6, 8), np.nan)
    assert len(disparity_to_points(nan, np.ones((6, 8), dtype=bool), SMALL)) == 0
    grey = disparity_to_points(np.ones((6, 8)), np.ones((6, 8), dtype=bool), SMALL, image=np.full((6, 8), 9, np.uint8))
    assert (grey.colors == 9).all() and grey.colors.shape == (48, 3)
    with pytest.raises(ValueError, match="valid must be a bool array"):
        disparity_to_points(np.ones((6, 8)), np.ones((6, 7), dtype=bool), SMALL)
    with pytest.raises(ValueError, match="label 'class'"):
        disparity_to_points(np.ones((6, 8)), np.ones((6, 8), dtype=bool), SMALL, labels={"class": np.ones((3, 3))})
    with pytest.raises(ValueError, match="disparity must be"):
        disparity_to_points(np.ones(6), np.ones(6, dtype=bool), SMALL)


def test_check_stereo_depth_exact_figures():
    truth = np.full((6, 8), 1.0)
    truth[0] = np.nan  # no surface: not scored
    truth[1] = 0.0  # no surface either
    disparity = np.full((6, 8), float(SMALL.depth_to_disparity(1.0)))
    disparity[2] = float(SMALL.depth_to_disparity(1.02))  # 2 % too far on one row
    valid = np.ones((6, 8), dtype=bool)
    valid[5, :4] = False
    report = check_stereo_depth(disparity, valid, truth, SMALL)
    assert report["pixels"] == 32
    assert report["valid_fraction"] == 28 / 32
    assert report["median_abs_error_m"] == pytest.approx(0.0, abs=1e-12)
    assert report["within_1pct"] == pytest.approx(20 / 28)
    assert report["p90_rel_error"] == pytest.approx(0.02)
    banded = check_stereo_depth(disparity, valid, truth, SMALL, depth_range=(2.0, 3.0))
    assert banded["pixels"] == 0 and banded["valid_fraction"] == 0.0 and np.isnan(banded["median_rel_error"])
    masked = check_stereo_depth(disparity, valid, truth, SMALL, mask=np.eye(6, 8, dtype=bool))
    assert masked["pixels"] == 4


def test_bad_inputs_raise_clear_errors():
    image = np.zeros((24, 32), dtype=np.uint8)
    with pytest.raises(ValueError, match="differ in size"):
        compute_disparity(image, np.zeros((24, 30), dtype=np.uint8))
    with pytest.raises(ValueError, match="must be uint8"):
        compute_disparity(image.astype(float), image)
    with pytest.raises(ValueError, match=r"\(H, W\) or \(H, W, 3\)"):
        compute_disparity(np.zeros((24, 32, 4), np.uint8), np.zeros((24, 32, 4), np.uint8))
    with pytest.raises(ValueError, match="multiple of 16"):
        SGBMConfig(num_disparities=100)
    with pytest.raises(ValueError, match="odd"):
        SGBMConfig(block_size=4)
    with pytest.raises(ValueError, match="same"):
        check_stereo_depth(np.ones((2, 2)), np.ones((2, 2), bool), np.ones((3, 2)), SMALL)


def test_blank_images_give_no_valid_disparity():
    black = np.zeros((48, 64, 3), dtype=np.uint8)
    disparity, valid = compute_disparity(black, black, SGBMConfig(num_disparities=16))
    assert valid.sum() == 0 and (disparity == 0).all()


def test_upsampled_disparity_is_in_the_images_own_pixels():
    from phenoskel.stereo import SGBMConfig, compute_disparity, compute_disparity_upsampled

    rng = np.random.default_rng(3)
    left = rng.integers(30, 255, (60, 120), dtype=np.uint8)
    right = np.roll(left, -6, axis=1)  # 6 px disparity everywhere
    config = SGBMConfig(num_disparities=16)
    plain, plain_valid = compute_disparity(left, right, config)
    fine, fine_valid = compute_disparity_upsampled(left, right, config, factor=2)
    assert fine.shape == left.shape and fine_valid.dtype == bool
    assert np.median(fine[fine_valid]) == pytest.approx(6.0, abs=0.1)
    assert fine_valid.sum() >= 0.9 * plain_valid.sum()
    same, same_valid = compute_disparity_upsampled(left, right, config, factor=1)
    np.testing.assert_array_equal(same, plain)
    np.testing.assert_array_equal(same_valid, plain_valid)
    with pytest.raises(ValueError, match="factor"):
        compute_disparity_upsampled(left, right, config, factor=1.5)
    with pytest.raises(ValueError, match="differ in size"):
        compute_disparity_upsampled(left, right[:, :100], config)
