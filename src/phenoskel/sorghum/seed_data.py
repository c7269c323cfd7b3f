"""Labelled seed images: discovery, validation, training images spread over species, splits.

Folder layout read by :func:`find_seed_images` (what a user with hand-labelled seeds has)::

    root/
      images/<name>.png      RGB image (.png, .jpg, .tif, ...; an alpha channel is dropped)
      instances/<name>.png   uint16 (or uint8) seed ids of the same size, 0 = no seed
      groups.csv             optional, lines ``<name>,<species>,<panicle>``

Without ``groups.csv`` the species is the part of the name before the first ``_`` and the
panicle the part before the second (``sp03_p07_view012.png`` -> species ``sp03``, panicle
``sp03_p07``).

Scans in the phenoskel scan format (``docs/scan_format.md``; ``phenoskel synth panicles``
writes the seed ids into each frame's ``instance.png``, the ``instance_map`` of
:class:`phenoskel.datasets.Frame`) are read too: ``root`` may be one scan folder or a dataset
of them (:func:`phenoskel.batch.find_scans`). Each frame with an ``instance.png`` is one
labelled image named ``<scan>/<frame>``; the panicle is the scan and the species is
``scan.json``'s ``metadata.species`` when present, else the scan name before its first ``_``.
Frames are read one at a time when needed, not a whole scan at once (85 frames of 1440x1080
stereo pairs would need ~800 MB).

An instance map is checked when it is read: single channel, integer, the image's size, and
its ids must look like seeds: an id covering more than ``max_instance_fraction`` of the image,
or a map where most ids fall into more than ``max_parts`` separate pieces, is a class map or a
binary mask, not seed instances. A single seed in a few pieces is normal: a pedicel or a husk
in front of it cuts its visible part.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from phenoskel.segmentation.data import paired_images, read_groups, scan_folders, scan_frames

MIN_IMAGE_SIDE = 16  # px; smaller images cannot show a seed and its surroundings


@dataclass(frozen=True)
class SeedImage:
    """One labelled image: files, a unique name, the species and panicle it shows."""

    name: str
    image_path: Path
    instance_path: Path
    species: str
    panicle: str


def find_seed_images(root: str | Path) -> list[SeedImage]:
    """List the labelled seed images under ``root`` (layouts of this module's docstring).

    Raises
    ------
    FileNotFoundError
        If ``root`` does not exist, or an image has no instance file.
    ValueError
        If no labelled image is found.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"labelled-image folder {root} does not exist")
    scans = scan_folders(root)
    if scans:
        samples = [s for scan in scans for s in _scan_images(scan)]
        if not samples:
            raise ValueError(f"no frame of the scans under {root} has a seed instance map (frames/<frame>/instance.png)")
    elif (root / "images").is_dir():
        samples = _folder_images(root)
    else:
        raise FileNotFoundError(f"{root} has no images/ folder (expected {root}/images and {root}/instances) and no scans (scan.json)")
    if not samples:
        raise ValueError(f"no labelled images found under {root} (expected {root}/images and {root}/instances)")
    return samples


def find_unlabelled_images(root: str | Path) -> list[tuple[str, Path]]:
    """(name, path) of the images to segment: scan frames' left images, ``images/``, or the
    images in ``root`` itself (the rules of :func:`phenoskel.segmentation.infer.find_images`)."""
    from phenoskel.segmentation.infer import find_images

    return find_images(root)


def _scan_images(scan: Path) -> list[SeedImage]:
    from phenoskel.datasets.io import read_json

    index = read_json(scan / "scan.json")
    metadata = index.get("metadata", {}) if isinstance(index, dict) else {}
    species = str(metadata.get("species", scan.name.split("_")[0])) if isinstance(metadata, dict) else scan.name.split("_")[0]
    out = []
    for frame, folder in scan_frames(scan):
        if (folder / "instance.png").is_file():
            out.append(SeedImage(f"{scan.name}/{frame}", folder / "left.png", folder / "instance.png", species, scan.name))
    return out


def _folder_images(root: Path) -> list[SeedImage]:
    groups = read_groups(root / "groups.csv", fields=("species", "panicle"))
    out = []
    for image_path, instance_path in paired_images(root, "instances", what="instance file"):
        parts = image_path.stem.split("_")
        species, panicle = groups.get(image_path.stem, (parts[0], "_".join(parts[:2])))
        out.append(SeedImage(image_path.stem, image_path, instance_path, species, panicle))
    return out


def read_seed_image(path: str | Path) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB; a grey or 16-bit image is an error."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path} (missing or not an image)")
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        channels = 1 if image.ndim == 2 else image.shape[2]
        raise ValueError(f"image {path} has {channels} channel(s); seed images must be RGB (3 channels)")
    if image.dtype != np.uint8:
        raise ValueError(f"image {path} is {image.dtype}; seed images must be 8-bit RGB")
    if min(image.shape[:2]) < MIN_IMAGE_SIDE:
        raise ValueError(f"image {path} is {image.shape[1]}x{image.shape[0]} px, smaller than {MIN_IMAGE_SIDE} px on a side")
    return np.ascontiguousarray(cv2.cvtColor(image[:, :, :3], cv2.COLOR_BGR2RGB))


def check_instances(
    instances: np.ndarray, *, source: str = "instance map", max_instance_fraction: float = 0.25, max_parts: int = 3
) -> np.ndarray:
    """Check that ``instances`` is a seed instance map and return it as int32.

    Raises
    ------
    ValueError
        Naming ``source``, if it is not a 2-D integer array, an id covers more than
        ``max_instance_fraction`` of the image, or most ids fall into more than ``max_parts``
        pieces.

    Examples
    --------
    >>> check_instances(np.array([[0, 1, 0, 0], [0, 0, 0, 2]], np.uint16)).dtype
    dtype('int32')
    """
    instances = np.asarray(instances)
    if instances.ndim != 2:
        raise ValueError(f"{source} must be a single-channel map of seed ids, got shape {instances.shape}")
    if not (np.issubdtype(instances.dtype, np.integer) or instances.dtype == bool):
        raise ValueError(f"{source} must hold integer seed ids, got {instances.dtype}")
    instances = instances.astype(np.int64)
    if instances.size and instances.min() < 0:
        raise ValueError(f"{source} has negative ids; seed ids are 1, 2, ... and 0 is no seed")
    if not instances.any():
        return instances.astype(np.int32)
    if instances.max() > np.iinfo(np.int32).max:
        raise ValueError(f"{source} has ids above {np.iinfo(np.int32).max}")
    areas = np.bincount(instances.ravel())
    areas[0] = 0
    biggest = int(areas.argmax())
    if areas[biggest] > max_instance_fraction * instances.size:
        raise ValueError(
            f"{source}: id {biggest} covers {areas[biggest] / instances.size:.0%} of the image; "
            f"that is a class map or a mask, not seed instances (one id per seed, 0 = no seed)"
        )
    slices = ndimage.find_objects(instances.astype(np.int32))
    pieces = {i: ndimage.label(instances[box] == i)[1] for i, box in enumerate(slices, start=1) if box is not None}
    scattered = [i for i, parts in pieces.items() if parts > max_parts]
    if len(scattered) > 0.5 * len(pieces):
        worst = max(scattered, key=pieces.get)
        raise ValueError(
            f"{source}: {len(scattered)} of {len(pieces)} ids are split into more than {max_parts} pieces "
            f"(id {worst} into {pieces[worst]}); seed instance maps need one id per seed (is it a binary mask or a class map?)"
        )
    return instances.astype(np.int32)


def read_instances(path: str | Path) -> np.ndarray:
    """Read and check a seed instance PNG (uint16 or uint8, 0 = no seed) as (H, W) int32."""
    label = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if label is None:
        raise FileNotFoundError(f"cannot read instance map {path} (missing or not an image)")
    if label.ndim != 2:
        raise ValueError(f"instance map {path} must be a single-channel uint16 PNG of seed ids, got {label.shape[2]} channels")
    if label.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"instance map {path} must be uint16 (or uint8) seed ids, got {label.dtype}")
    return check_instances(label, source=f"instance map {path}")


def read_seed_pair(sample: SeedImage) -> tuple[np.ndarray, np.ndarray]:
    """Image and checked instance map of ``sample``, of one size."""
    image, instances = read_seed_image(sample.image_path), read_instances(sample.instance_path)
    if image.shape[:2] != instances.shape:
        raise ValueError(
            f"image {sample.image_path} is {image.shape[1]}x{image.shape[0]} but its instance map "
            f"{sample.instance_path} is {instances.shape[1]}x{instances.shape[0]}"
        )
    return image, instances


def spread_over_species(samples: list[SeedImage], n: int, *, seed: int = 0) -> list[SeedImage]:
    """``n`` images spread as evenly as possible over the species, then over their panicles.

    Sec. 3.3.1 trains on "ten 1440x1080 sorghum images, spread evenly across different
    species". Species are visited in turn (in a seeded order); within a species, panicles in
    turn; within a panicle, a random image. Fewer than ``n`` images give all of them.

    Examples
    --------
    >>> s = [SeedImage(f"sp{i % 3}_p{i % 6}_{i}", Path("."), Path("."), f"sp{i % 3}", f"p{i % 6}") for i in range(30)]
    >>> sorted({x.species for x in spread_over_species(s, 3)})
    ['sp0', 'sp1', 'sp2']
    """
    if n < 1:
        raise ValueError(f"need n >= 1 images, got {n}")
    rng = np.random.default_rng(seed)
    by_species: dict[str, dict[str, list[SeedImage]]] = {}
    for s in samples:
        by_species.setdefault(s.species, {}).setdefault(s.panicle, []).append(s)
    queues = []
    for species in sorted(by_species):
        panicles = [list(by_species[species][p]) for p in sorted(by_species[species])]
        for images in panicles:
            rng.shuffle(images)
        order = rng.permutation(len(panicles))
        queue, k = [], 0
        while any(panicles):  # round-robin over the species' panicles
            images = panicles[order[k % len(panicles)]]
            if images:
                queue.append(images.pop())
            k += 1
        queues.append(queue)
    species_order = rng.permutation(len(queues))
    chosen: list[SeedImage] = []
    while len(chosen) < n and any(queues):
        for i in species_order:
            if queues[i] and len(chosen) < n:
                chosen.append(queues[i].pop(0))
    return chosen


@dataclass(frozen=True)
class HeldOutSplit:
    """Images to train on (the pool) and the held-out test images."""

    pool: list[SeedImage]
    test: list[SeedImage]
    held_out: list[str]  # the species or panicles of the test set


def held_out_split(samples: list[SeedImage], *, by: str, fraction: float = 0.2, seed: int = 0) -> HeldOutSplit:
    """Hold out whole species (``by="species"``) or whole panicles (``by="panicle"``) for test.

    About ``fraction`` of the groups (at least one, and at least one left to train on) go to
    the test set, so no species (or panicle) is seen in training and testing both.
    """
    if by not in ("species", "panicle"):
        raise ValueError(f"by must be 'species' or 'panicle', got {by!r}")
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction}")
    groups = sorted({getattr(s, by) for s in samples})
    if len(groups) < 2:
        raise ValueError(f"holding out by {by} needs at least 2 {by} values, the images show {len(groups)}")
    k = min(len(groups) - 1, max(1, round(fraction * len(groups))))
    rng = np.random.default_rng(seed)
    held = sorted(groups[i] for i in rng.choice(len(groups), size=k, replace=False))
    test = [s for s in samples if getattr(s, by) in held]
    pool = [s for s in samples if getattr(s, by) not in held]
    return HeldOutSplit(pool, test, held)


def write_seed_folder(root: str | Path, items: list[tuple[str, np.ndarray, np.ndarray]], *, groups: dict[str, tuple[str, str]] | None = None) -> Path:
    """Write ``root/images/<name>.png`` + ``root/instances/<name>.png`` (uint16) and, if given,
    ``root/groups.csv``; returns ``root``. ``items`` are (name, RGB image, instance map)."""
    from phenoskel import atomic
    from phenoskel.datasets.io import write_png

    root = Path(root)
    for name, image, instances in items:
        write_png(root / "images" / f"{name}.png", np.asarray(image, np.uint8))
        write_png(root / "instances" / f"{name}.png", np.asarray(instances).astype(np.uint16))
    if groups:
        atomic.write_text(root / "groups.csv", "".join(f"{n},{s},{p}\n" for n, (s, p) in sorted(groups.items())))
    return root


def describe(samples: list[SeedImage]) -> str:
    """'N images of S species, P panicles' for messages."""
    species = {s.species for s in samples}
    panicles = {s.panicle for s in samples}
    return f"{len(samples)} images of {len(species)} species, {len(panicles)} panicles"


__all__ = [
    "SeedImage", "HeldOutSplit", "find_seed_images", "find_unlabelled_images", "read_seed_image", "read_instances",
    "read_seed_pair", "check_instances", "spread_over_species", "held_out_split", "write_seed_folder", "describe",
]  # fmt: skip
