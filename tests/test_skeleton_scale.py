"""The cloud's own scale, its units, and skeletons of seedlings with defaults only."""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.pointcloud import PointCloud, write_cloud
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.checks import cloud_warnings
from phenoskel.skeleton.metrics import score_skeleton
from phenoskel.skeleton.plant import skeletonize_plant
from phenoskel.skeleton.scale import UNIT_TO_METRES, auto_config, detect_units, estimate_scale
from phenoskel.synth.seedlings import generate_seedling


@pytest.fixture(scope="module")
def tomato():
    return generate_seedling(8, kind="tomato")  # 6 cm, 1.7k points


def _scores(skeleton, plant):
    return score_skeleton(skeleton, plant.centrelines, plant.radii, spacing=0.0005, tolerances=(0.002,),
                          junction_tolerance=0.005, attach_tolerance=0.001)


def _defaults_only(points):
    result = skeletonize_plant(points)
    return result.skeleton.scaled(UNIT_TO_METRES[result.units]), result.units


def test_same_plant_at_three_scales_gives_the_same_graph_up_to_scale(tomato):
    base_scale = estimate_scale(tomato.points)
    base, _ = auto_config(tomato.points)
    reference = skeletonize(tomato.points, base)
    as_lines = [reference.nodes[e] for e in reference.edges]
    for k in (2.0, 4.0):
        scale = estimate_scale(tomato.points * k)
        assert scale.spacing == pytest.approx(k * base_scale.spacing, rel=1e-9)
        assert scale.thickness == pytest.approx(k * base_scale.thickness, rel=1e-9)
        assert scale.factor == pytest.approx(k * base_scale.factor, rel=1e-9)
        skeleton = skeletonize(tomato.points * k, auto_config(tomato.points * k)[0]).scaled(1 / k)
        assert abs(len(skeleton.edges) - len(reference.edges)) <= 2
        assert skeleton.total_length == pytest.approx(reference.total_length, rel=0.03)
        match = score_skeleton(skeleton, as_lines, [np.zeros(2)] * len(as_lines), spacing=0.0005, tolerances=(0.001,))
        assert match.recall[0.001] > 0.95 and match.precision[0.001] > 0.95


def test_units_detection_metres_and_millimetres(tomato):
    assert detect_units(tomato.points).units == "m"
    assert detect_units(tomato.points * 1000).units == "mm"
    rng = np.random.default_rng(0)
    vine = rng.normal(0, [0.5, 0.2, 0.4], (20000, 3))  # 2 m across, points ~2.5 cm apart (a sparse blob)
    assert detect_units(vine).units == "m" and detect_units(vine * 1000).units == "mm"
    odd = detect_units(vine * 1e6)  # 2 km: no plant in m or mm
    assert odd.plausible == () and odd.warning.startswith("units:")


@pytest.mark.parametrize("units", ["m", "mm"])
def test_seedlings_with_defaults_reach_a_recall_floor(tomato, units):
    maize = generate_seedling(11, kind="maize")  # 11 cm, 5k points
    for plant, floor in ((tomato, 0.97), (maize, 0.93)):
        skeleton, detected = _defaults_only(plant.points / UNIT_TO_METRES[units])
        assert detected == units
        scores = _scores(skeleton, plant)
        assert scores.recall[0.002] >= floor and scores.precision[0.002] >= floor
        assert 0.8 <= scores.length_ratio <= 1.3


def test_a_tall_maize_keeps_its_leaf_bases_and_tips():
    # Five leaves rise beside the stem at 20-35 degrees: without the crotch slide and the tip
    # extension the skeleton cut every leaf's first 1-2 cm (recall 0.91).
    plant = generate_seedling(10, kind="maize")  # 29 cm, 87k points
    config, _ = auto_config(plant.points)
    recall = {}
    for name, cfg in (("defaults", config), ("neither", dataclasses.replace(config, crotch_max_slide=0.0, tip_max_extension=0.0))):
        scores = _scores(skeletonize(plant.points, cfg), plant)
        recall[name] = scores.recall[0.002]
        if name == "defaults":
            assert scores.precision[0.002] >= 0.95 and 0.95 <= scores.length_ratio <= 1.05
    assert recall["defaults"] >= 0.95 and recall["defaults"] > recall["neither"] + 0.03


def test_vine_sized_clouds_keep_the_vine_defaults():
    rng = np.random.default_rng(2)
    vine = rng.normal(0, [0.6, 0.2, 0.5], (30000, 3))  # 2.5 m across
    config, scale = auto_config(vine)
    assert scale.factor == 1.0 and config == SkeletonConfig()
    assert np.isnan(scale.thickness)  # not measured: the extent alone decides


def test_auto_config_keeps_the_fields_a_user_set(tomato):
    config, scale = auto_config(tomato.points, SkeletonConfig(segment_length=0.01), keep=("segment_length",))
    assert config.segment_length == 0.01
    assert config.voxel_size == pytest.approx(0.01 * scale.factor)
    assert config.barb_length == pytest.approx(0.03 * scale.factor)
    assert config.cylinder_min_radius == SkeletonConfig().cylinder_min_radius


def test_scaled_config_and_bad_arguments():
    assert SkeletonConfig().scaled(0.5, keep=("voxel_size",)).voxel_size == 0.01
    assert SkeletonConfig().scaled(0.5).radius_search == 0.0125
    with pytest.raises(ValueError, match="factor"):
        SkeletonConfig().scaled(0)
    with pytest.raises(ValueError, match="at least 10"):
        estimate_scale(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="shape"):
        estimate_scale(np.zeros((20, 2)))


def test_bad_input_warns_plane_line_outliers():
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(0, 0.3, (3000, 2)), np.zeros(3000)]
    assert any(w.startswith("flat cloud") for w in cloud_warnings(plane, SkeletonConfig()))
    line = np.c_[np.linspace(0, 0.5, 3000), np.zeros((3000, 2))] + rng.normal(0, 1e-6, (3000, 3))
    assert any(w.startswith("points on lines") for w in cloud_warnings(line, SkeletonConfig()))
    plant = generate_seedling(8, kind="tomato").points
    assert cloud_warnings(plant, auto_config(plant)[0]) == []
    far = np.vstack([plant, [[30.0, 0, 0], [0, -40.0, 5]]])
    (message,) = cloud_warnings(far, auto_config(far)[0])
    assert message.startswith("far outliers: 2 points")


def test_cli_seedling_in_millimetres(tmp_path, tomato):
    runner = CliRunner()
    write_cloud(tmp_path / "seedling.ply", PointCloud(tomato.points * 1000))
    result = runner.invoke(app, ["skeletonize", str(tmp_path / "seedling.ply"), "--out", str(tmp_path / "out"), "--no-png"])
    assert result.exit_code == 0, result.output
    assert "units mm (detected)" in result.stdout and "warning" not in result.stderr
    report = json.loads((tmp_path / "out" / "skeleton_scale.json").read_text())
    assert report["units"] == "mm" and 0.05 < report["scale"]["factor"] < 0.3
    config = json.loads((tmp_path / "out" / "skeleton_config.json").read_text())
    assert config["voxel_size"] == pytest.approx(report["scale"]["voxel_size"])  # both in mm
    assert "(units: mm)" in (tmp_path / "out" / "skeleton.swc").read_text().splitlines()[0]
    length = float(result.stdout.split("total length ")[1].split()[0])
    assert 0.8 < length / (tomato.total_length() * 1000) < 1.3

    # Told metres, the same cloud warns and fails clearly instead of giving one straight segment.
    told = runner.invoke(app, ["skeletonize", str(tmp_path / "seedling.ply"), "--out", str(tmp_path / "m"), "--units", "m"])
    assert "look like mm" in told.stderr


def _leaf_blade(rng, n=12000, length=0.15, half=0.008):
    """A maize-like leaf blade, 15 cm x 16 mm, on one face: widest in the middle, tapering to both
    ends, cupped a little."""
    s = rng.uniform(0, length, 4 * n)
    v = rng.uniform(-half, half, 4 * n)
    inside = np.abs(v) <= half * 2 * np.sqrt(s / length * (1 - s / length))
    s, v = s[inside][:n], v[inside][:n]
    points = np.column_stack([s, v, 0.15 * np.abs(v)]) + rng.normal(0, 1e-4, (len(s), 3))
    return points, [np.array([[0.0, 0, 0], [length, 0, 0]])]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_maize_leaf_blade_gives_one_midline(seed):
    points, truth = _leaf_blade(np.random.default_rng(seed))
    config, scale = auto_config(points)
    assert scale.factor < 1 and config.line_bending > 0 and config.robust_per_spread > 0
    skeleton = skeletonize(points, config)
    scores = score_skeleton(skeleton, truth, [np.zeros(2)], spacing=0.0005, tolerances=(0.001,))
    assert scores.precision[0.001] >= 0.95 and scores.recall[0.001] >= 0.95
    assert 0.9 <= scores.length_ratio <= 1.05 and skeleton.n_clusters == 1
    # Without the two plant terms the chain zigzags from margin to margin.
    plain = dataclasses.replace(config, line_bending=0.0, robust_per_spread=0.0)
    zigzag = score_skeleton(skeletonize(points, plain), truth, [np.zeros(2)], spacing=0.0005, tolerances=(0.001,))
    assert zigzag.precision[0.001] < 0.6 and zigzag.length_ratio > 1.15


def test_a_stem_keeps_its_line_on_the_axis_with_both_plant_terms():
    from phenoskel.skeleton import lines

    rng = np.random.default_rng(0)
    s, a = rng.uniform(0, 0.08, 12000), rng.uniform(0, 2 * np.pi, 12000)
    tube = np.column_stack([0.0025 * np.cos(a), 0.0025 * np.sin(a), s]) + rng.normal(0, 1e-4, (12000, 3))
    ends = np.column_stack([rng.normal(0, 2e-4, (17, 2)), np.linspace(0, 0.08, 17)])  # 5 mm segments on the axis
    chain = lines.Lines(ends, np.column_stack([np.arange(16), np.arange(1, 17)]), np.full(16, np.nan), np.zeros(16, np.int64))
    off_axis = {}
    for per_spread, bending in ((0.0, 0.0), (2.0, 0.0), (0.0, 0.05), (2.0, 0.05)):
        fitted = chain
        for _ in range(2):  # the rounds after the first: a Cauchy loss of 0.5 mm, as at factor 0.17
            owner, _ = lines.associate_points(tube, fitted, max_distance=0.005, spacing=0.001)
            fitted = lines.get_lines_along_topology(
                tube, owner, fitted, objective="cylinder", cylinder_min_radius=0.008, robust_scale=0.0005,
                robust_per_spread=per_spread, bending=bending, tension=1e-3, max_shift=0.004, max_iterations=40)
        off_axis[per_spread, bending] = np.linalg.norm(fitted.endpoints[:, :2], axis=1).max()
    # Alone, neither term keeps the 2.5 mm tube's line off its surface (measured 1.4-7 mm off).
    assert off_axis[2.0, 0.05] < 0.0006
    assert min(off_axis[0.0, 0.0], off_axis[2.0, 0.0], off_axis[0.0, 0.05]) > 0.0012


def test_bending_term_has_the_gradient_of_its_value():
    from scipy.optimize import check_grad

    from phenoskel.skeleton import lines

    rng = np.random.default_rng(0)
    ends = np.column_stack([np.linspace(0, 50, 6), rng.normal(0, 2, 6), np.zeros(6)])
    segments = np.column_stack([np.arange(5), np.arange(1, 6)])
    chain = lines.Lines(ends / 1000, segments, np.full(5, np.nan), np.zeros(5, np.int64))
    points = np.column_stack([rng.uniform(0, 50, 300), rng.uniform(-5, 5, 300), np.zeros(300)]) / 1000
    owner, _ = lines.associate_points(points, chain, max_distance=0.02, spacing=0.001)
    problem = lines._Batch(segments, np.arange(5), np.zeros(6, bool), np.bincount(segments.ravel()) == 1,
                           np.zeros(5, bool), chain.endpoints, points[owner >= 0], owner[owner >= 0])
    assert problem.bending.shape == (4, 6)  # the four inner endpoints
    problem.spring, problem.bend, problem.robust = 0.1, 3.0, np.full((owner >= 0).sum(), 0.5)
    x = ((chain.endpoints[problem.free] - problem.origin) * 1000).ravel() + rng.normal(0, 0.5, 18)
    for objective in (problem._point_to_line, lambda x, fixed: _without_radii(problem, x, fixed)):
        value = lambda x: objective(x, np.zeros((0, 3)))[0]
        gradient = lambda x: objective(x, np.zeros((0, 3)))[1]
        assert check_grad(value, gradient, x) < 1e-3 * np.linalg.norm(gradient(x))


def _without_radii(problem, x, fixed):
    value, gradient = problem._cylinder(np.r_[x, np.ones(5)], fixed)
    return value, gradient[: len(x)]


def test_auto_config_sets_the_plant_terms_only_below_vine_scale(tomato):
    from phenoskel.skeleton.scale import PLANT_LINE_BENDING, PLANT_ROBUST_PER_SPREAD

    config, _ = auto_config(tomato.points)
    assert (config.line_bending, config.robust_per_spread) == (PLANT_LINE_BENDING, PLANT_ROBUST_PER_SPREAD)
    kept, _ = auto_config(tomato.points, SkeletonConfig(line_bending=0.2), keep=("line_bending",))
    assert kept.line_bending == 0.2
    assert SkeletonConfig().line_bending == 0 and SkeletonConfig().robust_per_spread == 0
    with pytest.raises(ValueError, match="line_bending"):
        SkeletonConfig(line_bending=-1.0)


def test_thesis_mode_on_a_small_plant_scales_its_lengths_but_keeps_our_fit_terms_off(tmp_path):
    import json

    from typer.testing import CliRunner

    from phenoskel.cli import app
    from phenoskel.pointcloud import PointCloud, write_cloud

    rng = np.random.default_rng(1)
    t, a = rng.uniform(0, 0.05, 3000), rng.uniform(0, 2 * np.pi, 3000)
    write_cloud(tmp_path / "stem.ply", PointCloud(np.column_stack([0.001 * np.cos(a), 0.001 * np.sin(a), t])))
    for thesis, bending in ((False, 0.05), (True, 0.0)):
        out = tmp_path / f"out{thesis}"
        args = ["skeletonize", str(tmp_path / "stem.ply"), "--out", str(out)] + (["--thesis"] if thesis else [])
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
        written = json.loads((out / "skeleton_config.json").read_text())
        assert written["line_bending"] == bending and written["voxel_size"] < 0.01
