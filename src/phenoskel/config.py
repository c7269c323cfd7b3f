"""Typed pipeline configs to and from plain mappings, YAML and JSON files.

Every pipeline config is a (nested) frozen dataclass, one per concern
(``phenoskel.vine.pipeline.VinePipelineConfig`` for ``vine run/batch --config``,
``phenoskel.sorghum.pipeline.SorghumConfig`` for ``sorghum run/batch --config``; ``phenoskel
config show vine|sorghum`` prints the defaults). A config file holds the same nesting as a mapping; keys left out keep their defaults, unknown keys and values of the
wrong type are refused with the dotted path of the key::

    # vine.yaml: only what differs from the defaults
    dilation_px: 2
    skeleton:
      voxel_size: 0.004

Field values are checked and converted by pydantic (``TypeAdapter`` of the field's annotation:
``Literal`` choices, ``int | None``, tuples from lists); each dataclass's ``__post_init__``
keeps its own range checks.

Examples
--------
>>> from phenoskel.vine.pipeline import VinePipelineConfig
>>> config = config_from_dict(VinePipelineConfig, {"dilation_px": 2, "skeleton": {"voxel_size": 0.004}})
>>> config.dilation_px, config.skeleton.voxel_size
(2, 0.004)
>>> config_from_dict(VinePipelineConfig, config_to_dict(config)) == config
True
"""

from __future__ import annotations

import dataclasses
import functools
import json
import types
import typing
from pathlib import Path
from typing import Any

import yaml

CONFIG_SUFFIXES = (".yaml", ".yml", ".json")


class ConfigError(ValueError):
    """A config mapping or file that does not fit its dataclass; the message names the key."""


def config_from_dict(cls: type, values: dict[str, Any] | None, *, source: str = "config") -> Any:
    """Build the dataclass ``cls`` from a (nested) mapping; missing keys keep their defaults.

    Raises
    ------
    ConfigError
        Naming ``source`` and the dotted key of an unknown key or a value of the wrong type.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"config_from_dict: {cls!r} is not a dataclass")
    return _build(cls, {} if values is None else values, source, "")


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain mapping of a config (tuples as lists), the form YAML and JSON files hold."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"config_to_dict: expected a dataclass instance, got {type(config).__name__}")
    return json.loads(json.dumps(dataclasses.asdict(config)))


def config_to_yaml(config: Any) -> str:
    """YAML text of :func:`config_to_dict`, keys in the dataclass's field order."""
    return yaml.safe_dump(config_to_dict(config), sort_keys=False, default_flow_style=False)


def read_config(path: str | Path, cls: type) -> Any:
    """``cls`` from a YAML (``.yaml``/``.yml``) or JSON (``.json``) file.

    Raises
    ------
    ConfigError
        When the file is missing, unreadable, not a mapping, or does not fit ``cls``; the
        message starts with the file's path.
    """
    path = Path(path)
    if path.suffix.lower() not in CONFIG_SUFFIXES:
        raise ConfigError(f"{path}: a config file ends in {', '.join(CONFIG_SUFFIXES)}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot read the config file ({error})") from None
    try:
        values = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as error:
        raise ConfigError(f"{path}: not valid {path.suffix[1:].upper()} ({_first_line(error)})") from None
    if values is not None and not isinstance(values, dict):
        raise ConfigError(f"{path}: a config file holds a mapping of options, got {type(values).__name__}")
    return config_from_dict(cls, values, source=str(path))


def _build(cls: type, values: Any, source: str, prefix: str, base: Any = None) -> Any:
    """``cls`` from ``values``; keys it lacks come from ``base`` (a nested field's own default,
    which may differ from the nested class's defaults), else from the class."""
    where = prefix.rstrip(".") or "the top level"
    if not isinstance(values, dict):
        raise ConfigError(f"{source}: {where} must be a mapping of {cls.__name__} options, got {type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(prefix + str(k) for k in unknown)} "
                          f"(known at {where}: {', '.join(fields)})")
    hints = _hints(cls)
    kwargs = {name: _value(hints[name], value, source, prefix + name, _nested_base(base, fields[name], hints[name]))
              for name, value in values.items()}
    try:
        return dataclasses.replace(base, **kwargs) if isinstance(base, cls) else cls(**kwargs)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{source}: {where}: {error}") from None


def _nested_base(base: Any, field: dataclasses.Field, annotation: Any) -> Any:
    """What a nested mapping for ``field`` starts from: the value ``base`` holds (a default two
    levels down), else the field's own default; None for fields that are not dataclasses."""
    if _dataclass_of(annotation) is None:
        return None
    if base is not None:
        return getattr(base, field.name)
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None if field.default is dataclasses.MISSING else field.default


def _value(annotation: Any, value: Any, source: str, key: str, default: Any = None) -> Any:
    nested = _dataclass_of(annotation)
    if nested is not None and isinstance(value, dict):
        return _build(nested, value, source, key + ".", default)
    from pydantic import TypeAdapter, ValidationError

    try:
        return TypeAdapter(annotation).validate_python(value)
    except ValidationError as error:
        reason = error.errors()[0]["msg"] if error.errors() else str(error)
        raise ConfigError(f"{source}: {key}: {reason} (got {value!r})") from None


def _dataclass_of(annotation: Any) -> type | None:
    """The dataclass an annotation allows (``X`` or ``X | None``), else None."""
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        return annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        found = [a for a in typing.get_args(annotation) if isinstance(a, type) and dataclasses.is_dataclass(a)]
        return found[0] if len(found) == 1 else None
    return None


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _first_line(error: Exception) -> str:
    return str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
