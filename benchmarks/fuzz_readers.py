"""Fuzz campaign over every reader of phenoskel: cases tried and contract failures found.

    python benchmarks/fuzz_readers.py --examples 2000 [--reader scan_json ...] [--show 3]

For each reader (PLY, PCD incl. binary_compressed, XYZ, NPZ, LAS, PNG labels and images,
calibration JSON/YAML, scan.json, poses.json, dataset.csv, phenotype tables, segmentation and
pruning model JSON, ground_truth.npz) hypothesis draws garbage bytes, mutated valid files and
structured-but-wrong files (tests/_fuzz_cases.py). A failure is any exception other than a
one-line ``ValueError``/``OSError`` naming the file. Prints one table row per reader and the
most frequent failure messages; the exit status is 1 when any failure was found.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from _fuzz_cases import READERS, cases, run_case  # noqa: E402


@contextlib.contextmanager
def _quiet_stderr():
    """libpng and OpenCV print every decoding error on the C stderr; keep the table readable."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def campaign(name: str, examples: int, random_seed: int) -> tuple[int, collections.Counter, float]:
    reader = READERS[name]
    strategy = cases(reader)
    failures: collections.Counter = collections.Counter()
    tried = [0]

    @seed(random_seed)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def run(data):
        tried[0] += 1
        failure = run_case(reader, data.draw(strategy))
        if failure is not None:
            failures[failure[:160]] += 1

    start = time.perf_counter()
    run()
    return tried[0], failures, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--examples", type=int, default=2000, help="cases per reader")
    parser.add_argument("--reader", nargs="*", default=None, help=f"readers to fuzz (default all: {', '.join(READERS)})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--show", type=int, default=3, help="failure messages shown per reader")
    args = parser.parse_args()
    names = args.reader or list(READERS)
    rows, total_failures = [], 0
    print(f"{'reader':<26}{'cases':>8}{'failures':>10}{'seconds':>9}")
    for name in names:
        if not READERS[name].available():
            print(f"{name:<26}{'skipped (optional dependency missing)':>27}")
            continue
        with _quiet_stderr():
            tried, failures, seconds = campaign(name, args.examples, args.seed)
        total = sum(failures.values())
        total_failures += total
        rows.append((name, tried, total))
        print(f"{name:<26}{tried:>8}{total:>10}{seconds:>9.1f}", flush=True)
        for message, count in failures.most_common(args.show):
            print(f"    {count:>5} x {message}")
    print(f"{'total':<26}{sum(r[1] for r in rows):>8}{total_failures:>10}")
    sys.exit(1 if total_failures else 0)


if __name__ == "__main__":
    main()
