"""Reprojection IoU of a skeleton against a cane mask (thesis Sec. 5.4.1, Fig. 5.9).

    I / U = sum(projected model pixels AND cane pixels) / sum(projected model pixels OR cane pixels)

Every skeleton segment is drawn into the image as a tapered capsule: the pixels whose centre
lies within the projected radius (interpolated between the two ends' depths) of the projected
axis.
Only cane and background pixels count; pixels of the other classes (cordon, post, leaf, sign)
are ignored. "During model projection the camera position is allowed to adjust within 5 mm to
find the position with greatest intersection" (Sec. 5.4.1): a small grid of camera
translations is tried and the best IoU kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phenoskel.geometry import PinholeCamera, invert_pose, make_pose, transform_points

BACKGROUND, CANE = 0, 1  # class ids, Sec. 4.1

# Fig. 5.9 colours (RGB)
MATCH_COLOR = (40, 200, 40)  # green: model and cane segmentation agree
MISSED_COLOR = (255, 150, 0)  # orange: cane segmentation with no projected model
FALSE_COLOR = (220, 30, 30)  # red: projected model with no segmentation


@dataclass(frozen=True)
class ReprojectionConfig:
    """Options of :func:`reprojection_iou`. Lengths in metres."""

    max_shift: float = 0.005  # camera may move within 5 mm, Sec. 5.4.1
    shift_steps: int = 3  # grid values per axis in [-max_shift, max_shift] (ours): 27 poses
    near: float = 0.02  # segments are clipped this far in front of the camera (ours)
    min_radius_px: float = 0.5  # thinner segments are still drawn one pixel wide (ours)

    def __post_init__(self) -> None:
        if self.max_shift < 0 or self.shift_steps < 1 or not self.near > 0:
            raise ValueError("ReprojectionConfig: need max_shift >= 0, shift_steps >= 1 and near > 0")


@dataclass(frozen=True)
class ReprojectionResult:
    """Best reprojection of a skeleton into one image.

    Attributes
    ----------
    iou : float
        Intersection over union on cane/background pixels (NaN if both are empty).
    intersection, union : int
        Pixel counts.
    shift : (3,) array
        Camera translation (camera frame, metres) that gave the best IoU.
    model_mask : (H, W) bool array
        Projected skeleton at that shift.
    """

    iou: float
    intersection: int
    union: int
    shift: np.ndarray
    model_mask: np.ndarray


def segments_of(skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E, 3) start points, (E, 3) end points and (E,) radii of a ``Skeleton``'s edges."""
    edges = np.asarray(skeleton.edges, dtype=int).reshape(-1, 2)
    nodes = np.asarray(skeleton.nodes, dtype=float)
    return nodes[edges[:, 0]], nodes[edges[:, 1]], np.asarray(skeleton.edge_radius, dtype=float)


def render_segments(
    start: np.ndarray,
    end: np.ndarray,
    radius: np.ndarray,
    camera: PinholeCamera,
    T_world_cam: np.ndarray,
    *,
    config: ReprojectionConfig | None = None,
) -> np.ndarray:
    """Rasterise skeleton segments with radii into a boolean (H, W) mask.

    Parameters
    ----------
    start, end : (E, 3) arrays
        Segment end points in the world frame, metres.
    radius : (E,) array
        Segment radii, metres.
    camera : PinholeCamera
    T_world_cam : (4, 4) array
        World-from-camera pose.

    Examples
    --------
    >>> cam = PinholeCamera.from_fov(width=64, height=48, hfov_deg=60)
    >>> mask = render_segments(np.array([[-0.1, 0, 1.0]]), np.array([[0.1, 0, 1.0]]),
    ...                        np.array([0.01]), cam, np.eye(4))
    >>> bool(mask[24, 32]), bool(mask[5, 32])
    (True, False)
    """
    config = config or ReprojectionConfig()
    start, end, radius = _validate_segments(start, end, radius)
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    if len(start) == 0:
        return mask.astype(bool)
    world_from_cam = invert_pose(np.asarray(T_world_cam, dtype=float))
    a = transform_points(world_from_cam, start)
    b = transform_points(world_from_cam, end)
    a, b, keep = _clip_to_near_plane(a, b, config.near)
    _draw_tubes(mask, a[keep], b[keep], radius[keep], camera, config.min_radius_px)
    return mask.astype(bool)


def mask_iou(model: np.ndarray, class_map: np.ndarray) -> tuple[float, int, int]:
    """IoU of a model mask against the cane pixels of a class map, on cane/background only.

    Returns ``(iou, intersection, union)``; ``iou`` is NaN when the union is empty.

    Examples
    --------
    >>> labels = np.array([[1, 1, 0, 3]])
    >>> mask_iou(np.array([[True, False, False, True]]), labels)
    (0.5, 1, 2)
    """
    model = np.asarray(model, dtype=bool)
    class_map = np.asarray(class_map)
    if model.shape != class_map.shape:
        raise ValueError(f"mask_iou: model mask {model.shape} and class map {class_map.shape} differ in shape")
    cane = class_map == CANE
    counted = cane | (class_map == BACKGROUND)
    intersection = int(np.count_nonzero(model & cane))
    union = int(np.count_nonzero((model | cane) & counted))
    return (intersection / union if union else float("nan")), intersection, union


def reprojection_iou(
    start: np.ndarray,
    end: np.ndarray,
    radius: np.ndarray,
    camera: PinholeCamera,
    T_world_cam: np.ndarray,
    class_map: np.ndarray,
    *,
    config: ReprojectionConfig | None = None,
) -> ReprojectionResult:
    """Best IoU of the projected skeleton against the cane mask, camera moved within 5 mm.

    Parameters
    ----------
    start, end, radius
        Skeleton segments (see :func:`render_segments`), world frame, metres.
    camera, T_world_cam
        The image's intrinsics and world-from-camera pose.
    class_map : (H, W) int array
        Class ids of the image (1 cane, 0 background; other ids are ignored).
    config : ReprojectionConfig, optional

    Returns
    -------
    ReprojectionResult
    """
    config = config or ReprojectionConfig()
    class_map = np.asarray(class_map)
    if class_map.shape != (camera.height, camera.width):
        raise ValueError(
            f"reprojection_iou: class map is {class_map.shape}, the camera is {camera.height}x{camera.width}"
        )
    best = None
    for shift in _shift_grid(config):
        pose = np.asarray(T_world_cam, dtype=float) @ make_pose(np.eye(3), shift)
        model = render_segments(start, end, radius, camera, pose, config=config)
        iou, inter, union = mask_iou(model, class_map)
        score = -1.0 if np.isnan(iou) else iou
        if best is None or score > best[0]:
            best = (score, ReprojectionResult(iou, inter, union, shift, model))
    return best[1]


def overlay_image(model_mask: np.ndarray, class_map: np.ndarray, image: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB overlay coloured as Fig. 5.9.

    Green: model on cane; orange: cane without model; red: model on background. Pixels of
    other classes, ignored by the IoU, are shown darkened; the rest is the image in grey.
    """
    model_mask = np.asarray(model_mask, dtype=bool)
    class_map = np.asarray(class_map)
    if model_mask.shape != class_map.shape:
        raise ValueError(f"overlay_image: model mask {model_mask.shape} and class map {class_map.shape} differ")
    if image is None:
        grey = np.full(class_map.shape, 200, dtype=np.float64)
    else:
        grey = np.asarray(image, dtype=np.float64).reshape(class_map.shape + (-1,)).mean(axis=-1)
    out = np.repeat((0.35 * grey + 90)[..., None], 3, axis=-1)
    cane = class_map == CANE
    ignored = ~(cane | (class_map == BACKGROUND))
    out[ignored] *= 0.5
    out[model_mask & cane] = MATCH_COLOR
    out[cane & ~model_mask] = MISSED_COLOR
    out[model_mask & (class_map == BACKGROUND)] = FALSE_COLOR
    return np.clip(out, 0, 255).astype(np.uint8)


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG, atomically (temp name, then rename)."""
    import cv2

    path = Path(path)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[..., ::-1]))
    if not ok:
        raise ValueError(f"write_png: could not encode an image of shape {np.shape(rgb)} for {path}")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.tobytes())
    os.replace(tmp, path)


def _shift_grid(config: ReprojectionConfig) -> np.ndarray:
    values = np.linspace(-config.max_shift, config.max_shift, config.shift_steps) if config.shift_steps > 1 else [0.0]
    grid = np.stack(np.meshgrid(values, values, values, indexing="ij"), -1).reshape(-1, 3)
    # The unshifted camera first, so ties keep the pose as given.
    return grid[np.argsort(np.linalg.norm(grid, axis=1), kind="stable")]


def _clip_to_near_plane(a, b, near):
    """Cut each segment at z = near; returns the clipped ends and which segments remain."""
    keep = (a[:, 2] > near) | (b[:, 2] > near)
    a, b = a.copy(), b.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (near - a[:, 2]) / (b[:, 2] - a[:, 2])
    cut_a = keep & (a[:, 2] <= near)
    cut_b = keep & (b[:, 2] <= near)
    a[cut_a] = a[cut_a] + t[cut_a, None] * (b[cut_a] - a[cut_a])
    b[cut_b] = a[cut_b] + t[cut_b, None] * (b[cut_b] - a[cut_b])
    return a, b, keep


def _draw_tubes(mask, a, b, radius, camera, min_radius_px) -> None:
    """Mark the pixels whose centre lies within the tube's projected radius of its 2D axis."""
    uv_a, z_a = camera.project(a)
    uv_b, z_b = camera.project(b)
    r_a = np.maximum(camera.fx * radius / z_a, min_radius_px)
    r_b = np.maximum(camera.fx * radius / z_b, min_radius_px)
    reach = np.maximum(r_a, r_b)
    low = np.floor(np.minimum(uv_a, uv_b) - reach[:, None]).astype(np.int64)
    high = np.ceil(np.maximum(uv_a, uv_b) + reach[:, None]).astype(np.int64)
    low = np.maximum(low, 0)
    high = np.minimum(high, [camera.width - 1, camera.height - 1])
    for i in np.nonzero(np.all(high >= low, axis=1))[0]:
        u, v = np.meshgrid(np.arange(low[i, 0], high[i, 0] + 1), np.arange(low[i, 1], high[i, 1] + 1))
        d = uv_b[i] - uv_a[i]
        t = ((u - uv_a[i, 0]) * d[0] + (v - uv_a[i, 1]) * d[1]) / max(float(d @ d), 1e-12)
        t = np.clip(t, 0.0, 1.0)
        dist2 = (u - uv_a[i, 0] - t * d[0]) ** 2 + (v - uv_a[i, 1] - t * d[1]) ** 2
        inside = dist2 <= (r_a[i] + t * (r_b[i] - r_a[i])) ** 2
        mask[v[inside], u[inside]] = 1


def _validate_segments(start, end, radius):
    start = np.asarray(start, dtype=float).reshape(-1, 3) if np.size(start) == 0 else np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float).reshape(-1, 3) if np.size(end) == 0 else np.asarray(end, dtype=float)
    radius = np.asarray(radius, dtype=float).reshape(-1)
    if start.ndim != 2 or start.shape[1] != 3 or end.shape != start.shape:
        raise ValueError(f"render_segments: start and end must both be (E, 3), got {start.shape} and {end.shape}")
    if radius.shape != (len(start),):
        raise ValueError(f"render_segments: radius must be ({len(start)},), got {radius.shape}")
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end)) and np.all(np.isfinite(radius))):
        raise ValueError("render_segments: segments contain NaN or infinite values")
    if np.any(radius < 0):
        raise ValueError("render_segments: radii must be >= 0 metres")
    return start, end, radius
