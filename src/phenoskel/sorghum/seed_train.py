"""Training the seed network on a few labelled images (Sec. 3.3.1: ten, spread over species).

``train_seeds`` picks ``config.images`` training images spread evenly over the species
(:func:`phenoskel.sorghum.seed_data.spread_over_species`) and ``config.val_images`` more for
validation, trains on random augmented crops and keeps the weights with the best validation
instance F1 (seeds decoded and matched at IoU 0.5, as in evaluation).

Loss: cross-entropy + Dice on the three classes (:func:`phenoskel.segmentation.train.segmentation_loss`,
so the rare boundary class weighs as much as the background) plus ``distance_weight`` times the
binary cross-entropy of the distance channel against the normalised seed-centre distance
(:func:`phenoskel.sorghum.seed_decode.seed_targets`), weighted ``1 + seed_pixel_weight`` on
seed pixels so the centres are learnt rather than the easy background.

Augmentation works on the instance map, not on the targets, so the targets are exact after any
resize or rotation: random (resized) crop, a quarter turn and flips, a small rotation, and the
photometric jitter of Sec. 4.3.2 (off by default, as there). Outside the image is black, the
lab's background. Everything random derives from ``SeedTrainConfig.seed``.

Files written to the output folder: ``model.pt`` + ``model.json`` (best validation F1, see
:mod:`phenoskel.sorghum.seed_model`; the JSON lists the training and validation images) and
``history.json`` (loss and validation scores per epoch).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from phenoskel import atomic
from phenoskel.progress import progress_bar
from phenoskel.sorghum.seed_data import SeedImage, read_seed_pair, spread_over_species
from phenoskel.sorghum.seed_decode import DecodeConfig, SeedInstances, seed_targets
from phenoskel.sorghum.seed_metrics import SeedScores, fit_calibration


@dataclass(frozen=True)
class SeedTrainConfig:
    """Training settings; the defaults train a narrow UNet on one CPU thread in about 10 minutes
    (480 steps of 8 crops, plus validating two 1440x1080 images per epoch)."""

    model: str = "seed_unet"
    width: int = 8  # channels of the first level (~0.2 M parameters at depth 3)
    depth: int = 3  # down-samplings: a ~60 px receptive field for 10-25 px seeds
    images: int = 10  # Sec. 3.3.1: ten labelled 1440x1080 images, spread over the species
    val_images: int = 2  # further images for choosing the best epoch (ours)
    epochs: int = 30
    crops_per_epoch: int = 128
    batch_size: int = 8
    crop_size: int = 96  # px; several seeds and their neighbours
    learning_rate: float = 3e-3  # AdamW
    lr_schedule: str = "poly"  # as the cane trainer: "poly" or "cosine"
    weight_decay: float = 1e-4
    dice_weight: float = 1.0
    distance_weight: float = 1.0
    seed_pixel_weight: float = 4.0  # extra weight of seed pixels in the distance loss
    contact_weight: float = 0.0  # extra weight of the pixels where two seeds meet, in both losses (ours; 0 = off)
    seed_centred_prob: float = 0.7  # chance that a crop is centred on a seed pixel
    resize_range: tuple[float, float] = (0.8, 1.25)  # seed size varies with the camera distance
    rotation_max_deg: float = 20.0  # 0 = off
    flips: bool = True  # quarter turns and mirror images: a seed has no up
    photometric: bool = False  # Sec. 4.3.2: jitter hurt on the tight-domain flash images
    seed: int = 0
    split_seed: int = 0  # which images are chosen for training and validation
    val_every: int = 1
    val_mode: str = "whole"  # inference mode of validation ("whole" is faster on a CPU)
    tune_decode: bool = True  # choose the decoding thresholds on the validation images (ours)
    tune_mirrors: int = 4  # tune them on maps averaged over this many mirror images (1, 2 or 4), and infer so (ours)
    # fine-tune: start from the weights of this seed model.pt (same model, width and depth)
    # instead of random ones; Sec. 3.3.1 fine-tunes a pretrained network
    init_checkpoint: str | None = None
    device: str = "auto"

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.val_every < 1 or self.images < 1 or self.val_images < 1:
            raise ValueError(f"SeedTrainConfig: epochs, val_every, images and val_images must be >= 1, got {self}")
        from phenoskel.sorghum.seed_model import is_mirror_count

        if not is_mirror_count(self.tune_mirrors):
            raise ValueError(f"SeedTrainConfig: tune_mirrors must be 1, 2 or 4, got {self.tune_mirrors!r}")
        if self.crop_size < 16 or self.batch_size < 1 or self.crops_per_epoch < 1:
            raise ValueError(f"SeedTrainConfig: crop_size >= 16, batch_size >= 1 and crops_per_epoch >= 1 needed, got {self}")
        low, high = self.resize_range
        if not 0 < low <= high:
            raise ValueError(f"SeedTrainConfig.resize_range must satisfy 0 < low <= high, got {self.resize_range}")
        if self.contact_weight < 0 or self.seed_pixel_weight < 0:
            raise ValueError(f"SeedTrainConfig: contact_weight and seed_pixel_weight must be >= 0, got {self.contact_weight}, {self.seed_pixel_weight}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "SeedTrainConfig":
        if "tune_flip" in data:  # the older form: true meant the left-right mirror image
            flip = data["tune_flip"]
            if not isinstance(flip, bool):
                raise ValueError(f"seed training option tune_flip must be true or false, got {flip!r}")
            data = {k: v for k, v in data.items() if k != "tune_flip"}
            data.setdefault("tune_mirrors", 2 if flip else 1)
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown seed training options {sorted(unknown)}")
        from phenoskel.config import config_from_dict  # tuples from JSON lists

        return config_from_dict(cls, data, source="seed training config")

    def model_kwargs(self) -> dict:
        return {"width": self.width, "depth": self.depth}


@dataclass(frozen=True)
class SeedTrainResult:
    checkpoint: Path
    best_val_f1: float
    best_epoch: int
    history: list[dict]
    seconds: float
    train_images: list[str]
    val_images: list[str]


def choose_images(samples: list[SeedImage], config: SeedTrainConfig) -> tuple[list[SeedImage], list[SeedImage]]:
    """Training images spread over the species, then validation images from the rest."""
    if len(samples) < 2:
        raise ValueError(f"seed training needs at least 2 labelled images (training + validation), got {len(samples)}")
    n_train = min(config.images, len(samples) - 1)
    train = spread_over_species(samples, n_train, seed=config.split_seed)
    names = {s.name for s in train}
    rest = [s for s in samples if s.name not in names]
    return train, spread_over_species(rest, config.val_images, seed=config.split_seed + 1)


def train_seeds(
    samples: list[SeedImage],
    out_dir: str | Path,
    *,
    config: SeedTrainConfig = SeedTrainConfig(),
    decode: DecodeConfig = DecodeConfig(),
    progress: bool = True,
) -> SeedTrainResult:
    """Train the seed network; see the module docstring.

    Parameters
    ----------
    samples : list of SeedImage
        The labelled set; ``config.images`` + ``config.val_images`` of them are used.
    out_dir : path
        Folder for ``model.pt``/``model.json`` and ``history.json``.
    config : SeedTrainConfig
    decode : DecodeConfig
        Decoding used in validation; recorded in the checkpoint.
    progress : bool
        Show a progress bar with the loss and the validation F1.

    Returns
    -------
    SeedTrainResult
    """
    from phenoskel.segmentation.models import build_model
    from phenoskel.segmentation.train import learning_rate, resolve_device
    from phenoskel.sorghum.seed_model import save_seed_checkpoint

    start_time = time.time()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    train_set, val_set = choose_images(samples, config)
    train_pairs = [read_seed_pair(s) for s in train_set]
    val_pairs = [read_seed_pair(s) for s in val_set]
    device = resolve_device(config.device)
    torch.manual_seed(config.seed)
    model = build_model(config.model, 4, **config.model_kwargs()).to(device)
    if config.init_checkpoint is not None:
        _load_initial_weights(model, config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    crops = SeedCrops(train_pairs, config)
    steps_per_epoch = math.ceil(config.crops_per_epoch / config.batch_size)
    total_steps = steps_per_epoch * config.epochs
    history, best = [], {"f1": -1.0, "epoch": -1}
    names = {"train_images": [s.name for s in train_set], "val_images": [s.name for s in val_set],
             "image_width": int(np.median([image.shape[1] for image, _ in train_pairs]))}  # the seeds' pixel scale
    with progress_bar(total_steps, what="training seeds", enabled=progress) as bar:
        for epoch in range(config.epochs):
            torch.manual_seed(config.seed * 100_003 + epoch)
            model.train()
            losses = []
            for step in range(steps_per_epoch):
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(config, (epoch * steps_per_epoch + step) / total_steps)
                first = step * config.batch_size
                images, classes, distance = crops.batch(epoch, range(first, min(first + config.batch_size, config.crops_per_epoch)))
                loss = seed_loss(model(_to_tensor(images, device)), torch.from_numpy(classes).long().to(device), torch.from_numpy(distance).to(device), config=config)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                losses.append(loss.item())
                shown = f"{best['f1']:.3f}" if best["epoch"] >= 0 else "-"  # before the first validation
                bar.advance(note=f"epoch {epoch + 1} loss {np.mean(losses):.3f} val F1 {shown}")
            entry = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "val_f1": None}
            if (epoch + 1) % config.val_every == 0 or epoch + 1 == config.epochs:
                scores, confidence, is_tp = _validate(model, val_pairs, config, decode)
                entry.update(val_f1=scores.instance_f1, val_count_mae=scores.count_mae)
                f1 = -0.5 if np.isnan(scores.instance_f1) else scores.instance_f1
                if f1 > best["f1"]:
                    best = {"f1": f1, "epoch": epoch + 1}
                    calibration = fit_calibration(confidence, is_tp) if decode.calibration is None else decode.calibration
                    metrics = {"val_f1": scores.instance_f1, "val_count_mae": scores.count_mae, "val_ece_raw": scores.ece, "epoch": epoch + 1}
                    save_seed_checkpoint(
                        model, out_dir / "model.pt", model_name=config.model, model_kwargs=config.model_kwargs(),
                        train_config=config.to_dict(), metrics=metrics,
                        extra={**names, "decode": asdict(dataclasses.replace(decode, calibration=calibration))},
                    )  # fmt: skip
            history.append(entry)
            atomic.write_json(out_dir / "history.json", {"config": config.to_dict(), "history": history, "best": best, **names})
    if config.tune_decode:
        from phenoskel.sorghum.seed_model import load_seed_checkpoint

        best_model, meta = load_seed_checkpoint(out_dir / "model.pt", device=str(device))
        meta, tuned_scores = _retuned(best_model, meta, val_pairs, base=decode, mirrors=config.tune_mirrors, calibration=decode.calibration)
        meta["metrics"].update(val_f1_tuned_decode=tuned_scores.instance_f1, val_count_mae_tuned_decode=tuned_scores.count_mae)
        best["f1_tuned_decode"] = tuned_scores.instance_f1
        atomic.write_json(out_dir / "model.json", meta)
        atomic.write_json(out_dir / "history.json", {"config": config.to_dict(), "history": history, "best": best, **names})
    return SeedTrainResult(out_dir / "model.pt", best["f1"], best["epoch"], history, time.time() - start_time, names["train_images"], names["val_images"])


def seed_loss(logits: torch.Tensor, classes: torch.Tensor, distance: torch.Tensor, *, config: SeedTrainConfig) -> torch.Tensor:
    """Class loss (CE + Dice) plus the weighted BCE of the centre-distance channel.

    With ``config.contact_weight`` > 0 the pixels where two seeds meet (:func:`contact_pixels`)
    weigh ``1 + contact_weight`` in the cross-entropy and in the distance loss: they are few, yet
    they decide whether two touching seeds come out as one mask or two.

    Examples
    --------
    >>> classes = torch.zeros(1, 8, 8, dtype=torch.long); classes[0, 2:6, 2:6] = 1
    >>> loss = seed_loss(torch.zeros(1, 4, 8, 8), classes, torch.zeros(1, 8, 8), config=SeedTrainConfig(contact_weight=2.0))
    >>> bool(torch.isfinite(loss))
    True
    """
    from phenoskel.segmentation.train import segmentation_loss

    pixel_weight = torch.ones_like(distance)
    if config.contact_weight > 0:
        pixel_weight = pixel_weight + config.contact_weight * contact_pixels(classes).float()
    loss = segmentation_loss(logits[:, :3], classes, dice_weight=config.dice_weight, pixel_weights=None if config.contact_weight == 0 else pixel_weight)
    if config.distance_weight == 0:
        return loss
    weight = pixel_weight * (1.0 + config.seed_pixel_weight * (classes > 0).float())
    bce = F.binary_cross_entropy_with_logits(logits[:, 3], distance, weight=weight, reduction="sum") / weight.sum()
    return loss + config.distance_weight * bce


def contact_pixels(classes: torch.Tensor) -> torch.Tensor:
    """Boundary pixels with no background pixel in their 3x3 neighbourhood: where two seeds meet.

    ``classes`` is ``(N, H, W)`` of background 0 / seed 1 / boundary 2 (:func:`seed_targets`); a
    boundary pixel on a seed's outer rim has a background neighbour, one on the contact line
    with another seed has none.

    Examples
    --------
    >>> inst = np.zeros((5, 8), np.int32); inst[1:4, 1:4] = 1; inst[1:4, 4:7] = 2  # two seeds side by side
    >>> classes = torch.from_numpy(seed_targets(inst)[0]).long()[None]
    >>> contact_pixels(classes)[0, 2].tolist()
    [False, False, False, True, True, False, False, False]
    """
    background = (classes == 0).float().unsqueeze(1)
    near_background = F.max_pool2d(background, 3, stride=1, padding=1).squeeze(1) > 0
    return (classes == 2) & ~near_background


def _load_initial_weights(model: torch.nn.Module, config: SeedTrainConfig) -> None:
    """Copy the weights of ``config.init_checkpoint`` (a seed checkpoint of the same network) into ``model``."""
    from phenoskel.sorghum.seed_model import load_seed_checkpoint

    path = Path(config.init_checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"init_checkpoint {path} does not exist")
    initial, meta = load_seed_checkpoint(path)
    if meta["model"] != config.model or meta["model_kwargs"] != config.model_kwargs():
        raise ValueError(
            f"init_checkpoint {path} is a {meta['model']} {meta['model_kwargs']}, "
            f"not the {config.model} {config.model_kwargs()} being trained"
        )
    model.load_state_dict(initial.state_dict())


def _to_tensor(images: np.ndarray, device) -> torch.Tensor:
    from phenoskel.segmentation.infer import to_tensor

    return to_tensor(images).to(device)


def _validate(model, val_pairs, config: SeedTrainConfig, decode: DecodeConfig):
    """Validation scores with the raw confidences, and every seed's (confidence, is TP)."""
    from phenoskel.sorghum.seed_metrics import aggregate_scores, score_image
    from phenoskel.sorghum.seed_tiles import predict_seeds

    raw = dataclasses.replace(decode, calibration=None)
    images = []
    for image, truth in val_pairs:
        prediction: SeedInstances = predict_seeds(model, image, mode=config.val_mode, decode=raw)
        images.append(score_image(truth, prediction))
    confidence = np.concatenate([np.asarray(s.confidence, float) for s in images])
    is_tp = np.concatenate([np.asarray(s.is_tp, bool) for s in images])
    return aggregate_scores(images), confidence, is_tp


# decoding thresholds tried by tune_decode (the best F1 on the validation images wins; ours)
DECODE_GRID: dict[str, tuple] = {
    "foreground_threshold": (0.4, 0.5, 0.6),
    "marker_threshold": (0.3, 0.35, 0.4, 0.5, 0.6),
    "absorb_area": (0, 20, 40, 60),
    "min_area": (10, 15, 20, 30),
}


def tune_decode(
    model, pairs, *, base: DecodeConfig = DecodeConfig(), grid: dict[str, tuple] | None = None, rounds: int = 2, mirrors: int = 1,
    bar=None,
):  # fmt: skip
    """The decoding of ``grid`` (default :data:`DECODE_GRID`) with the best instance F1 on the
    labelled ``pairs`` (image, instances).

    Coordinate search from ``base``: each option in turn takes the grid value that scores best
    with the others held, for ``rounds`` passes over the options (a full product of the default
    grid is 240 decodings per image; the search needs about 35). The network's maps are
    computed once per image (averaged over ``mirrors`` mirror images,
    :func:`~phenoskel.sorghum.seed_model.seed_maps`, by the network with its batch norms fused); only the decoding is repeated. Returns ``(DecodeConfig,
    (SeedScores, confidence, is_tp))`` of the winner, with raw (uncalibrated) confidences for
    fitting the calibration. ``bar`` (a :class:`phenoskel.progress.ProgressBar`) advances once
    per image's maps and once per decoding tried, ``len(pairs) + rounds * (values in grid)``.

    Examples
    --------
    >>> import torch; from phenoskel.segmentation.models import build_model
    >>> image = np.zeros((40, 40, 3), np.uint8); image[10:20, 10:20] = 200
    >>> truth = np.zeros((40, 40), np.int32); truth[10:20, 10:20] = 1
    >>> _ = torch.manual_seed(0); model = build_model("seed_unet", 4, width=4, depth=2).eval()
    >>> decode, (scores, confidence, is_tp) = tune_decode(model, [(image, truth)], grid={"min_area": (10, 20)}, rounds=1)
    >>> decode.min_area in (10, 15, 20) and confidence.shape == is_tp.shape  # 15: the base, kept on a tie
    True
    """
    from phenoskel.sorghum.seed_decode import decode_seeds
    from phenoskel.sorghum.seed_metrics import aggregate_scores, score_image
    from phenoskel.sorghum.seed_model import seed_maps
    from phenoskel.sorghum.seed_roi import lit_box

    if not pairs:
        raise ValueError("tune_decode needs labelled images")
    if rounds < 1:
        raise ValueError(f"tune_decode: rounds must be >= 1, got {rounds}")
    grid = DECODE_GRID if grid is None else grid
    from phenoskel.segmentation.infer import fuse_for_inference

    model = fuse_for_inference(model)
    maps = []
    for image, truth in pairs:
        box = lit_box(image) or (slice(0, image.shape[0]), slice(0, image.shape[1]))
        probabilities, distance = seed_maps(model, image[box][None], mirrors=mirrors)
        maps.append((probabilities[0], distance[0], truth[box]))
        if bar is not None:
            bar.advance()
    tried: dict[DecodeConfig, tuple] = {}

    def score(decode: DecodeConfig) -> float:
        if decode not in tried:
            images = [score_image(truth, decode_seeds(p, d, config=decode)) for p, d, truth in maps]
            scores = aggregate_scores(images)
            confidence = np.concatenate([np.asarray(s.confidence, float) for s in images])
            is_tp = np.concatenate([np.asarray(s.is_tp, bool) for s in images])
            f1 = -1.0 if np.isnan(scores.instance_f1) else scores.instance_f1
            tried[decode] = (f1, (scores, confidence, is_tp))
        return tried[decode][0]

    best = dataclasses.replace(base, calibration=None)
    for _ in range(rounds):
        for key in sorted(grid):
            candidates = [dataclasses.replace(best, **{key: value}) for value in grid[key]]
            best = max([best, *candidates], key=score)  # ties keep the earlier: the current choice first
            if bar is not None:
                bar.advance(len(candidates), note=f"{key} {getattr(best, key)}, F1 {tried[best][0]:.3f}")
    return best, tried[best][1]


def retune_checkpoint(
    checkpoint: str | Path, samples: list[SeedImage], out_dir: str | Path, *, images: int | None = None, mirrors: int = 4,
    progress: bool = True,
) -> tuple[Path, DecodeConfig, SeedScores]:  # fmt: skip
    """Choose a trained checkpoint's decoding and calibration again, on other labelled images.

    The images of ``samples`` the checkpoint was trained on are left out, and of the rest
    ``images`` spread over species and panicles are used (None: all). :func:`tune_decode`
    starts from the checkpoint's own decoding (on maps averaged over ``mirrors`` mirror
    images), then the confidence calibration is refitted on the winner. Writes
    ``out_dir/model.pt`` (the same weights) and ``model.json`` (the new ``decode``,
    ``inference.mirrors`` and the names of the images, under ``tuned_on``). More labelled images
    than the training's few validation views give a steadier choice.

    Returns the checkpoint written, the decoding and its scores on the images used.
    """
    import shutil

    from phenoskel.sorghum.seed_model import checkpoint_decode_config, load_seed_checkpoint

    out_dir = Path(out_dir)
    if (out_dir / "model.pt").resolve() == Path(checkpoint).resolve():
        raise ValueError(f"retuning {checkpoint} would overwrite it: write the retuned checkpoint to another folder")
    model, meta = load_seed_checkpoint(checkpoint)
    trained = set(meta.get("train_images", []))
    samples = [s for s in samples if s.name not in trained]
    if not samples:
        raise ValueError(f"retuning {checkpoint} needs labelled images it was not trained on")
    if images is not None:
        if not 1 <= images <= len(samples):
            raise ValueError(f"images must be between 1 and the {len(samples)} labelled images {checkpoint} was not trained on, got {images}")
        samples = spread_over_species(samples, images)
    rounds = 2
    with progress_bar(2 * len(samples) + rounds * sum(map(len, DECODE_GRID.values())), what="tuning the decoding", enabled=progress) as bar:
        pairs = []
        for sample in samples:
            pairs.append(read_seed_pair(sample))
            bar.advance(note=sample.name)
        meta, scores = _retuned(model, meta, pairs, base=checkpoint_decode_config(meta), mirrors=mirrors, rounds=rounds, bar=bar)
    meta["tuned_on"] = [s.name for s in samples]
    meta["metrics"] = {**meta.get("metrics", {}), "tuned_f1": scores.instance_f1, "tuned_count_mae": scores.count_mae}
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_path(out_dir / "model.pt") as tmp:
        shutil.copyfile(checkpoint, tmp)
    atomic.write_json(out_dir / "model.json", meta)
    return out_dir / "model.pt", checkpoint_decode_config(meta), scores


def _retuned(model, meta: dict, pairs, *, base: DecodeConfig, mirrors: int, calibration=None, rounds: int = 2, bar=None):
    """``meta`` with the decoding :func:`tune_decode` chooses on ``pairs`` from ``base``, its
    calibration (fitted on the winner unless given) and ``inference.mirrors``; and the winner's scores."""
    tuned, (scores, confidence, is_tp) = tune_decode(
        model, pairs, base=dataclasses.replace(base, calibration=None), rounds=rounds, mirrors=mirrors, bar=bar,
    )  # fmt: skip
    calibration = fit_calibration(confidence, is_tp) if calibration is None else calibration
    return {**meta, "decode": asdict(dataclasses.replace(tuned, calibration=calibration)), "inference": {"mirrors": mirrors}}, scores


class SeedCrops:
    """Random augmented training crops and their targets; item ``i`` of epoch ``e`` is a pure
    function of ``(seed, e, i)``."""

    def __init__(self, pairs: list[tuple[np.ndarray, np.ndarray]], config: SeedTrainConfig):
        if not pairs:
            raise ValueError("no training images")
        self.pairs, self.config = pairs, config
        rng = np.random.default_rng(config.seed)
        self._seed_pixels = []
        for _, instances in pairs:
            rows, cols = np.nonzero(instances)
            keep = rng.choice(rows.size, size=min(4096, rows.size), replace=False) if rows.size else np.zeros(0, int)
            self._seed_pixels.append(np.stack([rows[keep], cols[keep]], axis=1))

    def item(self, epoch: int, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(crop image uint8 (S, S, 3), classes uint8 (S, S), distance float32 (S, S))."""
        c = self.config
        rng = np.random.default_rng((c.seed, epoch, index))
        k = int(rng.integers(len(self.pairs)))
        image, instances = self.pairs[k]
        centre = None
        if self._seed_pixels[k].size and rng.random() < c.seed_centred_prob:
            centre = self._seed_pixels[k][int(rng.integers(len(self._seed_pixels[k])))]
        scale = float(np.exp(rng.uniform(np.log(c.resize_range[0]), np.log(c.resize_range[1]))))
        window = max(4, round(c.crop_size / scale))
        crop, ids = _window(image, instances, window, centre, rng)
        if window != c.crop_size:
            interpolation = cv2.INTER_AREA if window > c.crop_size else cv2.INTER_LINEAR
            crop = cv2.resize(crop, (c.crop_size, c.crop_size), interpolation=interpolation)
            index_map = np.minimum(((np.arange(c.crop_size) + 0.5) * window / c.crop_size).astype(int), window - 1)
            ids = ids[np.ix_(index_map, index_map)]
        if c.flips:
            turns = int(rng.integers(4))
            crop, ids = np.rot90(crop, turns), np.rot90(ids, turns)
            if rng.random() < 0.5:
                crop, ids = crop[:, ::-1], ids[:, ::-1]
        if c.rotation_max_deg > 0:
            angle = float(rng.uniform(-c.rotation_max_deg, c.rotation_max_deg))
            matrix = cv2.getRotationMatrix2D(((c.crop_size - 1) / 2, (c.crop_size - 1) / 2), angle, 1.0)
            size = (c.crop_size, c.crop_size)
            crop = cv2.warpAffine(np.ascontiguousarray(crop), matrix, size, flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))
            ids = cv2.warpAffine(np.ascontiguousarray(ids, np.float32), matrix, size, flags=cv2.INTER_NEAREST, borderValue=0).astype(np.int32)
        if c.photometric:
            from phenoskel.segmentation.augment import photometric

            crop = photometric(np.ascontiguousarray(crop), brightness=0.2, contrast=0.2, saturation=0.2, hue=0.05, rng=rng)
        classes, distance = seed_targets(np.ascontiguousarray(ids))
        return np.ascontiguousarray(crop), classes, distance

    def batch(self, epoch: int, indices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        items = [self.item(epoch, i) for i in indices]
        return tuple(np.stack(parts) for parts in zip(*items))  # type: ignore[return-value]


def _window(image: np.ndarray, instances: np.ndarray, size: int, centre, rng) -> tuple[np.ndarray, np.ndarray]:
    """A ``size`` square of the image (containing ``centre`` when given), black / 0 outside."""
    h, w = instances.shape

    def origin(length: int, c) -> int:
        low, high = min(0, length - size), max(0, length - size)
        if c is not None:
            low, high = max(low, int(c) - size + 1), min(high, int(c))
        return int(rng.integers(low, high + 1))

    top = origin(h, None if centre is None else centre[0])
    left = origin(w, None if centre is None else centre[1])
    crop = np.zeros((size, size, 3), np.uint8)
    ids = np.zeros((size, size), np.int32)
    y0, x0, y1, x1 = max(top, 0), max(left, 0), min(top + size, h), min(left + size, w)
    crop[y0 - top : y1 - top, x0 - left : x1 - left] = image[y0:y1, x0:x1]
    ids[y0 - top : y1 - top, x0 - left : x1 - left] = instances[y0:y1, x0:x1]
    return crop, ids
