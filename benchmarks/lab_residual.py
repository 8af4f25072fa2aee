"""The residual scored by a learned model: ``python -m benchmarks.lab_residual --experiment DIR``.

The flow of ``lloyd`` learns p(action | context) from a snapshot of the swarm, so it must also
guess what the snapshot does not show (the wheels' state a robot carries into its next step).
The one-step residual (``swarmguard.identification.one_step_residuals``: the recorded next
position against our HERA simulator's prediction from the broadcasts, the wheels' state carried
on) removes that part exactly; what is left is the lab's noise, which identification fits. This
learns p(residual | predicted step, nearest neighbour, first step) from the identified labs'
simulated runs (``swarmguard.training.fit_residual_model``: a mixture density network over the
residual in the frame of the predicted step) and judges each fold's real runs with the ``joint``
criterion on its log densities (``swarmguard.detection.score_residuals``), as swarmguard's
detectors judge their flow's:

- ``residual_model_sim``: trained on the fold's lab of penalty 4, its references and threshold
  from the simulated normal robots of the cautious lab of 16 (the recipe's labs);
- ``residual_model_lab``: the same references, the threshold from the real normal robots of
  the fold's own runs (those its labs were identified on);
- ``residual_ensemble_sim`` / ``residual_ensemble_lab``: trained on the labs of penalties 1 and
  4 together, references from the cautious labs of 4, 16 and 64, each lab a stratum (as
  ``swarmguard calibrate`` with several ``--data`` makes them; ``_sim`` keeps the lowest of
  their thresholds): no penalty chosen.

The model, its features and its training were fixed before any figure was read; every
threshold comes from runs other than the judged fold's. It prints, pooled over the folds,
``<detector>_fpr`` and ``<detector>_tpr_<type>`` with 95 % bootstrap intervals over runs and
counts, and ``<detector>_fpr_fold<k>``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.lab_physics import (
    add_experiment_arguments,
    experiment_folds,
    pool_fold_flags,
    print_pooled_rates,
)
from swarmguard.data import read_dataset, robot_truth
from swarmguard.detection import calibrate_detector, score_residuals
from swarmguard.identification import Residuals, concatenate_residuals, one_step_residuals
from swarmguard.training import fit_residual_model


def pooled_residuals(folders: Sequence[Path]) -> Residuals:
    """The normal robots' residuals of several simulated datasets, their run ids kept apart."""
    return concatenate_residuals([one_step_residuals(read_dataset(f)) for f in folders])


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
        pooled: dict[str, list[NDArray[np.bool_]]] = {}
        truth, runs = [], []
        for fold, fold_dir in enumerate(fold_dirs):
            flags = {}
            for name, (train_folders, tuning_folders) in rows.items():
                fit = fit_residual_model(
                    pooled_residuals([fold_dir / "data" / f for f in train_folders]),
                    seed=args.seed,
                )
                print(f"{name}_fold{fold}_validation_loglik: {fit.validation_loglik:.3f} per m^2")
                tuning = [read_dataset(fold_dir / "data" / f) for f in tuning_folders]
                simulated = calibrate_detector(
                    fit.model,
                    {},
                    tuning,
                    scores=[score_residuals(fit.model, dataset) for dataset in tuning],
                    criterion="joint",
                    fpr=0.05,
                )
                real = score_residuals(fit.model, lab)
                kinds = robot_truth(lab, real.run_id, real.robot).behaviour
                in_fold = np.array([fold_of_run[int(r)] == fold for r in real.run_id])
                on_lab = calibrate_detector(
                    fit.model,
                    {},
                    lab,
                    scores=real.select(~in_fold),
                    criterion="joint",
                    fpr=0.05,
                    references=simulated.calibration.criterion,
                )
                judged = real.select(in_fold)
                flags[f"{name}_sim"] = simulated.decide(judged).verdict
                flags[f"{name}_lab"] = on_lab.decide(judged).verdict
            pool_fold_flags(pooled, flags, kinds[in_fold] == "normal", fold)
            truth.append(kinds[in_fold])
            runs.append(real.run_id[in_fold])
    print_pooled_rates(pooled, np.concatenate(truth), np.concatenate(runs), args.seed)


if __name__ == "__main__":
    main()
