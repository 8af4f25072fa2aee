"""From a detector's scores and decisions to the outcomes :func:`summarise` measures."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmguard.data import RobotTruth
from swarmguard.detection import Decisions, RobotScores
from swarmguard.errors import InputError
from swarmguard.evaluation.metrics import RobotOutcomes

__all__ = ["concatenate_outcomes", "robot_outcomes"]


def robot_outcomes(scores: RobotScores, decisions: Decisions, truth: RobotTruth) -> RobotOutcomes:
    """The outcomes of every scored robot, with the ground truth of the same robots.

    The verdict on a robot is :attr:`Decisions.verdict` (for anytime calibration: flagged at
    some step, since a flag stands), the end-of-run decision :attr:`Decisions.final`, the
    per-step decisions :attr:`Decisions.standing`, the ROC ranks :attr:`Decisions.run_statistic`,
    and a robot of label 0 counts as normal whatever its behaviour's name (a sneaky robot that
    never turned sneaky, as the published labels have it).

    Args:
        scores: what the detector scored. decisions: its decisions on them.
        truth: who each of those robots is, in the same order
            (:func:`swarmguard.data.robot_truth`).

    Raises:
        InputError: truth of another number of robots.

    Example:
        >>> from swarmguard.detection import calibrate, decide
        >>> rng = np.random.default_rng(0)
        >>> calibration = calibrate("mean", rng.normal(size=(99, 4)), np.ones((99, 4), bool))
        >>> valid = np.ones((2, 4), bool)
        >>> scores = RobotScores(np.array(["d", "d"]), np.zeros(2, np.int64),
        ...     np.arange(2, dtype=np.int32), np.zeros((2, 4)), ~valid, valid)
        >>> truth = RobotTruth(np.array(["normal", "sneaky"]), np.array([0, 0], np.int32),
        ...     np.array([False, True]), np.zeros(2, bool))
        >>> robot_outcomes(scores, decide(calibration, scores), truth).behaviour.tolist()
        ['normal', 'normal']
    """
    if len(truth.behaviour) != len(scores):
        raise InputError(
            f"truth: {len(truth.behaviour)} robots for {len(scores)} scored ones; join it with "
            "robot_truth(dataset, scores.run_id, scores.robot)"
        )
    return RobotOutcomes(
        run_id=scores.run_id,
        behaviour=np.where(truth.label == 0, "normal", truth.behaviour),
        antagonist_succeeded=truth.success & truth.is_antagonist,
        verdict=decisions.verdict,
        flagged_at_end=decisions.final,
        flagged_per_step=decisions.standing & scores.valid,
        valid=scores.valid,
        run_statistic=decisions.run_statistic,
        dataset=scores.dataset,
        mode=decisions.mode,
    )


def concatenate_outcomes(parts: list[RobotOutcomes]) -> RobotOutcomes:
    """The robots of several outcome sets (e.g. the test folds of a cross-validation), steps
    padded to the longest (not valid, not flagged).

    Raises:
        InputError: no parts, or parts of different decision modes.

    Example:
        >>> part = RobotOutcomes(np.array([0]), ["normal"], np.array([False]), np.array([False]),
        ...     np.array([False]), np.zeros((1, 2), bool), np.ones((1, 2), bool), np.array([1.0]),
        ...     ["lab"], "anytime")
        >>> concatenate_outcomes([part, part]).valid.shape
        (2, 2)
    """
    if not parts:
        raise InputError("parts: expected at least one RobotOutcomes")
    modes = {part.mode for part in parts}
    if len(modes) > 1:
        raise InputError(f"parts: outcomes of one decision mode only, got {sorted(modes)}")
    steps = max(part.valid.shape[1] for part in parts)

    def padded(array: NDArray[np.bool_]) -> NDArray[np.bool_]:
        return np.pad(array, ((0, 0), (0, steps - array.shape[1])), constant_values=False)

    def joined(field: str) -> NDArray:
        return np.concatenate([getattr(part, field) for part in parts])

    return RobotOutcomes(
        run_id=joined("run_id"),
        behaviour=joined("behaviour"),
        antagonist_succeeded=joined("antagonist_succeeded"),
        verdict=joined("verdict"),
        flagged_at_end=joined("flagged_at_end"),
        flagged_per_step=np.concatenate([padded(part.flagged_per_step) for part in parts]),
        valid=np.concatenate([padded(part.valid) for part in parts]),
        run_statistic=joined("run_statistic"),
        dataset=joined("dataset"),
        mode=parts[0].mode,
    )
