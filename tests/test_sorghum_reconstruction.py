"""The panicle reconstruction of Sec. 3.3: view selection, seed filters, mask shift, pose graph,
ablations, the ``sorghum run`` command and its bad-input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, StereoRig, invert_pose, look_at, make_pose, perturb_pose, transform_points
from phenoskel.sorghum.seed_points import SeedPointConfig, refine_in_region, seed_disparity_shift, seed_points
from phenoskel.sorghum.seed_registration import SeedRegistrationConfig, chain_poses, pose_graph_edges, register_views
from phenoskel.sorghum.shift_prior import average_pose, best_shift, project_mask, shift_prior
from phenoskel.sorghum.truth_checks import pose_errors, rigid_alignment, seed_centre_scatter, true_seed_ids
from phenoskel.sorghum.view_selection import ViewSelectionConfig, select_views


def _ring_poses(per_ring: int, heights=(0.05, 0.15), radius=0.34, start=0.3):
    angles = start + np.arange(per_ring) * 2 * np.pi / per_ring
    poses = np.array([look_at([radius * np.cos(a), radius * np.sin(a), z], [0, 0, z]) for z in heights for a in angles])
    names = [f"{ring}_{k:03d}" for ring in ("lower", "upper")[: len(heights)] for k in range(per_ring)]
    return names, poses


# --- view selection -----------------------------------------------------------------------


def test_double_ring_is_thinned_to_5cm_spacing():
    names, poses = _ring_poses(75)
    selection = select_views(names, poses)
    assert [len(r) for r in selection.rings] == [43, 43] and all(selection.closed) and not selection.gaps
    kept = poses[selection.indices][:, :3, 3]
    steps = np.linalg.norm(np.diff(kept[selection.rings[0]], axis=0), axis=1)
    assert 0.028 < steps.min() and steps.max() < 0.06  # the next stop or every other one (2.85 cm apart) ...
    assert np.mean(steps) == pytest.approx(2 * np.pi * 0.34 / 43, rel=0.02)  # ... 5 cm apart on average
    np.testing.assert_allclose(selection.axis, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(selection.radius, [0.34, 0.34], atol=1e-9)
    again = select_views([names[i] for i in selection.indices], poses[selection.indices])
    assert len(again.indices) == len(selection.indices)  # selecting the kept views keeps them all


def test_rings_found_by_height_without_ring_names():
    names, poses = _ring_poses(20)
    selection = select_views([f"img{k:04d}" for k in range(40)], poses)
    assert selection.ring_names == ["lower", "upper"] and [len(r) for r in selection.rings] == [20, 20]


def test_ring_with_a_gap_is_an_open_arc():
    names, poses = _ring_poses(40)
    keep = [k for k in range(80) if not 10 <= k % 40 < 18]  # 8 stops missing on each ring
    selection = select_views([names[k] for k in keep], poses[keep])
    assert selection.closed == [False, False] and len(selection.gaps) == 2
    first = names[keep[selection.indices[selection.rings[0][0]]]]
    assert first == "lower_018"  # the arc starts after the gap
    edges = pose_graph_edges(selection.rings, selection.closed, selection.angles)
    assert not any(e.kind == "loop" for e in edges)


def test_view_selection_errors():
    names, poses = _ring_poses(6)
    keep = [0, 1, *range(6, 12)]  # two views left on the lower ring
    with pytest.raises(ValueError, match="ring 'lower' has 2 views; at least 3 are needed"):
        select_views([names[k] for k in keep], poses[keep])
    with pytest.raises(ValueError, match="optical axes are all parallel"):
        select_views(["a_0", "a_1", "a_2"], np.stack([make_pose(np.eye(3), [x, 0, 0]) for x in range(3)]))
    with pytest.raises(ValueError, match="spacing"):
        ViewSelectionConfig(spacing=0)


# --- seed filters ---------------------------------------------------------------------------


def _flat_view(size=(60, 80), disparity=20.0):
    rig = StereoRig(PinholeCamera.from_fov(width=size[1], height=size[0], hfov_deg=40), baseline=0.05)
    return rig, np.full(size, disparity), np.ones(size, bool)


def test_seed_dropped_when_more_than_its_share_of_pixels_lack_disparity():
    rig, disparity, valid = _flat_view()
    labels = np.zeros((60, 80), int)
    labels[5:15, 5:15] = 1  # 100 px each
    labels[5:15, 30:40] = 2
    labels[30:40, 5:15] = 3
    valid[5, 5:15] = False  # seed 1: 10 % invalid
    valid[5:7, 30:38] = False
    valid[7, 30:31] = False  # seed 2: 17 % invalid
    valid[30, 5:15] = False
    valid[31, 5:10] = False  # seed 3: exactly 15 %: kept
    thesis = SeedPointConfig(max_invalid_share=0.15)
    seeds = seed_points(labels, np.array([0.9, 0.9, 0.3]), disparity, valid, rig, config=thesis)
    assert seeds.ids.tolist() == [1, 3] and seeds.dropped["invalid_disparity"] == 1
    assert seeds.landmark.tolist() == [True, False]  # seed 3's confidence is below min_confidence
    assert seeds.detected == 3
    valid[8:10, 30:40] = False  # seed 2: 17 + 20 = 37 % invalid, over the default 35 %
    assert seed_points(labels, np.ones(3), disparity, valid, rig).ids.tolist() == [1, 3]
    valid[8:10, 30:40] = True  # 17 % again: the default keeps it
    assert seed_points(labels, np.ones(3), disparity, valid, rig).ids.tolist() == [1, 2, 3]


def _three_seeds():
    """A flat view with three 10 x 10 px seeds (ids 1-3)."""
    rig, disparity, valid = _flat_view()
    labels = np.zeros((60, 80), int)
    labels[10:20, 10:20] = 1
    labels[10:20, 40:50] = 2
    labels[35:45, 10:20] = 3
    return rig, disparity, valid, labels


def test_seed_dropped_when_the_radius_filter_removes_more_than_its_share():
    rig, disparity, valid, labels = _three_seeds()
    disparity[10:12, 40:48] = 12.0  # seed 2: 16 of 100 points fly off the surface (a depth edge)
    disparity[35, 10:20] = 12.0  # seed 3: 10 points fly off: kept, without them
    thesis = SeedPointConfig(max_outlier_share=0.15, landmark_max_outlier_share=None)
    seeds = seed_points(labels, np.ones(3), disparity, valid, rig, config=thesis)
    assert seeds.ids.tolist() == [1, 3] and seeds.dropped["outliers"] == 1
    assert (seeds.point_seed == 3).sum() == 90
    # the default counts seed 2 (16 % <= 25 %), but keeps the thesis's 15 % for the landmarks
    seeds = seed_points(labels, np.ones(3), disparity, valid, rig)
    assert seeds.ids.tolist() == [1, 2, 3] and seeds.landmark.tolist() == [True, False, True]
    disparity[14:20:2, 40:50:2] = 12.0  # seed 2: 15 more stray points, 31 % off: over the default's 25 %
    assert seed_points(labels, np.ones(3), disparity, valid, rig).ids.tolist() == [1, 3]
    off = SeedPointConfig(outlier_min_share=0.0)
    assert seed_points(labels, np.ones(3), disparity, valid, rig, config=off).ids.tolist() == [1, 2, 3]


def test_landmarks_can_pass_stricter_filters_than_the_counted_seeds():
    rig, disparity, valid, labels = _three_seeds()
    disparity[10:12, 40:48] = 12.0  # seed 2: 16 % of its points fly off
    valid[35:37, 10:20] = False  # seed 3: 20 % without disparity
    loose = SeedPointConfig(max_outlier_share=0.25, landmark_max_outlier_share=None)
    seeds = seed_points(labels, np.ones(3), disparity, valid, rig, config=loose)
    assert seeds.ids.tolist() == [1, 2, 3] and seeds.landmark.tolist() == [True, True, True]
    strict = SeedPointConfig(max_outlier_share=0.25, landmark_max_outlier_share=0.15, landmark_max_invalid_share=0.15)
    seeds = seed_points(labels, np.ones(3), disparity, valid, rig, config=strict)
    assert seeds.ids.tolist() == [1, 2, 3] and seeds.landmark.tolist() == [True, False, False]
    assert len(seeds.landmark_points) == 100
    with pytest.raises(ValueError, match="landmark_max_outlier_share"):
        SeedPointConfig(landmark_max_outlier_share=1.5)
    with pytest.raises(ValueError, match="landmarks are counted seeds"):
        SeedPointConfig(max_invalid_share=0.2, landmark_max_invalid_share=0.3)


def test_seed_centre_is_the_median_of_its_points():
    rig, disparity, valid = _flat_view()
    labels = np.zeros((60, 80), int)
    labels[20:31, 30:41] = 1
    disparity[20:31, 30:41] = 25.0
    disparity[20, 30] = 24.5  # one point a little off moves a mean, not the median
    thesis = SeedPointConfig(outlier_min_share=0.0, centre_depth=0.0)
    seeds = seed_points(labels, np.ones(1), disparity, valid, rig, config=thesis)
    expected = rig.camera.backproject(np.array([[35.0, 25.0]]), np.array([rig.disparity_to_depth(25.0)]))[0]
    np.testing.assert_allclose(seeds.centres[0], expected, atol=1e-12)
    # the default moves the centre behind the seen face, along the view ray (the camera is the origin)
    behind = seed_points(labels, np.ones(1), disparity, valid, rig, config=SeedPointConfig(outlier_min_share=0.0)).centres[0]
    depth = SeedPointConfig().centre_depth
    np.testing.assert_allclose(np.linalg.norm(behind) - np.linalg.norm(expected), depth, atol=1e-12)
    np.testing.assert_allclose(np.cross(behind, expected), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="centre_depth"):
        SeedPointConfig(centre_depth=-0.001)


def test_seed_diameter_is_the_mask_circle_at_the_seed_depth():
    rig, disparity, valid = _flat_view()
    labels = np.zeros((60, 80), int)
    labels[20:30, 30:40] = 1  # 100 px, of which 10 without disparity: the mask still counts them
    labels[40:45, 10:15] = 2  # 25 px, twice as far
    disparity[40:45, 10:15] = 10.0
    valid[20, 30:40] = False
    seeds = seed_points(labels, np.ones(2), disparity, valid, rig, config=SeedPointConfig(outlier_min_share=0.0))
    metres_per_px = rig.disparity_to_depth(np.array([20.0, 10.0])) / rig.camera.fx
    np.testing.assert_allclose(seeds.diameters, 2 * np.sqrt(np.array([100, 25]) / np.pi) * metres_per_px)
    assert seeds.diameters[0] == pytest.approx(seeds.diameters[1])  # half the side at twice the depth


def test_seed_points_edge_cases():
    rig, disparity, valid = _flat_view()
    empty = seed_points(np.zeros((60, 80), int), np.zeros(0), disparity, valid, rig)
    assert empty.detected == 0 and len(empty.ids) == 0 and empty.centres.shape == (0, 3)
    single = np.zeros((60, 80), int)
    single[30, 40] = 1  # one pixel: an isolated point, and too few points for a centre
    assert seed_points(single, np.ones(1), disparity, valid, rig).dropped["outliers"] == 1
    no_filter = SeedPointConfig(outlier_min_share=0.0)
    assert seed_points(single, np.ones(1), disparity, valid, rig, config=no_filter).dropped["too_few_points"] == 1
    with pytest.raises(ValueError, match="one \\(H, W\\) shape"):
        seed_points(np.zeros((3, 3), int), np.zeros(0), disparity, valid, rig)
    with pytest.raises(ValueError, match="confidences"):
        seed_points(single, np.zeros(0), disparity, valid, rig)


def test_view_disparity_shift_is_the_median_refinement_of_the_seeds_inner_pixels():
    labels = np.zeros((30, 40), int)
    labels[2:14, 2:14] = 1  # 8 x 8 inner pixels
    labels[2:14, 14:26] = 2  # touches seed 1; 8 x 8 inner pixels
    labels[2:8, 30:38] = 4  # 2 x 4 inner pixels
    labels[20:23, 30:33] = 3  # too small for a 5 x 5 inner pixel
    disparity = np.full((30, 40), 50.0, np.float32)
    valid = np.ones((30, 40), bool)
    refined = disparity.copy()
    refined[labels == 1] += 0.2
    refined[labels == 2] += 0.3
    refined[labels == 4] -= 1.0
    refined[2:14, 2] += 0.9  # a rim column of seed 1 strays: not an inner pixel
    refined[labels == 3] += 5.0  # nor is any pixel of seed 3
    refined[labels == 0] += 0.7  # nor the background
    assert seed_disparity_shift(labels, disparity, valid, refined) == pytest.approx(0.2, abs=1e-5)  # 64 at 0.2, 64 at 0.3, 8 at -1
    refined[4:12, 16:24] = 50.0 + 0.25  # seed 2's inner pixels now move by 0.25: the median is theirs
    invalid = valid.copy()
    invalid[4:12, 4:12] = False  # seed 1's inner pixels lack disparity and do not count
    assert seed_disparity_shift(labels, disparity, invalid, refined) == pytest.approx(0.25, abs=1e-5)


def test_view_disparity_shift_edge_cases():
    disparity = np.full((10, 10), 20.0, np.float32)
    valid = np.ones((10, 10), bool)
    assert seed_disparity_shift(np.zeros((10, 10), int), disparity, valid, disparity + 1) == 0.0  # no seeds
    tiny = np.zeros((10, 10), int)
    tiny[4, 4] = 1  # no seed has an inner pixel
    assert seed_disparity_shift(tiny, disparity, valid, disparity + 1) == 0.0
    empty = np.zeros((0, 0))
    assert seed_disparity_shift(empty.astype(int), empty, empty.astype(bool), empty) == 0.0
    with pytest.raises(ValueError, match="one \\(H, W\\) shape"):
        seed_disparity_shift(tiny, disparity[:5], valid, disparity)


def test_refine_in_region_recovers_a_sub_pixel_shift_inside_the_region_only():
    import cv2

    rng = np.random.default_rng(3)
    left = cv2.GaussianBlur(rng.integers(0, 255, (60, 120)).astype(np.uint8), (0, 0), 1.5)
    right = cv2.warpAffine(left, np.float32([[1, 0, -10.3], [0, 1, 0]]), (120, 60))  # disparity 10.3 px
    disparity = np.full((60, 120), 10.0, np.float32)
    valid = np.ones((60, 120), bool)
    region = (10, 50, 40, 100)
    refined = refine_in_region(left, right, region, disparity, valid, iterations=2, window=5)
    assert abs(np.median(refined[15:45, 45:95]) - 10.3) < 0.05
    outside = np.ones((60, 120), bool)
    outside[10:50, 40:100] = False
    assert (refined[outside] == 10.0).all()
    np.testing.assert_array_equal(refine_in_region(left, right, region, disparity, valid, iterations=0), disparity)
    np.testing.assert_array_equal(refine_in_region(left, right, (0, 0, 0, 0), disparity, valid), disparity)


# --- mask shift -------------------------------------------------------------------------------


def test_best_shift_recovers_a_known_pixel_offset():
    rng = np.random.default_rng(0)
    a = np.zeros((200, 160), bool)
    for r, c in rng.integers(20, 140, size=(40, 2)):
        a[r:r + 6, c:c + 5] = True
    b = np.roll(a, (-4, 7), axis=(0, 1))  # b is a moved up 4 and right 7
    found = best_shift(a, b, max_shift_px=10)
    np.testing.assert_allclose(found.shift, [-7, 4], atol=1e-9)
    assert found.iou == pytest.approx(1.0) and found.iou_unshifted < 0.5 and not found.at_limit
    assert best_shift(a, np.zeros_like(a), max_shift_px=3).iou == 0.0
    with pytest.raises(ValueError):
        best_shift(a, b[:10], max_shift_px=3)


def test_shift_prior_turns_the_pixel_shift_into_the_missing_translation():
    rng = np.random.default_rng(1)
    camera = PinholeCamera.from_fov(width=320, height=240, hfov_deg=58)
    T_a = look_at([0.34, 0.0, 0.1], [0, 0, 0.1])
    T_b = look_at([0.34 * np.cos(0.15), 0.34 * np.sin(0.15), 0.1], [0, 0, 0.1])
    seeds = np.column_stack([np.full(150, 0.04), rng.uniform(-0.03, 0.03, 150), rng.uniform(0.07, 0.13, 150)])
    world = (seeds[:, None, :] + rng.normal(0, 0.0007, (150, 40, 3)) * [0, 1, 1]).reshape(-1, 3)  # seeds facing the ring
    error = make_pose(np.eye(3), [0.0, 0.002, 0.0])  # view b's prior is 2 mm off along the image's rows
    points_a = transform_points(invert_pose(T_a), world)
    points_b = transform_points(invert_pose(T_b @ error), world)
    result = shift_prior(points_a, points_b, T_a, T_b, camera)
    assert result.used and result.iou_after > result.iou_before
    corrected = result.correction @ T_b
    moved = transform_points(corrected, points_b)
    assert np.median(np.linalg.norm(moved - world, axis=1)) < 0.0006  # 2 mm off before
    assert np.median(np.linalg.norm(transform_points(T_b, points_b) - world, axis=1)) > 0.0018


def test_average_pose_is_halfway():
    T_a = look_at([0.3, 0, 0], [0, 0, 0])
    T_b = look_at([0, 0.3, 0], [0, 0, 0])
    mid = average_pose(T_a, T_b)
    np.testing.assert_allclose(mid[:3, 3], [0.15, 0.15, 0])
    expected = look_at([0.3 * np.cos(np.pi / 4), 0.3 * np.sin(np.pi / 4), 0], [0, 0, 0])
    np.testing.assert_allclose(mid[:3, :3], expected[:3, :3], atol=1e-9)


def test_project_mask_of_nothing():
    camera = PinholeCamera.from_fov(width=40, height=30, hfov_deg=50)
    mask, depth = project_mask(np.zeros((0, 3)), np.eye(4), camera)
    assert not mask.any() and np.isnan(depth)


@pytest.mark.parametrize("splat_px", [1, 2])
def test_project_mask_splats_each_point_into_a_square_also_at_the_image_edge(splat_px):
    camera = PinholeCamera.from_fov(width=40, height=30, hfov_deg=50)
    pixels = np.array([[0, 0], [39, 29], [20, 15], [21, 15], [5, 28]], float)  # corners, neighbours, an edge
    mask, depth = project_mask(camera.backproject(pixels, np.full(len(pixels), 0.5)), np.eye(4), camera, splat_px=splat_px)
    expected = np.zeros((30, 40), bool)
    for col, row in pixels.astype(int):
        expected[max(row - splat_px, 0):row + splat_px + 1, max(col - splat_px, 0):col + splat_px + 1] = True
    assert np.array_equal(mask, expected) and depth == pytest.approx(0.5)


# --- pose graph -------------------------------------------------------------------------------


def _seed_panicle(rng, count=900):
    """Seed blobs on a cylinder (radius 3 cm, 20 cm tall): points and their outward normals."""
    angle = rng.uniform(0, 2 * np.pi, count)
    height = rng.uniform(0.0, 0.2, count)
    centres = np.column_stack([0.03 * np.cos(angle), 0.03 * np.sin(angle), height])
    normals = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(count)])
    points = centres[:, None] + rng.normal(0, 0.0009, (count, 20, 3))
    return points.reshape(-1, 3), np.repeat(normals, 20, axis=0)


def _ring_views(rng, truth, points, normals, noise=0.0001):
    views = []
    for T in truth:
        facing = (normals * (T[:3, 3] - points)).sum(axis=1) > 0.1  # the seeds on the camera's side
        camera_points = transform_points(invert_pose(T), points[facing])
        views.append(camera_points + rng.normal(0, noise, camera_points.shape))
    return views


def _hand_eye_priors(rng, truth, translation=0.002, rotation=0.003):
    hand_eye = perturb_pose(np.eye(4), rotation_sigma=rotation, translation_sigma=translation, rng=rng)
    return np.array([T @ invert_pose(hand_eye) for T in truth])


def test_pose_graph_recovers_known_perturbations_of_a_double_ring():
    rng = np.random.default_rng(3)
    names, truth = _ring_poses(12, heights=(0.06, 0.14))
    points, normals = _seed_panicle(rng, 700)
    views = _ring_views(rng, truth, points, normals)
    priors = _hand_eye_priors(rng, truth)
    selection = select_views(names, priors, keep_all=True)
    edges = pose_graph_edges(selection.rings, selection.closed, selection.angles)
    order = selection.indices
    config = SeedRegistrationConfig(ring_neighbours=1, between_neighbours=1)
    edges = pose_graph_edges(selection.rings, selection.closed, selection.angles, ring_neighbours=1, between_neighbours=1)
    result = register_views([views[i] for i in order], priors[order], edges, config=config)
    before = pose_errors(priors[order], truth[order])
    after = pose_errors(result.poses, truth[order])
    assert before["translation_mm_median"] > 1.0
    assert after["translation_mm_median"] < 0.25 and after["rotation_mrad_median"] < 1.0
    assert result.registered.all() and result.optimised
    summary = result.summary()
    assert summary["edges_loop"] == 2 and summary["edges_between"] == 12
    chained = register_views([views[i] for i in order], priors[order], edges, config=config, optimise=False)
    assert not chained.optimised
    assert pose_errors(chained.poses, truth[order])["translation_mm_median"] < before["translation_mm_median"]


def _small_ring(seed=3):
    rng = np.random.default_rng(seed)
    names, truth = _ring_poses(12, heights=(0.06, 0.14))
    points, normals = _seed_panicle(rng, 700)
    views = _ring_views(rng, truth, points, normals)
    priors = _hand_eye_priors(rng, truth)
    selection = select_views(names, priors, keep_all=True)
    order = selection.indices
    edges = pose_graph_edges(selection.rings, selection.closed, selection.angles, ring_neighbours=1, between_neighbours=1)
    return [views[i] for i in order], priors[order], truth[order], edges


def test_pairwise_results_are_reused_and_only_the_graph_runs():
    views, priors, _, edges = _small_ring()
    config = SeedRegistrationConfig(ring_neighbours=1, between_neighbours=1)
    first = register_views(views, priors, edges, config=config)
    empty = [np.zeros((0, 3))] * len(views)  # the points are not looked at again
    again = register_views(empty, priors, edges, config=config, pairwise=first.edges)
    np.testing.assert_allclose(again.poses, first.poses, atol=1e-12)
    assert again.edges is not first.edges and again.edges[0] is not first.edges[0]
    assert set(first.seconds) == {"pairwise_icp", "pose_graph"}
    assert again.seconds["pairwise_icp"][0] < first.seconds["pairwise_icp"][0]
    with pytest.raises(ValueError, match="not for the given edges"):
        register_views(views, priors, edges[:-1], config=config, pairwise=first.edges)


def test_edges_on_two_threads_give_the_poses_of_one(monkeypatch):
    import phenoskel.threads

    views, priors, _, edges = _small_ring()
    config = SeedRegistrationConfig(ring_neighbours=1, between_neighbours=1)
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(phenoskel.threads, "threads_in_use", lambda threads=threads: threads)
        runs[threads] = register_views(views, priors, edges, config=config)
    assert [e.edge for e in runs[2].edges] == [e.edge for e in runs[1].edges]  # in the edges' order
    np.testing.assert_allclose([e.transformation for e in runs[2].edges], [e.transformation for e in runs[1].edges], atol=1e-12)
    np.testing.assert_allclose(runs[2].poses, runs[1].poses, atol=1e-9)


def test_an_edge_counts_by_its_share_of_partnered_points_or_by_their_number():
    views, priors, _, edges = _small_ring()
    common = dict(ring_neighbours=1, between_neighbours=1, min_fitness=1.0)  # only edges whose every point has a partner
    by_share = register_views(views, priors, edges, config=SeedRegistrationConfig(**common, min_inliers=10**9))
    assert all(e.accepted == (e.fitness >= 1.0) for e in by_share.edges) and not all(e.accepted for e in by_share.edges)
    by_count = register_views(views, priors, edges, config=SeedRegistrationConfig(**common, min_inliers=3), pairwise=None)
    assert all(e.accepted for e in by_count.edges) and by_count.registered.all()
    assert all(0 < e.inliers <= len(views[e.edge.source]) for e in by_count.edges)
    assert by_count.edges[0].to_dict()["inliers"] == by_count.edges[0].inliers
    with pytest.raises(ValueError, match="min_inliers"):
        SeedRegistrationConfig(min_inliers=0)


def test_kinematic_prior_edges_pull_the_graph_to_the_priors():
    views, priors, truth, edges = _small_ring()
    config = SeedRegistrationConfig(ring_neighbours=1, between_neighbours=1)
    plain = register_views(views, priors, edges, config=config)
    # a very heavy prior: the registered poses keep the priors' relative poses
    heavy = register_views(views, priors, edges, config=SeedRegistrationConfig(
        ring_neighbours=1, between_neighbours=1, prior_weight=1e3), pairwise=plain.edges)
    relative = [invert_pose(heavy.poses[0]) @ T for T in heavy.poses]
    np.testing.assert_allclose(relative, [invert_pose(priors[0]) @ T for T in priors], atol=1e-5)
    # prior weight 0 is the plain graph, and no ring edge is ever marked pruned
    zero = register_views(views, priors, edges, config=config, pairwise=plain.edges)
    np.testing.assert_allclose(zero.poses, plain.poses, atol=1e-12)
    assert not any(e.pruned for e in heavy.edges if e.edge.kind == "ring")
    with pytest.raises(ValueError, match="prior_weight"):
        SeedRegistrationConfig(prior_weight=-1.0)
    with pytest.raises(ValueError, match="prior sigmas"):
        SeedRegistrationConfig(prior_translation_sigma=0.0)


def test_views_without_seeds_keep_their_corrected_prior():
    rng = np.random.default_rng(4)
    names, truth = _ring_poses(12, heights=(0.1,))
    points, normals = _seed_panicle(rng, 600)
    views = _ring_views(rng, truth, points, normals)
    views[5] = np.zeros((0, 3))
    priors = _hand_eye_priors(rng, truth)
    selection = select_views(names, priors, keep_all=True)
    edges = pose_graph_edges(selection.rings, selection.closed, selection.angles)
    result = register_views(views, priors, edges)
    assert not result.registered[5] and result.registered.sum() == 11
    assert not any(e.accepted for e in result.edges if 5 in (e.edge.source, e.edge.target))
    np.testing.assert_allclose(result.poses[5], result.poses[4] @ invert_pose(priors[4]) @ priors[5])


def test_chain_poses_walks_the_ring_edges():
    from phenoskel.sorghum.seed_registration import Edge, EdgeResult

    step = make_pose(np.eye(3), [0.01, 0, 0])
    priors = np.stack([np.eye(4)] * 3)
    results = [EdgeResult(Edge(0, 1, "ring"), invert_pose(step), 1.0, 0.0, True),
               EdgeResult(Edge(1, 2, "ring"), invert_pose(step), 1.0, 0.0, True)]
    poses = chain_poses(priors, results, np.arange(3), 0)
    np.testing.assert_allclose(poses[2][:3, 3], [0.02, 0, 0])


# --- truth checks -------------------------------------------------------------------------------


def test_pose_errors_ignore_one_rigid_motion_of_the_whole_set():
    _, truth = _ring_poses(10)
    motion = make_pose(perturb_pose(np.eye(4), rotation_sigma=0.05, translation_sigma=0.0, rng=np.random.default_rng(0))[:3, :3],
                       [0.01, -0.02, 0.005])
    moved = np.array([motion @ T for T in truth])
    np.testing.assert_allclose(rigid_alignment(moved, truth) @ motion, np.eye(4), atol=1e-9)
    errors = pose_errors(moved, truth)
    assert errors["translation_mm_max"] < 1e-6 and errors["rotation_mrad_max"] < 1e-6
    one_off = moved.copy()
    one_off[3, :3, 3] += [0.001, 0, 0]
    assert pose_errors(one_off, truth)["translation_mm_max"] == pytest.approx(1.0, abs=0.15)


def test_pose_errors_separate_an_offset_shared_in_every_camera_frame():
    _, truth = _ring_poses(10)
    backed = truth.copy()
    for T in backed:  # every camera 0.4 mm back along its own axis (a depth bias of every view)
        T[:3, 3] -= 0.0004 * T[:3, 2]
    backed[3, :3, 3] += 0.0003 * backed[3, :3, 0]  # and one view 0.3 mm to its right
    errors = pose_errors(backed, truth)
    assert errors["translation_mm_median"] == pytest.approx(0.4, abs=0.01)
    np.testing.assert_allclose(errors["camera_offset_mm"], [0.3 / len(truth), 0, -0.4], atol=2e-3)
    assert errors["translation_mm_median_less_offset"] == pytest.approx(0.03, abs=0.01)


def test_true_seed_ids_and_scatter():
    labels = np.zeros((20, 20), int)
    truth = np.zeros((20, 20), int)
    labels[0:4, 0:4], truth[0:4, 0:3], truth[0:4, 3] = 1, 7, 8
    labels[10:14, 10:14], truth[10:12, 10:14] = 2, 9  # half of it: matched
    labels[18, 18] = 3  # nothing true under it
    assert true_seed_ids(labels, truth, np.array([1, 2, 3])).tolist() == [7, 9, 0]
    centres = [np.array([[0, 0, 0.0], [1, 1, 1]]), np.array([[0.002, 0, 0], [5, 5, 5]])]
    scatter = seed_centre_scatter(centres, [np.array([7, 0]), np.array([7, 3])])
    assert scatter["seeds"] == 1 and scatter["rms_mm_median"] == pytest.approx(1.0)


# --- the pipeline and its command ------------------------------------------------------------

TINY_VIEWS = 8  # per ring, 360 x 270: a few seconds to render, enough overlap for ICP


@pytest.fixture(scope="module")
def tiny_panicle(tmp_path_factory):
    from phenoskel.datasets import write_scan
    from phenoskel.synth.panicles import PanicleConfig, generate_panicle
    from phenoskel.synth.ring_rig import RingRigConfig, scan_panicle

    panicle = generate_panicle(PanicleConfig(species="dwarf_white", seed_count=400), seed=3)
    scan = scan_panicle(panicle, RingRigConfig(width=360, height=270, views_per_ring=TINY_VIEWS), seed=3, name="tiny")
    folder = write_scan(scan, tmp_path_factory.mktemp("panicle") / "tiny", contact_sheet=False)
    return scan, folder


@pytest.fixture(scope="module")
def ablation_results(tiny_panicle):
    from phenoskel.sorghum.pipeline import ABLATIONS, run_panicle

    scan, _ = tiny_panicle
    return {a: run_panicle(scan, _light_config(), ablation=a) for a in ABLATIONS}


def _light_config(**options):
    """Fewer edges and ICP scales than the defaults: the tests check the wiring, not the accuracy."""
    from phenoskel.registration import ICPConfig
    from phenoskel.sorghum.pipeline import SorghumConfig

    registration = SeedRegistrationConfig(icp=ICPConfig(max_correspondence_distance=0.002, max_iterations=15,
                                                        voxel_size=0.001, normal_radius=0.003, scales=(2.0, 1.0)),
                                          ring_neighbours=1, between_neighbours=1)
    return SorghumConfig(seeds="truth", figures=False, registration=registration, **options)


def test_each_ablation_changes_what_it_says(ablation_results):
    ours = ablation_results["none"]
    assert ours.registration.optimised and ours.shifts and ours.result["registration"]["points"] == "seed_landmarks"
    kinematics = ablation_results["kinematics"]
    np.testing.assert_array_equal(kinematics.poses, kinematics.poses_prior)
    assert kinematics.registration is None and not kinematics.shifts
    no_shift = ablation_results["no-shift"]
    assert not no_shift.shifts and no_shift.registration.optimised
    assert not np.allclose(no_shift.poses, ours.poses)
    no_opt = ablation_results["no-final-opt"]
    assert not no_opt.registration.optimised and no_opt.shifts
    full = ablation_results["full-cloud-icp"]
    assert full.result["registration"]["points"] == "full_cloud"
    assert full.result["registration"]["points_per_view_median"] > ours.result["registration"]["points_per_view_median"]
    for name, result in ablation_results.items():
        assert result.ablation == name and result.result["ablation"] == name
        np.testing.assert_allclose(result.poses[0], result.poses_prior[0], atol=1e-12)  # the first view is the gauge


def test_one_prepared_scan_serves_every_ablation(tiny_panicle, ablation_results):
    import dataclasses

    from phenoskel.sorghum.pipeline import prepare_panicle, reconstruct_panicle

    scan, _ = tiny_panicle
    prepared = prepare_panicle(scan, _light_config())
    ours = reconstruct_panicle(prepared)
    np.testing.assert_allclose(ours.poses, ablation_results["none"].poses, atol=1e-9)  # as run_panicle
    assert {"segmentation", "stereo", "pairwise_icp", "pose_graph"} <= set(ours.cpu_timings)
    assert ours.result["timings_cpu"]["total"] > 0 and "timings_reused" not in ours.result
    chained = reconstruct_panicle(prepared, ablation="no-final-opt", reuse=ours)  # ours's shifts and ICP
    assert chained.result["timings_reused"] == ["pairwise_icp", "shift_prior"]
    np.testing.assert_allclose(chained.poses, ablation_results["no-final-opt"].poses, atol=1e-9)
    full = reconstruct_panicle(prepared, ablation="full-cloud-icp", reuse=ours)  # other points: own ICP, shared shifts
    assert full.result["timings_reused"] == ["shift_prior"]
    np.testing.assert_allclose(full.poses, ablation_results["full-cloud-icp"].poses, atol=1e-9)
    no_shift = reconstruct_panicle(prepared, ablation="no-shift", reuse=ours)  # other starts: nothing shared
    assert "timings_reused" not in no_shift.result
    other = dataclasses.replace(prepared.config, views=dataclasses.replace(prepared.config.views, spacing=0.2))
    with pytest.raises(ValueError, match="differs from the prepared scan's in views"):
        reconstruct_panicle(prepared, other)


def test_result_holds_what_the_metrics_and_counting_need(ablation_results, tiny_panicle):
    result = ablation_results["none"]
    scan, _ = tiny_panicle
    assert len(result.view_names) == 2 * TINY_VIEWS == len(result.views) == len(result.seed_centres)
    assert result.seeds_source == "truth"
    for view, centres, ids, confidence in zip(result.views, result.seed_centres, result.seed_ids, result.seed_confidence):
        assert view.labels.dtype == np.uint16 and view.labels.shape == scan.frames[0].left.shape[:2]
        assert centres.shape == (len(ids), 3) and len(confidence) == len(ids)
        assert set(ids.tolist()) <= set(np.unique(view.labels).tolist())
    assert len(result.cloud) > 1000 and result.cloud.colors is not None
    assert len(result.seed_cloud) > 100 and {"view", "seed"} <= set(result.seed_cloud.attributes)
    truth = result.result["truth"]
    for key in ("pose_error_mm_median", "rotation_mrad_median", "per_view", "seed_scatter_mm_median",
                "pose_error_mm_median_less_offset"):
        assert key in truth
    assert set(truth["pose_offset_camera_mm"]) == {"x", "y", "z"}
    assert set(truth["per_view"]) == set(result.view_names)
    assert truth["seeds_matched_to_truth"] > 0.9 * truth["seeds_kept"]  # truth masks map to themselves
    stereo = result.result["stereo"]
    assert set(stereo["per_view"]) == set(result.view_names)
    shifts = [v["disparity_shift_px"] for v in stereo["per_view"].values()]
    assert stereo["disparity_shift_px_median"] == pytest.approx(np.median(shifts), abs=1e-4)
    assert all(abs(s) < 1.0 for s in shifts)  # a refinement step moves a pixel by at most 1 px
    for stage in ("selection", "segmentation", "stereo", "seed_points", "shift_prior", "registration", "fusion", "total"):
        assert stage in result.timings


def _cli(args):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    return CliRunner().invoke(app, args)


def test_cli_run_end_to_end(tiny_panicle, tmp_path):
    _, folder = tiny_panicle
    out = tmp_path / "result"
    result = _cli(["sorghum", "run", str(folder), "--out", str(out), "--seeds", "truth"])
    assert result.exit_code == 0, result.output
    assert "pose error vs truth" in result.output
    data = json.loads((out / "result.json").read_text())
    assert data["seeds"] == "truth" and data["ablation"] == "none"
    assert "seed_scale" not in data  # only the network runs at an enlargement
    for key in ("pose_error_mm_median", "rotation_mrad_median", "per_view"):
        assert key in data["truth"]
    assert {"load", "stereo", "registration", "counting", "metric", "total"} <= set(data["timings"])
    assert json.loads((out / "timings.json").read_text()) == pytest.approx(data["timings"], abs=1e-3)
    assert data["seed_count"] > 0 and data["counting"]["centres"] >= data["seed_count"]
    assert np.isfinite(data["ab_mse"]) and np.isfinite(data["ab_ssim"]) and data["metric"]["seeds_used"] > 0
    assert 0.005 < data["seed_packing"] < 0.5  # share of the sites' hull the seeds fill
    truth = data["truth"]
    assert 0 < truth["visible_seeds"] <= truth["total_seeds"]
    assert 0.0 <= truth["site_precision"] <= 1.0 and 0.0 <= truth["site_recall"] <= 1.0
    assert sum(truth["misses"].values()) == truth["total_seeds"] - round(truth["site_recall"] * truth["total_seeds"])
    for name in ("seed_sites.ply", "clouds/panicle.ply", "clouds/seeds.ply", "seed_centres.csv", "registration.json", "config.json",
                 "figures/pose_error.png", "figures/seed_scatter.png", "masks/lower_000.png", ".phenoskel.json"):
        assert (out / name).is_file(), name
    from phenoskel.pointcloud import read_cloud

    assert len(read_cloud(out / "clouds" / "panicle.ply")) > 1000
    manifest = json.loads((out / ".phenoskel.json").read_text())
    assert manifest["command"] == "sorghum run" and manifest["settings"]["seeds"] == "truth"
    settings = tmp_path / "sorghum.yaml"  # the file sets the ablation; --seeds on the command line wins over its seeds
    settings.write_text("seeds: baseline\nablation: kinematics\nfigures: false\n")
    again = _cli(["sorghum", "run", str(folder), "--out", str(out), "--seeds", "truth", "--config", str(settings)])
    assert again.exit_code == 0, again.output
    data = json.loads((out / "result.json").read_text())
    assert data["ablation"] == "kinematics" and data["seeds"] == "truth"
    used = json.loads((out / "config.json").read_text())  # the config used, beside the result
    assert (used["ablation"], used["seeds"], used["figures"]) == ("kinematics", "truth", False)
    assert not (out / "figures" / "pose_error.png").exists()


def _one_line_error(result, *words):
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("phenoskel: error:") and "Traceback" not in result.output, result.output
    for word in words:
        assert word in lines[0], lines[0]


def test_cli_bad_inputs_exit_2_with_one_line(tiny_panicle, tmp_path):
    import shutil

    from _vine_scan import tiny_scan_folder

    _, folder = tiny_panicle
    vine = tiny_scan_folder(tmp_path)
    _one_line_error(_cli(["sorghum", "run", str(vine), "--out", str(tmp_path / "a")]), "vine scan", "panicle")
    _one_line_error(_cli(["sorghum", "run", str(folder), "--out", str(tmp_path / "b"), "--ablation", "nope"]), "--ablation")
    _one_line_error(_cli(["sorghum", "run", str(folder), "--out", str(tmp_path / "c"), "--seeds", "nope"]), "--seeds")
    _one_line_error(_cli(["sorghum", "run", str(tmp_path / "missing"), "--out", str(tmp_path / "d")]), "not found")
    bent = tmp_path / "bent"
    shutil.copytree(folder, bent)
    pose = bent / "frames" / "lower_003" / "pose_prior.json"
    matrix = np.array(json.loads(pose.read_text())["T_world_cam"])
    matrix[:3, :3] *= 1.2  # not a rotation
    pose.write_text(json.dumps({"T_world_cam": matrix.tolist()}))
    _one_line_error(_cli(["sorghum", "run", str(bent), "--out", str(tmp_path / "e")]), "pose_prior.json", "not a rigid transform")
    empty = tmp_path / "empty"
    shutil.copytree(folder, empty)
    from phenoskel.datasets.io import write_png

    for frame in (empty / "frames").iterdir():
        write_png(frame / "instance.png", np.zeros((270, 360), np.uint16))
    _one_line_error(_cli(["sorghum", "run", str(empty), "--out", str(tmp_path / "f"), "--seeds", "truth"]),
                    "no seeds found")
    assert not any((tmp_path / n).exists() for n in "abcdef")


def test_cli_seed_model_missing_is_a_clear_error(tiny_panicle, tmp_path):
    _, folder = tiny_panicle
    result = _cli(["sorghum", "run", str(folder), "--out", str(tmp_path / "r"), "--seeds", "model",
                   "--checkpoint", str(tmp_path / "nothing.pt")])
    _one_line_error(result, "nothing.pt", "does not exist")


@pytest.mark.parametrize("width, given, expected", [(720, None, 2.0), (1440, None, 1.0), (720, 1.0, 1.0), (1440, 1.5, 1.5)])
def test_seed_network_sees_seeds_at_its_training_scale(monkeypatch, width, given, expected):
    """Views narrower than the seed model's training views are enlarged before the network
    (the thesis camera at 720x540: 2x), unless seed_scale says otherwise."""
    import types

    from phenoskel.sorghum import pipeline, seed_eval

    seen = {}
    monkeypatch.setattr(seed_eval, "make_segmenter", lambda method, **kw: seen.update(kw) or (lambda image: None))
    scan = types.SimpleNamespace(name="p", frames=[types.SimpleNamespace(left=np.zeros((width * 3 // 4, width, 3), np.uint8))])
    _, source, scale = pipeline._segmenter(scan, pipeline.SorghumConfig(seeds="model", seed_scale=given), None)
    assert seen["scale"] == expected
    assert (source, scale) == ("model", expected)  # the factor result.json reports as seed_scale
    with pytest.raises(ValueError, match="seed_scale"):
        pipeline.SorghumConfig(seed_scale=0.0)


@pytest.mark.parametrize("given, expected", [(2, 2), (None, None), (4, 4)])
def test_seed_mirrors_reach_the_seed_network(monkeypatch, given, expected):
    """The pipeline averages the seed maps over two mirror images by default (half the time of
    the shipped model's four); None leaves the choice to the checkpoint (make_segmenter)."""
    import types

    from phenoskel.sorghum import pipeline, seed_eval

    seen = {}
    monkeypatch.setattr(seed_eval, "make_segmenter", lambda method, **kw: seen.update(kw) or (lambda image: None))
    scan = types.SimpleNamespace(name="p", frames=[types.SimpleNamespace(left=np.zeros((1080, 1440, 3), np.uint8))])
    pipeline._segmenter(scan, pipeline.SorghumConfig(seeds="model", seed_mirrors=given), None)
    assert seen["mirrors"] == expected
    assert pipeline.SorghumConfig().seed_mirrors == 2
    for bad in (3, True, 0, 2.0):
        with pytest.raises(ValueError, match="seed_mirrors must be 1, 2, 4 or None"):
            pipeline.SorghumConfig(seed_mirrors=bad)


def test_panicle_stereo_settings_reach_sgbm_and_bad_ones_are_refused():
    from phenoskel.sorghum.pipeline import StereoConfig, _sgbm

    rig = StereoRig(PinholeCamera.from_fov(width=320, height=240, hfov_deg=40), baseline=0.05)
    assert _sgbm(rig, StereoConfig()).block_size == 3
    sgbm = _sgbm(rig, StereoConfig(block_size=7))
    assert (sgbm.block_size, sgbm.speckle_window_size, sgbm.uniqueness_ratio) == (7, 20, 5)
    assert sgbm.min_disparity == int(np.floor(rig.depth_to_disparity(0.5)))  # the search spans 0.2-0.5 m
    assert sgbm.subpixel_iterations == 0  # SGBM's own fit; the refinement gives one shift per view (_shifted_disparity)
    for bad in ({"block_size": 4}, {"uniqueness_ratio": 101}, {"speckle_window_size": -1},
                {"seed_refine_iterations": -1}, {"seed_refine_window": 0}):
        with pytest.raises(ValueError, match="StereoConfig"):
            StereoConfig(**bad)
