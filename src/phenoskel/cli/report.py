"""``phenoskel report RESULTS --out report.html``: one self-contained HTML file of a run or a batch."""

from __future__ import annotations

from pathlib import Path

import typer

from phenoskel.cli._common import user_errors


def report(
    results: Path = typer.Argument(..., help="Results folder of 'vine run', 'vine batch', 'sorghum run' or 'sorghum batch'."),
    out: Path = typer.Option(..., "--out", "-o", help="HTML file to write: new, or an earlier phenoskel report (replaced atomically); not inside RESULTS."),
    points: int = typer.Option(None, "--points", min=0, help="Cloud points per 3D view (default: 20000 for a run, 1500 per scan of a batch)."),
    overlays: int = typer.Option(2, "--overlays", min=0, help="Fig. 5.9 overlays per scan of a batch: 1 the lowest IoU, 2 the lowest and the highest, ... (a run shows all)."),
    analysis: list[Path] = typer.Option([], "--analysis", help="A 'vine pruning-weight' or 'sorghum regress' result to include (repeatable); those inside RESULTS are found by themselves."),
) -> None:
    """Write an HTML report that opens offline in any browser: the sortable phenotype table, the
    truth checks, the figures and an interactive 3D view of skeleton and cloud."""
    with user_errors():
        from phenoskel.report import write_report

        path = write_report(results, out, points=points, overlays=overlays, analyses=analysis)
        typer.echo(f"report: {path} ({path.stat().st_size / 1e6:.1f} MB)")
