"""Training the residual model (:class:`swarmguard.models.residual.ResidualModel`) on the
one-step residuals of simulated normal robots, e.g. of an identified lab's runs.

Example:
    >>> import tempfile
    >>> from swarmguard.data import read_dataset
    >>> from swarmguard.identification import one_step_residuals
    >>> from swarmguard.simulation import load_preset
    >>> from swarmguard.simulation.generate import DatasetJob, generate_dataset
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     data = generate_dataset(folder, DatasetJob(runs=20, preset=load_preset("hera-lab")), 1)
    ...     fit = fit_residual_model(one_step_residuals(read_dataset(data)), epochs=2)
    >>> fit.epochs, fit.best_epoch in (1, 2)
    (2, True)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from swarmguard.checks import check_count, check_positive, check_probability
from swarmguard.data import read_dataset
from swarmguard.detection import Envelope, prediction_settings
from swarmguard.errors import InputError
from swarmguard.identification import (
    Residuals,
    concatenate_residuals,
    one_step_residuals,
    recorded_config,
)
from swarmguard.models.residual import ResidualModel, residual_inputs, save_residual_model

__all__ = ["ResidualFit", "fit_residual_model", "train_residual_model"]


@dataclass(frozen=True, eq=False)
class ResidualFit:
    """A trained residual model and how it trained.

    Attributes:
        model: the epoch with the best validation log density (eval mode).
        best_epoch: that epoch (1-based). epochs: epochs trained.
        validation_loglik: its mean validation log density, m⁻².
        train_robot_steps, validation_robot_steps: robot-steps of each part.
    """

    model: ResidualModel
    best_epoch: int
    epochs: int
    validation_loglik: float
    train_robot_steps: int
    validation_robot_steps: int


def fit_residual_model(
    residuals: Residuals,
    *,
    epochs: int = 40,
    batch_size: int = 1024,
    learning_rate: float = 3e-3,
    validation_fraction: float = 0.1,
    components: int = 8,
    hidden: int = 64,
    prediction: Mapping[str, float | int | str] | None = None,
    seed: int = 0,
) -> ResidualFit:
    """Fit p(residual | predicted step, nearest neighbour, first step) by maximum likelihood.

    A share of the runs (not of the robot-steps: a run's steps move together) is held out to
    keep the best epoch; Adam's step size decays along a cosine to 1 % of ``learning_rate``.
    Every random choice flows from ``seed``; torch's global random state is left as it was.

    Args:
        residuals: normal robots' residuals (:func:`~swarmguard.identification.
            one_step_residuals` of simulated runs), of at least two runs.
        epochs, batch_size, learning_rate: the training.
        validation_fraction: share of the runs held out, in (0, 1).
        components, hidden, prediction: the model's (:class:`ResidualModel`); give
            ``prediction`` the loop settings of the runs the residuals come from, so that the
            model predicts a live swarm the same way.
        seed: the runs held out, the initial weights and the batches.

    Returns:
        The fit.

    Raises:
        InputError: fewer than two runs, or residuals that are not finite.
        ConfigurationError: a setting out of range.
    """
    check_count("epochs", epochs)
    check_count("batch_size", batch_size)
    check_positive("learning_rate", learning_rate)
    validation_fraction = check_probability("validation_fraction", validation_fraction)
    runs = np.unique(residuals.run_id)
    if runs.size < 2:
        raise InputError(f"residuals: {runs.size} run(s); at least two are needed to validate")
    if not (
        np.isfinite(residuals.predicted_action).all() and np.isfinite(residuals.residual).all()
    ):
        raise InputError("residuals: NaN or inf actions; measure complete runs")
    rng = np.random.default_rng(seed)
    held_out_runs = rng.choice(
        runs, size=max(1, round(validation_fraction * runs.size)), replace=False
    )
    held_out = np.isin(residuals.run_id, held_out_runs)
    features, target = residual_inputs(
        residuals.predicted_action,
        residuals.residual,
        residuals.nearest_neighbour_m,
        residuals.step,
    )
    train_x, train_y = features[~held_out], target[~held_out]
    validation_x, validation_y = features[held_out], target[held_out]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ResidualModel(components=components, hidden=hidden, prediction=prediction)
        model.standardise(train_x)
        optimiser = torch.optim.Adam(model.parameters(), lr=learning_rate)
        generator = torch.Generator().manual_seed(seed)
        best, best_epoch, best_state = -math.inf, 0, model.state_dict()
        for epoch in range(epochs):
            progress = (1 + math.cos(math.pi * epoch / epochs)) / 2
            for group in optimiser.param_groups:
                group["lr"] = learning_rate * (0.01 + 0.99 * progress)
            model.train()
            for batch in torch.randperm(len(train_x), generator=generator).split(batch_size):
                loss = -model.log_prob(train_x[batch], train_y[batch]).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            model.eval()
            with torch.no_grad():
                validation = float(model.log_prob(validation_x, validation_y).double().mean())
            if validation > best:
                best, best_epoch = validation, epoch + 1
                best_state = {k: v.clone() for k, v in model.state_dict().items()}
        model.load_state_dict(best_state)
    return ResidualFit(
        model=model.eval(),
        best_epoch=best_epoch,
        epochs=epochs,
        validation_loglik=best,
        train_robot_steps=int((~held_out).sum()),
        validation_robot_steps=int(held_out.sum()),
    )


def train_residual_model(
    data: Path | Sequence[Path],
    out: Path,
    *,
    epochs: int = 40,
    batch_size: int = 1024,
    learning_rate: float = 3e-3,
    seed: int = 0,
) -> ResidualFit:
    """Fit the residual model to the normal robots of one or more simulated datasets and write
    it to ``out`` (:func:`~swarmguard.models.save_residual_model`), with the datasets'
    fingerprints (calibration refuses them), their loop settings (how a live swarm's steps
    are predicted) and their envelope. What ``swarmguard train --model residual`` runs.

    Raises:
        InputError: datasets of different loop settings (timing, speed limit, dynamics), or
            what :func:`fit_residual_model` refuses.
    """
    folders = [Path(data)] if isinstance(data, str | Path) else [Path(f) for f in data]
    datasets = [read_dataset(folder) for folder in folders]
    settings = [prediction_settings(recorded_config(dataset)) for dataset in datasets]
    if any(other != settings[0] for other in settings[1:]):
        raise InputError(
            f"data: the datasets were simulated with different loop settings ({settings}); "
            "a residual model predicts with one: train on datasets of one lab"
        )
    residuals = concatenate_residuals([one_step_residuals(dataset) for dataset in datasets])
    fit = fit_residual_model(
        residuals,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        prediction=settings[0],
        seed=seed,
    )
    fingerprints = [dataset.fingerprint for dataset in datasets]
    runs = pd.concat([dataset.runs for dataset in datasets], ignore_index=True)
    save_residual_model(
        out,
        fit.model,
        {
            "training": {
                "model": ResidualModel.name,
                "data": fingerprints[0],
                "datasets": fingerprints,
                "config": {
                    "epochs": epochs,
                    "batch_size": batch_size,
                    "learning_rate": learning_rate,
                    "seed": seed,
                },
            },
            "epoch": fit.best_epoch,
            "validation_loglik_2d": fit.validation_loglik,
            "train_robot_steps": fit.train_robot_steps,
            "validation_robot_steps": fit.validation_robot_steps,
            "envelope": Envelope.of_runs(runs).to_dict(),
        },
    )
    return fit
