"""2D counts from single images against the 3D count (thesis Sec. 3.6.1, Fig. 3.17, 3.18).

"We obtained 2D segment counts from images spaced 90 degrees apart ... we only use counts
where the full panicle is visible in four 2D views" (36 of the thesis's 100 panicles). Here:

- **The four views**: stops 0, n/4, n/2 and 3n/4 of one ring's n views
  (:func:`quarter_views`), 90 degrees apart round the panicle. The thesis shows such views for
  both rings (Fig. 3.2); :func:`whole_ring_counts_2d` takes the first ring of ``RINGS`` in which
  the panicle is whole in all four. On the generated rig the lower ring frames the head's lower
  part and cuts the top of most heads (7 of 50 whole, from the true masks), the upper ring
  frames it whole more often (21 of 50).
- **A 2D count** is the number of seed instances the segmenter finds in one image
  (:func:`view_count_2d`); any segmenter ``image -> SeedInstances``
  (:func:`phenoskel.sorghum.seed_eval.make_segmenter`), or the truth instance masks.
- **The panicle is whole in a view** when at most ``max_edge_seeds`` seed instances (default
  1) have a pixel within ``border`` pixels of the image edge: a head cut by the image edge has
  several seeds on it, while one stray detection on the edge (on the stem below the head) does
  not cut it. On 50 generated panicles the shipped model put one stray instance on the edge of
  38 of the 112 quarter views that show a head whole, never two, and two or more on 270 of the
  280 views that cut one (``docs/sorghum_counting.md``). Only panicles whole in all four views
  take part.
- **Extrapolation**: the true count is a linear function of the 2D count, fitted on the train
  part of each split, one of the four views drawn at random per panicle (Fig. 3.17); the 3D
  count is scored on the same panicles and splits. Fig. 3.18 refits on all four views of
  every panicle and shows the per-panicle spread of the four extrapolated counts.

A panicle's four counts travel in its result row as ``count_2d_0 .. count_2d_3`` and
``count_2d_whole`` (:func:`result_entry`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from phenoskel.sorghum.regression import FitScores, RegressionConfig, cross_validate, fit_line, usable_rows

COLUMNS = tuple(f"count_2d_{k}" for k in range(4))
WHOLE = "count_2d_whole"
RINGS = ("lower", "upper")  # the rings tried for four whole views, in order (Fig. 3.2)


def quarter_views(view_names: Sequence[str], *, ring: str = "lower") -> list[str]:
    """The four views of ``ring`` 90 degrees apart: stops 0, n/4, n/2, 3n/4 of its views in order.

    Examples
    --------
    >>> quarter_views([f"lower_{k:03d}" for k in range(8)] + ["upper_000"])
    ['lower_000', 'lower_002', 'lower_004', 'lower_006']
    """
    stops = sorted(name for name in view_names if str(name).startswith(f"{ring}_"))
    if len(stops) < 4:
        raise ValueError(f"quarter_views: ring {ring!r} has {len(stops)} views; four 90 degrees apart need at least 4")
    return [stops[k * len(stops) // 4] for k in range(4)]


def view_count_2d(labels: np.ndarray, *, border: int = 2, min_pixels: int = 1,
                  max_edge_seeds: int = 1) -> tuple[int, bool]:
    """Seed instances in one image's instance labels (ids with at least ``min_pixels``
    pixels) and whether the panicle is whole in it (at most ``max_edge_seeds`` instances with
    a pixel within ``border`` px of the edge).

    Examples
    --------
    >>> labels = np.zeros((10, 10), int); labels[4:6, 4:6] = 1; labels[7, 7] = 2
    >>> view_count_2d(labels)
    (2, True)
    >>> labels[0, 3] = 3; labels[9, 5] = 4                   # two seeds on the edge: cut
    >>> view_count_2d(labels), view_count_2d(labels, max_edge_seeds=2)
    ((4, False), (4, True))
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"view_count_2d: labels must be an (H, W) array, got shape {labels.shape}")
    ids, pixels = np.unique(labels[labels > 0], return_counts=True)
    count = int((pixels >= min_pixels).sum())
    b = max(int(border), 1)
    edge = np.concatenate([labels[:b].ravel(), labels[-b:].ravel(), labels[:, :b].ravel(), labels[:, -b:].ravel()])
    return count, len(np.unique(edge[edge > 0])) <= max_edge_seeds


@dataclass
class PanicleCounts2D:
    """The four 2D counts of one panicle: view names, counts, whole in each view."""

    views: list[str]
    counts: np.ndarray
    whole: np.ndarray

    @property
    def whole_in_four(self) -> bool:
        return bool(len(self.whole) == 4 and self.whole.all())


def panicle_counts_2d(images: Sequence, views: Sequence[str], *, segmenter: Callable | None = None,
                      border: int = 2, min_pixels: int = 1, max_edge_seeds: int = 1) -> PanicleCounts2D:
    """2D counts of the four views: ``images`` are RGB images segmented by ``segmenter``
    (``image -> SeedInstances``), or, with ``segmenter=None``, instance label images already."""
    if len(images) != len(views):
        raise ValueError(f"panicle_counts_2d: {len(images)} images for {len(views)} views")
    counts, whole = [], []
    for image in images:
        labels = np.asarray(image) if segmenter is None else segmenter(image).labels
        count, is_whole = view_count_2d(labels, border=border, min_pixels=min_pixels, max_edge_seeds=max_edge_seeds)
        counts.append(count)
        whole.append(is_whole)
    return PanicleCounts2D(list(views), np.array(counts, np.int64), np.array(whole, bool))


def whole_ring_counts_2d(labels: dict, *, border: int = 2, min_pixels: int = 1,
                         max_edge_seeds: int = 1) -> PanicleCounts2D | None:
    """The 2D counts of the first ring of ``RINGS`` in which the panicle is whole in all four
    quarter views, else those of the first ring that has four views (not whole); ``None``
    when no ring has four views. ``labels`` maps view names to instance label images.

    Examples
    --------
    >>> cut = np.zeros((8, 8), int); cut[0, 3] = 1; cut[0, 6] = 2   # seeds on the top edge
    >>> whole = np.zeros((8, 8), int); whole[3:5, 3:5] = 1
    >>> views = {f"lower_{k}": cut for k in range(4)} | {f"upper_{k}": whole for k in range(4)}
    >>> counts = whole_ring_counts_2d(views)
    >>> counts.views, counts.whole_in_four
    (['upper_0', 'upper_1', 'upper_2', 'upper_3'], True)
    """
    first = None
    for ring in RINGS:
        try:
            quarter = quarter_views(list(labels), ring=ring)
        except ValueError:
            continue
        counts = panicle_counts_2d([labels[n] for n in quarter], quarter, border=border, min_pixels=min_pixels,
                                   max_edge_seeds=max_edge_seeds)
        if counts.whole_in_four:
            return counts
        first = counts if first is None else first
    return first


def ring_result_entry(labels: dict) -> dict:
    """A panicle's result-row 2D columns from its kept views' instance labels (view name ->
    labels): :func:`whole_ring_counts_2d`, then :func:`result_entry`; empty when no ring has
    four views."""
    counts = whole_ring_counts_2d(labels)
    return {} if counts is None else result_entry(counts)


def result_entry(counts: PanicleCounts2D) -> dict:
    """The panicle's result-row columns: ``count_2d_0..3``, ``count_2d_whole``, ``count_2d_views``."""
    if len(counts.counts) != 4:
        raise ValueError(f"result_entry: need the counts of four views, got {len(counts.counts)}")
    return {**{c: int(v) for c, v in zip(COLUMNS, counts.counts)}, WHOLE: counts.whole_in_four,
            "count_2d_views": ",".join(counts.views)}


@dataclass
class Comparison2D3D:
    """Fig. 3.17 and 3.18 on the panicles whole in four views.

    Attributes
    ----------
    panicles : list of str
    three_d, two_d : FitScores, 3D count and one random 2D view per panicle, the same splits
    four_views : FitScores, the line refitted on all four views of every panicle (Fig. 3.18)
    estimates : (n, 4) float, each view's extrapolated count (the four-view line)
    truth : (n,) float
    spread : (n,) float, (max - min) of the four estimates / truth
    """

    panicles: list
    three_d: FitScores
    two_d: FitScores
    four_views: FitScores
    estimates: np.ndarray
    truth: np.ndarray
    spread: np.ndarray
    left_out: list

    @property
    def r2_gain(self) -> float:
        """Mean test R^2 of the 3D count minus that of the 2D count."""
        return float(self.three_d.r2.mean() - self.two_d.r2.mean())

    def to_dict(self) -> dict:
        return {"panicles": len(self.panicles), "three_d": self.three_d.summary(), "two_d": self.two_d.summary(),
                "four_views": self.four_views.summary(), "r2_gain_3d_over_2d": self.r2_gain,
                "spread_median": float(np.median(self.spread)), "spread_max": float(self.spread.max()),
                "left_out_not_whole": len(self.left_out)}


def compare_2d_3d(table, *, config: RegressionConfig = RegressionConfig(), where: str = "table",
                  require_whole: bool = True) -> Comparison2D3D:
    """2D vs 3D on the rows whole in four views (``count_2d_whole`` true), as the thesis does;
    ``require_whole=False`` takes every row (heads cut by the image edge included)."""
    used, _ = usable_rows(table, [config.count, config.truth_count, *COLUMNS, WHOLE], where=where)
    whole = used[WHOLE].map(lambda v: not require_whole or str(v).strip().lower() in ("true", "1", "1.0"))
    names_all = used["scan"].astype(str) if "scan" in used.columns else used.index.astype(str)
    left_out = list(names_all[~whole.to_numpy()])
    used = used[whole.to_numpy()]
    names = list(used["scan"].astype(str)) if "scan" in used.columns else list(used.index.astype(str))
    truth = used[config.truth_count].astype(float).to_numpy()
    three = used[config.count].astype(float).to_numpy()
    two = used[list(COLUMNS)].astype(float).to_numpy()
    three_d = cross_validate(three, truth, name="3D count", config=config)
    rng = np.random.default_rng(config.seed + 1)
    pick = rng.integers(0, 4, len(truth))
    two_d = cross_validate(two[np.arange(len(truth)), pick], truth, name="2D count (one random 90-degree view)", config=config)
    rows = np.repeat(np.arange(len(truth)), 4)
    four = cross_validate(two.ravel(), truth[rows], name="2D count (all four views)", config=config, groups=rows)
    slope, intercept, _ = fit_line(two.ravel(), truth[rows])
    estimates = slope * two + intercept
    spread = (estimates.max(axis=1) - estimates.min(axis=1)) / truth
    return Comparison2D3D(names, three_d, two_d, four, estimates, truth, spread, left_out)


def plot_spread(comparison: Comparison2D3D, path: str | os.PathLike) -> os.PathLike:
    """Fig. 3.18: per panicle (sorted by true count), the four extrapolated 2D counts and the truth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    order = np.argsort(comparison.truth)
    fig, ax = plt.subplots(figsize=(max(6, 0.22 * len(order) + 2), 4.5))
    x = np.arange(len(order))
    est = comparison.estimates[order]
    ax.vlines(x, est.min(axis=1), est.max(axis=1), colors="0.6", lw=2, label="range of the four views")
    for k in range(4):
        ax.scatter(x, est[:, k], s=10, c=f"C{k}", label=f"view {k * 90} deg")
    ax.scatter(x, comparison.truth[order], marker="_", s=120, c="k", label="true count")
    ax.set_xticks(x)
    ax.set_xticklabels([comparison.panicles[i] for i in order], rotation=90, fontsize=6)
    ax.set_ylabel("extrapolated count")
    ax.set_title(f"{len(order)} panicles whole in four views: median spread {100 * np.median(comparison.spread):.0f} % "
                 f"of the truth; four-view R^2 {comparison.four_views.r2_fit:.3f}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=120)
