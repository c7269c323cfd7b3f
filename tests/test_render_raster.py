"""The rasterised first hits equal Open3D's ray cast: same triangle, depth and barycentrics."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, look_at
from phenoskel.render.raster import first_hits
from phenoskel.render.raycast import Renderer
from phenoskel.render.scene import Mesh, Scene
from phenoskel.render.shapes import rectangle_mesh, tube_mesh

CAMERA = PinholeCamera.from_fov(width=96, height=72, hfov_deg=70)


def _hits_by_pixel(renderer, camera, T, method):
    t, tri, bary, _, pixel = renderer.first_hits(camera, T, method=method)
    out_t, out_tri, out_bary = np.empty_like(t), np.empty_like(tri), np.empty_like(bary)
    out_t[pixel], out_tri[pixel], out_bary[pixel] = t, tri, bary
    return out_t, out_tri, out_bary


def _tangle(seed=0):
    rng = np.random.default_rng(seed)
    meshes = [rectangle_mesh([0.0, 1.5, 1.0], [3.0, 0, 0], [0, 0, 2.0], class_id=0)]
    s = np.linspace(0, 1, 12)[:, None]
    for _ in range(25):
        start, reach = rng.uniform([-0.6, -0.2, 0.5], [0.6, 0.2, 1.5]), rng.normal(0, 0.4, 3)
        meshes.append(tube_mesh(start + s * reach, rng.uniform(0.005, 0.03), class_id=1, sides=6))
    return Scene(meshes)


@pytest.mark.parametrize("seed", [0, 1])
def test_raster_and_ray_cast_agree_on_a_tangle_of_tubes(seed):
    renderer = Renderer(_tangle(seed))
    T = look_at([0.1, -1.0, 1.0], [0.0, 0.0, 1.0])
    t_r, tri_r, bary_r = _hits_by_pixel(renderer, CAMERA, T, "raster")
    t_c, tri_c, bary_c = _hits_by_pixel(renderer, CAMERA, T, "raycast")
    hit = np.isfinite(t_c)
    assert 0.5 < hit.mean() < 1.0
    assert (np.isfinite(t_r) != hit).sum() <= 2  # only a ray grazing a silhouette may differ
    same = hit & (tri_r == tri_c)
    assert same.sum() >= 0.995 * hit.sum()
    np.testing.assert_allclose(t_r[same], t_c[same], rtol=1e-4)
    np.testing.assert_allclose(bary_r[same], bary_c[same], atol=2e-3)


def test_triangle_reaching_behind_the_camera_is_clipped_not_lost():
    # a floor under and behind the camera: its far part fills the lower half of the image
    floor = Mesh(np.array([[-5.0, -3.0, -0.5], [5.0, -3.0, -0.5], [0.0, 20.0, -0.5]]), np.array([[0, 1, 2]]), class_id=0)
    renderer = Renderer(Scene([floor]))
    T = look_at([0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    t_r, tri_r, _ = _hits_by_pixel(renderer, CAMERA, T, "raster")
    t_c, _, _ = _hits_by_pixel(renderer, CAMERA, T, "raycast")
    assert np.isfinite(t_c).sum() > 0.3 * CAMERA.width * CAMERA.height
    assert (np.isfinite(t_r) != np.isfinite(t_c)).sum() <= 2
    both = np.isfinite(t_r) & np.isfinite(t_c)
    np.testing.assert_allclose(t_r[both], t_c[both], rtol=1e-4)


def test_nothing_in_front_of_the_camera_gives_no_hits():
    behind = np.array([[-1.0, -1.0, -2.0], [1.0, -1.0, -2.0], [0.0, 1.0, -2.0]], np.float32)
    t, tri, bary = first_hits(behind, np.array([[0, 1, 2]]), np.eye(4), fx=50.0, fy=50.0, cx=47.5, cy=35.5,
                              width=96, height=72)
    assert np.isinf(t).all() and (tri == 0).all() and (bary == 0).all()
    t, _, _ = first_hits(np.zeros((0, 3)), np.zeros((0, 3), int), np.eye(4), fx=50.0, fy=50.0, cx=47.5, cy=35.5,
                         width=96, height=72)
    assert t.shape == (96 * 72,) and np.isinf(t).all()


def test_a_distorted_camera_is_ray_cast_and_refuses_the_rasteriser():
    renderer = Renderer(_tangle())
    distorted = PinholeCamera(CAMERA.K, CAMERA.width, CAMERA.height, distortion=[0.05, 0, 0, 0, 0])
    T = look_at([0.1, -1.0, 1.0], [0.0, 0.0, 1.0])
    t, _, _, _, _ = renderer.first_hits(distorted, T)
    assert np.isfinite(t).any()
    with pytest.raises(ValueError, match="lens distortion"):
        renderer.first_hits(distorted, T, method="raster")
    with pytest.raises(ValueError, match="method"):
        renderer.first_hits(CAMERA, T, method="gpu")


def test_a_huge_triangle_grazing_the_camera_plane_keeps_its_pixels():
    # corners 100 km to the side just in front of the camera project ~1e10 px away (beyond int32)
    wall = np.array([[-1e5, -1e5, 2e-4], [1e5, -1e5, 2e-4], [0.0, 1e5, 5e3]], np.float32)
    t, tri, _ = first_hits(wall, np.array([[0, 1, 2]]), np.eye(4), fx=50.0, fy=50.0, cx=47.5, cy=35.5, width=96, height=72)
    renderer = Renderer(Scene([Mesh(wall.astype(float), np.array([[0, 1, 2]]), class_id=0)]))
    camera = PinholeCamera(np.array([[50.0, 0, 47.5], [0, 50.0, 35.5], [0, 0, 1]]), 96, 72)
    t_c, _, _ = _hits_by_pixel(renderer, camera, np.eye(4), "raycast")
    assert np.isfinite(t_c).mean() > 0.9
    assert (np.isfinite(t) != np.isfinite(t_c)).sum() <= 2
    both = np.isfinite(t) & np.isfinite(t_c)
    np.testing.assert_allclose(t[both], t_c[both], rtol=1e-3)


def test_an_edge_along_a_pixel_row_leaves_no_gap():
    # two walls meeting at eye height: their shared edge projects onto the centre row (cy = 36)
    camera = PinholeCamera.from_fov(width=97, height=73, hfov_deg=70)
    rng = np.random.default_rng(1)
    missed = 0
    for _ in range(20):
        along = np.array([3.0, rng.uniform(-1, 1), 0])
        centre = np.array([rng.uniform(-0.3, 0.3), 2.0, 0.0])
        walls = [rectangle_mesh(centre + [0, 0, z], along, [0, 0, 1.0], class_id=0) for z in (0.5, 1.5)]
        renderer = Renderer(Scene(walls))
        eye = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.0])
        T = look_at(eye, eye + [rng.uniform(-0.4, 0.4), 1.0, 0.0])
        t_r, _, _ = _hits_by_pixel(renderer, camera, T, "raster")
        t_c, _, _ = _hits_by_pixel(renderer, camera, T, "raycast")
        missed += int((np.isfinite(t_c) & ~np.isfinite(t_r)).sum())
    assert missed == 0


def test_a_wall_a_hair_in_front_of_the_lens_is_hit_as_by_a_ray_cast():
    near = np.array([[-1.0, -1.0, 5e-5], [1.0, -1.0, 5e-5], [0.0, 1.0, 5e-5]], np.float32)
    t, _, _ = first_hits(near, np.array([[0, 1, 2]]), np.eye(4), fx=50.0, fy=50.0, cx=47.5, cy=35.5, width=96, height=72)
    assert np.isfinite(t).all()
    np.testing.assert_allclose(t, 5e-5, rtol=1e-5)
