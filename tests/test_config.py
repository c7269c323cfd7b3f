"""Pipeline configs to and from mappings and files (phenoskel.config) and the --config option."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.config import ConfigError, config_from_dict, config_to_dict, config_to_yaml, read_config
from phenoskel.vine.pipeline import VinePipelineConfig

runner = CliRunner()


def test_defaults_round_trip_through_yaml_is_identity(tmp_path):
    path = tmp_path / "vine.yaml"
    path.write_text(config_to_yaml(VinePipelineConfig()))
    assert read_config(path, VinePipelineConfig) == VinePipelineConfig()


def test_changed_config_round_trips_through_json(tmp_path):
    config = config_from_dict(VinePipelineConfig, {"dilation_px": None, "stereo": {"block_size": 7},
                                                   "registration": {"icp": {"scales": [2.0, 1.0]}}})
    path = tmp_path / "vine.json"
    path.write_text(json.dumps(config_to_dict(config)))
    again = read_config(path, VinePipelineConfig)
    assert again == config
    assert again.registration.icp.scales == (2.0, 1.0)  # lists become the dataclass's tuples
    assert again.stereo.block_size == 7


def test_missing_keys_keep_defaults():
    config = config_from_dict(VinePipelineConfig, {"skeleton": {"voxel_size": 0.004}})
    assert config.skeleton.voxel_size == 0.004
    assert config.skeleton.barb_length == VinePipelineConfig().skeleton.barb_length
    assert config_from_dict(VinePipelineConfig, {}) == config_from_dict(VinePipelineConfig, None) == VinePipelineConfig()


@pytest.mark.parametrize("values, words", [
    ({"skeleton": {"voxl_size": 1}}, "skeleton.voxl_size"),
    ({"nope": 1}, "unknown key(s) nope"),
    ({"dilation_px": "three"}, "dilation_px"),
    ({"labels": "painted"}, "labels"),
    ({"skeleton": 3}, "skeleton"),
    ({"min_depth": 9.0}, "min_depth"),  # the dataclass's own range check
])
def test_bad_values_name_the_key(values, words):
    with pytest.raises(ConfigError, match="x.yaml") as error:
        config_from_dict(VinePipelineConfig, values, source="x.yaml")
    assert words in str(error.value)


@pytest.mark.parametrize("name, text, words", [
    ("a.yaml", "- 1\n- 2\n", "mapping"),
    ("a.yaml", "skeleton: [\n", "not valid YAML"),
    ("a.json", "{", "not valid JSON"),
    ("a.txt", "{}", "ends in"),
])
def test_bad_files(tmp_path, name, text, words):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ConfigError, match=words):
        read_config(path, VinePipelineConfig)
    with pytest.raises(ConfigError, match="not found"):
        read_config(tmp_path / "missing.yaml", VinePipelineConfig)


def test_config_show_parses_back():
    result = runner.invoke(app, ["config", "show", "vine"])
    assert result.exit_code == 0
    assert config_from_dict(VinePipelineConfig, yaml.safe_load(result.output)) == VinePipelineConfig()


def test_config_check_lists_differences_and_refuses_unknown_keys(tmp_path):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text("dilation_px: 2\n")
    bad.write_text("skeleton:\n  voxl: 1\n")
    result = runner.invoke(app, ["config", "check", "vine", str(good)])
    assert result.exit_code == 0 and "dilation_px: 2 (default 3)" in result.output
    result = runner.invoke(app, ["config", "check", "vine", str(bad)])
    assert result.exit_code == 2 and "skeleton.voxl" in result.output


def test_command_line_options_override_the_config_file(tmp_path):
    from phenoskel.cli.vine import _config

    path = tmp_path / "vine.yaml"
    path.write_text("labels: given\ndilation_px: 1\noverlays: false\n")
    config = _config(path, labels=None, checkpoint=None, overlays=None)
    assert (config.labels, config.dilation_px, config.overlays) == ("given", 1, False)
    config = _config(path, labels="model", checkpoint=None, overlays=True)
    assert (config.labels, config.dilation_px, config.overlays) == ("model", 1, True)


def test_vine_run_with_a_bad_config_exits_2_before_writing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("skeleton:\n  voxl: 1\n")
    scan = tmp_path / "scan"
    scan.mkdir()
    result = runner.invoke(app, ["vine", "run", str(scan), "--out", str(tmp_path / "out"), "--config", str(bad)])
    assert result.exit_code == 2
    assert "skeleton.voxl" in result.output
    assert not (tmp_path / "out").exists()


def test_python_dash_m_runs_the_command_line():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "phenoskel", "--version"], capture_output=True, text=True, check=True)
    assert done.stdout.startswith("phenoskel ")
