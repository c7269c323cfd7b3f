"""Light and sensor models of the flash stereo camera (thesis Sec. 3.2, 4.2, Fig. 4.3).

The camera of [42] fires a flash at every exposure. Irradiance from the flash falls off as
1/d^2, so plant parts at working distance (about 0.5-1.5 m) are well exposed while the far
background goes dark; this is why the images taken at noon and after sunset look alike
(Fig. 4.3). Daylight adds a sun and a sky term and a bright far-field backdrop.

All radiometric quantities are *linear* image values: 1.0 saturates the sensor.

Examples
--------
>>> Lighting.day().sun_intensity, Lighting.night().sun_intensity
(0.35, 0.0)
>>> SensorNoise.noiseless().expose(np.array([0.0, 0.25, 1.0, 2.0])).tolist()
[0, 136, 255, 255]
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from phenoskel.render import shading

BACKGROUNDS = ("night", "day")


@dataclass(frozen=True)
class Lighting:
    """Flash at the camera plus optional daylight.

    Parameters
    ----------
    flash_power : float
        Linear image value of a white Lambertian surface facing the flash at 1 m. With 0.6 a
        bark-coloured cane (albedo about 0.35) at 1 m lands near grey level 125 after gamma,
        and a surface at 5 m below level 30.
    flash_offset : (3,) floats
        Flash position in the frame of the camera that fires it, metres.
    sun_direction : (3,) floats
        Unit vector from the scene towards the sun, world frame (z up).
    sun_intensity : float
        Linear irradiance from the sun on a surface facing it; 0 at night.
    sky_ambient : float
        Linear irradiance from the sky on every surface, whatever its orientation.
    background : {"night", "day"}
        What rays that hit nothing see: black at night, a far-field backdrop of sky above the
        horizon and grass below it by day.
    sky_brightness, grass_brightness : float
        Linear values of the day backdrop.
    """

    flash_power: float = 0.6
    flash_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sun_direction: tuple[float, float, float] = (0.3, -0.2, 0.93)
    sun_intensity: float = 0.0
    sky_ambient: float = 0.0
    background: str = "night"
    sky_brightness: float = 0.8
    grass_brightness: float = 0.12

    def __post_init__(self) -> None:
        if self.background not in BACKGROUNDS:
            raise ValueError(f"Lighting: background must be one of {BACKGROUNDS}, got {self.background!r}")
        for name in ("flash_power", "sun_intensity", "sky_ambient", "sky_brightness", "grass_brightness"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"Lighting: {name} must be a non-negative number, got {value}")
        sun = np.asarray(self.sun_direction, dtype=float)
        if sun.shape != (3,) or not np.isfinite(sun).all() or np.linalg.norm(sun) == 0:
            raise ValueError(f"Lighting: sun_direction must be a non-zero 3-vector, got {self.sun_direction}")

    @classmethod
    def night(cls, **overrides) -> Lighting:
        """After sunset (Fig. 4.3b): the flash alone, black beyond the scene."""
        return cls(**overrides)

    @classmethod
    def day(cls, **overrides) -> Lighting:
        """Close to noon (Fig. 4.3a): flash plus sun and sky, bright backdrop."""
        values = dict(sun_intensity=0.35, sky_ambient=0.08, background="day")
        return cls(**(values | overrides))

    @property
    def sun_unit(self) -> np.ndarray:
        sun = np.asarray(self.sun_direction, dtype=np.float32)
        return sun / np.linalg.norm(sun)


@dataclass(frozen=True)
class SensorNoise:
    """Sensor model: shot and read noise on linear values, then gamma and 8-bit quantisation.

    Parameters
    ----------
    full_well : float or None
        Photo-electrons at saturation; shot noise has variance ``value * full_well`` electrons.
        ``None`` turns shot noise off.
    read_sigma : float
        Standard deviation of the Gaussian read noise, fraction of full scale.
    gamma : float
        Display gamma; the 8-bit value is ``round(255 * value ** (1 / gamma))``.
    seed : int
        Seeds the noise when the caller passes no ``rng``.
    """

    full_well: float | None = 2000.0
    read_sigma: float = 0.002
    gamma: float = 2.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.full_well is not None and not self.full_well > 0:
            raise ValueError(f"SensorNoise: full_well must be positive or None, got {self.full_well}")
        if not self.read_sigma >= 0:
            raise ValueError(f"SensorNoise: read_sigma must be non-negative, got {self.read_sigma}")
        if not self.gamma > 0:
            raise ValueError(f"SensorNoise: gamma must be positive, got {self.gamma}")

    @classmethod
    def noiseless(cls, gamma: float = 2.2) -> SensorNoise:
        """Gamma and quantisation only: for exact tests."""
        return cls(full_well=None, read_sigma=0.0, gamma=gamma)

    def expose(self, linear: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Turn linear values (any shape, float) into uint8 image values."""
        value = np.ascontiguousarray(linear, dtype=np.float32)
        flat = shading.expose_values(value.reshape(-1), **self.kernel_parameters(rng))
        return flat.reshape(value.shape)

    @property
    def noiseless_sensor(self) -> bool:
        return self.full_well is None and self.read_sigma == 0

    def kernel_parameters(self, rng: np.random.Generator | None = None) -> dict:
        """The compiled sensor model's inputs: ``noisy``, ``noise_key`` (one 63-bit number
        drawn from ``rng``, or from ``seed`` without one; nothing is drawn when noiseless),
        ``quantiles``, ``read_variance``, ``full_well`` (0: no shot noise), ``thresholds`` and ``start``."""
        key = 0
        if not self.noiseless_sensor:
            rng = np.random.default_rng(self.seed) if rng is None else rng
            key = int(rng.integers(0, 2**63))
        full_well = 0.0 if self.full_well is None else self.full_well
        thresholds, start = _gamma_tables(self.gamma)
        return dict(
            noisy=not self.noiseless_sensor,
            noise_key=np.uint64(key),
            quantiles=_QUANTILES,
            read_variance=np.float32(self.read_sigma) ** 2,
            full_well=np.float32(full_well),
            thresholds=thresholds,
            start=start,
        )


_QUANTILES = shading.normal_quantiles()
_gamma_tables = functools.lru_cache(maxsize=8)(shading.gamma_tables)
