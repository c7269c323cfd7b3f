"""Tests of phenoskel.batch: every scan, resumable after a kill, settings never mixed, failures reported."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from _vine_scan import tiny_scan_folder
from phenoskel.batch import find_scans, is_finished, run_batch, settings_difference
from phenoskel.outputs import read_manifest
from phenoskel.vine.pipeline import VinePipelineConfig, pipeline_settings, settings_hash

GIVEN = VinePipelineConfig(labels="given", overlays=False)


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "dataset"
    root.mkdir()
    first = tiny_scan_folder(root)
    first.rename(root / "vine_a")
    shutil.copytree(root / "vine_a", root / "vine_b")
    pd.DataFrame({"scan": ["vine_a", "vine_b"], "pruning_weight_kg": [0.5, 0.7]}).to_csv(root / "dataset.csv", index=False)
    return root


def test_batch_runs_every_scan_and_reports_a_failure(dataset, tmp_path):
    shutil.copytree(dataset / "vine_a", dataset / "vine_broken")
    (dataset / "vine_broken" / "frames" / "side_00" / "left.png").unlink()
    out = tmp_path / "results"
    result = run_batch(dataset, out, config=GIVEN, progress=False)
    assert result.computed == ["vine_a", "vine_b"] and result.skipped == []
    assert list(result.failed) == ["vine_broken"] and "side_00/left.png" in result.failed["vine_broken"]
    for table in (pd.read_csv(out / "phenotypes.csv"), pd.read_parquet(out / "phenotypes.parquet")):
        assert table["scan"].tolist() == ["vine_a", "vine_b", "vine_broken"]
        assert table["status"].tolist() == ["ok", "ok", "failed"]
        assert table.loc[:1, "pruning_weight"].tolist() == [0.5, 0.7]  # from dataset.csv
        assert (table.loc[:1, "cane_voxels"] > 0).all()
    assert not (out / "vine_broken").exists()
    assert "seconds" not in table.columns and table.loc[:1, "settings"].nunique() == 1
    assert pd.read_csv(out / "timings.csv")["scan"].tolist() == ["vine_a", "vine_b"]


def test_batch_table_is_the_same_bytes_on_every_run(dataset, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    run_batch(dataset, first, config=GIVEN, progress=False)
    with_workers = run_batch(dataset, second, config=GIVEN, workers=2, progress=False)
    assert with_workers.computed == ["vine_a", "vine_b"] and not with_workers.failed
    assert (first / "phenotypes.csv").read_bytes() == (second / "phenotypes.csv").read_bytes()
    assert (first / "phenotypes.parquet").read_bytes() == (second / "phenotypes.parquet").read_bytes()
    for name in ("vine_a", "vine_b"):
        for file in ("phenotypes.json", "registration.json", "clouds/cane.ply", "skeleton/skeleton.ply"):
            assert (first / name / file).read_bytes() == (second / name / file).read_bytes(), (name, file)


RESULT_FILES = {"config.json", "phenotypes.json", "timings.json", "registration.json", ".phenoskel.json",
                "clouds/cane.ply", "clouds/cordon.ply", "masks/side_00.png", "masks/down_01.png"}


def _start_batch(dataset, out):
    args = ["vine", "batch", str(dataset), "--out", str(out), "--labels", "given", "--no-overlays"]
    return subprocess.Popen([sys.executable, "-c", "from phenoskel.cli import main; main()", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _kill_when(process, condition, timeout=120.0):
    """SIGKILL the batch (and its workers) as soon as ``condition()`` holds, or when it ends."""
    deadline = time.monotonic() + timeout
    while not condition() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait()


def _assert_nothing_partial_looks_done(out, digest):
    """Every scan folder under ``out`` is either a complete result of these settings or absent."""
    for folder in out.iterdir():
        if folder.name.startswith(".") or not folder.is_dir():
            continue
        names = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
        assert RESULT_FILES <= names, (folder.name, sorted(names))
        assert is_finished(folder, digest)


def test_batch_killed_at_any_moment_loses_nothing(dataset, tmp_path):
    out = tmp_path / "results"
    digest = settings_hash(pipeline_settings(GIVEN))
    moments = [
        lambda: (out / ".vine_a.partial").exists(),  # while vine_a's folder is being written
        lambda: (out / "vine_a" / "phenotypes.json").exists(),  # right after vine_a was swapped in
        lambda: (out / ".vine_b.partial" / "masks").exists(),  # while vine_b's folder is being written
    ]
    stamps = {}
    for moment in moments:
        _kill_when(_start_batch(dataset, out), moment)
        _assert_nothing_partial_looks_done(out, digest)
        for name, stamp in stamps.items():  # a finished scan is never touched again
            assert (out / name / "phenotypes.json").stat().st_mtime_ns == stamp
        stamps = {f.name: (f / "phenotypes.json").stat().st_mtime_ns for f in out.glob("vine_*")}
    assert "vine_a" in stamps
    result = run_batch(dataset, out, config=GIVEN, progress=False)
    assert sorted(result.skipped) == sorted(stamps) and not result.failed
    assert sorted(result.skipped + result.computed) == ["vine_a", "vine_b"]
    for name, stamp in stamps.items():  # not recomputed
        assert (out / name / "phenotypes.json").stat().st_mtime_ns == stamp
    assert pd.read_csv(out / "phenotypes.csv")["status"].tolist() == ["ok", "ok"]
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and p.name != ".phenoskel.json"]
    # vine_b is a copy of vine_a: killed and resumed or not, the results are the same bytes
    assert (out / "vine_a" / "phenotypes.json").read_bytes() == (out / "vine_b" / "phenotypes.json").read_bytes()


def test_batch_refuses_other_settings_and_recomputes_them_with_force(dataset, tmp_path):
    out = tmp_path / "results"
    run_batch(dataset, out, config=GIVEN, progress=False, only=["vine_a"])
    stamp = (out / "vine_a" / "phenotypes.json").stat().st_mtime_ns
    other = dataclasses.replace(GIVEN, dilation_px=2)
    with pytest.raises(ValueError, match=r"vine_a was computed with other settings \(dilation_px: 3 -> 2\).*--force"):
        run_batch(dataset, out, config=other, progress=False)
    assert (out / "vine_a" / "phenotypes.json").stat().st_mtime_ns == stamp and not (out / "vine_b").exists()
    assert run_batch(dataset, out, config=dataclasses.replace(GIVEN, overlays=True), progress=False,
                     only=["vine_a"]).skipped == ["vine_a"]  # pictures only: the same settings
    result = run_batch(dataset, out, config=other, progress=False, force=True)
    assert result.computed == ["vine_a", "vine_b"] and not result.failed
    table = pd.read_csv(out / "phenotypes.csv")
    assert table["settings"].nunique() == 1 and table["settings"][0] == settings_hash(pipeline_settings(other))
    for name in ("vine_a", "vine_b"):
        assert read_manifest(out / name)["settings"]["dilation_px"] == 2
        assert json.loads((out / name / "config.json").read_text())["dilation_px"] == 2


def test_cli_batch_names_the_changed_setting(dataset, tmp_path):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    out = tmp_path / "results"
    run_batch(dataset, out, config=GIVEN, progress=False, only=["vine_a"])
    result = CliRunner().invoke(app, ["vine", "batch", str(dataset), "--out", str(out)])  # model labels
    assert result.exit_code == 2 and "other settings" in result.output and "labels: 'given' -> 'model'" in result.output
    assert "Traceback" not in result.output and not (out / "vine_b").exists()


def test_settings_hash_follows_checkpoint_content_and_pruning_model(tmp_path):
    from phenoskel.vine.pruning import PruningModel

    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"weights 1")
    b.write_bytes(b"weights 1")
    moved = {settings_hash(pipeline_settings(VinePipelineConfig(checkpoint=str(p)))) for p in (a, b)}
    assert len(moved) == 1  # the same checkpoint in another place is the same setting
    b.write_bytes(b"weights 2")
    assert settings_hash(pipeline_settings(VinePipelineConfig(checkpoint=str(b)))) not in moved
    model = PruningModel(features=("cane_voxels",), mean=np.array([1.0]), std=np.array([2.0]), coef=np.array([0.5]), intercept=0.1)
    other = PruningModel(features=("cane_voxels",), mean=np.array([1.0]), std=np.array([2.0]), coef=np.array([0.6]), intercept=0.1)
    hashes = {settings_hash(pipeline_settings(GIVEN, m)) for m in (None, model, other)}
    assert len(hashes) == 3
    assert settings_difference(pipeline_settings(GIVEN, model), pipeline_settings(GIVEN, other)) == [
        "pruning_model.coef: [0.5] -> [0.6]"]


def test_find_scans_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        find_scans(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no scan folders"):
        find_scans(tmp_path / "empty")
    with pytest.raises(ValueError, match="workers"):
        run_batch(tmp_path, tmp_path / "out", workers=0)
