"""Training augmentations of Sec. 4.3.2: geometric (rotation, random resize, cutout) and
photometric (brightness, contrast, saturation, hue), each switchable and seeded.

The geometric functions take an RGB ``uint8`` image (H, W, 3) and its ``uint8`` label map
(H, W) and return new arrays; pixels without a label (outside a rotated image, inside a
cutout, padding) get ``IGNORE_INDEX`` so they count in neither the loss nor the metrics.
Photometric jitter changes the image only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from phenoskel.segmentation import IGNORE_INDEX


@dataclass(frozen=True)
class AugmentConfig:
    """Which augmentations run and how strong they are.

    The thesis keeps the geometric ones and drops photometric jitter, which hurt on the
    tight-domain flash images (Sec. 4.3.2, Fig. 4.7); the defaults follow that choice.
    """

    rotation: bool = True  # Sec. 4.3.2
    rotation_max_deg: float = 30.0
    resize: bool = True  # Sec. 4.3.2: "strongly beneficial"
    resize_range: tuple[float, float] = (0.5, 2.0)  # scale factors, the MMSeg default ratio range
    cutout: bool = True  # Sec. 4.3.2
    cutout_holes: int = 2
    cutout_size: float = 0.2  # side of one square hole as a fraction of the shorter image side
    photometric: bool = False  # Sec. 4.3.2: "slightly degraded performance"
    brightness: float = 0.2  # +- fraction of the value range
    contrast: float = 0.2  # contrast factor in [1 - c, 1 + c]
    saturation: float = 0.2  # saturation factor in [1 - s, 1 + s]
    hue: float = 0.05  # +- fraction of the hue circle

    @classmethod
    def none(cls) -> "AugmentConfig":
        """No augmentation at all (the 'none' bar of Fig. 4.7)."""
        return cls(rotation=False, resize=False, cutout=False, photometric=False)


def augment_crop(
    image: np.ndarray,
    label: np.ndarray,
    *,
    crop_size: int,
    center: tuple[int, int] | None = None,
    config: AugmentConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut one training crop and apply the enabled augmentations.

    Order: random (resized) crop, rotation, cutout, photometric. Random resize is done by
    cutting a window of ``crop_size / scale`` pixels and resizing it to ``crop_size``, which
    draws the same samples as resizing the whole image first, at a fraction of the cost.

    Parameters
    ----------
    image : (H, W, 3) uint8 array
        RGB image.
    label : (H, W) uint8 array
        Class ids.
    crop_size : int
        Side of the square output, pixels.
    center : (row, col), optional
        Pixel the crop must contain (used to over-sample rare classes); random when omitted.
    config : AugmentConfig
        Switches and strengths.
    rng : numpy.random.Generator
        Source of all randomness, so a seed reproduces the crop exactly.

    Returns
    -------
    image : (crop_size, crop_size, 3) uint8 array
    label : (crop_size, crop_size) uint8 array
        Pixels from outside the source image are ``IGNORE_INDEX``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> img, lab = np.zeros((40, 50, 3), np.uint8), np.ones((40, 50), np.uint8)
    >>> out, out_lab = augment_crop(img, lab, crop_size=32, config=AugmentConfig.none(), rng=rng)
    >>> out.shape, bool((out_lab == 1).all())
    ((32, 32, 3), True)
    """
    _check_pair(image, label)
    if crop_size < 1:
        raise ValueError(f"crop_size must be >= 1, got {crop_size}")
    scale = 1.0
    if config.resize:
        low, high = config.resize_range
        if not 0 < low <= high:
            raise ValueError(f"resize_range must satisfy 0 < low <= high, got {config.resize_range}")
        scale = float(np.exp(rng.uniform(np.log(low), np.log(high))))
    window = max(1, round(crop_size / scale))
    image, label = random_crop(image, label, size=window, center=center, rng=rng)
    if window != crop_size:
        interpolation = cv2.INTER_AREA if window > crop_size else cv2.INTER_LINEAR
        image = cv2.resize(image, (crop_size, crop_size), interpolation=interpolation)
        label = cv2.resize(label, (crop_size, crop_size), interpolation=cv2.INTER_NEAREST)
    if config.rotation:
        image, label = random_rotation(image, label, max_deg=config.rotation_max_deg, rng=rng)
    if config.cutout:
        image, label = cutout(image, label, holes=config.cutout_holes, size=config.cutout_size, rng=rng)
    if config.photometric:
        image = photometric(
            image,
            brightness=config.brightness,
            contrast=config.contrast,
            saturation=config.saturation,
            hue=config.hue,
            rng=rng,
        )
    return image, label


def random_crop(
    image: np.ndarray,
    label: np.ndarray,
    *,
    size: int,
    center: tuple[int, int] | None = None,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Square ``size`` crop at a random place (containing ``center`` when given).

    A crop larger than the image is padded: black image, ``IGNORE_INDEX`` labels.
    """
    h, w = label.shape
    top = _random_origin(h, size, None if center is None else center[0], rng)
    left = _random_origin(w, size, None if center is None else center[1], rng)
    out_image = np.zeros((size, size, 3), np.uint8)
    out_label = np.full((size, size), IGNORE_INDEX, np.uint8)
    y0, x0 = max(top, 0), max(left, 0)
    y1, x1 = min(top + size, h), min(left + size, w)
    out_image[y0 - top : y1 - top, x0 - left : x1 - left] = image[y0:y1, x0:x1]
    out_label[y0 - top : y1 - top, x0 - left : x1 - left] = label[y0:y1, x0:x1]
    return out_image, out_label


def _random_origin(length: int, size: int, center: int | None, rng: np.random.Generator) -> int:
    """First index of a window of ``size`` over ``length`` pixels; may be negative if size > length."""
    low, high = min(0, length - size), max(0, length - size)
    if center is not None:
        low, high = max(low, center - size + 1), min(high, center)
    return int(rng.integers(low, high + 1))


def random_rotation(
    image: np.ndarray, label: np.ndarray, *, max_deg: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Rotate about the centre by an angle in [-max_deg, max_deg] degrees, keeping the size."""
    angle = float(rng.uniform(-max_deg, max_deg))
    h, w = label.shape
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle, 1.0)
    image = cv2.warpAffine(image, matrix, (w, h), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))
    label = cv2.warpAffine(label, matrix, (w, h), flags=cv2.INTER_NEAREST, borderValue=IGNORE_INDEX)
    return image, label


def cutout(
    image: np.ndarray, label: np.ndarray, *, holes: int, size: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Black out ``holes`` random squares of side ``size * min(H, W)``; their labels are ignored."""
    image, label = image.copy(), label.copy()
    h, w = label.shape
    side = max(1, round(size * min(h, w)))
    for _ in range(holes):
        y, x = int(rng.integers(0, max(1, h - side + 1))), int(rng.integers(0, max(1, w - side + 1)))
        image[y : y + side, x : x + side] = 0
        label[y : y + side, x : x + side] = IGNORE_INDEX
    return image, label


def photometric(
    image: np.ndarray,
    *,
    brightness: float,
    contrast: float,
    saturation: float,
    hue: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Random brightness shift, contrast and saturation factors and a hue rotation."""
    out = image.astype(np.float32) / 255.0
    out = out + rng.uniform(-brightness, brightness)
    mean = out.mean()
    out = (out - mean) * rng.uniform(1 - contrast, 1 + contrast) + mean
    hsv = cv2.cvtColor(np.clip(out, 0, 1), cv2.COLOR_RGB2HSV)  # float H in [0, 360)
    hsv[..., 0] = (hsv[..., 0] + 360.0 * rng.uniform(-hue, hue)) % 360.0
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(1 - saturation, 1 + saturation), 0, 1)
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.clip(out * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _check_pair(image: np.ndarray, label: np.ndarray) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 array, got {image.shape} {image.dtype}")
    if label.shape != image.shape[:2]:
        raise ValueError(f"label shape {label.shape} does not match image shape {image.shape[:2]}")
