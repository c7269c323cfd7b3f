"""``sorghum batch``: the shared batch machinery (phenoskel.batch) with the panicle crop, run
with a fake panicle pipeline (resume, failure isolation, settings, the counts table)."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import types

import pandas as pd
import pytest
from typer.testing import CliRunner

from phenoskel import atomic
from phenoskel.batch import SORGHUM, run_crop_batch
from phenoskel.cli import app
from phenoskel.outputs import result_folder, settings_hash

RUNS: list[str] = []


def fake_settings(config, options=None) -> dict:
    return {"count": {"sigma": 0.00066 if config is None else config["sigma"]}}


def fake_run(scan, out, config, options=None) -> None:
    """Stands in for phenoskel.sorghum.pipeline.run_panicle_scan: result.json + manifest hash."""
    RUNS.append(scan.name)
    if (scan / "broken").exists():
        raise ValueError(f"{scan}: frame lower_003 has no left image")
    settings = fake_settings(config)
    with result_folder(out, command="sorghum run", manifest={"settings_hash": settings_hash(settings), "settings": settings}) as folder:
        atomic.write_json(folder / "result.json", {"scan": scan.name, "seed_count": 1000 + len(RUNS), "views": 86,
                                                   "count": {"clusters": 3}})
        atomic.write_json(folder / "timings.json", {"total": 1.5})


def no_config():
    return None


FAKE = dataclasses.replace(SORGHUM, run=fake_run, settings=fake_settings, default_config=no_config)


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "panicles"
    for name in ("panicle_0000", "panicle_0001", "panicle_0002"):
        (root / name).mkdir(parents=True)
        (root / name / "scan.json").write_text("{}")
    (root / "panicle_0001" / "broken").write_text("")
    pd.DataFrame({"scan": ["panicle_0000", "panicle_0001", "panicle_0002"], "species": ["kafir_compact", "caudatum_red", "durra_dense"],
                  "seed_count": [3011, 2058, 2689], "visible_seeds": [2617, 2027, 1990],
                  "seed_weight_g": [79.9, 55.1, 88.0]}).to_csv(root / "dataset.csv", index=False)
    RUNS.clear()
    return root


def test_sorghum_batch_isolates_a_failure_and_resumes(dataset, tmp_path):
    out = tmp_path / "results"
    first = run_crop_batch(FAKE, dataset, out, progress=False)
    assert first.computed == ["panicle_0000", "panicle_0002"] and list(first.failed) == ["panicle_0001"]
    assert "lower_003" in first.failed["panicle_0001"] and not (out / "panicle_0001").exists()
    table = pd.read_csv(out / "counts.csv")
    assert table["scan"].tolist() == ["panicle_0000", "panicle_0001", "panicle_0002"]
    assert table["status"].tolist() == ["ok", "failed", "ok"]
    assert table["seed_count"].tolist()[::2] == [1001, 1003] and table["count.clusters"].tolist()[::2] == [3, 3]
    assert table["truth.seed_count"].tolist() == [3011, 2058, 2689]  # from dataset.csv, failed rows too
    assert table["truth.visible_seeds"].tolist() == [2617, 2027, 1990] and table["truth.species"][1] == "caudatum_red"
    assert table["truth.seed_weight_g"].tolist() == [79.9, 55.1, 88.0]
    assert pd.read_parquet(out / "counts.parquet")["scan"].tolist() == table["scan"].tolist()
    assert pd.read_csv(out / "timings.csv")["scan"].tolist() == ["panicle_0000", "panicle_0002"]
    stamp = (out / "panicle_0000" / "result.json").stat().st_mtime_ns
    (dataset / "panicle_0001" / "broken").unlink()
    RUNS.clear()
    second = run_crop_batch(FAKE, dataset, out, progress=False)
    assert RUNS == ["panicle_0001"] and second.skipped == ["panicle_0000", "panicle_0002"] and not second.failed
    assert (out / "panicle_0000" / "result.json").stat().st_mtime_ns == stamp  # finished: never touched again
    assert pd.read_csv(out / "counts.csv")["status"].tolist() == ["ok", "ok", "ok"]
    before = (out / "counts.csv").read_bytes()
    assert run_crop_batch(FAKE, dataset, out, progress=False).skipped == ["panicle_0000", "panicle_0001", "panicle_0002"]
    assert (out / "counts.csv").read_bytes() == before


def test_sorghum_batch_refuses_other_settings(dataset, tmp_path):
    out = tmp_path / "results"
    run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0000"])
    with pytest.raises(ValueError, match=r"panicle_0000 was computed with other settings \(count.sigma: 0.00066 -> 0.001\)"):
        run_crop_batch(FAKE, dataset, out, config={"sigma": 0.001}, progress=False)
    result = run_crop_batch(FAKE, dataset, out, config={"sigma": 0.001}, progress=False, force=True, only=["panicle_0000"])
    assert result.computed == ["panicle_0000"]


def test_sorghum_batch_names_a_bad_truth_cell(dataset, tmp_path):
    (dataset / "dataset.csv").write_text("scan,seed_count\npanicle_0000,many\n")
    with pytest.raises(ValueError, match=r"dataset.csv: row 1: column seed_count: 'many' is not a number"):
        run_crop_batch(FAKE, dataset, tmp_path / "results", progress=False)
    assert RUNS == []


def test_cli_sorghum_batch_imports_the_pipeline_lazily(dataset, tmp_path, monkeypatch):
    fake = types.ModuleType("phenoskel.sorghum.pipeline")
    fake.run_panicle_scan = lambda scan, out, config=None, *, force=False: fake_run(scan, out, config)
    fake.pipeline_settings = fake_settings
    fake.SorghumConfig = no_config
    monkeypatch.setitem(sys.modules, "phenoskel.sorghum.pipeline", fake)
    out = tmp_path / "results"
    result = CliRunner().invoke(app, ["sorghum", "batch", str(dataset), "--out", str(out)])
    assert result.exit_code == 1, result.output  # one panicle failed
    assert "2 computed, 0 already finished, 1 failed" in result.output and "failed panicle_0001" in result.output
    assert json.loads((out / "panicle_0000" / "result.json").read_text())["seed_count"] > 1000
    again = CliRunner().invoke(app, ["sorghum", "batch", str(dataset), "--out", str(out)])
    assert "0 computed, 2 already finished, 1 failed" in again.output


def test_sorghum_batch_removes_the_old_result_a_killed_swap_left_hidden(dataset, tmp_path):
    out = tmp_path / "results"
    run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0000"])
    leftover = out / ".panicle_0000.partial"  # what a worker killed right after a --force swap leaves
    with result_folder(tmp_path / "old", command="sorghum run") as folder:
        atomic.write_json(folder / "result.json", {"scan": "panicle_0000"})
    (tmp_path / "old").rename(leftover)
    foreign = out / ".panicle_0002.old"
    run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0000"])
    assert leftover.exists()  # marked after the finished result: another run still writing it, kept
    finished = (out / "panicle_0000" / ".phenoskel.json").stat().st_mtime_ns
    os.utime(leftover / ".phenoskel.json", ns=(finished - 10**9, finished - 10**9))  # the result it replaced: older
    run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0000"])
    assert not leftover.exists() and (out / "panicle_0000" / "result.json").is_file()
    run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0002"])
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert run_crop_batch(FAKE, dataset, out, progress=False, only=["panicle_0002"]).skipped == ["panicle_0002"]
    assert (foreign / "notes.txt").read_text() == "mine"  # not phenoskel's: left alone
