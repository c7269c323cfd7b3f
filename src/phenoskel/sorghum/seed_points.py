"""Seed masks projected onto the stereo points, filtered, with a seed centre each (Sec. 3.3.1).

"Seed masks are projected onto the point cloud. In order to choose high-quality seed points,
the segmented seeds go through a few filters. First, segmented seeds where more than 15% of the
segmented pixels have invalid disparity are removed. Then seeds where more than 15% of the
pixels are dropped by a radius outlier filter are also removed. The remaining points are used
as 3D seed points, and the median of each seed cloud is treated as the seed center."

The thesis computed disparity with RAFT-Stereo, a learned matcher that leaves few pixels
without a disparity; its weights cannot be had here, and SGBM leaves many seed pixels empty
(the smooth face of a seed, the occluded rim beside a nearer seed). With the thesis's 15 %
half of the seeds a view segments are dropped, and seeds that only a few views see vanish from
the count. The default is therefore 35 % (``max_invalid_share``; ``0.15`` is the thesis's): on
ten generated tuning panicles (SGBM block 5, the thesis's 15 % radius share) it gives 7 of 10
counts within 5 % of the visible seeds against 5 of 10 at 15 % (``docs/sorghum_counting.md``).
The seed's centre stays the median of the points it has, and the radius filter below still
removes a seed whose points fly off.

The radius outlier filter runs on the seed points of the whole view (a seed's own points and
its neighbours'), so a seed whose disparity jumped off the panicle surface, a flying patch at
a depth edge, loses its points there. The thesis gives no radius; ours is measured in pixel
footprints at the view's median depth ``z`` (``outlier_radius_px * z / f``), where a surface
facing the camera holds ``pi outlier_radius_px^2`` points (one per pixel), and a point stays
when it has at least ``outlier_min_share`` of that many neighbours. One setting thus suits
720 x 540 and 1440 x 1080 images, at the same cost per point (on a 1440 x 1080 view:
a 0.7 mm radius, 0.45 mm median centre error against the true depth of the same pixels,
against 0.54 mm without the filter).

The median lies on the face of the seed the view sees, about one semi-axis in front of the
seed's centre, so views from opposite sides would put the same seed's centres a seed diameter
apart, and the 3D count (:mod:`phenoskel.sorghum.counting`) would merge neighbours or split a
seed. Each centre is therefore moved ``centre_depth`` farther along its view ray (ours;
``centre_depth=0`` is the thesis's median). On three generated 1440 x 1080 panicles the median
distance of a centre to its true seed's centre falls from 1.74 mm to 0.6 mm (semi-axes about
2.1 x 1.7 x 1.3 mm).

The landmarks of registration (Sec. 3.3.2) are the kept seeds whose segmentation confidence is
at least ``min_confidence`` and that pass the landmarks' own filter shares. The counted seeds
and the landmarks want different things: a count needs every seed some view keeps, a
registration only the seeds whose points are right. With SGBM's 3 px window
(:class:`phenoskel.sorghum.pipeline.StereoConfig`) a seed's points are noisier and the thesis's
15 % radius-filter share drops a third of the seeds it keeps; so a seed is counted up to
``max_outlier_share`` = 25 % and used as a landmark only up to the thesis's 15 %
(``landmark_max_outlier_share``). On ten generated tuning panicles at block 3 the count is
within 5 % of the visible seeds on 9 of 10 with these shares and on 5 of 10 with 15 % for
both, at the same median pose error (0.53 mm); 25 % for both gives 0.55-0.60 mm on the three
panicles it was run on, against 0.52-0.55 mm (``docs/sorghum_counting.md``). A landmark share
looser than the counted seeds' is refused: landmarks are counted seeds.

Stereo runs on the region of the image that holds the panicle (:func:`panicle_region`): the
black cloth of the lab carries no disparity, and SGBM's cost grows with the image area.

SGBM reads a seed's face too deep. Its window holds one disparity, and the shading of a convex
seed varies most on the sloping sides, which are deeper than the face, so they win the match.
On the seed pixels away from a rim, in 20 views of ten generated validation panicles, the
median error is +0.32 mm (0.17 px at 0.3 m). Every view shares it, so the registered cameras
all sit that much too far back along their axes, which no registration between views can see.
Lucas-Kanade steps on the images themselves (:func:`phenoskel.stereo.refine_disparity`, each
pixel of the window warped by its own disparity) take it to +0.06 mm. On a seed's rim, though,
where their window reaches the neighbouring surfaces, they scatter the points, and the radius
filter then drops twice the seeds. The pipeline therefore keeps SGBM's disparity and moves each
view's by one :func:`seed_disparity_shift`: the median refinement of the inner pixels of its
seeds, those whose window lies on one seed (ours). The seed pixels away from a rim are then
+0.07 mm off, and the filters keep nearly the same seeds (``benchmarks/bench_sorghum_stereo.py
views``). A shift per seed instead tilted the pairwise registrations: rotation error 0.75 ->
0.90 mrad on four tuning panicles. The steps do not converge on a smooth seed face: with more
than two, more pixels stray over 1 px and fall back to SGBM's value, and the shift goes to 0,
SGBM as it was (``docs/sorghum_reconstruction.md``).

Examples
--------
>>> from phenoskel.geometry import PinholeCamera, StereoRig
>>> rig = StereoRig(PinholeCamera.from_fov(width=80, height=60, hfov_deg=40), baseline=0.05)
>>> labels = np.zeros((60, 80), int); labels[20:30, 20:30] = 1; labels[35:45, 40:50] = 2
>>> disparity = np.full((60, 80), 20.0); valid = np.ones((60, 80), bool)
>>> valid[35:40, 40:50] = False  # half of seed 2 has no disparity
>>> seeds = seed_points(labels, np.array([0.9, 0.95]), disparity, valid, rig)
>>> seeds.ids.tolist(), seeds.dropped
([1], {'invalid_disparity': 1, 'outliers': 0, 'too_few_points': 0})
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phenoskel.geometry import StereoRig
from phenoskel.pointcloud import radius_outlier_mask
from phenoskel.threads import threads_in_use


@dataclass(frozen=True)
class SeedPointConfig:
    """Seed filters and landmarks (lengths in metres)."""

    max_invalid_share: float = 0.35  # a seed with more pixels of invalid disparity is removed (Sec. 3.3.1: 0.15, with RAFT-Stereo; SGBM: ours)
    max_outlier_share: float = 0.25  # a seed losing more of its points to the radius filter is not counted (Sec. 3.3.1: 0.15; ours)
    outlier_radius_px: float = 3.0  # radius of the outlier filter, in pixel footprints (ours)
    outlier_min_share: float = 0.2  # neighbours needed, as a share of a facing surface's (ours)
    min_points: int = 8  # a seed with fewer points left has no reliable centre (ours)
    min_confidence: float = 0.5  # landmarks: seeds with at least this confidence (Sec. 3.3.2; ours)
    # Landmarks may pass stricter filters than the counted seeds; None: the counted seeds' shares (ours).
    landmark_max_invalid_share: float | None = None
    landmark_max_outlier_share: float | None = 0.15  # the thesis's radius-filter share, for registration (Sec. 3.3.1)
    centre_depth: float = 0.0016  # metres from the median of a seed's visible surface to its centre along the view ray (ours; 0 is the thesis's median)

    def __post_init__(self) -> None:
        for name in ("max_invalid_share", "max_outlier_share", "min_confidence", "landmark_max_invalid_share",
                     "landmark_max_outlier_share"):
            if getattr(self, name) is not None and not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"SeedPointConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if not self.centre_depth >= 0:
            raise ValueError(f"SeedPointConfig.centre_depth must be >= 0 (metres), got {self.centre_depth}")
        for landmark, counted in (("landmark_max_invalid_share", "max_invalid_share"),
                                  ("landmark_max_outlier_share", "max_outlier_share")):
            if getattr(self, landmark) is not None and getattr(self, landmark) > getattr(self, counted):
                raise ValueError(f"SeedPointConfig.{landmark} ({getattr(self, landmark)}) must not exceed {counted} "
                                 f"({getattr(self, counted)}): landmarks are counted seeds")
        if not self.outlier_radius_px > 0 or not 0 <= self.outlier_min_share <= 1 or self.min_points < 1:
            raise ValueError(f"SeedPointConfig needs outlier_radius_px > 0, outlier_min_share in [0, 1], min_points >= 1, got {self}")


@dataclass
class SeedPoints:
    """The kept seeds of one view, in its left camera frame.

    Attributes
    ----------
    points : (P, 3) array
        Seed points of the kept seeds, metres.
    point_seed : (P,) int array
        Instance id (in the view's seed mask) of each point.
    pixels : (P, 2) int array
        (row, col) of each point in the left image.
    ids : (S,) int array
        Instance ids of the kept seeds.
    confidence : (S,) array
    centres : (S, 3) array
        Median of each kept seed's points (the seed centre).
    landmark : (S,) bool array
        Kept seeds with at least ``min_confidence`` that pass the landmark shares
        (``landmark_max_invalid_share``, ``landmark_max_outlier_share``): the registration's landmarks.
    diameters : (S,) array
        Diameter of the circle of each kept seed's mask area, in metres at the depth of its
        median point (the seed's size as this view sees it; :mod:`phenoskel.sorghum.seed_size`).
    detected : int
        Seeds in the mask.
    dropped : dict of str -> int
        Seeds removed by each filter, in order: ``invalid_disparity``, ``outliers``, ``too_few_points``.
    """

    points: np.ndarray
    point_seed: np.ndarray
    pixels: np.ndarray
    ids: np.ndarray
    confidence: np.ndarray
    centres: np.ndarray
    landmark: np.ndarray
    diameters: np.ndarray
    detected: int
    dropped: dict

    @property
    def landmark_points(self) -> np.ndarray:
        """Points of the landmark seeds (the registration's input)."""
        return self.points[np.isin(self.point_seed, self.ids[self.landmark])]

    def summary(self) -> dict:
        return {"detected": self.detected, **{f"dropped_{k}": v for k, v in self.dropped.items()},
                "kept": int(len(self.ids)), "landmarks": int(self.landmark.sum()), "points": int(len(self.points))}


def seed_points(
    labels: np.ndarray,
    confidence: np.ndarray,
    disparity: np.ndarray,
    valid: np.ndarray,
    rig: StereoRig,
    *,
    config: SeedPointConfig | None = None,
) -> SeedPoints:
    """3D seed points and seed centres of one view (Sec. 3.3.1).

    Parameters
    ----------
    labels : (H, W) int array
        Seed instance ids of the left image, 0 = no seed.
    confidence : (n,) array
        ``confidence[i - 1]`` is the confidence of seed ``i``.
    disparity : (H, W) array
        Left disparity, pixels.
    valid : (H, W) bool array
        Pixels with a valid disparity.
    rig : StereoRig
    config : SeedPointConfig, optional

    Returns
    -------
    SeedPoints
    """
    config = config or SeedPointConfig()
    labels = np.asarray(labels)
    disparity = np.asarray(disparity, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(disparity) & (disparity > 0)
    confidence = np.asarray(confidence, dtype=float).ravel()
    if labels.ndim != 2 or disparity.shape != labels.shape or valid.shape != labels.shape:
        raise ValueError(f"seed_points: labels, disparity and valid must share one (H, W) shape, got "
                         f"{labels.shape}, {disparity.shape}, {valid.shape}")
    n = int(labels.max()) if labels.size else 0
    if len(confidence) < n:
        raise ValueError(f"seed_points: {n} seed ids but {len(confidence)} confidences")
    dropped = {"invalid_disparity": 0, "outliers": 0, "too_few_points": 0}
    if n == 0:
        return _empty(0, dropped)
    flat = labels.ravel()
    area = np.bincount(flat, minlength=n + 1)
    valid_area = np.bincount(flat[valid.ravel()], minlength=n + 1)
    present = area > 0
    present[0] = False
    detected = int(present.sum())
    passed = present & _within(area - valid_area, area, config.max_invalid_share)
    dropped["invalid_disparity"] = int((present & ~passed).sum())
    rows, cols = np.nonzero(valid & passed[labels])
    point_seed = labels[rows, cols].astype(np.int64)
    depth = rig.disparity_to_depth(disparity[rows, cols])
    points = rig.camera.backproject(np.stack([cols, rows], axis=1).astype(float), depth)
    if len(points):
        pixel = float(np.median(depth)) / rig.camera.fx  # metres per pixel on a facing surface
        needed = int(round(config.outlier_min_share * np.pi * config.outlier_radius_px**2))  # 0: no filter
        inlier = (radius_outlier_mask(points, radius=config.outlier_radius_px * pixel, min_neighbors=needed,
                                      workers=threads_in_use())
                  if needed > 0 else np.ones(len(points), bool))
        total = np.bincount(point_seed, minlength=n + 1)
        removed = total - np.bincount(point_seed[inlier], minlength=n + 1)
        survived = passed & _within(removed, total, config.max_outlier_share)
        strict = _landmark_filters(config, area - valid_area, area, removed, total)
        dropped["outliers"] = int((passed & ~survived).sum())
        keep_point = inlier & survived[point_seed]
        counts = np.bincount(point_seed[keep_point], minlength=n + 1)
        enough = survived & (counts >= config.min_points)
        dropped["too_few_points"] = int((survived & ~enough).sum())
        keep_point &= enough[point_seed]
    else:
        enough = strict = np.zeros(n + 1, bool)
        keep_point = np.zeros(0, bool)
    ids = np.flatnonzero(enough)
    points, point_seed = points[keep_point], point_seed[keep_point]
    pixels = np.stack([rows, cols], axis=1)[keep_point]
    order = np.argsort(point_seed, kind="stable")
    points, point_seed, pixels = points[order], point_seed[order], pixels[order]
    starts = np.searchsorted(point_seed, ids)
    ends = np.searchsorted(point_seed, ids, side="right")
    centres = np.array([np.median(points[a:b], axis=0) for a, b in zip(starts, ends)]).reshape(-1, 3)
    diameters = 2.0 * np.sqrt(area[ids] / np.pi) * centres[:, 2] / rig.camera.fx
    centres = _behind_surface(centres, config.centre_depth)
    seed_confidence = confidence[ids - 1]
    return SeedPoints(points, point_seed, pixels, ids, seed_confidence, centres,
                      (seed_confidence >= config.min_confidence) & strict[ids], diameters, detected, dropped)


def _within(lost: np.ndarray, total: np.ndarray, share: float) -> np.ndarray:
    """Per seed id: lost at most ``share`` of its total (the thesis drops "more than" the share)."""
    return lost <= share * total + 1e-9


def _landmark_filters(config: SeedPointConfig, invalid, area, removed, total) -> np.ndarray:
    """Per seed id: whether it passes the landmarks' own shares (the counted seeds' where unset)."""
    invalid_share = config.max_invalid_share if config.landmark_max_invalid_share is None else config.landmark_max_invalid_share
    outlier_share = config.max_outlier_share if config.landmark_max_outlier_share is None else config.landmark_max_outlier_share
    return _within(invalid, area, invalid_share) & _within(removed, total, outlier_share)


def _behind_surface(centres: np.ndarray, depth: float) -> np.ndarray:
    """Move each centre ``depth`` farther along its view ray (the camera sits at the origin).

    A view sees one face of a seed, so the median of its points lies on that face, about one
    semi-axis in front of the seed's centre; views from opposite sides would otherwise put the
    same seed's centres a seed diameter apart.
    """
    if depth == 0 or not len(centres):
        return centres
    return centres * (1.0 + depth / np.maximum(np.linalg.norm(centres, axis=1, keepdims=True), 1e-12))


def _empty(detected: int, dropped: dict) -> SeedPoints:
    return SeedPoints(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 2), np.int64), np.zeros(0, np.int64),
                      np.zeros(0), np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0), detected, dropped)


def panicle_region(image: np.ndarray, *, min_brightness: int = 25, margin: int = 16) -> tuple[int, int, int, int]:
    """Bounding box ``(row0, row1, col0, col1)`` (ends exclusive) of the lit pixels of an image
    taken with the flash against black cloth, grown by ``margin``; the whole image when nothing
    is dark (a field background)."""
    import cv2

    from phenoskel.sorghum.seed_roi import brightest_channel

    grey = np.asarray(image)
    if grey.ndim == 3:
        grey = brightest_channel(grey)
    grey = np.ascontiguousarray(grey)
    h, w = grey.shape
    lit = cv2.blur(grey, (9, 9)) >= min_brightness  # sensor noise on the cloth lights single pixels
    if not lit.any():
        return 0, 0, 0, 0
    rows, cols = np.flatnonzero(lit.any(axis=1)), np.flatnonzero(lit.any(axis=0))
    return (max(int(rows[0]) - margin, 0), min(int(rows[-1]) + 1 + margin, h),
            max(int(cols[0]) - margin, 0), min(int(cols[-1]) + 1 + margin, w))


def seed_disparity_shift(labels: np.ndarray, disparity: np.ndarray, valid: np.ndarray, refined: np.ndarray, *,
                         window: int = 5) -> float:
    """The disparity shift of a view: the median refinement of its seeds' inner pixels.

    Parameters
    ----------
    labels : (H, W) int array
        Seed instance ids, 0 = no seed.
    disparity : (H, W) float array
        SGBM's disparity, pixels.
    valid : (H, W) bool array
    refined : (H, W) float array
        The same disparity after :func:`phenoskel.stereo.refine_disparity` (window ``window``).
    window : int
        A seed's inner pixels are those whose ``window x window`` neighbourhood is all that seed:
        the refinement's window sees no other surface there.

    Returns
    -------
    float
        The median of ``refined - disparity`` over the valid inner pixels of every seed, pixels
        (positive: SGBM read the seeds too deep); 0 when no seed has an inner pixel.

    Examples
    --------
    >>> labels = np.zeros((20, 20), int); labels[2:12, 2:12] = 1; labels[14:17, 14:17] = 2
    >>> disparity = np.full((20, 20), 30.0); refined = disparity + 0.25
    >>> refined[labels == 2] += 5.0  # seed 2 has no inner pixel
    >>> seed_disparity_shift(labels, disparity, np.ones((20, 20), bool), refined)
    0.25
    """
    from scipy import ndimage

    labels = np.asarray(labels)
    disparity = np.asarray(disparity, dtype=np.float32)
    valid = np.asarray(valid, dtype=bool)
    refined = np.asarray(refined, dtype=np.float32)
    if not (labels.shape == disparity.shape == valid.shape == refined.shape) or labels.ndim != 2:
        raise ValueError(f"seed_disparity_shift: labels, disparity, valid and refined must share one (H, W) shape, got "
                         f"{labels.shape}, {disparity.shape}, {valid.shape}, {refined.shape}")
    if not labels.size:
        return 0.0
    inner = ((labels > 0) & valid & (ndimage.maximum_filter(labels, window) == labels)
             & (ndimage.minimum_filter(labels, window) == labels))
    return float(np.median((refined - disparity)[inner])) if inner.any() else 0.0


def refine_in_region(left: np.ndarray, right: np.ndarray, region: tuple[int, int, int, int], disparity: np.ndarray,
                     valid: np.ndarray, *, iterations: int = 2, window: int = 5) -> np.ndarray:
    """:func:`phenoskel.stereo.refine_disparity` on the pixels of ``region`` (the rest kept).

    The right image is taken as far left of the region as the largest disparity in it reaches.
    """
    from phenoskel.stereo import refine_disparity

    r0, r1, c0, c1 = region
    out = np.asarray(disparity, dtype=np.float32).copy()
    inside = np.zeros(out.shape, bool)
    inside[r0:r1, c0:c1] = np.asarray(valid, dtype=bool)[r0:r1, c0:c1]
    if iterations == 0 or not inside.any():
        return out
    start = max(c0 - int(np.ceil(out[inside].max())) - 2, 0)
    crop = (slice(r0, r1), slice(start, c1))
    refined = refine_disparity(np.ascontiguousarray(left[crop]), np.ascontiguousarray(right[crop]), out[crop],
                               inside[crop], iterations=iterations, window=window)
    out[r0:r1, c0:c1] = refined[:, c0 - start:]
    return out


def disparity_in_region(left: np.ndarray, right: np.ndarray, region: tuple[int, int, int, int], config) -> tuple[np.ndarray, np.ndarray]:
    """SGBM disparity (:func:`phenoskel.stereo.compute_disparity`) of the pixels in ``region``
    of the left image; 0 / invalid elsewhere.

    The right image is taken ``min_disparity + num_disparities`` columns further left than the
    region, so every left pixel of the region has its whole search range.
    """
    from phenoskel.stereo import compute_disparity

    h, w = left.shape[:2]
    r0, r1, c0, c1 = region
    disparity = np.zeros((h, w), np.float32)
    valid = np.zeros((h, w), bool)
    if r1 <= r0 or c1 <= c0:
        return disparity, valid
    reach = config.min_disparity + config.num_disparities
    start = max(c0 - reach, 0)
    # SGBM needs an image wider than its search; a region near the left edge of a narrow
    # image gets black columns in front (no match there: those pixels stay invalid)
    pad = max(0, reach + config.block_size + 1 - (c1 - start))
    crop_l, crop_r = (np.pad(np.ascontiguousarray(img[r0:r1, start:c1]), ((0, 0), (pad, 0)) + ((0, 0),) * (img.ndim - 2))
                      for img in (left, right))
    d, v = compute_disparity(crop_l, crop_r, config)
    disparity[r0:r1, c0:c1] = d[:, pad + c0 - start:]
    valid[r0:r1, c0:c1] = v[:, pad + c0 - start:]
    return disparity, valid
