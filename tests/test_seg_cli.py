"""``phenoskel seg train / eval / predict`` end to end on tiny toy images."""

import json

from _seg_toy import write_toy_folder
from typer.testing import CliRunner

from phenoskel.cli import app

runner = CliRunner()
TINY = ["--width", "4", "--epochs", "2", "--crops-per-epoch", "8", "--batch-size", "4", "--crop-size", "32", "--no-rotation"]


def test_train_eval_predict(tmp_path):
    data = write_toy_folder(tmp_path / "data", vines=4, views=2)
    result = runner.invoke(app, ["seg", "train", str(data), "--out", str(tmp_path / "run"), *TINY])
    assert result.exit_code == 0, result.output
    assert "best validation macro-F1" in result.output and "background" in result.output
    meta = json.loads((tmp_path / "run" / "model.json").read_text())
    assert meta["train_config"]["augment"]["rotation"] is False and meta["train_config"]["width"] == 4
    assert (tmp_path / "run" / "scores_test.json").is_file() and (tmp_path / "run" / "dilation_test.png").is_file()

    ckpt = str(tmp_path / "run" / "model.pt")
    result = runner.invoke(app, ["seg", "eval", str(data), "--checkpoint", ckpt, "--split", "all", "--out", str(tmp_path / "ev"), "--no-dilation"])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "ev" / "scores_all.json").read_text())["support"][0] > 0

    result = runner.invoke(app, ["seg", "predict", str(data), "--checkpoint", ckpt, "--out", str(tmp_path / "pred"), "--tile", "32", "--overlap", "8", "--dilate", "3"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "pred" / "vine0_0.png").is_file() and (tmp_path / "pred" / "vine0_0_cane.png").is_file()


def test_bad_inputs_print_one_clear_line(tmp_path):
    result = runner.invoke(app, ["seg", "train", str(tmp_path / "missing")])
    assert result.exit_code == 2 and "does not exist" in result.output
    data = write_toy_folder(tmp_path / "data", vines=1, views=1)
    (data / "labels" / "vine0_0.png").unlink()
    result = runner.invoke(app, ["seg", "eval", str(data), "--checkpoint", str(tmp_path / "none.pt")])
    assert result.exit_code == 2 and "has no label file" in result.output
    result = runner.invoke(app, ["seg", "train", str(data), "--preset", "tpu"])
    assert result.exit_code == 2 and "--preset" in result.output


def test_every_command_has_help():
    for command in ("train", "eval", "predict"):
        result = runner.invoke(app, ["seg", command, "--help"])
        assert result.exit_code == 0 and "Usage" in result.output
