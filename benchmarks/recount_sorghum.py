"""The 3D count of a finished ``sorghum batch`` recomputed from the seed centres its scans wrote.

    python benchmarks/recount_sorghum.py RESULTS DATA [--count-config JSON ...] [--out CSV]

``RESULTS`` is the batch's ``--out`` folder, ``DATA`` the generated panicles it ran on (their
``panicle_truth.npz``). For every panicle the world seed centres of ``seed_centres.csv`` (with
their view and true seed) are counted again by :func:`phenoskel.sorghum.counting.count_seeds`
with the defaults and with each ``--count-config`` (``CountConfig`` overrides, e.g.
``'{"split_share": null}'``), and the sites are matched to the true seeds as the pipeline does
(:func:`phenoskel.sorghum.site_truth.site_truth`, in the frame of the true poses). Counting
takes about a second per panicle, so a change of the count can be measured on a batch of
fifty in a minute rather than an hour of reconstruction. Prints per setting: panicles within
5 % of the visible seeds, the count error, site precision and visible recall, and the median
misses by cause; ``--out`` writes one row per panicle and setting.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from phenoskel.datasets import read_panicle_truth
from phenoskel.sorghum.counting import CountConfig, count_seeds
from phenoskel.sorghum.site_truth import site_truth
from phenoskel.sorghum.truth_checks import rigid_alignment


def count_folder(folder: Path, config: CountConfig):
    """The count of a scan's results folder from its ``seed_centres.csv``, with the seed size
    the run counted with; the count, the centres and their table."""
    table = pd.read_csv(folder / "seed_centres.csv")
    diameter = json.loads((folder / "result.json").read_text())["counting"]["settings"]["seed_diameter"]
    config = CountConfig.from_dict({**config.to_dict(), "seed_diameter": diameter})
    centres = table[["x", "y", "z"]].to_numpy(float)
    return count_seeds(centres, views=table["view"].to_numpy(), config=config), centres, table


def site_scores(folder: Path, truth, count, centres: np.ndarray, table: pd.DataFrame):
    """The sites of ``count`` matched to the true seeds, as the pipeline does (in the frame of
    the true poses, each centre's true seed from the truth masks)."""
    registration = json.loads((folder / "registration.json").read_text())
    gauge = rigid_alignment(np.asarray(registration["poses_registered"]), np.asarray(registration["poses_true"]))
    rows = {n: i for i, n in enumerate(truth.view_names)}
    detection = table["true_seed"].to_numpy(np.int64) - 1  # true id 0: no true seed under the mask
    return site_truth(count, truth, centres, detection_seed=detection, views=[rows[n] for n in registration["views"]],
                      gauge=gauge)


def recount(folder: Path, truth, configs: dict[str, CountConfig]) -> list[dict]:
    out = []
    for name, config in configs.items():
        count, centres, table = count_folder(folder, config)
        sites = site_scores(folder, truth, count, centres, table)
        out.append({"scan": folder.name, "setting": name, "count": count.count, "split": count.split,
                    "visible": int(sites.visible_seeds),
                    "error": (count.count - sites.visible_seeds) / max(1, sites.visible_seeds),
                    "precision": sites.precision, "visible_recall": sites.visible_recall,
                    **{f"miss_{k}": v for k, v in sites.misses.items()}, **{f"false_{k}": v for k, v in sites.false_sites.items()}})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("data", type=Path)
    parser.add_argument("--count-config", action="append", default=[], help="CountConfig overrides as JSON (repeatable).")
    parser.add_argument("--out", type=Path, default=None, help="CSV of every panicle and setting (a new file).")
    args = parser.parse_args()
    if args.out is not None and args.out.exists():
        raise SystemExit(f"{args.out}: exists; give a new file")
    configs = {"defaults": CountConfig()}
    for text in args.count_config:
        configs[text] = CountConfig.from_dict({**CountConfig().to_dict(), **json.loads(text)})
    rows = []
    folders = sorted(f for f in args.results.glob("*") if (f / "seed_centres.csv").is_file() and (args.data / f.name).is_dir())
    for folder in folders:
        truth = read_panicle_truth(args.data / folder.name / "panicle_truth.npz")
        rows += recount(folder, truth, configs)
        print(folder.name, " ".join(f"{100 * r['error']:+.1f}%" for r in rows[-len(configs):]), flush=True)
    table = pd.DataFrame(rows)
    if args.out is not None:
        table.to_csv(args.out, index=False)
    print(f"\n{len(folders)} panicles from {args.results}")
    for name, part in table.groupby("setting", sort=False):
        e = part["error"]
        misses = " / ".join(f"{part[c].median():.0f}" for c in part.columns if c.startswith("miss_") and c != "miss_hidden")
        print(f"{name}: within 5 % {int((e.abs() <= 0.05).sum())} of {len(part)}; error median {100 * e.median():+.1f} % "
              f"(10-90 %: {100 * e.quantile(0.1):+.1f} to {100 * e.quantile(0.9):+.1f}), mean abs {100 * e.abs().mean():.1f} %; "
              f"precision {part['precision'].median():.3f}, visible recall {part['visible_recall'].median():.3f}; "
              f"misses (never segmented / merged / filtered / registration) {misses}; "
              f"false (duplicate / spurious) {part['false_duplicate'].median():.0f} / {part['false_spurious'].median():.0f}; "
              f"split {part['split'].median():.0f}")


if __name__ == "__main__":
    main()
