"""Per-panicle and per-species figures of one or more ``phenoskel sorghum batch`` tables.

    python benchmarks/summarise_sorghum_batch.py results/b50/counts.csv [results/rerun/counts.csv ...] \\
        [--merged results/b50_merged.csv] [--json results/b50_summary.json]

A later table's row replaces an earlier table's row of the same scan (a rerun of some panicles
with other settings); ``--merged`` writes the combined table, which ``phenoskel sorghum regress``
reads. Needs the truth columns of generated panicles (``truth.visible_seeds`` and the others
``sorghum run`` writes on a scan with ``panicle_truth.npz``). Prints, per panicle and per
species: the count against the seeds visible in the kept views, site precision and visible
recall, the registered pose error, which tables the row came from, and how many panicles meet
the 5 % count goal; the same as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tables", type=Path, nargs="+")
    parser.add_argument("--merged", type=Path, default=None, help="write the combined table (CSV) here")
    parser.add_argument("--json", type=Path, default=None, help="write the summary here")
    args = parser.parse_args()

    import numpy as np
    import pandas as pd

    frames = []
    for i, path in enumerate(args.tables):
        if not path.is_file():
            parser.error(f"{path}: no such table")
        frame = pd.read_csv(path)
        missing = [c for c in ("scan", "status", "seed_count", "truth.visible_seeds") if c not in frame.columns]
        if missing:
            parser.error(f"{path}: not a sorghum batch table of generated panicles (no column {missing[0]!r})")
        frames.append(frame.assign(_table=i))
    table = pd.concat(frames).drop_duplicates("scan", keep="last").sort_values("scan").reset_index(drop=True)
    if args.merged is not None:
        table.drop(columns="_table").to_csv(args.merged, index=False)
    ok = table[table["status"] == "ok"].copy()
    ok["count_error_pct"] = 100 * (ok["seed_count"] - ok["truth.visible_seeds"]) / ok["truth.visible_seeds"]
    species = ok["truth.species"] if "truth.species" in ok else pd.Series("?", index=ok.index)
    ok["species"] = species.fillna("?")
    columns = ["scan", "species", "seed_count", "truth.visible_seeds", "count_error_pct", "truth.site_precision",
               "truth.site_visible_recall", "truth.pose_error_mm_median", "truth.rotation_mrad_median", "_table"]
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(ok[columns].round(3).to_string(index=False))
    within = (ok["count_error_pct"].abs() <= 5).sum()
    summary = {
        "tables": [str(p) for p in args.tables],
        "panicles": int(len(table)), "ok": int(len(ok)), "failed": sorted(table.loc[table["status"] != "ok", "scan"]),
        "within_5_percent": int(within),
        "count_error_pct": _spread(ok["count_error_pct"]),
        "abs_count_error_pct_median": float(ok["count_error_pct"].abs().median()),
        "site_precision": _spread(ok["truth.site_precision"]),
        "site_visible_recall": _spread(ok["truth.site_visible_recall"]),
        "pose_error_mm_median": _spread(ok["truth.pose_error_mm_median"]),
        "rotation_mrad_median": _spread(ok["truth.rotation_mrad_median"]),
        "per_species": {
            name: {"panicles": int(len(group)), "within_5_percent": int((group["count_error_pct"].abs() <= 5).sum()),
                   "count_error_pct_median": float(group["count_error_pct"].median()),
                   "site_precision_median": float(group["truth.site_precision"].median()),
                   "pose_error_mm_median": float(group["truth.pose_error_mm_median"].median())}
            for name, group in ok.groupby("species")
        },
    }
    if "truth.pose_error_mm_median_less_offset" in ok:  # tables of runs that record the common offset
        summary["pose_error_mm_median_less_offset"] = _spread(ok["truth.pose_error_mm_median_less_offset"])
        summary["pose_offset_camera_mm_z"] = _spread(ok["truth.pose_offset_camera_mm.z"])
    if "timings.total" in ok:
        summary["wall_s_per_panicle"] = _spread(ok["timings.total"])
    print(f"\n{len(ok)} of {len(table)} panicles ran; {within} within 5 % of the visible seeds; "
          f"count error median {np.median(ok['count_error_pct']):+.1f} % "
          f"(|error| median {summary['abs_count_error_pct_median']:.1f} %); pose error median "
          f"{ok['truth.pose_error_mm_median'].median():.2f} mm")
    for name, row in summary["per_species"].items():
        print(f"  {name:18s} {row['panicles']} panicles, {row['within_5_percent']} within 5 %, count error median "
              f"{row['count_error_pct_median']:+.1f} %, site precision {row['site_precision_median']:.3f}, "
              f"pose {row['pose_error_mm_median']:.2f} mm")
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=2))


def _spread(values) -> dict:
    import numpy as np

    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {}
    return {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)), "p90": float(np.percentile(v, 90)),
            "min": float(v.min()), "max": float(v.max())}


if __name__ == "__main__":
    main()
