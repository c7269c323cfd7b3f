"""Compiled per-pixel work of the renderer: hit geometry, solid textures, lighting, sensor.

After the first hits (:mod:`phenoskel.render.raster`, or Open3D's ray cast),
:func:`shade_frame` makes one pass over the pixels, in parallel on all cores, and does
everything else for each of them: the ground plane, the smooth normal, the pixel's
footprint, the textured albedo, the flash and daylight, the sensor noise, gamma and 8-bit
quantisation, and the label, depth and normal maps. Nothing is
gathered into per-hit arrays or built as whole-image temporaries.

All compiled shading code of ``phenoskel.render`` is in this one module: numba's on-disk cache
(``cache=True``, so the JIT cost is paid once per machine) is invalidated only when the file
of the cached function changes, and the kernels inline each other.

Value noise: slice ``k`` of the 3D lattice is the 2D lattice of random values shifted by a
pseudo-random whole number of cells; a point's value is the bilinear look-up in the two
slices around it, blended along z by a smoothstep (which hides the slice seams).

Texture codes are the indices of ``phenoskel.render.scene.TEXTURES``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numba as nb
import numpy as np

PLAIN, BARK, SEED_COAT, METAL, LEAF, CHECKER = range(6)  # order of scene.TEXTURES
LATTICE_SIZE = 256  # lattice cells; noise repeats every 256 feature sizes
_MASK = LATTICE_SIZE - 1
_SKY_TINT = (np.float32(0.80), np.float32(0.90), np.float32(1.00))
_GRASS_TINT = (np.float32(0.55), np.float32(0.80), np.float32(0.35))
_F0, _F1 = np.float32(0.0), np.float32(1.0)

# numba's threading layer: OpenMP before TBB (a TBB older than numba accepts only warns and
# falls back). This sets numba's process-wide choice before the first parallel kernel runs.
nb.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}  # fast maths, but inf and NaN keep their meaning
_jit = nb.njit(cache=True, error_model="numpy", fastmath=_FAST)
_parallel = nb.njit(cache=True, parallel=True, error_model="numpy", fastmath=_FAST)


@functools.lru_cache(maxsize=1)
def lattice() -> np.ndarray:
    """The 2D lattice of random values in [-1, 1], (256, 256) float32 (one shared array: do
    not modify)."""
    rng = np.random.default_rng(20120)
    return rng.uniform(-1.0, 1.0, (LATTICE_SIZE, LATTICE_SIZE)).astype(np.float32)


@functools.lru_cache(maxsize=1)
def rotation() -> np.ndarray:
    """A fixed rotation (3, 3) float32 that keeps the noise lattice from lining up with the
    scene (one shared array: do not modify)."""
    q, r = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))
    return (q * np.sign(np.diag(r))).astype(np.float32)


# ---------------------------------------------------------------------------------- noise


@_jit
def _bilinear(grid, x, y):
    """Bilinear look-up in the lattice at (x, y) cells; it wraps at the edges."""
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    ix, iy = np.int64(x0), np.int64(y0)
    xa, xb, ya, yb = ix & _MASK, (ix + 1) & _MASK, iy & _MASK, (iy + 1) & _MASK
    top = grid[ya, xa] * (_F1 - fx) + grid[ya, xb] * fx
    bottom = grid[yb, xa] * (_F1 - fx) + grid[yb, xb] * fx
    return top * (_F1 - fy) + bottom * fy


@_jit
def _noise3(grid, x, y, z):
    """Single-octave value noise at a point in lattice units, about [-1, 1]."""
    z0 = np.floor(z)
    fz = z - z0
    fz = fz * fz * (np.float32(3.0) - np.float32(2.0) * fz)
    s = np.int64(z0)
    lower = _bilinear(grid, x + np.float32((s * 57) & _MASK), y + np.float32((s * 113) & _MASK))
    upper = _bilinear(grid, x + np.float32(((s + 1) * 57) & _MASK), y + np.float32(((s + 1) * 113) & _MASK))
    return lower + fz * (upper - lower)


@_jit
def value_noise_at(grid, x, y, z, octaves, seed, footprint):
    """Fractal value noise at one point (feature-size units); ``footprint < 0`` means none.

    Octave ``k`` has features ``2**-k`` wide and weight ``2**-k``, faded out where a lattice
    cell spans fewer than two pixels (gone at one); the weights are not renormalised.
    """
    sx = np.float32(LATTICE_SIZE * ((0.6180 * (seed + 1)) % 1.0))
    sy = np.float32(LATTICE_SIZE * ((0.4142 * (seed + 1)) % 1.0))
    sz = np.float32(LATTICE_SIZE * ((0.7321 * (seed + 1)) % 1.0))
    total = _F0
    weight_sum = _F0
    for k in range(octaves):
        base = np.float32(0.5**k)
        weight_sum += base
        weight = base
        if footprint >= 0:
            weight = base * min(max(base / footprint - _F1, _F0), _F1)
        if weight == 0:
            continue
        f = np.float32(2.0**k)
        offset = np.float32(17.3 * k)
        total += weight * _noise3(grid, x * f + (sx + offset), y * f + (sy + offset), z * f + (sz + offset))
    return total / weight_sum


@_jit
def _noise(grid, x, y, z, footprint, frequency, octaves, seed):
    f = np.float32(frequency)
    scaled = footprint * f if footprint >= 0 else footprint
    return value_noise_at(grid, x * f, y * f, z * f, octaves, seed, scaled)


# ------------------------------------------------------------------------------- textures


@_jit
def pattern_at(grid, rot, code, scale, strength, px, py, pz, u, v, has_uv, footprint):
    """The texture's (r, g, b) multiplier of the albedo at world point ``p`` (metres).

    ``footprint`` is the pixel's size on the surface in metres (< 0: none); ``u, v`` the
    interpolated mesh uv, used by the checker when ``has_uv``.
    """
    if code == PLAIN:
        return _F1, _F1, _F1
    if code == CHECKER:
        if has_uv:
            parity = (math.floor(u / scale) + math.floor(v / scale)) % 2
        else:
            parity = (math.floor(px / scale) + math.floor(py / scale) + math.floor(pz / scale)) % 2
        shade = np.float32(1.0 - strength * parity)
        return shade, shade, shade
    # Solid textures: rotate the point (in feature-size units) off the lattice axes.
    ax, ay, az = px / scale, py / scale, pz / scale
    x = ax * rot[0, 0] + ay * rot[0, 1] + az * rot[0, 2]
    y = ax * rot[1, 0] + ay * rot[1, 1] + az * rot[1, 2]
    z = ax * rot[2, 0] + ay * rot[2, 1] + az * rot[2, 2]
    fp = footprint / scale if footprint >= 0 else footprint
    s = np.float32(strength)
    if code == BARK:  # brown mottling plus fine dark flecks
        mottle = _noise(grid, x, y, z, fp, 1.0, 3, 1)
        flecks = max(_noise(grid, x, y, z, fp, 3.0, 1, 2) - np.float32(0.4), _F0) * np.float32(2.0)
        luminance = _F1 + s * (mottle - np.float32(0.6) * flecks)
        hue = _F1 + np.float32(0.3) * s * mottle  # darker bark is greyer, lighter bark redder
        return luminance * hue, luminance, luminance / hue
    if code == SEED_COAT:  # smooth mottling with a fine speckle, as on sorghum seed coats
        mottle = _noise(grid, x, y, z, fp, 1.0, 2, 4)
        speckle = _noise(grid, x, y, z, fp, 4.0, 1, 5)
        shade = _F1 + s * (np.float32(0.7) * mottle + np.float32(0.3) * speckle)
        return shade, shade, shade
    if code == METAL:  # galvanised steel: faint large blotches and a fine grain
        blotch = _noise(grid, x, y, z, fp, 0.25, 2, 6)
        grain = _noise(grid, x, y, z, fp, 2.0, 1, 7)
        shade = _F1 + s * (np.float32(0.6) * blotch + np.float32(0.4) * grain)
        return shade, shade, shade
    # LEAF: large darker blotches; green fades towards brown where it is darker
    blotch = _noise(grid, x, y, z, fp, 1.0, 3, 8)
    luminance = _F1 + s * blotch
    return luminance * (_F1 + np.float32(0.2) * s * blotch), luminance, luminance


@_parallel
def pattern_points(grid, rot, code, scale, strength, points, uv, footprint):
    """:func:`pattern_at` for (N, 3) float32 points; ``uv`` (N, 2) or (0, 2), ``footprint`` (N,) or (0,)."""
    out = np.empty((len(points), 3), dtype=np.float32)
    has_uv = len(uv) > 0
    for i in nb.prange(len(points)):
        u = uv[i, 0] if has_uv else _F0
        v = uv[i, 1] if has_uv else _F0
        fp = footprint[i] if len(footprint) > 0 else np.float32(-1.0)
        r, g, b = pattern_at(grid, rot, code, scale, strength, points[i, 0], points[i, 1], points[i, 2], u, v, has_uv, fp)
        out[i, 0], out[i, 1], out[i, 2] = r, g, b
    return out


@_parallel
def value_noise_points(grid, points, octaves, seed, footprint):
    """:func:`value_noise_at` for (N, 3) float32 points; ``footprint`` (N,) or (0,)."""
    out = np.empty(len(points), dtype=np.float32)
    for i in nb.prange(len(points)):
        fp = footprint[i] if len(footprint) > 0 else np.float32(-1.0)
        out[i] = value_noise_at(grid, points[i, 0], points[i, 1], points[i, 2], octaves, seed, fp)
    return out


# --------------------------------------------------------------------------------- sensor

_U = np.uint64
_BITS = _U(0x1FFFFF)  # 21 bits per draw: three draws from one 64-bit hash
QUANTILE_COUNT = 1 << 16  # intervals of the normal quantile table


def normal_quantiles() -> np.ndarray:
    """(QUANTILE_COUNT + 1,) float32 standard normal quantiles at evenly spaced probabilities.

    The sensor noise draws a normal value by looking up (with linear interpolation) a
    uniform 21-bit number in this table: inverse-CDF sampling, accurate to about 1e-4 and
    bounded at +-4.3 sigma, ten times cheaper than drawing with numpy and, being a hash of the
    pixel, drawn in parallel inside the shading pass.
    """
    from scipy.special import ndtri

    return ndtri((np.arange(QUANTILE_COUNT + 1) + 0.5) / (QUANTILE_COUNT + 1)).astype(np.float32)


@_jit
def _mix(x):
    """splitmix64's finaliser: a 64-bit hash whose every output bit depends on every input bit."""
    z = x + _U(0x9E3779B97F4A7C15)
    z = (z ^ (z >> _U(30))) * _U(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U(27))) * _U(0x94D049BB133111EB)
    return z ^ (z >> _U(31))


@_jit
def _quantile(quantiles, bits):
    i = bits >> _U(5)
    f = np.float32(bits & _U(31)) * np.float32(1.0 / 32.0)
    a = quantiles[i]
    return a + f * (quantiles[i + _U(1)] - a)


@_jit
def pixel_normals(quantiles, key, pixel):
    """Three independent standard normal draws for flat pixel ``pixel`` under noise ``key``
    (a counter-based generator: the same key and pixel always give the same draws)."""
    z = _mix(key ^ (_U(pixel) * _U(0xD1B54A32D192ED03)))
    return (_quantile(quantiles, z & _BITS), _quantile(quantiles, (z >> _U(21)) & _BITS),
            _quantile(quantiles, (z >> _U(42)) & _BITS))


GAMMA_BINS = 4096  # bins of sqrt(linear value) in the quantiser's look-up table


def gamma_tables(gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The 8-bit quantiser of display ``gamma``, as two tables.

    ``thresholds`` (256,) float32: linear values at which the output steps up; entry
    ``k - 1`` is where ``round(255 * value ** (1 / gamma))`` reaches ``k``, the last is
    infinite. ``start`` (GAMMA_BINS + 1,) uint8: for each bin of ``sqrt(value)``, how many
    thresholds lie below the bin (a slight undercount, never over). Quantising is then one
    look-up and a step or two up the thresholds, the same bytes as the power law without a
    ``pow`` per channel (which was a third of the shading pass).
    """
    thresholds = np.append(((np.arange(1, 256) - 0.5) / 255.0) ** gamma, np.inf).astype(np.float32)
    lower = (np.maximum(np.arange(GAMMA_BINS + 1) - 0.01, 0.0) / GAMMA_BINS) ** 2
    start = np.searchsorted(thresholds.astype(float), lower, side="right")
    return thresholds, np.minimum(start, 255).astype(np.uint8)


@_jit
def expose_value(value, normal_draw, read_variance, full_well, thresholds, start):
    """Shot and read noise on a linear value (``full_well <= 0``: no shot noise), then
    clip to [0, 1], gamma and 8-bit quantisation (the tables of :func:`gamma_tables`)."""
    variance = read_variance
    if full_well > 0:
        variance += max(value, _F0) / full_well
    value = min(max(value + np.sqrt(variance) * normal_draw, _F0), _F1)
    k = np.int64(start[np.int64(np.sqrt(value) * np.float32(GAMMA_BINS))])
    while thresholds[k] <= value:
        k += 1
    return np.uint8(k)


@_parallel
def expose_values(values, noisy, noise_key, quantiles, read_variance, full_well, thresholds, start):
    """:func:`expose_value` over a flat float32 array; value ``i`` takes draw ``i % 3`` of
    :func:`pixel_normals` of ``i // 3``, so an (H, W, 3) image gets the draws a render would."""
    out = np.empty(len(values), dtype=np.uint8)
    for i in nb.prange(len(values)):
        draw = _F0
        if noisy:
            draw = pixel_normals(quantiles, noise_key, i // 3)[i % 3]
        out[i] = expose_value(values[i], draw, read_variance, full_well, thresholds, start)
    return out


# ---------------------------------------------------------------------------------- frame


@_parallel
def world_rays(rays_cam, R_world_cam, origin):
    """(N, 6) float32 rays [origin, R @ direction] from (N, 3) camera-frame directions."""
    rays = np.empty((len(rays_cam), 6), dtype=np.float32)
    for i in nb.prange(len(rays_cam)):
        x, y, z = rays_cam[i, 0], rays_cam[i, 1], rays_cam[i, 2]
        for k in range(3):
            rays[i, k] = origin[k]
            rays[i, 3 + k] = R_world_cam[k, 0] * x + R_world_cam[k, 1] * y + R_world_cam[k, 2] * z
    return rays


class SurfaceTables(NamedTuple):
    """The merged meshes and per-surface look-up tables of a scene (index: surface; the
    meshes, then the analytic ground plane as the last one)."""

    vertices: np.ndarray  # (V, 3) float32, world frame, metres
    triangles: np.ndarray  # (T, 3) int64
    corner_normals: np.ndarray  # (T, 3, 3) float32, each triangle's three vertex normals
    uv: np.ndarray  # (V, 2) float32
    triangle_surface: np.ndarray  # (T,) int32
    albedo: np.ndarray  # (S, 3) float32, linear
    texture: np.ndarray  # (S,) int32 texture code
    scale: np.ndarray  # (S,) float32, metres (uv units for a checker on uv)
    strength: np.ndarray  # (S,) float32
    has_uv: np.ndarray  # (S,) bool, checker laid out on the mesh uv
    class_id: np.ndarray  # (S,) uint8
    instance_id: np.ndarray  # (S,) int32
    has_ground: bool
    ground_height: np.float32  # world z, metres
    ground_range: np.float32  # metres; the ground ends here
    grid: np.ndarray  # (256, 256) float32 noise lattice
    rotation: np.ndarray  # (3, 3) float32, turns texture space off the lattice axes


class Exposure(NamedTuple):
    """One view's camera, light and sensor parameters (world frame, metres, linear values)."""

    focal: np.float32  # pixels
    R_world_cam: np.ndarray  # (3, 3) float32
    flash_position: np.ndarray  # (3,) float32
    flash_power: np.float32
    sun: np.ndarray  # (3,) float32 unit vector towards the sun
    sun_intensity: np.float32
    sky_ambient: np.float32
    day_backdrop: bool
    sky_brightness: np.float32
    grass_brightness: np.float32
    noisy: bool  # False: no sensor noise
    noise_key: np.uint64  # seeds this view's counter-based noise draws
    quantiles: np.ndarray  # normal_quantiles()
    read_variance: np.float32
    full_well: np.float32  # 0: no shot noise
    thresholds: np.ndarray  # gamma_tables(gamma)
    start: np.ndarray  # gamma_tables(gamma)


@_parallel
def shade_frame(rays, pixel, t_hit, primitive, barycentric, scene, view, rgb, depth, class_map, instance_map, normals):
    """Shade every pixel of one view after its ray cast and write the output maps in place.

    ``rays`` (N, 6) and Open3D's ``t_hit`` (N,), ``primitive`` (N,) and ``barycentric``
    (N, 2) are per ray; ray ``i`` is flat pixel ``pixel[i]`` of the outputs ``rgb`` (N, 3)
    uint8, ``depth`` (N,) float32, ``class_map`` (N,) uint8, ``instance_map`` (N,) int32 and
    ``normals`` (N, 3) float32; its sensor noise is :func:`pixel_normals` of that pixel.
    """
    ground = len(scene.albedo) - 1
    for i in nb.prange(len(t_hit)):
        p = pixel[i]
        ox, oy, oz = rays[i, 0], rays[i, 1], rays[i, 2]
        dx, dy, dz = rays[i, 3], rays[i, 4], rays[i, 5]
        t = t_hit[i]
        surface = scene.triangle_surface[primitive[i]] if np.isfinite(t) else -1
        if scene.has_ground and dz != 0:
            t_ground = (scene.ground_height - oz) / dz
            # Past ground_range the flash adds nothing and the texture lattice would overflow.
            if t_ground > 0 and t_ground < t and t_ground < scene.ground_range:
                t, surface = t_ground, ground
        radiance = (_F0, _F0, _F0)
        if surface < 0:
            depth[p] = 0
            class_map[p], instance_map[p] = 0, 0
            normals[p, 0], normals[p, 1], normals[p, 2] = _F0, _F0, _F0
            if view.day_backdrop:
                radiance = _backdrop(scene.grid, dx, dy, dz, view.sky_brightness, view.grass_brightness)
        else:
            px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
            u = v = _F0
            if surface == ground:
                nx, ny, nz = _F0, _F0, _F1
            else:
                tri = primitive[i]
                bu, bv = barycentric[i, 0], barycentric[i, 1]
                nx, ny, nz = _blend(scene.corner_normals, tri, bu, bv)
                if nx * nx + ny * ny + nz * nz < np.float32(1e-12):  # vertex normals cancelled: flat face
                    nx, ny, nz = _face_normal(scene.vertices, scene.triangles, tri)
                if scene.has_uv[surface]:
                    u, v = _blend_uv(scene.uv, scene.triangles, tri, bu, bv)
            length = max(np.sqrt(nx * nx + ny * ny + nz * nz), np.float32(1e-20))
            nx, ny, nz = nx / length, ny / length, nz / length
            cos_view = (nx * dx + ny * dy + nz * dz) / np.sqrt(dx * dx + dy * dy + dz * dz)
            if cos_view > 0:  # turn the normal to face the camera
                nx, ny, nz = -nx, -ny, -nz
            # A pixel covers depth / f metres across the ray, stretched on surfaces seen edge-on.
            footprint = t / view.focal / max(abs(cos_view), np.float32(0.25))
            r, g, b = pattern_at(scene.grid, scene.rotation, scene.texture[surface], scene.scale[surface],
                                 scene.strength[surface], px, py, pz, u, v, scene.has_uv[surface], footprint)
            fx = view.flash_position[0] - px
            fy = view.flash_position[1] - py
            fz = view.flash_position[2] - pz
            distance_sq = fx * fx + fy * fy + fz * fz
            cos_flash = (nx * fx + ny * fy + nz * fz) / max(np.sqrt(distance_sq), np.float32(1e-9))
            # Flash: power * cos / d^2; sun: Lambertian, no shadows; sky: the same from everywhere.
            irradiance = view.flash_power * max(cos_flash, _F0) / max(distance_sq, np.float32(1e-6))
            cos_sun = nx * view.sun[0] + ny * view.sun[1] + nz * view.sun[2]
            irradiance += view.sun_intensity * max(cos_sun, _F0) + view.sky_ambient
            # Scalar look-ups only in this loop: an array view per pixel (``albedo[surface]``)
            # costs a reference count update that the threads contend for.
            radiance = (
                min(max(r * scene.albedo[surface, 0], _F0), _F1) * irradiance,
                min(max(g * scene.albedo[surface, 1], _F0), _F1) * irradiance,
                min(max(b * scene.albedo[surface, 2], _F0), _F1) * irradiance,
            )
            depth[p] = t
            class_map[p], instance_map[p] = scene.class_id[surface], scene.instance_id[surface]
            for k in range(3):  # camera frame: R^T n
                normals[p, k] = nx * view.R_world_cam[0, k] + ny * view.R_world_cam[1, k] + nz * view.R_world_cam[2, k]
        draws = (_F0, _F0, _F0)
        if view.noisy:
            draws = pixel_normals(view.quantiles, view.noise_key, p)
        for k in range(3):
            rgb[p, k] = expose_value(radiance[k], draws[k], view.read_variance, view.full_well,
                                     view.thresholds, view.start)


@_jit
def _blend(corner_normals, tri, bu, bv):
    # Open3D's primitive_uvs (u, v) weight the triangle's 2nd and 3rd vertices.
    w = _F1 - bu - bv
    c = corner_normals
    return (
        c[tri, 0, 0] * w + c[tri, 1, 0] * bu + c[tri, 2, 0] * bv,
        c[tri, 0, 1] * w + c[tri, 1, 1] * bu + c[tri, 2, 1] * bv,
        c[tri, 0, 2] * w + c[tri, 1, 2] * bu + c[tri, 2, 2] * bv,
    )


@_jit
def _blend_uv(uv, triangles, tri, bu, bv):
    a, b, c = triangles[tri, 0], triangles[tri, 1], triangles[tri, 2]
    w = _F1 - bu - bv
    return uv[a, 0] * w + uv[b, 0] * bu + uv[c, 0] * bv, uv[a, 1] * w + uv[b, 1] * bu + uv[c, 1] * bv


@_jit
def _face_normal(vertices, triangles, tri):
    a, b, c = triangles[tri, 0], triangles[tri, 1], triangles[tri, 2]
    e1x, e1y, e1z = vertices[b, 0] - vertices[a, 0], vertices[b, 1] - vertices[a, 1], vertices[b, 2] - vertices[a, 2]
    e2x, e2y, e2z = vertices[c, 0] - vertices[a, 0], vertices[c, 1] - vertices[a, 1], vertices[c, 2] - vertices[a, 2]
    return e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x


@_jit
def _backdrop(grid, dx, dy, dz, sky_brightness, grass_brightness):
    """Far-field backdrop for a ray that hits nothing: sky above the horizon, grass below."""
    norm = np.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / norm, dy / norm, dz / norm
    if uz > 0:
        sky = sky_brightness * (np.float32(0.75) + np.float32(0.25) * uz)
        return sky * _SKY_TINT[0], sky * _SKY_TINT[1], sky * _SKY_TINT[2]
    f = np.float32(300.0)
    grass = grass_brightness * (_F1 + np.float32(0.4) * value_noise_at(grid, ux * f, uy * f, uz * f, 2, 9, np.float32(-1.0)))
    return grass * _GRASS_TINT[0], grass * _GRASS_TINT[1], grass * _GRASS_TINT[2]
