"""Drawn-ellipse stand-ins for sorghum seed images (until the panicle generator's images exist).

Touching, partly overlapping ellipses of seed size (10-25 px across at 1440x1080, scaled with
the image) in seed colours on a black background with a dim "rachis" stripe, flash-like
shading and sensor noise. Used by the seed benchmarks only; the tests draw their own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from skimage.draw import ellipse, line_aa

SEED_COLOURS = [(205, 170, 110), (180, 90, 50), (230, 215, 170), (140, 70, 40), (200, 140, 60)]


def draw_seed_image(seed: int, *, shape: tuple[int, int] = (270, 360), clusters: int = 6, per_cluster: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8 image, uint16 instance map) of touching ellipses drawn back to front.

    Seeds are drawn in clusters along random walks so most touch a neighbour; later seeds hide
    parts of earlier ones (their visible part keeps the earlier id).
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    image = np.zeros((h, w, 3), np.float32)
    instances = np.zeros((h, w), np.uint16)
    # a dim stalk behind the seeds: bright structure that is not a seed
    for _ in range(2):
        r0, c0, r1, c1 = int(rng.integers(0, h)), 0, int(rng.integers(0, h)), w - 1
        for width in range(-1, 2):
            rr, cc, val = line_aa(min(h - 1, max(0, r0 + width)), c0, min(h - 1, max(0, r1 + width)), c1)
            image[rr, cc] = np.maximum(image[rr, cc], val[:, None] * np.array([90, 80, 50]))
    species_colour = np.array(SEED_COLOURS[seed % len(SEED_COLOURS)], np.float32)
    next_id = 1
    for _ in range(clusters):
        r, c = rng.uniform(0.1 * h, 0.9 * h), rng.uniform(0.1 * w, 0.9 * w)
        heading = rng.uniform(0, 2 * np.pi)
        for _ in range(per_cluster):
            a, b = rng.uniform(5.0, 10.0), rng.uniform(3.5, 6.0)  # semi-axes, px
            rr, cc = ellipse(r, c, a, b, shape=shape, rotation=rng.uniform(0, np.pi))
            if rr.size == 0:
                break
            colour = species_colour * rng.uniform(0.8, 1.1)
            # flash shading: brighter towards the seed's top left
            shade = 1.0 - 0.35 * np.clip(np.hypot(rr - (r - a / 3), cc - (c - b / 3)) / a, 0, 1)
            image[rr, cc] = colour[None] * shade[:, None]
            instances[rr, cc] = next_id
            next_id += 1
            heading += rng.normal(0, 0.8)
            step = rng.uniform(0.9, 1.5) * b * 1.6
            r, c = r + step * np.sin(heading), c + step * np.cos(heading)
    image += rng.normal(0, 6, image.shape)
    image = np.clip(image, 0, 255).astype(np.uint8)
    return image, _drop_slivers(instances)


def _drop_slivers(instances: np.ndarray, min_area: int = 12) -> np.ndarray:
    """A hidden seed keeps only its largest visible piece, and a seed whose visible part is a
    sliver is not labelled (as a person labelling the image would do)."""
    from scipy import ndimage
    from skimage.segmentation import relabel_sequential

    instances = instances.copy()
    for i, box in enumerate(ndimage.find_objects(instances.astype(np.int32)), start=1):
        if box is None:
            continue
        pieces, n = ndimage.label(instances[box] == i)
        if n > 1:
            largest = 1 + int(np.argmax(np.bincount(pieces.ravel())[1:]))
            instances[box][(pieces > 0) & (pieces != largest)] = 0
    areas = np.bincount(instances.ravel())
    small = areas < min_area
    small[0] = False
    out = np.where(small[instances], 0, instances)
    return relabel_sequential(out)[0].astype(np.uint16)


def write_ellipse_folder(root: Path, *, count: int, first_seed: int = 0, shape=(270, 360), species: int = 5) -> Path:
    """A labelled seed folder (docs/sorghum_seeds.md layout) of ``count`` drawn images, named
    ``sp<k>_p<j>_<i>`` over ``species`` colours."""
    from phenoskel.sorghum.seed_data import write_seed_folder

    items, groups = [], {}
    for i in range(count):
        s = first_seed + i
        name = f"sp{s % species}_p{s}_{i}"
        image, instances = draw_seed_image(s, shape=shape)
        items.append((name, image, instances))
        groups[name] = (f"sp{s % species}", f"sp{s % species}_p{s}")
    return write_seed_folder(root, items, groups=groups)
