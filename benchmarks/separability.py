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

Two options ask whether a detector that forgave the stalls or the bumps of real normal robots
would do better: ``--statistic cross-track`` or ``beyond-reach`` count only the error a stall
cannot make (across the predicted step's line, or beyond the way from rest to the predicted
step), and ``--excuse-within METRES`` leaves out the actions taken that close to another robot.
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


def relative_error(residuals: Residuals) -> NDArray[np.float64]:
    """(K,) the whole residual over the predicted step plus 1 cm."""
    return residuals.relative_error


def cross_track_error(residuals: Residuals) -> NDArray[np.float64]:
    """(K,) the residual's part across the predicted step's line, over the predicted step
    plus 1 cm: falling short along the line (a stall) costs nothing."""
    predicted, residual = residuals.predicted_action, residuals.residual
    length = np.hypot(*predicted.T)
    across = np.abs(predicted[:, 0] * residual[:, 1] - predicted[:, 1] * residual[:, 0])
    across /= np.maximum(length, 1e-12)
    return across / (length + 0.01)


def beyond_reach_error(residuals: Residuals) -> NDArray[np.float64]:
    """(K,) the real step's distance from the segment between rest and the predicted step,
    over the predicted step plus 1 cm: stopping anywhere short of the target costs nothing."""
    predicted, real = residuals.predicted_action, residuals.real_action
    length_squared = np.maximum((predicted**2).sum(axis=1), 1e-24)
    reach = np.clip((real * predicted).sum(axis=1) / length_squared, 0.0, 1.0)
    return np.hypot(*(real - reach[:, None] * predicted).T) / (np.sqrt(length_squared) + 0.01)


STATISTICS = {
    "relative": relative_error,
    "cross-track": cross_track_error,
    "beyond-reach": beyond_reach_error,
}


def anytime_errors(
    residuals: Residuals, statistic: str = "relative", excuse_within_m: float = 0.0
) -> tuple[NDArray[np.int64], NDArray[np.int32], NDArray[np.str_], NDArray[np.float64]]:
    """Per robot that acted after its first action: run id, robot, behaviour, and its worst
    running mean of ``statistic`` (a name in :data:`STATISTICS`) from :data:`MIN_ACTIONS`
    actions on. Its first action is left out, and so are the actions it took within
    ``excuse_within_m`` metres of another robot (where neighbours bump it); a robot left with
    fewer than :data:`MIN_ACTIONS` actions is never flagged (its score is −inf)."""
    later = residuals.select(residuals.step >= 1)
    robots, row = np.unique(np.stack([later.run_id, later.robot]), axis=1, return_inverse=True)
    row = row.reshape(-1)
    behaviour = np.empty(robots.shape[1], dtype=later.behaviour.dtype)
    behaviour[row] = later.behaviour
    judged = later.nearest_neighbour_m >= excuse_within_m
    later, row = later.select(judged), row[judged]
    # each robot's judged actions, packed from column 0 in the order it took them
    order = np.lexsort((later.step, row))
    first_of_robot = np.searchsorted(row[order], np.arange(robots.shape[1]))
    column = np.empty(len(row), dtype=np.int64)
    column[order] = np.arange(len(row)) - first_of_robot[row[order]]
    errors = np.zeros((robots.shape[1], int(column.max()) + 1))
    valid = np.zeros(errors.shape, dtype=bool)
    errors[row, column], valid[row, column] = STATISTICS[statistic](later), True
    # the criteria's running mean, of −error: lower is more anomalous there
    running = MeanCriterion(MIN_ACTIONS).statistic(-errors, valid)
    kept = valid.sum(axis=1) >= MIN_ACTIONS
    worst = np.full(robots.shape[1], -np.inf)
    worst[kept] = -np.nanmin(running[kept], axis=1)
    return robots[0], robots[1].astype(np.int32), behaviour, worst


def hindsight_flags(
    scores: NDArray[np.float64], normal: NDArray[np.bool_], fpr: float
) -> NDArray[np.bool_]:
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
    parser.add_argument(
        "--statistic",
        choices=sorted(STATISTICS),
        default="relative",
        help="per action: the relative error, its cross-track part, or how far the real step "
        "lies beyond the way from rest to the predicted step",
    )
    parser.add_argument(
        "--excuse-within",
        type=float,
        default=0.0,
        metavar="METRES",
        help="leave out the actions a robot took this close to another robot",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        report = import_reference(args.reference, Path(folder))
        lab = read_dataset(report.datasets["hardware"])
        fold_of_run = assign_folds(lab, 3, 0)
        run_id, robot, behaviour, scores = anytime_errors(
            one_step_residuals(lab, behaviours=None), args.statistic, args.excuse_within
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
            f"{scores[index]:.3f} {args.statistic.replace('-', '_')}_error"
        )


if __name__ == "__main__":
    main()
