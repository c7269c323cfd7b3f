"""Helpers shared by the CLI modules: turn expected errors into a one-line message."""

from __future__ import annotations

import contextlib
import sys

import typer


@contextlib.contextmanager
def user_errors():
    """Print ``phenoskel: error: ...`` and exit 2 for errors caused by the user's input.

    ``ValueError``, ``FileNotFoundError`` and ``OSError`` raised by phenoskel carry messages
    that name the file and what is wrong; a traceback would only hide that.
    """
    try:
        yield
    except (ValueError, OSError) as exc:
        typer.echo(f"phenoskel: error: {exc}", err=True)
        sys.exit(2)
