"""Seedlings in metres and millimetres, skeletonized with defaults only (the scale estimate).

Prints one row per plant and units: recall / precision within 2 mm of the true graph (stems,
petioles and leaf midribs, sampled every 0.5 mm), total length over the true length,
components, the scale factor applied to the vine defaults, wall and CPU seconds (detecting
units, estimating the scale and skeletonizing). Seeds split into those the constants of
``phenoskel.skeleton.scale`` were tuned on (0-11) and a hold-out never looked at while tuning
(12-23).

    python benchmarks/bench_seedlings.py [--tuned 0 ... 11] [--held 12 ... 23]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from phenoskel.skeleton.metrics import score_skeleton
from phenoskel.skeleton.plant import skeletonize_plant
from phenoskel.skeleton.scale import UNIT_TO_METRES
from phenoskel.synth.seedlings import generate_seedling

TOLERANCE = 0.002  # metres


def run(points: np.ndarray):
    """What ``phenoskel skeletonize --units auto`` does: units, scale, skeleton (metres)."""
    result = skeletonize_plant(points)
    return result.skeleton.scaled(UNIT_TO_METRES[result.units]), result.units, result.scale


def score_plant(kind: str, seed: int, units: str) -> dict:
    plant = generate_seedling(seed, kind=kind)
    points = plant.points / UNIT_TO_METRES[units]
    start, cpu = time.perf_counter(), time.process_time()
    skeleton, detected, scale = run(points)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    s = score_skeleton(skeleton, plant.centrelines, plant.radii, spacing=0.0005, tolerances=(TOLERANCE,),
                       junction_tolerance=0.005, attach_tolerance=0.001)
    return {"plant": f"{kind} {seed}", "units": units, "detected": detected, "height_cm": plant.height * 100,
            "points": len(points), "recall": s.recall[TOLERANCE], "precision": s.precision[TOLERANCE],
            "length_ratio": s.length_ratio, "components": s.components, "factor": scale.factor, "thickness_mm": scale.thickness * 1000,
            "wall_s": seconds, "cpu_s": cpu}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tuned", type=int, nargs="*", default=list(range(12)))
    parser.add_argument("--held", type=int, nargs="*", default=list(range(12, 24)))
    parser.add_argument("--kinds", nargs="*", default=["tomato", "maize"])
    args = parser.parse_args()
    columns = ["plant", "units", "detected", "height_cm", "points", "recall", "precision", "length_ratio",
               "components", "thickness_mm", "factor", "wall_s", "cpu_s"]
    summary = []
    for label, seeds in (("tuned", args.tuned), ("hold-out", args.held)):
        rows = [score_plant(kind, seed, units) for kind in args.kinds for seed in seeds for units in ("m", "mm")]
        print(f"\n{label} seeds {seeds}\n")
        print("| " + " | ".join(columns) + " |")
        print("|" + "---|" * len(columns))
        for row in rows:
            print("| " + " | ".join(f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c]) for c in columns) + " |", flush=True)
        for kind in args.kinds:
            mine = [r for r in rows if r["plant"].startswith(kind)]
            if not mine:
                continue
            ok = [r["recall"] >= 0.95 and r["precision"] >= 0.95 and 0.8 <= r["length_ratio"] <= 1.3 for r in mine]
            summary.append((label, kind, len(mine), np.mean([r["recall"] for r in mine]),
                            np.min([r["recall"] for r in mine]), np.mean([r["precision"] for r in mine]),
                            np.min([r["precision"] for r in mine]), np.mean([r["length_ratio"] for r in mine]),
                            np.max([r["wall_s"] for r in mine]), np.median([r["cpu_s"] for r in mine]),
                            np.max([r["cpu_s"] for r in mine]),
                            sum(ok), sum(r["cpu_s"] <= 2 for r in mine)))
    print("\n| seeds | kind | runs (m + mm) | recall mean | recall min | precision mean | precision min | length ratio mean | max wall s | median CPU s | max CPU s | R, P >= 0.95 and length 0.8-1.3x | CPU <= 2 s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for row in summary:
        print("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row) + " |")


if __name__ == "__main__":
    main()
