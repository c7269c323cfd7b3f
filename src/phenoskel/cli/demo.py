"""``phenoskel demo``: the main job on generated data."""

from __future__ import annotations

from pathlib import Path

import typer


def demo(
    out: Path = typer.Option(Path("results/demo"), "--out", help="Output folder."),
) -> None:
    """Run the demo on generated data and print where the results are."""
    from phenoskel.cli._common import user_errors

    with user_errors():
        from phenoskel.demo import run_demo

        run_demo(out)
