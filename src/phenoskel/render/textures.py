"""Procedural surface textures, evaluated only at the pixels' hit points.

Every texture except ``"checker"`` is a *solid* texture: a function of the world position of the
hit point (metres), so the left and right cameras of a stereo rig see the same pattern on the
same surface point, which is what stereo matching needs. ``"checker"`` reads the mesh's
per-vertex ``uv`` instead (the black-and-white fiducial sign).

The noise is 3D value noise built from one 2D lattice of random values (slice ``k`` of the 3D
lattice is the 2D lattice shifted by a pseudo-random offset). The textures themselves are
compiled, in ``phenoskel.render.shading`` (the renderer evaluates them per pixel there); the
functions here evaluate them at arrays of points.

Examples
--------
>>> from phenoskel.render.scene import Appearance
>>> pts = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0]])
>>> surface_albedo(Appearance(albedo=(0.4, 0.3, 0.2), texture="bark"), pts).shape
(2, 3)
"""

from __future__ import annotations


import numpy as np

from phenoskel.render import shading
from phenoskel.render.scene import TEXTURES, Appearance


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
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float32)
        if uv.shape != (len(points), 2):
            raise ValueError(f"texture_pattern: uv must be ({len(points)}, 2), got {uv.shape}")
    grid, rotation = shading.lattice(), shading.rotation()
    return shading.pattern_points(
        grid, rotation, TEXTURES.index(appearance.texture), np.float32(appearance.texture_scale),
        np.float32(appearance.texture_strength), np.ascontiguousarray(points),
        np.zeros((0, 2), np.float32) if uv is None else np.ascontiguousarray(uv),
        np.zeros(0, np.float32) if footprint is None else np.ascontiguousarray(footprint),
    )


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
    points = np.ascontiguousarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"value_noise: expected (N, 3) points, got shape {points.shape}")
    fp = np.zeros(0, np.float32) if footprint is None else np.ascontiguousarray(footprint, dtype=np.float32)
    if footprint is not None and fp.shape != (len(points),):
        raise ValueError(f"value_noise: footprint must be ({len(points)},), got {fp.shape}")
    return shading.value_noise_points(shading.lattice(), points, int(octaves), int(seed), fp)

