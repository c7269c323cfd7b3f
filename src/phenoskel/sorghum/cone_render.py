"""Cone renders of a coloured point cloud: the beta patches of the alpha-beta metric (Sec. 3.4).

"A cone (blue) reaching out from the render origin selects only the points around the chosen
seed" (Fig. 3.10b). The render origin is the camera centre of the view at its registered pose,
the cone's axis the ray through the seed's pixel. A point lies inside the cone exactly when it
projects within the cone's radius (pixels) of the seed's pixel, so :func:`cone_points` gathers
the points of all of a view's cones in one compiled pass over the cloud, and
:func:`render_cone` draws each cone's points into the view's pixel grid round the seed.

Drawing is point splatting with a soft z-buffer (:func:`render_cone`). Pixels no point reaches
stay black, the colour of the lab's background. :func:`cloud_spacing` estimates a cloud's point
spacing, from which :func:`splat_radius_for` sizes splats so that a surface sampled at that
spacing leaves no holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from phenoskel.geometry import invert_pose
from phenoskel.render.shading import _jit, _parallel


@dataclass(frozen=True)
class ConePoints:
    """The cloud points inside one cone: ``uv`` (M, 2) their pixels in the view (u along
    columns), ``depth`` (M,) camera z in metres, ``index`` (M,) their rows in the cloud."""

    uv: np.ndarray
    depth: np.ndarray
    index: np.ndarray


def cone_points(
    points: np.ndarray,
    camera_matrix: np.ndarray,
    T_world_cam: np.ndarray,
    centres: np.ndarray,
    reach: float,
    *,
    near: float = 1e-6,
) -> list[ConePoints]:
    """The points of the cloud inside the cone from a view's camera through each pixel circle.

    A point is inside the cone of centre (u, v) when it lies in front of the camera and projects
    within ``reach`` pixels of (u, v). One compiled parallel pass over the cloud tests every
    cone, so a view costs about the same for one cone or many.

    Parameters
    ----------
    points : (N, 3) float array
        World frame, metres.
    camera_matrix : (3, 3) array
        ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels (no distortion).
    T_world_cam : (4, 4) array
        World-from-camera pose of the view.
    centres : (C, 2) array
        The cones' pixel centres (u, v).
    reach : float
        The cones' radius in pixels.
    near : float
        Points with camera z at or below this (metres) are never inside.

    Returns
    -------
    list of ConePoints
        One per centre.

    Examples
    --------
    >>> K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    >>> cones = cone_points(np.array([[0.0, 0, 1], [0, 0, -1], [0.1, 0, 1]]), K, np.eye(4),
    ...                     np.array([[50.0, 40.0], [60.0, 40.0]]), 2.0)
    >>> cones[0].uv.tolist(), cones[0].index.tolist(), cones[1].index.tolist()
    ([[50.0, 40.0]], [0], [2])
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    K = np.asarray(camera_matrix, dtype=np.float64)
    T = invert_pose(T_world_cam)
    R, t = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
    centres = np.ascontiguousarray(np.asarray(centres, dtype=np.float64).reshape(-1, 2))
    cones: list[ConePoints] = []
    for first in range(0, len(centres), 64):  # one bit per cone in a 64-bit mask
        group = np.ascontiguousarray(centres[first: first + 64])
        args = (R, t, K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2])
        member = _membership(points, *args, float(near), group, float(reach))
        start, index, uv, depth = _gather(points, *args, member, len(group))
        cones += [ConePoints(uv[a:b], depth[a:b], index[a:b]) for a, b in zip(start[:-1], start[1:])]
    return cones


@_parallel
def _membership(points, R, t, fx, skew, cx, fy, cy, near, centres, reach):
    """(N,) uint64: bit k set when the point lies in front of the camera within ``reach`` px
    of centre k."""
    n = points.shape[0]
    member = np.zeros(n, np.uint64)
    reach2 = reach * reach
    one = np.uint64(1)
    # the cones' bounding box in pixels: most points fall outside it after a few operations
    umin, umax = centres[:, 0].min() - reach, centres[:, 0].max() + reach
    vmin, vmax = centres[:, 1].min() - reach, centres[:, 1].max() + reach
    for i in nb.prange(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        zc = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
        if zc <= near:
            continue
        xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
        yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
        inv = 1.0 / zc
        u = (fx * xc + skew * yc) * inv + cx
        if u < umin or u > umax:
            continue
        v = fy * yc * inv + cy
        if v < vmin or v > vmax:
            continue
        bits = np.uint64(0)
        for k in range(centres.shape[0]):
            du, dv = u - centres[k, 0], v - centres[k, 1]
            if du * du + dv * dv <= reach2:
                bits |= one << np.uint64(k)
        member[i] = bits
    return member


@_jit
def _gather(points, R, t, fx, skew, cx, fy, cy, member, cones):
    """The points of each cone, cone after cone: ``start`` (cones + 1,) and per entry the
    point's index, pixel (u, v) and depth."""
    one = np.uint64(1)
    count = np.zeros(cones + 1, np.int64)
    for i in range(len(member)):
        if member[i]:
            for k in range(cones):
                if (member[i] >> np.uint64(k)) & one:
                    count[k + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    index = np.empty(start[-1], np.int64)
    uv = np.empty((start[-1], 2))
    depth = np.empty(start[-1])
    for i in range(len(member)):
        if member[i]:
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
            yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
            zc = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
            for k in range(cones):
                if (member[i] >> np.uint64(k)) & one:
                    j = fill[k]
                    fill[k] += 1
                    index[j] = i
                    uv[j, 0] = (fx * xc + skew * yc) / zc + cx
                    uv[j, 1] = fy * yc / zc + cy
                    depth[j] = zc
    return start, index, uv, depth


def render_cone(
    cone: ConePoints,
    colours: np.ndarray,
    *,
    centre: tuple[int, int],
    half_size: int,
    splat_radius: float = 1.0,
    blend_depth: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a cone's points into the (2 h + 1)-pixel square patch round ``centre``.

    Each point covers the pixels within ``splat_radius`` of its projection. A pixel's front
    surface starts at its nearest covering point; the pixel takes the mean colour of the
    front-surface points (at most ``blend_depth`` behind the nearest) that project into the
    pixel itself or, where none does, of the front-surface splats of neighbouring points. This
    soft z-buffer blends the copies of one surface that several views put into the cloud, each
    with its own depth error and flash shading, instead of letting them fight; splats close
    holes without blurring pixels that have points of their own; what lies behind stays hidden.

    Parameters
    ----------
    cone : ConePoints
        The points to draw (:func:`cone_points`); those outside the patch are ignored.
    colours : (N, C) float array
        Colours of the whole cloud (indexed by ``cone.index``).
    centre : (u, v) ints
        Pixel at the patch's centre (column, row).
    half_size : int
        h: the patch spans ``u - h .. u + h`` and ``v - h .. v + h``.
    splat_radius : float
        Pixels.
    blend_depth : float
        Metres.

    Returns
    -------
    patch : (2 h + 1, 2 h + 1, C) float array
        Blended colours, zero (black) where no point reaches.
    covered : (2 h + 1, 2 h + 1) bool array
        Pixels some point reached.

    Examples
    --------
    >>> K = np.array([[100.0, 0, 5], [0, 100.0, 5], [0, 0, 1]])
    >>> points = np.array([[0.0, 0, 1], [0.0, 0, 1.0005], [0.0, 0, 2]])
    >>> cone = cone_points(points, K, np.eye(4), np.array([[5.0, 5.0]]), 3.0)[0]
    >>> colours = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    >>> patch, covered = render_cone(cone, colours, centre=(5, 5), half_size=2, splat_radius=0)
    >>> patch[2, 2].tolist(), int(covered.sum())
    ([0.5, 0.5, 0.0], 1)
    """
    size = 2 * half_size + 1
    channels = colours.shape[1]
    if len(cone.index) == 0:
        return np.zeros((size, size, channels)), np.zeros((size, size), dtype=bool)
    u0, v0 = centre[0] - half_size, centre[1] - half_size
    patch, covered = _splat(np.ascontiguousarray(cone.uv), float(u0), float(v0), cone.depth, cone.index,
                            np.ascontiguousarray(colours), splat_offsets(splat_radius), size, float(blend_depth))
    return patch.reshape(size, size, channels), covered.reshape(size, size)


@_jit
def _splat(uv, u0, v0, z, index, colour, offsets, size, blend_depth):
    """Soft z-buffer of point splats into a size x size patch (see :func:`render_cone`)."""
    n, channels = len(z), colour.shape[1]
    front = np.full(size * size, np.inf)
    col = np.empty(n, np.int64)
    row = np.empty(n, np.int64)
    for i in range(n):
        col[i], row[i] = int(np.floor(uv[i, 0] - u0 + 0.5)), int(np.floor(uv[i, 1] - v0 + 0.5))
        for k in range(len(offsets)):
            c, r = col[i] + offsets[k, 0], row[i] + offsets[k, 1]
            if c >= 0 and r >= 0 and c < size and r < size and z[i] < front[r * size + c]:
                front[r * size + c] = z[i]
    # within the front surface, points projecting into the pixel itself (own) win over the
    # neighbours' splats, which only close holes: splats do not blur pixels that have points
    own = np.zeros((size * size, channels + 1))
    near = np.zeros((size * size, channels + 1))
    for i in range(n):
        for k in range(len(offsets)):
            c, r = col[i] + offsets[k, 0], row[i] + offsets[k, 1]
            if c < 0 or r < 0 or c >= size or r >= size:
                continue
            p = r * size + c
            if z[i] > front[p] + blend_depth:
                continue
            target = own if offsets[k, 0] == 0 and offsets[k, 1] == 0 else near
            for ch in range(channels):
                target[p, ch] += colour[index[i], ch]
            target[p, channels] += 1.0
    patch = np.zeros((size * size, channels))
    covered = np.zeros(size * size, np.bool_)
    for p in range(size * size):
        acc = own if own[p, channels] > 0 else near
        if acc[p, channels] > 0:
            covered[p] = True
            for ch in range(channels):
                patch[p, ch] = acc[p, ch] / acc[p, channels]
    return patch, covered


def splat_offsets(radius: float) -> np.ndarray:
    """(M, 2) integer pixel offsets (du, dv) within ``radius`` of 0; just (0, 0) below 1."""
    r = int(np.floor(max(radius, 0.0)))
    du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    keep = du * du + dv * dv <= radius * radius + 1e-9
    keep[r, r] = True
    return np.stack([du[keep], dv[keep]], axis=1)


def splat_radius_for(spacing: float, focal: float, depth: float, *, largest: float = 4.0) -> float:
    """Splat radius (pixels) that closes the gaps of a surface sampled every ``spacing`` metres,
    seen face-on at ``depth`` metres by a camera of focal length ``focal`` pixels: 0.75 of the
    projected spacing (a square grid's half diagonal, 0.71, with a margin), at most ``largest``."""
    if not depth > 0:
        return 0.0
    return float(min(largest, 0.75 * focal * spacing / depth))


def cloud_spacing(points: np.ndarray, *, samples: int = 2000, seed: int = 0) -> float:
    """Median distance from a point to its nearest neighbour (metres), over up to ``samples``
    points drawn with a fixed seed; 0 for fewer than two points.

    Examples
    --------
    >>> grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3) * 0.001
    >>> round(cloud_spacing(grid), 6)
    0.001
    """
    points = np.asarray(points, dtype=float)
    if len(points) < 2:
        return 0.0
    rng = np.random.default_rng(seed)
    probe = points[rng.choice(len(points), size=min(samples, len(points)), replace=False)]
    distance, _ = cKDTree(points).query(probe, k=2)
    return float(np.median(distance[:, 1]))
