"""Skeleton radii from the width of the cane masks (ours, beyond the thesis's radius step).

The thesis fits each segment's radius to its points' distances from the line (Sec. 5.3.2).
On a stereo cloud that distance is mostly depth noise: SGBM's 2 mm-and-more scatter along
the viewing ray is as large as a cane's 2-4 mm radius, and the fitted radii come out
40-70 % too wide. The image measures the width directly: a cane of radius r at depth z is
2 r fx / z pixels wide in its mask, whatever the depth noise. For every segment and every
view that sees it (its midpoint projects into the image, in front of the camera, onto a mask
pixel whose stereo depth agrees with the segment's within ``depth_tolerance``), the mask is
read along the image normal of the projected segment at a few points, the run of mask
pixels through the centre is its width, and the segment's radius is the median over views
and points. Segments no view measures keep the radius they had.
"""

from __future__ import annotations

import numpy as np

from phenoskel.geometry import project_points


def mask_radii(
    start: np.ndarray,
    end: np.ndarray,
    views,
    *,
    points_per_segment: int = 5,
    max_half_width_px: float = 10.0,
    step_px: float = 0.25,
    depth_tolerance: float = 0.03,
    width_bias_px: float = 0.0,
) -> np.ndarray:
    """Radius of every segment from the widths of the masks, metres; NaN where none measured.

    Parameters
    ----------
    start, end : (S, 3) float
        Segment ends, world frame.
    views : sequence of phenoskel.skeleton.bridge.MaskView
        Camera, world-from-camera pose, cane mask (not widened) and stereo depth per view.
    points_per_segment : int
        Points along each segment (evenly inside it) where the width is read.
    max_half_width_px : float
        How far from the centre the normal is read; wider runs (a cane along the normal, a
        blob) are not widths and are left out.
    step_px : float
        Sampling step along the normal: the width is the number of samples on the mask times
        this step.
    depth_tolerance : float
        The stereo depth at the centre pixel must lie this close to the segment's depth (the
        mask pixel is this cane's, not one in front of it); NaN depth is accepted.
    width_bias_px : float
        Subtracted from every measured width (at least half a pixel is kept): how much wider
        the masks are than the canes, a property of the segmentation model.

    Examples
    --------
    A camera 1 m in front of a segment whose mask is 6 px wide: radius 3 px * z / fx.

    >>> from phenoskel.geometry import PinholeCamera, look_at
    >>> from phenoskel.skeleton.bridge import MaskView
    >>> camera = PinholeCamera.from_fov(width=200, height=100, hfov_deg=60)
    >>> pose = look_at([0.0, -1.0, 0.0], [0.0, 0.0, 0.0])
    >>> mask = np.zeros((100, 200), bool); mask[47:53, :] = True
    >>> r = mask_radii(np.array([[-0.1, 0, 0]]), np.array([[0.1, 0, 0]]), [MaskView(camera, pose, mask)])
    >>> round(float(r[0] * camera.fx / 1.0), 2)
    3.0
    """
    start = np.asarray(start, dtype=float).reshape(-1, 3)
    end = np.asarray(end, dtype=float).reshape(-1, 3)
    if start.shape != end.shape:
        raise ValueError(f"mask_radii: {len(start)} segment starts but {len(end)} ends")
    if points_per_segment < 1 or step_px <= 0 or max_half_width_px <= step_px:
        raise ValueError("mask_radii: need points_per_segment >= 1 and 0 < step_px < max_half_width_px")
    n = len(start)
    t = (np.arange(points_per_segment) + 0.5) / points_per_segment
    owner = np.repeat(np.arange(n), points_per_segment)
    centres = start[owner] + np.tile(t, n)[:, None] * (end - start)[owner]
    offsets = np.arange(-max_half_width_px, max_half_width_px + step_px / 2, step_px)
    radii = [[] for _ in range(n)]
    for view in views:
        samples, seg = _widths(view, start, end, centres, owner, offsets, step_px, depth_tolerance, width_bias_px)
        for s, r in zip(seg.tolist(), samples.tolist()):
            radii[s].append(r)
    return np.array([np.median(r) if r else np.nan for r in radii])


def _widths(view, start, end, centres, owner, offsets, step_px, depth_tolerance, width_bias_px=0.0):
    """Radii (metres) measured in one view, with the segment each belongs to."""
    mask = np.asarray(view.mask, dtype=bool)
    h, w = mask.shape
    uv, z = project_points(view.camera, view.pose, centres)
    uv_a, _ = project_points(view.camera, view.pose, start[owner])
    uv_b, _ = project_points(view.camera, view.pose, end[owner])
    direction = uv_b - uv_a
    norm = np.linalg.norm(direction, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = view.camera.in_image(uv) & (z > 0) & (norm > 1.0)
        normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1) / norm[:, None]
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return np.empty(0), np.empty(0, np.int64)
    cols = np.rint(uv[idx, 0]).astype(np.int64)
    rows = np.rint(uv[idx, 1]).astype(np.int64)
    on = mask[rows, cols]
    if view.depth is not None:
        measured = np.asarray(view.depth)[rows, cols]
        with np.errstate(invalid="ignore"):
            on &= ~(np.abs(measured - z[idx]) > depth_tolerance)
    idx = idx[on]
    line = uv[idx, None, :] + offsets[None, :, None] * normal[idx, None, :]
    c = np.rint(line[..., 0]).astype(np.int64)
    r = np.rint(line[..., 1]).astype(np.int64)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    hit = np.zeros(c.shape, dtype=bool)
    hit[inside] = mask[r[inside], c[inside]]
    # The run of mask samples through the centre: stop at the first miss on either side.
    centre = len(offsets) // 2
    right = np.cumprod(hit[:, centre:], axis=1).sum(axis=1)
    left = np.cumprod(hit[:, centre::-1], axis=1).sum(axis=1)
    run = right + left - 1
    closed = (right < len(offsets) - centre) & (left < centre + 1)  # the run ends inside the window
    width_px = np.maximum(run[closed] * step_px - width_bias_px, 0.5)
    fx = view.camera.fx
    return width_px * z[idx[closed]] / fx / 2.0, owner[idx[closed]]
