"""The cloud's own scale, its units, and skeletons of seedlings with defaults only."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.pointcloud import PointCloud, write_cloud
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.checks import cloud_warnings
from phenoskel.skeleton.metrics import score_skeleton
from phenoskel.skeleton.scale import UNIT_TO_METRES, auto_config, detect_units, estimate_scale
from phenoskel.synth.seedlings import generate_seedling


@pytest.fixture(scope="module")
def tomato():
    return generate_seedling(8, kind="tomato")  # 6 cm, 1.7k points


def _scores(skeleton, plant):
    return score_skeleton(skeleton, plant.centrelines, plant.radii, spacing=0.0005, tolerances=(0.002,),
                          junction_tolerance=0.005, attach_tolerance=0.001)


def _defaults_only(points):
    guess = detect_units(points)
    metres = points * UNIT_TO_METRES[guess.units]
    config, _ = auto_config(metres)
    return skeletonize(metres, config), guess.units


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
    assert config.barb_length == pytest.approx(0.03 * scale.factor ** 0.7)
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
