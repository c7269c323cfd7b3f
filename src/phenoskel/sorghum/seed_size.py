"""Seed size of a panicle from its kept seed masks, and its total seed volume (ours).

The thesis regresses seed weight on the count alone (Sec. 3.6, R^2 0.819). A panicle's seed
weight is its count times its mean seed mass, and the thousand-kernel weight of sorghum lines
ranges from about 20 to 35 g (``spec/sorghum_facts.md``), so the count cannot explain the
weight better than the lines' seeds are alike: on the 50 generated panicles of
``docs/sorghum_counting.md`` even the true count reaches R^2 0.906 against the seed weight.

Every kept seed of a view carries the diameter of its mask, in metres at the depth of its
points (:attr:`phenoskel.sorghum.seed_points.SeedPoints.diameters`). Neighbours in front of a
seed and seeds seen edge-on only make a mask smaller, so the panicle's seed diameter is an
upper ``quantile`` of the diameters of all its views rather than their median. The total seed
volume is then ``count x pi / 6 x diameter^3`` (spheres of that diameter): a predictor of the
weight that scales with the seeds' size as the weight does.

The cameras see a compact head's outer seeds only; the seeds behind them are hidden, and the
share hidden grows with how densely the seeds fill the head. The seed packing is the share of
the convex hull of the seed sites that the counted seeds' volume fills: about 0.01-0.03 for
open heads whose branches hang apart, 0.1-0.2 for compact ones (50 generated panicles,
``docs/sorghum_counting.md``). The regression uses it to correct the count for hidden seeds
(:mod:`phenoskel.sorghum.regression`).

Examples
--------
>>> size = seed_size([np.array([0.003, 0.0032]), np.array([0.0028, 0.0034])])
>>> round(size.diameter * 1000, 3), size.seeds
(3.25, 4)
>>> round(seed_volume_cm3(1000, size.diameter), 2)
17.97
>>> cube = np.array([[x, y, z] for x in (0, 0.01) for y in (0, 0.01) for z in (0, 0.01)])
>>> round(seed_packing(cube, diameter=0.003, count=8), 4)  # 8 seeds of 3 mm in a 1 cm cube
0.1131
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SeedSizeConfig:
    """How the panicle's seed diameter is taken from its seeds' diameters."""

    quantile: float = 0.75  # of all kept seeds' mask diameters: occlusion only shrinks a mask (ours)

    def __post_init__(self) -> None:
        if not 0 < self.quantile <= 1:
            raise ValueError(f"SeedSizeConfig.quantile must lie in (0, 1], got {self.quantile}")


@dataclass(frozen=True)
class SeedSize:
    """A panicle's seed diameter (metres; NaN without seeds) and the seeds behind it."""

    diameter: float
    seeds: int
    quantile: float

    def summary(self) -> dict:
        return {"diameter_mm": round(1000.0 * self.diameter, 4) if self.seeds else None,
                "seeds": self.seeds, "quantile": self.quantile}


def seed_size(diameters, *, config: SeedSizeConfig | None = None) -> SeedSize:
    """The seed diameter of a panicle: ``config.quantile`` of its views' seed diameters.

    Parameters
    ----------
    diameters : sequence of (S_k,) arrays
        Mask diameters of each view's kept seeds, metres.
    config : SeedSizeConfig, optional

    Returns
    -------
    SeedSize
    """
    config = config or SeedSizeConfig()
    values = np.concatenate([np.asarray(d, float).reshape(-1) for d in diameters]) if len(diameters) else np.zeros(0)
    values = values[np.isfinite(values) & (values > 0)]
    if not len(values):
        return SeedSize(float("nan"), 0, config.quantile)
    return SeedSize(float(np.quantile(values, config.quantile)), int(len(values)), config.quantile)


def seed_volume_cm3(count: float, diameter: float) -> float:
    """Total volume of ``count`` spheres of ``diameter`` metres, in cm^3."""
    return float(count) * np.pi / 6.0 * (1e2 * float(diameter)) ** 3


def seed_packing(sites: np.ndarray, *, diameter: float, count: int) -> float:
    """Share of the convex hull of the seed ``sites`` that ``count`` seeds of ``diameter`` fill.

    Parameters
    ----------
    sites : (N, 3) float
        Seed sites of the panicle, metres.
    diameter : float
        Seed diameter, metres (:func:`seed_size`).
    count : int
        Seeds counted (usually ``N``).

    Returns
    -------
    float
        Seed volume over hull volume; NaN when the sites span no volume (fewer than four, or
        a layer thinner than one seed: in one plane, as far as seeds go) or the diameter is
        unknown.
    """
    from scipy.spatial import ConvexHull, QhullError

    sites = np.asarray(sites, float).reshape(-1, 3)
    if len(sites) < 4 or not np.isfinite(diameter) or diameter <= 0:
        return float("nan")
    centred = sites - sites.mean(axis=0)
    if np.ptp(centred @ np.linalg.svd(centred, full_matrices=False)[2][-1]) < diameter:  # thinnest extent
        return float("nan")
    try:
        hull = ConvexHull(sites).volume
    except QhullError:  # coplanar or collinear sites
        return float("nan")
    return 1e-6 * seed_volume_cm3(count, diameter) / hull if hull > 0 else float("nan")  # hull in m^3
