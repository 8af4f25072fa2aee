"""``swarmguard import-reference`` and ``swarmguard replay``: the published data, safely."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarmguard.cli.progress import progress_bar
from swarmguard.data import read_dataset
from swarmguard.data.importers.reference import ImportReport, import_reference
from swarmguard.geometry import ConvexPolygon
from swarmguard.simulation.replay import ReplayResult, replay_dataset
from swarmguard.viz import save_replay_figure

__all__ = ["import_with_progress", "replay_with_report"]


def import_with_progress(src: Path, out: Path) -> ImportReport:
    """Import with a progress bar over the run files."""
    with progress_bar() as progress:
        task = progress.add_task("import", total=None)
        return import_reference(
            src,
            out,
            progress=lambda n: progress.advance(task, n),
            on_total=lambda total: progress.update(task, total=total),
        )


def replay_with_report(dataset_path: Path, figure: Path, console: Console) -> ReplayResult:
    """Replay a dataset, print the deviation table and draw the worst run."""
    dataset = read_dataset(dataset_path)
    with progress_bar() as progress:
        task = progress.add_task("replay", total=int((dataset.runs.dynamics != "hardware").sum()))
        result = replay_dataset(dataset, progress=lambda n: progress.advance(task, n))
    table = Table(title=f"broadcast deviation from the published runs, {dataset_path}")
    for column in ("group", "robot-steps", "median (m)", "p95 (m)", "p99 (m)", "max (m)"):
        table.add_column(column, justify="left" if column == "group" else "right")
    for group, stats in result.summary().items():
        table.add_row(
            group,
            f"{stats['robot_steps']:.0f}",
            *(f"{stats[key]:.2e}" for key in ("median", "p95", "p99", "max")),
        )
    console.print(table)
    if result.skipped:
        console.print(f"{len(result.skipped)} real-robot runs were not replayed")
    worst = result.worst_run
    arrays = dataset.arrays(worst)
    save_replay_figure(
        ConvexPolygon(arrays.polygon),
        result.published[worst],
        result.replayed[worst],
        figure,
        title=f"run {worst}: largest deviation {result.deviations.max():.2e} m",
    )
    return result
