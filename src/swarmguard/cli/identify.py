"""``swarmguard identify``: fit the simulator's perturbations to real runs, write a preset file."""

from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarmguard.atomic import write_atomic
from swarmguard.cli.progress import progress_bar
from swarmguard.data import read_dataset
from swarmguard.errors import ConfigurationError
from swarmguard.identification import Identification, identify
from swarmguard.simulation.presets import PRESETS, preset_toml

__all__ = ["identify_with_report"]


def identify_with_report(
    data: Path,
    out: Path,
    base: str,
    holdout: float,
    trials: int,
    replicates: int,
    seed: int,
    lighter_penalty: float,
    console: Console,
    command: list[str],
) -> Identification:
    """Identify with a progress bar over the candidates, print the comparison on the held-out
    runs, and write the preset file atomically."""
    if base not in PRESETS:
        raise ConfigurationError(f"--base: unknown preset {base!r}; choose one of {list(PRESETS)}")
    if out.suffix.lower() != ".toml":
        raise ConfigurationError(f"--out: expected a .toml file, got {out}")
    dataset = read_dataset(data)
    progress = progress_bar()
    with progress:
        task = progress.add_task("identify", total=trials)
        result = identify(
            dataset,
            PRESETS[base],
            holdout=holdout,
            trials=trials,
            replicates=replicates,
            seed=seed,
            lighter_penalty=lighter_penalty,
            on_trial=lambda done, best: progress.update(
                task, completed=done, description=f"identify (loss {best:.4f})"
            ),
        )
    held = result.held_out_runs.size > 0
    where = (
        f"{result.held_out_runs.size} held-out runs (not fitted)"
        if held
        else f"the {result.fit_runs.size} fitted runs (nothing held out)"
    )
    table = Table(
        title=f"one-step residual |next position - model|, cm, on {where}: "
        f"real | identified simulation | {base}"
    )
    table.add_column("robot-steps", justify="left", no_wrap=True)
    for column in ("n", "p50", "p90", "p99", "p50", "p90", "p99", "p90"):
        table.add_column(column, justify="right")
    for row in result.comparison():
        real, identified, untouched = (row[key] for key in ("real", "identified", "base"))
        table.add_row(
            str(row["stratum"]),
            str(row["robot_steps"]),
            *(f"{100 * value:.2f}" for value in (*real, *identified, untouched[1])),  # type: ignore[misc]
        )
    console.print(table)
    preset = dataclasses.replace(PRESETS[base], name=out.stem, realism=result.realism)
    comment = (
        f"Identified by swarmguard: {shlex.join(command)}\n"
        f"fitted on {result.fit_runs.size} runs of {data} ({result.trials} candidates, "
        f"loss {result.loss:.4f}); held out: {result.held_out_runs.tolist()}"
    )
    text = preset_toml(preset, base, comment)
    write_atomic(out, lambda handle: handle.write(text.encode()))
    return result
