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
    checkpoint: str | Path | None = None,
    mode: str = "whole",
    tiles: TileConfig = TileConfig(),
    decode: DecodeConfig | None = None,
    baseline: BaselineConfig = BaselineConfig(),
    lit: LitRegionConfig | None = LitRegionConfig(),
    device: str = "cpu",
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
    checkpoint : path, optional
        A seed checkpoint (``.pt`` with its ``.json``) to load instead of the shipped one.
    mode : {"whole", "tiles"}
        Whole lit region in one pass (the default: as accurate and faster on a CPU, see
        docs/sorghum_seeds.md) or the 120x90 tiles and merge of Sec. 3.3.1.
    decode : DecodeConfig, optional
        Default: the loaded checkpoint's decoding and confidence calibration (``DecodeConfig()``
        with a ``model`` passed in).
    tiles, baseline, lit
        :class:`TileConfig`, :class:`BaselineConfig`, :class:`LitRegionConfig` (None: every pixel).
    device : str
        Where a loaded checkpoint runs.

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
    if model is None:
        from phenoskel.sorghum.seed_model import checkpoint_decode_config, load_seed_checkpoint, resolve_checkpoint

        model, meta = load_seed_checkpoint(resolve_checkpoint(checkpoint), device=device)
        if decode is None:
            decode = checkpoint_decode_config(meta)
    elif checkpoint is not None:
        raise ValueError("pass either a model or a checkpoint, not both")
    decode = DecodeConfig() if decode is None else decode
    return lambda image: predict_seeds(model, image, mode=mode, tiles=tiles, decode=decode, lit=lit)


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
