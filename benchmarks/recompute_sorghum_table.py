"""The 2D counts, the 3D count and the seed packing of a finished ``sorghum batch`` from the
files its scans wrote.

    python benchmarks/recompute_sorghum_table.py RESULTS TABLE --out NEW_TABLE [--recount DATA]

``RESULTS`` is the batch's ``--out`` folder, ``TABLE`` its ``counts.csv``. For every row, as
``phenoskel sorghum run`` computes them:

- the ``count_2d_*`` columns, by :func:`phenoskel.sorghum.count_2d.ring_result_entry` on the
  uint16 seed instances of ``<scan>/masks/<view>.png``;
- with ``--recount DATA`` (the generated panicles the batch ran on), the 3D count again from
  ``<scan>/seed_centres.csv`` with the present ``CountConfig`` defaults
  (``benchmarks/recount_sorghum.py``): ``seed_count``, ``counting.seed_count``,
  ``counting.split_sites``, ``seed_volume_cm3`` and the sites' truth columns
  (``truth.site_precision``, ``truth.site_visible_recall``, ``truth.count_error_visible``);
- ``seed_packing``, by :func:`phenoskel.sorghum.seed_size.seed_packing` on the sites (those of
  ``<scan>/seed_sites.ply``, or the recount's) and the row's ``seed_size.diameter_mm``.

The table is written to ``NEW_TABLE`` (never over ``TABLE``). It lets a change of these rules be
measured on a batch, or a batch of an older version be brought up to the present columns,
without running it again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

from recount_sorghum import count_folder, site_scores

from phenoskel.datasets import read_panicle_truth
from phenoskel.pointcloud.io import read_cloud
from phenoskel.sorghum.count_2d import ring_result_entry
from phenoskel.sorghum.counting import CountConfig
from phenoskel.sorghum.seed_size import seed_packing, seed_volume_cm3


def recompute(results: Path, table: pd.DataFrame, *, recount_data: Path | None = None) -> pd.DataFrame:
    table = table.copy()
    for i, scan in table["scan"].items():
        folder = results / str(scan)
        masks = sorted((folder / "masks").glob("*.png"))
        for key, value in ring_result_entry({m.stem: np.asarray(Image.open(m)) for m in masks}).items():
            table.loc[i, key] = value
        diameter = 1e-3 * float(table.loc[i, "seed_size.diameter_mm"]) if "seed_size.diameter_mm" in table else np.nan
        sites = read_cloud(folder / "seed_sites.ply").points if (folder / "seed_sites.ply").exists() else None
        if recount_data is not None and (folder / "seed_centres.csv").exists():
            count, centres, centre_table = count_folder(folder, CountConfig())
            sites = count.sites
            table.loc[i, ["seed_count", "counting.seed_count", "counting.split_sites"]] = [count.count, count.count, count.split]
            table.loc[i, "seed_volume_cm3"] = seed_volume_cm3(count.count, diameter) if np.isfinite(diameter) else np.nan
            truth_file = recount_data / str(scan) / "panicle_truth.npz"
            if truth_file.exists():
                scores = site_scores(folder, read_panicle_truth(truth_file), count, centres, centre_table)
                table.loc[i, ["truth.site_precision", "truth.site_visible_recall", "truth.count_error_visible"]] = [
                    scores.precision, scores.visible_recall, count.count - scores.visible_seeds]
        if sites is not None and np.isfinite(diameter):
            table.loc[i, "seed_packing"] = seed_packing(sites, diameter=diameter, count=len(sites))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("table", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--recount", type=Path, default=None, metavar="DATA",
                        help="Count again with the present defaults; DATA: the generated panicles, for the sites' truth.")
    args = parser.parse_args()
    if args.out.resolve() == args.table.resolve() or args.out.exists():
        raise SystemExit(f"{args.out}: exists or is the input table; give a new file")
    table = recompute(args.results, pd.read_csv(args.table), recount_data=args.recount)
    table.to_csv(args.out, index=False)
    whole = table["count_2d_whole"].astype(str).str.lower().eq("true")
    print(f"{args.out}: {int(whole.sum())} of {len(table)} panicles whole in four views, "
          f"{int(table['seed_packing'].notna().sum()) if 'seed_packing' in table else 0} with a seed packing")


if __name__ == "__main__":
    main()
