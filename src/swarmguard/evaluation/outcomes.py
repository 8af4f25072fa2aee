"""From a detector's scores and decisions to the outcomes :func:`summarise` measures."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmguard.detection import Decisions, RobotScores
from swarmguard.errors import InputError
from swarmguard.evaluation.metrics import RobotOutcomes

__all__ = ["concatenate_outcomes", "robot_outcomes"]


def robot_outcomes(scores: RobotScores, decisions: Decisions) -> RobotOutcomes:
    """The outcomes of every scored robot.

    The verdict on a robot is :attr:`Decisions.verdict` (for anytime calibration: flagged at
    some step, since a flag stands), the per-step decisions :attr:`Decisions.standing`, the ROC
    ranks :attr:`Decisions.run_statistic`, and a robot
    of label 0 counts as normal whatever its behaviour's name (a sneaky robot that never turned
    sneaky, as the published labels have it).

    Example:
        >>> from swarmguard.detection import calibrate, decide
        >>> rng = np.random.default_rng(0)
        >>> calibration = calibrate("mean", rng.normal(size=(99, 4)), np.ones((99, 4), bool))
        >>> valid = np.ones((2, 4), bool)
        >>> scores = RobotScores(np.array(["d", "d"]), np.zeros(2, np.int64),
        ...     np.arange(2, dtype=np.int32), np.array(["normal", "sneaky"]),
        ...     np.array([0, 0], np.int32), np.array([False, True]), np.zeros(2, bool),
        ...     np.zeros((2, 4)), ~valid, valid)
        >>> robot_outcomes(scores, decide(calibration, scores)).behaviour.tolist()
        ['normal', 'normal']
    """
    return RobotOutcomes(
        run_id=scores.run_id,
        behaviour=np.where(scores.label == 0, "normal", scores.behaviour),
        antagonist_succeeded=scores.success & scores.is_antagonist,
        flagged_final=decisions.verdict,
        flagged_per_step=decisions.standing & scores.valid,
        valid=scores.valid,
        run_statistic=decisions.run_statistic,
        dataset=scores.dataset,
    )


def concatenate_outcomes(parts: list[RobotOutcomes]) -> RobotOutcomes:
    """The robots of several outcome sets (e.g. the test folds of a cross-validation), steps
    padded to the longest (not valid, not flagged).

    Raises:
        InputError: no parts.

    Example:
        >>> part = RobotOutcomes(np.array([0]), ["normal"], np.array([False]), np.array([False]),
        ...     np.zeros((1, 2), bool), np.ones((1, 2), bool), np.array([1.0]), ["lab"])
        >>> concatenate_outcomes([part, part]).valid.shape
        (2, 2)
    """
    if not parts:
        raise InputError("parts: expected at least one RobotOutcomes")
    steps = max(part.valid.shape[1] for part in parts)

    def padded(array: NDArray[np.bool_]) -> NDArray[np.bool_]:
        return np.pad(array, ((0, 0), (0, steps - array.shape[1])), constant_values=False)

    return RobotOutcomes(
        run_id=np.concatenate([part.run_id for part in parts]),
        behaviour=np.concatenate([part.behaviour for part in parts]),
        antagonist_succeeded=np.concatenate([part.antagonist_succeeded for part in parts]),
        flagged_final=np.concatenate([part.flagged_final for part in parts]),
        flagged_per_step=np.concatenate([padded(part.flagged_per_step) for part in parts]),
        valid=np.concatenate([padded(part.valid) for part in parts]),
        run_statistic=np.concatenate([part.run_statistic for part in parts]),
        dataset=np.concatenate([part.dataset for part in parts]),
    )
