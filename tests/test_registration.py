"""Tests of phenoskel.registration: ICP, slider registration, far-view filter (Sec. 5.3.1)."""

from __future__ import annotations

import numpy as np
import pytest

from phenoskel.geometry import (
    PinholeCamera,
    invert_pose,
    look_at,
    perturb_pose,
    pose_error,
    transform_points,
)
from phenoskel.registration import (
    FarViewConfig,
    ICPConfig,
    SliderRegistrationConfig,
    far_view_mask,
    align_icp,
    register_slider,
)


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A vine-like test scene: ground, back wall, two posts, a wire and slanted canes (metres)."""
    parts = [
        np.c_[rng.uniform(-0.6, 1.4, 12000), rng.uniform(0.4, 1.6, 12000), np.zeros(12000)],
        np.c_[rng.uniform(-0.6, 1.4, 12000), np.full(12000, 1.6), rng.uniform(0.0, 1.8, 12000)],
    ]
    for start, end, radius in [
        ((0.0, 1.0, 0.0), (0.0, 1.0, 1.6), 0.04),
        ((0.8, 1.0, 0.0), (0.8, 1.0, 1.6), 0.04),
        ((-0.6, 1.0, 1.2), (1.4, 1.0, 1.2), 0.015),
        ((0.1, 0.9, 1.2), (0.5, 0.8, 1.6), 0.01),
        ((0.6, 1.1, 1.2), (0.3, 0.9, 0.7), 0.01),
    ]:
        parts.append(_cylinder(np.array(start), np.array(end), radius, 4000, rng))
    return np.concatenate(parts)


def _cylinder(a, b, r, n, rng):
    axis = (b - a) / np.linalg.norm(b - a)
    u = np.cross(axis, [0.3, 0.5, 0.8])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    t = rng.uniform(0, 1, n)[:, None]
    phi = rng.uniform(0, 2 * np.pi, n)[:, None]
    return a + t * (b - a) + r * (np.cos(phi) * u + np.sin(phi) * v)


def _slider_frames():
    poses, pairs, stations = [], [], []
    for pair, height, target_z in (("side", 1.0, 1.0), ("down", 1.8, 0.9)):
        for k, x in enumerate(np.linspace(0.0, 0.6, 4)):
            poses.append(look_at([x, 0.0, height], [x, 1.0, target_z]))
            pairs.append(pair)
            stations.append(k)
    return np.stack(poses), pairs, stations


def _visible(points_world, T_world_cam, camera, rng):
    p = transform_points(invert_pose(T_world_cam), points_world)
    uv, z = camera.project(p)
    keep = (z > 0.2) & camera.in_image(np.nan_to_num(uv, nan=-1.0))
    return p[keep] + rng.normal(0, 0.001, (int(keep.sum()), 3))


@pytest.fixture(scope="module")
def slider_scene():
    rng = np.random.default_rng(1)
    scene = _scene(rng)
    camera = PinholeCamera.from_fov(width=320, height=240, hfov_deg=70)
    true_poses, pairs, stations = _slider_frames()
    clouds = [_visible(scene, T, camera, rng) for T in true_poses]
    priors = np.stack([perturb_pose(T, rotation_sigma=np.radians(0.4), translation_sigma=0.008, rng=rng) for T in true_poses])
    return clouds, priors, true_poses, pairs, stations


def _relative_errors(poses, true_poses):
    """Pose errors relative to frame 0, which registration cannot observe in the world."""
    rel = [pose_error(invert_pose(poses[0]) @ P, invert_pose(true_poses[0]) @ T) for P, T in zip(poses, true_poses)]
    return np.array(rel[1:])


def test_icp_recovers_known_offset():
    rng = np.random.default_rng(0)
    target = _scene(rng)
    T = perturb_pose(np.eye(4), rotation_sigma=np.radians(0.5), translation_sigma=0.006, rng=rng)
    source = transform_points(invert_pose(T), target)
    result = align_icp(source, target)
    rot, trans = pose_error(result.transformation, T)
    assert rot < 0.1 and trans < 0.001
    assert result.fitness > 0.9 and result.inlier_rmse < 0.003
    assert result.num_correspondences > 1000


def test_icp_tiny_or_empty_input_returns_init():
    init = np.eye(4)
    init[0, 3] = 0.1
    result = align_icp(np.empty((0, 3)), np.zeros((10, 3)), init=init)
    assert result.fitness == 0.0 and result.num_correspondences == 0
    np.testing.assert_array_equal(result.transformation, init)


@pytest.mark.parametrize(
    "source, message",
    [(np.zeros((5, 2)), "source must be"), (np.full((5, 3), np.nan), "NaN")],
)
def test_icp_rejects_bad_points(source, message):
    with pytest.raises(ValueError, match=message):
        align_icp(source, np.zeros((5, 3)))


def test_icp_point_to_point_variant_runs():
    rng = np.random.default_rng(2)
    target = _scene(rng)
    result = align_icp(target + [0.003, 0, 0], target, config=ICPConfig(method="point_to_point"))
    assert abs(result.transformation[0, 3] + 0.003) < 0.002 and result.fitness > 0.9


def test_icp_config_validates():
    with pytest.raises(ValueError, match="max_correspondence_distance"):
        ICPConfig(max_correspondence_distance=0)
    with pytest.raises(ValueError, match="method"):
        ICPConfig(method="plane")
    with pytest.raises(ValueError, match="scales"):
        ICPConfig(scales=())


def test_slider_registration_recovers_perturbed_poses(slider_scene):
    clouds, priors, true_poses, pairs, stations = slider_scene
    result = register_slider(clouds, priors, pairs=pairs, stations=stations)
    before = _relative_errors(priors, true_poses)
    after = _relative_errors(result.poses, true_poses)
    assert before[:, 1].mean() > 0.008
    assert after[:, 1].mean() < 0.25 * before[:, 1].mean()
    assert after[:, 0].mean() < 0.5 * before[:, 0].mean()
    kinds = [s.kind for s in result.steps]
    assert kinds == ["horizontal"] * 6 + ["vertical"]
    assert all(s.accepted for s in result.steps)


def test_slider_registration_without_vertical_pass(slider_scene):
    clouds, priors, _, pairs, stations = slider_scene
    result = register_slider(
        clouds, priors, pairs=pairs, stations=stations, config=SliderRegistrationConfig(vertical=False)
    )
    assert [s.kind for s in result.steps] == ["horizontal"] * 6


def test_slider_registration_keeps_prior_when_frame_is_empty(slider_scene):
    clouds, priors, _, pairs, stations = slider_scene
    clouds = [np.empty((0, 3))] + list(clouds[1:4])
    result = register_slider(clouds, priors[:4], pairs=pairs[:4], stations=stations[:4])
    assert not result.steps[0].accepted
    assert result.poses.shape == (4, 4, 4)


def test_slider_registration_validates_lengths():
    with pytest.raises(ValueError, match="one pair and one station"):
        register_slider([np.zeros((3, 3))], np.eye(4)[None], pairs=[], stations=[0])
    with pytest.raises(ValueError, match="reference_pair"):
        register_slider([np.zeros((3, 3))], np.eye(4)[None], pairs=["side"], stations=[0], reference_pair="down")


def test_far_view_filter_removes_farther_copy_of_duplicated_surface():
    rng = np.random.default_rng(3)
    surface = np.c_[rng.uniform(0, 0.5, 3000), rng.uniform(0, 0.5, 3000), np.zeros(3000)]
    near_copy = surface + rng.normal(0, 0.001, surface.shape)
    far_copy = surface + [0, 0, 0.003] + rng.normal(0, 0.0015, surface.shape)  # farther: noisier
    lonely = np.c_[rng.uniform(2, 2.5, 500), rng.uniform(0, 0.5, 500), np.zeros(500)]  # only the far camera
    points = np.concatenate([near_copy, far_copy, lonely])
    distance = np.r_[np.full(3000, 0.8), np.full(3000, 2.0), np.full(500, 2.0)]
    keep = far_view_mask(points, distance)
    assert keep[:3000].all()
    assert not keep[3000:6000].any()
    assert keep[6000:].all()


def test_far_view_filter_keeps_views_of_similar_distance():
    points = np.zeros((2, 3))
    assert far_view_mask(points, np.array([1.0, 1.4])).tolist() == [True, True]
    assert far_view_mask(points, np.array([1.0, 1.6])).tolist() == [True, False]
    strict = FarViewConfig(distance_ratio=1.0)
    assert far_view_mask(points, np.array([1.0, 1.01]), config=strict).tolist() == [True, False]


def test_far_view_filter_edge_cases():
    assert far_view_mask(np.empty((0, 3)), np.empty(0)).shape == (0,)
    assert far_view_mask(np.zeros((1, 3)), np.array([3.0])).tolist() == [True]
    with pytest.raises(ValueError, match="view_distance must be"):
        far_view_mask(np.zeros((2, 3)), np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        far_view_mask(np.zeros((2, 3)), np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="distance_ratio"):
        FarViewConfig(distance_ratio=0.5)


def test_slider_registration_on_a_rendered_vine_scene():
    """Rendered stereo pairs of a generated vine -> SGBM clouds -> ICP undoes the mount errors."""
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine
    from phenoskel.vine.pipeline import VinePipelineConfig, register_frames, stereo_frame
    from phenoskel.vine.truth import pose_errors

    rig = SliderRigConfig(width=306, height=256, positions=3, slider_range=(-0.35, 0.35))
    scan = scan_vine(generate_vine(seed=5), rig, seed=5)
    config = VinePipelineConfig(labels="given")
    frames = [stereo_frame(f, f.class_map, config) for f in scan.frames]
    truth = np.stack([f.T_world_left_true for f in scan.frames])
    priors, result = register_frames(scan, frames, config)
    before, after = pose_errors(priors, truth), pose_errors(result.poses, truth)
    assert before["translation_mm_aligned"] > 10
    assert after["translation_mm_aligned"] < 0.5 * before["translation_mm_aligned"]
    assert after["rotation_deg_aligned"] < 0.7 * before["rotation_deg_aligned"]  # this draw: 0.53 -> 0.32 deg
    assert [s.kind for s in result.steps] == ["horizontal"] * 4 + ["vertical"]


def test_icp_gives_the_same_pose_on_every_run():
    # 10k points: Open3D sums the normal equations in parallel; the sum order must not vary.
    rng = np.random.default_rng(0)
    target = rng.uniform(-0.3, 0.3, (10000, 3)) * [1, 1, 0.1]
    source = target + [0.004, -0.003, 0.002]
    config = ICPConfig(voxel_size=0, scales=(1.0,))
    poses = {align_icp(source, target, config=config).transformation.tobytes() for _ in range(4)}
    assert len(poses) == 1
