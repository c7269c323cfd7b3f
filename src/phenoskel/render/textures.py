"""Procedural surface textures, evaluated only at the pixels' hit points.

Every texture except ``"checker"`` is a *solid* texture: a function of the world position of the
hit point (metres), so the left and right cameras of a stereo rig see the same pattern on the
same surface point, which is what stereo matching needs. ``"checker"`` reads the mesh's
per-vertex ``uv`` instead (the black-and-white fiducial sign).

The noise is 3D value noise built from one 2D lattice of random values: slice ``k`` of the 3D
lattice is the 2D lattice shifted by a pseudo-random offset, and OpenCV's ``remap`` does the
bilinear look-ups (two per octave), which is much faster than gathering 8 corners in numpy.

Examples
--------
>>> from phenoskel.render.scene import Appearance
>>> pts = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0]])
>>> surface_albedo(Appearance(albedo=(0.4, 0.3, 0.2), texture="bark"), pts).shape
(2, 3)
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from phenoskel.render.scene import Appearance

_LATTICE_SIZE = 256  # lattice cells; noise repeats every 256 feature sizes


def surface_albedo(
    appearance: Appearance,
    points: np.ndarray,
    uv: np.ndarray | None = None,
    *,
    footprint: np.ndarray | None = None,
) -> np.ndarray:
    """Linear RGB reflectance of a textured surface at hit points.

    Parameters
    ----------
    appearance : Appearance
        Albedo, texture name, feature size (``texture_scale``, metres) and strength.
    points : (N, 3) array
        Hit points in the world frame, metres.
    uv : (N, 2) array, optional
        Interpolated texture coordinates; used by ``"checker"`` only, where one square is
        ``texture_scale`` uv units wide. Without ``uv`` the checker is laid out in 3D on a
        ``texture_scale`` metre grid.
    footprint : (N,) array, optional
        Size of the pixel on the surface at each point, metres. Noise octaves finer than two
        pixels fade out (and vanish below one pixel), as a lens and the pixel area average
        them: point-sampled detail would alias and make stereo disparities stick to whole
        pixels.

    Returns
    -------
    (N, 3) float32 array in [0, 1].
    """
    albedo = np.asarray(appearance.albedo, dtype=np.float32).reshape(1, 3)
    return np.clip(albedo * texture_pattern(appearance, points, uv, footprint=footprint), 0.0, 1.0)


def texture_pattern(
    appearance: Appearance,
    points: np.ndarray,
    uv: np.ndarray | None = None,
    *,
    footprint: np.ndarray | None = None,
) -> np.ndarray:
    """The texture's multiplier of the albedo, (N, 3) float32, about 1 on average.

    It depends on the texture, its scale and strength but not on the albedo, so a renderer can
    evaluate it once for all meshes that share a texture and multiply each by its own albedo.
    Arguments as :func:`surface_albedo`.
    """
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"texture_pattern: expected (N, 3) points, got shape {points.shape}")
    if footprint is not None:
        footprint = np.asarray(footprint, dtype=np.float32)
        if footprint.shape != (len(points),):
            raise ValueError(f"texture_pattern: footprint must be ({len(points)},), got {footprint.shape}")
    if appearance.texture == "checker":
        cells = (points if uv is None else np.asarray(uv, dtype=np.float64)) / appearance.texture_scale
        parity = np.floor(cells).astype(np.int64).sum(axis=1) % 2
        shade = (1.0 - appearance.texture_strength * parity)[:, None]
    else:
        scale = np.float32(appearance.texture_scale)
        feature_footprint = None if footprint is None else footprint / scale
        shade = _PATTERNS[appearance.texture](_rotate(points / scale), feature_footprint, appearance.texture_strength)
    return np.broadcast_to(shade, (len(points), 3)).astype(np.float32)


def value_noise(
    points: np.ndarray, *, octaves: int = 3, seed: int = 0, footprint: np.ndarray | None = None
) -> np.ndarray:
    """Fractal 3D value noise at (N, 3) points given in feature-size units; values about [-1, 1].

    Octave ``k`` has features ``2**-k`` units wide and weight ``2**-k``; ``seed`` shifts the
    lattice, so different seeds give unrelated patterns. ``footprint`` (N,), in the same units,
    fades out octaves finer than two pixels; the weights are not renormalised, so far surfaces
    lose contrast as a camera would see them. The lattice is axis-aligned (texture_pattern
    rotates the points once so it never lines up with the scene).
    """
    points = np.asarray(points, dtype=np.float32)
    shift = np.float32(_LATTICE_SIZE) * np.modf(np.array([0.6180, 0.4142, 0.7321]) * (seed + 1))[0].astype(np.float32)
    total = np.zeros(len(points), dtype=np.float32)
    weight_sum = 0.0
    for k in range(octaves):
        weight = np.float32(0.5**k)
        weight_sum += weight
        if footprint is not None:
            # 1 where a lattice cell spans >= 2 pixels, 0 where it spans <= 1 pixel.
            weight = weight * np.clip(np.float32(0.5**k) / footprint - 1.0, 0.0, 1.0)
            if not weight.any():
                break  # finer octaves are finer still
        total += weight * _noise3(points * np.float32(2.0**k) + (shift + np.float32(17.3 * k)))
    return total / np.float32(weight_sum)


def _noise(p: np.ndarray, footprint: np.ndarray | None, *, frequency: float, octaves: int, seed: int) -> np.ndarray:
    scaled_footprint = None if footprint is None else footprint * np.float32(frequency)
    return value_noise(p * np.float32(frequency), octaves=octaves, seed=seed, footprint=scaled_footprint)


def _plain(p: np.ndarray, footprint: np.ndarray | None, strength: float) -> np.ndarray:
    return np.ones((len(p), 1), dtype=np.float32)


def _bark(p: np.ndarray, footprint: np.ndarray | None, strength: float) -> np.ndarray:
    # Brown mottling plus fine dark flecks.
    mottle = _noise(p, footprint, frequency=1.0, octaves=3, seed=1)
    flecks = np.clip(_noise(p, footprint, frequency=3.0, octaves=1, seed=2) - 0.4, 0.0, None) * 2.0
    luminance = 1.0 + strength * (mottle - 0.6 * flecks)
    hue = 1.0 + 0.3 * strength * mottle  # darker bark is greyer, lighter bark redder
    return np.stack([luminance * hue, luminance, luminance / hue], axis=1)


def _seed_coat(p: np.ndarray, footprint: np.ndarray | None, strength: float) -> np.ndarray:
    # Smooth mottling over the seed with a fine speckle, as on sorghum seed coats.
    mottle = _noise(p, footprint, frequency=1.0, octaves=2, seed=4)
    speckle = _noise(p, footprint, frequency=4.0, octaves=1, seed=5)
    return (1.0 + strength * (0.7 * mottle + 0.3 * speckle))[:, None]


def _metal(p: np.ndarray, footprint: np.ndarray | None, strength: float) -> np.ndarray:
    # Galvanised steel: faint large blotches and a fine grain.
    blotch = _noise(p, footprint, frequency=0.25, octaves=2, seed=6)
    grain = _noise(p, footprint, frequency=2.0, octaves=1, seed=7)
    return (1.0 + strength * (0.6 * blotch + 0.4 * grain))[:, None]


def _leaf(p: np.ndarray, footprint: np.ndarray | None, strength: float) -> np.ndarray:
    # Dried leaf: large darker blotches; green fades towards brown where it is darker.
    blotch = _noise(p, footprint, frequency=1.0, octaves=3, seed=8)
    luminance = 1.0 + strength * blotch
    return np.stack([luminance * (1.0 + 0.2 * strength * blotch), luminance, luminance], axis=1)


_PATTERNS = {"plain": _plain, "bark": _bark, "seed_coat": _seed_coat, "metal": _metal, "leaf": _leaf}


def _noise3(p: np.ndarray) -> np.ndarray:
    """Single-octave value noise at (N, 3) float32 points in lattice units."""
    count = len(p)
    z0 = np.floor(p[:, 2])
    fz = p[:, 2] - z0
    fz = fz * fz * (3.0 - 2.0 * fz)  # smoothstep hides the slice seams
    z = z0.astype(np.int32)
    # Slice z of the 3D lattice is the 2D lattice shifted by whole cells; both slices around
    # each point go through one remap call, in a buffer padded to rows of 1024 (remap wants
    # 2D maps with sides below 32767). BORDER_WRAP wraps x and y.
    cols = 1024
    rows = max(1, -(-2 * count // cols))
    maps = np.zeros((rows * cols, 2), dtype=np.float32)
    for side in (0, 1):
        slice_index = z + side
        block = maps[side * count : (side + 1) * count]
        block[:, 0] = ((slice_index * 57) & (_LATTICE_SIZE - 1)).astype(np.float32)
        block[:, 1] = ((slice_index * 113) & (_LATTICE_SIZE - 1)).astype(np.float32)
        block += p[:, :2]
    values = cv2.remap(_lattice(), maps.reshape(rows, cols, 2), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    values = values.reshape(-1)
    lower, upper = values[:count], values[count : 2 * count]
    return lower + fz * (upper - lower)


@lru_cache(maxsize=1)
def _lattice() -> np.ndarray:
    rng = np.random.default_rng(20120)
    return rng.uniform(-1.0, 1.0, (_LATTICE_SIZE, _LATTICE_SIZE)).astype(np.float32)


def _rotate(points: np.ndarray) -> np.ndarray:
    # A fixed rotation keeps the noise lattice from lining up with walls, posts and the ground.
    # Written out rather than `points @ R.T`: BLAS threads stall when the cores are shared.
    R = _rotation()
    return points[:, :1] * R[:, 0] + points[:, 1:2] * R[:, 1] + points[:, 2:] * R[:, 2]


@lru_cache(maxsize=1)
def _rotation() -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))
    return (q * np.sign(np.diag(r))).astype(np.float32)
