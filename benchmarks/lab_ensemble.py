"""Many labs instead of two: ``python -m benchmarks.lab_ensemble --experiment DIR --seed S``.

The lab recipe hinges on two lighter penalties (4 to train on, 16 to calibrate on) that were
chosen on the development runs. An ensemble of identifications needs no such choice: it reads
the labs a finished ``swarmguard experiment lab --out DIR`` run identified in every fold with
each penalty of its nested grid (models trained on the labs of penalties 1 and 4, tuning runs
of the cautious labs of 4, 16 and 64), and judges each fold's real runs with:

- ``recipe_sim`` / ``recipe_lab``: the fold's ``sim joint 5%`` and ``lab joint 5%`` detectors,
  calibrated again as the experiment calibrates them (the recipe's two penalties; the control);
- ``ensemble_sim``: the mixture of the two models (each action's density the mean of theirs),
  its joint criterion's references and threshold set on the tuning runs of all three cautious
  labs, each lab a stratum that holds the rate at its own threshold, the detector keeping the
  lowest (``calibrate_detector`` with several datasets);
- ``ensemble_lab``: the same references, the threshold set on the real normal robots of the
  fold's own runs (those its labs were identified on);
- ``mixture_sim`` (the mixture, calibrated on the recipe's cautious lab alone) and
  ``labs_sim`` (the recipe's model, calibrated on all three cautious labs): which half of the
  ensemble does what.

The ensemble rows were fixed before any of their figures were read; nothing is chosen on a
fold's own runs, let alone on the fold judged. It prints, pooled over the folds,
``<detector>_fpr`` and ``<detector>_tpr_<type>`` with 95 % bootstrap intervals over runs and
counts, and ``<detector>_fpr_fold<k>``.
"""

from __future__ import annotations

import argparse
import warnings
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
from swarmguard.data import Dataset, read_dataset, robot_truth
from swarmguard.detection import (
    Detector,
    OutsideEnvelopeWarning,
    RobotScores,
    calibrate_detector,
    score_dataset,
)
from swarmguard.models import load_model

#: The fold's files of each lighter penalty (experiment lab's names for the recipe's 4 and 16).
MODEL_FILES = {1.0: "lloyd-penalty-1.pt", 4.0: "lloyd.pt"}
TUNING_FOLDERS = {4.0: "tuning-penalty-4", 16.0: "tuning", 64.0: "tuning-penalty-64"}
RECIPE_TUNING = 16.0


def mixture_scores(parts: Sequence[RobotScores]) -> RobotScores:
    """The scores of the equal mixture of several models: each action's log-likelihood the log of
    the mean of their densities; out of support only where it is out of every model's.

    Raises:
        ValueError: parts that score different robots or actions.
    """
    first = parts[0]
    for part in parts[1:]:
        same = (
            np.array_equal(part.run_id, first.run_id)
            and np.array_equal(part.robot, first.robot)
            and np.array_equal(part.valid, first.valid)
        )
        if not same:
            raise ValueError("mixture_scores: every part must score the same robots and actions")
    stacked = np.stack([np.where(part.valid, part.log_likelihood, 0.0) for part in parts])
    mixed = np.logaddexp.reduce(stacked, axis=0) - np.log(len(parts))
    return RobotScores(
        dataset=first.dataset,
        run_id=first.run_id,
        robot=first.robot,
        log_likelihood=np.where(first.valid, mixed, np.nan),
        out_of_support=np.logical_and.reduce([part.out_of_support for part in parts]),
        valid=first.valid,
        swarm_size=first.swarm_size,
    )


def fold_flags(
    fold_dir: Path, lab: Dataset, own_runs: list[int], judged_runs: list[int]
) -> tuple[dict[str, NDArray[np.bool_]], RobotScores]:
    """Each detector's flags on the robots of ``judged_runs``, and which robots they are."""
    models = {penalty: load_model(fold_dir / name) for penalty, name in MODEL_FILES.items()}
    tuning = {
        penalty: read_dataset(fold_dir / "data" / name) for penalty, name in TUNING_FOLDERS.items()
    }
    recipe_model, recipe_metadata = models[4.0]
    lab_scores = {
        penalty: score_dataset(model, lab, name="lab") for penalty, (model, _) in models.items()
    }
    tuning_scores = {
        penalty: {c: score_dataset(model, data) for c, data in tuning.items()}
        for penalty, (model, _) in models.items()
    }
    mixed_lab = mixture_scores(list(lab_scores.values()))
    mixed_tuning = {c: mixture_scores([tuning_scores[p][c] for p in models]) for c in tuning}
    cautious = list(tuning)

    def joint(scores: dict[float, RobotScores], labs: list[float]) -> Detector:
        return calibrate_detector(
            recipe_model,
            recipe_metadata,
            [tuning[c] for c in labs],
            scores=[scores[c] for c in labs],
            criterion="joint",
            fpr=0.05,
        )

    def on_own_runs(scores: RobotScores, simulated: Detector) -> Detector:
        return calibrate_detector(
            recipe_model,
            recipe_metadata,
            lab,
            scores=scores.select(np.isin(scores.run_id, own_runs)),
            criterion="joint",
            fpr=0.05,
            references=simulated.calibration.criterion,
        )

    recipe_sim = joint(tuning_scores[4.0], [RECIPE_TUNING])
    ensemble_sim = joint(mixed_tuning, cautious)
    decided = {
        "recipe_sim": (recipe_sim, lab_scores[4.0]),
        "recipe_lab": (on_own_runs(lab_scores[4.0], recipe_sim), lab_scores[4.0]),
        "ensemble_sim": (ensemble_sim, mixed_lab),
        "ensemble_lab": (on_own_runs(mixed_lab, ensemble_sim), mixed_lab),
        "mixture_sim": (joint(mixed_tuning, [RECIPE_TUNING]), mixed_lab),
        "labs_sim": (joint(tuning_scores[4.0], cautious), lab_scores[4.0]),
    }
    judged = np.isin(mixed_lab.run_id, judged_runs)
    flags = {
        name: detector.decide(scores.select(judged)).verdict
        for name, (detector, scores) in decided.items()
    }
    return flags, mixed_lab.select(judged)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_experiment_arguments(parser)
    args = parser.parse_args()
    with experiment_folds(args.experiment, args.reference, args.seed) as (
        lab,
        fold_dirs,
        fold_of_run,
    ):
        pooled: dict[str, list[NDArray[np.bool_]]] = {}
        truth, runs = [], []
        for fold, fold_dir in enumerate(fold_dirs):
            judged_runs = sorted(r for r, k in fold_of_run.items() if k == fold)
            own_runs = sorted(r for r, k in fold_of_run.items() if k != fold)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OutsideEnvelopeWarning)
                flags, judged = fold_flags(fold_dir, lab, own_runs, judged_runs)
            run_id = judged.run_id
            kinds = robot_truth(lab, run_id, judged.robot).behaviour
            pool_fold_flags(pooled, flags, kinds == "normal", fold)
            truth.append(kinds)
            runs.append(run_id)
    print_pooled_rates(pooled, np.concatenate(truth), np.concatenate(runs), args.seed)


if __name__ == "__main__":
    main()
