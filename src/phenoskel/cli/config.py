"""``phenoskel config ...``: the pipelines' default settings, to start a ``--config`` file from."""

from __future__ import annotations

from enum import Enum

import typer

from phenoskel.cli._common import user_errors

app = typer.Typer(help="Pipeline settings files (YAML or JSON) for --config.", no_args_is_help=True)


class Pipeline(str, Enum):
    vine = "vine"  # vine run, vine batch: VinePipelineConfig
    sorghum = "sorghum"  # sorghum run, sorghum batch: SorghumConfig


def _config_class(pipeline: Pipeline) -> type:
    if pipeline is Pipeline.sorghum:
        from phenoskel.sorghum.pipeline import SorghumConfig

        return SorghumConfig
    from phenoskel.vine.pipeline import VinePipelineConfig

    return VinePipelineConfig


@app.command("show")
def show(
    pipeline: Pipeline = typer.Argument(..., help="Which pipeline's settings."),
) -> None:
    """Print a pipeline's default settings as YAML: save it, edit it, pass it as --config."""
    with user_errors():
        from phenoskel.config import config_to_yaml

        typer.echo(config_to_yaml(_config_class(pipeline)()), nl=False)


@app.command("check")
def check(
    pipeline: Pipeline = typer.Argument(..., help="Which pipeline's settings."),
    file: str = typer.Argument(..., help="YAML or JSON settings file."),
) -> None:
    """Read a settings file as --config would; print the settings that differ from the defaults."""
    with user_errors():
        from phenoskel.config import config_to_dict, read_config

        cls = _config_class(pipeline)
        changed = _differences(config_to_dict(cls()), config_to_dict(read_config(file, cls)))
        typer.echo(f"{file}: valid {pipeline.value} settings; {len(changed)} differ from the defaults")
        for key, (default, value) in changed.items():
            typer.echo(f"  {key}: {value!r} (default {default!r})")


def _differences(default: dict, given: dict, prefix: str = "") -> dict[str, tuple]:
    out: dict[str, tuple] = {}
    for key, value in given.items():
        old = default.get(key)
        if isinstance(value, dict) and isinstance(old, dict):
            out.update(_differences(old, value, f"{prefix}{key}."))
        elif value != old:
            out[prefix + key] = (old, value)
    return out
