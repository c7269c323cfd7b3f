"""The seed network's maps and its checkpoint files (the cane models' format plus a task).

A seed checkpoint is two files, as for the cane models (:mod:`phenoskel.segmentation.train`):
``model.pt``, a plain ``state_dict`` loaded with ``torch.load(weights_only=True)``, and
``model.json`` with everything needed to rebuild the network. The JSON also records
``"task": "sorghum_seeds"``, so a cane model given to a seed command (or the reverse) is a
clear error instead of garbage masks; cane checkpoints written before tasks existed carry no
task and are recognised by their class names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from phenoskel.segmentation.infer import to_tensor
from phenoskel.segmentation.models import build_model
from phenoskel.segmentation.models.seed_unet import SEED_CHANNELS
from phenoskel.sorghum.seed_decode import CLASS_NAMES, DecodeConfig

TASK = "sorghum_seeds"
# The seed model shipped with phenoskel (trained on generated panicles, docs/sorghum_seeds.md).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "data" / "seed_unet.pt"
def seed_scale_for(meta: dict, image_width: int) -> float:
    """How much to enlarge a view of ``image_width`` px before the seed network of ``meta``, so
    its seeds appear at the pixel size the network learnt: the width of its training views
    (``meta["image_width"]``, recorded at training) over the view's, i.e. the same camera and
    ring at another resolution (2 for 720x540 views of the thesis's rig, whose 1440x1080 views
    the shipped model learnt from). 1 when the two are within 20 % of each other, or when the
    checkpoint records no training width.

    >>> seed_scale_for({"image_width": 1440}, 720), seed_scale_for({"image_width": 1440}, 1300), seed_scale_for({}, 720)
    (2.0, 1.0, 1.0)
    """
    if image_width < 1:
        raise ValueError(f"image width must be >= 1 px, got {image_width}")
    if "image_width" not in meta:
        return 1.0
    ratio = float(meta["image_width"]) / image_width
    return 1.0 if abs(ratio - 1) <= 0.2 else ratio
# Test-time mirror averaging (ours): the maps of 1 (the image alone), 2 (with its left-right mirror
# image) or 4 (with its left-right, up-down and doubly mirrored images) are averaged.
MIRRORS = (1, 2, 4)
_MIRROR_FLIPS = ((False, False), (False, True), (True, False), (True, True))  # (up-down, left-right)


def is_mirror_count(value) -> bool:
    """Whether ``value`` is one of :data:`MIRRORS` (an int, not a bool or a float)."""
    return isinstance(value, int) and not isinstance(value, bool) and value in MIRRORS

# Precision of the stored weights: float16 halves the file; inference runs in float32 (ours).
WEIGHT_DTYPE = torch.float16


def resolve_checkpoint(path: str | Path | None = None) -> Path:
    """``path``, or the shipped seed model when ``path`` is None.

    Raises
    ------
    FileNotFoundError
        When ``path`` is None and no seed model is shipped (a source checkout without
        ``src/phenoskel/data/seed_unet.pt``), naming the ways out.
    """
    if path is not None:
        return Path(path)
    if not DEFAULT_CHECKPOINT.is_file() or not DEFAULT_CHECKPOINT.with_suffix(".json").is_file():
        raise FileNotFoundError(
            f"the shipped seed model {DEFAULT_CHECKPOINT} (+ .json) is missing: pass a checkpoint, train one with "
            "'phenoskel sorghum seeds train' (docs/sorghum_seeds.md), or use the baseline"
        )
    return DEFAULT_CHECKPOINT


@torch.no_grad()
def seed_maps(model: torch.nn.Module, images: np.ndarray, *, mirrors: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Class probabilities and centre distance of a batch of RGB images.

    Parameters
    ----------
    model : torch.nn.Module
        A network with 4 output channels (:class:`~phenoskel.segmentation.models.SeedUNet`).
    images : (B, H, W, 3) or (H, W, 3) uint8 array
    mirrors : {1, 2, 4}
        Average the maps of this many mirror images, each mirrored back (test-time
        augmentation, ours; :data:`MIRRORS`): 2 adds the left-right mirror image, 4 the
        up-down and the doubly mirrored ones too. A seed has no up or left, so each is as
        good a view; the average is steadier (docs/sorghum_seeds.md: 4 against 2 gives
        +0.003-0.005 instance F1 on held-out panicles, at twice the forward passes).

    Returns
    -------
    probabilities : (B, 3, H, W) float32
        Softmax of background, seed interior, seed boundary.
    distance : (B, H, W) float32
        Sigmoid of the distance channel, in [0, 1].

    Examples
    --------
    >>> from phenoskel.segmentation.models import build_model
    >>> model = build_model("seed_unet", 4, width=2, depth=2).eval()
    >>> probabilities, distance = seed_maps(model, np.zeros((2, 16, 24, 3), np.uint8), mirrors=4)
    >>> probabilities.shape, distance.shape
    ((2, 3, 16, 24), (2, 16, 24))
    """
    if not is_mirror_count(mirrors):
        raise ValueError(f"mirrors must be one of {MIRRORS}, got {mirrors!r}")
    images = np.asarray(images)
    probabilities = distance = 0.0
    for up_down, left_right in _MIRROR_FLIPS[:mirrors]:
        p, d = _forward(model, np.ascontiguousarray(_mirror(images, up_down, left_right, rows=-3)))
        probabilities = probabilities + _mirror(p, up_down, left_right, rows=-2)
        distance = distance + _mirror(d, up_down, left_right, rows=-2)
    return probabilities / mirrors, distance / mirrors


def _mirror(array: np.ndarray, up_down: bool, left_right: bool, *, rows: int) -> np.ndarray:
    """``array`` with its image rows (axis ``rows``) and columns (the next axis) reversed as asked."""
    index = [slice(None)] * array.ndim
    if up_down:
        index[rows] = slice(None, None, -1)
    if left_right:
        index[rows + 1] = slice(None, None, -1)
    return array[tuple(index)]


def _forward(model: torch.nn.Module, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    device = next(model.parameters()).device
    out = model(to_tensor(images).to(device))
    if out.shape[1] != SEED_CHANNELS:
        raise ValueError(f"a seed model has {SEED_CHANNELS} output channels, this one has {out.shape[1]}")
    probabilities = torch.softmax(out[:, :3], dim=1).cpu().numpy()
    distance = torch.sigmoid(out[:, 3]).cpu().numpy()
    return probabilities, distance


def save_seed_checkpoint(
    model: torch.nn.Module, path: str | Path, *, model_name: str, model_kwargs: dict, train_config: dict,
    metrics: dict | None = None, extra: dict | None = None,
) -> Path:  # fmt: skip
    """Write ``path`` (a plain ``state_dict``, float16) and ``path.with_suffix('.json')`` atomically.

    The weights are stored in float16 (:data:`WEIGHT_DTYPE`): half the size (2.2 MB for the
    shipped width-24 network); the validation scores of the shipped model do not change
    (docs/sorghum_seeds.md). Loading casts them back to float32.
    """
    from phenoskel.segmentation.train import write_checkpoint_files

    meta = {
        "task": TASK,
        "model": model_name,
        "num_classes": SEED_CHANNELS,
        "model_kwargs": model_kwargs,
        "class_names": list(CLASS_NAMES),
        "outputs": "logits of background, seed, boundary; logit of the normalised seed-centre distance",
        "train_config": train_config,
        "metrics": metrics or {},
        "weights_dtype": str(WEIGHT_DTYPE).removeprefix("torch."),
        **(extra or {}),
    }
    return write_checkpoint_files(model, path, meta, dtype=WEIGHT_DTYPE)


def load_seed_checkpoint(path: str | Path, *, device: str = "cpu") -> tuple[torch.nn.Module, dict]:
    """Rebuild a seed network from ``path`` and its ``.json``; returns (model in eval mode, meta).

    Raises
    ------
    FileNotFoundError
        If the weights or the JSON are missing.
    ValueError
        If the JSON is not valid, records another task, or the weights are corrupt or do not fit.
    """
    from phenoskel.datasets.io import read_json
    from phenoskel.segmentation.train import load_weights_file, resolve_device

    path = Path(path)
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if not p.is_file():
            raise FileNotFoundError(f"checkpoint file {p} does not exist")
    meta = read_json(meta_path, what="checkpoint metadata")
    if not isinstance(meta, dict):
        raise ValueError(f"checkpoint metadata {meta_path} is not a JSON object")
    task = meta.get("task")
    if task != TASK:
        cane = task in (None, "cane_segmentation")  # None: a cane checkpoint written before tasks were recorded
        what = f"a cane segmentation model (classes {meta.get('class_names', '?')})" if cane else f"a {task!r} model"
        raise ValueError(f"checkpoint {path} is {what}, not a sorghum seed model (its {meta_path.name} has no task {TASK!r})")
    for key in ("model", "model_kwargs"):
        if key not in meta:
            raise ValueError(f"checkpoint metadata {meta_path} lacks {key!r}")
    try:  # the inference settings fail now, naming the file, not when the first image is segmented
        checkpoint_decode_config(meta)
        checkpoint_mirrors(meta)
    except ValueError as exc:
        raise ValueError(f"checkpoint metadata {meta_path}: {exc}") from None
    if not isinstance(meta.get("metrics", {}), dict):
        raise ValueError(f"checkpoint metadata {meta_path}: 'metrics' must be a JSON object")
    try:
        model = build_model(meta["model"], SEED_CHANNELS, **meta["model_kwargs"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint metadata {meta_path} describes no buildable model: {exc}") from None
    state = load_weights_file(path)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise ValueError(f"weights {path} do not match the model described in {meta_path}: {first}") from None
    return model.to(resolve_device(device)).eval(), meta


def checkpoint_mirrors(meta: dict) -> int:
    """How many mirror images the checkpoint's decoding was chosen on (:func:`seed_maps`):
    ``"inference": {"mirrors": N}`` in its JSON. The older form ``{"flip": true}`` is 2 and
    ``{"flip": false}`` is 1; a checkpoint that records neither infers on the image alone (1)."""
    inference = meta.get("inference", {})
    if not isinstance(inference, dict):
        raise ValueError(f"'inference' must be an object such as {{\"mirrors\": 4}}, got {inference!r}")
    if "mirrors" in inference:
        mirrors = inference["mirrors"]
        if not is_mirror_count(mirrors):
            raise ValueError(f"'inference.mirrors' must be one of {MIRRORS}, got {mirrors!r}")
        return int(mirrors)
    flip = inference.get("flip", False)
    if not isinstance(flip, bool):
        raise ValueError(f"'inference.flip' must be true or false, got {flip!r}")
    return 2 if flip else 1


def checkpoint_decode_config(meta: dict) -> DecodeConfig:
    """The decoding a checkpoint was validated with, its confidence calibration included."""
    decode = meta.get("decode", {})
    if not isinstance(decode, dict):
        raise ValueError(f"'decode' must be an object of DecodeConfig settings, got {decode!r}")
    try:
        return DecodeConfig(**decode)
    except TypeError as exc:
        raise ValueError(f"unknown 'decode' setting: {exc}") from None
