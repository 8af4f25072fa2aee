"""Whole experiments, end to end: the paper's protocol simulated, models trained, detectors
calibrated and measured, one report beside the published numbers (:func:`run_paper_experiment`).
"""

from __future__ import annotations

from swarmguard.experiments.paper import (
    CONFIDENCE_REPORTED,
    CRITERIA_REPORTED,
    EXPERIMENT_TRAIN_RUNS,
    EXPERIMENT_TUNING_RUNS,
    FPRS_REPORTED,
    PUBLISHED,
    run_paper_experiment,
)

__all__ = [
    "CONFIDENCE_REPORTED",
    "CRITERIA_REPORTED",
    "EXPERIMENT_TRAIN_RUNS",
    "EXPERIMENT_TUNING_RUNS",
    "FPRS_REPORTED",
    "PUBLISHED",
    "run_paper_experiment",
]
