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

Examples
--------
>>> size = seed_size([np.array([0.003, 0.0032]), np.array([0.0028, 0.0034])])
>>> round(size.diameter * 1000, 3), size.seeds
(3.25, 4)
>>> round(seed_volume_cm3(1000, size.diameter), 2)
17.97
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
