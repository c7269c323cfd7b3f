"""Skeletonize a plant cloud in its own units: what ``phenoskel skeletonize`` does (ours).

Units are read from the cloud (or given), the cloud goes to metres, every length the caller
did not set follows the cloud's scale (:func:`phenoskel.skeleton.scale.auto_config`), the
cloud is checked (:func:`phenoskel.skeleton.checks.cloud_warnings`) and the skeleton comes
back in the cloud's units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from phenoskel.skeleton.checks import cloud_warnings
from phenoskel.skeleton.config import LENGTH_FIELDS, SkeletonConfig
from phenoskel.skeleton.pipeline import skeletonize
from phenoskel.skeleton.scale import UNIT_TO_METRES, CloudScale, UnitGuess, auto_config, detect_units
from phenoskel.skeleton.skeleton import Skeleton

# Our fit terms for small plants; thesis mode keeps them off when it scales its lengths.
PLANT_TERMS = frozenset({"line_bending", "robust_per_spread", "max_fit_points"})


@dataclass
class PlantSkeleton:
    """A skeleton in the cloud's units and how it was made.

    Attributes
    ----------
    skeleton : Skeleton
        In the cloud's units.
    units : {"m", "mm"}
    guess : UnitGuess or None
        What the cloud looked like (None below 10 points).
    scale : CloudScale or None
        The measured scale, in metres (None without ``auto_scale``).
    config : SkeletonConfig
        The config used, lengths in metres.
    warnings : list of str
        One line each: units that look wrong, and :func:`cloud_warnings`.
    """

    skeleton: Skeleton
    units: str
    guess: UnitGuess | None
    scale: CloudScale | None
    config: SkeletonConfig
    warnings: list[str] = field(default_factory=list)


def skeletonize_plant(
    points: np.ndarray,
    *,
    units: str = "auto",
    base: SkeletonConfig | None = None,
    overrides: dict | None = None,
    auto_scale: bool = True,
    plant_terms: bool = True,
    warn=None,
) -> PlantSkeleton:
    """Skeletonize a plant cloud whose coordinates are in metres, millimetres or unknown.

    Parameters
    ----------
    points : (N, 3) float
        In the cloud's units.
    units : {"auto", "m", "mm"}
        ``"auto"`` reads them from the cloud's extent and point spacing.
    base : SkeletonConfig, optional
        Lengths in metres; defaults to ``SkeletonConfig()``.
    overrides : dict, optional
        ``SkeletonConfig`` fields the caller set (a config file), lengths in the cloud's units:
        they replace ``base``'s and are not scaled.
    auto_scale : bool
        Derive every other length from the cloud's scale; False keeps the config as it is.
    plant_terms : bool
        Let the scale switch on the small-plant fit terms (``PLANT_TERMS``); thesis mode does not.
    warn : callable, optional
        Called with each warning as it arises, before the skeleton is made, so a caller sees
        them even when skeletonizing then fails (a cloud in other units than read).

    Examples
    --------
    A 5 cm stem in millimetres:

    >>> rng = np.random.default_rng(1)
    >>> t = rng.uniform(0, 50, 3000); a = rng.uniform(0, 2 * np.pi, 3000)
    >>> stem = np.column_stack([1.0 * np.cos(a), 1.0 * np.sin(a), t])
    >>> result = skeletonize_plant(stem)
    >>> result.units, 45 < result.skeleton.total_length < 55
    ('mm', True)
    """
    if units not in ("auto", "m", "mm"):
        raise ValueError(f"units must be 'auto', 'm' or 'mm', got {units!r}")
    points = np.asarray(points, dtype=float)
    guess = detect_units(points) if len(points) >= 10 else None
    warnings = []
    chosen = units
    if units == "auto":
        chosen = guess.units if guess is not None else "m"
        if guess is not None and guess.warning:
            warnings.append(guess.warning)
    elif guess is not None and guess.plausible and units not in guess.plausible:
        warnings.append(f"units: read as {units} as given, but its extent {guess.extent:.4g} and point "
                        f"spacing {guess.spacing:.3g} look like {' or '.join(guess.plausible)}")
    to_metres = UNIT_TO_METRES[chosen]
    metres = points * to_metres
    overrides = overrides or {}
    in_metres = {k: (v * to_metres if k in LENGTH_FIELDS and isinstance(v, (int, float)) else v) for k, v in overrides.items()}
    config, scale = SkeletonConfig.from_dict({**(base or SkeletonConfig()).to_dict(), **in_metres}), None
    if auto_scale and len(points) >= 10:
        keep = frozenset(overrides) | (frozenset() if plant_terms else PLANT_TERMS)
        config, scale = auto_config(metres, config, keep=keep)
    warnings += cloud_warnings(metres, config)
    for message in warnings if warn is not None else ():
        warn(message)
    skeleton = skeletonize(metres, config).scaled(1 / to_metres)
    return PlantSkeleton(skeleton, chosen, guess, scale, config, warnings)
