"""The 2D counts of a finished ``sorghum batch`` from the seed masks its scans wrote.

    python benchmarks/recount_sorghum_2d.py RESULTS TABLE --out NEW_TABLE

``RESULTS`` is the batch's ``--out`` folder (one ``<scan>/masks/<view>.png`` of uint16 seed
instances per kept view), ``TABLE`` its ``counts.csv``. The ``count_2d_*`` columns of every row
are recomputed by :func:`phenoskel.sorghum.count_2d.ring_result_entry` on those masks, as
``phenoskel sorghum run`` computes them, and the table is written to ``NEW_TABLE`` (never over
``TABLE``). It lets a change of the 2D rule be measured on a batch without running it again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

from phenoskel.sorghum.count_2d import ring_result_entry


def recount(results: Path, table: pd.DataFrame) -> pd.DataFrame:
    table = table.copy()
    for i, scan in table["scan"].items():
        masks = sorted((results / str(scan) / "masks").glob("*.png"))
        for key, value in ring_result_entry({m.stem: np.asarray(Image.open(m)) for m in masks}).items():
            table.loc[i, key] = value
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("table", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if args.out.resolve() == args.table.resolve() or args.out.exists():
        raise SystemExit(f"{args.out}: exists or is the input table; give a new file")
    table = recount(args.results, pd.read_csv(args.table))
    table.to_csv(args.out, index=False)
    whole = table["count_2d_whole"].astype(str).str.lower().eq("true")
    print(f"{args.out}: {int(whole.sum())} of {len(table)} panicles whole in four views")


if __name__ == "__main__":
    main()
