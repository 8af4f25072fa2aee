"""Training and validation samples of normal robots, split by run, encoded for a model."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from swarmguard.data import Dataset, read_dataset
from swarmguard.detection.envelope import Envelope
from swarmguard.errors import DatasetError
from swarmguard.features import ContextEncoder, samples_from_dataset
from swarmguard.models import ModelInput, build_model, model_class
from swarmguard.models.base import JSON

__all__ = ["TrainingData", "load_training_data", "training_data_for"]

#: The paper's split of its 475 training runs: 350 to train on, 125 to validate.
PAPER_TRAIN_FRACTION = 350 / 475


@dataclass(frozen=True)
class TrainingData:
    """Samples of normal robots, as tensors, split by run.

    Attributes:
        train_inputs, validation_inputs: the contexts.
        train_actions, validation_actions: (B, 2) float32 metres.
        train_runs, validation_runs: the run ids of each part (of several datasets: the
            dataset's position in the list times 10⁹ plus its run id).
        fingerprint: identifies the dataset the samples came from (of several: all of them).
        encoder: the context encoding they are in (a model's ``encoder``).
        envelope: the swarm sizes, run lengths and areas of the training runs (None: unknown).
        sources: the fingerprint of every dataset the samples came from.
    """

    train_inputs: ModelInput
    train_actions: torch.Tensor
    validation_inputs: ModelInput
    validation_actions: torch.Tensor
    train_runs: tuple[int, ...]
    validation_runs: tuple[int, ...]
    fingerprint: str
    encoder: ContextEncoder
    envelope: Envelope | None = None
    sources: tuple[str, ...] = ()


def split_runs(dataset: Dataset) -> tuple[list[int], list[int]]:
    """The training and validation run ids: the dataset's own ``train``/``validation`` split if
    it has one, else the first 350/475 of the runs (by id) to train and the rest to validate.

    Raises:
        DatasetError: fewer than two runs.
    """
    runs = dataset.runs.sort_values("run_id")
    splits = set(runs.split)
    if {"train", "validation"} <= splits:
        return (
            runs.run_id[runs.split == "train"].tolist(),
            runs.run_id[runs.split == "validation"].tolist(),
        )
    ids = runs.run_id.tolist()
    if len(ids) < 2:
        raise DatasetError(f"{dataset.path}: training needs at least two runs, got {len(ids)}")
    cut = min(max(1, round(len(ids) * PAPER_TRAIN_FRACTION)), len(ids) - 1)
    return ids[:cut], ids[cut:]


#: Run ids of the n-th of several training datasets are offset by n times this.
_RUN_OFFSET = 10**9

TrainingSource = Dataset | str | Path


def load_training_data(
    data: TrainingSource | Sequence[TrainingSource], encoder: ContextEncoder, seed: int = 0
) -> TrainingData:
    """Normal robots' samples of a dataset (or the dataset folder ``data``, or several) in the
    context ``encoder`` makes (a model's ``encoder``); the training rows are shuffled with
    ``seed``, as the paper does.

    Several datasets (e.g. the paper's short runs and long runs of larger swarms) are each split
    by run as one would be, and their training and validation parts joined, so the validation
    figure weighs each dataset by its samples.

    Raises:
        DatasetError: a dataset cannot be read or has no normal robot in a part; the same
            dataset twice.
    """
    if isinstance(data, Dataset | str | Path):
        return _load_one(data, encoder, seed)
    if not data:
        raise DatasetError("data: expected at least one dataset")
    parts = [_load_one(one, encoder, seed) for one in data]
    sources = [part.fingerprint for part in parts]
    if len(set(sources)) != len(sources):
        raise DatasetError(f"data: the same dataset twice (fingerprints {sources})")
    if len(parts) == 1:
        return parts[0]
    envelope = parts[0].envelope
    for part in parts[1:]:
        envelope = (
            None if envelope is None or part.envelope is None else envelope.union(part.envelope)
        )
    return TrainingData(
        train_inputs=ModelInput.concatenate([part.train_inputs for part in parts]),
        train_actions=torch.cat([part.train_actions for part in parts]),
        validation_inputs=ModelInput.concatenate([part.validation_inputs for part in parts]),
        validation_actions=torch.cat([part.validation_actions for part in parts]),
        train_runs=_offset_runs(part.train_runs for part in parts),
        validation_runs=_offset_runs(part.validation_runs for part in parts),
        fingerprint=hashlib.sha256("+".join(sources).encode()).hexdigest()[:16],
        encoder=encoder,
        envelope=envelope,
        sources=tuple(sources),
    )


def _offset_runs(run_lists: Iterable[Sequence[int]]) -> tuple[int, ...]:
    return tuple(index * _RUN_OFFSET + run for index, runs in enumerate(run_lists) for run in runs)


def _load_one(data: TrainingSource, encoder: ContextEncoder, seed: int) -> TrainingData:
    dataset = data if isinstance(data, Dataset) else read_dataset(data)
    path = dataset.path
    train_runs, validation_runs = split_runs(dataset)
    parts = []
    for runs, rng in ((train_runs, np.random.default_rng(seed)), (validation_runs, None)):
        samples = samples_from_dataset(
            dataset, runs=runs, behaviours=("normal",), rng=rng, encoder=encoder
        )
        if len(samples) == 0:
            raise DatasetError(f"{path}: no normal robot-step in runs {runs[:5]}...")
        parts.append(
            (
                ModelInput.from_context(samples.context),
                torch.as_tensor(samples.actions, dtype=torch.float32),
            )
        )
    (train_inputs, train_actions), (validation_inputs, validation_actions) = parts
    return TrainingData(
        train_inputs=train_inputs,
        train_actions=train_actions,
        validation_inputs=validation_inputs,
        validation_actions=validation_actions,
        train_runs=tuple(train_runs),
        validation_runs=tuple(validation_runs),
        fingerprint=dataset.fingerprint,
        encoder=encoder,
        envelope=Envelope.of_runs(dataset.runs[dataset.runs.run_id.isin(train_runs)]),
        sources=(dataset.fingerprint,),
    )


def training_data_for(
    model_name: str,
    data: TrainingSource | Sequence[TrainingSource],
    seed: int = 0,
    hyperparameters: Mapping[str, JSON] | None = None,
) -> TrainingData:
    """:func:`load_training_data` in the encoding the model ``model_name`` reads, built with
    ``hyperparameters`` (some change the encoding, e.g. ``{"neighbours": 8}``).

    Raises:
        ConfigurationError: an unknown model name or hyper-parameter.
        DatasetError: as :func:`load_training_data`.
    """
    encoder = (
        build_model(model_name, **hyperparameters).encoder
        if hyperparameters
        else model_class(model_name).encoder
    )
    return load_training_data(data, encoder, seed=seed)
