"""Turning per-action log-likelihoods into calibrated decisions: criteria, calibration, p-values.

A criterion (:class:`NaiveCriterion`, :class:`MeanCriterion`, :class:`BinomialCriterion`,
:class:`JointCriterion`) turns
each robot's per-action log-likelihoods (higher = more normal) into a running statistic, lower =
more anomalous; :func:`calibrate` sets its threshold on held-out normal robots so that a new
normal robot is flagged with probability at most the target false-positive rate, at any step of
its run (``mode="anytime"``) or at its last one (``mode="final"``); the :class:`Calibration`
flags new robots and gives conformal p-values. :func:`score_dataset` gives the per-action
log-likelihoods of a dataset's robots under a motion model, and a :class:`Detector` (a model and
a calibration, one file: :func:`save_detector`, :func:`load_detector`) decides on them; an
:class:`OnlineDetector` decides the same way one step at a time, beside a moving swarm. A
detector's :class:`Envelope` records the swarms it was trained and calibrated on, and an
:class:`OutsideEnvelopeWarning` says when a run leaves them. A :class:`Trust` is the trust
defence's settings: an online detector's trust and the ground a distrusted robot cedes.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> tuning, new = rng.normal(size=(199, 20)), rng.normal(size=(2, 20))
    >>> calibration = calibrate("mean", tuning, np.ones((199, 20), bool), fpr=0.05)
    >>> new[1] -= 3.0  # far less likely actions
    >>> calibration.ever_flagged(new, np.ones((2, 20), bool)).tolist()
    [False, True]
"""

from __future__ import annotations

from swarmguard.detection.calibration import (
    DEFAULT_FPRS,
    MODES,
    Calibration,
    Stratum,
    SwarmFdrWarning,
    calibrate,
    calibrated_p_values,
    conformal_threshold,
    swarm_flags,
)
from swarmguard.detection.criteria import (
    CRITERIA,
    BinomialCriterion,
    Criterion,
    JointCriterion,
    MeanCriterion,
    NaiveCriterion,
    RunningStatistic,
    check_log_likelihood,
    running_statistic,
)
from swarmguard.detection.detector import (
    DETECTOR_FORMAT,
    DETECTOR_VERSION,
    Decisions,
    Detector,
    calibrate_detector,
    check_size_bands,
    decide,
    load_detector,
    save_detector,
)
from swarmguard.detection.envelope import Envelope, OutsideEnvelopeWarning
from swarmguard.detection.online import OnlineDetector, OnlineUpdate
from swarmguard.detection.residual import (
    predicted_step_inputs,
    prediction_config,
    prediction_settings,
    score_residuals,
)
from swarmguard.detection.scores import (
    RobotScores,
    concatenate_scores,
    expected_actions,
    sample_actions,
    score_dataset,
    score_run,
)
from swarmguard.detection.trust import Trust

__all__ = [
    "CRITERIA",
    "DEFAULT_FPRS",
    "DETECTOR_FORMAT",
    "DETECTOR_VERSION",
    "MODES",
    "BinomialCriterion",
    "Calibration",
    "Criterion",
    "Decisions",
    "Detector",
    "Envelope",
    "JointCriterion",
    "MeanCriterion",
    "NaiveCriterion",
    "OnlineDetector",
    "OnlineUpdate",
    "OutsideEnvelopeWarning",
    "RobotScores",
    "RunningStatistic",
    "Stratum",
    "SwarmFdrWarning",
    "Trust",
    "calibrate",
    "calibrate_detector",
    "calibrated_p_values",
    "check_log_likelihood",
    "check_size_bands",
    "concatenate_scores",
    "conformal_threshold",
    "decide",
    "expected_actions",
    "load_detector",
    "predicted_step_inputs",
    "prediction_config",
    "prediction_settings",
    "running_statistic",
    "sample_actions",
    "save_detector",
    "score_dataset",
    "score_residuals",
    "score_run",
    "swarm_flags",
]
