"""The dask executor of phenoskel.batch: the same table as local processes, a killed worker
survived with every scan once, an unreachable scheduler named in one line (exit 2).

The dask workers of a LocalCluster start with "spawn", which hands them this process's
``sys.path``: they import this module by name, so the crops below are pickled by reference
like the shipped ones.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import socket
import uuid
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

pytest.importorskip("dask.distributed")

from _vine_scan import tiny_scan_folder
from phenoskel import atomic, batch
from phenoskel.batch import SORGHUM, run_batch, run_crop_batch
from phenoskel.cli import app
from phenoskel.outputs import result_folder, settings_hash
from phenoskel.vine.pipeline import VinePipelineConfig

GIVEN = VinePipelineConfig(labels="given", overlays=False)


@pytest.fixture
def vines(tmp_path):
    root = tmp_path / "dataset"
    root.mkdir()
    tiny_scan_folder(root).rename(root / "vine_a")
    shutil.copytree(root / "vine_a", root / "vine_b")
    pd.DataFrame({"scan": ["vine_a", "vine_b"], "pruning_weight_kg": [0.5, 0.7]}).to_csv(root / "dataset.csv", index=False)
    return root


def test_processes_and_dask_give_the_same_table(vines, tmp_path):
    processes, dask = tmp_path / "processes", tmp_path / "dask"
    first = run_batch(vines, processes, config=GIVEN, workers=2, progress=False)
    second = run_batch(vines, dask, config=GIVEN, workers=2, executor="dask", progress=False)
    assert first.computed == second.computed == ["vine_a", "vine_b"] and not first.failed and not second.failed
    for name in ("phenotypes.csv", "phenotypes.parquet"):
        assert (processes / name).read_bytes() == (dask / name).read_bytes(), name
    for scan in ("vine_a", "vine_b"):
        for file in ("phenotypes.json", "clouds/cane.ply", "skeleton/skeleton.ply"):
            assert (processes / scan / file).read_bytes() == (dask / scan / file).read_bytes(), (scan, file)
    again = run_batch(vines, dask, config=GIVEN, workers=2, executor="dask", progress=False)  # resumed: nothing to do
    assert again.skipped == ["vine_a", "vine_b"] and again.computed == []


# --- a panicle crop whose runner kills its own worker the first time it meets one scan --------

def _settings(config, options) -> dict:
    return {"count": {"sigma": 0.00066}}


def _run_or_die(scan: Path, out: Path, config, options) -> None:
    """Write the result like run_panicle_scan; on the first attempt at ``options["kill"]``,
    SIGKILL this worker process half-way through writing its ``.partial`` folder."""
    attempts = Path(options["attempts"])
    atomic.write_text(attempts / f"{scan.name}.{uuid.uuid4().hex}", "")  # one file per attempt
    settings = _settings(config, options)
    with result_folder(out, command="sorghum run", manifest={"settings_hash": settings_hash(settings), "settings": settings}) as folder:
        atomic.write_json(folder / "timings.json", {"total": 0.1})
        marker = attempts / "killed"
        if scan.name == options["kill"] and not marker.exists():
            marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        atomic.write_json(folder / "result.json", {"scan": scan.name, "seed_count": 1000 + int(scan.name[-1])})


def _no_config():
    return None


DYING = dataclasses.replace(SORGHUM, run=_run_or_die, settings=_settings, default_config=_no_config)


@pytest.fixture
def panicles(tmp_path):
    root = tmp_path / "panicles"
    for number in range(4):
        (root / f"panicle_000{number}").mkdir(parents=True)
        (root / f"panicle_000{number}" / "scan.json").write_text("{}")
    return root


def test_a_killed_dask_worker_is_survived_with_every_scan_once(panicles, tmp_path):
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    out = tmp_path / "results"
    options = {"kill": "panicle_0001", "attempts": str(attempts)}
    result = run_crop_batch(DYING, panicles, out, options=options, workers=2, executor="dask", progress=False)
    assert (attempts / "killed").is_file()  # a worker did die
    assert not result.failed and result.computed == [f"panicle_000{n}" for n in range(4)]
    table = pd.read_csv(out / "counts.csv")
    assert table["scan"].tolist() == [f"panicle_000{n}" for n in range(4)]  # every row once
    assert table["status"].tolist() == ["ok"] * 4 and table["seed_count"].tolist() == [1000, 1001, 1002, 1003]
    runs = sorted(p.name.split(".")[0] for p in attempts.glob("panicle_*"))
    assert runs == ["panicle_0000", "panicle_0001", "panicle_0001", "panicle_0002", "panicle_0003"]  # only the killed one twice
    assert sorted(p.name for p in out.iterdir()) == [".phenoskel.json", "counts.csv", "counts.parquet",
                                                     *[f"panicle_000{n}" for n in range(4)], "timings.csv"]


def test_a_finished_scan_is_not_run_again_by_a_rerun_task(panicles, tmp_path):
    """What a task the scheduler reruns (its worker died after the scan finished) does."""
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    options = {"kill": "none", "attempts": str(attempts)}
    out = tmp_path / "results"
    run_crop_batch(DYING, panicles, out, options=options, progress=False, only=["panicle_0000"])
    digest = settings_hash(_settings(None, options))
    assert batch._run_one(DYING, panicles / "panicle_0000", out / "panicle_0000", None, options, digest) is None
    assert len(list(attempts.glob("panicle_0000.*"))) == 1


# --- bad input ----------------------------------------------------------------------------

def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_unreachable_scheduler_is_one_line_and_exit_2(vines, tmp_path, monkeypatch):
    monkeypatch.setattr(batch, "SCHEDULER_TIMEOUT", 1.0)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    out = tmp_path / "results"
    result = CliRunner().invoke(app, ["vine", "batch", str(vines), "--out", str(out), "--labels", "given",
                                      "--no-overlays", "--executor", "dask", "--scheduler", address])
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("phenoskel: error:")]
    assert len(errors) == 1 and f"dask scheduler {address} is unreachable" in errors[0], result.output
    assert "Traceback" not in result.output
    assert not (out / "vine_a").exists()


def test_cli_scheduler_without_dask_and_an_unknown_executor_are_refused(panicles, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["sorghum", "batch", str(panicles), "--out", str(tmp_path / "r"),
                                 "--scheduler", "tcp://127.0.0.1:8786"])
    assert result.exit_code == 2 and "a scheduler (tcp://127.0.0.1:8786) needs the dask executor" in result.output
    result = runner.invoke(app, ["sorghum", "batch", str(panicles), "--out", str(tmp_path / "r"), "--executor", "threads"])
    assert result.exit_code == 2 and "processes" in result.output and "dask" in result.output
    with pytest.raises(ValueError, match="executor must be one of processes, dask, got 'threads'"):
        run_crop_batch(DYING, panicles, tmp_path / "r", executor="threads", progress=False)


def _task_threads(processes):
    import torch

    return batch._share_worker_cores(processes), torch.get_num_threads()


def test_a_dask_task_runs_on_its_share_of_the_cores():
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cluster, \
            Client(cluster, set_as_default=False) as client:
        threads, torch_threads = client.submit(_task_threads, 2, pure=False).result()
    assert threads == torch_threads == max(1, (os.cpu_count() or 1) // 4)
