"""Skeleton radii from the widths of the cane masks (phenoskel.vine.mask_radius)."""

import numpy as np
import pytest

from phenoskel.geometry import PinholeCamera, look_at
from phenoskel.skeleton.bridge import MaskView
from phenoskel.vine.mask_radius import mask_radii

CAMERA = PinholeCamera.from_fov(width=612, height=512, hfov_deg=70)
POSE = look_at([0.0, -1.0, 0.0], [0.0, 0.0, 0.0])


def _render(start, end, radius):
    """Mask of the pixels whose ray meets the plane y = 0 within ``radius`` of the segment."""
    rays = CAMERA.pixel_rays() @ POSE[:3, :3].T
    origin = POSE[:3, 3]
    hit = origin + (-origin[1] / rays[..., 1])[..., None] * rays
    axis = (end - start) / np.linalg.norm(end - start)
    t = np.clip((hit - start) @ axis, 0, np.linalg.norm(end - start))
    return np.linalg.norm(hit - (start + t[..., None] * axis), axis=-1) <= radius


@pytest.mark.parametrize("radius", [0.002, 0.004])
def test_radii_of_canes_at_any_angle_come_within_15_percent(radius):
    rng = np.random.default_rng(1)
    errors = []
    for angle in rng.uniform(0, np.pi, 12):
        direction = np.array([np.cos(angle), 0.0, np.sin(angle)])
        start, end = -0.1 * direction, 0.1 * direction
        mask = _render(start, end, radius)
        errors.append(mask_radii(start[None], end[None], [MaskView(CAMERA, POSE, mask)])[0] / radius - 1)
    assert abs(np.median(errors)) < 0.15  # 1.8 and 3.5 px wide at 1 m


def test_unmeasured_segments_give_nan_and_a_cane_in_front_is_not_measured():
    start, end = np.array([-0.1, 0, 0.0]), np.array([0.1, 0, 0.0])
    mask = _render(start, end, 0.004)
    away = np.array([[-0.1, 0, 0.5]]), np.array([[0.1, 0, 0.5]])  # projects onto no mask pixel
    assert np.isnan(mask_radii(*away, [MaskView(CAMERA, POSE, mask)])[0])
    assert np.isnan(mask_radii(start[None], end[None], [])[0])
    # The stereo depth at the cane's pixels says a surface 20 cm nearer: not this cane's pixels.
    nearer = np.full(mask.shape, 0.8)
    assert np.isnan(mask_radii(start[None], end[None], [MaskView(CAMERA, POSE, mask, nearer)])[0])
    agreeing = np.full(mask.shape, 1.0)
    assert mask_radii(start[None], end[None], [MaskView(CAMERA, POSE, mask, agreeing)])[0] == pytest.approx(0.004, rel=0.15)
    # A run that does not end inside the window is not a width.
    full = np.ones_like(mask)
    assert np.isnan(mask_radii(start[None], end[None], [MaskView(CAMERA, POSE, full)])[0])
    with pytest.raises(ValueError, match="starts"):
        mask_radii(np.zeros((2, 3)), np.zeros((1, 3)), [])
