"""``swarmguard simulate``: seeded datasets of simulated runs, in parallel, resumable."""

from __future__ import annotations

import os
from contextlib import ExitStack
from pathlib import Path

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from swarmguard.scaleout import executor_for
from swarmguard.simulation.generate import (
    PAPER_TRAIN_RUNS,
    PAPER_TUNING_RUNS,
    DatasetJob,
    generate_dataset,
    paper_jobs,
)
from swarmguard.simulation.presets import ScenarioPreset

__all__ = ["simulate_datasets"]


class _RunsPerSecond(ProgressColumn):
    """Runs per second of the current task."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:.1f} runs/s", style="progress.data.speed")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RunsPerSecond(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


def simulate_datasets(
    out: Path,
    preset: ScenarioPreset,
    seed: int,
    workers: int | None,
    overwrite: bool,
    runs: int | None = None,
    antagonists: tuple[str, ...] = (),
    per_run: int = 1,
    paper: bool = False,
    scale: float = 1.0,
    train_runs: int = PAPER_TRAIN_RUNS,
    tuning_runs: int = PAPER_TUNING_RUNS,
    backend: str = "local",
    address: str | None = None,
) -> list[Path]:
    """Write one dataset (``runs`` runs) or, with ``paper``, the paper's protocol (one dataset per
    role under ``out``), on local processes or on Ray (``backend``); returns the folders."""
    if paper:
        protocol = paper_jobs(seed, scale, preset, train_runs, tuning_runs)
        jobs = {out / name: job for name, job in protocol.items()}
    else:
        jobs = {out: DatasetJob(runs, preset, antagonists, per_run, seed)}  # type: ignore[arg-type]
    written = []
    n_workers = workers or os.cpu_count() or 1
    with ExitStack() as stack:
        pool = stack.enter_context(executor_for(backend, address, n_workers))
        progress = stack.enter_context(_progress())
        for folder, job in jobs.items():
            task = progress.add_task(folder.name, total=job.runs)
            written.append(
                generate_dataset(
                    folder,
                    job,
                    workers=n_workers,
                    progress=lambda n, task=task: progress.advance(task, n),
                    overwrite=overwrite,
                    pool=pool,
                )
            )
    return written
