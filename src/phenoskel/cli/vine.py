"""``phenoskel vine ...`` commands."""

from __future__ import annotations

import typer

app = typer.Typer(help="vine commands.", no_args_is_help=True)
