"""The lit part of a panicle image: where seed segmentation has anything to look at.

The panicles are photographed with a flash against black cloth (Sec. 3.2), so at 1440x1080 the
head and its stalk fill a column of about a sixth of the image and the rest is dark noise.
Running the network and the decoding only where the image is lit is the largest saving of
seed inference on a CPU (docs/sorghum_seeds.md has the timings). The lit area is found on
``block`` x ``block`` means of the brightness max(R, G, B): the sensor noise of the black cloth
averages to about 13 grey levels there, a block holding part of a seed to far more, and the
``margin`` keeps the dim rim of a seed and the network's context. An image lit everywhere (a
field background) gives back the whole image, so nothing is lost, only nothing is saved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class LitRegionConfig:
    """How the lit region is found (all ours, for the flash-on-black images of Sec. 3.2)."""

    threshold: float = 24.0  # grey levels; a block mean above it is lit (black cloth: about 13)
    block: int = 8  # px; side of the blocks whose mean brightness is thresholded
    margin: int = 32  # px added around the lit blocks: seed rims and the network's context

    def __post_init__(self) -> None:
        if self.threshold < 0 or self.block < 1 or self.margin < 0:
            raise ValueError(f"LitRegionConfig needs threshold >= 0, block >= 1, margin >= 0, got {self}")


def brightest_channel(image: np.ndarray) -> np.ndarray:
    """(H, W) the brightest of an (H, W, 3) image's channels at each pixel, in its dtype
    (``np.maximum`` of the planes: about 20x faster than ``max(axis=2)``).

    >>> brightest_channel(np.array([[[1, 5, 2]]], np.uint8)).tolist()
    [[5]]
    """
    return np.maximum(np.maximum(image[..., 0], image[..., 1]), image[..., 2])


def lit_mask(image: np.ndarray, *, config: LitRegionConfig = LitRegionConfig()) -> np.ndarray:
    """(H, W) bool: pixels within ``config.margin`` of a lit block.

    Examples
    --------
    >>> image = np.zeros((64, 96, 3), np.uint8); image[20:30, 40:50] = 200
    >>> mask = lit_mask(image, config=LitRegionConfig(margin=8))
    >>> bool(mask[25, 45]), bool(mask[25, 5])
    (True, False)
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be an (H, W, 3) RGB array, got shape {image.shape}")
    h, w = image.shape[:2]
    b = config.block
    value = brightest_channel(image).astype(np.float32)
    hb, wb = -(-h // b), -(-w // b)
    padded = np.zeros((hb * b, wb * b), np.float32)
    padded[:h, :w] = value
    blocks = padded.reshape(hb, b, wb, b).mean(axis=(1, 3)) > config.threshold
    grow = -(-config.margin // b)
    if grow and blocks.any():
        blocks = ndimage.binary_dilation(blocks, iterations=grow)
    return np.repeat(np.repeat(blocks, b, axis=0), b, axis=1)[:h, :w]


def lit_box(image: np.ndarray, *, config: LitRegionConfig = LitRegionConfig()) -> tuple[slice, slice] | None:
    """Bounding box (rows, cols) of :func:`lit_mask`, or None when nothing is lit.

    Examples
    --------
    >>> image = np.zeros((64, 96, 3), np.uint8); image[20:30, 40:50] = 200
    >>> lit_box(image, config=LitRegionConfig(margin=8))
    (slice(8, 40, None), slice(32, 64, None))
    """
    mask = lit_mask(image, config=config)
    if not mask.any():
        return None
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)
