"""Classical seed segmentation for the lab's black background: threshold, distance, watershed.

The baseline the seed network must beat (Sec. 3.3.1 uses a network; this is ours). The panicle
is photographed with a flash against black cloth, so seeds are the bright pixels:

1. brightness = max(R, G, B) (the HSV value), smoothed by a Gaussian of ``sigma`` px;
2. foreground = brightness above Otsu's threshold (never below ``min_threshold``, so noise on
   an empty black image is not split into two classes), opened by a disk of ``opening_radius``;
3. landscape = brightness + ``distance_weight`` x the Euclidean distance transform of the
   foreground: the flash lights each seed as a dome, brightest near its middle and darker
   where it meets its neighbour, and the distance adds the shape cue of a neck between two
   touching seeds; its ``h``-maxima are the markers (a plain distance transform alone has a
   ridge along an elongated seed, and packed seeds of one colour leave it few necks);
4. watershed of the negated landscape from the markers inside the foreground.

Each seed's confidence is its solidity (area / convex-hull area): a single convex seed scores
near 1, an under-split pair of touching seeds (a figure of eight) or a ragged fragment lower.
It knows nothing of the rachis, branches or glumes, which are bright too: that is where the
network has to earn its place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from phenoskel.sorghum.seed_decode import SeedInstances, empty_instances
from phenoskel.sorghum.seed_roi import LitRegionConfig, brightest_channel, lit_box


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the classical baseline (all ours; pixels at 1440x1080). ``distance_weight`` and
    ``h`` are tuned on six views of generated panicles (docs/sorghum_seeds.md), the rest on drawn
    ellipses."""

    sigma: float = 1.0  # Gaussian smoothing of the brightness, px
    threshold: float | None = None  # brightness threshold (0-255); None = Otsu's
    min_threshold: float = 40.0  # lower bound of the threshold on the black background
    opening_radius: int = 1  # px; removes speckle and one-pixel bridges between seeds
    # grey levels of landscape per px of distance to the background: 0 on panicles, where the
    # foreground is one mass of seeds, glumes and branches and its distance has no necks
    distance_weight: float = 0.0
    h: float = 6.0  # grey levels; height of a landscape bump that makes a marker
    min_area: int = 15  # px; smaller masks are noise or slivers (a 10 px seed covers about 80 px)

    def __post_init__(self) -> None:
        if self.sigma < 0 or self.h <= 0 or self.distance_weight < 0 or self.min_area < 1 or self.opening_radius < 0:
            raise ValueError(f"BaselineConfig needs sigma >= 0, h > 0, min_area >= 1, opening_radius >= 0, got {self}")


def segment_seeds_classical(
    image: np.ndarray, *, config: BaselineConfig = BaselineConfig(), lit: LitRegionConfig | None = LitRegionConfig()
) -> SeedInstances:
    """Seed instances of an RGB image of seeds on a black background.

    Parameters
    ----------
    image : (H, W, 3) uint8 array
    config : BaselineConfig
    lit : LitRegionConfig or None
        Only the bounding box of the lit region is segmented (:mod:`phenoskel.sorghum.seed_roi`),
        so Otsu's threshold is that of the panicle and its surroundings; None: the whole image.

    Returns
    -------
    SeedInstances
        Confidence = solidity of each mask.

    Examples
    --------
    >>> from skimage.draw import ellipse
    >>> image = np.zeros((40, 60, 3), np.uint8)
    >>> for c in (18, 33):
    ...     image[ellipse(20, c, 6, 8)] = (200, 170, 120)
    >>> segment_seeds_classical(image).count
    2
    """
    from skimage.filters import threshold_otsu
    from skimage.morphology import disk, h_maxima
    from skimage.segmentation import watershed

    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an (H, W, 3) uint8 RGB array, got {image.shape} {image.dtype}")
    if lit is not None:
        box = lit_box(image, config=lit)
        if box is None:
            return empty_instances(image.shape[:2])
        found = segment_seeds_classical(image[box], config=config, lit=None)
        if found.labels.shape == image.shape[:2]:
            return found
        labels = np.zeros(image.shape[:2], np.int32)
        labels[box] = found.labels
        return SeedInstances(labels, found.confidence)
    # the brightest channel; np.maximum of the planes is ~20x faster than max(axis=2)
    value = brightest_channel(image).astype(np.float32)
    if config.sigma > 0:
        value = ndimage.gaussian_filter(value, config.sigma)
    if value.max() < config.min_threshold:
        return empty_instances(value.shape)
    threshold = config.threshold
    if threshold is None:
        threshold = threshold_otsu(value) if value.min() < value.max() else config.min_threshold
    foreground = value > max(float(threshold), config.min_threshold)
    if config.opening_radius > 0:
        foreground = ndimage.binary_opening(foreground, structure=disk(config.opening_radius))
    if not foreground.any():
        return empty_instances(value.shape)
    landscape = (value + config.distance_weight * ndimage.distance_transform_edt(foreground)) * foreground
    markers, _ = ndimage.label(h_maxima(landscape, config.h))
    labels = watershed(-landscape, markers, mask=foreground)
    rest, m = ndimage.label(foreground & (labels == 0))
    if m:
        labels = np.where(rest > 0, rest + labels.max(), labels)
    return _with_solidity(labels.astype(np.int32), min_area=config.min_area)


def _with_solidity(labels: np.ndarray, *, min_area: int) -> SeedInstances:
    from skimage.measure import regionprops
    from skimage.segmentation import relabel_sequential

    areas = np.bincount(labels.ravel())
    small = areas < min_area
    small[0] = False
    labels = relabel_sequential(np.where(small[labels], 0, labels))[0].astype(np.int32)
    n = int(labels.max())
    if n == 0:
        return empty_instances(labels.shape)
    solidity = np.ones(n)
    for region in regionprops(labels):
        solidity[region.label - 1] = region.solidity if region.area >= 3 else 1.0
    return SeedInstances(labels, np.clip(solidity, 0, 1))
