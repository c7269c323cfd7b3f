"""The command line: user errors are one line and exit 2, bugs leave a traceback log and exit
1, ``--debug`` shows tracebacks; sanity warnings; ``--drop-nonfinite``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.pointcloud import PointCloud, write_cloud

runner = CliRunner()


def _cane_cloud(path, *, nan_rows=0):
    from phenoskel.synth.cane_sampling import sample_cane_surfaces

    points, _ = sample_cane_surfaces([np.array([[0, 0, 1.0], [0.3, 0, 1.0]])], [np.full(2, 0.005)], n_points=800, rng=0)
    table = np.vstack([points, np.full((nan_rows, 3), np.nan)])
    np.savetxt(path, table)
    return path


def test_user_error_is_one_line_and_exit_2(tmp_path):
    result = runner.invoke(app, ["skeletonize", str(tmp_path / "none.ply"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert result.stderr == f"phenoskel: error: {tmp_path / 'none.ply'}: no such point-cloud file\n"


def test_bug_prints_short_message_and_saves_the_traceback_in_the_temp_folder(tmp_path, monkeypatch):
    import tempfile

    import phenoskel.pointcloud

    def broken(*args, **kwargs):
        return 1 / 0

    logs = tmp_path / "tmp"
    logs.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(logs))
    monkeypatch.setattr(phenoskel.pointcloud, "read_cloud", broken)
    cloud = _cane_cloud(tmp_path / "c.xyz")
    result = runner.invoke(app, ["skeletonize", str(cloud), "--out", str(tmp_path / "out")])
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert lines[0] == "phenoskel: internal error: ZeroDivisionError: division by zero"
    assert "Traceback" not in result.output and len(lines) == 2
    (log,) = logs.glob("phenoskel-*.log")
    assert str(log) in lines[1] and "--debug" in lines[1]
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "ZeroDivisionError" in text and "def broken" not in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.xyz", "tmp"]  # nothing beside the inputs

    debug = runner.invoke(app, ["--debug", "skeletonize", str(cloud), "--out", str(tmp_path / "out")])
    assert isinstance(debug.exception, ZeroDivisionError)  # raised: the traceback is shown
    monkeypatch.undo()
    user = runner.invoke(app, ["--debug", "skeletonize", str(tmp_path / "none.ply"), "--out", str(tmp_path / "o")])
    assert isinstance(user.exception, FileNotFoundError)


def test_skeletonize_drop_nonfinite(tmp_path):
    cloud = _cane_cloud(tmp_path / "nan.xyz", nan_rows=3)
    refused = runner.invoke(app, ["skeletonize", str(cloud), "--out", str(tmp_path / "out"), "--no-png"])
    assert refused.exit_code == 2 and "3 of 803 points are NaN" in refused.stderr
    assert "--drop-nonfinite" in refused.stderr
    kept = runner.invoke(app, ["skeletonize", str(cloud), "--out", str(tmp_path / "out"), "--no-png", "--drop-nonfinite"])
    assert kept.exit_code == 0, kept.output
    assert "800 points" in kept.stdout and "warning" not in kept.stderr


def test_skeletonize_warns_on_a_flat_plane(tmp_path):
    rng = np.random.default_rng(0)
    plane = np.c_[rng.uniform(0, 0.3, (1500, 2)), np.zeros(1500)]
    write_cloud(tmp_path / "plane.ply", PointCloud(plane))
    result = runner.invoke(app, ["skeletonize", str(tmp_path / "plane.ply"), "--out", str(tmp_path / "out"), "--no-png"])
    assert result.exit_code == 0, result.output
    assert f"phenoskel: warning: {tmp_path / 'plane.ply'}: flat cloud" in result.stderr


def test_cloud_warnings_units_and_size():
    from phenoskel.skeleton import SkeletonConfig
    from phenoskel.skeleton.checks import cloud_warnings

    rng = np.random.default_rng(1)
    vine = rng.normal(0, [0.5, 0.2, 0.4], (2000, 3))  # about 2 m across: a plant in metres
    assert cloud_warnings(vine, SkeletonConfig()) == []
    (millimetres,) = cloud_warnings(vine * 1000, SkeletonConfig())
    assert millimetres.startswith("units: the cloud spans") and "0.001" in millimetres
    assert cloud_warnings(vine * 1000, SkeletonConfig(voxel_size=10, contraction_radius=25, radius_search=25,
                                                      barb_length=30, segment_length=40, radius_prior=5, min_radius=1,
                                                      max_radius=50, bridge_max_gap=80, max_endpoint_shift=25)) == []
    assert cloud_warnings(vine * 0.001, SkeletonConfig())[0].startswith("units: the cloud spans only")
    assert cloud_warnings(vine[:10], SkeletonConfig())[0].startswith("too few points: 10")
    assert cloud_warnings(np.empty((0, 3)), SkeletonConfig())[0].startswith("too few points: 0")


@pytest.fixture
def table():
    rng = np.random.default_rng(0)
    n = 40
    vigour = rng.uniform(0, 1, n)
    return pd.DataFrame({
        "scan": [f"vine_{i:03d}" for i in range(n)],
        "cane_voxels": 2000 + 3000 * vigour + rng.normal(0, 150, n),
        "cordon_voxels": 800 + rng.normal(0, 50, n),
        "pole_distance": 1.2 + rng.normal(0, 0.05, n),
        "skeleton_length": 20 + 30 * vigour + rng.normal(0, 4, n),
        "cane_pixels": 1e5 * (1 + vigour) + rng.normal(0, 4e4, n),
        "cane_area": 0.1 * (1 + vigour) + rng.normal(0, 0.04, n),
        "pruning_weight": 0.2 + 1.5 * vigour + rng.normal(0, 0.08, n),
    })


def test_pruning_weight_both_modes_drop_nan_rows_and_name_them(table, tmp_path):
    csv = tmp_path / "phenotypes.csv"
    table.loc[[3, 7], "pole_distance"] = np.nan
    table.to_csv(csv, index=False)
    model = tmp_path / "model.json"
    fit = runner.invoke(app, ["vine", "pruning-weight", str(csv), "--save-model", str(model), "--folds", "3"])
    assert fit.exit_code == 0, fit.output
    warning = f"phenoskel: warning: {csv}: 2 rows left out for missing or non-finite values: vine_003, vine_007\n"
    assert warning in fit.stderr
    applied = runner.invoke(app, ["vine", "pruning-weight", str(csv), "--model", str(model), "--out", str(tmp_path / "p")])
    assert applied.exit_code == 0, applied.output
    assert warning in applied.stderr
    predictions = pd.read_csv(tmp_path / "p" / "predictions.csv")
    assert len(predictions) == len(table) - 2 and "vine_003" not in set(predictions["scan"])


def test_pruning_weight_refuses_a_table_of_four_rows(table, tmp_path):
    csv = tmp_path / "small.csv"
    table.iloc[:4].to_csv(csv, index=False)
    result = runner.invoke(app, ["vine", "pruning-weight", str(csv), "--folds", "3"])
    assert result.exit_code == 2 and "R^2" not in result.stdout
    assert "4 complete rows for a model of 6 parameters" in result.stderr and "need at least 30" in result.stderr
