"""Whole experiments, end to end, each with one report beside the published numbers: the paper's
protocol simulated, models trained, detectors calibrated and measured
(:func:`run_paper_experiment`); and the lab's real runs cross-validated, the lab identified,
learnt from its simulation and measured on runs nothing was fitted to
(:func:`run_lab_experiment`); and what the countermeasure, an online detector whose flagged
robots the swarm leaves out, buys a swarm (:func:`run_countermeasure_experiment`); and what
antagonists who know the detector still win against it (:func:`run_redteam_experiment`).
"""

from __future__ import annotations

from swarmguard.experiments.countermeasure import (
    ANTAGONIST_TYPES,
    COUNTERMEASURE_RUNS,
    LAB_TRUST_DEFENCE,
    TRUST_DEFENCE,
    Trust,
    countermeasure_lines,
    run_countermeasure_experiment,
)
from swarmguard.experiments.lab import (
    LAB_CAUTIOUS_LIGHTER_PENALTY,
    LAB_DETECTORS,
    LAB_LIGHTER_PENALTY,
    LAB_TRAIN_RUNS,
    LAB_TUNING_RUNS,
    NESTED_CAUTIOUS_PENALTIES,
    NESTED_PENALTIES,
    PUBLISHED_HARDWARE,
    run_lab_experiment,
)
from swarmguard.experiments.paper import (
    CONFIDENCE_REPORTED,
    CRITERIA_REPORTED,
    EXPERIMENT_TRAIN_RUNS,
    EXPERIMENT_TUNING_RUNS,
    FPRS_REPORTED,
    PUBLISHED,
    run_paper_experiment,
)
from swarmguard.experiments.redteam import (
    REDTEAM_MARGINS,
    REDTEAM_RUNS,
    redteam_lines,
    run_redteam_experiment,
)

__all__ = [
    "ANTAGONIST_TYPES",
    "CONFIDENCE_REPORTED",
    "COUNTERMEASURE_RUNS",
    "CRITERIA_REPORTED",
    "EXPERIMENT_TRAIN_RUNS",
    "EXPERIMENT_TUNING_RUNS",
    "FPRS_REPORTED",
    "LAB_CAUTIOUS_LIGHTER_PENALTY",
    "LAB_DETECTORS",
    "LAB_LIGHTER_PENALTY",
    "LAB_TRAIN_RUNS",
    "LAB_TRUST_DEFENCE",
    "LAB_TUNING_RUNS",
    "NESTED_CAUTIOUS_PENALTIES",
    "NESTED_PENALTIES",
    "PUBLISHED",
    "PUBLISHED_HARDWARE",
    "REDTEAM_MARGINS",
    "REDTEAM_RUNS",
    "TRUST_DEFENCE",
    "Trust",
    "countermeasure_lines",
    "redteam_lines",
    "run_countermeasure_experiment",
    "run_lab_experiment",
    "run_paper_experiment",
    "run_redteam_experiment",
]
