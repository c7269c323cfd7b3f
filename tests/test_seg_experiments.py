"""The Ch. 4 experiment runner: seeds, shared runs trained once, resume, summaries with intervals."""

import json
import math
import sys
from pathlib import Path

import pytest
import torch
from _seg_toy import write_toy_folder

from phenoskel.segmentation.train import load_weights_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import seg_experiments  # noqa: E402


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_folder(tmp_path_factory.mktemp("toy"), vines=6, views=2, h=140, w=150)


def test_run_trains_each_config_once_per_seed_and_resumes(toy, tmp_path):
    options = dict(epochs=1, crops_per_epoch=8, augment_crops_per_epoch=8, final_run=None, parts={"models", "sizes"},
                   val_every=1, seeds=(0, 1), train_images=None, patience=1, sizes=(2, None), device="cpu")
    seg_experiments.run(toy, tmp_path, **options)
    runs = sorted(p.name for p in (tmp_path / "runs").iterdir())
    # 4 models x 2 seeds, plus the 2-image UNet x 2 seeds; the all-image UNet is the models' UNet
    assert len(runs) == 10
    models = json.loads((tmp_path / "fig4_5_models.json").read_text())
    assert [s["name"] for s in models["summary"]] == ["unet", "fcn", "bisenet", "segformer"]
    unet = models["summary"][0]
    assert unet["macro_f1"]["n"] == 2 and len(unet["f1"]) == 6 and unet["test_images"] >= 1
    assert unet["macro_f1"]["ci95"] >= 0 and all(isinstance(s, bool) for s in unet["settled"])
    versus = models["versus_reference"]  # Welch over the 2 seeds, every pair of models
    against_unet = [t["name"] for t in versus if t["reference"] == "unet"]
    assert against_unet == ["fcn", "bisenet", "segformer"] and versus[0]["macro_f1"]["n"] == [2, 2]
    pairs = {frozenset((t["name"], t["reference"])) for t in versus}
    assert len(pairs) == 6
    for score in ("macro_f1", "cane_f1"):
        p = versus[0][score]["p"]
        assert math.isnan(p) or 0 <= p <= 1  # NaN where neither model's 2 seeds differ
    sizes = json.loads((tmp_path / "data_size.json").read_text())
    assert len(sizes["summary"]) == 2 and sizes["runs"][-1]["run"] in {r["run"] for r in models["runs"]}
    table = (tmp_path / "fig4_5_models.md").read_text()
    assert "| unet | 2 |" in table and "macro (present)" in table and "Against unet" in table
    assert "| segformer | 1 |" in table and table.count(" | cpu |") == 8  # every run's own row
    assert (tmp_path / "data_size.png").stat().st_size > 0
    minutes = json.loads((tmp_path / "runs" / runs[0] / "run.json").read_text())["minutes"]
    weights = {r: (tmp_path / "runs" / r / "resume.pt").stat().st_mtime_ns for r in runs}
    seg_experiments.run(toy, tmp_path, **options)  # everything is finished: nothing trains again
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == runs
    assert {r: (tmp_path / "runs" / r / "resume.pt").stat().st_mtime_ns for r in runs} == weights
    assert json.loads((tmp_path / "runs" / runs[0] / "run.json").read_text())["minutes"] == minutes


def test_summary_of_one_seed_has_no_interval():
    rows = [{"test": {"macro_f1": 0.5, "macro_f1_present": 0.6, "f1": [0.5, 0.5], "images": 2}, "minutes": 1.0,
             "settled": False, "epochs_run": 3}]
    summary = seg_experiments.summarise(rows)
    assert summary["macro_f1"]["mean"] == 0.5 and summary["macro_f1"]["ci95"] != summary["macro_f1"]["ci95"]


def test_records_carry_finished_runs_to_a_fresh_out_folder(toy, tmp_path):
    options = dict(epochs=1, crops_per_epoch=8, augment_crops_per_epoch=8, final_run=None, parts={"sizes"},
                   val_every=1, seeds=(0,), train_images=None, patience=1, sizes=(2,), device="cpu")
    records = tmp_path / "records"
    seg_experiments.run(toy, tmp_path / "first", records=records, **options)
    recorded = sorted(p.name for p in records.iterdir())
    assert len(recorded) == 2  # the all-image UNet and the 2-image one
    seg_experiments.run(toy, tmp_path / "second", records=records, **options)
    assert not (tmp_path / "second" / "runs").exists()  # nothing trained again
    first = json.loads((tmp_path / "first" / "data_size.json").read_text())["summary"]
    second = json.loads((tmp_path / "second" / "data_size.json").read_text())["summary"]
    assert first == second
    # report only: a size not recorded is left out, nothing is trained
    seg_experiments.run(toy, tmp_path / "report", records=records, report_only=True, **{**options, "sizes": (1, 2)})
    assert not (tmp_path / "report" / "runs").exists()
    report = json.loads((tmp_path / "report" / "data_size.json").read_text())["summary"]
    assert report == second
    with pytest.raises(SystemExit, match="--records"):
        seg_experiments.run(toy, tmp_path / "report", report_only=True, **options)
    row = json.loads((records / recorded[0]).read_text())
    assert row["data"]["size"] == "150x140" and row["data"]["images"] == 12  # the same names at another scale differ
    assert row["untimed_epochs"] == 0 and row["minutes"] > 0
    (records / recorded[0]).write_text(json.dumps({**row, "data": {"images": 1, "names": "other"}}))
    with pytest.raises(SystemExit, match="another data set"):
        seg_experiments.run(toy, tmp_path / "third", records=records, **options)


def test_augmentations_picks_the_ablation_runs_to_train(toy, tmp_path):
    options = dict(epochs=1, crops_per_epoch=8, augment_crops_per_epoch=8, final_run=None, parts={"augment"},
                   val_every=1, seeds=(0,), train_images=None, patience=1, device="cpu")
    seg_experiments.run(toy, tmp_path, augmentations=("none", "geometric"), **options)
    study = json.loads((tmp_path / "fig4_7_augmentations.json").read_text())
    assert [s["name"] for s in study["summary"]] == ["none", "geometric"]
    # the UNet of the models study is the geometric run: two runs in all
    assert len(list((tmp_path / "runs").iterdir())) == 2
    # against the thesis's default and against no augmentation
    versus, back = study["versus_reference"]
    assert (versus["name"], versus["reference"]) == ("none", "geometric") and (back["name"], back["reference"]) == ("geometric", "none")
    assert versus["macro_f1"]["n"] == [1, 1] and math.isnan(versus["macro_f1"]["p"])  # one seed: no test
    assert back["macro_f1"]["difference"] == pytest.approx(-versus["macro_f1"]["difference"])
    table = (tmp_path / "fig4_7_augmentations.md").read_text()
    assert "Against geometric" in table and "Against none" in table
    assert "| run | seed 0 | macro-F1 | cane F1 |" in table  # the per-seed table
    # an ablation alone trains only itself, not the geometric UNet
    seg_experiments.run(toy, tmp_path / "alone", augmentations=("rotation",), **options)
    assert len(list((tmp_path / "alone" / "runs").iterdir())) == 1
    alone = json.loads((tmp_path / "alone" / "fig4_7_augmentations.json").read_text())
    assert [s["name"] for s in alone["summary"]] == ["rotation"] and alone["versus_reference"] == []


def test_run_lock_waits_for_a_live_call_and_not_for_a_killed_one(tmp_path, monkeypatch):
    import subprocess
    import sys

    (tmp_path / "lock").write_text("12345 another-host")  # left by a killed call, or copied: no lock held
    with seg_experiments._run_lock(tmp_path):
        pass
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(tmp_path / "lock")], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    calls = []

    def sleep(seconds):  # the other call ends while this one waits
        calls.append(seconds)
        holder.kill()
        holder.wait()

    monkeypatch.setattr(seg_experiments.time, "sleep", sleep)
    with seg_experiments._run_lock(tmp_path, poll_seconds=0.01):
        pass
    assert calls == [0.01]


def test_a_full_schedule_run_has_settled_when_its_last_validations_agree():
    def history(scores):
        return [{"val_macro_f1": v} for v in scores]

    assert seg_experiments._plateaued(history([0.5, None, 0.9, 0.905, None, 0.901, 0.899]))
    assert not seg_experiments._plateaued(history([0.8, 0.9, 0.9, 0.9]))  # still climbing 20 epochs ago
    assert not seg_experiments._plateaued(history([0.9, 0.9, None]))  # too few validations


def test_a_runs_time_adds_up_the_epochs_of_every_call():
    epochs = [{"epoch": 1}, {"epoch": 2, "seconds": 30.0, "cpu_seconds": 20.0}, {"epoch": 3, "seconds": 90.0, "cpu_seconds": 40.0}]
    # epoch 1 came from a call before epochs were timed
    assert seg_experiments._run_time(None, epochs) == {"minutes": 2.0, "cpu_minutes": 1.0, "untimed_epochs": 1}
    # a finished run keeps its recorded time; one recorded before the key has no untimed epochs
    assert seg_experiments._run_time({"minutes": 5.0, "cpu_minutes": 4.0}, epochs) == {
        "minutes": 5.0, "cpu_minutes": 4.0, "untimed_epochs": 0}


def test_a_killed_calls_epochs_are_in_the_runs_minutes(toy, tmp_path):
    options = dict(epochs=3, crops_per_epoch=8, augment_crops_per_epoch=8, final_run=None, parts={"sizes"},
                   val_every=1, seeds=(0,), train_images=None, patience=None, sizes=(), device="cpu")
    seg_experiments.run(toy, tmp_path, **options)
    (run_dir,) = (tmp_path / "runs").iterdir()
    history = json.loads((run_dir / "history.json").read_text())["history"]
    # as if a call had trained the run but was killed before writing run.json, the first epoch untimed
    (run_dir / "run.json").unlink()
    state = load_weights_file(run_dir / "resume.pt")
    state["history"] = json.dumps([{k: v for k, v in history[0].items() if "seconds" not in k}, *history[1:]])
    torch.save(state, run_dir / "resume.pt")
    records = tmp_path / "records"
    seg_experiments.run(toy, tmp_path, records=records, **options)
    row = json.loads((records / f"{run_dir.name}.json").read_text())
    assert row["untimed_epochs"] == 1
    assert row["minutes"] == pytest.approx(sum(h["seconds"] for h in history[1:]) / 60)
    assert "(+1 epochs untimed)" in seg_experiments._runs_table([{**row, "name": "unet", "seed": 0}])
    assert "(+? epochs untimed)" in seg_experiments._runs_table([{**row, "name": "unet", "seed": 0, "untimed_epochs": None}])


def test_the_docstring_examples_hold():
    import doctest

    assert doctest.testmod(seg_experiments).failed == 0
