"""Scoring a seed segmenter (the network or the classical baseline) on labelled images, and
writing seed predictions: the code behind ``phenoskel sorghum seeds eval`` and ``predict``.

A *segmenter* is any function ``image -> SeedInstances``; :func:`make_segmenter` builds the
network's (tiled or whole-image) or the baseline's, so both are scored the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phenoskel.sorghum.seed_baseline import BaselineConfig, segment_seeds_classical
from phenoskel.sorghum.seed_data import SeedImage, read_seed_image, read_seed_pair
from phenoskel.sorghum.seed_decode import DecodeConfig, SeedInstances
from phenoskel.sorghum.seed_metrics import MIN_TRUE_AREA, SeedScores, seed_scores
from phenoskel.sorghum.seed_roi import LitRegionConfig
from phenoskel.sorghum.seed_tiles import TileConfig, predict_seeds

Segmenter = Callable[[np.ndarray], SeedInstances]
METHODS = ("network", "baseline")
PREDICTIONS_INDEX = "seeds.json"  # written last by write_predictions


def make_segmenter(
    method: str = "network",
    *,
    model=None,
    meta: dict | None = None,
    checkpoint: str | Path | None = None,
    mode: str = "whole",
    tiles: TileConfig = TileConfig(),
    decode: DecodeConfig | None = None,
    baseline: BaselineConfig = BaselineConfig(),
    lit: LitRegionConfig | None = LitRegionConfig(),
    device: str = "cpu",
    scale: float = 1.0,
    mirrors: int | None = None,
) -> Segmenter:
    """``image -> SeedInstances`` of the seed network or of the classical baseline.

    The function a pipeline calls once and then applies to every view: each returned
    :class:`SeedInstances` holds the seed masks and one calibrated confidence per seed.

    Parameters
    ----------
    method : {"network", "baseline"}
    model : torch.nn.Module, optional
        A loaded seed network; without it (and without ``checkpoint``) the seed model shipped
        with phenoskel (:data:`phenoskel.sorghum.seed_model.DEFAULT_CHECKPOINT`) is loaded.
    meta : dict, optional
        The checkpoint metadata of ``model`` (:func:`phenoskel.sorghum.seed_model.load_seed_checkpoint`):
        its decoding and ``inference.mirrors`` become the defaults of ``decode`` and ``mirrors``.
    checkpoint : path, optional
        A seed checkpoint (``.pt`` with its ``.json``) to load instead of the shipped one.
    mode : {"whole", "tiles"}
        Whole lit region in one pass (the default: as accurate and faster on a CPU, see
        docs/sorghum_seeds.md) or the 120x90 tiles and merge of Sec. 3.3.1.
    decode : DecodeConfig, optional
        Default: the checkpoint's decoding and confidence calibration (``DecodeConfig()`` with a
        ``model`` passed in without its ``meta``).
    tiles, baseline, lit
        :class:`TileConfig`, :class:`BaselineConfig`, :class:`LitRegionConfig` (None: every pixel).
    device : str
        Where a loaded checkpoint runs.
    scale : float
        The network sees the image enlarged by this factor (bilinear) and the seed ids are
        taken back at the image's size (ours; 1 = as it is). The shipped model is trained on
        seeds of 10-25 px (1440x1080 views); 720x540 views need 2 (docs/sorghum_seeds.md).
        The baseline ignores it.
    mirrors : {1, 2, 4}, optional
        Average the network's maps over this many mirror images (ours,
        :func:`phenoskel.sorghum.seed_model.seed_maps`). Default: what the checkpoint's decoding
        was chosen with (``inference.mirrors`` in its JSON; 4 for the shipped model), 1 with a
        ``model`` passed in without its ``meta``. The network runs with its batch norms fused
        into the convolutions (:func:`phenoskel.segmentation.infer.fuse_for_inference`).

    Raises
    ------
    FileNotFoundError
        When the network is asked for without a model or checkpoint and no seed model is shipped.

    Examples
    --------
    >>> segment = make_segmenter("baseline")
    >>> segment(np.zeros((90, 120, 3), np.uint8)).count
    0
    """
    if method == "baseline":
        return lambda image: segment_seeds_classical(image, config=baseline, lit=lit)
    if method != "network":
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    from phenoskel.sorghum.seed_model import MIRRORS, checkpoint_decode_config, checkpoint_mirrors, is_mirror_count, load_seed_checkpoint, resolve_checkpoint

    if model is None:
        if meta is not None:
            raise ValueError("meta describes a model: pass it with the model, or pass a checkpoint")
        model, meta = load_seed_checkpoint(resolve_checkpoint(checkpoint), device=device)
    elif checkpoint is not None:
        raise ValueError("pass either a model or a checkpoint, not both")
    if meta is not None:
        decode = checkpoint_decode_config(meta) if decode is None else decode
        mirrors = checkpoint_mirrors(meta) if mirrors is None else mirrors
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale}")
    decode = DecodeConfig() if decode is None else decode
    mirrors = 1 if mirrors is None else mirrors
    if not is_mirror_count(mirrors):
        raise ValueError(f"mirrors must be one of {MIRRORS}, got {mirrors!r}")
    from phenoskel.segmentation.infer import fuse_for_inference

    model = fuse_for_inference(model)
    if scale == 1:
        return lambda image: predict_seeds(model, image, mode=mode, tiles=tiles, decode=decode, lit=lit, mirrors=mirrors)
    return lambda image: _predict_scaled(image, scale, lambda big: predict_seeds(model, big, mode=mode, tiles=tiles, decode=decode, lit=lit, mirrors=mirrors))


def _predict_scaled(image: np.ndarray, scale: float, predict: Segmenter) -> SeedInstances:
    """``predict`` on ``image`` resized by ``scale``; the seed ids sampled back at every pixel
    centre of ``image``, seeds that no pixel keeps dropped."""
    import cv2

    from phenoskel.sorghum.seed_decode import empty_instances

    h, w = image.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    found = predict(cv2.resize(image, size, interpolation=cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA))
    rows = np.minimum(((np.arange(h) + 0.5) * size[1] / h).astype(int), size[1] - 1)
    cols = np.minimum(((np.arange(w) + 0.5) * size[0] / w).astype(int), size[0] - 1)
    labels = found.labels[np.ix_(rows, cols)]
    kept = np.unique(labels)
    kept = kept[kept > 0]
    if kept.size == 0:
        return empty_instances((h, w))
    renumber = np.zeros(found.count + 1, np.int32)
    renumber[kept] = np.arange(1, kept.size + 1)
    return SeedInstances(renumber[labels], np.asarray(found.confidence)[kept - 1])


@dataclass(frozen=True)
class Evaluation:
    scores: SeedScores
    seconds_per_image: float
    predictions: list[SeedInstances]


def evaluate_seeds(
    samples: list[SeedImage], segmenter: Segmenter, *, progress: bool = False, desc: str = "scoring",
    min_true_area: int = MIN_TRUE_AREA,
) -> Evaluation:  # fmt: skip
    """Segment every labelled image and score it (:func:`phenoskel.sorghum.seed_metrics.seed_scores`;
    true seeds under ``min_true_area`` px are unlabelled)."""
    from phenoskel.progress import track

    if not samples:
        raise ValueError("no labelled images to score")
    truths, predictions, seconds = [], [], 0.0
    for sample in track(samples, what=desc, enabled=progress):
        image, truth = read_seed_pair(sample)
        start = time.perf_counter()
        predictions.append(segmenter(image))
        seconds += time.perf_counter() - start
        truths.append(truth)
    scores = seed_scores(truths, predictions, names=[s.name for s in samples], min_true_area=min_true_area)
    return Evaluation(scores, seconds / len(samples), predictions)


def overlay(image: np.ndarray, instances: SeedInstances, *, truth: np.ndarray | None = None) -> np.ndarray:
    """RGB picture of the seeds: each predicted seed tinted by a colour of its own, its outline
    white; with ``truth``, true seeds that were missed outlined red."""
    from skimage.segmentation import find_boundaries

    out = image.astype(np.float32) * 0.6
    if instances.count:
        palette = np.random.default_rng(0).integers(60, 256, size=(instances.count + 1, 3)).astype(np.float32)
        seeds = instances.labels > 0
        out[seeds] = 0.5 * out[seeds] + 0.5 * palette[instances.labels[seeds]]
        out[find_boundaries(instances.labels, mode="inner")] = 255
    if truth is not None:
        from phenoskel.sorghum.seed_metrics import match_instances

        matched = match_instances(truth, instances.labels).truth_ids
        missed = np.isin(truth, matched, invert=True) & (truth > 0)
        out[find_boundaries(np.where(missed, truth, 0), mode="inner")] = (255, 40, 40)
    return np.clip(out, 0, 255).astype(np.uint8)


def write_predictions(
    images: list[tuple[str, Path]], segmenter: Segmenter, out_dir: str | Path, *, progress: bool = True, meta: dict | None = None
) -> list[Path]:
    """Segment each (name, path) and write ``<out>/<name>.png`` (uint16 seed ids, 0 = none),
    ``<name>.json`` (per-seed id, confidence, area, centroid, bbox), ``<name>_overlay.png`` and
    ``seeds.json`` (the seed count of every image). Returns the instance-map paths."""
    from phenoskel import atomic
    from phenoskel.datasets.io import write_png
    from phenoskel.outputs import output_path
    from phenoskel.progress import track

    out_dir = Path(out_dir)
    written, counts = [], {}
    for name, path in track(images, what="segmenting seeds", enabled=progress):
        image = read_seed_image(path)
        instances = segmenter(image)
        if instances.count > np.iinfo(np.uint16).max:
            raise ValueError(f"{path}: {instances.count} seeds do not fit a uint16 instance map")
        stem = output_path(out_dir, name, subfolders=True)  # names come from the inputs' folders
        stem.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_png(stem.with_name(f"{stem.name}.png"), instances.labels.astype(np.uint16)))
        atomic.write_json(stem.with_name(f"{stem.name}.json"), {"image": str(path), "count": instances.count, **(meta or {}), "seeds": instances.records()})
        write_png(stem.with_name(f"{stem.name}_overlay.png"), overlay(image, instances))
        counts[name] = instances.count
    atomic.write_json(out_dir / PREDICTIONS_INDEX, {**(meta or {}), "images": len(counts), "counts": counts})
    return written
