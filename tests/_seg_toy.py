"""Tiny synthetic vine-like images for the segmentation tests (no generator needed).

Dark background, a thick horizontal bar (cordon), a vertical bar (post), thin bright curves
(canes), a few blobs (leaves) and a small white square (sign).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

COLOURS = {1: (200, 150, 60), 2: (120, 70, 30), 3: (150, 150, 170), 4: (40, 160, 40), 5: (250, 250, 250)}


def toy_scene(seed: int, h: int = 64, w: int = 80) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    label = np.zeros((h, w), np.uint8)
    x_post = int(rng.integers(w // 4, 3 * w // 4))
    cv2.rectangle(label, (x_post - 3, h // 3), (x_post + 3, h - 1), 3, -1)
    y_cordon = int(rng.integers(h // 4, h // 2))
    cv2.rectangle(label, (0, y_cordon - 2), (w - 1, y_cordon + 2), 2, -1)
    for _ in range(4):
        x0 = int(rng.integers(0, w))
        points = np.array([[x0 + int(rng.integers(-10, 10)) * t // 4, y_cordon - 3 - t * (y_cordon - 2) // 4] for t in range(5)], np.int32)
        cv2.polylines(label, [points], False, 1, 1)
    for _ in range(2):
        cv2.circle(label, (int(rng.integers(0, w)), int(rng.integers(h // 2, h))), 3, 4, -1)
    sx, sy = int(rng.integers(0, w - 6)), int(rng.integers(h // 2, h - 6))
    cv2.rectangle(label, (sx, sy), (sx + 5, sy + 5), 5, -1)
    image = np.full((h, w, 3), 20, np.uint8)
    for c, colour in COLOURS.items():
        image[label == c] = colour
    noise = rng.integers(-10, 11, size=image.shape)
    return np.clip(image.astype(int) + noise, 0, 255).astype(np.uint8), label


def write_toy_folder(root: Path, *, vines: int = 4, views: int = 2, h: int = 64, w: int = 80) -> Path:
    """Write ``root/images/vine<v>_<k>.png`` + ``root/labels/...`` and return ``root``."""
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "labels").mkdir(parents=True, exist_ok=True)
    for v in range(vines):
        for k in range(views):
            image, label = toy_scene(100 * v + k, h, w)
            cv2.imwrite(str(root / "images" / f"vine{v}_{k}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(root / "labels" / f"vine{v}_{k}.png"), label)
    return root
