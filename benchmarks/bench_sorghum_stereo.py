"""SGBM settings and the invalid-disparity filter of the seed points, on generated panicles.

    python benchmarks/bench_sorghum_stereo.py views DATA [--views 2]
    python benchmarks/bench_sorghum_stereo.py pipeline SCAN [SCAN ...] [--variant NAME ...]

``views``: on the first ``--views`` frames of every panicle of DATA (a ``phenoskel synth
panicles`` folder), SGBM with each setting of :data:`SGBM_VARIANTS` on the panicle region (and
the view's disparity shift, taken from the true masks, where the setting has it), the
true seed masks (seeds of >= 30 px), and per threshold of the invalid-pixel share: the share of
seeds that pass, and the share of seeds that pass with a median depth over 2 mm from the true
depth; and the depth bias, the median of (stereo depth - true depth) over the seed pixels away
from a seed's rim (5 x 5 px of one seed round them; errors of 5 mm and more left out):
positive reads deeper than the surface is. Ratios are against the first setting (the canes' SGBM checks), run in the same process.

``pipeline``: each scan through the whole reconstruction once per variant of
:data:`PIPELINE_VARIANTS` (stereo checks, seed filters), the seed network run once per scan and
its instances reused, and the count against the visible seeds, site precision and visible
recall, pose error and the seeds kept, one JSON line per scan and variant, then a summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

SGBM_ONLY = {"seed_refine_iterations": 0}  # SGBM's own sub-pixel fit, no seed shift
CANES = {"speckle_window_size": 100, "uniqueness_ratio": 10, "block_size": 5, **SGBM_ONLY}  # phenoskel.stereo.SGBMConfig's defaults
SEEDS_5 = {"block_size": 5, **SGBM_ONLY}  # the sorghum checks (speckle 20, uniqueness 5) with the canes' window
SGBM_VARIANTS = {  # name: overrides of the sorghum StereoConfig (its fields, or SGBMConfig's for the matcher itself)
    "canes' checks": CANES,
    "speckle 20": {**CANES, "speckle_window_size": 20},
    "speckle 20, uniqueness 5": SEEDS_5,
    "no speckle filter": {**CANES, "speckle_window_size": 0},
    "no checks": {**SEEDS_5, "uniqueness_ratio": 0, "speckle_window_size": 0, "disp12_max_diff": -1},
    "block 3": SGBM_ONLY,
    "block 3, view shift of 2 Lucas-Kanade steps in 5 px (default)": {},
    "block 3, view shift, 3 px": {"seed_refine_window": 3},
    "block 3, view shift, 7 px": {"seed_refine_window": 7},
    "block 3, view shift, 4 steps": {"seed_refine_iterations": 4},
    "block 3, 2 Lucas-Kanade steps in 5 px on every pixel": {**SGBM_ONLY, "subpixel_iterations": 2, "subpixel_window": 5},
    "block 1": {"block_size": 1, **SGBM_ONLY},
    "block 7": {"block_size": 7, **SGBM_ONLY},
    "8 paths (hh)": {**SEEDS_5, "mode": "hh"},
    "half the penalties": {**SEEDS_5, "p1_factor": 4, "p2_factor": 16},
}
THRESHOLDS = (0.15, 0.25, 0.35, 0.5)
THESIS_OUTLIERS = {"max_outlier_share": 0.15, "landmark_max_outlier_share": None}  # one 15 % share for all seeds
PIPELINE_VARIANTS = {  # name: overrides of SorghumConfig's stages (stereo, seed_points, counting)
    "15 %, canes' checks": {"stereo": CANES, "seed_points": {**THESIS_OUTLIERS, "max_invalid_share": 0.15}},
    "35 %, canes' checks": {"stereo": CANES, "seed_points": THESIS_OUTLIERS},
    "50 %, canes' checks": {"stereo": CANES, "seed_points": {**THESIS_OUTLIERS, "max_invalid_share": 0.5}},
    "35 %, seeds' checks, block 5": {"stereo": SEEDS_5, "seed_points": THESIS_OUTLIERS},
    "35 %, seeds' checks, block 3": {"stereo": SGBM_ONLY, "seed_points": THESIS_OUTLIERS},
    "block 3, outliers 25 %": {"stereo": SGBM_ONLY, "seed_points": {"landmark_max_outlier_share": None}},
    "block 3, outliers 25 %, landmarks 15 %": {"stereo": SGBM_ONLY},
    "block 3, outliers 25 %, landmarks 15 %, view shift (default)": {},
    "block 3, outliers 25 %, landmarks 15 % / 15 %": {"seed_points": {"landmark_max_invalid_share": 0.15}},
    "block 3, outliers 25 %, invalid 50 %, landmarks 15 % / 35 %": {
        "seed_points": {"max_invalid_share": 0.5, "landmark_max_invalid_share": 0.35}},
}


def views(data: Path, per_panicle: int) -> None:
    from phenoskel.datasets import read_scan
    from phenoskel.datasets.synthetic import read_scan_index
    from phenoskel.sorghum.pipeline import StereoConfig, _sgbm, _shifted_disparity
    from phenoskel.sorghum.seed_points import disparity_in_region, panicle_region

    scans = sorted(p for p in data.glob("panicle_*") if (p / "scan.json").is_file())
    if not scans:
        raise SystemExit(f"{data}: no panicle scans")
    stereo_fields = {f.name for f in dataclasses.fields(StereoConfig)}
    passed = {name: [] for name in SGBM_VARIANTS}
    interior_error = {name: [] for name in SGBM_VARIANTS}
    seconds = {name: 0.0 for name in SGBM_VARIANTS}
    for path in scans:
        names = read_scan_index(path).frames[:per_panicle]
        scan = read_scan(path, frames=names, maps=("instance_map", "depth"))
        for frame in scan.frames:
            region = panicle_region(frame.left)
            labels = frame.instance_map.astype(np.int64)
            ids, area = np.unique(labels[labels > 0], return_counts=True)
            seeds = ids[area >= 30]
            true_depth = _median_per_seed(labels, frame.depth, seeds)
            interior = _interior(labels)
            for name, overrides in SGBM_VARIANTS.items():
                stereo = StereoConfig(**{k: v for k, v in overrides.items() if k in stereo_fields})
                config = dataclasses.replace(_sgbm(frame.rig, stereo), **{k: v for k, v in overrides.items() if k not in stereo_fields})
                start = time.process_time()
                disparity, valid = disparity_in_region(frame.left, frame.right, region, config)
                disparity, _ = _shifted_disparity(frame, region, labels, disparity, valid, stereo)  # from the true masks' seeds
                seconds[name] += time.process_time() - start
                depth = np.where(valid, frame.rig.disparity_to_depth(np.where(valid, disparity, 1.0)), np.nan)
                share = 1.0 - np.bincount(labels[valid], minlength=labels.max() + 1)[seeds] / np.bincount(labels.ravel())[seeds]
                error = np.abs(_median_per_seed(labels, depth, seeds) - true_depth)
                passed[name].append(np.stack([share, np.nan_to_num(error, nan=np.inf)], 1))
                pixel_error = (depth - frame.depth)[interior & valid]
                interior_error[name].append(pixel_error[np.abs(pixel_error) < 0.005])  # gross mismatches aside
    base = None
    print(f"{len(scans)} panicles x {per_panicle} views")
    for name, rows in passed.items():
        rows = np.concatenate(rows)
        cells = []
        for t in THRESHOLDS:
            ok = rows[:, 0] <= t
            cells.append(f"<= {t:.0%}: pass {ok.mean():.3f}, over 2 mm {np.mean(ok & (rows[:, 1] > 0.002)):.3f}")
        base = base or seconds[name]
        bias = 1000 * np.median(np.concatenate(interior_error[name]))
        print(f"{name:36s} {len(rows)} seeds | " + " | ".join(cells) + f" | depth bias {bias:+.2f} mm"
              f" | SGBM {seconds[name] / base:.2f}x")


def _interior(labels: np.ndarray) -> np.ndarray:
    """Seed pixels whose 5 x 5 neighbourhood is all the same seed (away from its rim)."""
    from scipy import ndimage

    return (labels > 0) & (ndimage.maximum_filter(labels, 5) == labels) & (ndimage.minimum_filter(labels, 5) == labels)


def _median_per_seed(labels: np.ndarray, depth: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Median depth of each seed's pixels that have one; NaN for a seed without any."""
    from scipy import ndimage

    finite = np.isfinite(depth)
    medians = np.asarray(ndimage.median(np.where(finite, depth, 0.0), labels=np.where(finite, labels, 0), index=seeds))
    return np.where(medians > 0, medians, np.nan)  # 0: none of the seed's pixels has a depth


class _Memo:
    """The shipped seed network, run once per distinct image crop."""

    def __init__(self, segment):
        self.segment, self.seen = segment, {}

    def __call__(self, image):
        key = hashlib.sha1(np.ascontiguousarray(image).tobytes()).hexdigest()
        if key not in self.seen:
            self.seen[key] = self.segment(image)
        return self.seen[key]


def pipeline(scans: list[Path], variants: list[str]) -> None:
    from phenoskel.sorghum import pipeline as P

    unknown = [v for v in variants if v not in PIPELINE_VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant {unknown[0]!r}; choose from {list(PIPELINE_VARIANTS)}")

    rows = []
    for path in scans:
        scan = P.load_panicle_scan(path)
        segment, _, _ = P._segmenter(scan, P.SorghumConfig(), None)
        memo = _Memo(segment)
        for name in variants:
            config = P.SorghumConfig(figures=False)
            config = dataclasses.replace(config, **{stage: dataclasses.replace(getattr(config, stage), **overrides)
                                                    for stage, overrides in PIPELINE_VARIANTS[name].items()})
            start = time.time()
            result = P.run_panicle(scan, config, segmenter=memo).result
            truth, kept = result["truth"], result["seed_points"]["total"]
            row = {"scan": scan.name, "species": scan.metadata.get("species"), "variant": name,
                   "count": result["seed_count"], "visible": truth["visible_seeds"],
                   "error_pct": round(100 * (result["seed_count"] - truth["visible_seeds"]) / truth["visible_seeds"], 2),
                   "precision": round(truth["site_precision"], 3), "visible_recall": round(truth["site_visible_recall"], 3),
                   "pose_mm": round(truth["pose_error_mm_median"], 3),
                   "pose_mrad": round(truth["rotation_mrad_median"], 3),
                   "pose_mm_less_offset": round(truth["pose_error_mm_median_less_offset"], 3), "kept_share": round(kept["kept"] / kept["detected"], 3),
                   "seconds": round(time.time() - start, 1)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"{len(scans)} panicles")
    for name in variants:
        error = np.array([r["error_pct"] for r in rows if r["variant"] == name])
        pose = np.array([[r["pose_mm"], r["pose_mrad"]] for r in rows if r["variant"] == name])
        print(f"{name:62s} within 5 %: {(np.abs(error) <= 5).sum()} | median {np.median(error):+.1f} % | "
              f"mean absolute {np.abs(error).mean():.1f} % | pose median {np.median(pose[:, 0]):.3f} mm, "
              f"{np.median(pose[:, 1]):.3f} mrad")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    v = sub.add_parser("views")
    v.add_argument("data", type=Path)
    v.add_argument("--views", type=int, default=2)
    p = sub.add_parser("pipeline")
    p.add_argument("scans", type=Path, nargs="+")
    p.add_argument("--variant", action="append", default=None, help="a variant of PIPELINE_VARIANTS (repeat; default all)")
    args = parser.parse_args()
    if args.mode == "views":
        views(args.data, args.views)
    else:
        pipeline(args.scans, args.variant or list(PIPELINE_VARIANTS))


if __name__ == "__main__":
    main()
