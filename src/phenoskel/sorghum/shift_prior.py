"""Pose priors refined by maximising seed-mask overlap (Sec. 3.3.2, Fig. 3.6).

"The seed masks of two neighboring nodes P_i and P_j are projected into a common image frame,
at the average pose between T_i and T_j. We search for the pixel shifts that yield maximum
intersection over union (IOU) of seed masks."

Each view's seed points (its landmarks, placed in the world by its pose prior) are projected
into a virtual camera at the average of the two priors; each point fills a small square
(``splat_px``) so that the reprojected pixels close up into masks. The overlap of mask ``a``
with mask ``b`` moved by every shift ``s`` within the search window is one cross-correlation
(FFT), and the IoU follows from it: ``I(s) / (|A| + |B| - I(s))``. The best integer shift is
refined to sub-pixel by a parabola through its neighbours.

A shift of ``s`` pixels at the seeds' median depth ``z`` in the common frame is a motion of
``s z / f`` parallel to its image plane: the correction moves view ``b`` by it in that frame
(a translation: what a hand-eye calibration error mostly looks like between neighbours a few
degrees apart). The corrected relative pose is the starting point of the pairwise ICP.

Examples
--------
>>> a = np.zeros((40, 60), bool); a[10:20, 10:30] = True; a[25:35, 35:50] = True
>>> b = np.roll(a, (2, -3), axis=(0, 1))  # b is a moved down 2 and left 3 pixels
>>> found = best_shift(a, b, max_shift_px=6)
>>> np.round(found.shift, 2).tolist(), round(found.iou, 2), round(found.iou_unshifted, 2)
([3.0, -2.0], 1.0, 0.5)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phenoskel.geometry import (PinholeCamera, axis_angle_from_rotation, invert_pose, make_pose,
                                rotation_from_axis_angle, transform_points)


@dataclass(frozen=True)
class ShiftConfig:
    """Search of the mask shift (Sec. 3.3.2; the numbers are ours)."""

    max_shift: float = 0.006  # metres at the seeds' depth searched each way: a few mm of prior error
    splat_px: int = 1  # each projected point fills a (2 k + 1)^2 square, closing the masks
    min_iou: float = 0.05  # a best overlap below this is no evidence: the prior is kept
    min_points: int = 50  # views with fewer landmark points keep their prior

    def __post_init__(self) -> None:
        if not self.max_shift > 0 or self.splat_px < 0 or not 0 <= self.min_iou < 1 or self.min_points < 1:
            raise ValueError(f"ShiftConfig needs max_shift > 0, splat_px >= 0, min_iou in [0, 1), min_points >= 1, got {self}")


@dataclass(frozen=True)
class MaskShift:
    """The shift ``(dx, dy)`` (columns, rows; pixels) moving mask ``b`` onto mask ``a``."""

    shift: np.ndarray
    iou: float
    iou_unshifted: float
    at_limit: bool  # the best shift lies on the edge of the search window


@dataclass(frozen=True)
class ShiftPrior:
    """The refined relative prior of one pair of neighbouring views.

    ``correction`` (4, 4, world) moves view ``b``: its refined prior is ``correction @ T_b``.
    ``used`` is False when the shift was not trusted (too few points, too little overlap, the
    best shift on the window's edge); the correction is then the identity.
    """

    shift_px: np.ndarray
    translation: np.ndarray  # metres, in the common camera frame
    iou_before: float
    iou_after: float
    correction: np.ndarray
    used: bool

    def to_dict(self) -> dict:
        return {"shift_px": [round(float(v), 3) for v in self.shift_px],
                "translation_mm": [round(1000 * float(v), 4) for v in self.translation],
                "iou_before": round(self.iou_before, 4), "iou_after": round(self.iou_after, 4), "used": self.used}


def average_pose(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """The pose halfway between two poses: mean translation, rotation halfway along the geodesic."""
    T_a, T_b = np.asarray(T_a, float), np.asarray(T_b, float)
    half = rotation_from_axis_angle(0.5 * axis_angle_from_rotation(T_a[:3, :3].T @ T_b[:3, :3]))
    return make_pose(T_a[:3, :3] @ half, 0.5 * (T_a[:3, 3] + T_b[:3, 3]))


def project_mask(points_world: np.ndarray, T_world_cam: np.ndarray, camera: PinholeCamera, *,
                 splat_px: int = 1) -> tuple[np.ndarray, float]:
    """Binary (H, W) mask of the points seen from ``T_world_cam`` and their median depth (NaN when none)."""
    points = transform_points(invert_pose(T_world_cam), np.asarray(points_world, float).reshape(-1, 3))
    points = points[points[:, 2] > 1e-6]
    mask = np.zeros((camera.height, camera.width), bool)
    if len(points) == 0:
        return mask, float("nan")
    uv, _ = camera.project(points)
    cols, rows = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    inside = (cols >= 0) & (cols < camera.width) & (rows >= 0) & (rows < camera.height)
    cols, rows = cols[inside], rows[inside]
    mask[rows, cols] = True
    if splat_px > 0 and len(rows):
        import cv2

        # only the points' bounding box grown by the splat can change: dilate that crop
        # (OpenCV's dilation, ~20x faster than scipy's on a frame, the same mask)
        k = int(splat_px)
        r0, r1 = max(int(rows.min()) - k, 0), min(int(rows.max()) + k + 1, camera.height)
        c0, c1 = max(int(cols.min()) - k, 0), min(int(cols.max()) + k + 1, camera.width)
        crop = np.ascontiguousarray(mask[r0:r1, c0:c1], dtype=np.uint8)
        mask[r0:r1, c0:c1] = cv2.dilate(crop, np.ones((2 * k + 1,) * 2, np.uint8)) > 0
    return mask, float(np.median(points[:, 2]))


def best_shift(mask_a: np.ndarray, mask_b: np.ndarray, *, max_shift_px: int) -> MaskShift:
    """The shift of ``mask_b`` within ``max_shift_px`` each way that maximises its IoU with ``mask_a``.

    Parameters
    ----------
    mask_a, mask_b : (H, W) bool arrays
    max_shift_px : int
        Search window, pixels each way (columns and rows).

    Returns
    -------
    MaskShift
        ``shift`` is (dx, dy) with sub-pixel refinement; IoU 0 and no shift when a mask is empty.
    """
    import cv2

    a, b = np.asarray(mask_a, bool), np.asarray(mask_b, bool)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"best_shift: masks must be two (H, W) arrays of one shape, got {a.shape} and {b.shape}")
    if max_shift_px < 1:
        raise ValueError(f"best_shift: max_shift_px must be >= 1, got {max_shift_px}")
    if not a.any() or not b.any():
        return MaskShift(np.zeros(2), 0.0, 0.0, False)
    rows = np.flatnonzero(a.any(axis=1) | b.any(axis=1))
    cols = np.flatnonzero(a.any(axis=0) | b.any(axis=0))
    s = int(max_shift_px)
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    # overlap[dy, dx] = sum_x a(x) b(x - (dy, dx)) for every shift in the window at once: OpenCV's
    # correlation of b over a padded by s (by DFT, only the (2 s + 1)^2 shifts asked for); the
    # counts are whole numbers, the DFT's rounding is far below 0.5
    a_padded = np.pad(a[box], s).astype(np.float32)
    window = np.rint(cv2.matchTemplate(a_padded, b[box].astype(np.float32), cv2.TM_CCORR))
    window = np.maximum(window, 0.0)
    area = float(a.sum() + b.sum())
    iou = window / np.maximum(area - window, 1.0)
    row, col = np.unravel_index(int(np.argmax(iou)), iou.shape)
    dy = row - s + _parabola_peak(iou[max(row - 1, 0):row + 2, col], row, iou.shape[0])
    dx = col - s + _parabola_peak(iou[row, max(col - 1, 0):col + 2], col, iou.shape[1])
    at_limit = row in (0, 2 * s) or col in (0, 2 * s)
    return MaskShift(np.array([dx, dy], float), float(iou[row, col]), float(iou[s, s]), bool(at_limit))


def _parabola_peak(values: np.ndarray, index: int, size: int) -> float:
    if index == 0 or index == size - 1 or len(values) != 3:
        return 0.0
    left, mid, right = values
    curvature = left - 2 * mid + right
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5)) if curvature < 0 else 0.0


def shift_prior(points_a: np.ndarray, points_b: np.ndarray, T_a: np.ndarray, T_b: np.ndarray,
                camera: PinholeCamera, *, config: ShiftConfig | None = None) -> ShiftPrior:
    """Refine the relative prior of two neighbouring views by the mask shift (Fig. 3.6).

    Parameters
    ----------
    points_a, points_b : (N, 3) arrays
        Each view's seed points in its own camera frame.
    T_a, T_b : (4, 4) arrays
        Their pose priors (world-from-camera).
    camera : PinholeCamera
        The left camera (the common frame has its intrinsics).
    config : ShiftConfig, optional

    Returns
    -------
    ShiftPrior
    """
    config = config or ShiftConfig()
    T_a, T_b = np.asarray(T_a, float), np.asarray(T_b, float)
    identity = ShiftPrior(np.zeros(2), np.zeros(3), 0.0, 0.0, np.eye(4), False)
    if len(points_a) < config.min_points or len(points_b) < config.min_points:
        return identity
    common = average_pose(T_a, T_b)
    mask_a, depth_a = project_mask(transform_points(T_a, points_a), common, camera, splat_px=config.splat_px)
    mask_b, depth_b = project_mask(transform_points(T_b, points_b), common, camera, splat_px=config.splat_px)
    depth = np.nanmedian([depth_a, depth_b]) if np.isfinite([depth_a, depth_b]).any() else float("nan")
    if not np.isfinite(depth):
        return identity
    window = max(1, int(np.ceil(config.max_shift * camera.fx / depth)))
    found = best_shift(mask_a, mask_b, max_shift_px=window)
    if found.iou < config.min_iou or found.at_limit:
        return ShiftPrior(found.shift, np.zeros(3), found.iou_unshifted, found.iou, np.eye(4), False)
    translation = np.array([found.shift[0] * depth / camera.fx, found.shift[1] * depth / camera.fy, 0.0])
    correction = common @ make_pose(np.eye(3), translation) @ invert_pose(common)
    return ShiftPrior(found.shift, translation, found.iou_unshifted, found.iou, correction, True)
