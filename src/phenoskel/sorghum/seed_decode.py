"""Seed instances from the network's maps: training targets and markers + watershed decoding.

The seed network (:class:`phenoskel.segmentation.models.SeedUNet`) predicts, per pixel, the
class probabilities of background / seed interior / seed boundary and a *normalised
seed-centre distance*: the distance to the seed's edge divided by that seed's largest distance,
so it is 1 on every seed's centre line and falls to 0 at its rim, whatever the seed's size.

Why markers + watershed on that distance (and not, say, connected components of the seed
class or centre-point voting): sorghum seeds are small (10-25 px across at 1440x1080),
convex, packed against each other and partly hidden behind their neighbours on the panicle.
Where two seeds touch, their masks meet along a contact line that a semantic mask alone does
not show (connected components would merge them); the boundary class marks that line, and the
normalised distance dips to 0 there and rises to 1 inside each seed, so thresholding it at
``marker_threshold`` leaves one compact core per seed, separated even when the seeds overlap
by a third of their width. Because the distance is normalised per seed, one threshold suits a
10 px seed and a 25 px seed alike (an unnormalised distance transform needs a size-dependent
``h``-maximum, and plateaus along an elongated seed's axis split it in two). The watershed on
the negated distance then grows each core back to the full foreground, so the masks tile the
seed region exactly without gaps. Partly hidden seeds keep a core as long as their visible part
is convex enough to have an interior.

Each instance gets a confidence in [0, 1]: the mean foreground probability over its pixels
times its peak centre distance (clipped to 1). A mask that the network is unsure of, or a
fragment with no clear centre (a cut seed, a husk edge), scores low; the registration step
(Sec. 3.3.2) keeps only high-confidence seeds. That raw score ranks seeds well but is not a
probability; training fits a Platt scaling on the validation images
(``DecodeConfig.calibration``) so that a confidence of 0.8 means about 80 % true positives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

CLASS_NAMES: tuple[str, ...] = ("background", "seed", "boundary")
BACKGROUND, SEED, BOUNDARY = 0, 1, 2


@dataclass(frozen=True)
class DecodeConfig:
    """How the network's maps become instances (Sec. 3.3.1; every threshold is ours)."""

    foreground_threshold: float = 0.5  # P(seed) + P(boundary) above which a pixel is a seed pixel
    marker_threshold: float = 0.5  # normalised centre distance of a seed's core (marker)
    min_area: int = 15  # px; smaller masks are noise or slivers (a 10 px seed covers about 80 px)
    absorb_area: int = 40  # px; a smaller mask touching another seed is a piece of it and joins it (ours)
    # Platt scaling (a, b) of the confidence: sigmoid(a * logit(c) + b), fitted on the
    # validation images by training (seed_train) and kept in the checkpoint; None = raw (ours)
    calibration: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.calibration is not None:
            if len(self.calibration) != 2 or not np.all(np.isfinite(self.calibration)):
                raise ValueError(f"DecodeConfig.calibration must be two finite numbers (a, b), got {self.calibration}")
            object.__setattr__(self, "calibration", (float(self.calibration[0]), float(self.calibration[1])))
        for name in ("foreground_threshold", "marker_threshold"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"DecodeConfig.{name} must lie in (0, 1), got {getattr(self, name)}")
        if self.min_area < 1 or self.absorb_area < 0:
            raise ValueError(f"DecodeConfig: min_area must be >= 1 and absorb_area >= 0, got {self.min_area}, {self.absorb_area}")


@dataclass(frozen=True)
class SeedInstances:
    """Seed masks of one image.

    Attributes
    ----------
    labels : (H, W) int32 array
        0 where there is no seed, ``1..n`` for the seeds.
    confidence : (n,) float64 array
        ``confidence[i - 1]`` is the confidence of seed ``i``, in [0, 1].
    """

    labels: np.ndarray
    confidence: np.ndarray

    def __post_init__(self) -> None:
        labels = np.asarray(self.labels)
        if labels.ndim != 2:
            raise ValueError(f"SeedInstances.labels must be an (H, W) array, got shape {labels.shape}")
        n = int(labels.max()) if labels.size else 0
        if len(self.confidence) != n:
            raise ValueError(f"SeedInstances: {n} labels but {len(self.confidence)} confidences")

    @property
    def count(self) -> int:
        return len(self.confidence)

    def records(self) -> list[dict]:
        """One dict per seed: ``id``, ``confidence``, ``area`` (px), ``centroid`` (row, col),
        ``bbox`` (row0, col0, row1, col1; end exclusive)."""
        if self.count == 0:
            return []
        slices = ndimage.find_objects(self.labels, max_label=self.count)
        areas = np.bincount(self.labels.ravel(), minlength=self.count + 1)[1:]
        centroids = ndimage.center_of_mass(np.ones(self.labels.shape), self.labels, range(1, self.count + 1))
        out = []
        for i, (box, area, centre) in enumerate(zip(slices, areas, centroids), start=1):
            if box is None:
                continue
            out.append({
                "id": i,
                "confidence": round(float(self.confidence[i - 1]), 4),
                "area": int(area),
                "centroid": [round(float(centre[0]), 2), round(float(centre[1]), 2)],
                "bbox": [box[0].start, box[1].start, box[0].stop, box[1].stop],
            })  # fmt: skip
        return out


def empty_instances(shape: tuple[int, int]) -> SeedInstances:
    """No seeds in an image of ``shape``."""
    return SeedInstances(np.zeros(shape, np.int32), np.zeros(0))


def seed_targets(instances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Training targets of an instance map: class map and normalised centre distance.

    Parameters
    ----------
    instances : (H, W) integer array
        0 = no seed, any other value = a seed id.

    Returns
    -------
    classes : (H, W) uint8
        0 background, 1 seed interior, 2 seed boundary (seed pixels with a 4-neighbour of
        another id or of the background).
    distance : (H, W) float32
        Each seed pixel's distance to its seed's edge (where it meets the background or another
        seed) divided by the seed's largest distance: 1 at the centre, small at the rim, 0 off
        seeds. Outside the image counts as inside the seed, so a seed cut by the image edge
        keeps its centre there.

    Examples
    --------
    >>> inst = np.zeros((5, 7), np.uint16); inst[1:4, 1:4] = 1; inst[1:4, 4:6] = 2
    >>> classes, distance = seed_targets(inst)
    >>> classes[2].tolist()
    [0, 2, 1, 2, 2, 2, 0]
    >>> float(distance[2, 2])
    1.0
    """
    instances = np.asarray(instances)
    if instances.ndim != 2:
        raise ValueError(f"instances must be an (H, W) array, got shape {instances.shape}")
    seeds = instances > 0
    edge = np.zeros(instances.shape, bool)  # seed pixels with a 4-neighbour of another value
    for axis in (0, 1):
        differs = np.diff(instances, axis=axis) != 0
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        edge[tuple(lo)] |= differs
        edge[tuple(hi)] |= differs
    edge &= seeds
    classes = np.where(seeds, np.where(edge, BOUNDARY, SEED), BACKGROUND).astype(np.uint8)
    # distance to the nearest pixel that is not inside this seed: background pixels and the
    # boundary pixels of neighbouring seeds are zeros of ``inside``; a seed's own edge pixels
    # are one step from them
    inside = seeds & ~_touching_other(instances)
    distance = ndimage.distance_transform_edt(inside).astype(np.float32)
    n = int(instances.max()) if instances.size else 0
    if n:
        labels = instances.astype(np.int64)
        peak = np.zeros(n + 1, np.float32)
        np.maximum.at(peak, labels.ravel(), distance.ravel())
        distance = np.divide(distance, peak[labels], out=np.zeros_like(distance), where=peak[labels] > 0)
    return classes, distance


def _touching_other(instances: np.ndarray) -> np.ndarray:
    """Seed pixels with a 4-neighbour that belongs to a *different seed*."""
    out = np.zeros(instances.shape, bool)
    for axis in (0, 1):
        a = instances.take(range(instances.shape[axis] - 1), axis=axis)
        b = instances.take(range(1, instances.shape[axis]), axis=axis)
        contact = (a != b) & (a > 0) & (b > 0)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        out[tuple(lo)] |= contact
        out[tuple(hi)] |= contact
    return out


def decode_seeds(
    probabilities: np.ndarray, distance: np.ndarray, *, config: DecodeConfig = DecodeConfig()
) -> SeedInstances:
    """Seed instances from class probabilities and the normalised centre distance.

    Markers are the connected cores where the distance exceeds ``config.marker_threshold``;
    the watershed on the negated distance grows them over the foreground (P(seed) +
    P(boundary) > ``config.foreground_threshold``). Foreground components without a core become
    one instance each (with a low confidence). A mask under ``config.absorb_area`` pixels that
    touches another is a piece of it (a second core on a bent seed, a rim left between two
    cores) and joins the neighbour it shares most border with; masks still under
    ``config.min_area`` pixels are dropped and the rest numbered ``1..n``.

    Parameters
    ----------
    probabilities : (3, H, W) float array
        Probabilities of background, seed interior, seed boundary.
    distance : (H, W) float array
        Normalised seed-centre distance in [0, 1].
    config : DecodeConfig

    Returns
    -------
    SeedInstances

    Examples
    --------
    >>> inst = np.zeros((9, 14), np.int32); inst[2:7, 1:7] = 1; inst[2:7, 7:13] = 2
    >>> classes, distance = seed_targets(inst)
    >>> probabilities = np.stack([classes == c for c in range(3)]).astype(float)
    >>> decode_seeds(probabilities, distance, config=DecodeConfig(min_area=1)).count
    2
    """
    probabilities = np.asarray(probabilities, dtype=np.float32)
    distance = np.asarray(distance, dtype=np.float32)
    if probabilities.ndim != 3 or probabilities.shape[0] != 3:
        raise ValueError(f"probabilities must be a (3, H, W) array, got shape {probabilities.shape}")
    if distance.shape != probabilities.shape[1:]:
        raise ValueError(f"distance shape {distance.shape} does not match probabilities {probabilities.shape[1:]}")
    foreground_probability = probabilities[SEED] + probabilities[BOUNDARY]
    foreground = foreground_probability > config.foreground_threshold
    if not foreground.any():
        return empty_instances(distance.shape)
    labels = _markers_watershed(foreground, distance, config.marker_threshold)
    if config.absorb_area > 0:
        labels = _absorb_small(labels, config.absorb_area)
    seeds = _finish(labels, foreground_probability, distance, min_area=config.min_area)
    if config.calibration is None or seeds.count == 0:
        return seeds
    return SeedInstances(seeds.labels, calibrate(seeds.confidence, config.calibration))


def calibrate(confidence: np.ndarray, calibration: tuple[float, float]) -> np.ndarray:
    """Platt scaling: ``sigmoid(a * logit(c) + b)`` of confidences in [0, 1].

    Examples
    --------
    >>> calibrate(np.array([0.5, 0.9]), (1.0, 0.0)).round(3).tolist()
    [0.5, 0.9]
    """
    a, b = calibration
    c = np.clip(np.asarray(confidence, float), 1e-6, 1 - 1e-6)
    return 1.0 / (1.0 + np.exp(-(a * np.log(c / (1 - c)) + b)))


def _markers_watershed(foreground: np.ndarray, distance: np.ndarray, marker_threshold: float) -> np.ndarray:
    from skimage.segmentation import watershed

    markers, n = ndimage.label(foreground & (distance > marker_threshold))
    labels = watershed(-distance, markers, mask=foreground) if n else np.zeros(foreground.shape, np.int32)
    # foreground components that hold no core (a thin fragment, a seed the distance head
    # missed) are seeds too; their low peak distance gives them a low confidence
    rest, m = ndimage.label(foreground & (labels == 0))
    if m:
        labels = np.where(rest > 0, rest + labels.max(), labels)
    return labels.astype(np.int32)


def _absorb_small(labels: np.ndarray, absorb_area: int) -> np.ndarray:
    """Join each mask under ``absorb_area`` px to the touching mask it shares most border with."""
    labels = labels.copy()
    n = int(labels.max())
    areas = np.bincount(labels.ravel(), minlength=n + 1)
    small = [i for i in np.argsort(areas[1:], kind="stable") + 1 if 0 < areas[i] < absorb_area]
    if not small:
        return labels
    boxes = [list(box) if box is not None else None for box in ndimage.find_objects(labels, max_label=n)]
    h, w = labels.shape
    for i in small:
        if not 0 < areas[i] < absorb_area:
            continue
        (r, c) = boxes[i - 1]
        box = (slice(max(r.start - 1, 0), min(r.stop + 1, h)), slice(max(c.start - 1, 0), min(c.stop + 1, w)))
        sub = labels[box]
        mask = sub == i
        ring = ndimage.binary_dilation(mask) & ~mask
        neighbours = sub[ring]
        neighbours = neighbours[neighbours > 0]
        if neighbours.size == 0:
            continue
        j = int(np.bincount(neighbours).argmax())
        sub[mask] = j
        areas[j] += areas[i]
        areas[i] = 0
        rj, cj = boxes[j - 1]
        boxes[j - 1] = [slice(min(rj.start, r.start), max(rj.stop, r.stop)), slice(min(cj.start, c.start), max(cj.stop, c.stop))]
    return labels


def _finish(labels: np.ndarray, foreground_probability: np.ndarray, distance: np.ndarray, *, min_area: int) -> SeedInstances:
    """Drop small masks, renumber 1..n, attach confidences."""
    from skimage.segmentation import relabel_sequential

    n = int(labels.max())
    areas = np.bincount(labels.ravel(), minlength=n + 1)
    small = areas < min_area
    small[0] = False
    if small.any():
        labels = np.where(small[labels], 0, labels)
    labels = relabel_sequential(labels)[0].astype(np.int32)
    n = int(labels.max())
    if n == 0:
        return empty_instances(labels.shape)
    flat = labels.ravel()
    areas = np.bincount(flat, minlength=n + 1)[1:].astype(float)
    mean_probability = np.bincount(flat, weights=foreground_probability.ravel(), minlength=n + 1)[1:] / areas
    peak = np.zeros(n + 1)
    np.maximum.at(peak, flat, distance.ravel().astype(float))
    confidence = np.clip(mean_probability, 0, 1) * np.clip(peak[1:], 0, 1)
    return SeedInstances(labels, confidence)
