"""Ray-cast flash renderer: depth, labels, flash fall-off, noise, textures, bad inputs."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, StereoRig, look_at, make_pose
from phenoskel.render import shading
from phenoskel.render.lighting import Lighting, SensorNoise
from phenoskel.render.raycast import Renderer, render_stereo, render_view
from phenoskel.render.scene import Appearance, Mesh, Scene
from phenoskel.render.shapes import box_mesh, rectangle_mesh, tube_mesh
from phenoskel.render.textures import surface_albedo, texture_pattern

CAM = PinholeCamera.from_fov(width=160, height=120, hfov_deg=60.0)
PLAIN = Appearance(albedo=(0.5, 0.5, 0.5), texture="plain")
EXACT = SensorNoise.noiseless(gamma=1.0)  # linear 8-bit values, no noise


def wall(z, *, class_id=3, instance_id=1, appearance=PLAIN, size=10.0):
    """A square facing the identity camera at distance z (camera frame = world frame)."""
    return rectangle_mesh([0.0, 0.0, z], [size, 0, 0], [0, size, 0], class_id=class_id,
                          instance_id=instance_id, appearance=appearance)


def test_plane_at_known_distance_gives_that_depth_everywhere():
    view = render_view(Scene([wall(1.25)]), CAM, np.eye(4), noise=EXACT)
    np.testing.assert_allclose(view.depth, 1.25, rtol=1e-6)
    assert view.depth.dtype == np.float32 and view.depth.shape == (120, 160)


def test_slanted_plane_depth_matches_analytic_z():
    # Plane through (0, 0, 1) with normal (1, 0, -1)/sqrt2: z = 1 + x, so z = 1 / (1 - xn).
    plane = rectangle_mesh([0.0, 0.0, 1.0], [3.0, 0, 3.0], [0, 4.0, 0], class_id=3)
    view = render_view(Scene([plane]), CAM, np.eye(4), noise=EXACT)
    xn = (np.arange(160) - CAM.cx) / CAM.fx
    np.testing.assert_allclose(view.depth[60], 1.0 / (1.0 - xn), rtol=1e-5)


def test_class_and_instance_maps_match_the_meshes_and_misses_are_background():
    left = rectangle_mesh([-0.3, 0.0, 1.0], [0.4, 0, 0], [0, 0.4, 0], class_id=1, instance_id=5)
    right = rectangle_mesh([0.3, 0.0, 1.0], [0.4, 0, 0], [0, 0.4, 0], class_id=3, instance_id=9)
    view = render_view(Scene([left, right]), CAM, np.eye(4), noise=EXACT)
    u_left = int(round(CAM.cx - 0.3 * CAM.fx))
    u_right = int(round(CAM.cx + 0.3 * CAM.fx))
    assert view.class_map[60, u_left] == 1 and view.instance_map[60, u_left] == 5
    assert view.class_map[60, u_right] == 3 and view.instance_map[60, u_right] == 9
    assert view.class_map[60, 80] == 0 and view.instance_map[60, 80] == 0 and view.depth[60, 80] == 0
    assert view.class_map.dtype == np.uint8 and view.instance_map.dtype == np.int32
    # Every labelled pixel has a depth and every unlabelled one has none.
    np.testing.assert_array_equal(view.class_map > 0, view.depth > 0)


def test_flash_falls_off_with_inverse_square_distance():
    near = render_view(Scene([wall(1.0)]), CAM, np.eye(4), noise=EXACT)
    far = render_view(Scene([wall(2.0)]), CAM, np.eye(4), noise=EXACT)
    v_near = float(near.rgb[60, 80, 0])
    v_far = float(far.rgb[60, 80, 0])
    assert v_near == round(255 * 0.6 * 0.5)  # flash_power * albedo at 1 m, facing the flash
    assert v_near / v_far == pytest.approx(4.0, rel=0.03)


def test_lambertian_term_darkens_oblique_surfaces():
    facing = render_view(Scene([wall(1.0)]), CAM, np.eye(4), noise=EXACT)
    tilt = np.radians(60.0)
    oblique = rectangle_mesh([0.0, 0.0, 1.0], [np.cos(tilt), 0, np.sin(tilt)], [0, 4.0, 0], class_id=3,
                             appearance=PLAIN)
    turned = render_view(Scene([oblique]), CAM, np.eye(4), noise=EXACT)
    assert float(turned.rgb[60, 80, 0]) / float(facing.rgb[60, 80, 0]) == pytest.approx(np.cos(tilt), abs=0.02)


def test_normals_are_in_the_camera_frame_and_face_the_camera():
    T = make_pose(np.eye(3), [0.0, 0.0, -1.0])  # moving the camera must not change camera-frame normals
    view = render_view(Scene([wall(0.5)]), CAM, T, noise=EXACT)
    np.testing.assert_allclose(view.normals[60, 80], [0.0, 0.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(view.depth[60, 80], 1.5, rtol=1e-6)


def test_ground_plane_depth_and_label():
    # Camera 1 m above the ground looking level along +y: row v hits the ground at z = f / (v - cy).
    T = look_at([0.0, 0.0, 1.0], [0.0, 1.0, 1.0])
    view = render_view(Scene([], ground_height=0.0), CAM, T, noise=EXACT)
    rows = np.arange(70, 120)
    np.testing.assert_allclose(view.depth[rows, 80], CAM.fy / (rows - CAM.cy), rtol=1e-5)
    assert (view.depth[:60] == 0).all() and (view.class_map == 0).all()


def test_same_seed_gives_the_same_image_and_another_seed_another():
    scene = Renderer(Scene([wall(1.0, appearance=Appearance((0.4, 0.3, 0.2), "bark", 0.01, 0.5))]))
    a = scene.render(CAM, np.eye(4), rng=np.random.default_rng(3)).rgb
    b = scene.render(CAM, np.eye(4), rng=np.random.default_rng(3)).rgb
    c = scene.render(CAM, np.eye(4), rng=np.random.default_rng(4)).rgb
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()
    # Without an rng the noise is seeded by SensorNoise.seed.
    np.testing.assert_array_equal(scene.render(CAM, np.eye(4)).rgb, scene.render(CAM, np.eye(4)).rgb)


def test_night_background_is_black_and_day_backdrop_is_bright():
    T = look_at([0.0, 0.0, 1.0], [0.0, 1.0, 1.0])
    night = render_view(Scene([]), CAM, T, lighting=Lighting.night(), noise=EXACT)
    day = render_view(Scene([]), CAM, T, lighting=Lighting.day(), noise=EXACT)
    assert (night.rgb == 0).all()
    assert day.rgb[5, 80].mean() > 150  # sky above the horizon
    assert day.rgb[115, 80].mean() < day.rgb[5, 80].mean()  # grass below it


def test_stereo_pair_right_view_is_shifted_by_the_disparity():
    rig = StereoRig(CAM, baseline=0.1)
    card = rectangle_mesh([0.0, 0.0, 1.0], [0.2, 0, 0], [0, 0.2, 0], class_id=5, instance_id=2)
    pair = render_stereo(Scene([card]), rig, np.eye(4), noise=EXACT)
    cols_left = np.flatnonzero(pair.left.class_map[60] == 5)
    cols_right = np.flatnonzero(pair.right.class_map[60] == 5)
    assert cols_left[0] - cols_right[0] == pytest.approx(float(rig.depth_to_disparity(1.0)), abs=1.0)
    np.testing.assert_allclose(pair.right.depth[pair.right.depth > 0], 1.0, rtol=1e-6)


def test_tube_and_box_render_with_their_labels():
    cane = tube_mesh(np.array([[-0.3, 0.0, 1.0], [0.3, 0.0, 1.0]]), 0.02, class_id=1, instance_id=4)
    post = box_mesh([0.0, 0.0, 1.5], [0.1, 2.0, 0.1], class_id=3, instance_id=8)
    view = render_view(Scene([cane, post]), CAM, np.eye(4), noise=EXACT)
    assert view.class_map[60, 40] == 1 and view.instance_map[60, 40] == 4
    # The front of an 8-sided tube of radius 0.02 at z = 1: between a vertex and a facet.
    assert 1.0 - 0.02 <= view.depth[60, 40] <= 1.0 - 0.02 * np.cos(np.pi / 8) + 1e-6
    assert view.class_map[20, 80] == 3 and view.depth[20, 80] == pytest.approx(1.45, abs=1e-5)


def test_empty_scene_renders_background_only():
    view = render_view(Scene([]), CAM, np.eye(4), noise=EXACT)
    assert (view.depth == 0).all() and (view.class_map == 0).all() and (view.rgb == 0).all()
    assert (view.normals == 0).all()


@pytest.mark.parametrize("pose", [np.eye(3), np.eye(4)[None], np.full((4, 4), np.nan), 2 * np.eye(4)])
def test_bad_pose_raises_a_clear_error(pose):
    with pytest.raises(ValueError, match="T_world_cam"):
        render_view(Scene([wall(1.0)]), CAM, pose)


def test_bad_scene_inputs_raise():
    with pytest.raises(ValueError, match="expected a Scene"):
        Renderer([wall(1.0)])
    with pytest.raises(ValueError, match="class ids must be 0..255"):
        Renderer(Scene([wall(1.0, class_id=300)]))
    nan_mesh = Mesh(np.array([[0, 0, 1], [1, 0, 1], [np.nan, 1, 1]]), np.array([[0, 1, 2]]), class_id=1)
    with pytest.raises(ValueError, match="NaN"):
        Renderer(Scene([nan_mesh]))
    with pytest.raises(ValueError, match="PinholeCamera"):
        render_view(Scene([wall(1.0)]), "camera", np.eye(4))
    with pytest.raises(ValueError, match="background"):
        Lighting(background="dusk")
    with pytest.raises(ValueError, match="centerline"):
        tube_mesh(np.zeros((1, 3)), 0.01, class_id=1)


def test_solid_textures_are_deterministic_and_vary_over_the_surface():
    pts = np.random.default_rng(0).uniform(-0.1, 0.1, (500, 3))
    bark = Appearance(albedo=(0.4, 0.3, 0.2), texture="bark", texture_scale=0.005, texture_strength=0.5)
    a = surface_albedo(bark, pts)
    np.testing.assert_array_equal(a, surface_albedo(bark, pts))
    assert a.shape == (500, 3) and a.dtype == np.float32 and 0 <= a.min() and a.max() <= 1
    assert a[:, 1].std() > 0.02
    plain = surface_albedo(PLAIN, pts)
    np.testing.assert_array_equal(plain, np.full((500, 3), 0.5, dtype=np.float32))
    assert surface_albedo(bark, np.zeros((0, 3))).shape == (0, 3)


def test_checker_uses_uv_squares():
    checker = Appearance(albedo=(1.0, 1.0, 1.0), texture="checker", texture_scale=0.25, texture_strength=1.0)
    uv = np.array([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3]])
    np.testing.assert_array_equal(texture_pattern(checker, np.zeros((3, 3)), uv)[:, 0], [1.0, 0.0, 1.0])


def test_sensor_noise_is_zero_mean_and_gamma_encodes():
    noise = SensorNoise(full_well=2000.0, read_sigma=0.004, gamma=2.2)
    values = noise.expose(np.full(20000, 0.25), np.random.default_rng(0)).astype(float)
    assert values.mean() == pytest.approx(255 * 0.25 ** (1 / 2.2), abs=0.5)
    assert values.std() > 1.0
    np.testing.assert_array_equal(SensorNoise.noiseless().expose(np.array([0.0, 1.0, 2.0])), [0, 255, 255])


@pytest.mark.parametrize("gamma", [1.0, 2.2, 3.0])
def test_quantiser_tables_match_the_power_law(gamma):
    rng = np.random.default_rng(3)
    linear = np.concatenate([rng.uniform(0, 1, 200_000), rng.uniform(0, 1e-3, 100_000), [0.0, 1.0, 1.5, -0.2]])
    got = SensorNoise.noiseless(gamma=gamma).expose(linear).astype(int)
    expected = np.rint(np.clip(linear, 0, 1) ** (1 / gamma) * 255).astype(int)
    # Only values within float32 rounding of a step may differ, and by one level.
    assert np.abs(got - expected).max() <= 1
    assert np.mean(got != expected) < 1e-4


def test_sensor_draws_are_standard_normal_reproducible_and_per_pixel():
    quantiles = shading.normal_quantiles()
    draws = np.array([shading.pixel_normals(quantiles, np.uint64(11), p) for p in range(20_000)]).ravel()
    assert abs(draws.mean()) < 0.03 and draws.std() == pytest.approx(1.0, abs=0.03)
    assert np.mean(np.abs(draws) > 1.96) == pytest.approx(0.05, abs=0.006)
    again = np.array([shading.pixel_normals(quantiles, np.uint64(11), p) for p in range(100)]).ravel()
    other = np.array([shading.pixel_normals(quantiles, np.uint64(12), p) for p in range(20_000)]).ravel()
    np.testing.assert_array_equal(again, draws[:300])
    assert abs(np.corrcoef(draws, other)[0, 1]) < 0.03
    assert abs(np.corrcoef(draws[:-1], draws[1:])[0, 1]) < 0.03
