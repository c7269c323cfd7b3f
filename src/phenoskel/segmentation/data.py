"""Labelled vine images: discovery, validation, the 70/20/10 split by vine, training crops.

Folder layout read by :func:`find_labelled_images` (what a user with real annotations has)::

    root/
      images/<name>.png     RGB image (any format OpenCV reads: .png, .jpg, .tif)
      labels/<name>.png     uint8 class ids of the same size (0 background, 1 cane, 2 cordon,
                            3 post, 4 leaf, 5 sign; 255 = unlabelled, ignored)
      groups.csv            optional, lines ``<name>,<vine id>``

Images of one vine must stay in one split (Sec. 4.3.1 notes the thesis's split did not). The
vine of an image is read from ``groups.csv``; without it, it is the part of the name before the
first ``_`` (``vine012_cam3.png`` -> ``vine012``).

Scans in the phenoskel scan format (``docs/scan_format.md``, written by ``phenoskel synth
vines``) are read too: ``root`` may be one scan folder (with ``scan.json``) or a dataset of
them. Each frame's ``left.png`` with its ``class.png`` is one labelled image named
``<scan>/<frame>``, and the vine is the scan.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from phenoskel.segmentation import CLASS_NAMES, IGNORE_INDEX
from phenoskel.segmentation.augment import AugmentConfig, augment_crop

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


@dataclass(frozen=True)
class LabelledImage:
    """One image file, its label file, the vine (group) it shows and a unique name."""

    name: str
    image_path: Path
    label_path: Path
    group: str


@dataclass(frozen=True)
class Split:
    """Train / validation / test lists of a labelled set (Sec. 4.3.1)."""

    train: list[LabelledImage]
    val: list[LabelledImage]
    test: list[LabelledImage]

    def get(self, name: str) -> list[LabelledImage]:
        if name not in ("train", "val", "test"):
            raise ValueError(f"split must be 'train', 'val' or 'test', got {name!r}")
        return getattr(self, name)


def find_labelled_images(root: str | Path) -> list[LabelledImage]:
    """List the labelled images under ``root``.

    Reads the ``images/`` + ``labels/`` layout of this module's docstring or, when ``root``
    is a scan or a dataset of scans (``scan.json``), the frames' left images and class maps.

    Raises
    ------
    FileNotFoundError
        If ``root`` does not exist, or an image has no label file.
    ValueError
        If no labelled image is found.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"labelled-image folder {root} does not exist")
    scans = scan_folders(root)
    if scans:
        samples = [sample for scan in scans for sample in _find_scan_frames(scan)]
    elif (root / "images").is_dir():
        samples = _find_folder_layout(root)
    else:
        raise FileNotFoundError(f"{root} has no images/ folder (expected {root}/images and {root}/labels) and no scans (scan.json)")
    if not samples:
        raise ValueError(f"no labelled images found under {root} (expected {root}/images and {root}/labels)")
    return samples


def _find_folder_layout(root: Path) -> list[LabelledImage]:
    groups = read_groups(root / "groups.csv", fields=("vine id",))
    return [LabelledImage(image.stem, image, label, groups.get(image.stem, (image.stem.split("_")[0],))[0])
            for image, label in paired_images(root, "labels", what="label file")]


def paired_images(root: Path, partner: str, *, what: str) -> list[tuple[Path, Path]]:
    """(image, partner file) of every image in ``root/images``, sorted, whose partner is
    ``root/<partner>/<stem>.png`` (a label or instance map); an image without one is an error
    naming both files."""
    images = sorted(p for p in (root / "images").iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    pairs = []
    for image_path in images:
        other = root / partner / f"{image_path.stem}.png"
        if not other.is_file():
            raise FileNotFoundError(f"image {image_path} has no {what} {other}")
        pairs.append((image_path, other))
    return pairs


def scan_folders(root: Path) -> list[Path]:
    """``root`` itself if it is a scan (has ``scan.json``), else its scan subfolders."""
    if (root / "scan.json").is_file():
        return [root]
    # hidden folders are skipped: a ``.<name>.partial`` is a scan still being written
    return sorted(p.parent for p in root.glob("*/scan.json") if not p.parent.name.startswith("."))


def scan_frames(scan: Path) -> list[tuple[str, Path]]:
    """(frame name, frame folder) of every frame listed in ``scan/scan.json``, each confined
    to the scan (:func:`phenoskel.datasets.schema.confine`)."""
    from phenoskel.datasets.synthetic import scan_frame_folders

    return scan_frame_folders(scan)


def _find_scan_frames(scan: Path) -> list[LabelledImage]:
    from phenoskel.datasets.synthetic import scan_kind

    kind = scan_kind(scan)
    if kind != "vine":  # other crops' class maps use other class ids
        raise ValueError(f"{scan / 'scan.json'}: a {kind} scan; cane segmentation trains on vine scans")
    samples = []
    for frame, folder in scan_frames(scan):
        if not (folder / "class.png").is_file():
            raise FileNotFoundError(f"frame {folder} has no class label map {folder / 'class.png'}")
        samples.append(LabelledImage(f"{scan.name}/{frame}", folder / "left.png", folder / "class.png", scan.name))
    return samples


def read_groups(path: Path, *, fields: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """The optional ``groups.csv`` of a labelled-image folder: ``{name: (field, ...)}`` from
    lines ``<name>,<field>,...`` (``#`` lines are comments); no file gives ``{}``."""
    import io

    from phenoskel.datasets.io import read_text

    if not path.is_file():
        return {}
    try:
        rows = [row for row in csv.reader(io.StringIO(read_text(path), newline="")) if row and not row[0].startswith("#")]
    except csv.Error as exc:
        raise ValueError(f"{path}: not a readable CSV file ({exc})") from None
    bad = [row for row in rows if len(row) != 1 + len(fields)]
    if bad:
        layout = ",".join(["<name>", *(f"<{f}>" for f in fields)])
        raise ValueError(f"{path}: every line must be '{layout}', got {bad[0]}")
    return {row[0].strip(): tuple(value.strip() for value in row[1:]) for row in rows}


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as an (H, W, 3) RGB uint8 array."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path} (missing or not an image)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_label(path: str | Path) -> np.ndarray:
    """Read a class-id PNG as an (H, W) uint8 array and check its values are class ids."""
    label = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if label is None:
        raise FileNotFoundError(f"cannot read label map {path} (missing or not an image)")
    if label.ndim != 2 or label.dtype != np.uint8:
        raise ValueError(f"label map {path} must be a single-channel uint8 PNG, got shape {label.shape} {label.dtype}")
    bad = np.setdiff1d(np.unique(label), [*range(len(CLASS_NAMES)), IGNORE_INDEX])
    if bad.size:
        raise ValueError(f"label map {path} has values {bad.tolist()} that are not class ids 0..{len(CLASS_NAMES) - 1} or {IGNORE_INDEX}")
    return label


def read_pair(sample: LabelledImage) -> tuple[np.ndarray, np.ndarray]:
    """Read an image and its label map, checking they have the same size."""
    image, label = read_image(sample.image_path), read_label(sample.label_path)
    if image.shape[:2] != label.shape:
        raise ValueError(
            f"image {sample.image_path} is {image.shape[1]}x{image.shape[0]} but its label "
            f"{sample.label_path} is {label.shape[1]}x{label.shape[0]}"
        )
    return image, label


def split_by_vine(
    samples: list[LabelledImage], *, fractions: tuple[float, float, float] = (0.7, 0.2, 0.1), seed: int = 0
) -> Split:
    """Split into train / val / test by vine, so no vine appears in two splits.

    Vines are shuffled with ``seed`` and taken in turn into train until it holds
    ``fractions[0]`` of the images, then into val up to ``fractions[0] + fractions[1]``; the
    rest is test (70/20/10 as in Sec. 4.3.1). With three or more vines every split gets at
    least one.

    Examples
    --------
    >>> s = [LabelledImage(f"{i}", Path(f"{i}.png"), Path(f"{i}.png"), f"v{i // 2}") for i in range(20)]
    >>> split = split_by_vine(s, seed=0)
    >>> len(split.train), len(split.val), len(split.test)
    (14, 4, 2)
    """
    if len(fractions) != 3 or min(fractions) < 0 or not np.isclose(sum(fractions), 1.0):
        raise ValueError(f"fractions must be three non-negative numbers summing to 1, got {fractions}")
    if not samples:
        raise ValueError("cannot split an empty list of labelled images")
    by_vine: dict[str, list[LabelledImage]] = {}
    for sample in samples:
        by_vine.setdefault(sample.group, []).append(sample)
    vines = sorted(by_vine)
    order = np.random.default_rng(seed).permutation(len(vines))
    vines = [vines[i] for i in order]
    total = len(samples)
    bounds = (fractions[0] * total, (fractions[0] + fractions[1]) * total)
    parts: list[list[LabelledImage]] = [[], [], []]
    count = 0
    for i, vine in enumerate(vines):
        remaining = len(vines) - i
        part = 0 if count < bounds[0] - 1e-9 else 1 if count < bounds[1] - 1e-9 else 2
        # Keep one vine for each later split that is still empty.
        part = max(part, min(2, 3 - remaining)) if len(vines) >= 3 else part
        parts[part].extend(by_vine[vine])
        count += len(by_vine[vine])
    return Split(*parts)


def spread_over_vines(samples: list[LabelledImage], n: int, *, seed: int = 0) -> list[LabelledImage]:
    """``n`` of ``samples`` spread as evenly as possible over their vines: the vines in turn
    (in a seeded order), a random image of each, until ``n`` are chosen.

    The training subsets of the Ch. 4 data regime (64 images, Sec. 4.3.1) and of a data-size
    curve, so a small subset still sees as many vines as it can. Fewer samples than ``n`` is an
    error, so a subset never silently holds less than asked for.

    Examples
    --------
    >>> s = [LabelledImage(f"{i}", Path(f"{i}.png"), Path(f"{i}.png"), f"v{i // 4}") for i in range(12)]
    >>> sorted({x.group for x in spread_over_vines(s, 3)})
    ['v0', 'v1', 'v2']
    """
    if not 1 <= n <= len(samples):
        raise ValueError(f"cannot take {n} images from {len(samples)} (need 1..{len(samples)})")
    rng = np.random.default_rng(seed)
    by_vine: dict[str, list[LabelledImage]] = {}
    for sample in samples:
        by_vine.setdefault(sample.group, []).append(sample)
    queues = [list(by_vine[v]) for v in sorted(by_vine)]
    for queue in queues:
        rng.shuffle(queue)
    order = rng.permutation(len(queues))
    chosen: list[LabelledImage] = []
    while len(chosen) < n:
        for i in order:
            if queues[i] and len(chosen) < n:
                chosen.append(queues[i].pop())
    return chosen


class CropDataset:
    """Random augmented training crops from a list of in-memory labelled images.

    Item ``i`` of epoch ``e`` is a pure function of ``(seed, e, i)``, so training is
    reproducible and a resumed run sees the same crops as an uninterrupted one. With
    probability ``rare_class_prob`` a crop is centred on a pixel of a non-background class,
    which over-samples thin and rare classes (canes, signs). ``centring`` says how that class
    is drawn: ``"image"`` picks a random image, then one of the classes it shows;
    ``"class"`` picks one of the classes of the whole set first, then an image showing it, so
    a class that only a few images show (the sign) is centred as often as the cane.

    Parameters
    ----------
    images, labels : lists of arrays
        RGB uint8 (H, W, 3) images and their (H, W) uint8 label maps.
    crop_size : int
        Side of the square crops, pixels.
    length : int
        Crops per epoch.
    augment : AugmentConfig
        Augmentations applied to every crop.
    seed : int
        Seed of the crop sequence.
    rare_class_prob : float
        Chance of a class-centred crop.
    centring : {"image", "class"}
        How the class of a class-centred crop is drawn (see above); "class" is the default of
        ``TrainConfig.crop_centring`` too.
    """

    def __init__(
        self,
        images: list[np.ndarray],
        labels: list[np.ndarray],
        *,
        crop_size: int,
        length: int,
        augment: AugmentConfig,
        seed: int = 0,
        rare_class_prob: float = 0.5,
        centring: str = "class",
    ):
        if not images or len(images) != len(labels):
            raise ValueError(f"need as many labels as images and at least one, got {len(images)} and {len(labels)}")
        if centring not in ("image", "class"):
            raise ValueError(f"centring must be 'image' or 'class', got {centring!r}")
        self.images, self.labels = images, labels
        self.crop_size, self.length, self.augment = crop_size, length, augment
        self.seed, self.rare_class_prob, self.centring, self.epoch = seed, rare_class_prob, centring, 0
        self._class_pixels = [_class_pixels(label, seed) for label in labels]
        self._images_of_class: dict[int, list[int]] = {}
        for k, pixels in enumerate(self._class_pixels):
            for c in pixels:
                self._images_of_class.setdefault(c, []).append(k)
        self._classes = sorted(self._images_of_class)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng((self.seed, self.epoch, index))
        k = int(rng.integers(len(self.images)))
        center = None
        if rng.random() < self.rare_class_prob and self._class_pixels[k]:
            if self.centring == "class":
                c = self._classes[int(rng.integers(len(self._classes)))]
                showing = self._images_of_class[c]
                k = showing[int(rng.integers(len(showing)))]
            else:
                c = list(self._class_pixels[k])[int(rng.integers(len(self._class_pixels[k])))]
            pixels = self._class_pixels[k][c]
            center = tuple(int(v) for v in pixels[int(rng.integers(len(pixels)))])
        return augment_crop(
            self.images[k], self.labels[k], crop_size=self.crop_size, center=center, config=self.augment, rng=rng
        )

    def batch(self, indices: range | list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Stack items into (B, H, W, 3) images and (B, H, W) labels."""
        items = [self[i] for i in indices]
        return np.stack([i for i, _ in items]), np.stack([l for _, l in items])


def _class_pixels(label: np.ndarray, seed: int, per_class: int = 4096) -> dict[int, np.ndarray]:
    """Up to ``per_class`` (row, col) pixels of each non-background class in ``label``, by class id."""
    rng = np.random.default_rng(seed)
    out = {}
    for c in range(1, len(CLASS_NAMES)):
        rows, cols = np.nonzero(label == c)
        if rows.size:
            keep = rng.choice(rows.size, size=min(per_class, rows.size), replace=False)
            out[c] = np.stack([rows[keep], cols[keep]], axis=1)
    return out
