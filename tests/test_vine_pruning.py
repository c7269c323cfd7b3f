"""Tests of phenoskel.vine.features and phenoskel.vine.pruning (Sec. 5.5)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from phenoskel.vine.features import (
    cane_area,
    filled_voxels,
    image_features,
    own_space_mask,
    pole_distance,
    pole_position,
    pruning_features,
    row_axis,
)
from phenoskel.vine.pruning import (
    PruningConfig,
    PruningModel,
    cross_validated_predictions,
    evaluate,
    fit_pruning_model,
    format_table_5_1,
    lasso_selection,
    plot_drop_one,
    plot_residuals,
    pruning_report,
)

FAST = PruningConfig(folds=20)


@pytest.fixture(scope="module")
def table():
    """60 vines whose weight is linear in cane voxels and skeleton length; pixels are noisier."""
    rng = np.random.default_rng(0)
    n = 60
    vigour = rng.uniform(0, 1, n)
    cane_voxels = 2000 + 3000 * vigour + rng.normal(0, 150, n)
    skeleton_length = 20 + 30 * vigour + rng.normal(0, 4, n)
    weight = 0.2 + 1.5 * vigour + rng.normal(0, 0.08, n)
    return pd.DataFrame({
        "scan": [f"vine_{i:03d}" for i in range(n)],
        "cane_voxels": cane_voxels,
        "cordon_voxels": 800 + rng.normal(0, 50, n),
        "pole_distance": 1.2 + rng.normal(0, 0.05, n),
        "skeleton_length": skeleton_length,
        "cane_pixels": 1e5 * (1 + vigour) + rng.normal(0, 4e4, n),
        "brightness": rng.uniform(80, 120, n),
        "skeleton_2d_pixels": 1e4 * (1 + vigour) + rng.normal(0, 5e3, n),
        "cane_area": 0.1 * (1 + vigour) + rng.normal(0, 0.04, n),
        "pruning_weight": weight,
    })


def test_filled_voxels_at_2cm():
    points = np.array([[0.0, 0, 0], [0.019, 0, 0], [0.021, 0, 0], [0, 0, 0.5]])
    assert filled_voxels(points) == 3
    assert filled_voxels(np.empty((0, 3))) == 0
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        filled_voxels(np.zeros((3, 2)))


def test_pole_distance_averages_frame_medians():
    assert pole_distance([np.array([1.0, 2.0, 3.0]), np.array([4.0])]) == 3.0
    assert np.isnan(pole_distance([np.array([]), np.array([])]))
    assert np.isnan(pole_distance([]))


def test_image_features_count_cane_and_skeleton_pixels():
    labels = np.zeros((20, 20), np.uint8)
    labels[5:8, 2:18] = 1  # a 3-px wide, 16-px long cane
    labels[12:14, 2:18] = 2  # cordon
    image = np.full((20, 20, 3), 50, np.uint8)
    image[5:8] = 150
    out = image_features([labels, labels], [image, image])
    assert out["cane_pixels"] == 2 * 48
    assert 2 * 12 <= out["skeleton_2d_pixels"] <= 2 * 16
    assert out["brightness"] == pytest.approx((48 * 150 + 32 * 50) / 80)
    empty = image_features([np.zeros((4, 4))], [np.zeros((4, 4, 3), np.uint8)])
    assert empty["cane_pixels"] == 0 and np.isnan(empty["brightness"])
    with pytest.raises(ValueError, match="image 0"):
        image_features([labels], [np.zeros((5, 5, 3), np.uint8)])


def test_cane_area_is_metric():
    labels = np.ones((10, 10), np.uint8)
    depth = np.full((10, 10), 2.0)
    depth[0, 0] = np.nan  # takes the median depth
    assert cane_area([labels], [depth], fx=100.0, fy=100.0) == pytest.approx(100 * 4 / 1e4)
    assert cane_area([labels], [np.full((10, 10), np.nan)], fx=100.0, fy=100.0) == 0.0


def test_pruning_features_has_every_column():
    labels = np.zeros((8, 8), np.uint8)
    labels[2:4] = 1
    out = pruning_features(
        cane_points=np.zeros((3, 3)), cordon_points=np.empty((0, 3)), post_ranges=[np.array([1.5])],
        skeleton_length=2.5, class_maps=[labels], images=[np.zeros((8, 8, 3), np.uint8)],
        depths=[np.ones((8, 8))], fx=10.0, fy=10.0,
    )
    assert out["cane_voxels"] == 1 and out["cordon_voxels"] == 0
    assert out["pole_distance"] == 1.5 and out["skeleton_length"] == 2.5 and out["cane_pixels"] == 16
    assert out["cane_area"] == pytest.approx(16 / 100)


def test_own_space_features_leave_out_the_neighbours_side():
    # Canes along a row that runs along world y: 1 m of own cane beside the pole at y = 2,
    # and a neighbour's cane 1.5-2.5 m further along the row.
    own = np.c_[np.zeros(51), 2.0 + np.linspace(-0.5, 0.5, 51), np.full(51, 1.8)]
    neighbour = np.c_[np.zeros(51), 3.5 + np.linspace(0.0, 1.0, 51), np.full(51, 1.8)]
    cane = np.vstack([own, neighbour])
    centres = np.c_[np.full(7, -1.1), np.linspace(1.0, 3.0, 7), np.full(7, 1.6)]
    post = np.c_[np.zeros(5), np.full(5, 2.0), np.linspace(0.5, 1.5, 5)]
    labels = np.zeros((8, 8), np.uint8)
    out = pruning_features(
        cane_points=cane, cordon_points=np.empty((0, 3)), post_ranges=[], skeleton_length=2.0,
        class_maps=[labels], images=[np.zeros((8, 8, 3), np.uint8)], depths=[np.ones((8, 8))], fx=10.0, fy=10.0,
        post_points=post, camera_centres=centres, skeleton_segments=(cane[[0, 51]], cane[[50, 101]]),
    )
    assert out["own_cane_voxels"] == filled_voxels(own) < out["cane_voxels"]
    assert out["own_skeleton_length"] == pytest.approx(1.0)
    np.testing.assert_allclose(row_axis(centres), [0, 1, 0], atol=1e-9)


def test_own_space_edge_cases():
    assert row_axis(np.zeros((1, 3))).tolist() == [1.0, 0.0, 0.0]  # one frame: world x
    assert pole_position(np.empty((0, 3)), np.array([[1.0, 2, 3], [3.0, 2, 3]])).tolist() == [2.0, 2.0, 3.0]
    assert np.isnan(pole_position(np.empty((0, 3)), np.empty((0, 3)))).all()
    # Unknown pole: every point counts as the vine's own.
    assert own_space_mask(np.ones((3, 3)), np.full(3, np.nan), np.array([1.0, 0, 0]), 1.22).all()
    assert own_space_mask(np.empty((0, 3)), np.zeros(3), np.array([1.0, 0, 0]), 1.22).shape == (0,)


def test_fit_recovers_a_linear_law(table):
    model = fit_pruning_model(table)
    assert model.features == ("cane_voxels", "cordon_voxels", "pole_distance", "skeleton_length", "cane_pixels")
    residual = model.predict(table) - table["pruning_weight"].to_numpy()
    assert np.sqrt(np.mean(residual**2)) < 0.15  # weight noise 0.08 kg plus feature noise
    assert abs(model.coef[1]) < 0.05 and abs(model.coef[2]) < 0.05  # cordon, pole: no signal here


def test_lasso_shrinks_unhelpful_variables(table):
    lasso = lasso_selection(table)
    assert set(lasso) >= {"brightness", "skeleton_2d_pixels", "cane_voxels"}
    assert abs(lasso["brightness"]) < 0.1 * abs(lasso["cane_voxels"])


def test_hundred_fold_protocol_beats_baselines(table):
    ours = evaluate(table, ["cane_voxels", "skeleton_length"], config=FAST)
    pixels = evaluate(table, ["cane_pixels"], config=FAST)
    assert ours.r2.shape == (20,) and ours.rmse.shape == (20,)
    assert ours.summary["r2_mean"] > 0.9
    assert ours.summary["r2_mean"] > pixels.summary["r2_mean"] + 0.1
    again = evaluate(table, ["cane_voxels", "skeleton_length"], config=FAST)
    np.testing.assert_array_equal(ours.r2, again.r2)  # seeded splits


def test_report_table_layout_and_drop_one(table, tmp_path):
    report = pruning_report(table, config=FAST)
    assert list(report.methods) == ["Ours", "Cane pixel count", "Cane surface area"]
    assert set(report.drop_one) == set(report.model.features)
    text = format_table_5_1(report.methods)
    lines = text.splitlines()
    assert "R^2" in lines[0] and "RMSE (kg)" in lines[0]
    assert lines[1].split() == ["Method", "Avg.", "Std.Dev.", "Avg.", "Std.Dev."]
    assert lines[2].startswith("Ours") and len(lines) == 5
    plot_drop_one(report.methods["Ours"], report.drop_one, tmp_path / "drop_one.png")
    predicted = cross_validated_predictions(table)
    plot_residuals(table["pruning_weight"].to_numpy(), predicted, tmp_path / "residuals.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop_one.png", "residuals.png"]


def test_report_drops_incomplete_rows(table):
    broken = table.copy()
    broken.loc[3, "pole_distance"] = np.nan
    report = pruning_report(broken, config=PruningConfig(folds=3))
    assert report.rows_used == len(table) - 1 and report.rows_dropped == ["vine_003"]


def test_model_round_trip(table, tmp_path):
    model = fit_pruning_model(table)
    path = tmp_path / "model.json"
    model.save(path)
    loaded = PruningModel.load(path)
    np.testing.assert_allclose(loaded.predict(table), model.predict(table))
    assert json.loads(path.read_text())["features"] == list(model.features)
    new_scans = table.drop(columns=["pruning_weight"]).iloc[:2]
    assert loaded.predict(new_scans).shape == (2,)


def test_model_errors_name_the_problem(table, tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.json"):
        PruningModel.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"features": ["a"]}')
    with pytest.raises(ValueError, match="bad.json"):
        PruningModel.load(bad)
    with pytest.raises(ValueError, match="no column"):
        fit_pruning_model(table, ["no_such_feature"])
    with pytest.raises(ValueError, match="target column"):
        fit_pruning_model(table.drop(columns=["pruning_weight"]))
    with pytest.raises(ValueError, match="at least 4 vines"):
        evaluate(table.iloc[:3], ["cane_voxels"])
    nan_table = table.copy()
    nan_table.loc[0, "cane_voxels"] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_pruning_model(nan_table)


def test_cli_fits_saves_and_applies(table, tmp_path):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    csv = tmp_path / "phenotypes.csv"
    table.to_csv(csv, index=False)
    runner = CliRunner()
    model = tmp_path / "model.json"
    result = runner.invoke(app, ["vine", "pruning-weight", str(csv), "--out", str(tmp_path / "report"),
                                 "--save-model", str(model), "--folds", "5"])
    assert result.exit_code == 0, result.output
    assert "Cane pixel count" in result.output and "Lasso" in result.output
    assert (tmp_path / "report" / "table_5_1.txt").read_text().splitlines()[2].startswith("Ours")
    applied = runner.invoke(app, ["vine", "pruning-weight", str(csv), "--model", str(model), "--out", str(tmp_path / "pred")])
    assert applied.exit_code == 0, applied.output
    predictions = pd.read_csv(tmp_path / "pred" / "predictions.csv")
    assert list(predictions.columns) == ["scan", "predicted_pruning_weight"] and len(predictions) == len(table)
    missing = runner.invoke(app, ["vine", "pruning-weight", str(tmp_path / "none.csv")])
    assert missing.exit_code == 2 and "none.csv" in missing.output


def test_report_uses_own_space_variables_when_the_table_has_them(table):
    with_own = table.assign(own_cane_voxels=table["cane_voxels"] * 0.8, own_skeleton_length=table["skeleton_length"] * 0.8)
    report = pruning_report(with_own, config=FAST)
    assert list(report.methods) == ["Ours", "Ours, thesis variables", "Cane pixel count", "Cane surface area"]
    assert report.model.features[0] == "own_cane_voxels" and "own_skeleton_length" in report.model.features
