"""``swarmguard train``: a model of normal motion from datasets, with a live progress bar."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from swarmguard.training import TrainingConfig, TrainingResult, train, training_data_for
from swarmguard.training.loop import EpochRecord

__all__ = ["train_with_progress"]


def train_with_progress(
    data: Path | Sequence[Path],
    model: str,
    out: Path,
    config: TrainingConfig,
    hyperparameters: dict | None = None,
    init_from: Path | None = None,
) -> TrainingResult:
    """Train, showing epoch, training and validation log-likelihood and the best so far."""
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("train {task.fields[train]} · validation {task.fields[validation]}"),
        TextColumn("· best {task.fields[best]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns) as progress:
        task = progress.add_task(
            f"{model} epochs", total=config.epochs, train="-", validation="-", best="-"
        )

        def report(record: EpochRecord, best: float) -> None:
            progress.update(
                task,
                completed=record.epoch,
                train=f"{record.train_loglik:.3f}",
                validation=f"{record.validation_loglik:.3f}",
                best=f"{best:.3f}",
            )

        samples = training_data_for(model, data, seed=config.seed, hyperparameters=hyperparameters)
        return train(
            samples, model, out, config, hyperparameters, on_epoch=report, init_from=init_from
        )
