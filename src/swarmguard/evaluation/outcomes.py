"""From a detector's scores and decisions to the outcomes :func:`summarise` measures."""

from __future__ import annotations

import numpy as np

from swarmguard.detection import Decisions, RobotScores
from swarmguard.evaluation.metrics import RobotOutcomes

__all__ = ["robot_outcomes"]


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
