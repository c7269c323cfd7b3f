"""Pipeline configs to and from mappings and files (phenoskel.config) and the --config option."""

from __future__ import annotations

import dataclasses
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
    # A nested field's own default (the vine pipeline drops clusters under 15 cm; a bare
    # SkeletonConfig does not) is what a partial mapping starts from.
    assert VinePipelineConfig().skeleton.min_cluster_length == 0.15
    assert config.skeleton.min_cluster_length == 0.15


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


# --- sorghum: the same --config on sorghum run and sorghum batch ---------------------------

def test_sorghum_defaults_round_trip_through_yaml_is_identity(tmp_path):
    from phenoskel.sorghum.pipeline import SorghumConfig

    path = tmp_path / "sorghum.yaml"
    path.write_text(config_to_yaml(SorghumConfig()))
    assert read_config(path, SorghumConfig) == SorghumConfig()
    shown = runner.invoke(app, ["config", "show", "sorghum"])
    assert shown.exit_code == 0 and config_from_dict(SorghumConfig, yaml.safe_load(shown.output)) == SorghumConfig()


def test_sorghum_changed_config_round_trips_through_json(tmp_path):
    from phenoskel.sorghum.pipeline import SorghumConfig

    config = config_from_dict(SorghumConfig, {"ablation": "kinematics", "views": {"spacing": 0.1},
                                              "registration": {"icp": {"scales": [2.0, 1.0]}}, "counting": {"eps": 0.002}})
    path = tmp_path / "sorghum.json"
    path.write_text(json.dumps(config_to_dict(config)))
    assert read_config(path, SorghumConfig) == config and config.registration.icp.scales == (2.0, 1.0)


@pytest.mark.parametrize("values, words", [
    ({"views": {"spacng": 0.1}}, "views.spacng"),
    ({"ablation": "sideways"}, "ablation"),  # SorghumConfig's own check
    ({"counting": {"min_samples": "two"}}, "counting.min_samples"),
])
def test_sorghum_bad_values_name_the_key(values, words):
    from phenoskel.sorghum.pipeline import SorghumConfig

    with pytest.raises(ConfigError, match="s.yaml") as error:
        config_from_dict(SorghumConfig, values, source="s.yaml")
    assert words in str(error.value)


def test_config_check_sorghum(tmp_path):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text("ablation: kinematics\nviews:\n  spacing: 0.1\n")
    bad.write_text("views:\n  spacng: 0.1\n")
    result = runner.invoke(app, ["config", "check", "sorghum", str(good)])
    assert result.exit_code == 0 and "2 differ" in result.output and "views.spacing: 0.1 (default 0.05)" in result.output
    result = runner.invoke(app, ["config", "check", "sorghum", str(bad)])
    assert result.exit_code == 2 and "views.spacng" in result.output


def test_sorghum_command_line_options_override_the_config_file(tmp_path):
    from phenoskel.cli.sorghum import _config
    from phenoskel.sorghum.pipeline import SorghumConfig

    assert _config(None) == SorghumConfig()
    path = tmp_path / "sorghum.yaml"
    path.write_text("seeds: truth\nablation: kinematics\nfigures: false\nviews:\n  spacing: 0.1\n  max_gap: 3.0\n")
    config = _config(path)
    assert (config.seeds, config.ablation, config.figures, config.views.spacing, config.views.max_gap) == \
        ("truth", "kinematics", False, 0.1, 3.0)
    config = _config(path, seeds="baseline", ablation="none", figures=True, spacing=0.2, checkpoint=tmp_path / "m.pt")
    assert (config.seeds, config.ablation, config.figures, config.views.spacing, config.views.max_gap) == \
        ("baseline", "none", True, 0.2, 3.0)  # what the command line does not set stays the file's
    assert config.checkpoint == str(tmp_path / "m.pt")
    with pytest.raises(ValueError, match="--spacing"):
        _config(path, spacing=0.0)


@pytest.mark.parametrize("command", ["run", "batch"])
def test_sorghum_commands_with_a_bad_config_exit_2_before_writing(tmp_path, command):
    bad = tmp_path / "bad.yaml"
    bad.write_text("views:\n  spacng: 0.1\n")
    scans = tmp_path / "scans"
    scans.mkdir()
    result = runner.invoke(app, ["sorghum", command, str(scans), "--out", str(tmp_path / "out"), "--config", str(bad)])
    assert result.exit_code == 2 and "views.spacng" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_sorghum_batch_runs_every_panicle_with_the_config_file(tmp_path, monkeypatch):
    import dataclasses

    from phenoskel import atomic, batch
    from phenoskel.outputs import result_folder, settings_hash

    seen = []

    def settings(config, options=None) -> dict:
        return {"ablation": config.ablation, "spacing": config.views.spacing}

    def run(scan, out, config, options=None) -> None:  # stands in for run_panicle_scan
        seen.append((scan.name, config.ablation, config.views.spacing))
        manifest = {"settings_hash": settings_hash(settings(config)), "settings": settings(config)}
        with result_folder(out, command="sorghum run", manifest=manifest) as folder:
            atomic.write_json(folder / "result.json", {"scan": scan.name, "seed_count": 1})

    monkeypatch.setattr(batch, "SORGHUM", dataclasses.replace(batch.SORGHUM, run=run, settings=settings))
    dataset = tmp_path / "panicles"
    for name in ("panicle_0000", "panicle_0001"):
        (dataset / name).mkdir(parents=True)
        (dataset / name / "scan.json").write_text("{}")
    path = tmp_path / "sorghum.yaml"
    path.write_text("ablation: kinematics\nviews:\n  spacing: 0.1\n")
    result = runner.invoke(app, ["sorghum", "batch", str(dataset), "-o", str(tmp_path / "out"), "--config", str(path)])
    assert result.exit_code == 0, result.output
    assert seen == [("panicle_0000", "kinematics", 0.1), ("panicle_0001", "kinematics", 0.1)]
    path.write_text("ablation: none\n")  # other settings than the finished panicles': refused, naming the change
    again = runner.invoke(app, ["sorghum", "batch", str(dataset), "-o", str(tmp_path / "out"), "--config", str(path)])
    assert again.exit_code == 2 and "other settings" in again.output and "'kinematics' -> 'none'" in again.output


@dataclasses.dataclass(frozen=True)
class _Inner:
    x: int = 1
    y: int = 2


@dataclasses.dataclass(frozen=True)
class _Mid:
    inner: _Inner = dataclasses.field(default_factory=_Inner)


@dataclasses.dataclass(frozen=True)
class _Outer:
    mid: _Mid = dataclasses.field(default_factory=lambda: _Mid(inner=_Inner(x=5)))
    other: int | None = None


def test_a_nested_default_two_levels_down_is_kept():
    config = config_from_dict(_Outer, {"mid": {"inner": {"y": 3}}, "other": 4})
    assert config.mid.inner == _Inner(x=5, y=3) and config.other == 4
