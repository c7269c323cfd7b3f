"""Seed count against the hand count and the seed weight (thesis Sec. 3.6, Fig. 3.15, 3.16).

"The seed count produced by our method has a strong linear fit to the ground truth seed count,
with an R^2 of 0.875. The 10-fold RMSE using a 75/25 train/test split calculates an average
prediction error of 295 seeds"; against seed weight R^2 0.819 and 8.5 g. Here, per target:

- the least-squares line ``target = slope x count + intercept`` over all panicles and its R^2
  (the figure's fit);
- ``repeats`` random 75/25 splits: the line fitted on the 75 %, R^2 and RMSE of its predictions
  on the 25 % (mean and standard deviation over the splits).

Beyond the thesis, when the table has them:

- the seed weight is also fitted on the total seed volume (``seed_volume_cm3``: the count times
  the volume of a seed of the panicle's measured diameter, :mod:`phenoskel.sorghum.seed_size`),
  since the lines' seeds differ in mass;
- the true count on the count and the count times the seed packing (``seed_packing``, the
  share of the sites' hull the counted seeds fill), ``target = a x count + b x count x packing
  + c``: the cameras see the outer seeds of a head, and the denser a head the more seeds hide
  behind them, so the hidden share is taken to grow linearly with the packing; the seed weight
  likewise on the seed volume and the volume times the packing.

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
    packing: str = "seed_packing"  # share of the sites' hull the counted seeds fill: the hidden-seed correction (ours)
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
    """A linear fit ``y = coefficients . x + intercept`` and its cross-validated scores.

    Attributes
    ----------
    name : str
    x : (n,) or (n, p) float, the predictor(s); y : (n,) float, the target
    slope, intercept, r2_fit : the fit on all rows (``slope``: the first coefficient) and its R^2
    r2, rmse : (repeats,) float, on the test part of each split (RMSE in the target's unit)
    coefficients : (p,) float, every predictor's coefficient
    """

    name: str
    x: np.ndarray
    y: np.ndarray
    slope: float
    intercept: float
    r2_fit: float
    r2: np.ndarray
    rmse: np.ndarray
    coefficients: tuple[float, ...] = ()

    def predict(self, x: np.ndarray) -> np.ndarray:
        """The fit on all rows applied to ``x`` (shaped as :attr:`x`)."""
        return _design(x) @ np.asarray(self.coefficients or (self.slope,)) + self.intercept

    def summary(self) -> dict:
        return {"name": self.name, "panicles": int(len(self.x)), "slope": self.slope, "intercept": self.intercept,
                "coefficients": list(self.coefficients or (self.slope,)),
                "r2_fit": self.r2_fit, "r2_mean": float(self.r2.mean()), "r2_std": float(self.r2.std()),
                "rmse_mean": float(self.rmse.mean()), "rmse_std": float(self.rmse.std()), "splits": int(len(self.r2))}


def _design(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)
    return x.reshape(len(x), -1)


def fit_linear(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares ``y = coefficients . x + intercept`` and its R^2 (1 - SS_res / SS_tot).

    Parameters
    ----------
    x : (n,) or (n, p) float
    y : (n,) float

    Returns
    -------
    coefficients : (p,) float
    intercept, r2 : float

    Examples
    --------
    >>> c, b, r2 = fit_linear(np.array([[1.0, 0], [0, 1], [1, 1], [2, 1]]), np.array([3.0, 1, 4, 7]))
    >>> np.round(c, 6).tolist(), round(b, 6), round(r2, 6)
    ([3.0, 1.0], 0.0, 1.0)
    """
    X, y = _design(x), np.asarray(y, float).reshape(-1)
    if len(X) != len(y):
        raise ValueError(f"fit_linear: {len(X)} predictor rows but {len(y)} targets")
    A = np.column_stack([X, np.ones(len(X))])
    if len(X) < A.shape[1] or np.linalg.matrix_rank(A) < A.shape[1]:
        raise ValueError(f"fit_linear: {len(X)} rows do not determine {X.shape[1]} coefficient(s) and an intercept "
                         "(too few rows, or a predictor that is constant or a combination of the others)")
    solution = np.linalg.lstsq(A, y, rcond=None)[0]
    coefficients, intercept = solution[:-1], float(solution[-1])
    return coefficients, intercept, r2_score(y, X @ coefficients + intercept)


def fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``y = slope x + intercept`` and its R^2 (:func:`fit_linear` of one predictor).

    Examples
    --------
    >>> [round(v, 6) for v in fit_line(np.array([1.0, 2, 3]), np.array([2.0, 4, 6]))]
    [2.0, 0.0, 1.0]
    """
    x = np.asarray(x, float).reshape(-1)
    if len(x) < 2 or np.ptp(x) == 0:
        raise ValueError(f"fit_line: need at least 2 distinct predictor values, got {len(x)} rows")
    coefficients, intercept, r2 = fit_linear(x, y)
    return float(coefficients[0]), intercept, r2


def r2_score(y: np.ndarray, predicted: np.ndarray) -> float:
    """Coefficient of determination ``1 - sum((y - p)^2) / sum((y - mean y)^2)``."""
    y, predicted = np.asarray(y, float), np.asarray(predicted, float)
    total = float(np.sum((y - y.mean()) ** 2))
    residual = float(np.sum((y - predicted) ** 2))
    return 1.0 - residual / total if total > 0 else (1.0 if residual == 0 else 0.0)


def cross_validate(x: np.ndarray, y: np.ndarray, *, name: str = "", config: RegressionConfig = RegressionConfig(),
                   groups: np.ndarray | None = None) -> FitScores:
    """The fit on all rows, and R^2 / RMSE on the test part of ``config.repeats`` random splits.

    ``x`` is one predictor (n,) or several (n, p). With ``groups`` (one label per row, e.g. the
    panicle of each 2D view), the splits keep each group's rows together and the row thresholds
    count groups.
    """
    x, y = np.asarray(x, float), np.asarray(y, float).reshape(-1)
    x = x.reshape(-1) if x.ndim <= 1 or x.shape[1] == 1 else x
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
    fit = fit_line if x.ndim == 1 else fit_linear
    coefficients, intercept, r2_all = fit(x, y)
    rng = np.random.default_rng(config.seed)
    r2, rmse = [], []
    for _ in range(config.repeats):
        test_units = rng.permutation(units)[:test_n]
        test = np.isin(keys, test_units)
        c, b, _ = fit(x[~test], y[~test])
        predicted = _design(x[test]) @ np.atleast_1d(c) + b
        r2.append(r2_score(y[test], predicted))
        rmse.append(float(np.sqrt(np.mean((y[test] - predicted) ** 2))))
    coefficients = tuple(float(v) for v in np.atleast_1d(coefficients))
    return FitScores(name, x, y, coefficients[0], intercept, r2_all, np.array(r2), np.array(rmse), coefficients)


@dataclass
class RegressionReport:
    """Fig. 3.15 (count vs true count), Fig. 3.16 (count vs seed weight) and, ours, the seed
    volume vs seed weight and both corrected for hidden seeds by the packing."""

    count: FitScores
    weight: FitScores | None
    rows_used: list[str]
    rows_dropped: list[str]
    weight_volume: FitScores | None = None
    count_packing: FitScores | None = None
    weight_volume_packing: FitScores | None = None

    def by_key(self) -> dict[str, FitScores | None]:
        """Every fit by its key (:func:`fit_columns`), None where the table had no columns for it."""
        return {"count": self.count, "count_packing": self.count_packing, "weight": self.weight,
                "weight_volume": self.weight_volume, "weight_volume_packing": self.weight_volume_packing}

    def fits(self) -> list[FitScores]:
        return [f for f in self.by_key().values() if f is not None]

    def to_dict(self) -> dict:
        def summary(f): return None if f is None else f.summary()
        return {"count": self.count.summary(), "weight": summary(self.weight),
                "weight_volume": summary(self.weight_volume), "count_packing": summary(self.count_packing),
                "weight_volume_packing": summary(self.weight_volume_packing),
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
    (Fig. 3.16), seed volume vs seed weight, and both with the packing correction."""
    used, dropped = usable_rows(table, [config.count, config.truth_count], where=where)
    names = used["scan"].astype(str).tolist() if "scan" in used.columns else used.index.astype(str).tolist()
    count = used[config.count].astype(float).to_numpy()
    zero = [n for n, c in zip(names, count) if c <= 0]
    if zero:
        raise ValueError(f"{where}: {len(zero)} panicle(s) with no seed found ({', '.join(zero[:5])}): the count "
                         "failed there; fix or drop those rows before the regression")
    fit = cross_validate(count, used[config.truth_count].astype(float).to_numpy(), name="count vs true count", config=config)
    count_packing = _packing_fit(used, config.count, config.truth_count, "count and packing vs true count", config, where)
    weight = volume = volume_packing = None
    if config.truth_weight in table.columns:
        wused, _ = usable_rows(used, [config.truth_weight], where=where)
        weight = cross_validate(wused[config.count].astype(float).to_numpy(), wused[config.truth_weight].astype(float).to_numpy(),
                                name="count vs seed weight", config=config)
        vused = _optional_rows(wused, [config.volume], config, where)
        if vused is not None:  # fewer rows with a seed volume (runs that predate it): no such fit
            volume = cross_validate(vused[config.volume].astype(float).to_numpy(), vused[config.truth_weight].astype(float).to_numpy(),
                                    name="seed volume vs seed weight", config=config)
            volume_packing = _packing_fit(vused, config.volume, config.truth_weight,
                                          "seed volume and packing vs seed weight", config, where)
    return RegressionReport(fit, weight, names, dropped, volume, count_packing, volume_packing)


def _optional_rows(table, columns, config: RegressionConfig, where: str):
    """The usable rows for a fit on columns a table may lack (tables of older runs), or None
    when fewer than ``config.min_rows()`` have them."""
    if not all(c in table.columns for c in columns):
        return None
    rows = usable_rows(table, columns, where=where)[0]
    return rows if len(rows) >= config.min_rows() else None


def _packing_fit(table, predictor: str, target: str, name: str, config: RegressionConfig, where: str) -> FitScores | None:
    """``target`` on ``predictor`` and ``predictor x packing`` (the hidden-seed correction), or
    None without enough rows that have the packing."""
    rows = _optional_rows(table, [config.packing], config, where)
    if rows is None:
        return None
    return cross_validate(packing_predictors(rows, predictor, config=config), rows[target].astype(float).to_numpy(),
                          name=name, config=config)


# the fits of a report in the order a prediction prefers them, per target: corrected first
COUNT_FITS = ("count_packing", "count")
WEIGHT_FITS = ("weight_volume_packing", "weight_volume", "weight")


def fit_columns(key: str, config: RegressionConfig = RegressionConfig()) -> list[str]:
    """The table columns the fit ``key`` of a :class:`RegressionReport` reads its predictors from."""
    base = [config.volume] if key.startswith("weight_volume") else [config.count]
    return base + ([config.packing] if key.endswith("_packing") else [])


def fit_predictors(key: str, table, *, config: RegressionConfig = RegressionConfig()) -> np.ndarray:
    """The predictors of the fit ``key`` (``count``, ``count_packing``, ``weight``,
    ``weight_volume``, ``weight_volume_packing``) from the columns of ``table``."""
    column = fit_columns(key, config)[0]
    if key.endswith("_packing"):
        return packing_predictors(table, column, config=config)
    return table[column].astype(float).to_numpy()


def predict(report: RegressionReport, table, *, config: RegressionConfig = RegressionConfig(), where: str = "table"):
    """Seed count and seed weight of every panicle of ``table`` by the fits of ``report``.

    The report comes from panicles with a hand count (the calibration); ``table`` is a
    ``sorghum batch`` table of other panicles, which need no truth. Each row takes the first
    fit of :data:`COUNT_FITS` / :data:`WEIGHT_FITS` the report has and the row has the columns
    for (the packing-corrected fits first); a row that has none gets no value.

    Returns
    -------
    pandas.DataFrame
        ``scan``, ``seed_count_3d`` (the count), ``predicted_seed_count``, ``count_fit``,
        ``predicted_seed_weight_g``, ``weight_fit`` (the fit's name, or empty).
    """
    import pandas as pd

    if config.count not in table.columns:
        raise ValueError(f"{where}: no column {config.count}; expected a 'phenoskel sorghum batch' counts table")
    names = table["scan"].astype(str) if "scan" in table.columns else pd.Series(table.index.astype(str), index=table.index)
    out = pd.DataFrame({"scan": names.to_numpy(), "seed_count_3d": pd.to_numeric(table[config.count], errors="coerce").to_numpy()})
    table = table.reset_index(drop=True)
    counted = pd.to_numeric(table[config.count], errors="coerce").fillna(0).to_numpy() > 0  # no seed: a failed count
    fits = report.by_key()
    for target, fit_column, keys in (("seed_count", "count_fit", COUNT_FITS), ("seed_weight_g", "weight_fit", WEIGHT_FITS)):
        value, used = np.full(len(table), np.nan), np.full(len(table), "", dtype=object)
        for key in keys:
            fit = fits[key]
            if fit is None or not all(c in table.columns for c in fit_columns(key, config)):
                continue
            usable = usable_rows(table, fit_columns(key, config), where=where)[0]
            rows = np.zeros(len(table), bool)
            rows[usable.index] = True
            rows &= counted & np.isnan(value)
            if rows.any():
                value[rows] = fit.predict(fit_predictors(key, table[rows], config=config))
                used[rows] = fit.name
        out[f"predicted_{target}"], out[fit_column] = value, used
    return out


def packing_predictors(table, predictor: str, *, config: RegressionConfig = RegressionConfig()) -> np.ndarray:
    """(n, 2) predictors of a fit with the packing correction: ``predictor`` and ``predictor x
    seed packing``, from the columns of ``table``."""
    x = table[predictor].astype(float).to_numpy()
    return np.column_stack([x, x * table[config.packing].astype(float).to_numpy()])


def plot_fit(scores: FitScores, path: str | os.PathLike, *, xlabel: str, ylabel: str, title: str = "",
             others: list[FitScores] | None = None) -> os.PathLike:
    """Scatter of target vs predictor with the fitted line(s) (Fig. 3.15-3.17); a fit of several
    predictors is drawn against its own prediction, with the diagonal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from phenoskel import atomic

    fig, ax = plt.subplots(figsize=(5.5, 5))
    for k, s in enumerate([scores, *(others or [])]):
        colour = f"C{k}"
        x = s.x if s.x.ndim == 1 else s.predict(s.x)
        ax.scatter(x, s.y, s=14, c=colour, alpha=0.8,
                   label=f"{s.name}: R^2 {s.r2_fit:.3f} (test {s.r2.mean():.3f}), RMSE {s.rmse.mean():.3g}")
        line = np.linspace(x.min(), x.max(), 2)
        ax.plot(line, line if s.x.ndim > 1 else s.slope * line + s.intercept, c=colour, lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or f"{len(scores.x)} panicles, {len(scores.r2)} random 75/25 splits")
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=120)


def write_report(table, out: str | os.PathLike, *, config: RegressionConfig = RegressionConfig(),
                 where: str = "table", to_predict=None, to_predict_where: str = "table to predict") -> dict:
    """Write the Sec. 3.6 report into the folder ``out``: ``regression.json``, ``regression.csv``
    (one line per fit), ``count_fit.png`` (Fig. 3.15), ``weight_fit.png`` (Fig. 3.16),
    ``weight_volume_fit.png`` when the table has the seed volume, ``count_packing_fit.png`` and
    ``weight_volume_packing_fit.png`` when it has the seed packing and, when
    the table has 2D counts (:mod:`phenoskel.sorghum.count_2d`), ``count_2d_vs_3d.png``
    (Fig. 3.17) and ``count_2d_spread.png`` (Fig. 3.18); with ``to_predict`` (a table of other
    panicles), ``predictions.csv`` (:func:`predict`). Returns the JSON summary."""
    from pathlib import Path

    import pandas as pd

    from phenoskel import atomic
    from phenoskel.sorghum import count_2d

    out = Path(out)
    report = count_regression(table, config=config, where=where)
    summary = {"config": {k: getattr(config, k) for k in config.__dataclass_fields__}, **report.to_dict()}
    fits = report.fits()
    plot_fit(report.count, out / "count_fit.png", xlabel="3D count (CV count)", ylabel="true seed count")
    if report.weight is not None:
        plot_fit(report.weight, out / "weight_fit.png", xlabel="3D count (CV count)", ylabel="seed weight (g)")
    if report.weight_volume is not None:
        plot_fit(report.weight_volume, out / "weight_volume_fit.png", xlabel="seed volume from count and seed size (cm^3)",
                 ylabel="seed weight (g)")
    if report.count_packing is not None:
        plot_fit(report.count_packing, out / "count_packing_fit.png",
                 xlabel="predicted from the count and the count x seed packing", ylabel="true seed count")
    if report.weight_volume_packing is not None:
        plot_fit(report.weight_volume_packing, out / "weight_volume_packing_fit.png",
                 xlabel="predicted from the seed volume and the volume x seed packing (g)", ylabel="seed weight (g)")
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
    if to_predict is not None:
        predictions = predict(report, to_predict, config=config, where=to_predict_where)
        with atomic.atomic_path(out / "predictions.csv") as tmp:
            predictions.to_csv(tmp, index=False)
        summary["predictions"] = {"panicles": len(predictions),
                                  "with_count": int(predictions["predicted_seed_count"].notna().sum()),
                                  "with_weight": int(predictions["predicted_seed_weight_g"].notna().sum())}
    atomic.write_json(out / "regression.json", summary)
    return summary
