"""Progress of long work: one look of progress bar for every long loop of phenoskel (scans,
images, training steps), and the seconds per stage of a pipeline.

A bar goes to stderr, so a command's own output on stdout stays clean to pipe. It is drawn
with rich (already there: typer, the command line's library, depends on it); off a terminal
it prints its final state once. ``phenoskel --quiet`` hides every bar of the process
(:func:`show_progress`), and a caller's ``enabled=False`` hides one.

Examples
--------
>>> with progress_bar(3, what="scans", enabled=False) as bar:
...     for name in ("a", "b", "c"):
...         bar.advance(note=name)
>>> list(track(["x.png", "y.png"], what="images", enabled=False))
['x.png', 'y.png']
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")
log = logging.getLogger(__name__)

# ``phenoskel --quiet`` turns every bar off for the one command it runs.
_shown = {"enabled": True}
# The bars drawing now, innermost last: lines printed meanwhile go above them (print_line).
_live: list = []


def show_progress(enabled: bool) -> None:
    """Show (True, the default) or hide (False) every progress bar of this process."""
    _shown["enabled"] = bool(enabled)


def progress_shown() -> bool:
    """Whether progress bars are shown (False after ``show_progress(False)``)."""
    return _shown["enabled"]


def print_line(text: str) -> bool:
    """Print ``text`` on stderr above the bar being drawn, so the bar stays whole; False (and
    nothing printed) when no bar is drawn. The command line's log lines go through here."""
    if not _live:
        return False
    _live[-1].console.print(text, markup=False, highlight=False, soft_wrap=True)
    return True


class ProgressBar:
    """A running bar: :meth:`advance` it, put a short :meth:`note` after it, :meth:`print` above it."""

    def __init__(self, progress=None, task=None) -> None:
        self._progress, self._task = progress, task

    def advance(self, steps: int = 1, *, note: str | None = None) -> None:
        """Count ``steps`` more done; ``note`` replaces the text after the bar."""
        if self._progress is not None:
            fields = {} if note is None else {"description": note}
            self._progress.update(self._task, advance=steps, **fields)

    def note(self, text: str) -> None:
        """Replace the text after the bar (e.g. the epoch and the loss)."""
        if self._progress is not None:
            self._progress.update(self._task, description=text)

    def print(self, message: str) -> None:
        """Print ``message`` on a line above the bar (nothing when the bar is hidden)."""
        if self._progress is not None:
            self._progress.console.print(message, markup=False, highlight=False, soft_wrap=True)


@contextlib.contextmanager
def progress_bar(total: int | None, *, what: str, done: int = 0, enabled: bool = True) -> Iterator[ProgressBar]:
    """A bar over ``total`` steps labelled ``what``, ``done`` of them finished already.

    Parameters
    ----------
    total : int or None
        Steps in all; None when unknown (no time estimate).
    what : str
        What is counted, shown before the bar ("scans", "training").
    done : int
        Steps finished before the bar starts (a resumed run).
    enabled : bool
        False hides this bar; :func:`show_progress` hides all of them.
    """
    if not (enabled and _shown["enabled"]):
        yield ProgressBar()
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = (TextColumn(what, markup=False), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
               TextColumn("{task.description}", markup=False))
    with Progress(*columns, console=Console(stderr=True)) as progress:
        _live.append(progress)
        try:
            yield ProgressBar(progress, progress.add_task("", total=total, completed=done))
        finally:
            _live.remove(progress)


def track(items: Iterable[T], *, what: str, total: int | None = None, enabled: bool = True) -> Iterator[T]:
    """Yield ``items`` with a bar that advances after each; ``total`` defaults to ``len(items)``."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with progress_bar(total, what=what, enabled=enabled) as bar:
        for item in items:
            yield item
            bar.advance()


class StageTimer:
    """Seconds spent in each stage of a pipeline, summed over repeats; every stage's time is
    also logged at DEBUG (``phenoskel --verbose`` shows it). ``seconds`` holds wall seconds,
    ``cpu_seconds`` the process's CPU seconds (all its threads) in the same stages.

    >>> timer = StageTimer("example")
    >>> with timer("load"):
    ...     pass
    >>> list(timer.seconds), list(timer.cpu_seconds)
    (['load'], ['load'])
    """

    def __init__(self, label: str) -> None:
        self.label = label
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        start, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            took = time.perf_counter() - start
            self.seconds[stage] = self.seconds.get(stage, 0.0) + took
            self.cpu_seconds[stage] = self.cpu_seconds.get(stage, 0.0) + time.process_time() - cpu
            log.debug("%s: %s took %.3f s", self.label, stage, took)
