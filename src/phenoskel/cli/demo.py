"""``phenoskel demo``: the main job on generated data."""

from __future__ import annotations

from pathlib import Path

import typer

from phenoskel.cli._common import user_errors


def demo(
    out: Path = typer.Option(Path("results/demo"), "--out", "-o", help="Output folder: new, empty or an earlier demo result (replaced when the demo completes)."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
) -> None:
    """Run the demo on generated data and print where the results are (what each part found
    goes to stderr; phenoskel --quiet hides it)."""
    with user_errors():
        from phenoskel.demo import run_demo

        typer.echo(f"demo results: {run_demo(out, force=force)}")
