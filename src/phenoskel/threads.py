"""Thread counts of the compiled libraries the pipelines use: torch (the networks) and numba's
parallel loops (the renderer, the cone renders of the alpha-beta metric).

Both start one thread per core in every process. When other jobs share the cores, or several
batch workers run side by side, the surplus threads spin at their barriers instead of working.
On a loaded 2-core machine, one 1440 x 1080 panicle: the seed network took 2.4 times the CPU
with 2 threads as with 1, the alpha-beta metric's cone renders 1.8 times, and neither ran
faster; the results are the same.

Examples
--------
>>> import torch; before = torch.get_num_threads()
>>> set_threads(1)
>>> torch.get_num_threads()
1
>>> torch.set_num_threads(before)
"""

from __future__ import annotations

import os


def set_threads(count: int) -> None:
    """Run torch's and numba's parallel work on ``count`` threads (numba: at most its pool's size)."""
    if int(count) < 1:
        raise ValueError(f"threads must be >= 1, got {count}")
    import numba
    import torch

    # numba first: starting its OpenMP pool resets the OpenMP thread count torch reads
    numba.set_num_threads(min(int(count), numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(int(count))


def share_cores(workers: int) -> int:
    """Give this process its share of the cores, ``cores // workers`` threads (at least 1), by
    :func:`set_threads`; returns the count. The batch's worker processes call it first.

    >>> import torch; before = torch.get_num_threads()
    >>> share_cores(os.cpu_count() or 1)
    1
    >>> torch.set_num_threads(before)
    """
    threads = max(1, (os.cpu_count() or 1) // max(1, int(workers)))
    set_threads(threads)
    return threads


def threads_in_use() -> int:
    """The threads this process's parallel work may use: torch's count, which
    :func:`set_threads` and :func:`share_cores` set (by default one per core)."""
    import torch

    return max(1, int(torch.get_num_threads()))
