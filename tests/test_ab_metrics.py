"""alpha-beta-MSE / alpha-beta-SSIM (Sec. 3.4): patch scores, lambda, the cone render, the metric."""

from __future__ import annotations

import numpy as np
import pytest

from phenoskel.geometry import make_pose, rotation_from_axis_angle
from phenoskel.registration.depth_fusion import depth_to_points, fuse_views
from phenoskel.sorghum.ab_metrics import (
    COLOURS,
    OPERATORS,
    ABConfig,
    alpha_beta_scores,
    mean_confidence_interval,
    panicle_average,
    patch_operator,
    patch_score,
    sample_seeds,
)
from phenoskel.sorghum.cone_render import cone_points, render_cone, splat_offsets

# --- a textured plane z = 1 m seen by pinhole cameras: images and depth are exact ---------------

W, H, F = 64, 48, 80.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1.0]])


def _texture(x, y):
    """Grey-ish RGB of the plane at (x, y) metres: a few sinusoids, features ~4-10 px wide."""
    rng = np.random.default_rng(3)
    value = np.full(np.shape(x), 0.5)
    for _ in range(6):
        kx, ky = rng.uniform(-1, 1, 2) * 2 * np.pi / 0.08
        value += 0.08 * np.sin(kx * x + ky * y + rng.uniform(0, 2 * np.pi))
    return np.stack([value, 0.9 * value, 0.8 * value], -1).clip(0, 1)


def _view(T_world_cam):
    """Image, depth and pixel rays of the plane z = 1 seen from a camera at T_world_cam."""
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u, dtype=float)], -1)
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = rays @ R.T
    s = (1.0 - c[2]) / d[..., 2]  # world ray c + s d meets z = 1
    hit = c + s[..., None] * d
    depth = s  # camera z along a ray with unit camera z
    image = np.rint(_texture(hit[..., 0], hit[..., 1]) * 255).astype(np.uint8)
    return image, depth


def _seeds():
    seeds = np.zeros((H, W), np.uint16)
    for k, row in enumerate((12, 24, 36)):
        seeds[row - 2: row + 2, W // 2 - 2: W // 2 + 2] = k + 1
    return seeds


POSES = np.stack([make_pose(np.eye(3), [0.0, 0.0, 0.0]), make_pose(rotation_from_axis_angle([0, 0.05, 0]), [0.03, 0.0, 0.0])])
CONFIG = ABConfig(min_seed_pixels=1, patch_radius=8 / W, seeds_per_image=3, centre_band=0.2)


def _scores(fuse_poses, *, config=CONFIG):
    views, images = [], []
    for T in POSES:
        image, depth = _view(T)
        images.append(image)
        views.append(depth_to_points(depth, image, K))
    points, colours, _ = fuse_views(views, fuse_poses)
    return alpha_beta_scores(points=points, colours=colours, images=images, camera_matrix=K, poses=fuse_poses,
                             seed_instances=[_seeds(), _seeds()], config=config)


# --- patch_score ---------------------------------------------------------------------------------


def _textured_patch(size=21, seed=0):
    v, u = np.mgrid[0:size, 0:size]
    x = 0.5 + 0.3 * np.sin(u / 2.0 + seed) * np.cos(v / 3.0) + 0.1 * np.sin(u + v)
    return np.rint(np.stack([x, x * 0.8, x * 0.6], -1) * 255).astype(np.uint8)


@pytest.mark.parametrize("colour", COLOURS)
@pytest.mark.parametrize("operator", OPERATORS)
@pytest.mark.parametrize("normalise", [True, False])
def test_identical_patches_score_perfectly(colour, operator, normalise):
    a = _textured_patch()
    options = dict(colour=colour, operator=operator, normalise=normalise)
    assert patch_score(a, a, measure="mse", **options) == 0.0
    assert patch_score(a, a, measure="ssim", **options) == pytest.approx(1.0)


@pytest.mark.parametrize("operator", OPERATORS)
def test_a_shifted_patch_scores_worse(operator):
    a = _textured_patch(25)
    shifted = np.roll(a, 2, axis=1)
    assert patch_score(shifted, a, operator=operator, measure="mse") > 0.001
    assert patch_score(shifted, a, operator=operator, measure="ssim") < 0.95
    # more shift, worse still
    assert patch_score(np.roll(a, 3, axis=1), a, operator=operator, measure="mse") > patch_score(np.roll(a, 1, axis=1), a, operator=operator, measure="mse")


def test_gradient_mse_by_hand():
    # a single bright pixel: np.gradient gives +-1 one-sided at the four edge pixels next to it
    # (central differences are 0 at the centre), so |grad|^2 is 1 at four of nine pixels
    a = np.zeros((3, 3))
    b = np.zeros((3, 3))
    b[1, 1] = 1.0
    assert patch_score(b, a, normalise=False, operator="gradient", measure="mse") == pytest.approx(4 / 9)
    # Laplacian (5-point, edges repeated): -4 at the centre, 1 at its four neighbours
    assert patch_score(b, a, normalise=False, operator="laplacian", measure="mse") == pytest.approx((16 + 4) / 9)
    # intensity: one pixel differs by 1
    assert patch_score(b, a, normalise=False, operator="intensity", measure="mse") == pytest.approx(1 / 9)


def test_normalisation_removes_brightness_and_contrast():
    a = _textured_patch().astype(float) / 255
    darker = 0.3 * a + 0.1
    assert patch_score(darker, a, colour="rgb", operator="intensity") == pytest.approx(0.0, abs=1e-12)
    assert patch_score(darker, a, colour="rgb", operator="intensity", normalise=False) > 0.01


def test_mask_restricts_the_scored_pixels():
    a = _textured_patch(15)
    b = a.copy()
    b[:, :3] = 0  # differs only outside the mask
    mask = np.zeros((15, 15), bool)
    mask[:, 6:] = True
    assert patch_score(b, a, operator="intensity", normalise=False, mask=mask) == 0.0
    assert patch_score(b, a, operator="intensity", normalise=False) > 0


def test_patch_operator_shapes():
    a = _textured_patch(9)
    assert patch_operator(a, colour="rgb", operator="gradient").shape == (9, 9, 3, 2)
    assert patch_operator(a, colour="grey", operator="laplacian").shape == (9, 9, 1, 1)


def test_patch_score_rejects_bad_input():
    a = _textured_patch(9)
    with pytest.raises(ValueError, match="one shape"):
        patch_score(a, a[:8])
    with pytest.raises(ValueError, match="at least 3x3"):
        patch_score(a[:2, :2], a[:2, :2])
    with pytest.raises(ValueError, match="operator"):
        patch_score(a, a, operator="sobel")
    with pytest.raises(ValueError, match="measure"):
        patch_score(a, a, measure="psnr")
    with pytest.raises(ValueError, match="mask"):
        patch_score(a, a, mask=np.zeros((9, 9), bool))


# --- lambda --------------------------------------------------------------------------------------


def test_lambda_samples_k_seeds_along_the_vertical_centre():
    seeds = np.zeros((200, 100), np.uint16)
    ident = 0
    for row in range(10, 190, 12):
        for col in range(5, 95, 10):
            ident += 1
            seeds[row: row + 4, col: col + 4] = ident
    sample = sample_seeds(seeds, count=6, centre_band=0.1, min_pixels=16, margin=0)
    assert len(sample.ids) == 6
    assert np.all(np.abs(sample.centres[:, 0] - 49.5) <= 10)  # within 0.1 x width of the centre line
    assert np.all(np.diff(sample.centres[:, 1]) > 0)  # top to bottom
    assert sample.centres[:, 1].min() < 60 and sample.centres[:, 1].max() > 140  # spread over the height
    assert np.all(sample.pixels == 16)


def test_lambda_respects_size_margin_and_count():
    seeds = np.zeros((50, 50), np.uint16)
    seeds[2:5, 24:27] = 1  # near the top border
    seeds[20:30, 20:30] = 2
    seeds[40, 25] = 3  # one pixel
    assert sample_seeds(seeds, count=5, min_pixels=2, margin=6).ids.tolist() == [2]
    assert sample_seeds(seeds, count=5, min_pixels=1).ids.tolist() == [1, 2, 3]
    assert len(sample_seeds(seeds, count=1, min_pixels=1).ids) == 1
    assert len(sample_seeds(np.zeros((10, 10), np.uint16), count=3).ids) == 0
    with pytest.raises(ValueError, match="integer"):
        sample_seeds(np.zeros((10, 10)), count=3)


# --- the cone render -----------------------------------------------------------------------------


def test_cone_render_puts_a_point_at_its_pixel():
    # camera 0.5 m behind the origin, turned a little about y; a point straight ahead of a chosen pixel
    T = make_pose(rotation_from_axis_angle([0.0, 0.1, 0.0]), [0.0, 0.0, -0.5])
    u, v, depth = 40.0, 17.0, 0.8
    p_cam = np.array([(u - K[0, 2]) / F * depth, (v - K[1, 2]) / F * depth, depth])
    p_world = T[:3, :3] @ p_cam + T[:3, 3]
    behind = p_world + (p_world - T[:3, 3]) * 0.5  # on the same ray, farther: hidden
    cone = cone_points(np.stack([p_world, behind]), K, T, np.array([[u, v]]), 3.0)[0]
    assert cone.uv[0] == pytest.approx([u, v]) and cone.depth[0] == pytest.approx(depth)
    colours = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    patch, covered = render_cone(cone, colours, centre=(38, 17), half_size=3, splat_radius=0)
    assert covered.sum() == 1 and covered[3, 5]  # column 40 is 2 right of the centre 38
    assert patch[3, 5].tolist() == [1.0, 0.0, 0.0]  # the near point wins the z-buffer
    # a splat of radius 1 also colours the four neighbours
    _, covered = render_cone(cone, colours, centre=(38, 17), half_size=3, splat_radius=1)
    assert covered.sum() == 5
    assert len(splat_offsets(1.5)) == 9


def test_cone_excludes_points_outside_and_behind():
    points = np.array([[0.0, 0, 1], [0.2, 0, 1], [0, 0, -1]])
    cones = cone_points(points, K, np.eye(4), np.array([[K[0, 2], K[1, 2]]]), 5.0)
    assert cones[0].index.tolist() == [0]
    assert len(cone_points(np.zeros((0, 3)), K, np.eye(4), np.array([[1.0, 1.0]]), 5.0)[0].index) == 0


# --- the metric ----------------------------------------------------------------------------------


def test_true_poses_render_the_images_back():
    s = _scores(POSES)
    assert s.reason == "" and s.seeds_used == 6
    assert s.seeds_per_image.tolist() == [3, 3]
    assert s.ab_mse < 0.01 and s.ab_ssim > 0.8
    assert np.all(s.seed_coverage > 0.99)
    assert s.image_mse.shape == (2,) and np.all(np.isfinite(s.image_ssim))


def test_perturbing_a_pose_raises_mse_and_lowers_ssim():
    clean = _scores(POSES)
    moved = POSES.copy()
    moved[1] = moved[1] @ make_pose(rotation_from_axis_angle([0.0, 0.0, 0.02]), [0.02, 0.01, 0.0])
    noisy = _scores(moved)
    assert noisy.ab_mse > clean.ab_mse + 0.005
    assert noisy.ab_ssim < clean.ab_ssim - 0.05
    more = POSES.copy()
    more[1] = more[1] @ make_pose(rotation_from_axis_angle([0.0, 0.0, 0.04]), [0.04, 0.02, 0.0])
    assert _scores(more).ab_mse > noisy.ab_mse


def test_patches_are_kept_when_asked():
    s = _scores(POSES, config=ABConfig(**{**CONFIG.__dict__, "keep_patches": True}))
    assert len(s.patches) == s.seeds_used
    pair = s.patches[0]
    assert pair.real.shape == pair.rendered.shape == (17, 17, 3) and pair.real.dtype == np.uint8
    assert pair.circle.shape == (17, 17) and pair.circle[8, 8] and not pair.circle[0, 0]
    assert pair.mse == s.seed_mse[0]
    assert _scores(POSES).patches is None


def test_no_seeds_gives_nan_with_a_reason():
    image, depth = _view(POSES[0])
    v = depth_to_points(depth, image, K)
    s = alpha_beta_scores(points=v.points, colours=v.colours, images=[image], camera_matrix=K, poses=POSES[:1],
                          seed_instances=[np.zeros((H, W), np.uint16)], config=CONFIG)
    assert np.isnan(s.ab_mse) and np.isnan(s.ab_ssim) and s.seeds_used == 0
    assert "no seed" in s.reason
    assert np.all(np.isnan(s.image_mse))
    empty = alpha_beta_scores(points=np.zeros((0, 3)), colours=np.zeros((0, 3), np.uint8), images=[image], camera_matrix=K,
                              poses=POSES[:1], seed_instances=[_seeds()], config=CONFIG)
    assert np.isnan(empty.ab_mse) and "no points" in empty.reason
    assert panicle_average([s, empty]) == (pytest.approx(np.nan, nan_ok=True), pytest.approx(np.nan, nan_ok=True), 0)


def test_panicle_average_is_the_mean_over_defined_panicles():
    a, b = _scores(POSES), _scores(POSES[::-1].copy())
    mse, ssim, n = panicle_average([a, b])
    assert n == 2 and mse == pytest.approx((a.ab_mse + b.ab_mse) / 2) and ssim == pytest.approx((a.ab_ssim + b.ab_ssim) / 2)


def test_mean_confidence_interval_on_hand_made_numbers():
    # mean 2, sd 1, n 3: half-width t(0.975, 2) / sqrt(3) = 4.302653 / 1.732051 = 2.484138
    mean, low, high, n = mean_confidence_interval([1.0, 2.0, 3.0])
    assert (mean, n) == (2.0, 3) and low == pytest.approx(2 - 2.484138, abs=1e-6) and high == pytest.approx(2 + 2.484138, abs=1e-6)
    # 90 %: t(0.95, 2) = 2.919986
    _, low, high, _ = mean_confidence_interval([1.0, 2.0, 3.0], level=0.9)
    assert high - 2 == pytest.approx(2.919986 / np.sqrt(3), abs=1e-6)
    assert mean_confidence_interval([5.0, 5.0, 5.0])[1:3] == (5.0, 5.0)  # no spread: no width
    assert mean_confidence_interval([1.0, np.nan, 3.0])[3] == 2  # NaN left out
    one = mean_confidence_interval([4.0])
    assert one[0] == 4.0 and np.isnan(one[1]) and np.isnan(one[2]) and one[3] == 1
    empty = mean_confidence_interval([])
    assert np.isnan(empty[0]) and empty[3] == 0
    with pytest.raises(ValueError, match="level"):
        mean_confidence_interval([1.0, 2.0], level=95)


def test_wrong_inputs_are_refused():
    image, depth = _view(POSES[0])
    v = depth_to_points(depth, image, K)
    good = dict(points=v.points, colours=v.colours, images=[image], camera_matrix=K, poses=POSES[:1], seed_instances=[_seeds()])
    cases = [
        (dict(points=v.points[:, :2]), "points must be"),
        (dict(colours=v.colours[:-1]), "colours must be"),
        (dict(colours=v.colours.astype(float)), "0-1"),
        (dict(seed_instances=[]), "seed-instance"),
        (dict(poses=POSES), r"poses must be \(1, 4, 4\)"),
        (dict(images=[image[:, :, 0]]), "uint8"),
        (dict(seed_instances=[_seeds()[:10]]), "seed_instances\\[0\\]"),
        (dict(camera_matrix=np.eye(2)), "camera_matrix"),
        (dict(points=np.full((3, 3), np.nan), colours=np.zeros((3, 3), np.uint8)), "NaN"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            alpha_beta_scores(**{**good, **change})
    with pytest.raises(ValueError, match="not a rigid"):
        alpha_beta_scores(**{**good, "poses": np.ones((1, 4, 4))})
    for bad in (dict(seeds_per_image=0), dict(colour="hsv"), dict(patch_radius=0.0), dict(ssim_window=4), dict(splat_radius=-1.0)):
        with pytest.raises(ValueError, match="ABConfig"):
            ABConfig(**bad)


def test_depth_to_points_round_trip():
    image, depth = _view(POSES[1])
    v = depth_to_points(depth, image, K, stride=2)
    assert len(v.points) == (H // 2) * (W // 2)
    u = K[0, 0] * v.points[:, 0] / v.points[:, 2] + K[0, 2]
    assert u == pytest.approx(v.pixels[:, 0].astype(float))
    with pytest.raises(ValueError, match="image must be"):
        depth_to_points(depth, image[:10], K)
    with pytest.raises(ValueError, match="poses must be"):
        fuse_views([v], np.zeros((2, 4, 4)))
