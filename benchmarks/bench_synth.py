"""Speed of the synthetic vine generator and the slider-rig rendering (goal: <= 30 s per scan).

Part 1 times, for a few seeds at the default resolution (612 x 512): growing the vine,
rendering its 14 stereo pairs (``scan_vine``), and writing the scan folder. Part 2 (``--dataset
N``) runs ``phenoskel synth vines --count N`` once into a temporary folder and reports its
time and size on disk, extrapolated to the thesis's 144 vines.

    .venv/bin/python benchmarks/bench_synth.py [--seeds 3] [--lighting night] [--dataset 10]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from phenoskel.datasets import write_scan
from phenoskel.synth.rig import SliderRigConfig, scan_vine
from phenoskel.synth.vines import generate_vine


def bench_scans(seeds: int, lighting: str, config: SliderRigConfig) -> None:
    print(f"# one vine scan = 14 stereo pairs at {config.width}x{config.height}, lighting {lighting}, {os.cpu_count()} CPUs")
    print(f"{'seed':>4} {'canes':>5} {'triangles':>9} {'grow s':>7} {'render s':>8} {'write s':>7} {'total s':>7} {'CPU s':>6}")
    totals, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            c0, t0 = time.process_time(), time.perf_counter()
            vine = generate_vine(seed=seed)
            t1 = time.perf_counter()
            scan = scan_vine(vine, config, seed=seed, lighting=lighting)
            t2 = time.perf_counter()
            write_scan(scan, Path(tmp) / f"vine_{seed}")
            t3 = time.perf_counter()
            totals.append(t3 - t0)
            cpu.append(time.process_time() - c0)
            print(
                f"{seed:>4} {len(vine.ground_truth.canes):>5} {vine.scene.triangle_count:>9} "
                f"{t1 - t0:>7.2f} {t2 - t1:>8.2f} {t3 - t2:>7.2f} {t3 - t0:>7.2f} {cpu[-1]:>6.1f}"
            )
    print(f"mean: {sum(totals) / len(totals):.1f} s wall, {sum(cpu) / len(cpu):.1f} s CPU per vine scan (goal <= 30 s); "
          f"load average now {os.getloadavg()[0]:.1f} (other processes share the CPUs)")


def bench_dataset(count: int, lighting: str) -> None:
    out = Path(tempfile.mkdtemp(prefix="phenoskel_synth_"))
    phenoskel = str(Path(sys.executable).with_name("phenoskel"))
    command = [phenoskel, "synth", "vines", "--count", str(count), "--out", str(out), "--seed", "0", "--lighting", lighting]
    print(f"# phenoskel {' '.join(command[1:])}")
    t0 = time.perf_counter()
    subprocess.run(command, check=True)
    seconds = time.perf_counter() - t0
    children = os.times()
    cpu = children.children_user + children.children_system
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"{count} vines: {seconds:.0f} s, {size / 1e6:.0f} MB on disk "
          f"({seconds / count:.1f} s wall, {cpu / count:.1f} s CPU and {size / count / 1e6:.1f} MB per vine)")
    if count != 144:
        print(f"extrapolated to 144 vines: {seconds / count * 144 / 60:.0f} min, {size / count * 144 / 1e9:.2f} GB")
    shutil.rmtree(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3, help="vine scans to time in part 1")
    parser.add_argument("--lighting", default="night", choices=("night", "day", "mixed"))
    parser.add_argument("--dataset", type=int, default=0, help="also time generating a dataset of N vines")
    args = parser.parse_args()
    if args.seeds:
        bench_scans(args.seeds, "night" if args.lighting == "mixed" else args.lighting, SliderRigConfig())
    if args.dataset:
        bench_dataset(args.dataset, args.lighting)


if __name__ == "__main__":
    main()
