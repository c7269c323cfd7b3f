"""Helpers shared by the CLI modules: one-line user errors, bug reports, warnings."""

from __future__ import annotations

import contextlib
import sys
from enum import Enum

import typer

from phenoskel.batch import EXECUTORS

USER_ERROR = 2  # the input is wrong: one line says which file and what
INTERNAL_ERROR = 1  # a bug in phenoskel: a short message and where the traceback went
INTERRUPTED = 130

# The choices of ``--executor`` on the batch commands (phenoskel.batch.EXECUTORS).
Executor = Enum("Executor", {name: name for name in EXECUTORS}, type=str)
EXECUTOR_HELP = ("Who runs the scans: 'processes' (--workers local processes) or 'dask' (dask.distributed: a "
                 "LocalCluster of --workers processes, or the cluster of --scheduler; needs phenoskel's 'dask' extra).")
SCHEDULER_HELP = ("Address of a running dask scheduler (tcp://host:8786), with --executor dask; its workers must see "
                  "DATASET and --out at the same paths. Default: a LocalCluster.")
WORKERS_HELP = "Local worker processes (with --scheduler the cluster's workers run the scans)."

# ``phenoskel --debug``: set by the root command for the one command it runs.
_options = {"debug": False}


def set_debug(debug: bool) -> None:
    """Show tracebacks (True) or one-line messages (False) in :func:`user_errors`."""
    _options["debug"] = bool(debug)


@contextlib.contextmanager
def user_errors():
    """Turn exceptions into messages and exit codes; ``phenoskel --debug`` shows tracebacks.

    - ``ValueError`` and ``OSError`` (``FileNotFoundError`` included) are user errors: every
      reader of phenoskel raises them with a message naming the file and what is wrong, so
      ``phenoskel: error: <message>`` and exit code 2 say all there is to say.
    - Any other exception is a bug: ``phenoskel: internal error: <type>: <message>``, the
      traceback written to a log file in the system's temporary folder (never beside the
      user's data), and exit code 1.
    - Ctrl-C exits with 130 and one line.
    """
    try:
        yield
    except (typer.Exit, typer.Abort, typer.TyperException, SystemExit):
        raise
    except Exception as exc:
        if _options["debug"]:
            raise
        if isinstance(exc, (ValueError, OSError)):
            typer.echo(f"phenoskel: error: {_one_line(exc)}", err=True)
            sys.exit(USER_ERROR)
        log = _write_traceback(exc)
        typer.echo(f"phenoskel: internal error: {type(exc).__name__}: {_one_line(exc)}", err=True)
        where = f"the traceback is in {log}" if log is not None else "the traceback could not be saved"
        typer.echo(f"phenoskel: this is a bug in phenoskel, not in your input; {where} "
                   "(phenoskel --debug ... prints it here)", err=True)
        sys.exit(INTERNAL_ERROR)
    except KeyboardInterrupt:
        if _options["debug"]:
            raise
        typer.echo("phenoskel: interrupted", err=True)
        sys.exit(INTERRUPTED)


def warn(message: str) -> None:
    """Print ``phenoskel: warning: <message>`` on stderr, on one line: the answer is likely wrong."""
    typer.echo(f"phenoskel: warning: {_one_line(message)}", err=True)


def _one_line(exc: BaseException | str) -> str:
    text = " ".join(str(exc).split())
    return text if text or isinstance(exc, str) else type(exc).__name__


def _write_traceback(exc: BaseException):
    """Write the traceback to ``<tmp>/phenoskel-<time>-<pid>.log``; its path, or None."""
    import os
    import tempfile
    import time
    import traceback
    from pathlib import Path

    from phenoskel import __version__
    from phenoskel.atomic import write_text

    stamp = time.strftime("%Y%m%dT%H%M%S")
    path = Path(tempfile.gettempdir()) / f"phenoskel-{stamp}-{os.getpid()}.log"
    text = (f"phenoskel {__version__}, Python {sys.version.split()[0]}\n"
            f"command: {' '.join(sys.argv)}\n\n" + "".join(traceback.format_exception(exc)))
    try:
        return write_text(path, text)
    except OSError:
        return None


def report_batch(result, table) -> None:
    """Print a batch's outcome (computed, skipped, failed with reasons, the table); exit 1
    when a scan failed, so scripts notice."""
    typer.echo(f"{len(result.computed)} computed, {len(result.skipped)} already finished, {len(result.failed)} failed")
    for name, reason in result.failed.items():
        typer.echo(f"failed {name}: {reason}")
    typer.echo(f"table: {table} (and .parquet)")
    if result.failed:
        raise typer.Exit(1)
