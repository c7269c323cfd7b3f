"""Scores of seed instance segmentation: matching at IoU 0.5, F1, counts, calibration.

- A predicted seed and a true seed *match* when their mask IoU is at least ``iou_threshold``
  (0.5); matching is one-to-one, pairs taken in decreasing IoU (above 0.5 a mask can overlap
  only one other mask by that much, so this is the optimal matching).
- Precision ``TP / (TP + FP)``, recall ``TP / (TP + FN)``, F1 ``TP / (TP + (FP + FN) / 2)``,
  pooled over the images. Precision is NaN when nothing was predicted, recall NaN when there is
  no true seed, F1 NaN when both are empty (otherwise F1 is 0 without a match).
- Mean IoU over the matched pairs; per-image count error ``predicted - true`` and its mean
  absolute value ``count_mae``.
- Touching seeds: a true seed touches another when their masks come within one pixel
  (8-neighbourhood). ``touching_f1`` counts the matches and misses of touching true seeds and
  the false positives whose largest overlap is with a touching true seed (a merged or split pair).
- Seeds that show only a sliver: on a packed head a third of the true masks of a view cover
  fewer than 20 px (seeds behind their neighbours, 5 % of the seed pixels), where a 10 px seed
  covers about 80 px. A person labelling seeds (Sec. 3.3.1) leaves such slivers out, and no
  segmenter can find them at IoU 0.5, so true seeds under ``min_true_area`` px are *unlabelled*:
  they are neither found nor missed, and a prediction that is not matched and lies at least
  half on unlabelled seeds is neither a true nor a false positive (the "ignore" regions of
  detection benchmarks). ``min_true_area=1`` scores every true seed.
- Calibration of the per-instance confidence against being a true positive: a reliability table
  over ``bins`` equal confidence bins and the expected calibration error
  ``ECE = sum_b n_b / N * |TP fraction_b - mean confidence_b|``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from phenoskel import atomic
from phenoskel.sorghum.seed_decode import SeedInstances

MIN_TRUE_AREA = 20  # px; true seeds showing less are unlabelled (see the module docstring; ours)


@dataclass(frozen=True)
class Matching:
    """One-to-one matches between the seeds of a true and a predicted instance map."""

    truth_ids: np.ndarray  # (k,) matched true ids
    prediction_ids: np.ndarray  # (k,) matched predicted ids
    iou: np.ndarray  # (k,) IoU of each match
    truth_count: int
    prediction_count: int


def match_instances(truth: np.ndarray, prediction: np.ndarray, *, iou_threshold: float = 0.5) -> Matching:
    """Match true and predicted seeds one to one at ``iou >= iou_threshold``.

    Parameters
    ----------
    truth, prediction : (H, W) integer arrays
        Instance ids, 0 = no seed; ids need not be consecutive.
    iou_threshold : float
        Smallest IoU of a match, in (0, 1].

    Examples
    --------
    >>> t = np.zeros((4, 8), int); t[:, :4] = 1; t[:, 4:] = 2
    >>> p = np.zeros((4, 8), int); p[:, :3] = 5
    >>> m = match_instances(t, p)
    >>> m.truth_ids.tolist(), m.prediction_ids.tolist(), m.iou.tolist()
    ([1], [5], [0.75])
    """
    truth, prediction = np.asarray(truth), np.asarray(prediction)
    if truth.shape != prediction.shape or truth.ndim != 2:
        raise ValueError(f"truth {truth.shape} and prediction {prediction.shape} must be (H, W) maps of one shape")
    if not 0 < iou_threshold <= 1:
        raise ValueError(f"iou_threshold must lie in (0, 1], got {iou_threshold}")
    t_ids, t_inverse = np.unique(truth.ravel(), return_inverse=True)
    p_ids, p_inverse = np.unique(prediction.ravel(), return_inverse=True)
    t_areas = np.bincount(t_inverse, minlength=len(t_ids))
    p_areas = np.bincount(p_inverse, minlength=len(p_ids))
    both = (truth.ravel() != 0) & (prediction.ravel() != 0)
    codes, inter = np.unique(t_inverse[both].astype(np.int64) * len(p_ids) + p_inverse[both], return_counts=True)
    ti, pi = codes // len(p_ids), codes % len(p_ids)
    iou = inter / (t_areas[ti] + p_areas[pi] - inter)
    order = np.argsort(-iou, kind="stable")
    used_t, used_p, pairs = set(), set(), []
    for k in order:
        if iou[k] < iou_threshold:
            break
        if ti[k] in used_t or pi[k] in used_p:
            continue
        used_t.add(ti[k])
        used_p.add(pi[k])
        pairs.append(k)
    pairs = np.array(pairs, dtype=np.int64)
    return Matching(
        truth_ids=t_ids[ti[pairs]] if pairs.size else np.zeros(0, truth.dtype),
        prediction_ids=p_ids[pi[pairs]] if pairs.size else np.zeros(0, prediction.dtype),
        iou=iou[pairs] if pairs.size else np.zeros(0),
        truth_count=int((t_ids != 0).sum()),
        prediction_count=int((p_ids != 0).sum()),
    )


def touching_seeds(instances: np.ndarray) -> np.ndarray:
    """Ids of the seeds whose mask comes within one pixel (8-neighbourhood) of another seed's.

    Examples
    --------
    >>> inst = np.zeros((3, 9), int); inst[1, 1:3] = 1; inst[1, 3:5] = 2; inst[1, 7] = 3
    >>> touching_seeds(inst).tolist()
    [1, 2]
    """
    instances = np.asarray(instances)
    if instances.ndim != 2:
        raise ValueError(f"instances must be an (H, W) array, got shape {instances.shape}")
    padded = np.pad(instances, 1)
    h, w = instances.shape
    found = []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = padded[1 : h + 1, 1 : w + 1]
        b = padded[1 + dy : h + 1 + dy, 1 + dx : w + 1 + dx]
        contact = (a != b) & (a != 0) & (b != 0)
        found.extend([a[contact], b[contact]])
    return np.unique(np.concatenate(found)) if found else np.zeros(0, instances.dtype)


@dataclass(frozen=True)
class ImageScores:
    """Counts of one image (see the module docstring for the definitions)."""

    name: str
    true_count: int
    predicted_count: int
    tp: int
    fp: int
    fn: int
    iou_sum: float
    touching_tp: int
    touching_fp: int
    touching_fn: int
    confidence: list[float] = field(repr=False)  # per predicted seed
    is_tp: list[bool] = field(repr=False)  # per predicted seed

    @property
    def count_error(self) -> int:
        return self.predicted_count - self.true_count


def score_image(
    truth: np.ndarray, prediction: SeedInstances, *, name: str = "", iou_threshold: float = 0.5,
    min_true_area: int = MIN_TRUE_AREA,
) -> ImageScores:  # fmt: skip
    """Match one image's predicted seeds to its true instance map and count.

    True seeds under ``min_true_area`` px and the unmatched predictions lying at least half on
    them are left out (module docstring); ``predicted_count``, ``confidence`` and ``is_tp``
    cover the predictions that are scored.
    """
    if min_true_area < 1:
        raise ValueError(f"min_true_area must be >= 1, got {min_true_area}")
    truth = np.asarray(truth)
    labels = prediction.labels
    if truth.shape != labels.shape:
        raise ValueError(f"truth {truth.shape} and prediction {labels.shape} must be maps of one shape")
    n_pred = prediction.count
    ignored = np.zeros(n_pred + 1, bool)
    if truth.any() and min_true_area > 1:
        areas = np.bincount(truth.ravel().astype(np.int64))
        sliver = (areas > 0) & (areas < min_true_area)
        sliver[0] = False
        if sliver.any():
            on_sliver = sliver[truth]
            truth = np.where(on_sliver, 0, truth)
            if n_pred:
                share = np.bincount(labels[on_sliver].ravel(), minlength=n_pred + 1) / np.maximum(np.bincount(labels.ravel(), minlength=n_pred + 1), 1)
                ignored = share >= 0.5
                ignored[0] = False
    matching = match_instances(truth, labels, iou_threshold=iou_threshold)
    is_tp = np.zeros(n_pred + 1, bool)
    is_tp[matching.prediction_ids.astype(np.int64)] = True
    ignored &= ~is_tp
    scored = ~ignored[1:]
    touching = set(touching_seeds(truth).tolist())
    matched_truth = set(matching.truth_ids.tolist())
    true_ids = [i for i in np.unique(truth).tolist() if i != 0]
    touching_tp = sum(1 for i in touching if i in matched_truth)
    touching_fn = sum(1 for i in touching if i not in matched_truth)
    touching_fp = 0
    if touching:
        unmatched = [i for i in range(1, n_pred + 1) if not is_tp[i] and not ignored[i]]
        for pid, tid in _largest_overlap(labels, truth, unmatched).items():
            touching_fp += tid in touching
    tp = len(matching.iou)
    n_scored = int(scored.sum())
    return ImageScores(
        name=name,
        true_count=len(true_ids),
        predicted_count=n_scored,
        tp=tp,
        fp=n_scored - tp,
        fn=len(true_ids) - tp,
        iou_sum=float(matching.iou.sum()),
        touching_tp=touching_tp,
        touching_fp=touching_fp,
        touching_fn=touching_fn,
        confidence=[float(c) for c in np.asarray(prediction.confidence)[scored]],
        is_tp=is_tp[1:][scored].tolist(),
    )


def _largest_overlap(labels: np.ndarray, truth: np.ndarray, ids: list[int]) -> dict[int, int]:
    """For each predicted id in ``ids``, the true id it overlaps most (ids with no overlap left out)."""
    if not ids:
        return {}
    wanted = np.zeros(int(labels.max()) + 1, bool)
    wanted[ids] = True
    keep = wanted[labels] & (truth != 0)
    if not keep.any():
        return {}
    pairs, counts = np.unique(np.stack([labels[keep], truth[keep]]), axis=1, return_counts=True)
    best: dict[int, tuple[int, int]] = {}
    for (pid, tid), c in zip(pairs.T.tolist(), counts.tolist()):
        if pid not in best or c > best[pid][1]:
            best[pid] = (tid, c)
    return {pid: tid for pid, (tid, _) in best.items()}


@dataclass(frozen=True)
class SeedScores:
    """Scores of a set of images (``to_dict`` is what ``scores.json`` holds)."""

    instance_f1: float
    precision: float
    recall: float
    mean_iou: float
    count_mae: float
    count_bias: float  # mean of predicted - true per image
    touching_f1: float
    ece: float
    tp: int
    fp: int
    fn: int
    images: int
    reliability: list[dict]  # per confidence bin: low, high, count, mean_confidence, tp_fraction
    per_image: list[dict]

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (
            f"F1 {self.instance_f1:.3f}  precision {self.precision:.3f}  recall {self.recall:.3f}  "
            f"mean IoU {self.mean_iou:.3f}  count MAE {self.count_mae:.2f}  touching F1 {self.touching_f1:.3f}  ECE {self.ece:.3f}"
        )


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den > 0 else float("nan")


def _f1(tp: int, fp: int, fn: int) -> float:
    return _ratio(tp, tp + 0.5 * (fp + fn))


def reliability_table(confidence: np.ndarray, is_tp: np.ndarray, *, bins: int = 10) -> tuple[list[dict], float]:
    """Reliability table over ``bins`` equal bins of [0, 1] and the expected calibration error.

    Examples
    --------
    >>> rows, ece = reliability_table(np.array([0.95, 0.95, 0.15, 0.15]), np.array([1, 1, 0, 1]), bins=2)
    >>> [r["count"] for r in rows], round(ece, 3)
    ([2, 2], 0.2)
    """
    confidence = np.clip(np.asarray(confidence, dtype=float), 0, 1)
    is_tp = np.asarray(is_tp, dtype=bool)
    if confidence.shape != is_tp.shape:
        raise ValueError(f"confidence {confidence.shape} and is_tp {is_tp.shape} must have one shape")
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    index = np.minimum((confidence * bins).astype(int), bins - 1)
    rows, ece = [], 0.0
    for b in range(bins):
        sel = index == b
        n = int(sel.sum())
        mean_conf = float(confidence[sel].mean()) if n else float("nan")
        fraction = float(is_tp[sel].mean()) if n else float("nan")
        if n:
            ece += n / confidence.size * abs(fraction - mean_conf)
        rows.append({"low": b / bins, "high": (b + 1) / bins, "count": n, "mean_confidence": mean_conf, "tp_fraction": fraction})
    return rows, float(ece) if confidence.size else float("nan")


def fit_calibration(confidence: np.ndarray, is_tp: np.ndarray) -> tuple[float, float] | None:
    """Platt scaling ``(a, b)`` with ``P(true positive) = sigmoid(a * logit(c) + b)``, fitted by
    logistic regression; None when the seeds are all true or all false positives (nothing to fit).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> c = rng.uniform(0.3, 1.0, 400)
    >>> a, b = fit_calibration(c, rng.random(400) < (c - 0.3) / 0.7)
    >>> a > 0
    True
    """
    from sklearn.linear_model import LogisticRegression

    confidence = np.clip(np.asarray(confidence, float), 1e-6, 1 - 1e-6)
    is_tp = np.asarray(is_tp, bool)
    if confidence.size < 2 or is_tp.all() or not is_tp.any():
        return None
    z = np.log(confidence / (1 - confidence))[:, None]
    model = LogisticRegression(C=100.0).fit(z, is_tp)
    return float(model.coef_[0, 0]), float(model.intercept_[0])


def aggregate_scores(images: list[ImageScores], *, bins: int = 10) -> SeedScores:
    """Pool per-image counts into :class:`SeedScores`."""
    if not images:
        raise ValueError("no images to score")
    tp, fp, fn = (sum(getattr(s, k) for s in images) for k in ("tp", "fp", "fn"))
    t_tp, t_fp, t_fn = (sum(getattr(s, k) for s in images) for k in ("touching_tp", "touching_fp", "touching_fn"))
    errors = np.array([s.count_error for s in images], dtype=float)
    confidence = np.concatenate([np.asarray(s.confidence, float) for s in images])
    is_tp = np.concatenate([np.asarray(s.is_tp, bool) for s in images])
    reliability, ece = reliability_table(confidence, is_tp, bins=bins)
    per_image = [
        {
            "name": s.name, "true_count": s.true_count, "predicted_count": s.predicted_count, "count_error": s.count_error,
            "tp": s.tp, "fp": s.fp, "fn": s.fn, "f1": _f1(s.tp, s.fp, s.fn),
        }
        for s in images
    ]  # fmt: skip
    return SeedScores(
        instance_f1=_f1(tp, fp, fn),
        precision=_ratio(tp, tp + fp),
        recall=_ratio(tp, tp + fn),
        mean_iou=_ratio(sum(s.iou_sum for s in images), tp),
        count_mae=float(np.abs(errors).mean()),
        count_bias=float(errors.mean()),
        touching_f1=_f1(t_tp, t_fp, t_fn),
        ece=ece,
        tp=tp,
        fp=fp,
        fn=fn,
        images=len(images),
        reliability=reliability,
        per_image=per_image,
    )


def seed_scores(
    truths: list[np.ndarray], predictions: list[SeedInstances], *, names: list[str] | None = None, iou_threshold: float = 0.5,
    min_true_area: int = MIN_TRUE_AREA,
) -> SeedScores:  # fmt: skip
    """Scores of predicted seeds against true instance maps, one pair per image
    (``min_true_area``: see :func:`score_image`)."""
    if len(truths) != len(predictions):
        raise ValueError(f"need one prediction per truth, got {len(truths)} and {len(predictions)}")
    names = names or [str(i) for i in range(len(truths))]
    return aggregate_scores([
        score_image(t, p, name=n, iou_threshold=iou_threshold, min_true_area=min_true_area)
        for t, p, n in zip(truths, predictions, names)
    ])  # fmt: skip


def write_seed_report(scores: SeedScores, out_dir: str | Path, *, extra: dict | None = None, title: str = "") -> list[Path]:
    """Write ``scores.json`` (scores + ``extra``), ``reliability.png`` and ``counts.png``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [atomic.write_json(out_dir / "scores.json", {**scores.to_dict(), **(extra or {})})]
    written.append(plot_reliability(scores, out_dir / "reliability.png", title=title))
    written.append(plot_counts(scores, out_dir / "counts.png", title=title))
    return written


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_reliability(scores: SeedScores, path: str | Path, *, title: str = "") -> Path:
    """Reliability diagram: fraction of true positives against mean confidence per bin."""
    plt = _pyplot()
    rows = [r for r in scores.reliability if r["count"]]
    fig, ax = plt.subplots(figsize=(4.2, 4))
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--")
    if rows:
        width = rows[0]["high"] - rows[0]["low"]
        ax.bar([r["low"] for r in rows], [r["tp_fraction"] for r in rows], width=width, align="edge", alpha=0.6, edgecolor="k")
        ax.plot([r["mean_confidence"] for r in rows], [r["tp_fraction"] for r in rows], "o-", color="C1")
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="confidence", ylabel="fraction true positive", title=f"{title} ECE {scores.ece:.3f}".strip())
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=120)


def plot_counts(scores: SeedScores, path: str | Path, *, title: str = "") -> Path:
    """Predicted against true seed count per image (the layout of Fig. 3.15)."""
    plt = _pyplot()
    true = [r["true_count"] for r in scores.per_image]
    pred = [r["predicted_count"] for r in scores.per_image]
    fig, ax = plt.subplots(figsize=(4.2, 4))
    top = max([1, *true, *pred]) * 1.05
    ax.plot([0, top], [0, top], color="0.6", lw=1, ls="--")
    ax.scatter(true, pred, s=14)
    ax.set(xlim=(0, top), ylim=(0, top), xlabel="true seeds", ylabel="predicted seeds", title=f"{title} count MAE {scores.count_mae:.2f}".strip())
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=120)
