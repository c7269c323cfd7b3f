"""Stereo: rectified image pair -> disparity (OpenCV SGBM [18]) -> points in the camera frame.

Sec. 5.3.1 turns each stereo pair into a point cloud with SGBM before registration; the class
masks of the segmentation are then carried onto the points (Sec. 4.3), which is what
:func:`disparity_to_points` does with ``labels``. :func:`check_stereo_depth` compares the result
with the renderer's true depth.

Disparity is in pixels, depth and points in metres, points in the LEFT camera frame (OpenCV:
x right, y down, z forward).

Examples
--------
>>> from phenoskel.geometry import PinholeCamera, StereoRig
>>> rig = StereoRig(PinholeCamera.from_fov(width=64, height=48, hfov_deg=60), baseline=0.1)
>>> disparity = np.full((48, 64), 5.0, dtype=np.float32)
>>> cloud = disparity_to_points(disparity, disparity > 0, rig)
>>> len(cloud), round(float(cloud.points[:, 2].mean()), 3)
(3072, 1.109)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from phenoskel.geometry import StereoRig
from phenoskel.pointcloud import PointCloud

_SGBM_MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh": cv2.STEREO_SGBM_MODE_HH}


@dataclass(frozen=True)
class SGBMConfig:
    """OpenCV StereoSGBM settings for flash images of canes at about 0.5-3 m.

    Parameters
    ----------
    min_disparity : int
        Smallest disparity searched, pixels (the farthest depth: ``f * b / min_disparity``).
    num_disparities : int
        Width of the search range, a multiple of 16. 128 covers depths down to 0.37 m on the
        default slider rig (612 x 512, f = 435 px, b = 0.11 m); use :meth:`for_depth_range`
        to size the range for another rig instead of guessing.
    block_size : int
        Odd matching window side, pixels. 5 keeps canes that are only 3-6 px wide from being
        swallowed by the background around them, while the bark texture still gives each
        window enough contrast.
    p1_factor, p2_factor : int
        Smoothness penalties ``P1 = p1_factor * block_size**2`` (disparity changes of 1 px, slanted
        surfaces) and ``P2 = p2_factor * block_size**2`` (larger jumps, depth edges), the
        8 / 32 ratio recommended by OpenCV for single-channel images.
    uniqueness_ratio : int
        Percent by which the best cost must beat the second best; 10 drops ambiguous matches
        in the textureless black background of night images.
    speckle_window_size, speckle_range : int
        Disparity blobs smaller than ``speckle_window_size`` px whose disparity varies by less
        than ``speckle_range`` px are removed (isolated false matches); 0 disables.
    disp12_max_diff : int
        Left-right consistency check: a pixel is dropped when the right-to-left disparity
        disagrees by more than this many pixels (occlusions beside canes); -1 disables.
    pre_filter_cap : int
        Clip of the x-derivative pre-filter; 63 is OpenCV's maximum and keeps strong texture.
    mode : {"sgbm", "sgbm_3way", "hh"}
        Number of aggregation paths: 5 ("sgbm"), 8 in a faster approximation ("sgbm_3way"),
        8 exact ("hh", slower and memory hungry). All three gave the same accuracy here.
    subpixel_iterations : int
        Lucas-Kanade steps that refine each valid disparity on the images themselves; 0 (the
        default) keeps SGBM's own sub-pixel fit. That fit, on the smoothed path costs, locks onto
        whole pixels: on a textured fronto-parallel plane at 1 m (320 x 240, f = 277 px,
        b = 0.1 m) SGBM's median was 0.13-0.23 px off (0.5-0.8 % of depth) whatever the texture,
        and two steps cut it to 0.3-0.4 %. On the noisier, slanted surfaces of
        ``benchmarks/bench_stereo.py`` the steps remove the bias too but add more spread than
        they remove (median error 0.36 % -> 0.46 % at 612 x 512), hence off by default. A step
        moves a pixel by at most 0.5 px; one that strays over 1 px from SGBM keeps SGBM's value.
    subpixel_window : int
        Side of the square window summed in the refinement, pixels.
    min_brightness : int
        Pixels whose left-image grey level, averaged over the block, is below this are not
        matched: what the flash does not light carries no signal, only sensor noise, and SGBM
        finds false matches in it. With the default flash a bark surface at 3 m is about 50,
        unlit background 0-20 (dark noise is lifted by the gamma); 0 disables.
    """

    min_disparity: int = 0
    num_disparities: int = 128
    block_size: int = 5
    p1_factor: int = 8
    p2_factor: int = 32
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    mode: str = "sgbm_3way"
    subpixel_iterations: int = 0
    subpixel_window: int = 7
    min_brightness: int = 25

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(f"SGBMConfig: num_disparities must be a positive multiple of 16, got {self.num_disparities}")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"SGBMConfig: block_size must be odd and >= 1, got {self.block_size}")
        if self.min_disparity < 0:
            raise ValueError(f"SGBMConfig: min_disparity must be >= 0, got {self.min_disparity}")
        if self.subpixel_iterations < 0 or self.subpixel_window < 1:
            raise ValueError("SGBMConfig: subpixel_iterations must be >= 0 and subpixel_window >= 1")
        if self.mode not in _SGBM_MODES:
            raise ValueError(f"SGBMConfig: mode must be one of {tuple(_SGBM_MODES)}, got {self.mode!r}")

    @classmethod
    def for_depth_range(cls, rig: StereoRig, *, near: float, far: float, **overrides) -> SGBMConfig:
        """A search range covering depths ``near`` to ``far`` metres on ``rig``.

        Examples
        --------
        >>> from phenoskel.geometry import PinholeCamera, StereoRig
        >>> rig = StereoRig(PinholeCamera.from_fov(width=640, height=480, hfov_deg=60), baseline=0.1)
        >>> c = SGBMConfig.for_depth_range(rig, near=0.5, far=2.0)
        >>> c.min_disparity, c.num_disparities
        (27, 96)
        """
        if not 0 < near < far:
            raise ValueError(f"for_depth_range: need 0 < near < far metres, got near={near}, far={far}")
        d_min = int(np.floor(float(rig.depth_to_disparity(far))))
        d_max = int(np.ceil(float(rig.depth_to_disparity(near))))
        span = 16 * int(np.ceil((d_max - d_min + 1) / 16))
        return cls(**({"min_disparity": d_min, "num_disparities": span} | overrides))


def compute_disparity(
    left: np.ndarray, right: np.ndarray, config: SGBMConfig = SGBMConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity of a rectified pair with OpenCV's semi-global block matching.

    Parameters
    ----------
    left, right : (H, W, 3) RGB or (H, W) grey uint8 arrays
        Rectified images of the same size. Colour is converted to grey before matching.
    config : SGBMConfig

    Returns
    -------
    disparity : (H, W) float32
        Left-image disparity in pixels (1/16 px resolution); 0 where not valid.
    valid : (H, W) bool
        Pixels with a match that passed the uniqueness, speckle, left-right and brightness
        checks.
    """
    left_grey = _as_grey(left, "left")
    right_grey = _as_grey(right, "right")
    if left_grey.shape != right_grey.shape:
        raise ValueError(f"compute_disparity: left and right differ in size: {left_grey.shape} vs {right_grey.shape}")
    area = config.block_size**2
    matcher = cv2.StereoSGBM_create(
        minDisparity=config.min_disparity,
        numDisparities=config.num_disparities,
        blockSize=config.block_size,
        P1=config.p1_factor * area,
        P2=config.p2_factor * area,
        disp12MaxDiff=config.disp12_max_diff,
        preFilterCap=config.pre_filter_cap,
        uniquenessRatio=config.uniqueness_ratio,
        speckleWindowSize=config.speckle_window_size,
        speckleRange=config.speckle_range,
        mode=_SGBM_MODES[config.mode],
    )
    fixed_point = matcher.compute(left_grey, right_grey)  # int16, disparity * 16
    valid = (fixed_point > (config.min_disparity - 1) * 16) & (fixed_point > 0)
    disparity = np.where(valid, fixed_point.astype(np.float32) / 16.0, np.float32(0.0))
    if config.min_brightness > 0:
        lit = cv2.blur(left_grey, (config.block_size, config.block_size)) >= config.min_brightness
        valid &= lit
        disparity[~lit] = 0.0
    if config.subpixel_iterations:
        disparity = refine_disparity(left_grey, right_grey, disparity, valid, iterations=config.subpixel_iterations,
                                     window=config.subpixel_window)
    return disparity.astype(np.float32), valid


def compute_disparity_upsampled(
    left: np.ndarray, right: np.ndarray, config: SGBMConfig = SGBMConfig(), *, factor: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """SGBM on images upsampled ``factor`` times, the disparity brought back to their grid.

    A cane 1-2 px wide is narrower than any matching block: its pixels take the background's
    cost and fail the uniqueness, speckle and brightness tests. Upsampled (bicubic) it is
    2-4 px wide, and the matcher's sub-pixel fit works on a finer grid. ``config``'s disparity
    range is given in the images' own pixels and scaled by ``factor``; its other settings act
    on the fine grid as they are: the block covers 1/factor of the original side, and
    ``speckle_range``, ``disp12_max_diff`` (fine pixels) and ``speckle_window_size`` (a fine
    area) are 1/factor and 1/factor^2 as large in original pixels. Each original pixel gets the
    mean of its valid sub-pixels' disparities divided by ``factor``, valid when at least one
    is. Measured on a generated vine (612 x 512, true labels; ``docs/rendering_and_stereo.md``):
    the share of the visible cane centreline with a stereo point near it goes from 0.745 to
    0.806, for about four times the matching time.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> left = rng.integers(0, 255, (40, 64), dtype=np.uint8)
    >>> right = np.roll(left, -4, axis=1)  # every pixel 4 px to the left in the right image
    >>> d, valid = compute_disparity_upsampled(left, right, SGBMConfig(num_disparities=16, min_brightness=0))
    >>> bool(abs(np.median(d[valid]) - 4) < 0.25)
    True
    """
    if int(factor) != factor or factor < 1:
        raise ValueError(f"compute_disparity_upsampled: factor must be a whole number >= 1, got {factor}")
    factor = int(factor)
    left_grey, right_grey = _as_grey(left, "left"), _as_grey(right, "right")
    if factor == 1:
        return compute_disparity(left_grey, right_grey, config)
    if left_grey.shape != right_grey.shape:
        raise ValueError(f"compute_disparity: left and right differ in size: {left_grey.shape} vs {right_grey.shape}")
    h, w = left_grey.shape
    size = (w * factor, h * factor)
    scaled = replace(config, min_disparity=config.min_disparity * factor, num_disparities=config.num_disparities * factor)
    fine, fine_valid = compute_disparity(cv2.resize(left_grey, size, interpolation=cv2.INTER_CUBIC),
                                         cv2.resize(right_grey, size, interpolation=cv2.INTER_CUBIC), scaled)
    blocks = np.where(fine_valid, fine, 0.0).reshape(h, factor, w, factor)
    count = fine_valid.reshape(h, factor, w, factor).sum(axis=(1, 3))
    valid = count > 0
    disparity = np.where(valid, blocks.sum(axis=(1, 3)) / np.maximum(count, 1) / factor, 0.0)
    return disparity.astype(np.float32), valid


def disparity_to_points(
    disparity: np.ndarray,
    valid: np.ndarray,
    rig: StereoRig,
    *,
    image: np.ndarray | None = None,
    labels: dict[str, np.ndarray] | None = None,
) -> PointCloud:
    """Lift valid disparities to a point cloud in the LEFT camera frame (metres).

    Parameters
    ----------
    disparity : (H, W) float array, pixels
    valid : (H, W) bool array
        Pixels to keep; pixels with disparity <= 0 or NaN are dropped too.
    rig : StereoRig
        ``depth = fx * baseline / disparity``.
    image : (H, W, 3) or (H, W) uint8 array, optional
        Gives each point its pixel's colour (grey is repeated to RGB).
    labels : dict of name -> (H, W) array, optional
        Per-pixel labels (class map, instance map, ...) carried as point attributes.

    Returns
    -------
    PointCloud
        Points in row-major pixel order; ``attributes`` has one entry per label.
    """
    disparity = np.asarray(disparity, dtype=np.float64)
    valid = np.asarray(valid)
    if disparity.ndim != 2:
        raise ValueError(f"disparity_to_points: disparity must be (H, W), got shape {disparity.shape}")
    if valid.shape != disparity.shape or valid.dtype != bool:
        raise ValueError(f"disparity_to_points: valid must be a bool array of shape {disparity.shape}, got {valid.dtype} {valid.shape}")
    keep = valid & np.isfinite(disparity) & (disparity > 0)
    rows, cols = np.nonzero(keep)
    depth = rig.disparity_to_depth(disparity[rows, cols])
    points = rig.camera.backproject(np.stack([cols, rows], axis=1).astype(float), depth)
    colors = None
    if image is not None:
        image = np.asarray(image)
        if image.shape[:2] != disparity.shape or image.ndim not in (2, 3):
            raise ValueError(f"disparity_to_points: image must be {disparity.shape} (+ channels), got {image.shape}")
        colors = image[rows, cols]
        colors = np.repeat(colors[:, None], 3, axis=1) if colors.ndim == 1 else colors[:, :3]
    attributes = {}
    for name, label_map in (labels or {}).items():
        label_map = np.asarray(label_map)
        if label_map.shape != disparity.shape:
            raise ValueError(f"disparity_to_points: label {name!r} must be {disparity.shape}, got {label_map.shape}")
        attributes[name] = label_map[rows, cols]
    return PointCloud(points, colors, attributes)


def check_stereo_depth(
    disparity: np.ndarray,
    valid: np.ndarray,
    true_depth: np.ndarray,
    rig: StereoRig,
    *,
    depth_range: tuple[float, float] | None = None,
    mask: np.ndarray | None = None,
) -> dict[str, float]:
    """Compare stereo depth with the true depth of the same (left) view.

    Only pixels with a true depth (finite, > 0) are scored, optionally restricted to
    ``depth_range`` (metres, true depth) and to ``mask``.

    Returns
    -------
    dict
        ``pixels``: scored pixels; ``valid_fraction``: share of them with a valid disparity;
        ``median_abs_error_m``, ``median_rel_error``, ``p90_rel_error`` over the valid ones;
        ``within_1pct``: share of valid ones within 1 % of the true depth. Errors are NaN when
        no scored pixel is valid.

    Examples
    --------
    >>> from phenoskel.geometry import PinholeCamera, StereoRig
    >>> rig = StereoRig(PinholeCamera.from_fov(width=4, height=2, hfov_deg=60), baseline=0.1)
    >>> truth = np.full((2, 4), 1.0)
    >>> disparity = np.full((2, 4), float(rig.depth_to_disparity(1.0)))
    >>> check_stereo_depth(disparity, disparity > 0, truth, rig)["median_abs_error_m"]
    0.0
    """
    disparity = np.asarray(disparity, dtype=np.float64)
    true_depth = np.asarray(true_depth, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if not (disparity.shape == valid.shape == true_depth.shape) or disparity.ndim != 2:
        raise ValueError(
            f"check_stereo_depth: disparity, valid and true_depth must be the same (H, W) shape, "
            f"got {disparity.shape}, {valid.shape}, {true_depth.shape}"
        )
    with np.errstate(invalid="ignore"):
        scored = np.isfinite(true_depth) & (true_depth > 0)
        if depth_range is not None:
            scored &= (true_depth >= depth_range[0]) & (true_depth < depth_range[1])
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != disparity.shape:
            raise ValueError(f"check_stereo_depth: mask must be {disparity.shape}, got {mask.shape}")
        scored &= mask
    matched = scored & valid & (disparity > 0)
    estimate = rig.disparity_to_depth(disparity[matched])
    truth = true_depth[matched]
    abs_error = np.abs(estimate - truth)
    rel_error = abs_error / truth
    n = int(scored.sum())
    empty = len(truth) == 0
    return {
        "pixels": n,
        "valid_fraction": float(matched.sum() / n) if n else 0.0,
        "median_abs_error_m": float("nan") if empty else float(np.median(abs_error)),
        "median_rel_error": float("nan") if empty else float(np.median(rel_error)),
        "p90_rel_error": float("nan") if empty else float(np.percentile(rel_error, 90)),
        "within_1pct": float("nan") if empty else float(np.mean(rel_error <= 0.01)),
    }


def refine_disparity(
    left: np.ndarray, right: np.ndarray, disparity: np.ndarray, valid: np.ndarray, *, iterations: int = 2, window: int = 7
) -> np.ndarray:
    """Lucas-Kanade refinement of a disparity map on the images themselves.

    Each step is a Gauss-Newton step on the window's sum of squared differences
    ``(R(x - d) - L(x))^2``, every pixel of the window warped by its own disparity. A step
    moves a pixel by at most 0.5 px; a pixel that strays over 1 px from ``disparity`` keeps
    its input value, as do the pixels that are not ``valid``.

    Parameters
    ----------
    left, right : (H, W, 3) RGB or (H, W) grey uint8 arrays
        The rectified pair ``disparity`` was matched on.
    disparity : (H, W) float array
        Left-image disparity, pixels (from :func:`compute_disparity`).
    valid : (H, W) bool array
    iterations : int
        Gauss-Newton steps.
    window : int
        Side of the square window summed in each step, pixels.

    Returns
    -------
    (H, W) float32
        The refined disparity.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> left = cv2.GaussianBlur(rng.integers(0, 255, (40, 64)).astype(np.uint8), (0, 0), 1.5)
    >>> right = cv2.warpAffine(left, np.float32([[1, 0, -4.3], [0, 1, 0]]), (64, 40))  # 4.3 px to the left
    >>> refined = refine_disparity(left, right, np.full((40, 64), 4.0, np.float32), np.ones((40, 64), bool))
    >>> bool(abs(np.median(refined[:, 10:54]) - 4.3) < 0.05)
    True
    """
    left, right = _as_grey(left, "left").astype(np.float32), _as_grey(right, "right").astype(np.float32)
    disparity = np.asarray(disparity, dtype=np.float32)
    valid = np.asarray(valid, dtype=bool)
    if not (left.shape == right.shape == disparity.shape == valid.shape):
        raise ValueError(f"refine_disparity: left, right, disparity and valid must share one (H, W) shape, got "
                         f"{left.shape}, {right.shape}, {disparity.shape}, {valid.shape}")
    if iterations < 0 or window < 1:
        raise ValueError(f"refine_disparity: need iterations >= 0 and window >= 1, got {iterations}, {window}")
    left_f = cv2.GaussianBlur(left, (0, 0), 0.8)  # steadier gradients under noise
    right_f = cv2.GaussianBlur(right, (0, 0), 0.8)
    gradient = cv2.Sobel(right_f, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    h, w = left.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    refined = disparity.copy()
    for _ in range(iterations):
        map_x = xs - refined
        warped = cv2.remap(right_f, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        slope = cv2.remap(gradient, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        numerator = cv2.boxFilter((warped - left_f) * slope, -1, (window, window), normalize=False)
        denominator = cv2.boxFilter(slope * slope, -1, (window, window), normalize=False)
        step = np.where(denominator > 1e-3, numerator / np.maximum(denominator, 1e-3), 0.0)
        refined += np.clip(step, -0.5, 0.5).astype(np.float32)
    keep = valid & (np.abs(refined - disparity) <= 1.0)
    return np.where(keep, refined, disparity).astype(np.float32)


def _as_grey(image: np.ndarray, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"compute_disparity: {name} image must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    raise ValueError(f"compute_disparity: {name} image must be (H, W) or (H, W, 3), got shape {image.shape}")
