"""Reprojection IoU of a skeleton against a cane mask (thesis Sec. 5.4.1, Fig. 5.9).

    I / U = sum(projected model pixels AND cane pixels) / sum(projected model pixels OR cane pixels)

Every skeleton segment is drawn into the image as a tapered capsule: the pixels whose centre
lies within the projected radius (interpolated between the two ends' depths) of the projected
axis.
Only cane and background pixels count; pixels of the other classes (cordon, post, leaf, sign)
are ignored. "During model projection the camera position is allowed to adjust within 5 mm to
find the position with greatest intersection" (Sec. 5.4.1): a small grid of camera
shifts of the camera within a 5 mm disc of its image plane is searched and the best IoU kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phenoskel.classes import BACKGROUND, CANE
from phenoskel.geometry import PinholeCamera, invert_pose, make_pose, transform_points

# Fig. 5.9 colours (RGB)
MATCH_COLOR = (40, 200, 40)  # green: model and cane segmentation agree
MISSED_COLOR = (255, 150, 0)  # orange: cane segmentation with no projected model
FALSE_COLOR = (220, 30, 30)  # red: projected model with no segmentation


@dataclass(frozen=True)
class ReprojectionConfig:
    """Options of :func:`reprojection_iou`. Lengths in metres."""

    max_shift: float = 0.005  # camera may move within 5 mm, Sec. 5.4.1
    shift_steps: int = 11  # grid values per axis in [-max_shift, max_shift], 1 mm apart (ours)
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

    The search is fast and the answer exact: a camera shift ``(sx, sy)`` moves the projection
    of a point at depth ``z`` by ``(-fx sx / z, -fy sy / z)`` pixels, so every shift of the grid
    is scored by translating one rendering by the whole-pixel shift seen at the skeleton's
    median depth; the grid shifts of the best translation are then rendered exactly, and the
    best exact IoU is kept (the unshifted camera's if none beats it).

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
    T_world_cam = np.asarray(T_world_cam, dtype=float)
    base = render_segments(start, end, radius, camera, T_world_cam, config=config)
    iou, inter, union = mask_iou(base, class_map)
    unshifted = ReprojectionResult(iou, inter, union, np.zeros(3), base)
    depth = _median_depth(start, end, T_world_cam)
    if config.max_shift == 0 or config.shift_steps < 2 or not np.isfinite(depth):
        return unshifted
    best = unshifted
    for shift in _best_shifts(base, class_map, camera, depth, config):
        model = render_segments(start, end, radius, camera, T_world_cam @ make_pose(np.eye(3), shift), config=config)
        iou, inter, union = mask_iou(model, class_map)
        if np.isfinite(iou) and not iou <= best.iou:
            best = ReprojectionResult(iou, inter, union, shift, model)
    return best


def _best_shifts(base, class_map, camera, depth, config) -> list[np.ndarray]:
    """The non-zero grid shifts whose whole-pixel translation of ``base`` scores best."""
    groups: dict[tuple[int, int], list[np.ndarray]] = {}
    for shift in _shift_grid(config):
        key = (int(round(-camera.fx * shift[0] / depth)), int(round(-camera.fy * shift[1] / depth)))
        groups.setdefault(key, []).append(shift)
    scores = {key: mask_iou(_translate(base, *key), class_map)[0] for key in groups}
    finite = {key: v for key, v in scores.items() if np.isfinite(v)}
    if not finite:
        return []
    best = max(finite, key=finite.get)
    return [shift for shift in groups[best] if np.any(shift)]


def _translate(mask: np.ndarray, du: int, dv: int) -> np.ndarray:
    """``mask`` moved by (du, dv) pixels (columns, rows), zero-filled."""
    out = np.zeros_like(mask)
    h, w = mask.shape
    if abs(du) >= w or abs(dv) >= h:
        return out
    out[max(dv, 0): h + min(dv, 0), max(du, 0): w + min(du, 0)] = mask[max(-dv, 0): h - max(dv, 0), max(-du, 0): w - max(du, 0)]
    return out


def _median_depth(start, end, T_world_cam) -> float:
    start, end = np.asarray(start, float).reshape(-1, 3), np.asarray(end, float).reshape(-1, 3)
    if len(start) == 0:
        return float("nan")
    z = transform_points(invert_pose(T_world_cam), 0.5 * (start + end))[:, 2]
    z = z[z > 0]
    return float(np.median(z)) if len(z) else float("nan")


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


def _shift_grid(config: ReprojectionConfig) -> np.ndarray:
    """Camera shifts in the image plane (x, y of the camera frame) within the 5 mm disc.

    A shift along the optical axis only rescales the projection by about 0.5 % at 1 m, far
    below a pixel for a cane, so it is not searched.
    """
    values = np.linspace(-config.max_shift, config.max_shift, config.shift_steps)
    grid = np.stack(np.meshgrid(values, values, [0.0], indexing="ij"), -1).reshape(-1, 3)
    grid = grid[np.linalg.norm(grid, axis=1) <= config.max_shift * (1 + 1e-9)]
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
    """Mark the pixels whose centre lies within the tube's projected radius of its 2D axis.

    Vectorised over all segments at once: every segment contributes the pixels of its
    bounding box, and each candidate pixel is tested against its own segment.
    """
    uv_a, z_a = camera.project(a)
    uv_b, z_b = camera.project(b)
    r_a = np.maximum(camera.fx * radius / z_a, min_radius_px)
    r_b = np.maximum(camera.fx * radius / z_b, min_radius_px)
    reach = np.maximum(r_a, r_b)[:, None]
    low = np.maximum(np.floor(np.minimum(uv_a, uv_b) - reach), 0).astype(np.int64)
    high = np.minimum(np.ceil(np.maximum(uv_a, uv_b) + reach), [camera.width - 1, camera.height - 1]).astype(np.int64)
    box = np.maximum(high - low + 1, 0)  # (E, 2) width, height; 0 when off the image
    count = box[:, 0] * box[:, 1]
    if count.sum() == 0:
        return
    seg = np.repeat(np.arange(len(a)), count)
    k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    u = low[seg, 0] + k % box[seg, 0]
    v = low[seg, 1] + k // box[seg, 0]
    d = (uv_b - uv_a)[seg]
    pu, pv = u - uv_a[seg, 0], v - uv_a[seg, 1]
    t = np.clip((pu * d[:, 0] + pv * d[:, 1]) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
    dist2 = (pu - t * d[:, 0]) ** 2 + (pv - t * d[:, 1]) ** 2
    r = r_a[seg] + t * (r_b[seg] - r_a[seg])
    inside = dist2 <= r * r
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
