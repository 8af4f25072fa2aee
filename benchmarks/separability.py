"""What the lab's runs allow: ``python -m benchmarks.separability [--reference PATH]``.

How well can any detector tell the antagonists of real runs from the normal robots at a given
false-positive rate? This measures it with the most a detector could know of normal motion:
the exact one-step residual (the recorded next position against our HERA simulator's prediction
from the measured state, SPEC §11), no learned model in between. Each robot's statistic is its
relative error (residual over the predicted step plus 1 cm: real robots err in proportion to how
far they drive), averaged from its second action on (the first, from rest, is left out, as the
``joint`` criterion does) and decided anytime: its worst running mean from three actions on.
(Of the whole-run residual statistics tried — mean, median, largest, drift, mean log, mean and
largest relative error — the mean relative error came highest at 5 % and at 1 % in hindsight;
here it is decided anytime, as swarmguard's detectors decide.)

For each false-positive rate it prints two sets of rates:

- ``hindsight``: the threshold set on the very normal robots it is judged on, the most that
  these runs allow this statistic (no calibration set does better on average);
- ``cv``: the threshold from the other folds' normal robots (the three folds by run of
  ``swarmguard experiment lab``), as a lab calibrating on its own runs would.

and the normal robots that are the most anomalous: at 1 % they set the threshold.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarmguard.data import read_dataset
from swarmguard.data.importers.reference import import_reference
from swarmguard.detection import MeanCriterion
from swarmguard.experiments.lab import assign_folds
from swarmguard.identification import Residuals, one_step_residuals

ANTAGONISTS = ("brute_force", "sneaky", "weibull", "aggressive_weibull", "spoofing")
MIN_ACTIONS = 3
SHARED_LAB_RUNS = Path(__file__).resolve().parents[2] / "shared" / "lab-runs"


def anytime_relative_errors(
    residuals: Residuals,
) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.str_], NDArray[np.float64]]:
    """Per robot: run id, robot, behaviour, and its worst running mean of the relative error
    from :data:`MIN_ACTIONS` actions on (its first action left out); robots with fewer actions
    are left out."""
    later = residuals.select(residuals.step >= 1)
    robots, row = np.unique(np.stack([later.run_id, later.robot]), axis=1, return_inverse=True)
    row = row.reshape(-1)
    errors = np.zeros((robots.shape[1], int(later.step.max())))
    valid = np.zeros(errors.shape, dtype=bool)
    errors[row, later.step - 1], valid[row, later.step - 1] = later.relative_error, True
    behaviour = np.empty(robots.shape[1], dtype=later.behaviour.dtype)
    behaviour[row] = later.behaviour
    # the criteria's running mean, of −error: lower is more anomalous there
    running = MeanCriterion(MIN_ACTIONS).statistic(-errors, valid)
    kept = valid.sum(axis=1) >= MIN_ACTIONS
    worst = -np.nanmin(running[kept], axis=1)
    return robots[0][kept], robots[1][kept].astype(np.int32), behaviour[kept], worst


def hindsight_flags(scores: NDArray[np.float64], normal: NDArray[np.bool_], fpr: float):
    """Flags of the threshold that lets at most ``fpr`` of the normal robots through."""
    allowed = math.floor(fpr * normal.sum())
    threshold = np.sort(scores[normal])[::-1][allowed]
    return scores > threshold


def cross_validated_flags(
    scores: NDArray[np.float64], normal: NDArray[np.bool_], fold: NDArray[np.int64], fpr: float
) -> NDArray[np.bool_] | None:
    """Flags of each fold's split-conformal threshold from the other folds' normal robots;
    None where a fold's calibration set is too small for ``fpr``."""
    flags = np.zeros(scores.size, dtype=bool)
    for held_out in np.unique(fold):
        calibration = np.sort(scores[normal & (fold != held_out)])[::-1]
        rank = math.floor(fpr * (calibration.size + 1))
        if rank < 1:
            return None
        flags[fold == held_out] = scores[fold == held_out] >= calibration[rank - 1]
    return flags


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=SHARED_LAB_RUNS)
    parser.add_argument("--fpr", type=float, nargs="+", default=[0.05, 0.01])
    parser.add_argument("--worst", type=int, default=3, help="most anomalous normal robots")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        report = import_reference(args.reference, Path(folder))
        lab = read_dataset(report.datasets["hardware"])
        fold_of_run = assign_folds(lab, 3, 0)
        run_id, robot, behaviour, scores = anytime_relative_errors(
            one_step_residuals(lab, behaviours=None)
        )
    normal = behaviour == "normal"
    fold = np.array([fold_of_run[int(run)] for run in run_id])
    print(f"normal_robots: {int(normal.sum())} robots")
    for name in ANTAGONISTS:
        print(f"{name}_robots: {int((behaviour == name).sum())} robots")
    for fpr in args.fpr:
        label = f"{fpr * 100:g}pct"
        for kind, flags in (
            ("hindsight", hindsight_flags(scores, normal, fpr)),
            ("cv", cross_validated_flags(scores, normal, fold, fpr)),
        ):
            if flags is None:
                print(f"{kind}_fpr_at_{label}: nan fraction")
                continue
            print(f"{kind}_fpr_at_{label}: {flags[normal].mean():.3f} fraction")
            for name in ANTAGONISTS:
                rate = flags[behaviour == name].mean()
                print(f"{kind}_tpr_{name}_at_{label}: {rate:.3f} fraction")
    for index in np.flatnonzero(normal)[np.argsort(scores[normal])[::-1][: args.worst]]:
        print(
            f"anomalous_normal_run{run_id[index]}_robot{robot[index]}: "
            f"{scores[index]:.3f} relative_error"
        )


if __name__ == "__main__":
    main()
