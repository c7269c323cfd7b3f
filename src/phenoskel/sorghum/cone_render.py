"""Cone renders of a coloured point cloud: the beta patches of the alpha-beta metric (Sec. 3.4).

"A cone (blue) reaching out from the render origin selects only the points around the chosen
seed" (Fig. 3.10b). The render origin is the camera centre of the view at its registered pose;
the cone's axis is the ray through the seed's pixel, its opening the patch's circumscribed
circle. A point lies inside the cone exactly when it projects into that circle, so the cloud is
projected into the view once (:func:`project_cloud`) and each seed's cone is a distance test in
pixels (:func:`render_cone`).

The selected points are splatted into a square patch with a z-buffer: each point colours the
pixels within ``splat_radius`` of its projection, and the nearest point wins. Pixels no point
reaches stay black, the colour of the lab's background. :func:`cloud_spacing` estimates the
cloud's point spacing, from which :func:`splat_radius_for` sizes splats so that a surface
sampled at that spacing leaves no holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from phenoskel.geometry import invert_pose
from phenoskel.render.shading import _jit, _parallel


@dataclass(frozen=True)
class ViewProjection:
    """Cloud points projected into one view: ``uv`` (M, 2) pixels (u along columns), ``depth``
    (M,) camera z in metres and ``index`` (M,) of the points in the cloud; sorted by u."""

    uv: np.ndarray
    depth: np.ndarray
    index: np.ndarray


def project_cloud(
    points: np.ndarray,
    camera_matrix: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    marked: np.ndarray | None = None,
    depth_window: float | None = None,
    near: float = 1e-6,
) -> ViewProjection:
    """Project world points into a pinhole view (no distortion), keeping those in front of it.

    Parameters
    ----------
    points : (N, 3) float array
        World frame, metres.
    camera_matrix : (3, 3) array
        ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    T_world_cam : (4, 4) array
        World-from-camera pose of the view.
    marked : (H, W) bool array, optional
        Keep only the points whose nearest pixel is marked (the patches about to be rendered):
        one compiled pass over the cloud, without (N, 2) temporaries.
    depth_window : float, optional
        With ``marked``: also drop the points lying more than this (metres) behind the nearest
        point projecting to the same pixel (the far side of the panicle, which no render of
        this view can show), so that the cones hold little more than the visible surface.
    near : float
        Points with camera z at or below this (metres) are dropped.

    Returns
    -------
    ViewProjection

    Examples
    --------
    >>> K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    >>> p = project_cloud(np.array([[0.0, 0, 1], [0, 0, -1]]), K, np.eye(4))
    >>> p.uv.tolist(), p.index.tolist()
    ([[50.0, 40.0]], [0])
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    K = np.asarray(camera_matrix, dtype=np.float64)
    T = invert_pose(T_world_cam)
    R, t = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
    if marked is None:
        if depth_window is not None:
            raise ValueError("project_cloud: depth_window needs the marked pixels (their image size)")
        marked = np.ones((1, 1), dtype=np.bool_)
        everywhere = True
    else:
        marked = np.ascontiguousarray(marked, dtype=np.bool_)
        everywhere = False
    keep = _select(points, R, t, K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2], float(near), marked, everywhere)
    index = np.flatnonzero(keep)
    cam = np.einsum("ij,nj->ni", R, points[index]) + t
    z = cam[:, 2]
    uv = np.empty((len(index), 2))
    uv[:, 0] = (K[0, 0] * cam[:, 0] + K[0, 1] * cam[:, 1]) / z + K[0, 2]
    uv[:, 1] = K[1, 1] * cam[:, 1] / z + K[1, 2]
    if depth_window is not None and len(index):
        front = _front_points(uv, z, marked.shape[0], marked.shape[1], float(depth_window))
        uv, z, index = uv[front], z[front], index[front]
    order = np.argsort(uv[:, 0], kind="stable")  # by column: a cone's points are one slice
    return ViewProjection(uv[order], z[order], index[order])


@_jit
def _front_points(uv, z, height, width, window):
    """(M,) bool: no point on the same (nearest) pixel lies more than ``window`` nearer."""
    n = len(z)
    pixel = np.full(n, -1, np.int64)
    nearest = np.full(height * width, np.inf)
    for i in range(n):
        col, row = np.floor(uv[i, 0] + 0.5), np.floor(uv[i, 1] + 0.5)
        if col >= 0 and row >= 0 and col < width and row < height:
            pixel[i] = int(row) * width + int(col)
            nearest[pixel[i]] = min(nearest[pixel[i]], z[i])
    keep = np.ones(n, np.bool_)
    for i in range(n):
        if pixel[i] >= 0 and z[i] > nearest[pixel[i]] + window:
            keep[i] = False
    return keep


@_parallel
def _select(points, R, t, fx, skew, cx, fy, cy, near, marked, everywhere):
    """(N,) bool: in front of the camera and, unless ``everywhere``, on a marked pixel."""
    n = points.shape[0]
    height, width = marked.shape
    keep = np.zeros(n, np.bool_)
    for i in nb.prange(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        zc = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
        if zc <= near:
            continue
        if everywhere:
            keep[i] = True
            continue
        xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
        yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
        col = np.floor((fx * xc + skew * yc) / zc + cx + 0.5)
        row = np.floor(fy * yc / zc + cy + 0.5)
        if col >= 0 and row >= 0 and col < width and row < height:
            keep[i] = marked[int(row), int(col)]
    return keep


def mark_patches(shape: tuple[int, int], centres: np.ndarray, reach: float) -> np.ndarray:
    """(H, W) bool image marking the squares of half-side ``reach`` px round (u, v) ``centres``."""
    marked = np.zeros(shape, dtype=bool)
    r = int(np.ceil(reach))
    for u, v in np.rint(np.asarray(centres, dtype=float).reshape(-1, 2)).astype(int):
        marked[max(0, v - r): max(0, v + r + 1), max(0, u - r): max(0, u + r + 1)] = True
    return marked


def cone_reach(half_size: int, splat_radius: float) -> float:
    """Radius (px) of the cone's circle round a patch's centre: the circle circumscribing the
    (2 h + 1)-pixel square, widened by a splat and the rounding of a projection to a pixel."""
    return half_size * np.sqrt(2.0) + max(splat_radius, 0.0) + 1.0


def render_cone(
    projection: ViewProjection,
    colours: np.ndarray,
    *,
    centre: tuple[int, int],
    half_size: int,
    splat_radius: float = 1.0,
    blend_depth: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """Render the points of the cone through a patch into that (2 h + 1)-pixel square patch.

    Each point covers the pixels within ``splat_radius`` of its projection. A pixel takes the
    mean colour of the points covering it that lie within ``blend_depth`` of the nearest of
    them (a soft z-buffer: the copies of one surface that several views put into the cloud,
    each with its own depth error and flash shading, blend instead of fighting; the surfaces
    behind stay hidden).

    Parameters
    ----------
    projection : ViewProjection
        The cloud in the view (:func:`project_cloud`).
    colours : (N, C) float array
        Colours of the whole cloud (indexed by ``projection.index``).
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
    >>> proj = project_cloud(np.array([[0.0, 0, 1], [0.0, 0, 1.0005], [0.0, 0, 2]]), K, np.eye(4))
    >>> colours = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    >>> patch, covered = render_cone(proj, colours, centre=(5, 5), half_size=2, splat_radius=0)
    >>> patch[2, 2].tolist(), int(covered.sum())
    ([0.5, 0.5, 0.0], 1)
    """
    size = 2 * half_size + 1
    u0, v0 = centre[0] - half_size, centre[1] - half_size
    reach = cone_reach(half_size, splat_radius)
    lo, hi = np.searchsorted(projection.uv[:, 0], [centre[0] - reach, centre[0] + reach])
    du = projection.uv[lo:hi, 0] - centre[0]
    dv = projection.uv[lo:hi, 1] - centre[1]
    pick = lo + np.flatnonzero(du * du + dv * dv <= reach * reach)
    channels = colours.shape[1]
    if len(pick) == 0:
        return np.zeros((size, size, channels)), np.zeros((size, size), dtype=bool)
    offsets = splat_offsets(splat_radius)
    src = projection.index[pick]
    patch, covered = _splat(projection.uv[pick, 0] - u0, projection.uv[pick, 1] - v0, projection.depth[pick],
                            np.ascontiguousarray(colours[src], dtype=np.float64), offsets, size, float(blend_depth))
    return patch.reshape(size, size, channels), covered.reshape(size, size)


@_jit
def _splat(u, v, z, colour, offsets, size, blend_depth):
    """Soft z-buffer of point splats into a size x size patch (see :func:`render_cone`)."""
    n, channels = colour.shape
    front = np.full(size * size, np.inf)
    col = np.empty(n, np.int64)
    row = np.empty(n, np.int64)
    for i in range(n):
        col[i], row[i] = int(np.floor(u[i] + 0.5)), int(np.floor(v[i] + 0.5))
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
                target[p, ch] += colour[i, ch]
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
