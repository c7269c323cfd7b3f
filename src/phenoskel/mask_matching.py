"""Matching along the cane mask: disparity for the cane pixels that SGBM leaves without one.

SGBM (:mod:`phenoskel.stereo`) aggregates its matching costs along paths through the whole
image, so a cane 1-4 px wide in front of a far or empty background takes the background's
disparity or fails the uniqueness, speckle and left-right tests. The class map still shows
where the cane is (Sec. 4.3). Every left pixel of the mask that has no valid disparity is
matched on its own: the zero-mean normalised cross-correlation (ZNCC) of its small window
with the right image's windows along the same row (the epipolar line of a rectified pair),
over the whole disparity range. The match is kept when the best correlation is high, beats
every other disparity more than 1 px away by a margin (a cane parallel to the rows, or two
canes on one row, is ambiguous and left out) and both windows have contrast. The sub-pixel
disparity is the vertex of the parabola through the best correlation and its two neighbours.
No smoothness term: the window is the only support, so a thin cane is not pulled to its
background's depth. A new match is then kept only in a region of mask pixels (SGBM's and the
new ones) whose disparities step by at most ``region_step`` px from pixel to pixel and that
holds at least ``min_region`` pixels: a cane is a run of pixels at one depth, a lone wrong
match is not (ours).

Examples
--------
A bright 2 px cane on black, 12 px to the left in the right image, whose disparity SGBM
missed:

>>> left = np.zeros((40, 60), np.uint8); left[:, 30:32] = 200
>>> right = np.roll(left, -12, axis=1)
>>> disparity, valid = np.zeros((40, 60), np.float32), np.zeros((40, 60), bool)
>>> filled, ok = match_along_mask(left, right, disparity, valid, left > 0, min_disparity=4, max_disparity=20)
>>> bool(ok[5:35, 30:32].all()), float(np.median(filled[ok]))
(True, 12.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from phenoskel.stereo import _as_grey


@dataclass(frozen=True)
class MaskMatchConfig:
    """Settings of :func:`match_along_mask` (ours; chosen on generated 612 x 512 vines).

    Parameters
    ----------
    window : int
        Odd side of the square correlation window, pixels. 5 (default): 3 matched more cane
        pixels but put fewer of the new points within 1 cm of a cane (0.87 against 0.90),
        7 matched fewer.
    min_correlation : float
        Smallest ZNCC of a kept match. 0.8 (default); 0.7 adds 1 % of the visible centreline
        and as many points more than 1 cm from any cane.
    uniqueness : float
        The best ZNCC must beat the best one more than 1 px of disparity away by this much.
        0.15 (default): as much coverage as 0.05 with fewer points off the canes.
    min_contrast : float
        Smallest standard deviation of the grey levels in each window (left and right); flat
        windows (unlit background) carry no match.
    min_region, region_step : int, float
        A new match is kept when it lies in a region of at least ``min_region`` mask pixels
        with a disparity whose neighbours differ by at most ``region_step`` px (OpenCV's
        speckle filter, on the mask only); 0 keeps every match. 10 px and 1 px (default): on a
        tuning vine 60 % of the new matches stay, the share of the visible centreline covered
        drops from 0.777 to 0.765 and the share of all cane points within 1 cm of a cane goes
        back to what it was without the new matches (0.838 against 0.836; 0.826 keeping all).
    """

    window: int = 5
    min_correlation: float = 0.8
    uniqueness: float = 0.15
    min_contrast: float = 4.0
    min_region: int = 10
    region_step: float = 1.0

    def __post_init__(self) -> None:
        if self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"MaskMatchConfig: window must be odd and >= 3, got {self.window}")
        if not -1.0 <= self.min_correlation <= 1.0:
            raise ValueError(f"MaskMatchConfig: min_correlation must be in [-1, 1], got {self.min_correlation}")
        if self.uniqueness < 0 or self.min_contrast < 0:
            raise ValueError("MaskMatchConfig: uniqueness and min_contrast must be >= 0")
        if self.min_region < 0 or self.region_step <= 0:
            raise ValueError(f"MaskMatchConfig: min_region must be >= 0 and region_step > 0, got {self.min_region}, {self.region_step}")


def match_along_mask(
    left: np.ndarray,
    right: np.ndarray,
    disparity: np.ndarray,
    valid: np.ndarray,
    mask: np.ndarray,
    *,
    min_disparity: int,
    max_disparity: int,
    config: MaskMatchConfig = MaskMatchConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Disparities for the ``mask`` pixels that have none, matched along their image row.

    Parameters
    ----------
    left, right : (H, W) grey or (H, W, 3) RGB uint8 arrays
        The rectified pair the disparity was computed on.
    disparity : (H, W) float array, pixels
    valid : (H, W) bool array
        SGBM's result; valid pixels are kept as they are.
    mask : (H, W) bool array
        The left image's cane pixels.
    min_disparity, max_disparity : int
        Disparity range searched, pixels, both included (the SGBM range:
        ``min_disparity`` to ``min_disparity + num_disparities - 1``).
    config : MaskMatchConfig

    Returns
    -------
    disparity : (H, W) float32
        With the new matches filled in.
    valid : (H, W) bool
        ``valid`` or a new match.
    """
    left_grey, right_grey = _as_grey(left, "left"), _as_grey(right, "right")
    disparity = np.asarray(disparity, dtype=np.float32)
    valid = np.asarray(valid)
    mask = np.asarray(mask)
    shape = left_grey.shape
    if right_grey.shape != shape or disparity.shape != shape or valid.shape != shape or mask.shape != shape:
        raise ValueError(f"match_along_mask: left, right, disparity, valid and mask must all be {shape}, got "
                         f"{right_grey.shape}, {disparity.shape}, {valid.shape}, {mask.shape}")
    if valid.dtype != bool or mask.dtype != bool:
        raise ValueError(f"match_along_mask: valid and mask must be bool arrays, got {valid.dtype} and {mask.dtype}")
    if not 0 <= min_disparity <= max_disparity:
        raise ValueError(f"match_along_mask: need 0 <= min_disparity <= max_disparity, got {min_disparity}, {max_disparity}")
    out_disparity, out_valid = disparity.copy(), valid.copy()
    rows, cols = np.nonzero(mask & ~valid)
    if len(rows) == 0 or max_disparity - min_disparity < 2:
        return out_disparity, out_valid
    found, value = _match(left_grey, right_grey, rows, cols, int(min_disparity), int(max_disparity), config)
    out_disparity[rows[found], cols[found]] = value[found]
    out_valid[rows[found], cols[found]] = True
    if config.min_region > 0:
        lone = _small_regions(out_disparity, out_valid & mask, config) & ~valid
        out_valid &= ~lone
        out_disparity[lone] = 0.0
    return out_disparity, out_valid


def _small_regions(disparity: np.ndarray, keep: np.ndarray, config: MaskMatchConfig) -> np.ndarray:
    """Pixels of ``keep`` in regions smaller than ``min_region`` (disparity steps <= ``region_step``)."""
    # filterSpeckles works on 16-bit fixed point; disparity 0 marks "no disparity" and is never a region.
    fixed = np.where(keep, np.round(disparity * 16.0) + 16, 0).astype(np.int16)
    cv2.filterSpeckles(fixed, 0, config.min_region, int(round(config.region_step * 16)))
    return keep & (fixed == 0)


def _match(left: np.ndarray, right: np.ndarray, rows: np.ndarray, cols: np.ndarray, d_min: int, d_max: int,
           config: MaskMatchConfig) -> tuple[np.ndarray, np.ndarray]:
    """(found, disparity) per target pixel: ZNCC over the range, uniqueness, parabola vertex."""
    r = config.window // 2
    area = float(config.window**2)
    left_f, right_f = left.astype(np.float32), right.astype(np.float32)
    # The right windows' means and spreads at every pixel: only the cross term needs gathering.
    box = (config.window, config.window)
    right_mean = cv2.boxFilter(right_f, -1, box, borderType=cv2.BORDER_REPLICATE)
    right_var = cv2.boxFilter(right_f * right_f, -1, box, borderType=cv2.BORDER_REPLICATE) - right_mean**2
    right_std = np.sqrt(np.maximum(right_var, 0.0))
    pad = d_max + r
    # Columns left of the image (x - d < 0) read the replicated border and have no contrast.
    right_padded = np.pad(right_f, ((r, r), (pad, r)), mode="edge")
    std_padded = np.pad(right_std, ((0, 0), (d_max, 0)), mode="constant")
    left_padded = np.pad(left_f, r, mode="edge")
    offsets = [(a, b) for a in range(-r, r + 1) for b in range(-r, r + 1)]
    patches = np.stack([left_padded[rows + r + a, cols + r + b] for a, b in offsets], axis=1)
    patches -= patches.mean(axis=1, keepdims=True)
    left_norm = np.sqrt((patches**2).sum(axis=1))
    shifts = np.arange(d_min, d_max + 1)
    found = np.zeros(len(rows), bool)
    value = np.zeros(len(rows), np.float32)
    chunk = max(1, 2_000_000 // len(shifts))  # bounds the (pixels, disparities) arrays
    for start in range(0, len(rows), chunk):
        part = slice(start, start + chunk)
        rr, cc = rows[part], cols[part]
        target_cols = cc[:, None] - shifts[None, :]  # right-image column of each candidate
        cross = np.zeros((len(rr), len(shifts)), np.float32)
        for k, (a, b) in enumerate(offsets):
            cross += patches[part, k, None] * right_padded[(rr + r + a)[:, None], target_cols + pad + b]
        spread = std_padded[rr[:, None], target_cols + d_max]
        with np.errstate(invalid="ignore", divide="ignore"):
            zncc = cross / (left_norm[part, None] * spread * np.sqrt(area))
        zncc = np.where((spread >= config.min_contrast) & np.isfinite(zncc), zncc, -2.0)
        found[part], value[part] = _pick(zncc, shifts, left_norm[part] / np.sqrt(area) >= config.min_contrast, config)
    return found, value


def _pick(zncc: np.ndarray, shifts: np.ndarray, textured: np.ndarray, config: MaskMatchConfig):
    index = np.arange(len(zncc))
    best = zncc.argmax(axis=1)
    best_value = zncc[index, best]
    others = zncc.copy()
    for step in (-1, 0, 1):  # the peak itself is about 3 samples wide
        others[index, np.clip(best + step, 0, zncc.shape[1] - 1)] = -2.0
    second = others.max(axis=1)
    found = textured & (best_value >= config.min_correlation) & (best_value - second >= config.uniqueness)
    before = zncc[index, np.clip(best - 1, 0, zncc.shape[1] - 1)]
    after = zncc[index, np.clip(best + 1, 0, zncc.shape[1] - 1)]
    curvature = before - 2.0 * best_value + after
    inner = (best > 0) & (best < zncc.shape[1] - 1) & (curvature < -1e-6) & (before > -2) & (after > -2)
    offset = np.where(inner, 0.5 * (before - after) / np.where(inner, curvature, -1.0), 0.0)
    return found, (shifts[best] + np.clip(offset, -0.5, 0.5)).astype(np.float32)


def confirmed_in_views(
    points: np.ndarray,
    own_view: np.ndarray,
    views,
    *,
    min_views: int = 1,
    depth_tolerance: float = 0.03,
    window: int = 1,
) -> np.ndarray:
    """(N,) bool: points that at least ``min_views`` other views confirm.

    A match along the mask rests on one window in one pair; a wrong one (a cane matched to
    another cane on the same row) puts a point at a depth no other view measures. View ``v``
    confirms a point of another view when the point projects, within ``window`` pixels, onto
    one of its mask pixels whose stereo depth is within ``depth_tolerance`` of the point's
    depth in ``v`` (ours).

    Parameters
    ----------
    points : (N, 3) float
        World frame, as the views' poses.
    own_view : (N,) int
        Index into ``views`` of the view each point comes from; it is not asked.
    views : sequence of phenoskel.skeleton.bridge.MaskView
        Camera, registered pose, mask and stereo depth (NaN where unknown) of every view.
    min_views : int
    depth_tolerance : float
        Metres.
    window : int
        Half side of the pixel window searched around the projection (pose error).

    Examples
    --------
    A point 1 m in front of two cameras whose depth maps agree with it, and one they do not:

    >>> from phenoskel.geometry import PinholeCamera
    >>> from phenoskel.skeleton.bridge import MaskView
    >>> camera = PinholeCamera.from_fov(width=9, height=9, hfov_deg=60)
    >>> view = MaskView(camera, np.eye(4), np.ones((9, 9), bool), np.full((9, 9), 1.0))
    >>> points = np.array([[0.0, 0, 1.0], [0.0, 0, 1.5]])
    >>> confirmed_in_views(points, np.array([0, 0]), [view, view]).tolist()
    [True, False]
    """
    from phenoskel.geometry import project_points

    points = np.asarray(points, dtype=float).reshape(-1, 3)
    own_view = np.asarray(own_view).reshape(-1)
    if len(own_view) != len(points):
        raise ValueError(f"confirmed_in_views: {len(points)} points but {len(own_view)} view indices")
    if min_views < 1 or depth_tolerance <= 0 or window < 0:
        raise ValueError(f"confirmed_in_views: need min_views >= 1, depth_tolerance > 0 and window >= 0, "
                         f"got {min_views}, {depth_tolerance}, {window}")
    count = np.zeros(len(points), np.int32)
    for v, view in enumerate(views):
        ask = np.flatnonzero(own_view != v)
        if len(ask) == 0 or view.depth is None:
            continue
        uv, z = project_points(view.camera, view.pose, points[ask])
        h, w = view.mask.shape
        with np.errstate(invalid="ignore"):
            inside = (z > 0) & view.camera.in_image(uv)
        ask, z = ask[inside], z[inside]
        cols, rows = np.round(uv[inside, 0]).astype(int), np.round(uv[inside, 1]).astype(int)
        agree = np.zeros(len(ask), bool)
        for d_row in range(-window, window + 1):
            for d_col in range(-window, window + 1):
                rr, cc = np.clip(rows + d_row, 0, h - 1), np.clip(cols + d_col, 0, w - 1)
                with np.errstate(invalid="ignore"):
                    agree |= view.mask[rr, cc] & (np.abs(view.depth[rr, cc] - z) <= depth_tolerance)
        count[ask] += agree
    return count >= min_views
