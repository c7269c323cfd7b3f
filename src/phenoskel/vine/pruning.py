"""Pruning-weight regression (thesis Sec. 5.5).

"We calculate pruning weight using a simple linear regression approach on five variables ...
Z-score normalization is used so variable magnitudes are balanced." (Sec. 5.5.1). Lasso
regression selects the useful variables; the model is assessed "with a 100-fold assessment
with a (70/30) train/test split", reporting mean and standard deviation of R^2 and RMSE over
the folds (Sec. 5.5.2, Table 5.1), against two single-variable baselines: cane pixel count
(Millan et al.) and cane surface area (Kicherer et al.). Fig. 5.14 drops one variable at a
time; Fig. 5.13 plots predictions against the truth.

Tables are pandas DataFrames with one row per vine, one column per feature (see
:mod:`phenoskel.vine.features`) and the measured weight in ``pruning_weight`` (kg).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phenoskel import atomic
from phenoskel.vine.features import ALL_FEATURES, PHENOSKEL_FEATURES, THESIS_FEATURES

BASELINES = {  # Table 5.1
    "Cane pixel count": ("cane_pixels",),  # Millan et al. [33]
    "Cane surface area": ("cane_area",),  # Kicherer et al. [22]
}


@dataclass(frozen=True)
class PruningConfig:
    """Evaluation protocol of Sec. 5.5.2."""

    folds: int = 100  # "100-fold assessment", Sec. 5.5.2
    test_fraction: float = 0.3  # "(70/30) train/test split", Sec. 5.5.2
    seed: int = 0
    target: str = "pruning_weight"  # kg
    # Fewer complete rows than this per fitted parameter (each variable and the intercept)
    # and Table 5.1 reports noise: refused (ours; the thesis fitted 5 variables to 144 vines).
    min_rows_per_parameter: int = 5

    def __post_init__(self) -> None:
        if self.folds < 1 or not 0 < self.test_fraction < 1:
            raise ValueError("PruningConfig: need folds >= 1 and 0 < test_fraction < 1")
        if self.min_rows_per_parameter < 0:
            raise ValueError("PruningConfig: min_rows_per_parameter must be >= 0")


@dataclass(frozen=True)
class PruningModel:
    """A z-scored linear model: ``weight = intercept + sum(coef * (x - mean) / std)``.

    Coefficients are in kg per standard deviation, comparable across variables as in the
    caption of Fig. 5.13.
    """

    features: tuple[str, ...]
    mean: np.ndarray
    std: np.ndarray
    coef: np.ndarray
    intercept: float

    def predict(self, table) -> np.ndarray:
        """Predicted pruning weight (kg) for every row of ``table``."""
        X = _columns(table, self.features, "PruningModel.predict")
        return self.intercept + ((X - self.mean) / self.std) @ self.coef

    def to_dict(self) -> dict:
        return {
            "kind": "phenoskel.pruning_weight.zscored_linear",
            "features": list(self.features),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "coef": self.coef.tolist(),
            "intercept": float(self.intercept),
        }

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "pruning-weight model") -> PruningModel:
        """The model of a :meth:`to_dict` mapping, checked against
        :class:`phenoskel.datasets.schema.PruningModelFile`; errors start with ``source``."""
        from phenoskel.datasets.schema import PruningModelFile, validate

        checked = validate(PruningModelFile, data, source)
        return cls(tuple(checked.features), np.asarray(checked.mean, float), np.asarray(checked.std, float),
                   np.asarray(checked.coef, float), float(checked.intercept))

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as JSON, atomically."""
        atomic.write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> PruningModel:
        from phenoskel.datasets.io import read_json

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"pruning-weight model {path} does not exist")
        return cls.from_dict(read_json(path, what="pruning-weight model"), source=str(path))


@dataclass(frozen=True)
class FoldScores:
    """R^2 and RMSE (kg) of one method over the random train/test splits."""

    r2: np.ndarray
    rmse: np.ndarray

    @property
    def summary(self) -> dict[str, float]:
        return {"r2_mean": float(self.r2.mean()), "r2_std": float(self.r2.std()),
                "rmse_mean": float(self.rmse.mean()), "rmse_std": float(self.rmse.std())}


@dataclass
class PruningReport:
    """Everything ``phenoskel vine pruning-weight`` reports."""

    model: PruningModel
    lasso: dict[str, float]
    methods: dict[str, FoldScores]
    drop_one: dict[str, FoldScores]
    rows_used: int
    rows_dropped: list[str] = field(default_factory=list)


def fit_pruning_model(table, features: Sequence[str] = THESIS_FEATURES, *, target: str = "pruning_weight") -> PruningModel:
    """Fit the z-scored linear model of Sec. 5.5.1 by least squares.

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"a": [1.0, 2, 3, 4], "pruning_weight": [0.5, 1.0, 1.5, 2.0]})
    >>> round(float(fit_pruning_model(t, ["a"]).predict(pd.DataFrame({"a": [5.0]}))[0]), 3)
    2.5
    """
    X = _columns(table, features, "fit_pruning_model")
    y = _target(table, target)
    return _fit(X, y, tuple(features))


def lasso_selection(table, features: Sequence[str] = THESIS_FEATURES + ("brightness", "skeleton_2d_pixels"),
                    *, target: str = "pruning_weight", seed: int = 0) -> dict[str, float]:
    """Lasso coefficients (kg per standard deviation) with the penalty chosen by 5-fold CV.

    A coefficient of exactly zero means Lasso found the variable unhelpful (Sec. 5.5.1).
    """
    from sklearn.linear_model import LassoCV

    X = _columns(table, features, "lasso_selection")
    y = _target(table, target)
    mean, std = _zscore_params(X)
    lasso = LassoCV(cv=min(5, len(y)), random_state=seed).fit((X - mean) / std, y)
    return {name: float(c) for name, c in zip(features, lasso.coef_)}


def evaluate(table, features: Sequence[str], *, config: PruningConfig | None = None) -> FoldScores:
    """R^2 and RMSE on the test part of ``config.folds`` random 70/30 splits (Sec. 5.5.2)."""
    from sklearn.metrics import mean_squared_error, r2_score
    from sklearn.model_selection import ShuffleSplit

    config = config or PruningConfig()
    X = _columns(table, features, "evaluate")
    y = _target(table, config.target)
    if len(y) < 4:
        raise ValueError(f"evaluate: need at least 4 vines for a 70/30 split, got {len(y)}")
    splits = ShuffleSplit(n_splits=config.folds, test_size=config.test_fraction, random_state=config.seed)
    r2, rmse = [], []
    for train, test in splits.split(X):
        model = _fit(X[train], y[train], tuple(features))
        predicted = model.intercept + ((X[test] - model.mean) / model.std) @ model.coef
        r2.append(r2_score(y[test], predicted))
        rmse.append(np.sqrt(mean_squared_error(y[test], predicted)))
    return FoldScores(np.array(r2), np.array(rmse))


def drop_one(table, features: Sequence[str] = THESIS_FEATURES, *, config: PruningConfig | None = None) -> dict[str, FoldScores]:
    """Fig. 5.14: the model's fold scores with each variable left out in turn."""
    return {name: evaluate(table, [f for f in features if f != name], config=config) for name in features}


def default_features(table) -> tuple[str, ...]:
    """phenoskel's variables (:data:`PHENOSKEL_FEATURES`) when the table has them, else the
    thesis's five (tables written before the own-space features existed)."""
    columns = set(_column_names(table))
    return PHENOSKEL_FEATURES if columns.issuperset(PHENOSKEL_FEATURES) else THESIS_FEATURES


def pruning_report(table, features: Sequence[str] | None = None, *, config: PruningConfig | None = None) -> PruningReport:
    """Fit, Lasso selection, Table 5.1 comparison and drop-one analysis on one table.

    ``features`` defaults to :func:`default_features`. When they are not the thesis's five,
    the table also gets a row for the thesis's five ("Ours, thesis variables"). Rows missing a
    value any method needs are left out (and listed in ``rows_dropped``).
    """
    config = config or PruningConfig()
    features = tuple(features) if features is not None else default_features(table)
    thesis_row = features != THESIS_FEATURES and set(_column_names(table)).issuperset(THESIS_FEATURES)
    needed = list(dict.fromkeys([*features, *sum(BASELINES.values(), ()), *_lasso_features(table, features),
                                 *(THESIS_FEATURES if thesis_row else ())]))
    table, dropped = complete_rows(table, needed + [config.target])
    parameters = len(features) + 1
    if len(table) < config.min_rows_per_parameter * parameters:
        raise ValueError(
            f"pruning_report: {len(table)} complete rows for a model of {parameters} parameters ({len(features)} variables "
            f"and the intercept); need at least {config.min_rows_per_parameter * parameters} "
            f"({config.min_rows_per_parameter} rows per parameter, docs/vine_pipeline.md), or R^2 reports noise"
        )
    methods = {"Ours": evaluate(table, features, config=config)}
    if thesis_row:
        methods["Ours, thesis variables"] = evaluate(table, THESIS_FEATURES, config=config)
    methods.update({name: evaluate(table, cols, config=config) for name, cols in BASELINES.items()})
    return PruningReport(
        model=fit_pruning_model(table, features, target=config.target),
        lasso=lasso_selection(table, _lasso_features(table, features), target=config.target, seed=config.seed),
        methods=methods,
        drop_one=drop_one(table, features, config=config),
        rows_used=len(table),
        rows_dropped=dropped,
    )


def format_table_5_1(methods: dict[str, FoldScores]) -> str:
    """The comparison in the layout of Table 5.1 (R^2 and RMSE in kg, mean and std over folds)."""
    lines = [f"{'':<24}{'R^2':^17}{'RMSE (kg)':^17}",
             f"{'Method':<24}{'Avg.':>8}{'Std.Dev.':>9}{'Avg.':>8}{'Std.Dev.':>9}"]
    for name, scores in methods.items():
        s = scores.summary
        lines.append(f"{name:<24}{s['r2_mean']:>8.2f}{s['r2_std']:>9.2f}{s['rmse_mean']:>8.2f}{s['rmse_std']:>9.2f}")
    return "\n".join(lines)


def format_drop_one(full: FoldScores, dropped: dict[str, FoldScores]) -> str:
    """Fig. 5.14 as text: test R^2 and RMSE with each variable dropped."""
    lines = [f"{'Dropped variable':<24}{'R^2':>8}{'RMSE (kg)':>11}"]
    s = full.summary
    lines.append(f"{'(none)':<24}{s['r2_mean']:>8.3f}{s['rmse_mean']:>11.3f}")
    for name, scores in dropped.items():
        d = scores.summary
        lines.append(f"{name:<24}{d['r2_mean']:>8.3f}{d['rmse_mean']:>11.3f}")
    return "\n".join(lines)


def cross_validated_predictions(table, features: Sequence[str] = THESIS_FEATURES, *,
                                target: str = "pruning_weight", seed: int = 0) -> np.ndarray:
    """Out-of-fold predictions (5-fold) for the residual plot: no vine is predicted by a model
    that saw it."""
    from sklearn.model_selection import KFold

    X = _columns(table, features, "cross_validated_predictions")
    y = _target(table, target)
    predicted = np.empty_like(y)
    for train, test in KFold(n_splits=min(5, len(y)), shuffle=True, random_state=seed).split(X):
        model = _fit(X[train], y[train], tuple(features))
        predicted[test] = model.intercept + ((X[test] - model.mean) / model.std) @ model.coef
    return predicted


def plot_residuals(truth: np.ndarray, predicted: np.ndarray, path: str | os.PathLike, *, title: str = "") -> None:
    """Fig. 5.13: predicted vs measured pruning weight, and residuals vs measured (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 4))
    lim = [min(truth.min(), predicted.min()), max(truth.max(), predicted.max())]
    ax1.scatter(truth, predicted, s=12)
    ax1.plot(lim, lim, "k--", lw=1)
    ax1.set(xlabel="measured pruning weight (kg)", ylabel="predicted (kg)", title=title or "Prediction")
    ax2.scatter(truth, predicted - truth, s=12)
    ax2.axhline(0, color="k", lw=1)
    ax2.set(xlabel="measured pruning weight (kg)", ylabel="residual (kg)", title="Residuals")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=120)


def plot_drop_one(full: FoldScores, dropped: dict[str, FoldScores], path: str | os.PathLike) -> None:
    """Fig. 5.14: test R^2 and RMSE (mean and std over folds) with each variable dropped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["(none)", *dropped]
    scores = [full, *dropped.values()]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, attr, label in zip(axes, ("r2", "rmse"), ("test R^2", "test RMSE (kg)")):
        values = [getattr(s, attr) for s in scores]
        ax.bar(range(len(names)), [v.mean() for v in values], yerr=[v.std() for v in values], capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set(ylabel=label, title=f"{label}, one variable dropped")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=120)


def _lasso_features(table, features) -> list[str]:
    extra = [f for f in ("brightness", "skeleton_2d_pixels") if f in _column_names(table) and f not in features]
    return [*features, *extra]


def _fit(X: np.ndarray, y: np.ndarray, features: tuple[str, ...]) -> PruningModel:
    mean, std = _zscore_params(X)
    Z = np.c_[np.ones(len(X)), (X - mean) / std]
    solution, *_ = np.linalg.lstsq(Z, y, rcond=None)
    return PruningModel(features, mean, std, solution[1:], float(solution[0]))


def _zscore_params(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = X.mean(axis=0)
    std = X.std(axis=0)
    return mean, np.where(std > 0, std, 1.0)  # a constant column contributes nothing


def _column_names(table) -> list[str]:
    return list(getattr(table, "columns", table.keys()))


def _columns(table, features: Sequence[str], where: str) -> np.ndarray:
    if len(features) == 0:
        raise ValueError(f"{where}: no features given")
    missing = [f for f in features if f not in _column_names(table)]
    if missing:
        raise ValueError(f"{where}: table has no column(s) {missing}; known features: {list(ALL_FEATURES)}")
    X = np.column_stack([np.asarray(table[f], dtype=float) for f in features])
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{where}: feature columns contain NaN or infinite values")
    return X


def _target(table, target: str) -> np.ndarray:
    if target not in _column_names(table):
        raise ValueError(f"table has no target column {target!r} (measured pruning weight, kg)")
    y = np.asarray(table[target], dtype=float)
    if not np.all(np.isfinite(y)):
        raise ValueError(f"target column {target!r} contains NaN or infinite values")
    return y


def complete_rows(table, columns: Sequence[str]):
    """``(rows of table with a finite value in every column, names of the other rows)``.

    Fitting and applying a model both leave such rows out (and name them); a row is named by
    its ``scan`` column, else its index.
    """
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"table has no column(s) {missing}")
    ok = np.isfinite(table[list(columns)].to_numpy(dtype=float)).all(axis=1)
    names = table["scan"].astype(str) if "scan" in table.columns else table.index.astype(str)
    return table[ok].reset_index(drop=True), list(names[~ok])


def read_table(path: str | os.PathLike):
    """Read a phenotype table (CSV or Parquet) into a DataFrame.

    The feature columns (:data:`~phenoskel.vine.features.ALL_FEATURES`) and
    ``pruning_weight`` must hold numbers; empty cells are missing values. Errors name the
    file, the column and the row (1 = the first row after the header).
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"phenotype table {path} does not exist")
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".pq", ".csv"):
        raise ValueError(f"phenotype table {path}: expected a .csv or .parquet file")
    try:
        if suffix == ".csv":
            import io

            from phenoskel.datasets.io import read_text

            table = pd.read_csv(io.StringIO(read_text(path, what="phenotype table")))
        else:
            table = pd.read_parquet(path)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path}: empty table; expected a header line with the columns (scan, features, pruning_weight)") from None
    except Exception as exc:  # pandas and pyarrow raise many types for a damaged file
        if isinstance(exc, (OSError, ValueError)) and str(exc).startswith(f"{path}: "):
            raise  # read_text's own message
        reason = " ".join(str(exc).replace(str(path), "").split())[:200]
        raise ValueError(f"{path}: not a readable {suffix[1:]} table ({reason})") from None
    return _numeric_columns(table, path)


def _numeric_columns(table, path: Path):
    """``table`` with its feature and target columns as floats; text in them names the cell."""
    import pandas as pd

    for column in (*ALL_FEATURES, "pruning_weight"):
        if column not in table.columns or pd.api.types.is_numeric_dtype(table[column]):
            continue
        numbers = pd.to_numeric(table[column], errors="coerce")
        bad = numbers.isna() & table[column].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            scan = f" (scan {table['scan'].iloc[row]!r})" if "scan" in table.columns else ""
            raise ValueError(f"{path}: column {column}, row {row + 1}{scan}: expected a number, got {table[column].iloc[row]!r}")
        table[column] = numbers.astype(float)
    return table


def write_report(report: PruningReport, table, out: str | os.PathLike, *, config: PruningConfig | None = None) -> dict:
    """Write the report files into ``out``: table_5_1.txt, drop_one.txt, report.json,
    residuals.png (Fig. 5.13) and drop_one.png (Fig. 5.14). Returns the JSON summary."""
    config = config or PruningConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table, _ = complete_rows(table, list(report.model.features) + [config.target])
    predicted = cross_validated_predictions(table, report.model.features, target=config.target, seed=config.seed)
    plot_residuals(table[config.target].to_numpy(float), predicted, out / "residuals.png",
                   title="Linear model, out-of-fold (5-fold)")
    plot_drop_one(report.methods["Ours"], report.drop_one, out / "drop_one.png")
    atomic.write_text(out / "table_5_1.txt", format_table_5_1(report.methods) + "\n")
    atomic.write_text(out / "drop_one.txt", format_drop_one(report.methods["Ours"], report.drop_one) + "\n")
    summary = {
        "protocol": {"folds": config.folds, "test_fraction": config.test_fraction, "seed": config.seed},
        "rows_used": report.rows_used,
        "rows_dropped": report.rows_dropped,
        "methods": {name: s.summary for name, s in report.methods.items()},
        "drop_one": {name: s.summary for name, s in report.drop_one.items()},
        "lasso": report.lasso,
        "model": report.model.to_dict(),
    }
    atomic.write_json(out / "report.json", summary)
    return summary
