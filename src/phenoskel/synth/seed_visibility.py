"""Which seeds a view sees: the 20 % rule of the panicle ground truth.

A seed is *visible in a view* when at least ``min_fraction`` (20 %) of its projected area is
unoccluded there. The unoccluded area is the seed's pixel count in the view's seed-instance
mask; the full projected area is computed analytically. The perspective image of an ellipsoid
is an ellipse (the conic of its tangent cone from the camera centre), whose area in pixels
follows from the conic's matrix in closed form, for all seeds of a view at once. This is
chosen over rasterising each seed's triangles alone because it costs a few microseconds per
seed and view at any resolution, needs no renderer, works from the ground-truth file alone
(seed ellipsoids, view poses, intrinsics), and is the area of the seed as the truth defines it
(an ellipsoid), not of its 80-triangle mesh. The mesh is scaled so its mean projected area is
the ellipsoid's (:func:`phenoskel.synth.panicles.seed_template`); the tests check the
analytic area against the pixel count of a seed rendered alone.

Pixels outside the image count as not seen: a seed cut by the image border needs 20 % of its
whole area inside the image and unoccluded.

Examples
--------
>>> import numpy as np
>>> K = np.array([[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]])
>>> area = projected_seed_areas(np.array([[0.0, 0, 1.0]]), np.eye(3)[None], np.full((1, 3), 0.002), K, np.eye(4))
>>> round(float(area[0]), 1)  # a 2 mm sphere 1 m away: pi * (1000 * 0.002)^2 px, nearly
12.6
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from phenoskel.datasets.scan import PanicleGroundTruth
from phenoskel.geometry import invert_pose

MIN_FRACTION = 0.2  # Sec. 3.2 ground truth: a seed is seen where 20 % of it is unoccluded


@dataclass
class SeedVisibility:
    """Visibility of every seed in a set of views.

    Attributes
    ----------
    view_names : list of str
    pixels : (V, N) int, unoccluded pixels of each seed in each view's mask
    area : (V, N) float, full projected area in pixels (0 behind the camera)
    fraction : (V, N) float, ``pixels / area`` (0 where the area is 0)
    visible : (V, N) bool, ``fraction >= min_fraction``
    """

    view_names: list[str]
    pixels: np.ndarray
    area: np.ndarray
    fraction: np.ndarray
    visible: np.ndarray

    @property
    def visible_anywhere(self) -> np.ndarray:
        """(N,) bool: seeds visible in at least one of the views."""
        return self.visible.any(axis=0)

    @property
    def visible_seeds(self) -> int:
        return int(self.visible_anywhere.sum())


def seed_visibility(
    truth: PanicleGroundTruth,
    *,
    views: Sequence[int] | Sequence[str] | None = None,
    masks: Sequence[np.ndarray] | None = None,
    min_fraction: float = MIN_FRACTION,
) -> SeedVisibility:
    """Which seeds each view sees (at least ``min_fraction`` of the projected area unoccluded).

    Parameters
    ----------
    truth : PanicleGroundTruth
        Seeds, view poses and intrinsics; ``truth.seed_pixels`` holds the per-view pixel
        counts unless ``masks`` are given.
    views : sequence of int or str, optional
        A subset of the truth's views (indices or names), e.g. the ~85 views the reconstruction
        keeps; all views by default.
    masks : sequence of (H, W) uint16 arrays, optional
        Seed-instance masks of the chosen views (seed ``i`` has id ``i + 1``), used instead of
        the stored pixel counts.
    min_fraction : float
        The visibility threshold, in (0, 1].

    Returns
    -------
    SeedVisibility
    """
    if not 0.0 < min_fraction <= 1.0:
        raise ValueError(f"seed_visibility: min_fraction must be in (0, 1], got {min_fraction}")
    index = _view_indices(truth, views)
    n = truth.seed_count
    if masks is not None:
        if len(masks) != len(index):
            raise ValueError(f"seed_visibility: got {len(masks)} masks for {len(index)} views")
        pixels = np.stack([seed_pixel_counts(m, n) for m in masks]) if len(index) else np.zeros((0, n), np.int64)
    else:
        if truth.seed_pixels is None:
            raise ValueError("seed_visibility: the ground truth has no seed pixel counts; pass the views' masks")
        pixels = np.asarray(truth.seed_pixels)[index].astype(np.int64)
    area = np.zeros((len(index), n))
    for row, v in enumerate(index):
        area[row] = projected_seed_areas(truth.seed_centres, truth.seed_rotations, truth.seed_semi_axes,
                                         truth.camera_matrix, truth.view_poses[v])
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = np.where(area > 0, pixels / area, 0.0)
    return SeedVisibility([truth.view_names[v] for v in index], pixels, area, fraction, fraction >= min_fraction)


def seed_pixel_counts(mask: np.ndarray, n_seeds: int) -> np.ndarray:
    """(n_seeds,) pixels of each seed id 1 ... n_seeds in a seed-instance mask."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"seed_pixel_counts: expected an (H, W) mask, got shape {mask.shape}")
    counts = np.bincount(mask.ravel().astype(np.int64), minlength=n_seeds + 1)
    if len(counts) > n_seeds + 1:
        raise ValueError(f"seed_pixel_counts: mask holds id {len(counts) - 1} beyond the {n_seeds} seeds")
    return counts[1:]


def projected_seed_areas(
    centres: np.ndarray, rotations: np.ndarray, semi_axes: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray
) -> np.ndarray:
    """Area in pixels of each ellipsoid's perspective image (an ellipse), as if nothing occluded it.

    Parameters
    ----------
    centres : (N, 3), rotations : (N, 3, 3), semi_axes : (N, 3)
        Ellipsoids ``c + R (a * u)``, |u| = 1, world frame, metres.
    K : (3, 3) camera matrix, pixels.
    T_world_cam : (4, 4) world-from-camera pose.

    Returns
    -------
    (N,) float: pixels; 0 for seeds not wholly in front of the camera.
    """
    T_cam_world = invert_pose(np.asarray(T_world_cam, float))
    R_cw = T_cam_world[:3, :3]
    c = np.asarray(centres, float) @ R_cw.T + T_cam_world[:3, 3]
    R = np.einsum("ij,njk->nik", R_cw, np.asarray(rotations, float))
    # Quadric (x - c)^T M (x - c) = 1 with M = R diag(1 / a^2) R^T.
    M = np.einsum("nij,nj,nkj->nik", R, 1.0 / np.asarray(semi_axes, float) ** 2, R)
    Mc = np.einsum("nij,nj->ni", M, c)
    k = np.einsum("ni,ni->n", c, Mc) - 1.0  # > 0: the camera centre is outside the ellipsoid
    # Tangent cone from the camera centre: d^T (Mc Mc^T - k M) d = 0, d = K^-1 (u, v, 1).
    cone = Mc[:, :, None] * Mc[:, None, :] - k[:, None, None] * M
    K_inv = np.linalg.inv(np.asarray(K, float))
    C = np.einsum("ji,njk,kl->nil", K_inv, cone, K_inv)
    A = C[:, :2, :2]
    b = C[:, :2, 2]
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] ** 2
    ok = (k > 0) & (det > 0) & (c[:, 2] > 0)
    area = np.zeros(len(c))
    if ok.any():
        A_ok, b_ok = A[ok], b[ok]
        centre = -np.linalg.solve(A_ok, b_ok[:, :, None])[:, :, 0]
        value = C[ok, 2, 2] + np.einsum("ni,ni->n", b_ok, centre)  # the conic at the ellipse centre
        area[ok] = np.pi * np.abs(value) / np.sqrt(det[ok])
    return area


def _view_indices(truth: PanicleGroundTruth, views) -> list[int]:
    if views is None:
        return list(range(len(truth.view_names)))
    index = []
    for v in views:
        if isinstance(v, str):
            if v not in truth.view_names:
                raise ValueError(f"seed_visibility: no view {v!r} in the ground truth")
            index.append(truth.view_names.index(v))
        else:
            if not 0 <= int(v) < len(truth.view_names):
                raise ValueError(f"seed_visibility: view index {v} out of range 0..{len(truth.view_names) - 1}")
            index.append(int(v))
    return index
