"""The typer application and its subcommands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from swarmguard import __version__
from swarmguard.behaviours import BEHAVIOURS
from swarmguard.cli.demo import run_demo
from swarmguard.errors import SwarmguardError

__all__ = ["app", "main"]

app = typer.Typer(
    name="swarmguard",
    help="Find antagonists in robot swarms that deploy with Lloyd's algorithm.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()
error_console = Console(stderr=True)


def _version(show: bool) -> None:
    if show:
        console.print(f"swarmguard {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """Find antagonists in robot swarms that deploy with Lloyd's algorithm."""


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Folder for the figure and the report.")] = Path(
        "swarmguard-demo"
    ),
    antagonist: Annotated[
        str, typer.Option(help=f"Antagonist behaviour: {', '.join(sorted(BEHAVIOURS))}.")
    ] = "spoofing",
    robots: Annotated[int, typer.Option(min=2, max=200, help="Robots in the swarm.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 0,
) -> None:
    """Simulate a swarm with one antagonist and write a figure and a short report."""
    try:
        figure, report = run_demo(out, antagonist=antagonist, n_robots=robots, seed=seed)
    except SwarmguardError as error:
        error_console.print(f"[red]error:[/red] {error}", soft_wrap=True)
        raise typer.Exit(code=2) from error
    typer.echo(f"figure: {figure}")
    typer.echo(f"report: {report}")


def main() -> None:
    """Entry point of the ``swarmguard`` console script."""
    app()
