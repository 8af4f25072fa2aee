"""The residual scored by a learned model: ``python -m benchmarks.lab_residual --experiment DIR``.

The flow of ``lloyd`` learns p(action | context) from a snapshot of the swarm, so it must also
guess what the snapshot does not show (the wheels' state a robot carries into its next step).
The one-step residual (``swarmguard.identification.one_step_residuals``: the recorded next
position against our HERA simulator's prediction from the broadcasts, the wheels' state carried
on) removes that part exactly; what is left is the lab's noise, which identification fits. This
learns p(residual | predicted step, nearest neighbour, first step) from the identified labs'
simulated runs — a mixture density network over the residual in the frame of the predicted step
(along it, across it) — and judges each fold's real runs with the ``joint`` criterion on its log
densities, as swarmguard's detectors judge their flow's:

- ``residual_model_sim``: trained on the fold's lab of penalty 4, its references and threshold
  from the simulated normal robots of the cautious lab of 16 (the recipe's labs);
- ``residual_model_lab``: the same references, the threshold from the real normal robots of
  the fold's own runs (those its labs were identified on);
- ``residual_ensemble_sim`` / ``residual_ensemble_lab``: trained on the labs of penalties 1 and
  4 together, references from the cautious labs of 4, 16 and 64 together: no penalty chosen.

The model, its features and its training were fixed before any figure was read; every
threshold comes from runs other than the judged fold's. It prints, pooled over the folds,
``<detector>_fpr`` and ``<detector>_tpr_<type>`` with 95 % bootstrap intervals over runs and
counts, and ``<detector>_fpr_fold<k>``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from benchmarks.lab_physics import (
    add_experiment_arguments,
    experiment_folds,
    pool_fold_flags,
    print_pooled_rates,
)
from swarmguard.data import read_dataset, robot_truth
from swarmguard.detection import calibrate
from swarmguard.identification import Residuals, one_step_residuals

#: Mixture components, hidden units, epochs, batch and step size of the residual model.
COMPONENTS, HIDDEN, EPOCHS, BATCH, LEARNING_RATE = 8, 64, 40, 1024, 3e-3
#: Centimetres per metre: the model works in centimetres, its densities are reported in m⁻².
CM = 100.0
#: Metres: a robot with no neighbour nearer counts as this far from one.
FAR_M = 3.0


def residual_features(residuals: Residuals) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(K, 3) features (log predicted step, log nearest neighbour, first step) and (K, 2) the
    residual in centimetres, along and across the predicted step."""
    predicted = residuals.predicted_action
    length = np.hypot(*predicted.T)
    along = np.where(
        (length > 1e-6)[:, None], predicted / np.maximum(length, 1e-6)[:, None], [1.0, 0.0]
    )
    residual = residuals.residual
    frame = np.stack(
        [
            (residual * along).sum(axis=1),
            along[:, 0] * residual[:, 1] - along[:, 1] * residual[:, 0],
        ],
        axis=1,
    )
    nearest = np.minimum(np.nan_to_num(residuals.nearest_neighbour_m, posinf=FAR_M), FAR_M)
    features = np.stack(
        [np.log(length + 0.01), np.log(nearest + 0.05), (residuals.step == 0).astype(float)],
        axis=1,
    )
    return features.astype(np.float32), (CM * frame).astype(np.float32)


class ResidualDensity(nn.Module):
    """A mixture of axis-aligned Gaussians over the residual (cm), its weights, means and
    scales from an MLP of the features."""

    def __init__(self, mean: NDArray[np.float32], std: NDArray[np.float32]) -> None:
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean))
        self.register_buffer("std", torch.as_tensor(std))
        self.net = nn.Sequential(
            nn.Linear(3, HIDDEN),
            nn.ELU(),
            nn.Linear(HIDDEN, HIDDEN),
            nn.ELU(),
            nn.Linear(HIDDEN, COMPONENTS * 5),
        )

    def log_prob(self, features: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
        """(K,) log density of the residual, per square centimetre."""
        out = self.net((features - self.mean) / self.std).view(-1, COMPONENTS, 5)
        weights = torch.log_softmax(out[..., 0], dim=-1)
        centre, log_scale = out[..., 1:3], out[..., 3:5].clamp(-5.0, 5.0)
        z = (residual[:, None, :] - centre) / log_scale.exp()
        per_component = -0.5 * (z**2).sum(-1) - log_scale.sum(-1) - math.log(2 * math.pi)
        return torch.logsumexp(weights + per_component, dim=-1)


def fit_residual_density(residuals: Residuals, seed: int, label: str) -> ResidualDensity:
    """Train on simulated normal robots' residuals, a tenth of the runs held out to keep the
    best epoch; prints its validation log density as ``<label>_validation_loglik``."""
    features, target = residual_features(residuals)
    rng = np.random.default_rng(seed)
    runs = np.unique(residuals.run_id)
    held_out = np.isin(residuals.run_id, rng.choice(runs, size=max(1, runs.size // 10)))
    torch.manual_seed(seed)
    model = ResidualDensity(features[~held_out].mean(0), features[~held_out].std(0) + 1e-6)
    optimiser = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE)
    x, y = torch.as_tensor(features[~held_out]), torch.as_tensor(target[~held_out])
    x_val, y_val = torch.as_tensor(features[held_out]), torch.as_tensor(target[held_out])
    generator = torch.Generator().manual_seed(seed)
    best, best_state = -math.inf, None
    for epoch in range(EPOCHS):
        for group in optimiser.param_groups:
            group["lr"] = LEARNING_RATE * (
                0.01 + 0.99 * (1 + math.cos(math.pi * epoch / EPOCHS)) / 2
            )
        model.train()
        for batch in torch.randperm(len(x), generator=generator).split(BATCH):
            loss = -model.log_prob(x[batch], y[batch]).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        model.eval()
        with torch.no_grad():
            validation = float(model.log_prob(x_val, y_val).mean())
        if validation > best:
            best = validation
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    print(f"{label}_validation_loglik: {best:.3f} per cm^2")
    return model


def robot_log_likelihoods(
    model: ResidualDensity, residuals: Residuals
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Each robot's run id, robot, (N, T) log densities of its residuals (m⁻²) by step and
    which are valid (a prefix: a robot's actions up to its first missing one)."""
    features, target = residual_features(residuals)
    with torch.no_grad():
        log_density = model.log_prob(torch.as_tensor(features), torch.as_tensor(target)).double()
    log_density = log_density.numpy() + 2 * math.log(CM)
    keys, row = np.unique(
        np.stack([residuals.run_id, residuals.robot]), axis=1, return_inverse=True
    )
    row = row.reshape(-1)
    steps = int(residuals.step.max()) + 1
    values = np.zeros((keys.shape[1], steps))
    valid = np.zeros(values.shape, dtype=bool)
    values[row, residuals.step] = np.nan_to_num(log_density, nan=0.0)
    valid[row, residuals.step] = np.isfinite(log_density)
    valid = np.cumprod(valid, axis=1).astype(bool)
    return keys[0], keys[1], np.where(valid, values, 0.0), valid


def pooled_residuals(folders: Sequence[Path]) -> Residuals:
    """The normal robots' residuals of several simulated datasets, their run ids kept apart."""
    parts = [
        dataclasses.replace(residuals, run_id=residuals.run_id + offset * 10**7)
        for offset, residuals in enumerate(
            one_step_residuals(read_dataset(folder)) for folder in folders
        )
    ]
    return Residuals(
        **{
            field.name: np.concatenate([getattr(part, field.name) for part in parts])
            for field in dataclasses.fields(Residuals)
        }
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_experiment_arguments(parser)
    args = parser.parse_args()
    rows = {
        "residual_model": (["train"], ["tuning"]),
        "residual_ensemble": (
            ["train", "train-penalty-1"],
            ["tuning-penalty-4", "tuning", "tuning-penalty-64"],
        ),
    }
    with experiment_folds(args.experiment, args.reference, args.seed) as (
        lab,
        fold_dirs,
        fold_of_run,
    ):
        real = one_step_residuals(lab, behaviours=None)
        pooled: dict[str, list[NDArray[np.bool_]]] = {}
        truth, runs = [], []
        for fold, fold_dir in enumerate(fold_dirs):
            flags = {}
            for name, (train_folders, tuning_folders) in rows.items():
                model = fit_residual_density(
                    pooled_residuals([fold_dir / "data" / f for f in train_folders]),
                    args.seed,
                    f"{name}_fold{fold}",
                )
                _, _, tuning, tuning_valid = robot_log_likelihoods(
                    model, pooled_residuals([fold_dir / "data" / f for f in tuning_folders])
                )
                simulated = calibrate("joint", tuning, tuning_valid, fpr=0.05)
                run_id, robot, values, valid = robot_log_likelihoods(model, real)
                kinds = robot_truth(lab, run_id, robot).behaviour
                in_fold = np.array([fold_of_run[int(r)] == fold for r in run_id])
                own = ~in_fold & (kinds == "normal")
                on_lab = calibrate(
                    "joint", values[own], valid[own], fpr=0.05, references=simulated.criterion
                )
                flags[f"{name}_sim"] = simulated.ever_flagged(values[in_fold], valid[in_fold])
                flags[f"{name}_lab"] = on_lab.ever_flagged(values[in_fold], valid[in_fold])
            pool_fold_flags(pooled, flags, kinds[in_fold] == "normal", fold)
            truth.append(kinds[in_fold])
            runs.append(run_id[in_fold])
    print_pooled_rates(pooled, np.concatenate(truth), np.concatenate(runs), args.seed)


if __name__ == "__main__":
    main()
