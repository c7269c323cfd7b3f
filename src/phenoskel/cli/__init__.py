"""The ``phenoskel`` command line.

Each command group lives in its own module of this package and imports its heavy dependencies
(numpy, Open3D, torch) inside the command body, so ``phenoskel --help`` stays fast.

Conventions of every command: a command's results go to stdout; what it is doing goes to
stderr through stdlib ``logging`` (loggers ``phenoskel.*``; ``--verbose`` adds DEBUG,
``--quiet`` keeps warnings and errors only and hides the progress bars); an option with a
fixed set of values lists them in its help; any error in the input is one line and exit 2.
"""

from __future__ import annotations

import typer

from phenoskel import __version__
from phenoskel.cli import config, demo, report, seg, skeleton, sorghum, synth, vine
from phenoskel.cli._common import OneLineUsageErrors, reset_verbosity, set_debug, set_verbosity

app = typer.Typer(
    name="phenoskel",
    help="3D plant phenotyping for agricultural robotics (seed counting, cane segmentation, "
    "grapevine skeletonization).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=OneLineUsageErrors,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"phenoskel {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show the full traceback of any error instead of a one-line message."
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Also log the details (DEBUG) on stderr."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Log only warnings and errors; no progress bars."),
) -> None:
    """phenoskel command line.

    Exit codes: 0 done, 2 a problem with the input (one line names the file and what is
    wrong), 1 a bug in phenoskel (the traceback is saved to a log file in the temporary folder).
    """
    set_debug(debug)
    set_verbosity(verbose=verbose, quiet=quiet)
    ctx.call_on_close(reset_verbosity)  # for the one command: a program that runs app() goes on as before


app.command("demo")(demo.demo)
app.command("skeletonize")(skeleton.skeletonize)
app.add_typer(synth.app, name="synth")
app.add_typer(seg.app, name="seg")
app.add_typer(vine.app, name="vine")
app.add_typer(sorghum.app, name="sorghum")
app.add_typer(config.app, name="config")
app.command("report")(report.report)


def main() -> None:
    app()
