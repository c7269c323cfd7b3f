"""From-scratch training of the segmentation networks (Sec. 4.3), checkpoints and resume.

``train`` splits the labelled set 70/20/10 by vine, trains on random augmented crops with a
class-weighted cross-entropy plus Dice loss (thin canes and rare signs would otherwise be
swamped by background), validates macro-F1 on the full validation images after every epoch
and keeps the best model. Everything random derives from ``TrainConfig.seed``, so a run is
reproducible, and a run that was interrupted continues from its last finished epoch.

Files written to the output folder:

- ``model.pt`` + ``model.json``: best-validation weights (a plain ``state_dict``) and the
  model/config/metrics needed to rebuild it (:func:`load_checkpoint`).
- ``resume.pt``: weights, optimizer state and history after the last finished epoch.
- ``history.json``: loss and validation macro-F1 per epoch, and whether the run settled (``patience``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from phenoskel import atomic
from phenoskel.datasets.schema import MAX_LEVEL_CHANNELS, SegmentationModelMeta, validate
from phenoskel.segmentation import CLASS_NAMES, IGNORE_INDEX
from phenoskel.segmentation.augment import AugmentConfig
from phenoskel.segmentation.data import CropDataset, LabelledImage, read_pair, split_by_vine, spread_over_vines
from phenoskel.segmentation.infer import predict_image, to_tensor
from phenoskel.segmentation.metrics import segmentation_scores
from phenoskel.progress import progress_bar
from phenoskel.segmentation.models import build_model


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; the defaults train a narrow UNet on 2 CPU cores in under 30 minutes.

    The thesis trained for 125 epochs on a GTX 1080 Ti with MMSeg's full-width models
    (Sec. 4.3.1); :func:`gpu_config` is that larger setting.
    """

    model: str = "unet"  # Sec. 4.3.1: the best of the four architectures
    width: int = 8  # channels of the first level; narrow so it trains on a CPU (~2 MB)
    unet_depth: int = 4  # UNet down-samplings; one more doubles what a pixel's label sees (ours)
    num_classes: int = len(CLASS_NAMES)  # Sec. 4.1: background, cane, cordon, post, leaf, sign
    epochs: int = 40  # thesis: 125 (Sec. 4.3.1), here fewer, shorter epochs for the CPU budget
    crops_per_epoch: int = 256
    batch_size: int = 8
    crop_size: int = 128  # pixels
    learning_rate: float = 2e-3  # AdamW, decayed by lr_schedule
    lr_schedule: str = "poly"  # "poly" (power 0.9, MMSeg's rule) or "cosine" (to 0 at the last step)
    ema_decay: float = 0.0  # > 0: validate/save an exponential moving average of the weights (steadier val)
    init_checkpoint: str | None = None  # fine-tune: start from these weights (a model.pt of the same model)
    weight_decay: float = 1e-4
    dice_weight: float = 1.0  # loss = weighted CE + dice_weight * Dice; 0 disables Dice
    class_weighting: str = "sqrt_inverse"  # "sqrt_inverse" frequency or "none"
    rare_class_prob: float = 0.5  # chance a crop is centred on a non-background pixel
    crop_centring: str = "class"  # "class": a random class, then an image showing it; "image": a class of a random image (ours)
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # Sec. 4.3.2: geometric only
    split_fractions: tuple[float, float, float] = (0.7, 0.2, 0.1)  # train/val/test, Sec. 4.3.1
    split_seed: int = 0
    train_images: int | None = None  # train on this many of the train split's images, spread over its vines; None = all (Sec. 4.3.1: 64)
    seed: int = 0
    val_every: int = 1  # epochs between validations (the last epoch is always validated)
    patience: int | None = None  # stop after this many validations without a new best (converged); None = run every epoch (ours)
    val_tile: int = 640  # tile side for validation inference, pixels (612x512 frames: one tile)
    val_overlap: int = 64
    device: str = "auto"  # "auto" = CUDA when present, else CPU

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.val_every < 1:
            raise ValueError(f"TrainConfig: epochs and val_every must be >= 1, got {self.epochs} and {self.val_every}")
        for name in ("train_images", "patience"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"TrainConfig: {name} must be >= 1 or None, got {getattr(self, name)}")
        if not 1 <= self.width * 2**self.unet_depth <= MAX_LEVEL_CHANNELS:
            # checkpoints of wider networks would be refused when loaded
            raise ValueError(f"TrainConfig: width x 2^unet_depth must be 1..{MAX_LEVEL_CHANNELS}, got {self.width} x 2^{self.unet_depth}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown training options {sorted(unknown)}")
        from phenoskel.config import config_from_dict  # nested AugmentConfig, tuples from JSON lists

        return config_from_dict(cls, data, source="training config")

    def model_kwargs(self) -> dict:
        if self.model.lower() == "unet" and self.unet_depth != 4:
            return {"width": self.width, "depth": self.unet_depth}
        return {"width": self.width}


def gpu_config() -> TrainConfig:
    """The larger setting meant for one GPU: the thesis's 125 epochs, a wider UNet, big crops."""
    return TrainConfig(width=32, epochs=125, crops_per_epoch=1024, batch_size=16, crop_size=384, learning_rate=1e-3, val_tile=1024, val_overlap=128)


@dataclass(frozen=True)
class TrainResult:
    """What a training run produced."""

    checkpoint: Path  # best-validation model.pt
    best_val_macro_f1: float
    best_epoch: int
    history: list[dict]
    seconds: float


def train(
    samples: list[LabelledImage],
    out_dir: str | Path,
    *,
    config: TrainConfig = TrainConfig(),
    resume: bool = True,
    progress: bool = True,
) -> TrainResult:
    """Train a segmentation network on labelled images.

    Parameters
    ----------
    samples : list of LabelledImage
        The whole labelled set; it is split by vine with ``config.split_fractions`` (and the
        train split cut to ``config.train_images``, spread over its vines).
    out_dir : path
        Folder for ``model.pt``/``model.json``, ``resume.pt`` and ``history.json``.
    config : TrainConfig
        Model, schedule, loss and augmentation settings.
    resume : bool
        Continue from ``out_dir/resume.pt`` when it exists (it must have the same config).
    progress : bool
        Show a progress bar with the loss and the validation macro-F1.

    Returns
    -------
    TrainResult
    """
    start_time = time.time()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    split = split_by_vine(samples, fractions=config.split_fractions, seed=config.split_seed)
    if not split.train or not split.val:
        raise ValueError(f"need labelled images of at least 2 vines for train and val, got {len(samples)} images")
    device = resolve_device(config.device)
    train_samples = split.train
    if config.train_images is not None:
        if config.train_images > len(split.train):
            raise ValueError(f"train_images {config.train_images}: the train split has only {len(split.train)} images")
        train_samples = spread_over_vines(split.train, config.train_images, seed=config.split_seed)
    train_pairs = [read_pair(s) for s in train_samples]
    val_pairs = [read_pair(s) for s in split.val]
    dataset = CropDataset(
        [i for i, _ in train_pairs],
        [l for _, l in train_pairs],
        crop_size=config.crop_size,
        length=config.crops_per_epoch,
        augment=config.augment,
        seed=config.seed,
        rare_class_prob=config.rare_class_prob,
        centring=config.crop_centring,
    )
    class_weights = _class_weights([l for _, l in train_pairs], config)
    if class_weights is not None:
        class_weights = class_weights.to(device)

    torch.manual_seed(config.seed)
    model = build_model(config.model, config.num_classes, **config.model_kwargs()).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    first_epoch, history, best = 0, [], {"macro_f1": -1.0, "epoch": -1}
    state_path = out_dir / "resume.pt"
    if config.init_checkpoint is not None:
        _load_initial_weights(model, config)
    ema = _copy_model(model) if config.ema_decay > 0 else None
    if resume and state_path.is_file():
        first_epoch, history, best = _load_resume_state(state_path, model, optimizer, config, device, ema)

    steps_per_epoch = math.ceil(config.crops_per_epoch / config.batch_size)
    total_steps = steps_per_epoch * config.epochs
    with progress_bar(total_steps, what="training", done=first_epoch * steps_per_epoch, enabled=progress) as bar:
        for epoch in range(first_epoch, config.epochs):
            if _settled(history, best, config.patience):
                break
            epoch_start, epoch_cpu = time.time(), time.process_time()
            torch.manual_seed(config.seed * 100_003 + epoch)
            dataset.set_epoch(epoch)
            model.train()
            losses = []
            for step in range(steps_per_epoch):
                global_step = epoch * steps_per_epoch + step
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(config, global_step / total_steps)
                indices = range(step * config.batch_size, min((step + 1) * config.batch_size, len(dataset)))
                images, labels = dataset.batch(indices)
                logits = model(to_tensor(images).to(device))
                loss = segmentation_loss(
                    logits, torch.from_numpy(labels).long().to(device), class_weights=class_weights, dice_weight=config.dice_weight
                )
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                if ema is not None:
                    _update_ema(ema, model, config.ema_decay)
                losses.append(loss.item())
                bar.advance(note=f"epoch {epoch + 1} loss {np.mean(losses):.3f} val F1 {best['macro_f1']:.3f}")
            scored = model if ema is None else ema
            entry = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "val_macro_f1": None, "val_f1": None}
            if (epoch + 1) % config.val_every == 0 or epoch + 1 == config.epochs:
                val = _validate(scored, val_pairs, config)
                entry.update(val_macro_f1=val.macro_f1, val_f1=val.f1)
                if val.macro_f1 > best["macro_f1"]:
                    best = {"macro_f1": val.macro_f1, "epoch": epoch + 1}
                    save_checkpoint(
                        scored,
                        out_dir / "model.pt",
                        config=config,
                        metrics={"val_macro_f1": val.macro_f1, "val_f1": val.f1, "epoch": epoch + 1},
                    )
                bar.note(f"epoch {epoch + 1} loss {np.mean(losses):.3f} val F1 {val.macro_f1:.3f}")
            # each epoch's wall and CPU seconds, so a run's time adds up over the calls that resumed it
            history.append({**entry, "seconds": time.time() - epoch_start, "cpu_seconds": time.process_time() - epoch_cpu})
            _save_resume_state(state_path, model, optimizer, config, epoch + 1, history, best, ema)
            atomic.write_json(out_dir / "history.json", _history_record(config, history, best))
    atomic.write_json(out_dir / "history.json", _history_record(config, history, best))
    return TrainResult(out_dir / "model.pt", best["macro_f1"], best["epoch"], history, time.time() - start_time)


def _history_record(config: TrainConfig, history: list[dict], best: dict) -> dict:
    return {"config": config.to_dict(), "history": history, "best": best,
            "settled": _settled(history, best, config.patience), "epochs_run": len(history)}


def _settled(history: list[dict], best: dict, patience: int | None) -> bool:
    """True when ``patience`` validations after the best one brought no new best: the run has
    converged and stops (read from the history, so a resumed run stops where it stopped)."""
    if patience is None:
        return False
    since_best = sum(1 for h in history if h["val_macro_f1"] is not None and h["epoch"] > best["epoch"])
    return since_best >= patience


def learning_rate(config: TrainConfig, progress: float) -> float:
    """The learning rate at ``progress`` (0 at the first step, 1 after the last) of a run."""
    if config.lr_schedule == "poly":
        return config.learning_rate * (1 - progress) ** 0.9
    if config.lr_schedule == "cosine":
        return config.learning_rate * 0.5 * (1 + math.cos(math.pi * progress))
    raise ValueError(f"lr_schedule must be 'poly' or 'cosine', got {config.lr_schedule!r}")


def _load_initial_weights(model: torch.nn.Module, config: TrainConfig) -> None:
    path = Path(config.init_checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"init_checkpoint {path} does not exist")
    _load_weights(model, path, mismatch=f"init_checkpoint {path} does not fit a {config.model} of width {config.width}")


def _copy_model(model: torch.nn.Module) -> torch.nn.Module:
    import copy

    ema = copy.deepcopy(model)
    for p in ema.parameters():
        p.requires_grad_(False)
    return ema


@torch.no_grad()
def _update_ema(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for e, p in zip(ema.parameters(), model.parameters()):
        e.lerp_(p, 1 - decay)
    # batch-norm statistics from the last few crops swing the predictions (Sec. 4.3 notes on
    # validation): average them over the same horizon as the weights
    for e, b in zip(ema.buffers(), model.buffers()):
        if e.is_floating_point():
            e.lerp_(b, 1 - decay)
        else:
            e.copy_(b)


def segmentation_loss(
    logits: torch.Tensor,
    labels: torch.Tensor,
    *,
    class_weights: torch.Tensor | None = None,
    dice_weight: float = 1.0,
    pixel_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Class-weighted cross-entropy plus ``dice_weight`` times the soft Dice loss.

    Pixels labelled ``IGNORE_INDEX`` count in neither term. Dice is averaged over the classes
    present in the batch's labels, so a rare class weighs as much as background.
    ``pixel_weights`` (``labels``' shape) multiplies each pixel's cross-entropy (a weighted
    mean); the Dice term is not weighted.
    """
    if pixel_weights is None:
        loss = F.cross_entropy(logits, labels, weight=class_weights, ignore_index=IGNORE_INDEX)
    else:
        per_pixel = F.cross_entropy(logits, labels, weight=class_weights, ignore_index=IGNORE_INDEX, reduction="none")
        norm = pixel_weights * (labels != IGNORE_INDEX)
        if class_weights is not None:
            norm = norm * class_weights[labels.clamp(0, logits.shape[1] - 1)]
        loss = (per_pixel * pixel_weights).sum() / norm.sum().clamp(min=1e-12)
    if dice_weight == 0:
        return loss
    valid = (labels != IGNORE_INDEX).unsqueeze(1)
    probabilities = torch.softmax(logits, dim=1) * valid
    one_hot = F.one_hot(labels.clamp(max=logits.shape[1] - 1), logits.shape[1]).permute(0, 3, 1, 2) * valid
    intersection = (probabilities * one_hot).sum(dim=(0, 2, 3))
    sizes = probabilities.sum(dim=(0, 2, 3)) + one_hot.sum(dim=(0, 2, 3))
    present = one_hot.sum(dim=(0, 2, 3)) > 0
    if not present.any():
        return loss
    dice = (2 * intersection + 1.0) / (sizes + 1.0)
    return loss + dice_weight * (1 - dice[present]).mean()


def _class_weights(labels: list[np.ndarray], config: TrainConfig) -> torch.Tensor | None:
    """Weights ~ 1/sqrt(pixel frequency), scaled so the average pixel weighs 1."""
    if config.class_weighting == "none":
        return None
    if config.class_weighting != "sqrt_inverse":
        raise ValueError(f"class_weighting must be 'sqrt_inverse' or 'none', got {config.class_weighting!r}")
    counts = sum(np.bincount(l[l != IGNORE_INDEX].ravel(), minlength=config.num_classes)[: config.num_classes] for l in labels)
    frequency = counts / max(counts.sum(), 1)
    weights = np.where(frequency > 0, 1 / np.sqrt(np.maximum(frequency, 1e-12)), 0.0)
    weights /= max((weights * frequency).sum(), 1e-12)
    return torch.tensor(weights, dtype=torch.float32)


def _validate(model, val_pairs, config: TrainConfig):
    predictions = [predict_image(model, image, tile=config.val_tile, overlap=config.val_overlap).labels for image, _ in val_pairs]
    return segmentation_scores([label for _, label in val_pairs], predictions)


def resolve_device(name: str) -> torch.device:
    """'auto' -> CUDA when available, else CPU; otherwise the named torch device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for but CUDA is not available")
    return torch.device(name)


CANE_TASK = "cane_segmentation"  # recorded in every checkpoint's .json; seed models carry "sorghum_seeds"


def save_checkpoint(model: torch.nn.Module, path: str | Path, *, config: TrainConfig, metrics: dict | None = None) -> Path:
    """Write ``path`` (a plain ``state_dict``) and ``path`` with suffix ``.json`` atomically.

    The JSON holds everything :func:`load_checkpoint` needs to rebuild the network, so the
    weights file can be loaded with ``torch.load(weights_only=True)``.
    """
    meta = {
        "task": CANE_TASK,
        "model": config.model,
        "num_classes": config.num_classes,
        "model_kwargs": config.model_kwargs(),
        "class_names": list(CLASS_NAMES[: config.num_classes]),
        "train_config": config.to_dict(),
        "metrics": metrics or {},
    }
    return write_checkpoint_files(model, path, meta)


def write_checkpoint_files(model: torch.nn.Module, path: str | Path, meta: dict, *, dtype: torch.dtype | None = None) -> Path:
    """Write the plain ``state_dict`` of ``model`` to ``path`` and ``meta`` to its ``.json``,
    each atomically; the checkpoint format of every phenoskel network. ``dtype`` (e.g.
    ``torch.float16``) stores the floating-point tensors in that precision; loading casts them
    back to the model's."""
    path = Path(path)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    if dtype is not None:
        state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
    with atomic.atomic_path(path) as tmp:
        torch.save(state, tmp)
    atomic.write_json(path.with_suffix(".json"), meta)
    return path


def load_checkpoint(path: str | Path, *, device: str = "cpu") -> tuple[torch.nn.Module, dict]:
    """Rebuild a network from ``path`` (.pt state_dict) and its ``.json``; returns (model, meta).

    The model is in eval mode on ``device``. The ``.json`` is checked against
    :class:`phenoskel.datasets.schema.SegmentationModelMeta`; a weights file that is not a
    plain state_dict (damaged, or carrying pickled code) is refused by name.
    """
    path = Path(path)
    meta_path = path.with_suffix(".json")
    for p in (path, meta_path):
        if not p.is_file():
            raise FileNotFoundError(f"checkpoint file {p} does not exist")
    meta = read_model_meta(meta_path)
    checked = validate(SegmentationModelMeta, meta, meta_path)
    if checked.task not in (None, CANE_TASK):  # None: written before checkpoints named their task
        raise ValueError(f"checkpoint {path} is a {checked.task!r} model, not a cane segmentation model "
                         f"(its {meta_path.name} has task {checked.task!r})")
    kwargs = checked.model_kwargs.model_dump(exclude_none=True)
    try:
        model = build_model(checked.model, checked.num_classes, **kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{meta_path}: cannot build the model it describes ({exc})") from None
    _load_weights(model, path, mismatch=f"weights {path} do not match the model described in {meta_path}")
    return model.to(resolve_device(device)).eval(), meta


def read_model_meta(path: str | Path) -> dict:
    """The ``.json`` beside a checkpoint, validated; returns the parsed dict."""
    from phenoskel.datasets.io import read_json

    meta = read_json(path, what="checkpoint metadata")
    validate(SegmentationModelMeta, meta, path)
    return meta


def load_weights_file(path: str | Path, *, map_location="cpu") -> dict:
    """``torch.load(path, weights_only=True)``: tensors and plain containers only, never code.

    Anything torch cannot load that way (a damaged file, a file carrying pickled objects,
    something else with a ``.pt`` name) raises a one-line ``ValueError`` naming the file.
    Loading such a file with ``weights_only=False`` would run whatever code it carries.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file {path} does not exist")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception:  # torch raises UnpicklingError, RuntimeError, EOFError, ... for a bad file
        raise ValueError(f"{path}: not a phenoskel checkpoint, or damaged (it does not load as plain tensors)") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a phenoskel checkpoint (holds a {type(state).__name__}, not a dict of tensors)")
    return state


def _load_weights(model: torch.nn.Module, path: Path, *, mismatch: str) -> None:
    """Load a plain state_dict (``weights_only``: no pickled code); ``mismatch`` leads the error
    raised when it does not fit ``model``."""
    state = load_weights_file(path)
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError, ValueError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{mismatch}: {reason}") from None


def _save_resume_state(path: Path, model, optimizer, config: TrainConfig, epoch: int, history: list, best: dict, ema=None) -> None:
    state = {
        "model": model.state_dict(),
        **({"ema": ema.state_dict()} if ema is not None else {}),
        "optimizer": optimizer.state_dict(),
        "epoch": epoch,
        "config": json.dumps(config.to_dict()),
        "history": json.dumps(history),
        "best": json.dumps(best),
    }
    with atomic.atomic_path(path) as tmp:
        torch.save(state, tmp)


def _load_resume_state(path: Path, model, optimizer, config: TrainConfig, device, ema=None) -> tuple[int, list, dict]:
    state = load_weights_file(path, map_location=device)
    try:
        saved, wanted = json.loads(state["config"]), json.loads(json.dumps(config.to_dict()))
        same = {k: v for k, v in saved.items() if k != "device"} == {k: v for k, v in wanted.items() if k != "device"}  # another device may resume
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: not a phenoskel resume state (no readable training config)") from None
    if not same:
        raise ValueError(f"{path} was written with a different training config; use another output folder or resume=False")
    try:
        model.load_state_dict(state["model"])
        if ema is not None:
            ema.load_state_dict(state["ema"])
        optimizer.load_state_dict(state["optimizer"])
        return int(state["epoch"]), json.loads(state["history"]), json.loads(state["best"])
    except (KeyError, TypeError, ValueError, RuntimeError):
        raise ValueError(f"{path}: damaged resume state; delete it or use --no-resume") from None
