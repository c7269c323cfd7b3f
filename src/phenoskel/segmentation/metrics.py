"""Segmentation metrics of Sec. 4.3.1: per-class precision, recall, F1, macro-F1, confusion.

``Precision = TP / (TP + FP)``, ``Recall = TP / (TP + FN)``, ``F1 = TP / (TP + (FP + FN) / 2)``;
macro-F1 is the mean of the per-class F1 over the classes that occur in the truth or the
prediction (a class absent from both has no F1 and is left out, reported as NaN). A class
that only the prediction has scores 0 there, so on a few images (a vine without a sign)
macro-F1 reads low while every class in view is well segmented; ``macro_f1_present``, the
mean over the classes with true pixels in the scored images, is reported beside it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from phenoskel import atomic
from phenoskel.segmentation import CLASS_NAMES, IGNORE_INDEX


@dataclass(frozen=True)
class SegmentationScores:
    """Per-class scores (index = class id) and their macro average."""

    precision: list[float]
    recall: list[float]
    f1: list[float]
    support: list[int]  # true pixels per class
    macro_f1: float  # over the classes in the truth or the prediction
    confusion: list[list[int]]  # confusion[true][predicted], pixels
    class_names: list[str]
    macro_f1_present: float = float("nan")  # over the classes with true pixels
    images: int | None = None  # images pooled into the scores, when known

    def to_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        """Per-class F1 in the layout of Table 4.1 (class number, name, F1)."""
        n = len(self.class_names)
        width = max(10, *(len(name) + 1 for name in self.class_names))
        rows = [
            "".join(f"{'Class ' + str(i + 1):<{width}}" for i in range(n)),
            "".join(f"{name:<{width}}" for name in self.class_names),
            "".join(f"{f:<{width}.3f}" for f in self.f1),
        ]
        images = "" if self.images is None else f" ({self.images} images)"
        return "\n".join(rows) + (f"\nmacro-F1 {self.macro_f1:.3f}, over the classes present "
                                   f"{self.macro_f1_present:.3f}{images}")


def confusion_matrix(
    truth: np.ndarray, prediction: np.ndarray, *, num_classes: int = len(CLASS_NAMES), ignore_index: int = IGNORE_INDEX
) -> np.ndarray:
    """Pixel confusion matrix ``C[true, predicted]`` of two label maps of one shape.

    Pixels whose truth is ``ignore_index`` are skipped.

    Examples
    --------
    >>> confusion_matrix(np.array([0, 1, 1, 255]), np.array([0, 1, 0, 1]), num_classes=2)
    array([[1, 0],
           [1, 1]])
    """
    truth, prediction = np.asarray(truth), np.asarray(prediction)
    if truth.shape != prediction.shape:
        raise ValueError(f"truth shape {truth.shape} does not match prediction shape {prediction.shape}")
    keep = truth != ignore_index
    t, p = truth[keep].astype(np.int64), prediction[keep].astype(np.int64)
    if t.size and (t.max() >= num_classes or p.max() >= num_classes or min(t.min(), p.min()) < 0):
        raise ValueError(f"label values must be class ids in 0..{num_classes - 1} (or {ignore_index} in the truth)")
    return np.bincount(t * num_classes + p, minlength=num_classes**2).reshape(num_classes, num_classes)


def scores_from_confusion(confusion: np.ndarray, *, class_names: tuple[str, ...] = CLASS_NAMES) -> SegmentationScores:
    """Precision, recall and F1 per class and macro-F1 from a confusion matrix.

    A class with no true and no predicted pixels gets NaN everywhere and is left out of the
    macro mean; precision of a never-predicted class and recall of an absent class are 0.

    Examples
    --------
    >>> s = scores_from_confusion(np.array([[8, 2], [1, 4]]), class_names=("a", "b"))
    >>> [round(f, 4) for f in s.f1], round(s.macro_f1, 4)
    ([0.8421, 0.7273], 0.7847)
    """
    confusion = np.asarray(confusion, dtype=np.int64)
    if confusion.ndim != 2 or confusion.shape[0] != confusion.shape[1] or confusion.shape[0] != len(class_names):
        raise ValueError(f"confusion must be a square {len(class_names)}x{len(class_names)} matrix, got {confusion.shape}")
    tp = np.diag(confusion).astype(float)
    fp = confusion.sum(axis=0) - tp
    fn = confusion.sum(axis=1) - tp
    present = (tp + fp + fn) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(present, np.divide(tp, tp + fp, out=np.zeros_like(tp), where=(tp + fp) > 0), np.nan)
        recall = np.where(present, np.divide(tp, tp + fn, out=np.zeros_like(tp), where=(tp + fn) > 0), np.nan)
        f1 = np.where(present, tp / (tp + 0.5 * (fp + fn)), np.nan)
    macro = float(np.nanmean(f1)) if present.any() else float("nan")
    in_truth = confusion.sum(axis=1) > 0
    macro_present = float(np.mean(f1[in_truth])) if in_truth.any() else float("nan")
    return SegmentationScores(
        precision=precision.tolist(),
        recall=recall.tolist(),
        f1=f1.tolist(),
        support=confusion.sum(axis=1).tolist(),
        macro_f1=macro,
        confusion=confusion.tolist(),
        class_names=list(class_names),
        macro_f1_present=macro_present,
    )


def segmentation_scores(
    truths: list[np.ndarray], predictions: list[np.ndarray], *, class_names: tuple[str, ...] = CLASS_NAMES
) -> SegmentationScores:
    """Scores over a set of images, pooling the pixels of all of them (as MMSeg does)."""
    if len(truths) != len(predictions) or not truths:
        raise ValueError(f"need one prediction per truth and at least one, got {len(truths)} and {len(predictions)}")
    total = sum(confusion_matrix(t, p, num_classes=len(class_names)) for t, p in zip(truths, predictions))
    return dataclasses.replace(scores_from_confusion(total, class_names=class_names), images=len(truths))


def save_figure(fig, path: str | Path) -> Path:
    """Save a matplotlib figure as PNG atomically (120 dpi) and close it."""
    return atomic.save_figure(fig, path, dpi=120)


def write_scores(scores: SegmentationScores, out_dir: str | Path, *, stem: str = "scores") -> tuple[Path, Path]:
    """Write ``<stem>.json`` and a confusion-matrix figure ``<stem>_confusion.png`` atomically."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = atomic.write_json(out_dir / f"{stem}.json", scores.to_dict())
    png_path = out_dir / f"{stem}_confusion.png"
    plot_confusion(scores, png_path)
    return json_path, png_path


def plot_confusion(scores: SegmentationScores, path: str | Path) -> Path:
    """Row-normalised confusion matrix (each true class sums to 1) with pixel counts, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    confusion = np.asarray(scores.confusion, dtype=float)
    rows = confusion.sum(axis=1, keepdims=True)
    normalised = np.divide(confusion, rows, out=np.zeros_like(confusion), where=rows > 0)
    n = len(scores.class_names)
    fig, ax = plt.subplots(figsize=(1.1 * n + 2, 1.1 * n + 1))
    ax.imshow(normalised, cmap="Blues", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            colour = "white" if normalised[i, j] > 0.5 else "black"
            ax.text(j, i, f"{normalised[i, j]:.2f}", ha="center", va="center", color=colour, fontsize=8)
    ax.set_xticks(range(n), scores.class_names, rotation=45, ha="right")
    ax.set_yticks(range(n), scores.class_names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"macro-F1 {scores.macro_f1:.3f}")
    fig.tight_layout()
    return save_figure(fig, path)
