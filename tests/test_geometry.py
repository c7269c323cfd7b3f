import numpy as np
import pytest

from phenoskel.geometry import (
    PinholeCamera,
    StereoRig,
    axis_angle_from_rotation,
    check_pose,
    compose,
    invert_pose,
    look_at,
    make_pose,
    perturb_pose,
    pose_error,
    project_points,
    rotation_from_axis_angle,
    transform_points,
)


def random_pose(rng):
    return make_pose(rotation_from_axis_angle(rng.normal(size=3)), rng.normal(size=3))


def test_invert_and_compose_are_consistent():
    rng = np.random.default_rng(0)
    A, B = random_pose(rng), random_pose(rng)
    assert np.allclose(compose(A, invert_pose(A)), np.eye(4))
    assert np.allclose(invert_pose(compose(A, B)), compose(invert_pose(B), invert_pose(A)))
    assert np.allclose(compose(), np.eye(4))


def test_axis_angle_round_trip():
    v = np.array([0.3, -0.2, 0.5])
    assert np.allclose(axis_angle_from_rotation(rotation_from_axis_angle(v)), v)
    assert np.allclose(rotation_from_axis_angle(np.zeros(3)), np.eye(3))


def test_transform_points_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        transform_points(np.eye(4), np.zeros((4, 2)))


def test_check_pose_errors():
    with pytest.raises(ValueError, match="4, 4"):
        check_pose(np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        check_pose(np.full((4, 4), np.nan))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        check_pose(bad)


def test_perturb_pose_error_matches_sigma():
    rng = np.random.default_rng(1)
    T = random_pose(rng)
    errs = [pose_error(perturb_pose(T, rotation_sigma=0.01, translation_sigma=0.005, rng=rng), T) for _ in range(200)]
    rot, trans = np.array(errs).T
    # |N(0, s I3)| has mean s * sqrt(8/pi) ~ 1.6 s.
    assert np.mean(trans) == pytest.approx(0.005 * 1.596, rel=0.15)
    assert np.mean(rot) == pytest.approx(np.degrees(0.01) * 1.596, rel=0.15)


def test_look_at_points_z_at_target():
    T = look_at([1.0, 2.0, 0.5], [1.0, 0.0, 0.5])
    assert np.allclose(T[:3, 2], [0, -1, 0])
    uv, z = project_points(PinholeCamera.from_fov(width=101, height=101, hfov_deg=60), T, np.array([[1.0, 0.0, 0.5]]))
    assert np.allclose(uv, [[50, 50]]) and np.allclose(z, [2.0])
    with pytest.raises(ValueError, match="parallel"):
        look_at([0, 0, 1], [0, 0, 0])


def test_camera_project_backproject_round_trip_with_distortion():
    K = np.array([[500.0, 0, 320], [0, 505.0, 240], [0, 0, 1]])
    cam = PinholeCamera(K, 640, 480, distortion=[-0.1, 0.02, 0.001, -0.001, 0.0])
    rng = np.random.default_rng(2)
    p = np.column_stack([rng.uniform(-0.4, 0.4, 50), rng.uniform(-0.3, 0.3, 50), rng.uniform(0.5, 2, 50)])
    uv, z = cam.project(p)
    assert np.allclose(cam.backproject(uv, z), p, atol=1e-6)


def test_camera_points_behind_are_nan_and_validation():
    cam = PinholeCamera.from_fov(width=64, height=48, hfov_deg=90)
    uv, _ = cam.project(np.array([[0.0, 0.0, -1.0]]))
    assert np.isnan(uv).all()
    assert cam.in_image(np.array([[0.0, 0.0], [63.6, 0.0]])).tolist() == [True, False]
    with pytest.raises(ValueError, match="focal"):
        PinholeCamera(np.zeros((3, 3)), 10, 10)
    with pytest.raises(ValueError, match="size"):
        PinholeCamera(np.eye(3), 0, 10)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cam.project(np.zeros(3))


def test_scaled_camera_keeps_rays():
    cam = PinholeCamera.from_fov(width=640, height=480, hfov_deg=60)
    half = cam.scaled(0.5)
    p = np.array([[0.1, -0.2, 1.5]])
    assert np.allclose((cam.project(p)[0] + 0.5) * 0.5 - 0.5, half.project(p)[0])
    assert (half.width, half.height) == (320, 240)


def test_stereo_rig_disparity_depth():
    rig = StereoRig(PinholeCamera.from_fov(width=640, height=480, hfov_deg=60), baseline=0.12)
    depth = np.array([0.5, 1.0, 2.0])
    assert np.allclose(rig.disparity_to_depth(rig.depth_to_disparity(depth)), depth)
    assert np.isnan(rig.disparity_to_depth(0.0))
    assert rig.depth_to_disparity(0.0) == 0.0
    assert np.allclose(rig.right_pose(np.eye(4))[:3, 3], [0.12, 0, 0])
    assert rig.depth_error_per_disparity_pixel(2.0) == pytest.approx(4 * rig.depth_error_per_disparity_pixel(1.0))
    with pytest.raises(ValueError, match="baseline"):
        StereoRig(rig.camera, baseline=0.0)
