"""Schemas of the files phenoskel reads, and the one rule for paths named inside them.

Every reader validates what it parsed against a pydantic model of this module before using
it, so a wrong file fails with one line that names the file and the field::

    /data/vine_0003/scan.json: frames[3]: expected a frame name (string), got 12

- :func:`confine`: the only way a path read from a file becomes a path on disk. Frame names,
  scan names and other file references must stay inside the folder they describe.
- :class:`ScanIndex` (``scan.json``), :class:`DatasetRow` (a row of ``dataset.csv``),
  :class:`Calibration` (calibration JSON/YAML), :class:`SegmentationModelMeta` (the ``.json``
  beside a segmentation ``.pt``), :class:`PruningModelFile` (a saved pruning-weight model).
- :func:`validate`: run one of them on parsed data, raising :class:`SchemaError`.

Examples
--------
>>> validate(ScanIndex, {"format": "phenoskel.scan", "version": 1, "frames": ["side_00"]}, "scan.json").frames
['side_00']
>>> validate(ScanIndex, {"format": "phenoskel.scan", "version": 1, "frames": [12]}, "scan.json")
Traceback (most recent call last):
...
phenoskel.datasets.schema.SchemaError: scan.json: frames[0]: expected a frame name (string), got 12
"""

from __future__ import annotations

import math
import os
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Annotated, Any, Literal

from pydantic import AliasChoices, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

SCAN_FORMAT = "phenoskel.scan"
SCAN_VERSION = 1
PRUNING_MODEL_KIND = "phenoskel.pruning_weight.zscored_linear"
MAX_IMAGE_SIDE = 100_000  # pixels; a larger calibration is a typo, not a camera
# Channels of a segmentation network's deepest level (width x 2^depth for the UNet): the
# GPU preset has 512; 4096 keeps a hostile model file from asking for gigabytes of weights.
MAX_LEVEL_CHANNELS = 4096


class SchemaError(ValueError):
    """A file's content does not match its format; the message names the file and the field."""


# --- paths named inside files -------------------------------------------------------------

def plain_name_problem(value: Any) -> str | None:
    """Why ``value`` is not a plain file name (one path component), or None when it is."""
    if not isinstance(value, str):
        return "expected a name (string)"
    if value in ("", ".", ".."):
        return "expected a plain name, not an empty name, '.' or '..'"
    if any(ord(c) < 32 or c == "\x7f" for c in value):
        return "expected a plain name without control characters"
    if "/" in value or "\\" in value or PureWindowsPath(value).drive:
        return "expected a plain name, not a path"
    return None


def confine(root: str | os.PathLike, relative: Any, *, source: str | os.PathLike | None = None,
            field: str | None = None) -> Path:
    """``root / relative``, refused unless it stays inside ``root``.

    ``relative`` comes from a file (``source``, its ``field``): it must be a relative path
    without ``..`` and, with symbolic links followed, must still lead into ``root``. A
    file naming an absolute path or ``../`` would otherwise make phenoskel read outside the
    folder the user pointed it at.

    Raises
    ------
    SchemaError
        Naming ``source`` and ``field`` (or ``root``), the value, and what is wrong.

    Examples
    --------
    >>> confine("/data/scan", "frames/side_00").as_posix()
    '/data/scan/frames/side_00'
    >>> confine("/data/scan", "../other", source="scan.json", field="frames[0]")
    Traceback (most recent call last):
    ...
    phenoskel.datasets.schema.SchemaError: scan.json: frames[0]: '../other' leads outside /data/scan
    """
    root = Path(root)
    where = f"{source if source is not None else root}: " + (f"{field}: " if field else "")
    if not isinstance(relative, (str, os.PathLike)):
        raise SchemaError(f"{where}expected a relative path (string), got {_short(relative)}")
    text = os.fspath(relative)
    if text == "" or "\x00" in text:
        raise SchemaError(f"{where}expected a relative path, got {_short(text)}")
    if PurePosixPath(text).is_absolute() or PureWindowsPath(text).is_absolute() or PureWindowsPath(text).drive:
        raise SchemaError(f"{where}{text!r} is an absolute path; paths in a scan are relative to {root}")
    parts = PurePosixPath(text.replace("\\", "/")).parts
    if ".." in parts:
        raise SchemaError(f"{where}{text!r} leads outside {root}")
    path = root.joinpath(*parts)
    try:
        inside = path.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError) as exc:  # a symlink loop, a name too long
        raise SchemaError(f"{where}{text!r}: cannot resolve ({exc})") from None
    if not inside:
        raise SchemaError(f"{where}{text!r} is a symbolic link leading outside {root}")
    return path


# --- building blocks ----------------------------------------------------------------------

def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _fail(kind: str, expected: str, value: Any):
    raise PydanticCustomError(kind, "{expected}, got {got}", {"expected": expected, "got": _short(value)})


def _frame_name(value: Any) -> str:
    if not isinstance(value, str):
        _fail("frame_name", "expected a frame name (string)", value)
    problem = plain_name_problem(value)
    if problem is not None:
        _fail("frame_name", problem.replace("a plain name", "a plain frame name"), value)
    return value


def _scan_name(value: Any) -> str:
    problem = plain_name_problem(value)
    if problem is not None:
        _fail("scan_name", problem.replace("name", "scan folder name", 1), value)
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers(count: int | None, what: str):
    """A validator: a (possibly nested) list of finite numbers, flattened; ``count`` values."""

    def check(value: Any) -> list[float]:
        flat, stack = [], [value]
        while stack:
            item = stack.pop()
            if isinstance(item, (list, tuple)):
                stack.extend(reversed(item))
            elif _is_number(item) and math.isfinite(item):
                flat.append(float(item))
            else:
                _fail("numbers", f"expected {what} of finite numbers", value)
            if len(flat) > 10_000:
                _fail("numbers", f"expected {what}", "a list of more than 10000 numbers")
        if count is not None and len(flat) != count:
            _fail("numbers", f"expected {what} ({count} numbers)", value)
        return flat

    return BeforeValidator(check)


def _finite(value: Any) -> float:
    if not _is_number(value) or not math.isfinite(value):
        _fail("finite", "expected a finite number", value)
    return float(value)


def _positive(value: Any) -> float:
    if _finite(value) <= 0:
        _fail("positive", "expected a positive number", value)
    return float(value)


def _whole(value: Any) -> int:
    if not _is_number(value) or not math.isfinite(value) or value != int(value):
        _fail("integer", "expected a whole number", value)
    return int(value)


def _csv_number(value: Any) -> float | None:
    """A CSV cell: empty (unknown) or a number written as text."""
    if value is None or (isinstance(value, str) and value.strip() == ""):
        return None
    if _is_number(value):
        return float(value)
    try:
        return float(str(value))
    except ValueError:
        _fail("number", "expected a number", value)


def _csv_bool(value: Any) -> bool | None:
    text = "" if value is None else str(value).strip().lower()
    if text == "":
        return None
    if text in ("true", "1", "yes"):
        return True
    if text in ("false", "0", "no"):
        return False
    _fail("bool", "expected True or False", value)


FrameName = Annotated[str, BeforeValidator(_frame_name)]
ScanName = Annotated[str, BeforeValidator(_scan_name)]
Finite = Annotated[float, BeforeValidator(_finite)]
Positive = Annotated[float, BeforeValidator(_positive)]
Whole = Annotated[int, BeforeValidator(_whole)]
ImageSide = Annotated[Whole, Field(gt=0, le=MAX_IMAGE_SIDE)]
CsvNumber = Annotated[float | None, BeforeValidator(_csv_number)]
CsvBool = Annotated[bool | None, BeforeValidator(_csv_bool)]


class _Schema(BaseModel):
    model_config = ConfigDict(extra="ignore", frozen=True)


# --- scan.json ----------------------------------------------------------------------------

class ScanIndex(_Schema):
    """``scan.json`` of a phenoskel scan folder (docs/scan_format.md)."""

    format: str
    version: Whole
    name: str | None = None
    kind: Literal["vine", "panicle"] = "vine"  # an index without it was written before panicles existed
    frames: list[FrameName]
    metadata: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _known_format(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            _fail("scan_index", f"expected a {SCAN_FORMAT} index (a JSON object)", data)
        if data.get("format") != SCAN_FORMAT:
            _fail("scan_format", f"not a {SCAN_FORMAT} index (format field)", data.get("format"))
        version = data.get("version")
        if _is_number(version) and version > SCAN_VERSION:
            _fail("scan_version", f"written by a newer phenoskel (this one reads version {SCAN_VERSION})", version)
        frames = data.get("frames")
        if isinstance(frames, list):
            names = [name for name in frames if isinstance(name, str)]
            repeated = sorted({name for name in names if names.count(name) > 1})
            if repeated:
                _fail("scan_frames", "frames: expected distinct frame names", repeated)
        return data


# --- dataset.csv --------------------------------------------------------------------------

class DatasetRow(_Schema):
    """One row of ``dataset.csv``: a scan folder name and what is known about the vine."""

    scan: ScanName
    seed: CsvNumber = None
    vigour: CsvNumber = None
    frames: CsvNumber = None
    cane_count: CsvNumber = None
    neighbour_cane_count: CsvNumber = None
    cane_length_m: CsvNumber = None
    pruning_weight_kg: CsvNumber = None
    pruning_weight_true_kg: CsvNumber = None
    has_sign: CsvBool = None


# --- calibration --------------------------------------------------------------------------

class Calibration(_Schema):
    """One rectified stereo pair, OpenCV style (see :mod:`phenoskel.datasets.io`)."""

    camera_matrix: Annotated[list[float], _numbers(9, "a 3x3 camera matrix")] = Field(
        validation_alias=AliasChoices("camera_matrix", "K"))
    dist_coeffs: Annotated[list[float], _numbers(None, "a list of distortion coefficients")] = Field(
        default_factory=lambda: [0.0] * 5, validation_alias=AliasChoices("dist_coeffs", "D"))
    image_width: ImageSide | None = None
    image_height: ImageSide | None = None
    image_size: Annotated[list[float], _numbers(2, "[width, height]")] | None = None
    baseline_m: Positive | None = Field(default=None, validation_alias=AliasChoices("baseline_m", "baseline"))
    R: Annotated[list[float], _numbers(9, "a 3x3 rotation")] | None = None
    T: Annotated[list[float], _numbers(3, "a translation [x, y, z]")] | None = None

    @model_validator(mode="before")
    @classmethod
    def _mapping(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            _fail("calibration", "expected a calibration (a mapping of camera_matrix, image size, baseline)", data)
        return data

    @model_validator(mode="after")
    def _complete(self) -> Calibration:
        K = self.camera_matrix
        if not (K[0] > 0 and K[4] > 0):
            _fail("camera_matrix", "camera_matrix: expected positive focal lengths fx, fy", [K[0], K[4]])
        if self.image_size is None and (self.image_width is None or self.image_height is None):
            _fail("image_size", "expected image_width and image_height (or image_size [W, H])",
                  {"image_width": self.image_width, "image_height": self.image_height})
        if self.image_size is not None and not all(v == int(v) and 0 < v <= MAX_IMAGE_SIDE for v in self.image_size):
            _fail("image_size", "image_size: expected two positive whole numbers", self.image_size)
        if self.baseline_m is None and (self.T is None or math.hypot(*self.T) <= 0):
            _fail("baseline", "expected baseline_m (metres) or a non-zero T", self.T)
        return self

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        if self.image_size is not None:
            return int(self.image_size[0]), int(self.image_size[1])
        return int(self.image_width), int(self.image_height)

    @property
    def baseline(self) -> float:
        """Metres; ``|T|`` when no baseline is given."""
        return self.baseline_m if self.baseline_m is not None else math.hypot(*self.T)


# --- model files --------------------------------------------------------------------------

class SegmentationModelKwargs(_Schema):
    """Architecture options stored beside a checkpoint; bounded so a hostile file cannot ask
    for a network that fills the memory."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: Annotated[Whole, Field(ge=1, le=MAX_LEVEL_CHANNELS)] | None = None
    depth: Annotated[Whole, Field(ge=1, le=8)] | None = None

    @model_validator(mode="after")
    def _bounded(self) -> SegmentationModelKwargs:
        channels = (self.width or 8) * 2 ** (self.depth or 4)
        if channels > MAX_LEVEL_CHANNELS:
            _fail("channels", f"width x 2^depth: expected at most {MAX_LEVEL_CHANNELS} channels in the deepest level", channels)
        return self


class SegmentationModelMeta(_Schema):
    """The ``.json`` beside a segmentation ``.pt`` (:func:`phenoskel.segmentation.train.save_checkpoint`)."""

    task: str | None = None
    model: str
    num_classes: Annotated[Whole, Field(ge=1, le=255)]
    model_kwargs: SegmentationModelKwargs
    class_names: list[str] | None = None
    train_config: dict[str, Any] = Field(default_factory=dict)
    metrics: dict[str, Any] = Field(default_factory=dict)


class PruningModelFile(_Schema):
    """A pruning-weight model saved by ``vine pruning-weight --save-model``."""

    kind: Literal["phenoskel.pruning_weight.zscored_linear"] = PRUNING_MODEL_KIND
    features: list[str] = Field(min_length=1)
    mean: list[Finite]
    std: list[Positive]
    coef: list[Finite]
    intercept: Finite

    @model_validator(mode="after")
    def _one_value_per_feature(self) -> PruningModelFile:
        n = len(self.features)
        if len(set(self.features)) != n:
            _fail("features", "features: expected distinct names", self.features)
        for name in ("mean", "std", "coef"):
            if len(getattr(self, name)) != n:
                _fail("lengths", f"{name}: expected one value per feature ({n})", getattr(self, name))
        return self


# --- validation ---------------------------------------------------------------------------

_PHRASES = {
    "missing": "missing",
    "string_type": "expected a string",
    "int_type": "expected a whole number",
    "int_parsing": "expected a whole number",
    "int_from_float": "expected a whole number",
    "float_type": "expected a number",
    "float_parsing": "expected a number",
    "list_type": "expected a list",
    "dict_type": "expected a mapping",
    "model_type": "expected a mapping",
    "model_attributes_type": "expected a mapping",
    "extra_forbidden": "unknown field",
    "too_short": "expected at least one value",
}


def validate(schema: type[_Schema], data: Any, source: str | os.PathLike, *, context: str = "") -> Any:
    """``schema`` instance of ``data`` parsed from ``source``; a :class:`SchemaError` names
    ``source``, ``context`` (e.g. ``"row 3: column "``) and the first bad field."""
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        more = f" (and {len(errors) - 1} more problems)" if len(errors) > 1 else ""
        raise SchemaError(f"{source}: {context}{describe(errors[0])}{more}") from None


def describe(error: dict) -> str:
    """One pydantic error as ``field[index]: what was expected, got value``."""
    loc = ""
    for part in error["loc"]:
        loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
    kind = error["type"]
    if kind in _PHRASES:
        message = _PHRASES[kind]
        if kind not in ("missing", "extra_forbidden"):
            message += f", got {_short(error.get('input'))}"
    else:
        message = error["msg"]
        if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal", "literal_error"):
            message = message[0].lower() + message[1:] + f", got {_short(error.get('input'))}"
    return f"{loc}: {message}" if loc else message
