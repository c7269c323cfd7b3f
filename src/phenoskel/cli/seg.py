"""``phenoskel seg ...`` commands."""

from __future__ import annotations

import typer

app = typer.Typer(help="seg commands.", no_args_is_help=True)
