"""The cloud's own length scale, its units, and a SkeletonConfig derived from them (ours).

The thesis's lengths (r_s = 2.5 cm, delta_b = 3 cm) and ours (1 cm voxels) are for grapevines:
canes of 2-8 mm radius on a 2 m plant. A 3 cm seedling with 1 mm stems needs lengths about ten
times shorter. :func:`estimate_scale` measures two lengths of the cloud itself:

- the point spacing: the median distance of a point to its nearest neighbour;
- the branch thickness: for a sample of points, the smallest neighbourhood radius at which the
  neighbours stop looking like a patch of surface and start looking like a line (second
  principal spread below a quarter of the first, i.e. a neighbourhood twice as long as wide);
  the geometric mean of that radius over the sample (not measured on clouds of 2 m and more,
  which get the vine defaults anyway). A tube of radius r reaches it at about
  2.6 r, a flat leaf of half width w at about 2 w: it measures how wide the plant's parts are.

The voxel size is the largest of ``thickness / THICKNESS_PER_VOXEL``, ``SPACING_PER_VOXEL``
point spacings (a voxel must hold a few points) and ``extent / EXTENT_PER_VOXEL``; the lengths
of :class:`SkeletonConfig` are scaled by ``factor = voxel / 1 cm`` (:meth:`SkeletonConfig.scaled`),
capped at 1: the vine defaults are the coarsest, and every vine-sized cloud (extent >= 2 m)
gets them unchanged. ``cylinder_min_radius`` does not scale. Plants smaller than vines
(factor < 1) also get a bending term and a spread-scaled Cauchy loss in the line fit and fit
on at most ``PLANT_FIT_POINTS`` points (see ``PLANT_LINE_BENDING``).

Units: a plant cloud in metres spans 1 cm - 30 m with points 0.02-20 mm apart; in millimetres
the same numbers are 1000 times larger. :func:`detect_units` picks the reading under which both
are plausible, else the one that misses those ranges by the fewest decades. The extent is the
largest side of the 1st-99th percentile box, so a few far outliers do not move it.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> t = rng.uniform(0, 0.05, 4000); a = rng.uniform(0, 2 * np.pi, 4000)
>>> stem = np.column_stack([0.001 * np.cos(a), 0.001 * np.sin(a), t])   # 5 cm, 1 mm radius
>>> detect_units(stem).units, detect_units(stem * 1000).units
('m', 'mm')
>>> scale = estimate_scale(stem)
>>> 0.0005 < scale.voxel_size < 0.003
True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from phenoskel.skeleton.config import LENGTH_FIELDS, SkeletonConfig

Units = Literal["m", "mm"]
UNIT_TO_METRES = {"m": 1.0, "mm": 0.001}

# voxel = thickness / 8 (tuned on seedling seeds 0-11, benchmarks/bench_seedlings.py): / 6 left
# the maize too coarse (recall 0.78-0.95 on 7 of 12), / 11 met the goals on 23 of 24 plants (in
# metres) but a bare 2.5 mm stem (a constructed tube) lost its axis at / 9 and / 11 on the one
# draw tried (at / 6 and / 8 one draw in four: a bare stem stays fragile).
THICKNESS_PER_VOXEL = 8.0
SPACING_PER_VOXEL = 3.0  # a voxel spans at least 3 point spacings (ours)
EXTENT_PER_VOXEL = 200.0  # and at least 1/200 of the plant: 1 cm for a 2 m vine (ours)
# ``cylinder_min_radius`` does not follow the voxel: below 8 mm the radius is not observable,
# and a scaled threshold sends flat leaf blades (first-pass radius = half their width) to the
# cylinder fit, which tilts the line off the blade (recall within 2 mm 0.62 -> 0.99 on one maize).
# Two terms of the line fit that vines do not use (their canes are 5-10 times thinner than a
# segment is long) and smaller plants need (tuned on seedling seeds 0-11). On a plant whose
# segments are about as long as its leaves are wide, the point terms alone are lower for a
# chain zigzagging from margin to margin of a blade or from side to side of a stem than for
# its midline (precision 0.88-0.94, length 1.07-1.16x on the larger tomatoes). A bending term
# keeps chains straight where the points do not bend them, and a Cauchy scale of at least
# twice a segment's mean point distance keeps a full tube's or a blade's points inliers (with
# a scale below a stem's radius the loss is lowest on the surface, not on the axis).
# Bending 0.01 left the zigzag on the wider maize blades and a constructed 16 mm blade, 0.2 lowered
# maize recall by 0.005-0.015 (bends of drooping leaves); 0.05 gives a constructed blade its midline.
PLANT_LINE_BENDING = 0.05
PLANT_ROBUST_PER_SPREAD = 2.0
# The fit's random subset of points on plants: 30k gave the same recall and precision as 120k
# on the 32k-87k point maize (within 0.001) at a third of the CPU time (2.3 -> 0.85 s).
PLANT_FIT_POINTS = 30_000
LINEAR_RATIO = 0.25  # second / first principal variance below this: a line, not a patch
SAMPLE_POINTS = 1500  # points whose neighbourhoods are examined (fixed seed)
MAX_THICKNESS_POINTS = 20_000  # the thickness is measured on a random subset of at most this many
NEIGHBOURS = 64  # neighbours per examined neighbourhood; finer clouds are subsampled per radius
MIN_NEIGHBOURS = 16  # fewer give principal spreads that look linear by chance
# Plausible plant clouds, in metres: extent 1 cm - 30 m, point spacing 0.02-20 mm (ours).
EXTENT_RANGE = (0.01, 30.0)
SPACING_RANGE = (2e-5, 0.02)


@dataclass(frozen=True)
class CloudScale:
    """Lengths measured on a cloud, in the cloud's units.

    ``factor`` is what every length of the vine defaults is multiplied by (<= 1).
    """

    spacing: float  # median nearest-neighbour distance
    thickness: float  # geometric mean radius at which neighbourhoods turn linear (nan: none did)
    extent: float  # largest side of the 1st-99th percentile box
    voxel_size: float
    factor: float

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class UnitGuess:
    """What :func:`detect_units` decided and why."""

    units: Units
    plausible: tuple[str, ...]  # the readings under which extent and spacing both look like a plant
    extent: float
    spacing: float

    @property
    def warning(self) -> str | None:
        """A one-line warning when no reading looks like a plant (the spacing ranges of the two
        readings do not overlap, so at most one does)."""
        if self.plausible:
            return None
        return (f"units: the cloud spans {self.extent:.4g} with points {self.spacing:.3g} apart, which fits no "
                f"plant in metres or millimetres; read as {self.units}")


def estimate_scale(points: np.ndarray, *, rng: int = 0) -> CloudScale:
    """Point spacing, branch thickness and the voxel size they call for.

    Parameters
    ----------
    points : (N, 3) float array
        At least 10 finite points, in metres: the lengths come back in the points' units, but
        the voxel is capped at the vine defaults' 1 cm (0.01) and ``factor`` is voxel / 0.01.
    rng : int
        Seed of the sample of examined points (the same cloud always gives the same scale).

    Returns
    -------
    CloudScale
    """
    points = _validate(points)
    spacing, extent = _spacing_and_extent(points, rng)
    vine = SkeletonConfig().voxel_size
    # A cloud that large gets the vine defaults whatever its thickness: skip measuring it.
    thickness = _thickness(points, spacing, extent, rng) if extent / EXTENT_PER_VOXEL < vine else float("nan")
    candidates = [SPACING_PER_VOXEL * spacing, extent / EXTENT_PER_VOXEL]
    if np.isfinite(thickness):
        candidates.append(thickness / THICKNESS_PER_VOXEL)
    voxel = max(candidates)
    factor = min(1.0, voxel / vine)
    return CloudScale(spacing, thickness, extent, vine * factor, factor)


def detect_units(points: np.ndarray, *, rng: int = 0) -> UnitGuess:
    """Whether ``points`` are in metres or millimetres, from their extent and point spacing."""
    points = _validate(points)
    spacing, extent = _spacing_and_extent(points, rng)
    plausible = []
    for units, to_metres in UNIT_TO_METRES.items():
        if _inside(extent * to_metres, EXTENT_RANGE) and _inside(spacing * to_metres, SPACING_RANGE):
            plausible.append(units)
    if len(plausible) == 1:
        units = plausible[0]
    else:
        # The reading that misses the plausible ranges by the fewest decades.
        miss = {u: _decades_outside(extent * f, EXTENT_RANGE) + _decades_outside(spacing * f, SPACING_RANGE)
                for u, f in UNIT_TO_METRES.items()}
        units = min(miss, key=miss.get)
    return UnitGuess(units, tuple(plausible), extent, spacing)


def auto_config(
    points: np.ndarray, base: SkeletonConfig | None = None, *, keep: tuple[str, ...] | frozenset[str] = ()
) -> tuple[SkeletonConfig, CloudScale]:
    """``base`` (default ``SkeletonConfig()``) with every length scaled to ``points`` (metres).

    Fields named in ``keep`` (the ones a user set) stay as they are in ``base``.

    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> t = rng.uniform(0, 0.05, 3000); a = rng.uniform(0, 2 * np.pi, 3000)
    >>> stem = np.column_stack([0.001 * np.cos(a), 0.001 * np.sin(a), t])
    >>> config, scale = auto_config(stem, keep=("barb_length",))
    >>> config.barb_length, config.voxel_size < 0.01
    (0.03, True)
    """
    base = base or SkeletonConfig()
    scale = estimate_scale(points)
    unknown = sorted(set(keep) - set(LENGTH_FIELDS) - {f.name for f in dataclasses.fields(SkeletonConfig)})
    if unknown:
        raise ValueError(f"auto_config: unknown SkeletonConfig fields in keep: {', '.join(unknown)}")
    keep = frozenset(keep)
    config = base.scaled(scale.factor, keep=keep | {"cylinder_min_radius"})
    if scale.factor < 1:
        plant = {"line_bending": PLANT_LINE_BENDING, "robust_per_spread": PLANT_ROBUST_PER_SPREAD,
                 "max_fit_points": min(base.max_fit_points, PLANT_FIT_POINTS)}
        config = dataclasses.replace(config, **{k: v for k, v in plant.items() if k not in keep})
    return config, scale


def _validate(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 10:
        raise ValueError(f"estimating a cloud's scale needs at least 10 finite points, got {len(points)}")
    return points


def _spacing_and_extent(points: np.ndarray, rng: int) -> tuple[float, float]:
    generator = np.random.default_rng(rng)
    probe = points[generator.choice(len(points), min(len(points), 2000), replace=False)]
    distance, _ = cKDTree(points).query(probe, k=2)
    nonzero = distance[:, 1][distance[:, 1] > 0]
    spacing = float(np.median(nonzero)) if len(nonzero) else 0.0
    extent = float(np.max(np.percentile(points, 99, axis=0) - np.percentile(points, 1, axis=0)))
    return spacing, extent


def _thickness(points: np.ndarray, spacing: float, extent: float, rng: int) -> float:
    if not (spacing > 0 and extent > 0):
        return float("nan")
    generator = np.random.default_rng(rng)
    if len(points) > MAX_THICKNESS_POINTS:
        # A random subset of a surface has its points sqrt(N / n) times farther apart.
        spacing *= np.sqrt(len(points) / MAX_THICKNESS_POINTS)
        points = points[generator.choice(len(points), MAX_THICKNESS_POINTS, replace=False)]
    sample = points[generator.choice(len(points), min(len(points), SAMPLE_POINTS), replace=False)]
    order = generator.permutation(len(points))
    radii = 3 * spacing * 2 ** (np.arange(48) / 3)  # third-octave ladder
    radii = radii[radii < extent / 2]
    onset = np.full(len(sample), np.nan)
    trees: dict[int, cKDTree] = {}
    for radius in radii:
        todo = np.flatnonzero(np.isnan(onset))
        if len(todo) == 0:
            break
        # Keep about NEIGHBOURS points within the radius on a surface: subsample the cloud.
        share = min(1.0, (4 * spacing / radius) ** 2)
        size = min(len(points), max(int(share * len(points)), NEIGHBOURS))
        subset = points[order[:size]]
        if size not in trees:
            trees[size] = cKDTree(subset)
        distance, index = trees[size].query(sample[todo], k=min(NEIGHBOURS, len(subset)), distance_upper_bound=radius)
        found = np.isfinite(distance)
        count = found.sum(axis=1)
        neighbours = subset[np.minimum(index, len(subset) - 1)]
        weight = found[..., None].astype(float)
        mean = (neighbours * weight).sum(axis=1) / np.maximum(count, 1)[:, None]
        centred = (neighbours - mean[:, None]) * weight
        covariance = np.einsum("nki,nkj->nij", centred, centred) / np.maximum(count, 1)[:, None, None]
        variance = np.linalg.eigvalsh(covariance)  # ascending
        linear = (variance[:, 1] < LINEAR_RATIO * variance[:, 2]) & (count >= MIN_NEIGHBOURS)
        onset[todo[linear]] = radius
    onset = onset[np.isfinite(onset)]
    # Stems and leaf blades turn linear at radii a few times apart; the geometric mean moves
    # smoothly as their shares change, where a median jumps from one to the other.
    return float(np.exp(np.mean(np.log(onset)))) if len(onset) else float("nan")


def _decades_outside(value: float, bounds: tuple[float, float]) -> float:
    value = max(value, 1e-300)
    return max(0.0, np.log10(bounds[0] / value), np.log10(value / bounds[1]))


def _inside(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]
