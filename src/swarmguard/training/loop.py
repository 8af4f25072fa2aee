"""The training loop: Adam on the negative log-likelihood, early stopping on validation.

After every epoch the loop writes a checkpoint (model, optimiser, random state, curves)
atomically beside the model file, so an interrupted run resumes where it stopped and ends with
the model an uninterrupted run would have written; the best model so far (highest validation
log-likelihood of the 2-D action, m⁻²) is kept in the model file, and the curves go to
``<model>.history.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from swarmguard.atomic import write_atomic
from swarmguard.checks import check_count, check_positive
from swarmguard.detection.detector import load_detector
from swarmguard.errors import ConfigurationError, InputError, ModelFileError
from swarmguard.models import (
    ModelInput,
    MotionModel,
    build_model,
    count_weights,
    load_model,
    save_model,
    training_datasets,
)
from swarmguard.training.data import TrainingData

__all__ = [
    "RECOMMENDED_TRAINING",
    "EpochRecord",
    "TrainingConfig",
    "TrainingResult",
    "scheduled_learning_rate",
    "train",
]

#: Samples per forward pass when evaluating.
_EVALUATION_BATCH = 8192

#: The learning-rate schedules of :class:`TrainingConfig`.
SCHEDULES = ("cosine", "constant")


@dataclass(frozen=True)
class TrainingConfig:
    """How to train.

    Args:
        epochs: at most this many passes over the training samples.
        batch_size: samples per step (the paper: 512).
        learning_rate: Adam's step size (the paper: about 0.009).
        seed: every random choice (initial weights, row shuffling, batch order).
        patience: stop after this many epochs without a better validation likelihood.
        max_minutes: stop after this much training time (None: no limit).
        schedule: "cosine": the learning rate decays along a cosine from ``learning_rate`` to
            1 % of it (settles the noisy late epochs) over ``epochs``, or over ``max_minutes``
            where the time limit comes first, so that a run cut by the clock still ends
            annealed (:func:`scheduled_learning_rate`; such a run depends on the machine's
            speed, while one that ends by its epochs is reproducible to the bit);
            "constant": as published.
    """

    epochs: int = 200
    batch_size: int = 512
    learning_rate: float = 0.009
    seed: int = 0
    patience: int = 20
    max_minutes: float | None = None
    schedule: str = "cosine"

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ConfigurationError(
                f"schedule: expected one of {', '.join(SCHEDULES)}, got {self.schedule!r}"
            )
        check_count("epochs", self.epochs)
        check_count("batch_size", self.batch_size)
        check_positive("learning_rate", self.learning_rate)
        check_count("seed", self.seed, minimum=0)
        check_count("patience", self.patience)
        if self.max_minutes is not None:
            check_positive("max_minutes", self.max_minutes)


#: How each model trains on the experiment's training runs (1,400 runs of at most 10 steps, about
#: 170,000 samples: :data:`swarmguard.experiments.EXPERIMENT_TRAIN_RUNS`) on 2 CPU cores: on an
#: idle machine an epoch takes about 22 s (paper), 9–10 s (set, lloyd) and 14 s (baseline) at
#: batch 512, so the epochs, not the time limits, end each training. ``paper`` still gains at 36
#: epochs (validation 5.35 m⁻² there, 6.07 at 72). On the paper's 350 runs, four times as many
#: epochs fit.
RECOMMENDED_TRAINING: dict[str, TrainingConfig] = {
    "paper": TrainingConfig(epochs=72, patience=72, max_minutes=35.0),
    "baseline": TrainingConfig(epochs=40, patience=40, max_minutes=15.0),
    "set": TrainingConfig(epochs=50, learning_rate=0.005, patience=50, max_minutes=15.0),
    "lloyd": TrainingConfig(epochs=50, learning_rate=0.005, patience=50, max_minutes=15.0),
}


@dataclass(frozen=True)
class EpochRecord:
    """One epoch's figures: mean log-likelihoods of the 2-D action (m⁻²) and time."""

    epoch: int
    train_loglik: float
    validation_loglik: float
    validation_out_of_support: float
    seconds: float


@dataclass(frozen=True)
class TrainingResult:
    """What a training run produced.

    Attributes:
        model_path: the best model's file.
        best_epoch: the epoch it comes from.
        best_validation_loglik: its mean validation log-likelihood (2-D action, m⁻²).
        history: every epoch's figures.
        weights: number of trainable weights.
        best_validation_score: its mean validation :meth:`~swarmguard.models.MotionModel.
            log_score`, what detection thresholds: the 2-D log-likelihood, or for the ``paper``
            model the density of the 3-D encoding (the figure the paper publishes, 5.765); NaN
            if no epoch was kept.
    """

    model_path: Path
    best_epoch: int
    best_validation_loglik: float
    history: tuple[EpochRecord, ...]
    weights: int
    best_validation_score: float = math.nan


def train(
    samples: TrainingData,
    model_name: str,
    out: str | Path,
    config: TrainingConfig | None = None,
    hyperparameters: dict | None = None,
    on_epoch: Callable[[EpochRecord, float], None] | None = None,
    init_from: str | Path | None = None,
) -> TrainingResult:
    """Train a model of normal motion on training samples.

    Every random choice (initial weights, batch order) flows from ``config.seed`` through
    generators of its own: torch's global random state is the same after training as before.

    Args:
        samples: normal robots' samples, split by run into training and validation, encoded in
            the model's context (:func:`~swarmguard.training.training_data_for`).
        model_name: "paper", "lloyd", "set" or "baseline".
        out: the model file to write (a checkpoint and the curves go beside it).
        config: how to train.
        hyperparameters: the model's, defaults if None.
        on_epoch: called after every epoch with its record and the best validation figure.
        init_from: a model or detector file whose model (the same model and hyper-parameters)
            training starts from instead of fresh weights, e.g. to teach a shipped model new
            scenes; the file's training datasets are recorded with the new model's.

    Returns:
        The best model and the curves.

    Raises:
        InputError: samples encoded for another model's context, a checkpoint beside
            ``out`` that belongs to another training job, or an ``init_from`` of another
            model or hyper-parameters.

    Usage: ``train(training_data_for("lloyd", "data/paper/training"), "lloyd", "lloyd.pt")``
    (``swarmguard train`` does the same from the command line).
    """
    with torch.random.fork_rng(devices=[]):
        return _train(
            samples,
            model_name,
            out,
            config or TrainingConfig(),
            hyperparameters,
            on_epoch,
            None if init_from is None else Path(init_from),
        )


def _train(
    samples: TrainingData,
    model_name: str,
    out: str | Path,
    config: TrainingConfig,
    hyperparameters: dict | None,
    on_epoch: Callable[[EpochRecord, float], None] | None,
    init_from: Path | None,
) -> TrainingResult:
    hyperparameters = dict(hyperparameters or {})
    torch.manual_seed(config.seed)
    model = build_model(model_name, **hyperparameters)
    initial = None if init_from is None else _initial_weights(init_from, model_name, model)
    if samples.encoder != model.encoder:
        raise InputError(
            f"samples: encoded in the {samples.encoder.label!r} context, but model "
            f"{model_name!r} reads {model.encoder.label!r}; make them with "
            f"training_data_for({model_name!r}, data, hyperparameters=...) with the model's "
            "hyper-parameters"
        )
    target = Path(out)
    checkpoint_path = target.with_name(target.name + ".checkpoint")
    job = {
        "model": model_name,
        "hyperparameters": hyperparameters,
        "config": dataclasses.asdict(config),
        "data": samples.fingerprint,
    }
    if len(samples.sources) > 1 or initial is not None:
        inherited = [] if initial is None else initial["datasets"]
        job["datasets"] = sorted({*samples.sources, *inherited})
    if initial is not None:
        job["init_from"] = initial["identity"]
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    generator = torch.Generator().manual_seed(config.seed)
    state = {"epoch": 0, "best_epoch": 0, "best": float("-inf"), "waited": 0, "history": []}
    if checkpoint_path.exists():
        state = _resume(checkpoint_path, job, model, optimiser, generator)
    history = [EpochRecord(**record) for record in state["history"]]
    started = time.monotonic() - sum(record.seconds for record in history)
    for epoch in range(int(state["epoch"]) + 1, config.epochs + 1):
        if state["waited"] >= config.patience or state.get("out_of_time"):
            break
        elapsed = time.monotonic() - started
        if config.max_minutes is not None and elapsed > 60 * config.max_minutes:
            # kept in the checkpoint: a rerun must not train on where this run stopped
            state["out_of_time"] = True
            _write_checkpoint(checkpoint_path, job, model, optimiser, generator, state)
            break
        for group in optimiser.param_groups:
            group["lr"] = scheduled_learning_rate(config, epoch - 1, elapsed)
        tic = time.monotonic()
        train_loglik = _train_epoch(model, optimiser, samples, config.batch_size, generator)
        validation, out_of_support = evaluate(
            model, samples.validation_inputs, samples.validation_actions
        )
        record = EpochRecord(
            epoch, train_loglik, validation, out_of_support, time.monotonic() - tic
        )
        history.append(record)
        if validation > state["best"]:
            state.update(best=validation, best_epoch=epoch, waited=0)
            save_model(target, model, _metadata(job, samples, record))
        else:
            state["waited"] += 1
        state.update(epoch=epoch, history=[dataclasses.asdict(r) for r in history])
        _write_checkpoint(checkpoint_path, job, model, optimiser, generator, state)
        _write_history(target, history)
        if on_epoch is not None:
            on_epoch(record, float(state["best"]))
    score = math.nan
    if target.exists() and state["best_epoch"]:
        best_model, _ = load_model(target)
        score = evaluate(
            best_model, samples.validation_inputs, samples.validation_actions, space="score"
        )[0]
    return TrainingResult(
        model_path=target,
        best_epoch=int(state["best_epoch"]),
        best_validation_loglik=float(state["best"]),
        history=tuple(history),
        weights=count_weights(model),
        best_validation_score=score,
    )


def _initial_weights(path: Path, model_name: str, model: MotionModel) -> dict:
    """Load the weights of the model in ``path`` into ``model``; what to record of it."""
    try:
        initial, metadata = load_model(path)
    except ModelFileError as model_error:
        try:
            detector = load_detector(path)
        except ModelFileError:
            raise InputError(
                f"init_from: {path} is neither a model nor a detector file ({model_error})"
            ) from None
        initial, metadata = detector.model, detector.model_metadata
    if initial.name != model_name or initial.hyperparameters != model.hyperparameters:
        raise InputError(
            f"init_from: {path} holds a {initial.name!r} model with {initial.hyperparameters}, "
            f"not {model_name!r} with {model.hyperparameters}: train on from a model of the "
            "same kind and hyper-parameters"
        )
    model.load_state_dict(initial.state_dict())
    job = metadata.get("training", {})
    return {
        "datasets": sorted(training_datasets(metadata)),
        "identity": {
            "file": path.name,
            "model_data": job.get("data"),
            "epoch": metadata.get("epoch"),
            "validation_loglik_2d": metadata.get("validation_loglik_2d"),
        },
    }


def scheduled_learning_rate(config: TrainingConfig, epochs_done: int, seconds: float) -> float:
    """Adam's step size for the epoch after ``epochs_done`` epochs and ``seconds`` of training.

    "cosine" follows the training's progress, the larger of ``epochs_done / epochs`` and
    ``seconds / (60 · max_minutes)``, from ``learning_rate`` down to 1 % of it; "constant" is
    ``learning_rate`` throughout.

    Example:
        >>> config = TrainingConfig(epochs=10, learning_rate=0.01, max_minutes=1.0)
        >>> scheduled_learning_rate(config, 0, 0.0), scheduled_learning_rate(config, 5, 0.0)
        (0.01, 0.00505)
        >>> scheduled_learning_rate(config, 1, 60.0)  # the clock has run out: annealed
        0.0001
    """
    if config.schedule == "constant":
        return config.learning_rate
    progress = epochs_done / config.epochs
    if config.max_minutes is not None:
        progress = max(progress, seconds / (60.0 * config.max_minutes))
    floor = 0.01
    return config.learning_rate * (
        floor + (1 - floor) * (1 + math.cos(math.pi * min(progress, 1.0))) / 2
    )


def evaluate(
    model: MotionModel, inputs: ModelInput, actions: torch.Tensor, space: str = "2d"
) -> tuple[float, float]:
    """Mean log-likelihood and the fraction of out-of-support actions: of the 2-D action
    (``space="2d"``, m⁻², comparable across models) or of the model's
    :meth:`~swarmguard.models.MotionModel.log_score` (``space="score"``: the paper model's 3-D
    encoding)."""
    if space not in ("2d", "score"):
        raise ConfigurationError(f"space: expected 2d or score, got {space!r}")
    density = model.log_prob if space == "2d" else model.log_score
    model.eval()
    total, outside = 0.0, 0
    with torch.no_grad():
        for start in range(0, len(actions), _EVALUATION_BATCH):
            chunk = slice(start, start + _EVALUATION_BATCH)
            log_density, out_of_support = density(inputs[chunk], actions[chunk])
            total += float(log_density.double().sum())
            outside += int(out_of_support.sum())
    return total / len(actions), outside / len(actions)


def _train_epoch(
    model: MotionModel,
    optimiser: torch.optim.Optimizer,
    samples: TrainingData,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    model.train()
    total = 0.0
    for batch in length_buckets(samples.train_inputs.lengths(), batch_size, generator):
        log_density, _ = model.log_prob(samples.train_inputs[batch], samples.train_actions[batch])
        loss = -log_density.mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        total += float(log_density.detach().double().sum())
    return total / len(samples.train_actions)


def length_buckets(
    lengths: torch.Tensor, batch_size: int, generator: torch.Generator
) -> list[torch.Tensor]:
    """Shuffled batches of sample indices, each batch of samples with one context length.

    Samples are shuffled, grouped by length (stable, so each group stays shuffled), cut into
    batches of ``batch_size`` (the last of a group may be smaller), and the batches shuffled.
    An LSTM then runs a batch unpadded, and a set encoder wastes nothing on padding.

    Args:
        lengths: (N,) int64, a key per sample (:meth:`ModelInput.lengths`).

    Example:
        >>> batches = length_buckets(torch.tensor([3, 1, 3, 3, 1]), 2, torch.Generator())
        >>> sorted(len(b) for b in batches), sum(len(b) for b in batches)
        ([1, 2, 2], 5)
    """
    order = torch.randperm(len(lengths), generator=generator)
    keys, position = torch.sort(lengths[order], stable=True)
    grouped = order[position]
    _, counts = torch.unique_consecutive(keys, return_counts=True)
    groups = torch.split(grouped, counts.tolist())
    batches = [chunk for group in groups for chunk in group.split(batch_size)]
    return [batches[i] for i in torch.randperm(len(batches), generator=generator)]


def _metadata(job: dict, samples: TrainingData, record: EpochRecord) -> dict:
    return {
        "training": job,
        "epoch": record.epoch,
        "validation_loglik_2d": record.validation_loglik,
        "train_runs": len(samples.train_runs),
        "validation_runs": len(samples.validation_runs),
        "train_samples": len(samples.train_actions),
        "validation_samples": len(samples.validation_actions),
        **({} if samples.envelope is None else {"envelope": samples.envelope.to_dict()}),
    }


def _write_checkpoint(
    path: Path,
    job: dict,
    model: MotionModel,
    optimiser: torch.optim.Optimizer,
    generator: torch.Generator,
    state: dict,
) -> None:
    payload = {
        "job": json.dumps(job, sort_keys=True),
        "state": json.dumps(state),
        "model": model.state_dict(),
        "optimiser": optimiser.state_dict(),
        "generator": generator.get_state(),
        "torch_rng": torch.get_rng_state(),
    }
    write_atomic(path, lambda handle: torch.save(payload, handle))


def _resume(
    path: Path,
    job: dict,
    model: MotionModel,
    optimiser: torch.optim.Optimizer,
    generator: torch.Generator,
) -> dict:
    try:
        payload = torch.load(path, weights_only=True)
    except (OSError, EOFError, RuntimeError, ValueError, pickle.UnpicklingError) as error:
        raise InputError(f"{path} is not a readable checkpoint ({error}); delete it") from error
    if payload.get("job") != json.dumps(job, sort_keys=True):
        raise InputError(
            f"out: {path} belongs to another training job (model, settings or data differ); "
            "choose another model file or delete the checkpoint"
        )
    model.load_state_dict(payload["model"])
    optimiser.load_state_dict(payload["optimiser"])
    generator.set_state(payload["generator"])
    torch.set_rng_state(payload["torch_rng"])
    return json.loads(payload["state"])


def _write_history(target: Path, history: list[EpochRecord]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[f.name for f in dataclasses.fields(EpochRecord)])
    writer.writeheader()
    writer.writerows(dataclasses.asdict(record) for record in history)
    text = buffer.getvalue()
    write_atomic(target.with_name(target.name + ".history.csv"), lambda h: h.write(text.encode()))
