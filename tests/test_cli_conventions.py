"""Conventions of every command: fixed-value options are choices (listed by --help, a wrong
value is one line and exit 2), usage errors on one line, --verbose/--quiet logging and
progress bars, class ids defined once."""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import get_args, get_type_hints

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.cli._common import reset_verbosity, set_verbosity
from phenoskel.progress import print_line, progress_bar, progress_shown, show_progress, track

runner = CliRunner()
SRC = Path(__file__).resolve().parent.parent / "src" / "phenoskel"


def _one_line(result) -> str:
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("phenoskel: error:") and "Traceback" not in result.output, result.output
    return lines[0]


@pytest.mark.parametrize("args, option, value, choices", [
    (["synth", "vines", "--out", "{tmp}/o", "--lighting", "dusk"], "--lighting", "dusk", ("night", "day", "mixed")),
    (["sorghum", "run", "{tmp}", "--out", "{tmp}/o", "--ablation", "nope"], "--ablation", "nope",
     ("none", "no-shift", "no-final-opt", "full-cloud-icp", "kinematics")),
    (["skeletonize", "{tmp}/cloud.ply", "--out", "{tmp}/o", "--units", "km"], "--units", "km", ("m", "mm", "auto")),
    (["vine", "batch", "{tmp}", "--out", "{tmp}/o", "--labels", "painted"], "--labels", "painted", ("model", "given")),
    (["seg", "eval", "{tmp}", "--out", "{tmp}/o", "--split", "testing"], "--split", "testing", ("test", "val", "train", "all")),
    (["sorghum", "seeds", "predict", "{tmp}", "--out", "{tmp}/o", "--device", "tpu"], "--device", "tpu", ("auto", "cpu", "cuda")),
    (["config", "show", "maize"], "pipeline", "maize", ("vine", "sorghum")),
])
def test_a_value_outside_the_choices_is_one_line_naming_them(tmp_path, args, option, value, choices):
    line = _one_line(runner.invoke(app, [a.format(tmp=tmp_path) for a in args]))
    assert option in line and repr(value) in line, line
    assert all(repr(choice) in line for choice in choices), line
    assert not (tmp_path / "o").exists()  # refused before anything runs


@pytest.mark.parametrize("command, choices", [
    (["vine", "run"], "model|given"),
    (["vine", "batch"], "model|given"),
    (["synth", "vines"], "night|day|mixed"),
    (["synth", "panicles"], "lab|field"),
    (["skeletonize"], "m|mm|auto"),
    (["seg", "train"], "unet|fcn|bisenet|segformer"),
    (["seg", "train"], "poly|cosine"),
    (["seg", "eval"], "test|val|train|all"),
    (["seg", "predict"], "auto|cpu|cuda"),
    (["sorghum", "run"], "auto|model|baseline|truth"),
    (["sorghum", "run"], "none|no-shift|no-final-opt|full-cloud-icp|kinematics"),
    (["sorghum", "seeds", "eval"], "whole|tiles"),
    (["sorghum", "seeds", "eval"], "network|baseline"),
    (["sorghum", "regress"], "truth.seed_count|truth.counted_seeds"),
])
def test_help_lists_the_choices(command, choices):
    result = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "250"})  # wide: no wrapped choice lists
    assert result.exit_code == 0, result.output
    assert choices in result.output, result.output


def test_the_command_line_choices_are_the_librarys():
    from phenoskel.cli import seg, skeleton, sorghum, synth, vine
    from phenoskel.segmentation.models import MODELS
    from phenoskel.skeleton.scale import UNIT_TO_METRES
    from phenoskel.sorghum.pipeline import ABLATIONS, SEED_SOURCES
    from phenoskel.sorghum.seed_eval import METHODS
    from phenoskel.sorghum.seed_tiles import MODES
    from phenoskel.synth.panicles import BACKGROUNDS, SPECIES
    from phenoskel.vine.pipeline import VinePipelineConfig

    assert get_args(sorghum.Ablation) == ABLATIONS and get_args(sorghum.SeedSource) == SEED_SOURCES
    assert get_args(sorghum.Method) == METHODS and set(get_args(sorghum.Mode)) == set(MODES)
    assert get_args(synth.Species) == ("all", *SPECIES) and get_args(synth.Background) == BACKGROUNDS
    assert set(get_args(skeleton.Units)) == {*UNIT_TO_METRES, "auto"}
    assert get_args(vine.Labels) == get_args(get_type_hints(VinePipelineConfig)["labels"])
    assert set(get_args(seg.Model)) == set(MODELS) - {"seed_unet"}  # the seed network is not a cane model


@pytest.mark.parametrize("args, words", [
    (["vine", "run", "scan"], ["missing option", "'--out'"]),
    (["vine", "run", "scan", "-o", "x", "--bogus"], ["no such option", "--bogus"]),
    (["vine", "runn"], ["no such command", "'runn'"]),
    (["--verbose", "--quiet", "config", "show", "vine"], ["--verbose and --quiet"]),
])
def test_usage_errors_are_one_line(args, words):
    line = _one_line(runner.invoke(app, args))
    for word in words:
        assert word in line, line
    assert "--help" in line  # where to look


def test_a_group_without_a_command_still_shows_its_help():
    result = runner.invoke(app, ["vine"])
    assert "phenoskel: error" not in result.output and "pruning-weight" in result.output


def test_log_lines_follow_verbose_and_quiet(capsys):
    log = logging.getLogger("phenoskel.test_cli_conventions")
    expected = {
        "": ["working", "phenoskel: warning: careful"],
        "verbose": ["phenoskel: debug: details", "working", "phenoskel: warning: careful"],
        "quiet": ["phenoskel: warning: careful"],
    }
    try:
        for level, lines in expected.items():
            set_verbosity(verbose=level == "verbose", quiet=level == "quiet")
            log.debug("details")
            log.info("working")
            log.warning("careful")
            assert capsys.readouterr().err.splitlines() == lines, level
            assert progress_shown() is (level != "quiet")
    finally:
        reset_verbosity()


def test_log_lines_go_above_a_progress_bar(capsys):
    log = logging.getLogger("phenoskel.test_cli_conventions")
    try:
        set_verbosity()
        assert print_line("no bar") is False
        with progress_bar(2, what="scans") as bar:
            log.warning("scan_0 looks odd")  # printed through the bar's console, which redraws the bar below it
            bar.advance(note="scan_0")
            assert print_line("a line") is True
        err = capsys.readouterr().err
        assert "phenoskel: warning: scan_0 looks odd\n" in err and "a line\n" in err and "scans" in err
        assert "no bar" not in err
    finally:
        reset_verbosity()


def test_quiet_hides_the_progress_bar_not_the_result(tmp_path):
    args = ["synth", "vines", "--count", "1", "--resolution", "64x54"]
    shown = runner.invoke(app, [*args, "--out", str(tmp_path / "a")])
    quiet = runner.invoke(app, ["--quiet", *args, "--out", str(tmp_path / "b")])
    assert shown.exit_code == quiet.exit_code == 0, shown.output + quiet.output
    assert progress_shown() and logging.getLogger("phenoskel").level == logging.NOTSET  # undone after the command
    assert "vines" in shown.stderr and "1/1" in shown.stderr  # the bar, on stderr
    assert quiet.stderr == ""
    assert "1 vines written" in shown.stdout and "1 vines written" in quiet.stdout


def test_verbose_shows_the_seconds_of_each_stage(tmp_path):
    from phenoskel.pointcloud import PointCloud, write_cloud
    from phenoskel.synth.cane_sampling import sample_cane_surfaces

    points, _ = sample_cane_surfaces([np.array([[0, 0, 1.0], [0.4, 0, 1.0]])], [np.full(2, 0.005)], n_points=1500, rng=0)
    cloud = tmp_path / "cane.ply"
    write_cloud(cloud, PointCloud(points))
    plain = runner.invoke(app, ["skeletonize", str(cloud), "-o", str(tmp_path / "a"), "--no-png"])
    verbose = runner.invoke(app, ["-v", "skeletonize", str(cloud), "-o", str(tmp_path / "b"), "--no-png"])
    assert plain.exit_code == verbose.exit_code == 0, plain.output + verbose.output
    assert re.search(r"phenoskel: debug: skeleton: \w+ took \d", verbose.stderr), verbose.stderr
    assert "debug" not in plain.output and plain.stdout.splitlines()[0] == verbose.stdout.splitlines()[0]


def test_progress_bars_on_stderr_unless_hidden(capsys):
    try:
        assert list(track(range(3), what="steps")) == [0, 1, 2]
        assert "steps" in capsys.readouterr().err
        with progress_bar(2, what="hidden", enabled=False) as bar:
            bar.advance(2, note="done")
            bar.print("not shown")
        show_progress(False)
        assert list(track(["a"], what="also hidden")) == ["a"]
        assert capsys.readouterr().err == ""
    finally:
        show_progress(True)


def test_class_ids_are_defined_once():
    from phenoskel import classes, datasets, segmentation
    from phenoskel.synth import panicles, vines

    assert segmentation.CLASS_NAMES is classes.CLASS_NAMES is datasets.CLASS_NAMES
    assert [classes.CLASS_NAMES[i] for i in (classes.BACKGROUND, classes.CANE, classes.CORDON, classes.POST)] == \
        ["background", "cane", "cordon", "post"]
    assert datasets.PANICLE_CLASS_NAMES is classes.PANICLE_CLASS_NAMES
    assert (vines.CANE, vines.SIGN, panicles.SEED, panicles.FIELD) == (classes.CANE, classes.SIGN, classes.SEED, classes.FIELD)
    # No other module gives a class of a label map its number (the seed network's own output
    # classes, background / seed / boundary, are not label-map classes).
    names = "BACKGROUND|CANE|CORDON|POST|LEAF|SIGN|SEED|GLUME|BRANCH|STEM|LABEL|FIELD"
    assignment = re.compile(rf"^(?:\w+\s*,\s*)*(?:{names})\s*(?:,\s*\w+\s*)*(?::\s*int\s*)?=\s*\d", re.M)
    found = [str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if assignment.search(p.read_text())]
    assert found == ["sorghum/seed_decode.py"], found  # classes.py numbers them by position
    literal = re.compile(r"class_id=\d|class_map == [1-9]")  # the renderer's own examples draw any class
    assert not [p.name for p in SRC.rglob("*.py") if p.parent.name != "render" and literal.search(p.read_text())]
