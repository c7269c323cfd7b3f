"""Seed count against the hand count and the seed weight (thesis Sec. 3.6, Fig. 3.15, 3.16).

"The seed count produced by our method has a strong linear fit to the ground truth seed count,
with an R^2 of 0.875. The 10-fold RMSE using a 75/25 train/test split calculates an average
prediction error of 295 seeds"; against seed weight R^2 0.819 and 8.5 g. Here, per target:

- the least-squares line ``target = slope x count + intercept`` over all panicles and its R^2
  (the figure's fit);
- ``repeats`` random 75/25 splits: the line fitted on the 75 %, R^2 and RMSE of its predictions
  on the 25 % (mean and standard deviation over the splits).

Beyond the thesis, when the table has it, the seed weight is also fitted on the total seed
volume (``seed_volume_cm3``: the count times the volume of a seed of the panicle's measured
diameter, :mod:`phenoskel.sorghum.seed_size`), since the lines' seeds differ in mass.

Tables are pandas DataFrames, one row per panicle (the ``counts`` table of ``phenoskel sorghum
batch``): the 3D count in ``seed_count``, the truth in ``truth.seed_count`` and
``truth.seed_weight_g``. Rows whose ``status`` is not ``ok`` or with a missing value are left
out (and named). The evaluation refuses, with a message naming the table, a table without the
columns, panicles where the count found no seed (a failed reconstruction would pass for a
data point), and too few panicles for a split (a test part of fewer than ``min_test_rows``
panicles: never an R^2 from 3 rows).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RegressionConfig:
    """Evaluation protocol of Sec. 3.6."""

    repeats: int = 10  # "10-fold ... using a 75/25 train/test split", Sec. 3.6
    test_fraction: float = 0.25  # 75/25, Sec. 3.6
    seed: int = 0
    count: str = "seed_count"  # the 3D count (CV count)
    truth_count: str = "truth.seed_count"  # the true total (the hand count: truth.counted_seeds)
    truth_weight: str = "truth.seed_weight_g"  # seed weight, g (Fig. 3.16)
    volume: str = "seed_volume_cm3"  # total seed volume from count and seed size, the second weight predictor (ours)
    min_test_rows: int = 4  # ours: an R^2 from 3 test rows means little
    min_train_rows: int = 3  # a line and a residual

    def __post_init__(self) -> None:
        if self.repeats < 1 or not 0 < self.test_fraction < 1:
            raise ValueError("RegressionConfig: need repeats >= 1 and 0 < test_fraction < 1")
        if self.min_test_rows < 2 or self.min_train_rows < 2:
            raise ValueError("RegressionConfig: min_test_rows and min_train_rows must be >= 2")

    def min_rows(self) -> int:
        """Fewest panicles for which a split has ``min_test_rows`` and ``min_train_rows``."""
        n = self.min_train_rows + self.min_test_rows
        while math.ceil(self.test_fraction * n) < self.min_test_rows or n - math.ceil(self.test_fraction * n) < self.min_train_rows:
            n += 1
        return n


@dataclass
class FitScores:
    """A line ``y = slope x + intercept`` and its cross-validated scores.

    Attributes
    ----------
    name : str
    x, y : (n,) float, the predictor and the target
    slope, intercept, r2_fit : the line fitted on all rows and its R^2
    r2, rmse : (repeats,) float, on the test part of each split (RMSE in the target's unit)
    """

    name: str
    x: np.ndarray
    y: np.ndarray
    slope: float
    intercept: float
    r2_fit: float
    r2: np.ndarray
    rmse: np.ndarray

    def summary(self) -> dict:
        return {"name": self.name, "panicles": int(len(self.x)), "slope": self.slope, "intercept": self.intercept,
                "r2_fit": self.r2_fit, "r2_mean": float(self.r2.mean()), "r2_std": float(self.r2.std()),
                "rmse_mean": float(self.rmse.mean()), "rmse_std": float(self.rmse.std()), "splits": int(len(self.r2))}


def fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``y = slope x + intercept`` and its R^2 (1 - SS_res / SS_tot).

    Examples
    --------
    >>> [round(v, 6) for v in fit_line(np.array([1.0, 2, 3]), np.array([2.0, 4, 6]))]
    [2.0, 0.0, 1.0]
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2 or np.ptp(x) == 0:
        raise ValueError(f"fit_line: need at least 2 distinct predictor values, got {len(x)} rows")
    slope, intercept = np.polyfit(x, y, 1)
    return float(slope), float(intercept), r2_score(y, slope * x + intercept)


def r2_score(y: np.ndarray, predicted: np.ndarray) -> float:
    """Coefficient of determination ``1 - sum((y - p)^2) / sum((y - mean y)^2)``."""
    y, predicted = np.asarray(y, float), np.asarray(predicted, float)
    total = float(np.sum((y - y.mean()) ** 2))
    residual = float(np.sum((y - predicted) ** 2))
    return 1.0 - residual / total if total > 0 else (1.0 if residual == 0 else 0.0)


def cross_validate(x: np.ndarray, y: np.ndarray, *, name: str = "", config: RegressionConfig = RegressionConfig(),
                   groups: np.ndarray | None = None) -> FitScores:
    """The line on all rows, and R^2 / RMSE on the test part of ``config.repeats`` random splits.

    With ``groups`` (one label per row, e.g. the panicle of each 2D view), the splits keep
    each group's rows together and the row thresholds count groups.
    """
    x, y = np.asarray(x, float).reshape(-1), np.asarray(y, float).reshape(-1)
    if len(x) != len(y):
        raise ValueError(f"cross_validate: {len(x)} predictor values but {len(y)} targets")
    keys = np.arange(len(x)) if groups is None else np.asarray(groups)
    units = np.unique(keys)
    n = len(units)
    test_n = math.ceil(config.test_fraction * n)
    if test_n < config.min_test_rows or n - test_n < config.min_train_rows:
        raise ValueError(f"{name or 'regression'}: {n} panicles are too few for a {round(100 * (1 - config.test_fraction))}/"
                         f"{round(100 * config.test_fraction)} split (at least {config.min_rows()} needed: "
                         f"{config.min_test_rows} to test on, {config.min_train_rows} to fit)")
    slope, intercept, r2_all = fit_line(x, y)
    rng = np.random.default_rng(config.seed)
    r2, rmse = [], []
    for _ in range(config.repeats):
        test_units = rng.permutation(units)[:test_n]
        test = np.isin(keys, test_units)
        s, b, _ = fit_line(x[~test], y[~test])
        predicted = s * x[test] + b
        r2.append(r2_score(y[test], predicted))
        rmse.append(float(np.sqrt(np.mean((y[test] - predicted) ** 2))))
    return FitScores(name, x, y, slope, intercept, r2_all, np.array(r2), np.array(rmse))


@dataclass
class RegressionReport:
    """Fig. 3.15 (count vs true count), Fig. 3.16 (count vs seed weight) and the seed volume vs
    seed weight (ours)."""

    count: FitScores
    weight: FitScores | None
    rows_used: list[str]
    rows_dropped: list[str]
    weight_volume: FitScores | None = None

    def to_dict(self) -> dict:
        return {"count": self.count.summary(), "weight": None if self.weight is None else self.weight.summary(),
                "weight_volume": None if self.weight_volume is None else self.weight_volume.summary(),
                "rows_used": len(self.rows_used), "rows_dropped": self.rows_dropped}


def usable_rows(table, columns, *, where: str = "table"):
    """Rows of ``table`` that are ``ok`` and have a number in every one of ``columns``;
    returns them and the names of the rows left out."""
    import pandas as pd

    missing = [c for c in columns if c not in table.columns]
    if missing:
        have = ", ".join(map(str, list(table.columns)[:12]))
        raise ValueError(f"{where}: no column(s) {', '.join(missing)} (the table has {have}); "
                         "expected a 'phenoskel sorghum batch' counts table")
    keep = pd.Series(True, index=table.index)
    if "status" in table.columns:
        keep &= table["status"].astype(str) == "ok"
    for column in columns:
        values = pd.to_numeric(table[column], errors="coerce")
        keep &= values.notna() & np.isfinite(values.fillna(0.0))
    names = table["scan"].astype(str) if "scan" in table.columns else table.index.astype(str)
    return table[keep], list(names[~keep])


def count_regression(table, *, config: RegressionConfig = RegressionConfig(), where: str = "table") -> RegressionReport:
    """Count vs true count (Fig. 3.15) and, when the table has the columns, count vs seed weight
    (Fig. 3.16) and seed volume vs seed weight."""
    used, dropped = usable_rows(table, [config.count, config.truth_count], where=where)
    names = used["scan"].astype(str).tolist() if "scan" in used.columns else used.index.astype(str).tolist()
    count = used[config.count].astype(float).to_numpy()
    zero = [n for n, c in zip(names, count) if c <= 0]
    if zero:
        raise ValueError(f"{where}: {len(zero)} panicle(s) with no seed found ({', '.join(zero[:5])}): the count "
                         "failed there; fix or drop those rows before the regression")
    fit = cross_validate(count, used[config.truth_count].astype(float).to_numpy(), name="count vs true count", config=config)
    weight = volume = None
    if config.truth_weight in table.columns:
        wused, _ = usable_rows(used, [config.truth_weight], where=where)
        weight = cross_validate(wused[config.count].astype(float).to_numpy(), wused[config.truth_weight].astype(float).to_numpy(),
                                name="count vs seed weight", config=config)
        vused = usable_rows(wused, [config.volume], where=where)[0] if config.volume in table.columns else wused[:0]
        if len(vused) >= config.min_rows():  # fewer rows with a seed volume (runs that predate it): no such fit
            volume = cross_validate(vused[config.volume].astype(float).to_numpy(), vused[config.truth_weight].astype(float).to_numpy(),
                                    name="seed volume vs seed weight", config=config)
    return RegressionReport(fit, weight, names, dropped, volume)


def plot_fit(scores: FitScores, path: str | os.PathLike, *, xlabel: str, ylabel: str, title: str = "",
             others: list[FitScores] | None = None) -> os.PathLike:
    """Scatter of target vs predictor with the fitted line(s) (Fig. 3.15-3.17)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    fig, ax = plt.subplots(figsize=(5.5, 5))
    for k, s in enumerate([scores, *(others or [])]):
        colour = f"C{k}"
        ax.scatter(s.x, s.y, s=14, c=colour, alpha=0.8,
                   label=f"{s.name}: R^2 {s.r2_fit:.3f} (test {s.r2.mean():.3f}), RMSE {s.rmse.mean():.3g}")
        line = np.linspace(s.x.min(), s.x.max(), 2)
        ax.plot(line, s.slope * line + s.intercept, c=colour, lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or f"{len(scores.x)} panicles, {len(scores.r2)} random 75/25 splits")
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=120)


def write_report(table, out: str | os.PathLike, *, config: RegressionConfig = RegressionConfig(),
                 where: str = "table") -> dict:
    """Write the Sec. 3.6 report into the folder ``out``: ``regression.json``, ``regression.csv``
    (one line per fit), ``count_fit.png`` (Fig. 3.15), ``weight_fit.png`` (Fig. 3.16),
    ``weight_volume_fit.png`` when the table has the seed volume and, when
    the table has 2D counts (:mod:`phenoskel.sorghum.count_2d`), ``count_2d_vs_3d.png``
    (Fig. 3.17) and ``count_2d_spread.png`` (Fig. 3.18). Returns the JSON summary."""
    from pathlib import Path

    import pandas as pd

    from phenoskel import atomic
    from phenoskel.sorghum import count_2d

    out = Path(out)
    report = count_regression(table, config=config, where=where)
    summary = {"config": {k: getattr(config, k) for k in config.__dataclass_fields__}, **report.to_dict()}
    fits = [f for f in (report.count, report.weight, report.weight_volume) if f is not None]
    plot_fit(report.count, out / "count_fit.png", xlabel="3D count (CV count)", ylabel="true seed count")
    if report.weight is not None:
        plot_fit(report.weight, out / "weight_fit.png", xlabel="3D count (CV count)", ylabel="seed weight (g)")
    if report.weight_volume is not None:
        plot_fit(report.weight_volume, out / "weight_volume_fit.png", xlabel="seed volume from count and seed size (cm^3)",
                 ylabel="seed weight (g)")
    if all(c in table.columns for c in (*count_2d.COLUMNS, count_2d.WHOLE)):
        try:
            comparison = count_2d.compare_2d_3d(table, config=config, where=where)
        except ValueError as exc:
            summary["count_2d"] = {"skipped": str(exc)}
        else:
            summary["count_2d"] = comparison.to_dict()
            fits += [comparison.three_d, comparison.two_d, comparison.four_views]
            plot_fit(comparison.three_d, out / "count_2d_vs_3d.png", xlabel="count", ylabel="true seed count",
                     others=[comparison.two_d],
                     title=f"{len(comparison.panicles)} panicles whole in four views")
            count_2d.plot_spread(comparison, out / "count_2d_spread.png")
    else:
        summary["count_2d"] = {"skipped": "the table has no 2D counts (count_2d_0..3, count_2d_whole)"}
    with atomic.atomic_path(out / "regression.csv") as tmp:
        pd.DataFrame([f.summary() for f in fits]).to_csv(tmp, index=False)
    atomic.write_json(out / "regression.json", summary)
    return summary
