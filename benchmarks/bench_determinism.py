"""Reproducibility of ``vine run`` and what it costs: the pipeline run again and again on one scan.

ICP runs its Open3D registration with one thread (``registration.icp._open3d_threads``), so the
same scan and settings give the same bytes. This script runs the pipeline ``--repeat`` times
with that limit and, alternately, without it (Open3D's default threads: the behaviour before
the limit), in one process so both see the same machine load (after one warm-up run), and prints each run's wall time,
registration time, skeleton clusters and a hash of its phenotypes.json.

    phenoskel synth vines --count 1 --out /tmp/x --seed 0
    .venv/bin/python benchmarks/bench_determinism.py /tmp/x/vine_0000 --repeat 3
    .venv/bin/python benchmarks/bench_determinism.py /tmp/x/vine_0000 --registration-only --repeat 8

``--registration-only`` computes the frames once and times only the registration stage, in
the order A B B A A B B A ... so a machine load that drifts during the run weighs on both
modes alike; it reports wall and CPU seconds (all threads) of each.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scan", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--labels", default="model", choices=("model", "given"))
    parser.add_argument("--registration-only", action="store_true", help="Time only the registration stage.")
    args = parser.parse_args()
    if args.registration_only:
        registration_only(args.scan, args.repeat, args.labels)
        return

    import open3d as o3d

    from phenoskel.registration import icp
    from phenoskel.vine.pipeline import VinePipelineConfig, run_scan

    limited = icp._open3d_threads
    modes = {"default threads": lambda count: contextlib.nullcontext(), "one ICP thread": limited}
    config = VinePipelineConfig(labels=args.labels)
    rows = {mode: [] for mode in modes}
    print(f"Open3D threads by default: {o3d.utility.get_max_threads()}")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        run_scan(args.scan, Path(tmp) / "warm_up", config)  # loads the model, fills caches; not counted
        print(f"warm-up run {time.perf_counter() - start:.1f} s", flush=True)
        for i in range(args.repeat):
            for mode, threads in modes.items():
                icp._open3d_threads = threads
                out = Path(tmp) / f"{i}_{mode.replace(' ', '_')}"
                start = time.perf_counter()
                result = run_scan(args.scan, out, config)
                wall = time.perf_counter() - start
                digest = hashlib.sha256((out / "phenotypes.json").read_bytes()).hexdigest()[:12]
                poses = json.loads((out / "registration.json").read_text())["poses_registered"]
                rows[mode].append((wall, result.timings["registration"], result.phenotypes["clusters"], digest, poses))
                print(f"run {i + 1} {mode:<16} wall {wall:6.1f} s  registration {result.timings['registration']:5.2f} s  "
                      f"clusters {result.phenotypes['clusters']:4d}  phenotypes.json {digest}", flush=True)
    icp._open3d_threads = limited
    print()
    for mode, runs in rows.items():
        walls = [r[0] for r in runs]
        registration = [r[1] for r in runs]
        spread = _pose_spread([r[4] for r in runs])
        print(f"{mode:<16} median wall {statistics.median(walls):6.1f} s, median registration "
              f"{statistics.median(registration):5.2f} s, clusters {[r[2] for r in runs]}, "
              f"{len({r[3] for r in runs})} distinct phenotypes.json, largest pose difference {1000 * spread:.3f} mm")


def registration_only(scan_path: Path, repeat: int, labels: str) -> None:
    import numpy as np
    import open3d as o3d

    from phenoskel.registration import icp
    from phenoskel.vine import pipeline

    config = pipeline.VinePipelineConfig(labels=labels)
    scan = pipeline.load_scan(scan_path)
    frames = [pipeline.stereo_frame(f, m, config) for f, m in zip(scan.frames, pipeline.segment_frames(scan, config))]
    limited = icp._open3d_threads
    modes = {"default threads": lambda count: contextlib.nullcontext(), "one ICP thread": limited}
    order = [list(modes)[(i + 1) // 2 % 2] for i in range(2 * repeat)]  # A B B A A B B A ...
    times = {mode: [] for mode in modes}
    poses = {mode: set() for mode in modes}
    print(f"Open3D threads by default: {o3d.utility.get_max_threads()}; {len(frames)} frames")
    pipeline.register_frames(scan, frames, config)  # warm-up
    for mode in order:
        icp._open3d_threads = modes[mode]
        wall, cpu = time.perf_counter(), time.process_time()
        _, result = pipeline.register_frames(scan, frames, config)
        times[mode].append((time.perf_counter() - wall, time.process_time() - cpu))
        poses[mode].add(np.asarray(result.poses).tobytes())
    icp._open3d_threads = limited
    for mode in modes:
        walls, cpus = zip(*times[mode])
        print(f"{mode:<16} registration wall median {statistics.median(walls):6.2f} s (min {min(walls):.2f}), "
              f"CPU median {statistics.median(cpus):6.2f} s, {len(poses[mode])} distinct pose sets in {len(walls)} runs")


def _pose_spread(poses) -> float:
    import numpy as np

    stacked = np.array(poses)[:, :, :3, 3]
    return float(np.abs(stacked - stacked[0]).max())


if __name__ == "__main__":
    main()
