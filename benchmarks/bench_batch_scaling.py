"""Scaling of ``phenoskel vine batch``: throughput at 1 and 2 workers, both executors.

Generates COUNT vines once (``phenoskel synth vines``, small images by default), then runs
``phenoskel vine batch`` on them as a fresh command for every executor and worker count, each
into its own results folder, and prints per run

- wall seconds and scans per minute (the whole command: start-up, cluster start, table);
- efficiency at 2 workers, ``t1 / (2 * t2)`` of the same executor (1.0 is linear), and its
  CPU counterpart ``c1 / c2`` (CPU seconds of the whole run at 1 and at 2 workers: what
  running in parallel costs on top of the work itself);
- CPU seconds per scan (the command and every worker process, from ``wait4``), and the
  throughput those CPU seconds allow when every worker has a core of its own (``60 *
  workers / cpu_per_scan``): on a loaded machine the wall figures are upper bounds, the CPU
  figures are not;
- the CPU a long batch pays per scan: every executor also runs at 1 worker on a dataset of
  one vine, and ``(C_count - C_1) / (count - 1)`` leaves the start-up (interpreter, imports,
  cluster) out; what remains of ``C_1`` is the start-up;
- peak memory per worker: the largest resident set of any process of the command (with 2
  workers a worker process; with ``processes`` at 1 worker the command itself runs the scans);
- the load average before and after, so a reader sees how busy the machine was.

The tables of all runs must be the same bytes; the script says whether they are.

Usage::

    .venv/bin/python benchmarks/bench_batch_scaling.py --data data/generated/scaling --count 4
    .venv/bin/python benchmarks/bench_batch_scaling.py --data D --count 8 --resolution 612x512 --labels model
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="Working folder: the generated vines and the results.")
    parser.add_argument("--count", type=int, default=4, help="Generated vines.")
    parser.add_argument("--resolution", default="306x256", help="Image size of the generated vines (synth default 612x512).")
    parser.add_argument("--labels", choices=("model", "given"), default="given",
                        help="Class masks of the pipeline: the shipped UNet or the scans' own labels.")
    parser.add_argument("--workers", default="1,2", help="Comma-separated worker counts.")
    parser.add_argument("--executors", default="processes,dask", help="Comma-separated executors.")
    parser.add_argument("--json", type=Path, help="Also write the figures here.")
    args = parser.parse_args()

    if args.count < 2:
        raise SystemExit("--count must be at least 2 (the per-scan CPU compares it with one vine)")
    datasets = {}
    for count in (1, args.count):  # the same seed: vine_0000 is the same vine in both
        datasets[count] = args.data / f"vines{count}_{args.resolution}"
        _phenoskel("synth", "vines", "--count", str(count), "--resolution", args.resolution, "--out", str(datasets[count]))
    results = args.data / "results" / datasets[args.count].name
    runs = []
    for executor in args.executors.split(","):
        for workers in (int(w) for w in args.workers.split(",")):
            runs.append(_batch(datasets[args.count], results / f"{executor}_{workers}", executor=executor,
                               workers=workers, labels=args.labels))
        runs.append(_batch(datasets[1], results / f"{executor}_1_one_vine", executor=executor, workers=1,
                           labels=args.labels, one_vine=True))
    _report(runs, args.count)
    if args.json:
        args.json.write_text(json.dumps([{k: v for k, v in r.items() if k != "table"} for r in runs], indent=2) + "\n")


def _batch(dataset: Path, out: Path, *, executor: str, workers: int, labels: str, one_vine: bool = False) -> dict:
    shutil.rmtree(out, ignore_errors=True)  # a fresh batch, nothing to resume
    load_before = os.getloadavg()[0]
    wall, cpu, peak_kb = _phenoskel("vine", "batch", str(dataset), "--out", str(out), "--labels", labels,
                                    "--no-overlays", "--workers", str(workers), "--executor", executor)
    run = {"executor": executor, "workers": workers, "one_vine": one_vine, "wall_s": wall, "cpu_s": cpu,
           "peak_mb": peak_kb / 1024, "load_before": load_before, "load_after": os.getloadavg()[0],
           "pipeline_wall_s": _stage_seconds(out), "table": None if one_vine else (out / "phenotypes.csv").read_bytes()}
    print(f"{dataset.name} {executor} x{workers}: {wall:.1f} s wall, {cpu:.1f} CPU s, peak {run['peak_mb']:.0f} MB, "
          f"load {load_before:.1f}->{run['load_after']:.1f}", flush=True)  # a long run can be stopped and still read
    return run


def _phenoskel(*args: str) -> tuple[float, float, int]:
    """Run one phenoskel command; its wall seconds, CPU seconds (with every process it waited
    for) and the largest resident set of those processes (KB)."""
    start = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "phenoskel", *args], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"phenoskel {' '.join(args)} failed (exit {process.returncode})")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss


def _stage_seconds(out: Path) -> float:
    """Sum over scans of the pipeline's own wall seconds (timings.csv, column total)."""
    import pandas as pd

    timings = pd.read_csv(out / "timings.csv")
    return float(timings["total"].sum()) if "total" in timings else float("nan")


def _report(all_runs: list[dict], count: int) -> None:
    runs = [r for r in all_runs if not r["one_vine"]]
    first = {r["executor"]: r for r in runs if r["workers"] == 1}
    print(f"\n{count} vines per run; wall figures are upper bounds on a loaded machine (load average shown)")
    print(f"{'executor':<10} {'workers':>7} {'wall s':>8} {'scans/min':>9} {'efficiency':>10} {'CPU eff.':>8} {'CPU s/scan':>10} "
          f"{'CPU-bound scans/min':>19} {'peak MB/worker':>14} {'load':>11}")
    for r in runs:
        one = first.get(r["executor"])
        efficiency = "" if one is None or r["workers"] == 1 else f"{one['wall_s'] / (r['workers'] * r['wall_s']):.2f}"
        cpu_efficiency = "" if one is None or r["workers"] == 1 else f"{one['cpu_s'] / r['cpu_s']:.2f}"
        cpu_per_scan = r["cpu_s"] / count
        print(f"{r['executor']:<10} {r['workers']:>7} {r['wall_s']:>8.1f} {60 * count / r['wall_s']:>9.2f} {efficiency:>10} "
              f"{cpu_efficiency:>8} {cpu_per_scan:>10.1f} {60 * r['workers'] / cpu_per_scan:>19.2f} {r['peak_mb']:>14.0f} "
              f"{r['load_before']:>5.1f}->{r['load_after']:<5.1f}")
    same = len({r["table"] for r in runs}) == 1
    print(f"tables of all runs are {'the same bytes' if same else 'NOT the same'}")
    for one in (r for r in all_runs if r["one_vine"]):
        many = first.get(one["executor"])
        if many is None:
            continue
        per_scan = (many["cpu_s"] - one["cpu_s"]) / (count - 1)
        print(f"{one['executor']}: {per_scan:.1f} CPU s per scan in a long batch, {one['cpu_s'] - per_scan:.1f} CPU s "
              f"start-up (1 worker; one vine: {one['cpu_s']:.1f} CPU s, peak {one['peak_mb']:.0f} MB; the other vines "
              "cost more or less than vine_0000, so with few vines this split is rough)")


if __name__ == "__main__":
    main()
