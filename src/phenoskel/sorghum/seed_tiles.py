"""Seed inference on a full image: 120x90 tiles with the IoU / confidence merge, or whole image.

Sec. 3.3.1: "Inference is performed on 120x90 tiles, then merged. Conflicting masks are merged
if the IoU is high enough, or the higher confidence mask is chosen." With ``mode="tiles"``
each tile is decoded into seed masks on its own and the masks of all tiles are merged in the
image frame by :func:`merge_tile_instances`:

- masks are visited in decreasing confidence; a mask cut by an inner tile edge (one that is not
  the image's edge) has its confidence multiplied by ``edge_penalty``, so the whole seed seen by
  a neighbouring tile wins over its cut part (tiles overlap by more than a seed is wide, so
  every seed lies whole in some tile);
- a mask whose IoU with an already kept mask is at least ``merge_iou`` is merged into it
  (union of pixels, the kept confidence);
- otherwise, if it covers more than ``conflict_overlap`` of the smaller of the two masks, the
  two conflict and the kept (higher-confidence) mask is chosen: the new one is dropped;
- a smaller overlap is a disagreement about the boundary between two touching seeds: the new
  mask is kept without the pixels already taken.

With ``mode="whole"`` the network sees the whole image at once and its maps are decoded once;
the UNet is fully convolutional, so this needs no merge, and on a CPU it is faster (one pass
instead of 288 overlapping tiles of a 1440x1080 image). ``docs/sorghum_seeds.md`` has both timings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from phenoskel.sorghum.seed_decode import DecodeConfig, SeedInstances, decode_seeds, empty_instances
from phenoskel.sorghum.seed_model import seed_maps
from phenoskel.sorghum.seed_roi import LitRegionConfig, lit_box, lit_mask

MODES = ("tiles", "whole")


@dataclass(frozen=True)
class TileConfig:
    """Tiling and merge settings (Sec. 3.3.1; thresholds ours)."""

    tile_width: int = 120  # Sec. 3.3.1: 120x90 tiles of the 1440x1080 images
    tile_height: int = 90  # Sec. 3.3.1
    overlap: int = 30  # px; wider than the largest seed (25 px) so each seed is whole in a tile (ours)
    merge_iou: float = 0.5  # "merged if the IoU is high enough" (Sec. 3.3.1)
    conflict_overlap: float = 0.2  # share of the smaller mask above which two masks conflict (ours)
    edge_penalty: float = 0.5  # confidence factor of a mask cut by an inner tile edge (ours)
    batch_size: int = 32  # tiles per forward pass

    def __post_init__(self) -> None:
        if self.tile_width < 8 or self.tile_height < 8:
            raise ValueError(f"TileConfig: tiles must be at least 8x8 px, got {self.tile_width}x{self.tile_height}")
        if not 0 <= self.overlap < min(self.tile_width, self.tile_height):
            raise ValueError(f"TileConfig: overlap must satisfy 0 <= overlap < tile side, got {self.overlap}")
        if not 0 < self.merge_iou <= 1 or not 0 < self.conflict_overlap <= 1 or not 0 < self.edge_penalty <= 1:
            raise ValueError(f"TileConfig: merge_iou, conflict_overlap and edge_penalty must lie in (0, 1], got {self}")


def tile_origins(length: int, tile: int, overlap: int) -> list[int]:
    """Tile starts along one axis: step ``tile - overlap``, the last tile flush with the end.

    Examples
    --------
    >>> tile_origins(300, 120, 30)
    [0, 90, 180]
    >>> tile_origins(50, 120, 30)
    [0]
    """
    if tile >= length:
        return [0]
    starts = list(range(0, length - tile + 1, tile - overlap))
    if starts[-1] != length - tile:
        starts.append(length - tile)
    return starts


def merge_tile_instances(
    shape: tuple[int, int],
    tiles: list[tuple[int, int, SeedInstances]],
    *,
    config: TileConfig = TileConfig(),
    min_area: int = 1,
) -> SeedInstances:
    """Merge the seed masks decoded in overlapping tiles into one image's instances.

    Parameters
    ----------
    shape : (H, W)
        Image size.
    tiles : list of (row0, col0, SeedInstances)
        Each tile's origin in the image and its decoded seeds.
    config : TileConfig
        ``merge_iou``, ``conflict_overlap`` and ``edge_penalty`` (see the module docstring).
    min_area : int
        A mask left with fewer pixels after giving up its overlaps is dropped.

    Returns
    -------
    SeedInstances
        Seeds numbered in the order they were kept (decreasing confidence).

    Examples
    --------
    >>> a = np.zeros((10, 10), np.int32); a[2:8, 6:10] = 1     # a seed cut by the tile edge
    >>> b = np.zeros((10, 10), np.int32); b[2:8, 1:7] = 1      # the whole seed, next tile
    >>> merged = merge_tile_instances((10, 16), [(0, 0, SeedInstances(a, np.array([0.9]))),
    ...                                          (0, 6, SeedInstances(b, np.array([0.8])))])
    >>> merged.count, int((merged.labels > 0).sum())
    (1, 36)
    """
    h, w = shape
    candidates = []  # (ordering confidence, reported confidence, flat pixel indices)
    for y0, x0, inst in tiles:
        th, tw = inst.labels.shape
        if y0 < 0 or x0 < 0 or y0 + th > h or x0 + tw > w:
            raise ValueError(f"tile at ({y0}, {x0}) of size {th}x{tw} does not fit the {h}x{w} image")
        if inst.count == 0:
            continue
        inner = _inner_edges(y0, x0, th, tw, h, w)
        rows, cols = np.nonzero(inst.labels)
        ids = inst.labels[rows, cols]
        order = np.argsort(ids, kind="stable")
        rows, cols, ids = rows[order], cols[order], ids[order]
        bounds = np.searchsorted(ids, np.arange(1, inst.count + 2))
        for k in range(inst.count):
            r, c = rows[bounds[k] : bounds[k + 1]], cols[bounds[k] : bounds[k + 1]]
            if r.size == 0:
                continue
            cut = (inner[0] and r.min() == 0) or (inner[1] and r.max() == th - 1) or (inner[2] and c.min() == 0) or (inner[3] and c.max() == tw - 1)
            conf = float(inst.confidence[k]) * (config.edge_penalty if cut else 1.0)
            candidates.append((conf, (r + y0) * w + (c + x0)))
    if not candidates:
        return empty_instances(shape)
    candidates.sort(key=lambda item: -item[0])
    owner = np.zeros(h * w, np.int32)
    sizes: list[int] = [0]
    confidences: list[float] = []
    for conf, pixels in candidates:
        pixels = np.unique(pixels)
        taken = owner[pixels]
        if not taken.any():
            _keep(owner, pixels, sizes, confidences, conf)
            continue
        ids, overlap = np.unique(taken[taken > 0], return_counts=True)
        kept_sizes = np.array([sizes[i] for i in ids])
        iou = overlap / (pixels.size + kept_sizes - overlap)
        best = int(np.argmax(iou))
        if iou[best] >= config.merge_iou:
            target = int(ids[best])
            free = pixels[taken == 0]
            owner[free] = target
            sizes[target] += free.size
        elif (overlap / np.minimum(pixels.size, kept_sizes)).max() > config.conflict_overlap:
            continue  # conflicting masks: the kept one has the higher confidence
        else:
            free = pixels[taken == 0]
            if free.size >= min_area:
                _keep(owner, free, sizes, confidences, conf)
    return SeedInstances(owner.reshape(h, w), np.array(confidences))


def _keep(owner: np.ndarray, pixels: np.ndarray, sizes: list[int], confidences: list[float], conf: float) -> None:
    sizes.append(pixels.size)
    confidences.append(conf)
    owner[pixels] = len(confidences)


def _inner_edges(y0: int, x0: int, th: int, tw: int, h: int, w: int) -> tuple[bool, bool, bool, bool]:
    """Which tile edges (top, bottom, left, right) lie inside the image, i.e. cut seeds."""
    return y0 > 0, y0 + th < h, x0 > 0, x0 + tw < w


def predict_seeds(
    model: torch.nn.Module,
    image: np.ndarray,
    *,
    mode: str = "tiles",
    tiles: TileConfig = TileConfig(),
    decode: DecodeConfig = DecodeConfig(),
    lit: LitRegionConfig | None = LitRegionConfig(),
    mirrors: int = 1,
) -> SeedInstances:
    """Seed instances of one RGB image with the seed network.

    Parameters
    ----------
    model : torch.nn.Module
        A seed network (:func:`phenoskel.sorghum.seed_model.load_seed_checkpoint`).
    image : (H, W, 3) uint8 array
    mode : {"tiles", "whole"}
        ``"tiles"``: decode 120x90 tiles and merge their masks (Sec. 3.3.1); ``"whole"``: one
        pass over the whole image.
    tiles : TileConfig
    decode : DecodeConfig
    lit : LitRegionConfig or None
        Only the lit part of the image is segmented (:mod:`phenoskel.sorghum.seed_roi`): the
        whole-image pass runs on the lit region's bounding box, the tiled pass skips tiles
        without a lit pixel. None segments every pixel.
    mirrors : {1, 2, 4}
        Average the network's maps over this many mirror images
        (:func:`phenoskel.sorghum.seed_model.seed_maps`).

    Returns
    -------
    SeedInstances

    Examples
    --------
    >>> from phenoskel.segmentation.models import build_model
    >>> model = build_model("seed_unet", 4, width=2, depth=2).eval()
    >>> predict_seeds(model, np.zeros((100, 150, 3), np.uint8)).labels.shape
    (100, 150)
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 RGB array, got {image.shape} {image.dtype}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    model.eval()
    h, w = image.shape[:2]
    if mode == "whole" or (tiles.tile_height >= h and tiles.tile_width >= w):
        box = (slice(0, h), slice(0, w)) if lit is None else lit_box(image, config=lit)
        if box is None:
            return empty_instances((h, w))
        probabilities, distance = seed_maps(model, image[box][None], mirrors=mirrors)
        found = decode_seeds(probabilities[0], distance[0], config=decode)
        if found.labels.shape == (h, w):
            return found
        labels = np.zeros((h, w), np.int32)
        labels[box] = found.labels
        return SeedInstances(labels, found.confidence)
    th, tw = min(tiles.tile_height, h), min(tiles.tile_width, w)
    origins = [(y, x) for y in tile_origins(h, th, tiles.overlap) for x in tile_origins(w, tw, tiles.overlap)]
    if lit is not None:
        mask = lit_mask(image, config=lit)
        origins = [(y, x) for y, x in origins if mask[y : y + th, x : x + tw].any()]
    decoded = []
    for start in range(0, len(origins), tiles.batch_size):
        batch = origins[start : start + tiles.batch_size]
        probabilities, distance = seed_maps(model, np.stack([image[y : y + th, x : x + tw] for y, x in batch]), mirrors=mirrors)
        for (y, x), p, d in zip(batch, probabilities, distance):
            decoded.append((y, x, decode_seeds(p, d, config=decode)))
    return merge_tile_instances((h, w), decoded, config=tiles, min_area=decode.min_area)
