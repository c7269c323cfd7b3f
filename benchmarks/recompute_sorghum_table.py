"""The 2D counts and the seed packing of a finished ``sorghum batch`` from the files its scans wrote.

    python benchmarks/recompute_sorghum_table.py RESULTS TABLE --out NEW_TABLE

``RESULTS`` is the batch's ``--out`` folder, ``TABLE`` its ``counts.csv``. For every row, as
``phenoskel sorghum run`` computes them:

- the ``count_2d_*`` columns, by :func:`phenoskel.sorghum.count_2d.ring_result_entry` on the
  uint16 seed instances of ``<scan>/masks/<view>.png``;
- ``seed_packing``, by :func:`phenoskel.sorghum.seed_size.seed_packing` on the sites of
  ``<scan>/seed_sites.ply`` and the row's ``seed_size.diameter_mm``.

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

from phenoskel.pointcloud.io import read_cloud
from phenoskel.sorghum.count_2d import ring_result_entry
from phenoskel.sorghum.seed_size import seed_packing


def recompute(results: Path, table: pd.DataFrame) -> pd.DataFrame:
    table = table.copy()
    for i, scan in table["scan"].items():
        folder = results / str(scan)
        masks = sorted((folder / "masks").glob("*.png"))
        for key, value in ring_result_entry({m.stem: np.asarray(Image.open(m)) for m in masks}).items():
            table.loc[i, key] = value
        sites = folder / "seed_sites.ply"
        if sites.exists() and pd.notna(table.loc[i, "seed_size.diameter_mm"]):
            points = read_cloud(sites).points
            table.loc[i, "seed_packing"] = seed_packing(points, diameter=1e-3 * float(table.loc[i, "seed_size.diameter_mm"]),
                                                        count=len(points))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("table", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if args.out.resolve() == args.table.resolve() or args.out.exists():
        raise SystemExit(f"{args.out}: exists or is the input table; give a new file")
    table = recompute(args.results, pd.read_csv(args.table))
    table.to_csv(args.out, index=False)
    whole = table["count_2d_whole"].astype(str).str.lower().eq("true")
    print(f"{args.out}: {int(whole.sum())} of {len(table)} panicles whole in four views, "
          f"{int(table['seed_packing'].notna().sum())} with a seed packing")


if __name__ == "__main__":
    main()
