"""Helpers shared by the CLI modules: one-line user errors, bug reports, warnings, logging."""

from __future__ import annotations

import contextlib
import logging
import sys
from typing import Literal

import typer
from typer.core import TyperGroup

from phenoskel.batch import EXECUTORS

# ``--device`` of every command that runs a network: 'auto' is CUDA when present, else the CPU
# (CUDA_VISIBLE_DEVICES picks the card).
Device = Literal["auto", "cpu", "cuda"]

USER_ERROR = 2  # the input is wrong: one line says which file and what
INTERNAL_ERROR = 1  # a bug in phenoskel: a short message and where the traceback went
INTERRUPTED = 130

# ``--executor`` of the batch commands: the executors phenoskel.batch knows.
Executor = Literal[EXECUTORS]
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


class OneLineUsageErrors(TyperGroup):
    """The root command: usage errors (a value that is not one of an option's choices, a
    missing or unknown option) become one ``phenoskel: error:`` line and exit code 2, like
    every other error in the input, instead of click's usage block."""

    def make_context(self, *args, **kwargs):
        with _usage_errors_on_one_line():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx):
        with _usage_errors_on_one_line():
            return super().invoke(ctx)


# typer re-exports click's BadParameter (of the click it runs on, vendored or not); its base
# class is that click's UsageError, the class of every error in a command line.
_UsageError = typer.BadParameter.__mro__[1]


@contextlib.contextmanager
def _usage_errors_on_one_line():
    try:
        yield
    except _UsageError as error:
        if type(error).__name__ == "NoArgsIsHelpError":  # a group without a command: its help was shown
            raise
        # typer checks values with pydantic, whose message of a failed check starts so
        error.message = error.message.removeprefix("Value error, ")
        message = error.format_message()
        ctx = getattr(error, "ctx", None)
        where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"phenoskel: error: {_one_line(message[:1].lower() + message[1:]).rstrip('.')}{where}", err=True)
        sys.exit(USER_ERROR)


def set_verbosity(*, verbose: bool = False, quiet: bool = False) -> None:
    """What phenoskel's loggers show on stderr for the one command: INFO and up by default,
    DEBUG too with ``verbose``, only warnings and errors with ``quiet`` (which also hides the
    progress bars)."""
    from phenoskel.progress import show_progress

    if verbose and quiet:
        raise _UsageError("--verbose and --quiet exclude each other")
    logger = logging.getLogger("phenoskel")
    if not any(isinstance(handler, _EchoHandler) for handler in logger.handlers):
        logger.addHandler(_EchoHandler())
    logger.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    show_progress(not quiet)


def reset_verbosity() -> None:
    """Undo :func:`set_verbosity` once the command is done: phenoskel's loggers as Python
    leaves them (no handler of ours, no level), progress bars shown."""
    from phenoskel.progress import show_progress

    logger = logging.getLogger("phenoskel")
    for handler in [h for h in logger.handlers if isinstance(h, _EchoHandler)]:
        logger.removeHandler(handler)
    logger.setLevel(logging.NOTSET)
    show_progress(True)


class _EchoHandler(logging.Handler):
    """Log records on the stderr of the moment (tests swap it per command), above a progress
    bar when one is drawn: INFO as the message itself, other levels as
    ``phenoskel: <level>: <message>`` like :func:`warn`."""

    def emit(self, record: logging.LogRecord) -> None:
        from phenoskel.progress import print_line

        try:
            text = record.getMessage()
            if record.levelno != logging.INFO:
                text = f"phenoskel: {record.levelname.lower()}: {text}"
            if not print_line(text):  # above a progress bar being drawn, else straight to stderr
                typer.echo(text, err=True)
        except Exception:  # noqa: BLE001  (logging's rule: a broken handler never stops the program)
            self.handleError(record)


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
