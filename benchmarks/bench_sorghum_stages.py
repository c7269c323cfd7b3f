"""CPU and wall time of each stage of the sorghum reconstruction, this tree against an older one.

Both trees run the same panicle scan (``load_panicle_scan`` + ``run_panicle``, figures off),
each in a fresh child process, alternating old and new ``--repeats`` times on the same machine;
each child reports every stage's wall seconds (the pipeline's own ``timings``) and CPU seconds
(``time.process_time`` over the same stage: all threads of the process). The table shows the
fastest repeat of each tree and the ratio old / new, then the figures that must not change
(seed count, site precision / recall, pose error, alpha-beta metric).

The old tree is ``git archive REV src`` unpacked once into ``--baseline-dir`` (kept, so numba's
on-disk cache, ``NUMBA_CACHE_DIR``, spares its kernels a compile on later runs; the first run of
a tree may include it).

    PYTHONPATH=src .venv/bin/python benchmarks/bench_sorghum_stages.py SCAN --baseline REV
        [--repeats 1] [--seeds auto|model|baseline|truth] [--threads N] [--json OUT.json]

``--threads 1`` gives both trees one torch and one numba thread: on shared cores the default
(one per core) spins and makes CPU seconds noisy (:mod:`phenoskel.threads`).

The machine this was written on is shared by other jobs: compare CPU seconds, and wall only
between runs of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KEYS = ("seed_count", "ab_mse", "ab_ssim", "truth.site_precision", "truth.site_recall", "truth.pose_error_mm_median",
        "truth.rotation_mrad_median", "truth.visible_seeds")

CHILD = r"""
import contextlib, json, sys, time
sys.path.insert(0, sys.argv[1])
import phenoskel.progress as progress
cpu = {}
_call = progress.StageTimer.__call__
@contextlib.contextmanager
def timed(self, stage):
    start = time.process_time()
    with _call(self, stage):
        yield
    cpu[stage] = cpu.get(stage, 0.0) + time.process_time() - start
progress.StageTimer.__call__ = timed
threads = int(sys.argv[4])
if threads > 0:  # as phenoskel.threads.set_threads (the old tree may not have it)
    import numba, torch
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(threads)
from phenoskel.sorghum.pipeline import SorghumConfig, load_panicle_scan, run_panicle
config = SorghumConfig(seeds=sys.argv[3], figures=False)
wall0, cpu0 = time.perf_counter(), time.process_time()
scan = load_panicle_scan(sys.argv[2], config.views)
load = (time.perf_counter() - wall0, time.process_time() - cpu0)
result = run_panicle(scan, config)
wall = {"load": load[0], **{k: v for k, v in result.timings.items() if k != "total"}}
cpu = {"load": load[1], **cpu}
wall["total"], cpu["total"] = time.perf_counter() - wall0, time.process_time() - cpu0
print("RESULT " + json.dumps({"wall": wall, "cpu": cpu, "result": result.result}, default=float))
"""


def baseline_tree(rev: str, folder: Path) -> Path:
    """``src`` of git revision ``rev`` unpacked into ``folder`` (once)."""
    src = folder / "src"
    if not (src / "phenoskel").is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True).stdout
        with tempfile.TemporaryFile() as handle:
            handle.write(archive)
            handle.seek(0)
            with tarfile.open(fileobj=handle) as tar:
                tar.extractall(folder, filter="data")
    return src


def run_child(src: Path, scan: str, seeds: str, threads: int) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(Path(tempfile.gettempdir()) / "bench_numba"))}
    done = subprocess.run([sys.executable, "-c", CHILD, str(src), scan, seeds, str(threads)], capture_output=True,
                          text=True, env=env)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode != 0 or not lines:
        raise SystemExit(f"child on {src} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def value(result: dict, key: str):
    for part in key.split("."):
        result = result.get(part, {}) if isinstance(result, dict) else {}
    return None if result == {} else result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scan", help="a panicle scan folder")
    parser.add_argument("--baseline", required=True, help="git revision of the old tree")
    parser.add_argument("--baseline-dir", type=Path, default=None, help="where its src is unpacked (default: a temp folder named after it)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seeds", default="auto", choices=("auto", "model", "baseline", "truth"))
    parser.add_argument("--threads", type=int, default=0, help="torch and numba threads in both trees (0: their default, one per core)")
    parser.add_argument("--json", type=Path, default=None, help="also write every repeat's figures here")
    args = parser.parse_args()
    folder = args.baseline_dir or Path(tempfile.gettempdir()) / f"phenoskel-bench-{args.baseline}"
    trees = {"old": baseline_tree(args.baseline, folder), "new": REPO / "src"}
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    for repeat in range(args.repeats):
        for name in ("old", "new"):
            runs[name].append(run_child(trees[name], args.scan, args.seeds, args.threads))
            print(f"# repeat {repeat + 1}/{args.repeats}, {name}: {runs[name][-1]['cpu']['total']:.1f} CPU s, "
                  f"{runs[name][-1]['wall']['total']:.1f} s wall, load average {os.getloadavg()[0]:.1f}", flush=True)
    print(f"\n{args.scan} (seeds {args.seeds}, torch threads {args.threads or 'default'}, {os.cpu_count()} CPUs, "
          f"shared machine), fastest of {args.repeats}; old = {args.baseline}")
    print(f"{'stage':>14} {'old CPU s':>10} {'new CPU s':>10} {'ratio':>6} {'old wall':>9} {'new wall':>9} {'ratio':>6}")
    stages = list(runs["new"][0]["cpu"])
    for stage in stages:
        best = {name: (min(r["cpu"].get(stage, 0.0) for r in runs[name]), min(r["wall"].get(stage, 0.0) for r in runs[name]))
                for name in runs}
        ratio = [best["old"][i] / best["new"][i] if best["new"][i] > 0 else float("nan") for i in (0, 1)]
        print(f"{stage:>14} {best['old'][0]:>10.2f} {best['new'][0]:>10.2f} {ratio[0]:>6.2f} "
              f"{best['old'][1]:>9.2f} {best['new'][1]:>9.2f} {ratio[1]:>6.2f}")
    print(f"\n{'result':>28} {'old':>12} {'new':>12}")
    for key in KEYS:
        old, new = value(runs["old"][0]["result"], key), value(runs["new"][0]["result"], key)
        print(f"{key:>28} {old!s:>12.12} {new!s:>12.12}{'' if old == new else '   differs'}")
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
