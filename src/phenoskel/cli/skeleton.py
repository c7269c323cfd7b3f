"""``phenoskel skeletonize CLOUD --out DIR``."""

from __future__ import annotations

from pathlib import Path

import typer


def skeletonize(
    cloud: Path = typer.Argument(..., help="Point cloud (PLY, PCD, XYZ or NPZ)."),
    out: Path = typer.Option(..., "--out", help="Output folder."),
) -> None:
    """Skeletonize a plant point cloud (thesis Sec. 5.3.2)."""
    raise typer.Exit(1)
