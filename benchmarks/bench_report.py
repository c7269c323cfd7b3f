"""Size of the HTML report of a large batch and the time headless Chromium takes to open it.

A ``vine batch`` result (any number of scans) is replicated to ``--scans`` scan folders
(hard links: the files are read, never written) with the table rows copied under the new
names, then ``phenoskel report`` writes its report. Printed: the report's size, the seconds
(wall and CPU) to write it, and for ``--loads`` runs of headless Chromium (``chromium`` from
Debian) the page's own ``data-ready-ms`` mark (``performance.now()`` when the page has loaded
and its first views are drawn), the same for the page opened at one scan (``#scan-NAME``:
that scan's 3D view drawn too), and the whole Chromium process's wall time beside that of a
blank page (start-up and shut-down, not the page). Medians.

    .venv/bin/python benchmarks/bench_report.py BATCH --work DIR [--scans 144] [--loads 3]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

# --virtual-time-budget makes --dump-dom wait for the scripts' pending work (the 3D view of a
# scan opened by #scan-NAME is drawn after the load event); without it the DOM is dumped at
# the load event, before that view is drawn (the plain page reads the same either way).
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--virtual-time-budget=60000"]


def replicate(batch: Path, out: Path, scans: int) -> Path:
    """``out``: a copy of the batch ``batch`` with ``scans`` scan folders (hard links) and table rows."""
    import pandas as pd

    table = pd.read_csv(batch / "phenotypes.csv")
    ok = table[table["status"] == "ok"].reset_index(drop=True)
    timings = pd.read_csv(batch / "timings.csv") if (batch / "timings.csv").is_file() else None
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    shutil.copy2(batch / ".phenoskel.json", out / ".phenoskel.json")
    rows, times = [], []
    for i in range(scans):
        source = ok.iloc[i % len(ok)]
        name = f"vine_{i:04d}"
        shutil.copytree(batch / source["scan"], out / name, copy_function=os.link)
        rows.append({**source.to_dict(), "scan": name})
        if timings is not None:
            times.append({**timings[timings["scan"] == source["scan"]].iloc[0].to_dict(), "scan": name})
    pd.DataFrame(rows).to_csv(out / "phenotypes.csv", index=False)
    if times:
        pd.DataFrame(times).to_csv(out / "timings.csv", index=False)
    return out


def chromium(url: str) -> tuple[float | None, float]:
    """(the page's data-ready-ms, the Chromium process's wall seconds)."""
    with tempfile.TemporaryDirectory() as profile:
        start = time.perf_counter()
        done = subprocess.run(["chromium", *FLAGS, f"--user-data-dir={profile}", "--dump-dom", url],
                              capture_output=True, text=True, timeout=300)
        seconds = time.perf_counter() - start
    found = re.search(r'<html[^>]* data-ready-ms="([\d.]+)"', done.stdout)
    return (float(found.group(1)) if found else None), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("batch", type=Path, help="A 'vine batch' result folder.")
    parser.add_argument("--work", type=Path, required=True, help="Folder for the replicated batch and the report.")
    parser.add_argument("--scans", type=int, default=144)
    parser.add_argument("--loads", type=int, default=3)
    args = parser.parse_args()

    from phenoskel.report import write_report

    batch = replicate(args.batch, args.work / "batch", args.scans)
    out = args.work / "report.html"
    wall, cpu = time.perf_counter(), time.process_time()
    write_report(batch, out)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"{args.scans} scans: report {out.stat().st_size / 1e6:.1f} MB, written in {wall:.1f} s wall, {cpu:.1f} s CPU")
    blank = args.work / "blank.html"
    blank.write_text('<!DOCTYPE html><html><body><script>addEventListener("load", function () { '
                     'document.documentElement.setAttribute("data-ready-ms", performance.now().toFixed(1)); });'
                     "</script></body></html>")
    for label, url in (("blank page", blank.as_uri()), ("report", out.as_uri()),
                       ("report#scan-vine_0000", out.as_uri() + "#scan-vine_0000")):
        runs = [chromium(url) for _ in range(args.loads)]
        ready = [r for r, _ in runs if r is not None]
        shown = f"{statistics.median(ready) / 1000:.2f} s" if ready else "never marked ready"
        print(f"  {label:<24} ready {shown:>8} (page's own mark), Chromium process {statistics.median(s for _, s in runs):.2f} s wall; "
              f"{len(ready)} of {len(runs)} runs marked")


if __name__ == "__main__":
    main()
