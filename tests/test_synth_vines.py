"""Synthetic vines, the slider rig and ``phenoskel synth vines``: determinism, ground truth,
labels against geometry, pruning weight, resumable CLI. Tiny images throughout."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.datasets import read_dataset_table, read_scan
from phenoskel.geometry import transform_points
from phenoskel.synth.rig import SliderRigConfig, rig_views, scan_vine, slider_rig
from phenoskel.synth.vines import CANE, CANE_ID0, VineConfig, generate_vine, vine_centrelines

TINY = SliderRigConfig(width=160, height=134)


@pytest.fixture(scope="module")
def vine():
    return generate_vine(seed=7)


@pytest.fixture(scope="module")
def side_view(vine):
    """One rendered stereo pair from the middle of the slider, noise on, night."""
    config = SliderRigConfig(width=240, height=200, positions=1, slider_range=(0.0, 0.0))
    return scan_vine(vine, config, seed=1, lighting="night").frames[0]


def test_same_seed_same_vine_other_seed_other_vine(vine):
    again = generate_vine(seed=7)
    lines, radii = vine_centrelines(vine)
    lines2, radii2 = vine_centrelines(again)
    assert len(lines) == len(lines2)
    assert all(np.array_equal(a, b) for a, b in zip(lines, lines2))
    assert all(np.array_equal(a, b) for a, b in zip(radii, radii2))
    assert again.ground_truth.pruning_weight == vine.ground_truth.pruning_weight
    assert np.array_equal(again.scene.meshes[5].vertices, vine.scene.meshes[5].vertices)
    other = generate_vine(seed=8)
    assert other.ground_truth.pruning_weight_true != vine.ground_truth.pruning_weight_true


def test_bad_config_and_seed_raise():
    with pytest.raises(ValueError, match="vigour"):
        VineConfig(vigour=1.5)
    with pytest.raises(ValueError, match="seed"):
        generate_vine(seed=-1)
    with pytest.raises(ValueError, match="image size"):
        SliderRigConfig(width=4, height=4)


def test_vigour_drives_cane_count_length_and_weight():
    weak = generate_vine(VineConfig(vigour=0.1, neighbours=False), seed=3).ground_truth
    strong = generate_vine(VineConfig(vigour=0.9, neighbours=False), seed=3).ground_truth
    assert strong.metadata["cane_count"] > weak.metadata["cane_count"]
    assert strong.metadata["cane_length_m"] > 2 * weak.metadata["cane_length_m"]
    assert strong.pruning_weight_true > weak.pruning_weight_true


def test_ground_truth_structure(vine):
    truth = vine.ground_truth
    sources = {c.source_vine for c in truth.canes}
    assert sources == {-1, 0, 1}  # the neighbours' canes grow into the scene
    for i, cane in enumerate(truth.canes):
        assert np.all(cane.radii > 0) and cane.radii[-1] < cane.radii[0]  # tapering
        assert 0.001 < cane.radii[0] < 0.008  # a few mm
        if cane.parent >= 0:  # a lateral: its parent comes first and is of the same vine
            assert cane.parent < i and truth.canes[cane.parent].source_vine == cane.source_vine
    assert any(c.parent >= 0 for c in truth.canes)  # secondary branching
    own_cordon = [b for b in truth.cordon if b.source_vine == 0]
    assert len(own_cordon) == 3  # trunk and two arms
    cordon_top = np.concatenate([b.centreline for b in own_cordon])[:, 2].max()
    assert 1.75 < cordon_top < 1.9  # six-foot cordon
    # Scene extent of Fig. 5.1(c): about 3.3 x 1.2 x 1.8 m (x, y, z) in the slider's range.
    points = np.concatenate([c.centreline for c in truth.canes])
    points = points[np.abs(points[:, 0]) < 1.65]
    extent = np.percentile(points, 99, axis=0) - np.percentile(points, 1, axis=0)
    assert 2.9 < extent[0] < 3.4 and 0.9 < extent[1] < 1.8 and 1.4 < extent[2] < 2.3


def test_canes_cross_closely_and_drape(vine):
    """Many cane pairs come within a few mm of touching (the loops of Sec. 5.3.2), yet away
    from the spurs and forks where they grow out of each other no cane passes through another."""
    canes = vine.ground_truth.canes
    points, radii, owner, arc = _densified(canes, spacing=0.002)
    pairs = cKDTree(points).query_pairs(0.015, output_type="ndarray")
    pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
    gap = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1) - radii[pairs].sum(1)
    away_from_base = arc[pairs].min(axis=1) > 0.08  # canes leave their spur or fork over ~8 cm
    touching = {tuple(sorted(p)) for p in owner[pairs[(gap < 0.003) & away_from_base]]}
    assert len(touching) >= 0.2 * len(canes)  # seed 7: 23 pairs among 103 canes (laterals, neighbours included)
    assert not np.any(gap[away_from_base] < -0.002)


def test_pruning_weight_counts_only_this_vines_canes():
    config = VineConfig()
    with_neighbours = generate_vine(config, seed=11).ground_truth
    alone = generate_vine(VineConfig(neighbours=False), seed=11).ground_truth
    own = [c for c in with_neighbours.canes if c.source_vine == 0]
    neighbours = [c for c in with_neighbours.canes if c.source_vine != 0]
    assert len(neighbours) > 10
    expected = config.wood_density * sum(c.volume for c in own)
    assert with_neighbours.pruning_weight_true == pytest.approx(expected, rel=1e-12)
    # Neighbours' canes are seen but do not weigh in: removing them leaves the weight.
    assert alone.pruning_weight_true == pytest.approx(with_neighbours.pruning_weight_true, rel=1e-12)
    everything = config.wood_density * sum(c.volume for c in with_neighbours.canes)
    assert everything > 1.2 * with_neighbours.pruning_weight_true
    # The "measured" weight carries scale noise of a few percent.
    measured, true = with_neighbours.pruning_weight, with_neighbours.pruning_weight_true
    assert measured != true and abs(measured - true) < 0.15 * true + 0.1


def test_cane_pixels_back_project_onto_cane_surfaces(vine, side_view):
    """Every cane pixel, lifted with the true depth, lies on a cane surface: its distance to
    the nearest centreline minus the radius there is within a few mm (faceting, 1 px)."""
    frame = side_view
    cane = frame.class_map == CANE
    assert 200 < cane.sum() < cane.size / 3
    v, u = np.nonzero(cane)
    points_cam = frame.rig.camera.backproject(np.stack([u, v], 1).astype(float), frame.depth[v, u])
    points = transform_points(frame.T_world_left_true, points_cam)
    surface_gap, owner = _distance_to_cane_surface(vine.ground_truth.canes, points)
    assert np.median(np.abs(surface_gap)) < 0.001
    assert np.percentile(np.abs(surface_gap), 95) < 0.003
    # The instance map names the cane that the pixel lies on.
    instance = frame.instance_map[v, u].astype(int) - CANE_ID0
    assert np.mean(instance == owner) > 0.95


def test_pose_prior_differs_from_truth_by_calibration_error():
    views = rig_views(SliderRigConfig(), rng=np.random.default_rng(0))
    assert [v.name for v in views[:2]] == ["side_00", "side_01"] and views[7].name == "down_00"
    offsets = np.array([np.linalg.norm(v.T_true[:3, 3] - v.T_prior[:3, 3]) for v in views])
    assert np.all(offsets > 0) and np.all(offsets < 0.06)
    stops = np.array([v.T_prior[0, 3] for v in views[:7]])
    assert np.allclose(np.diff(stops), 0.35)  # evenly spaced along the slider
    exact = rig_views(SliderRigConfig(mount_rotation_sigma=0, mount_translation_sigma=0,
                                      slider_rotation_sigma=0, slider_translation_sigma=0),
                      rng=np.random.default_rng(0))
    assert all(np.allclose(v.T_true, v.T_prior) for v in exact)


def test_rig_default_and_full_resolution():
    assert (slider_rig().camera.width, slider_rig().camera.height) == (612, 512)
    full = slider_rig(SliderRigConfig.full_resolution())
    assert (full.camera.width, full.camera.height) == (2448, 2048)
    assert full.camera.fx == pytest.approx(4 * slider_rig().camera.fx)


def test_night_background_is_dark_and_day_is_not(vine):
    config = SliderRigConfig(width=120, height=100, positions=1, slider_range=(0.0, 0.0))
    night = scan_vine(vine, config, seed=2, lighting="night").frames[0]
    day = scan_vine(vine, config, seed=2, lighting="day").frames[0]
    background = night.class_map == 0
    assert night.left[background].mean() < 25
    assert day.left[background].mean() > night.left[background].mean() + 40
    with pytest.raises(ValueError, match="lighting"):
        scan_vine(vine, config, seed=2, lighting="dusk")


def test_cli_generates_resumes_and_writes_table(tmp_path):
    runner = CliRunner()
    args = ["synth", "vines", "--out", str(tmp_path), "--seed", "4", "--resolution", "64x54"]
    first = runner.invoke(app, args + ["--count", "1"])
    assert first.exit_code == 0, first.output
    sheet = tmp_path / "vine_0000" / "contact_sheet.png"
    stamp = sheet.stat().st_mtime_ns
    second = runner.invoke(app, args + ["--count", "2", "--lighting", "day"])
    assert second.exit_code == 0, second.output
    assert "1 vines written, 1 already complete" in second.output
    assert sheet.stat().st_mtime_ns == stamp  # the complete vine was skipped
    rows = read_dataset_table(tmp_path)
    assert [r["scan"] for r in rows] == ["vine_0000", "vine_0001"]
    assert [r["lighting"] for r in rows] == ["night", "day"]
    scan = read_scan(tmp_path / "vine_0001")
    assert len(scan.frames) == 14 and scan.frames[0].left.shape == (54, 64, 3)
    assert float(rows[1]["pruning_weight_kg"]) == pytest.approx(scan.ground_truth.pruning_weight, abs=1e-4)
    assert not list(tmp_path.glob(".*.partial"))


def test_cli_rejects_bad_options(tmp_path):
    runner = CliRunner()
    bad = runner.invoke(app, ["synth", "vines", "--out", str(tmp_path), "--lighting", "dusk"])
    assert bad.exit_code == 2 and "--lighting" in bad.output
    bad = runner.invoke(app, ["synth", "vines", "--out", str(tmp_path), "--resolution", "big"])
    assert bad.exit_code == 2 and "--resolution" in bad.output


def _densified(canes, *, spacing):
    """All cane centrelines resampled every ``spacing`` metres: points, radii, owner, arc length."""
    points, radii, owner, arc = [], [], [], []
    for i, cane in enumerate(canes):
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(cane.centreline, axis=0), axis=1))])
        t = np.arange(0.0, s[-1], spacing)
        points.append(np.stack([np.interp(t, s, cane.centreline[:, k]) for k in range(3)], 1))
        radii.append(np.interp(t, s, cane.radii))
        owner.append(np.full(len(t), i))
        arc.append(t)
    return np.concatenate(points), np.concatenate(radii), np.concatenate(owner), np.concatenate(arc)


def _distance_to_cane_surface(canes, points):
    """Signed distance of points to the nearest cane surface (metres) and that cane's index,
    from centrelines densified to 1 mm."""
    dense, radius, owner, _ = _densified(canes, spacing=0.001)
    # The nearest surface, not the nearest axis: look at a few axis points.
    d, idx = cKDTree(dense).query(points, k=8)
    gap = d - radius[idx]
    best = np.argmin(np.abs(gap), axis=1)
    rows = np.arange(len(points))
    return gap[rows, best], owner[idx[rows, best]]
