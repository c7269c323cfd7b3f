"""Every command writes only inside its --out and never over an input or a folder it did not write."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.outputs import MANIFEST, read_manifest, write_manifest

runner = CliRunner()

# Every command with an --out, and arguments that reach the --out check (inputs need not exist:
# the check comes before anything is read).
COMMANDS = {
    "vine run": lambda src: ["vine", "run", str(src)],
    "vine batch": lambda src: ["vine", "batch", str(src)],
    "vine pruning-weight": lambda src: ["vine", "pruning-weight", str(src)],
    "skeletonize": lambda src: ["skeletonize", str(src)],
    "seg train": lambda src: ["seg", "train", str(src)],
    "seg eval": lambda src: ["seg", "eval", str(src)],
    "seg predict": lambda src: ["seg", "predict", str(src)],
    "synth vines": lambda src: ["synth", "vines", "--count", "1"],
    "synth panicles": lambda src: ["synth", "panicles", "--count", "1"],
    "sorghum seeds train": lambda src: ["sorghum", "seeds", "train", str(src)],
    "sorghum seeds tune": lambda src: ["sorghum", "seeds", "tune", str(src)],
    "sorghum seeds eval": lambda src: ["sorghum", "seeds", "eval", str(src)],
    "sorghum seeds predict": lambda src: ["sorghum", "seeds", "predict", str(src)],
    "sorghum run": lambda src: ["sorghum", "run", str(src)],
    "sorghum batch": lambda src: ["sorghum", "batch", str(src)],
    "sorghum regress": lambda src: ["sorghum", "regress", str(src)],
    "demo": lambda src: ["demo"],
}
# Commands whose --out is one file, not a folder: their --out rule (new or their own earlier
# file, never another file, a folder or a path inside an input) is tested beside them.
FILE_COMMANDS = {"report": "tests/test_report.py"}


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _commands_with_out(group, prefix=()):
    import typer.main

    click_group = typer.main.get_command(group)
    found = []

    def walk(command, path):
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                walk(sub, (*path, name))
        elif any("--out" in getattr(p, "opts", ()) for p in command.params):
            found.append(" ".join(path))

    walk(click_group, prefix)
    return sorted(found)


def test_the_list_covers_every_command_with_an_out():
    assert _commands_with_out(app) == sorted([*COMMANDS, *FILE_COMMANDS])


def test_every_out_option_has_the_short_form_o():
    import typer.main

    def walk(command, path):
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                yield from walk(sub, (*path, name))
        for param in getattr(command, "params", ()):
            if "--out" in getattr(param, "opts", ()):
                yield " ".join(path), param.opts

    missing = [name for name, opts in walk(typer.main.get_command(app), ()) if "-o" not in opts]
    assert missing == []


def _refused(result) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("phenoskel: error: --out"), result.output
    return lines[0]


@pytest.fixture
def foreign(tmp_path):
    folder = tmp_path / "my_folder"
    (folder / "sub").mkdir(parents=True)
    (folder / "notes.txt").write_text("the user's own files")
    (folder / "sub" / "data.bin").write_bytes(b"\x00\x01")
    return folder


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("force", [False, True])
def test_every_command_refuses_a_foreign_folder(command, force, foreign, tmp_path):
    before = _tree(foreign)
    args = [*COMMANDS[command](tmp_path / "input"), "--out", str(foreign), *(["--force"] if force else [])]
    message = _refused(runner.invoke(app, args))
    assert "did not write" in message and str(foreign) in message
    assert _tree(foreign) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_folder"]  # nothing written beside it


@pytest.mark.parametrize("command", sorted(set(COMMANDS) - {"synth vines", "synth panicles", "demo"}))
def test_every_command_refuses_its_input_and_folders_around_or_inside_it(command, tmp_path):
    source = tmp_path / "data"
    (source / "frames").mkdir(parents=True)
    (source / "scan.json").write_text("{}")
    before = _tree(source)
    for out, why in ((source, "is the input"), (tmp_path, "holds the input"), (source / "results", "lies inside the input")):
        message = _refused(runner.invoke(app, [*COMMANDS[command](source), "--out", str(out), "--force"]))
        assert why in message, message
    assert _tree(source) == before and sorted(p.name for p in source.iterdir()) == ["frames", "scan.json"]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_refuses_another_commands_result_without_force(command, tmp_path):
    out = tmp_path / "result"
    out.mkdir()
    write_manifest(out, "some other command")
    (out / "kept.txt").write_text("kept")
    message = _refused(runner.invoke(app, [*COMMANDS[command](tmp_path / "input"), "--out", str(out)]))
    assert "--force" in message and (out / "kept.txt").is_file()


def test_vine_run_into_its_own_scan_keeps_the_raw_data(tmp_path):
    from _vine_scan import tiny_scan_folder

    scan = tiny_scan_folder(tmp_path)
    before = _tree(scan)
    for out in (scan, scan / "frames", tmp_path):
        _refused(runner.invoke(app, ["vine", "run", str(scan), "--out", str(out), "--labels", "given", "--force"]))
    assert _tree(scan) == before


def test_vine_batch_into_its_dataset_keeps_every_scan(tmp_path):
    from _vine_scan import tiny_scan_folder

    dataset = tmp_path / "dataset"
    dataset.mkdir()
    tiny_scan_folder(dataset)
    before = _tree(dataset)
    for out in (dataset, dataset / "tiny", dataset / "results"):
        _refused(runner.invoke(app, ["vine", "batch", str(dataset), "--out", str(out), "--labels", "given", "--force"]))
    assert _tree(dataset) == before


def test_pruning_weight_save_model_is_not_written_over_the_table(tmp_path):
    table = tmp_path / "table.csv"
    table.write_text("scan,pruning_weight\nvine_a,1.0\n")
    result = runner.invoke(app, ["vine", "pruning-weight", str(table), "--save-model", str(table)])
    assert result.exit_code == 2 and "--save-model" in result.output and "is the input" in result.output
    assert table.read_text() == "scan,pruning_weight\nvine_a,1.0\n"


def _cane_cloud(path: Path, length: float) -> Path:
    from phenoskel.pointcloud import PointCloud, write_cloud
    from phenoskel.synth.cane_sampling import sample_cane_surfaces

    points, _ = sample_cane_surfaces([np.array([[0, 0, 1.0], [length, 0, 1.0]])], [np.full(2, 0.005)], n_points=1500, rng=0)
    write_cloud(path, PointCloud(points))
    return path


def test_skeletonize_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "skeleton"
    first = runner.invoke(app, ["skeletonize", str(_cane_cloud(tmp_path / "a.ply", 0.4)), "--out", str(out)])
    assert first.exit_code == 0, first.output
    assert (out / "skeleton.png").is_file() and read_manifest(out)["command"] == "skeletonize"
    old_csv = (out / "segments.csv").read_bytes()
    second = runner.invoke(app, ["skeletonize", str(_cane_cloud(tmp_path / "b.ply", 0.25)), "--out", str(out), "--no-png"])
    assert second.exit_code == 0, second.output
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MANIFEST, "skeleton.ply", "segments.csv", "skeleton.swc", "skeleton_config.json", "skeleton_scale.json"])  # no stale skeleton.png
    assert (out / "segments.csv").read_bytes() != old_csv
    assert f"wrote {out / 'skeleton.ply'}" in second.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply", "b.ply", "skeleton"]


def test_seg_predict_names_cannot_leave_the_results_folder(tmp_path):
    import cv2
    import torch

    from phenoskel.segmentation.infer import predict_folder
    from phenoskel.segmentation.models import build_model

    torch.manual_seed(0)
    model = build_model("unet", width=4, depth=2).eval()
    image = tmp_path / "in" / "image.png"
    image.parent.mkdir()
    cv2.imwrite(str(image), np.zeros((40, 48, 3), np.uint8))
    out = tmp_path / "a" / "b" / "out"
    names = ["../../../escaped", "/tmp/absolute_escape", "scan/../../up", "..", "vine_a/side_00"]
    written = predict_folder(model, [(n, image) for n in names], out, tile=None, progress=False)
    inside = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {p.relative_to(out).as_posix() for p in written} == {
        "__/__/__/escaped.png", "tmp/absolute_escape.png", "scan/__/__/up.png", "__.png", "vine_a/side_00.png"}
    assert len(inside) == 2 * len(names)
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file() and out not in p.parents) == ["image.png"]
    assert not Path("/tmp/absolute_escape.png").exists()
    with pytest.raises(ValueError, match="same output file"):
        predict_folder(model, [("a/b", image), ("/a/b", image)], tmp_path / "twice", tile=None, progress=False)
    assert not (tmp_path / "twice").exists()


def test_vine_run_frame_names_cannot_leave_the_results_folder(tmp_path, monkeypatch):
    import dataclasses

    from _vine_scan import tiny_scan_folder
    from phenoskel.vine import pipeline

    scan_folder = tiny_scan_folder(tmp_path / "scans")
    load = pipeline.load_scan
    evil = {"side_00": "../../../side_00", "side_01": "/tmp/abs/side_01", "down_00": "..\\down_00", "down_01": "a/../down_01"}

    def renamed(path):
        scan = load(path)
        scan.frames = [dataclasses.replace(f, name=evil[f.name]) for f in scan.frames]
        return scan

    monkeypatch.setattr(pipeline, "load_scan", renamed)
    out = tmp_path / "deep" / "result"
    pipeline.run_scan(scan_folder, out, pipeline.VinePipelineConfig(labels="given"))
    masks = sorted(p.name for p in (out / "masks").iterdir())
    assert masks == sorted(["___.._.._side_00.png", "_tmp_abs_side_01.png", "___down_00.png", "a_.._down_01.png"])
    assert len(list((out / "figures").glob("overlay_*.png"))) == 4
    outside = [p for p in tmp_path.rglob("*") if p.is_file() and out not in p.parents and scan_folder not in p.parents]
    assert outside == [] and not Path("/tmp/abs").exists()
    assert set(json.loads((out / "phenotypes.json").read_text())["iou_per_image"]) == set(evil.values())
