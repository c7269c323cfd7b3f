"""Tests of phenoskel.batch: every scan, resumable after a kill, failures reported (issue 6)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from _vine_scan import tiny_scan_folder
from phenoskel.batch import find_scans, run_batch
from phenoskel.vine.pipeline import VinePipelineConfig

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


def test_batch_resumes_after_a_killed_run(dataset, tmp_path):
    out = tmp_path / "results"
    command = [sys.executable, "-m", "phenoskel.cli", "vine", "batch", str(dataset), "--out", str(out),
               "--labels", "given", "--no-overlays"]
    process = subprocess.Popen([sys.executable, "-c", "from phenoskel.cli import main; main()", *command[3:]],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    finished = out / "vine_a" / "phenotypes.json"
    deadline = time.monotonic() + 50
    while not finished.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # killed while vine_b runs (or just after)
    process.wait()
    assert finished.exists()
    stamp = finished.stat().st_mtime_ns
    if (out / "vine_b" / "phenotypes.json").exists():  # the kill came too late: make vine_b unfinished
        shutil.rmtree(out / "vine_b")
    result = run_batch(dataset, out, config=GIVEN, progress=False)
    assert result.skipped == ["vine_a"] and result.computed == ["vine_b"] and not result.failed
    assert finished.stat().st_mtime_ns == stamp  # not recomputed
    assert pd.read_csv(out / "phenotypes.csv")["status"].tolist() == ["ok", "ok"]
    assert not list(out.glob(".*partial"))


def test_batch_with_two_workers(dataset, tmp_path):
    result = run_batch(dataset, tmp_path / "results", config=GIVEN, workers=2, progress=False)
    assert result.computed == ["vine_a", "vine_b"] and not result.failed


def test_find_scans_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        find_scans(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no scan folders"):
        find_scans(tmp_path / "empty")
    with pytest.raises(ValueError, match="workers"):
        run_batch(tmp_path, tmp_path / "out", workers=0)
