"""The count and weight fits of ``sorghum regress`` fitted on one batch and scored on another.

    python benchmarks/sorghum_regress_heldout.py TRAIN_TABLE TEST_TABLE

Both tables are ``sorghum batch`` counts tables (``benchmarks/recompute_sorghum_table.py``
adds the seed packing to one of an older version). Each fit that ``sorghum regress`` makes on
``TRAIN_TABLE`` (on all its rows) predicts the panicles of ``TEST_TABLE``, which chose
nothing: their R^2 and RMSE say whether a fit, and the packing correction in particular,
carries over to panicles it never saw, beyond the random splits of one table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from phenoskel.sorghum.regression import RegressionConfig, count_regression, fit_columns, fit_predictors, r2_score, usable_rows
from phenoskel.vine.pruning import read_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("train", type=Path)
    parser.add_argument("test", type=Path)
    args = parser.parse_args()
    config = RegressionConfig()
    report = count_regression(read_table(args.train), config=config, where=str(args.train))
    test = read_table(args.test)
    fits = report.by_key()
    print(f"{'fit':<42}{'train R^2':>10}{'split R^2':>10}{'test rows':>10}{'test R^2':>10}{'test RMSE':>11}")
    for key, fit in fits.items():
        if fit is None:
            continue
        target = config.truth_weight if key.startswith("weight") else config.truth_count
        needed = [config.count, target, *fit_columns(key, config)]
        if not all(c in test.columns for c in needed):
            print(f"{fit.name:<42}{fit.r2_fit:>10.3f}{fit.r2.mean():>10.3f}  (the test table lacks a column it needs)")
            continue
        rows = usable_rows(test, needed, where=str(args.test))[0]
        rows = rows[rows[config.count].astype(float) > 0]  # a count of no seed failed
        predicted = fit.predict(fit_predictors(key, rows, config=config))
        truth = rows[target].astype(float).to_numpy()
        rmse = float(np.sqrt(np.mean((truth - predicted) ** 2)))
        print(f"{fit.name:<42}{fit.r2_fit:>10.3f}{fit.r2.mean():>10.3f}{len(rows):>10}{r2_score(truth, predicted):>10.3f}{rmse:>11.4g}")


if __name__ == "__main__":
    main()
