"""Dilation for precision (Sec. 4.4): keep only the cane pixels near the 2D skeleton.

Cane errors sit at the edges, and skeletonization only needs cane centres, so the cane mask is
thinned to its Zhang-Suen skeleton, the skeleton is dilated by ``k`` pixels and the result is
intersected with the original mask. Unlike eroding by ``k``, this never erases a thin cane:
every connected piece of the mask keeps at least its skeleton.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage
from skimage.morphology import disk, skeletonize

from phenoskel.segmentation import CANE


def dilate_for_precision(mask: np.ndarray, *, k: int) -> np.ndarray:
    """Cane pixels within ``k`` pixels of the mask's skeleton.

    Parameters
    ----------
    mask : (H, W) bool array
        Predicted cane mask.
    k : int
        Dilation radius in pixels (a disk of radius ``k``); ``k = 0`` keeps only the skeleton.

    Returns
    -------
    (H, W) bool array
        A subset of ``mask``. A connected piece whose skeleton comes out empty (Zhang-Suen
        can remove a 2x2 block completely) is kept whole, so no cane disappears.

    Examples
    --------
    >>> mask = np.zeros((11, 15), bool); mask[3:8, :] = True   # a 5-px-thick cane
    >>> kept = dilate_for_precision(mask, k=1)
    >>> bool((kept <= mask).all()), int(mask.sum()), int(kept.sum())
    (True, 75, 38)
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask must be a 2-D array, got shape {mask.shape}")
    if k < 0:
        raise ValueError(f"dilation radius k must be >= 0 pixels, got {k}")
    mask = mask.astype(bool)
    if not mask.any():
        return mask.copy()
    skeleton = skeletonize(mask, method="zhang")
    grown = ndimage.binary_dilation(skeleton, structure=disk(k).astype(bool)) if k > 0 else skeleton
    kept = grown & mask
    pieces, count = ndimage.label(mask, structure=np.ones((3, 3)))
    has_skeleton = np.zeros(count + 1, bool)
    has_skeleton[np.unique(pieces[skeleton])] = True
    return kept | (mask & ~has_skeleton[pieces])


@dataclass(frozen=True)
class DilationRow:
    """One point of Fig. 4.8: cane precision (mean, std over images) and kept-pixel fraction."""

    k: int | None  # None = the original mask
    precision_mean: float
    precision_std: float
    kept_fraction: float  # predicted cane pixels kept, pooled over images


def dilation_sweep(
    truths: list[np.ndarray],
    predictions: list[np.ndarray],
    *,
    ks: tuple[int, ...] = (1, 2, 3, 4, 5, 6),  # Fig. 4.8
    cane: int = CANE,
) -> list[DilationRow]:
    """Cane precision after dilation for precision with each ``k``, and for the original mask.

    Parameters
    ----------
    truths, predictions : lists of (H, W) label maps
        True and predicted class ids per image.
    ks : tuple of int
        Dilation radii in pixels.
    cane : int
        Class id of cane.

    Returns
    -------
    list of DilationRow
        One row per ``k`` in order, then the original (``k=None``). Images where the filtered
        mask is empty are left out of the precision mean.
    """
    if len(truths) != len(predictions) or not truths:
        raise ValueError(f"need one prediction per truth and at least one, got {len(truths)} and {len(predictions)}")
    rows = []
    for k in (*ks, None):
        precisions, kept, total = [], 0, 0
        for truth, prediction in zip(truths, predictions):
            if truth.shape != prediction.shape:
                raise ValueError(f"truth shape {truth.shape} does not match prediction shape {prediction.shape}")
            predicted = prediction == cane
            filtered = predicted if k is None else dilate_for_precision(predicted, k=k)
            kept, total = kept + int(filtered.sum()), total + int(predicted.sum())
            if filtered.any():
                precisions.append(float((truth[filtered] == cane).mean()))
        rows.append(
            DilationRow(
                k=k,
                precision_mean=float(np.mean(precisions)) if precisions else float("nan"),
                precision_std=float(np.std(precisions)) if precisions else float("nan"),
                kept_fraction=kept / total if total else float("nan"),
            )
        )
    return rows


def rows_to_dicts(rows: list[DilationRow]) -> list[dict]:
    """The sweep as plain dicts, for JSON."""
    return [asdict(row) for row in rows]


def plot_dilation_sweep(rows: list[DilationRow], path) -> None:
    """Fig. 4.8(a): cane precision (mean +- std) and kept fraction against k, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel.segmentation.metrics import save_figure

    labels = [f"{row.k}px" if row.k is not None else "Original" for row in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    precision = ax.errorbar(x, [r.precision_mean for r in rows], yerr=[r.precision_std for r in rows], marker="o", capsize=3)
    ax.set_xticks(x, labels)
    ax.set_xlabel("dilation from skeleton")
    ax.set_ylabel("cane precision")
    twin = ax.twinx()
    (kept,) = twin.plot(x, [r.kept_fraction for r in rows], "s--", color="tab:orange")
    twin.set_ylabel("kept fraction of cane pixels")
    twin.set_ylim(0, 1.05)
    ax.legend([precision, kept], ["cane precision", "kept fraction"], loc="center right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
