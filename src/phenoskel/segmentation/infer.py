"""Inference on full-resolution images by overlapping tiles (Sec. 4.3).

Tiles of ``tile`` pixels overlap by ``overlap`` pixels; each tile's softmax is weighted by a
ramp that falls towards the tile's edges, so the blend across a seam is a linear cross-fade and
pixels covered by one tile get exactly that tile's prediction. Tile origins lie on a grid of
step ``tile - overlap`` (the image is mirror-padded at the bottom/right to fit the grid); when
the step is a multiple of the network's stride, a tile sees the same pooling grid as the whole
image, so tiled and whole-image inference agree away from seams and image borders.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from phenoskel import atomic
from phenoskel.datasets.io import write_png
from phenoskel.segmentation.data import IMAGE_SUFFIXES, LabelledImage, read_image, read_pair

# Display colours of the six classes (background, cane, cordon, post, leaf, sign), RGB.
PALETTE = np.array([[0, 0, 0], [255, 200, 0], [170, 60, 20], [120, 120, 255], [40, 200, 40], [255, 255, 255]], np.uint8)


@dataclass(frozen=True)
class Prediction:
    """Class probabilities (C, H, W) float32 and the arg-max label map (H, W) uint8."""

    probabilities: np.ndarray
    labels: np.ndarray


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) or (H, W, 3) uint8 RGB -> (B, 3, H, W) float tensor scaled to about [-2, 2]."""
    images = np.asarray(images)
    if images.ndim == 3:
        images = images[None]
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be (H, W, 3) or (B, H, W, 3) RGB arrays, got shape {images.shape}")
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float()
    return (x / 255.0 - 0.5) / 0.25


def predict_image(
    model: torch.nn.Module,
    image: np.ndarray,
    *,
    tile: int | None = 640,
    overlap: int = 64,
    batch_size: int = 4,
) -> Prediction:
    """Segment one RGB image of any size by overlapping tiles.

    Parameters
    ----------
    model : torch.nn.Module
        A network from :func:`phenoskel.segmentation.models.build_model`; run in eval mode on
        the device of its parameters.
    image : (H, W, 3) uint8 array
        RGB image at full resolution.
    tile : int or None
        Tile side in pixels; ``None`` (or a tile larger than the image) runs the whole image at
        once.
    overlap : int
        Overlap of neighbouring tiles in pixels, ``0 <= overlap < tile``.
    batch_size : int
        Tiles per forward pass.

    Returns
    -------
    Prediction

    Examples
    --------
    >>> from phenoskel.segmentation.models import build_model
    >>> model = build_model("unet", width=2, depth=2)
    >>> p = predict_image(model, np.zeros((70, 90, 3), np.uint8), tile=48, overlap=16)
    >>> p.probabilities.shape, p.labels.shape
    ((6, 70, 90), (70, 90))
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 RGB array, got {image.shape} {image.dtype}")
    if tile is not None and not 0 <= overlap < tile:
        raise ValueError(f"overlap must satisfy 0 <= overlap < tile, got overlap={overlap}, tile={tile}")
    h, w = image.shape[:2]
    model.eval()
    if tile is None or (tile >= h and tile >= w):
        probabilities = _forward(model, image[None])[0]
    else:
        probabilities = _predict_tiled(model, image, tile=tile, overlap=overlap, batch_size=batch_size)
    return Prediction(probabilities, probabilities.argmax(axis=0).astype(np.uint8))


def _predict_tiled(model: torch.nn.Module, image: np.ndarray, *, tile: int, overlap: int, batch_size: int) -> np.ndarray:
    h, w = image.shape[:2]
    tile_h, tile_w = min(tile, h), min(tile, w)
    rows, padded_h = _grid(h, tile_h, overlap)
    cols, padded_w = _grid(w, tile_w, overlap)
    padded = cv2.copyMakeBorder(image, 0, padded_h - h, 0, padded_w - w, cv2.BORDER_REFLECT_101)
    weight = np.outer(_ramp(tile_h, overlap), _ramp(tile_w, overlap)).astype(np.float32)
    total, weights = None, np.zeros((padded_h, padded_w), np.float32)
    origins = [(y, x) for y in rows for x in cols]
    for start in range(0, len(origins), batch_size):
        batch = origins[start : start + batch_size]
        tiles = np.stack([padded[y : y + tile_h, x : x + tile_w] for y, x in batch])
        probabilities = _forward(model, tiles)
        if total is None:
            total = np.zeros((probabilities.shape[1], padded_h, padded_w), np.float32)
        for (y, x), p in zip(batch, probabilities):
            total[:, y : y + tile_h, x : x + tile_w] += p * weight
            weights[y : y + tile_h, x : x + tile_w] += weight
    return (total / weights)[:, :h, :w]


def _grid(length: int, tile: int, overlap: int) -> tuple[list[int], int]:
    """Tile origins along one axis and the padded length they cover."""
    if tile >= length:
        return [0], length
    step = tile - overlap
    count = -(-(length - overlap) // step)
    return [i * step for i in range(count)], (count - 1) * step + tile


def _ramp(tile: int, overlap: int) -> np.ndarray:
    """1-D blending weight: 1 inside, falling linearly over ``overlap`` px to each edge, > 0."""
    distance = np.minimum(np.arange(tile), np.arange(tile)[::-1]) + 0.5
    return np.minimum(1.0, distance / max(overlap, 1))


@torch.no_grad()
def _forward(model: torch.nn.Module, images: np.ndarray) -> np.ndarray:
    device = next(model.parameters()).device
    logits = model(to_tensor(images).to(device))
    return torch.softmax(logits, dim=1).cpu().numpy()


def colorize(labels: np.ndarray) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) RGB image in the class colours of :data:`PALETTE`."""
    return PALETTE[np.minimum(labels, len(PALETTE) - 1)]


def predict_labelled(
    model: torch.nn.Module, samples: list[LabelledImage], *, tile: int | None = 640, overlap: int = 64
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Predict every labelled image; returns (true label maps, predicted label maps)."""
    truths, predictions = [], []
    for sample in samples:
        image, label = read_pair(sample)
        truths.append(label)
        predictions.append(predict_image(model, image, tile=tile, overlap=overlap).labels)
    return truths, predictions


def find_images(folder: str | Path) -> list[tuple[str, Path]]:
    """(name, path) of the images to segment in ``folder``.

    A scan (``scan.json``) or a dataset of scans gives each frame's ``left.png``, named
    ``<frame>`` or ``<scan>/<frame>``; a folder with an ``images/`` subfolder gives those;
    otherwise the images in ``folder`` itself, named by their stem.
    """
    from phenoskel.segmentation.data import scan_folders, scan_frames

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"input folder {folder} does not exist")
    scans = scan_folders(folder)
    if scans:
        prefix = (lambda scan: "") if scans == [folder] else (lambda scan: f"{scan.name}/")
        return [(prefix(scan) + frame, path / "left.png") for scan in scans for frame, path in scan_frames(scan)]
    source = folder / "images" if (folder / "images").is_dir() else folder
    images = sorted(p for p in source.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise ValueError(f"no images ({', '.join(IMAGE_SUFFIXES)}) found in {source}")
    return [(p.stem, p) for p in images]


def predict_folder(
    model: torch.nn.Module,
    images: list[tuple[str, Path]],
    out_dir: str | Path,
    *,
    tile: int | None = 640,
    overlap: int = 64,
    save_probabilities: bool = False,
    progress: bool = True,
) -> list[Path]:
    """Segment each (name, path) of :func:`find_images` and write ``<out>/<name>.png`` (class
    ids), ``<name>_color.png`` and, if asked, ``<name>_prob.npy`` (float16 (C, H, W)).
    Returns the label-map paths.

    Names pass through :func:`phenoskel.outputs.safe_output_name` (``/`` makes subfolders;
    ``..``, absolute names and separators inside a part cannot leave ``out_dir``); two names
    that give the same file are refused before anything is written.
    """
    from phenoskel.outputs import output_path, safe_output_name
    from phenoskel.progress import track

    out_dir = Path(out_dir)
    safe = [safe_output_name(name, subfolders=True) for name, _ in images]
    if len(set(safe)) < len(safe):
        twice = sorted({n for n in safe if safe.count(n) > 1})
        raise ValueError(f"image names give the same output file twice: {twice}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, path in track(images, what="segmenting", enabled=progress):
        prediction = predict_image(model, read_image(path), tile=tile, overlap=overlap)
        written.append(write_png(output_path(out_dir, name, suffix=".png", subfolders=True), prediction.labels))
        write_png(output_path(out_dir, name, suffix="_color.png", subfolders=True), colorize(prediction.labels))
        if save_probabilities:
            with atomic.atomic_path(output_path(out_dir, name, suffix="_prob.npy", subfolders=True)) as tmp:
                np.save(tmp, prediction.probabilities.astype(np.float16))
    return written


def fuse_for_inference(model: torch.nn.Module) -> torch.nn.Module:
    """A copy of ``model`` in eval mode with every convolution + batch norm (+ ReLU) of a
    ``Sequential`` fused into one convolution (``torch.ao.quantization.fuse_modules``).

    The maps agree to within 1e-4; the forward pass of the seed UNet costs about 15 % less CPU
    (unfused, batch norm takes a fifth of it; docs/sorghum_seeds.md). For inference only: the
    copy has no batch-norm layers left to train, and its ``state_dict`` is not a checkpoint's.

    Examples
    --------
    >>> from phenoskel.segmentation.models import build_model
    >>> model = build_model("unet", 6, width=4, depth=2).eval()
    >>> x = torch.rand(1, 3, 32, 48)
    >>> bool(torch.allclose(fuse_for_inference(model)(x), model(x), atol=1e-4))
    True
    """
    import copy

    from torch.ao.quantization import fuse_modules

    groups = []
    for name, module in model.named_modules():
        if not isinstance(module, torch.nn.Sequential):
            continue
        for i in range(len(module) - 1):
            if isinstance(module[i], torch.nn.Conv2d) and isinstance(module[i + 1], torch.nn.BatchNorm2d):
                relu = i + 2 < len(module) and isinstance(module[i + 2], torch.nn.ReLU)
                prefix = f"{name}." if name else ""
                groups.append([f"{prefix}{j}" for j in range(i, i + 2 + relu)])
    fused = copy.deepcopy(model).eval()
    return fuse_modules(fused, groups, inplace=True) if groups else fused
